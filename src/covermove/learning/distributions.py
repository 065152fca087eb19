"""The action distribution of every learner, in one place: per robot a speed head and a guard head.

A network outputs, per robot, the parameters of its speed head and one logit per adversary for its guard. Each
speed head owns its distribution — sampling, log-probability, entropy and the deterministic choice — and the speeds
the environment gets:

* :class:`LevelSpeeds` (D-PPO): a categorical over the speed lattice ``{0, vmax/K, …, vmax}`` (:class:`Levels`).
* :class:`BetaSpeeds` (H-PPO): a Beta on ``u ∈ (0, 1)``, the speed ``lo + (hi − lo)·u`` clipped to ``[0, vmax]``
  (:class:`MixedBeta`). The span ``[lo, hi]`` is a little wider than ``[0, vmax]`` so that the clipped ends are
  reached exactly. With ``atoms`` the head is a mixture: a categorical *mode* picks the Beta, **stop** (speed
  exactly 0) or **edge** (the speed that lands exactly on the next zone edge ahead, at most ``vmax``): waiting at a
  zone's edge — where a robot is safe and guards at full strength — is then an action, not a point of a continuum
  that sampling noise pushes off (docs/model.md §6.3).

The log-probability of a robot's action is the sum over its heads; a team's is the sum over its robots (the
centralised learners) or each robot's alone (the shared per-robot policy). For a Beta the log-density is that of
the speed, ``log p(u) − log(hi − lo)``, of the stored, unclipped sample. With atoms,
``log p = log π_mode + [mode = Beta]·log p_Beta`` and the entropy is ``H(π) + π_Beta·H(Beta)`` — exact, the atoms
and the Beta having disjoint supports.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import torch
from torch.distributions import Beta, Categorical

BETA_EPS = 1e-6
"""Beta samples are kept inside ``[ε, 1 − ε]`` so that their log-density stays finite in float32."""
BETA, STOP, EDGE = 0, 1, 2
"""The modes of an H-PPO speed head with atoms."""
ATOM_BIAS = 2.0
"""Initial logit of the Beta mode over the atoms: the Beta draws about 79 % of the first speeds."""


@dataclass
class Action:
    """A batch of per-robot actions, each ``(..., n)``: ``speed`` (D-PPO: the speed level, long; H-PPO: the Beta
    sample ``u``, float), ``guard`` (adversary index, long) and, for an H-PPO head with atoms, ``mode``."""

    speed: torch.Tensor
    guard: torch.Tensor
    mode: torch.Tensor | None = None

    def __getitem__(self, rows: Any) -> Action:
        return Action(self.speed[rows], self.guard[rows], None if self.mode is None else self.mode[rows])


# --------------------------------------------------------------------------- D-PPO: speed levels


class LevelSpeeds:
    """D-PPO's speed head: a categorical over ``levels`` speeds ``0, vmax/(levels − 1), …, vmax``."""

    def __init__(self, max_speed: float, levels: int) -> None:
        self.max_speed, self.levels = float(max_speed), int(levels)

    @property
    def params(self) -> int:
        return self.levels

    def init_bias(self) -> torch.Tensor:
        return torch.zeros(self.levels)

    def distribution(self, params: torch.Tensor) -> Levels:
        return Levels(params)

    def speeds(self, action: Action, edge_speed: torch.Tensor | None = None) -> torch.Tensor:
        """The speed of each robot's action, float64 ``(..., n)``."""
        return action.speed.double() * (self.max_speed / (self.levels - 1))


class Levels:
    """The categorical over speed levels of a batch ``(..., n, levels)``."""

    def __init__(self, logits: torch.Tensor) -> None:
        self.logits = _normalised(logits)

    def sample(self) -> tuple[torch.Tensor, None]:
        return Categorical(logits=self.logits).sample(), None

    def mode(self) -> tuple[torch.Tensor, None]:
        return self.logits.argmax(dim=-1), None

    def moving(self) -> tuple[torch.Tensor, None, torch.Tensor]:
        """The likeliest choice that moves (level ≥ 1), no mode, and the probability of moving ``(..., n)``."""
        return self.logits[..., 1:].argmax(dim=-1) + 1, None, 1.0 - self.logits[..., 0].exp()

    def log_prob(self, speed: torch.Tensor, mode: torch.Tensor | None) -> torch.Tensor:
        return _pick(self.logits, speed)

    def entropy(self) -> torch.Tensor:
        return _categorical_entropy(self.logits)

    def score(self, speed: torch.Tensor, mode: torch.Tensor | None) -> tuple[torch.Tensor, torch.Tensor]:
        """``(log_prob, entropy)`` in one pass."""
        entropy = self.entropy()  # first: the gradients add up in the order a seeded run always had
        return self.log_prob(speed, mode), entropy


# --------------------------------------------------------------------------- H-PPO: a Beta with atoms


class BetaSpeeds:
    """H-PPO's speed head: a Beta over a span ``[lo, hi] ⊇ [0, vmax]``, clipped; optionally stop and edge atoms.

    Without atoms the span is ``[−margin·vmax, (1 + margin)·vmax]``; with them it is ``[0, (1 + margin)·vmax]``
    (speed 0 is the stop atom)."""

    def __init__(self, max_speed: float, margin: float, atoms: bool) -> None:
        self.max_speed, self.margin, self.atoms = float(max_speed), float(margin), bool(atoms)
        self.low = 0.0 if atoms else -self.margin * self.max_speed
        self.high = (1.0 + self.margin) * self.max_speed

    @property
    def params(self) -> int:
        return 5 if self.atoms else 2

    @property
    def log_span(self) -> float:
        """``log(hi − lo)``: the Jacobian of the map from ``u`` to speed."""
        return math.log(self.high - self.low)

    def init_bias(self) -> torch.Tensor:
        bias = torch.zeros(self.params)
        if self.atoms:
            bias[2 + BETA] = ATOM_BIAS
        return bias

    def distribution(self, params: torch.Tensor) -> MixedBeta:
        return MixedBeta(params, self.log_span, self.atoms)

    def speeds(self, action: Action, edge_speed: torch.Tensor | None = None) -> torch.Tensor:
        """The speed of each robot's action, float64 ``(..., n)``; an edge atom needs ``edge_speed`` (float64, see
        :func:`covermove.learning.agent.zone_edge_speeds`)."""
        speed = (self.low + (self.high - self.low) * action.speed.double()).clamp(0.0, self.max_speed)
        if self.atoms:
            assert action.mode is not None and edge_speed is not None, "an edge atom needs the robots' edge speeds"
            speed = torch.where(action.mode == STOP, torch.zeros_like(speed), speed)
            speed = torch.where(action.mode == EDGE, edge_speed.to(speed), speed)
        return speed


class MixedBeta:
    """A Beta(α, β) with α, β > 1 (unimodal) over ``u`` per robot, mixed with the stop and edge atoms by a
    categorical mode where the head has atoms: ``params (..., n, 2)`` or ``(..., n, 5)``."""

    def __init__(self, params: torch.Tensor, log_span: float, atoms: bool) -> None:
        self.alpha = 1.0 + torch.nn.functional.softplus(params[..., 0])
        self.beta = 1.0 + torch.nn.functional.softplus(params[..., 1])
        self.log_span = log_span
        self.mode_logits = _normalised(params[..., 2:]) if atoms else None

    def sample(self) -> tuple[torch.Tensor, torch.Tensor | None]:
        u = Beta(self.alpha, self.beta).sample().clamp(BETA_EPS, 1.0 - BETA_EPS)
        mode = None if self.mode_logits is None else Categorical(logits=self.mode_logits).sample()
        return u, mode

    def mode(self) -> tuple[torch.Tensor, torch.Tensor | None]:
        """The most likely action: the Beta's mode (its mean where the mode is not unique), the likeliest mode."""
        mode = None if self.mode_logits is None else self.mode_logits.argmax(-1)
        return beta_mode(self.alpha, self.beta), mode

    def moving(self) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor] | None:
        """With atoms: the likeliest choice that moves (the edge atom or the Beta's mode, whichever is likelier),
        and the probability of moving (not the stop atom), ``(..., n)``; without atoms ``None`` (stopping is not a
        choice of its own there, only a clipped speed)."""
        if self.mode_logits is None:
            return None
        mode = (self.mode_logits[..., EDGE] > self.mode_logits[..., BETA]).long() * (EDGE - BETA) + BETA
        return beta_mode(self.alpha, self.beta), mode, 1.0 - self.mode_logits[..., STOP].exp()

    def log_prob(self, u: torch.Tensor, mode: torch.Tensor | None) -> torch.Tensor:
        return self.score(u, mode)[0]

    def entropy(self) -> torch.Tensor:
        return self._mixed(self._beta_entropy(*self._log_norm()))

    def score(self, u: torch.Tensor, mode: torch.Tensor | None) -> tuple[torch.Tensor, torch.Tensor]:
        """``(log_prob, entropy)`` in one pass, sharing the Beta's normaliser (the Beta's entropy first: the
        gradients add up in the order a seeded run always had)."""
        log_norm, total = self._log_norm()
        entropy = self._beta_entropy(log_norm, total)
        speed = beta_log_density(self.alpha, self.beta, u, log_norm) - self.log_span
        if self.mode_logits is not None:
            assert mode is not None, "a head with atoms needs the mode of each action"
            speed = _pick(self.mode_logits, mode) + torch.where(mode == BETA, speed, 0.0)
        return speed, self._mixed(entropy)

    def _log_norm(self) -> tuple[torch.Tensor, torch.Tensor]:
        """``log Γ(α + β) − log Γ(α) − log Γ(β)`` and ``α + β``."""
        a, b = self.alpha, self.beta
        total = a + b
        return torch.lgamma(total) - torch.lgamma(a) - torch.lgamma(b), total

    def _beta_entropy(self, log_norm: torch.Tensor, total: torch.Tensor) -> torch.Tensor:
        """The speed's entropy under the Beta alone. Beta(α, β) is Dirichlet([α, β]) at [u, 1 − u]:
        ``H = Σ lgamma(c) − lgamma(Σ c) − (2 − Σ c)·ψ(Σ c) − Σ (c − 1)·ψ(c)``, plus ``log(hi − lo)``."""
        a, b = self.alpha, self.beta
        entropy = -log_norm - (2 - total) * torch.digamma(total) - (a - 1) * torch.digamma(a)
        return entropy - (b - 1) * torch.digamma(b) + self.log_span

    def _mixed(self, beta_entropy: torch.Tensor) -> torch.Tensor:
        """The head's entropy: ``H(π) + π_Beta·H(Beta)`` with atoms, the Beta's alone without."""
        if self.mode_logits is None:
            return beta_entropy
        return _categorical_entropy(self.mode_logits) + self.mode_logits[..., BETA].exp() * beta_entropy


def beta_log_density(
    alpha: torch.Tensor, beta: torch.Tensor, u: torch.Tensor, log_norm: torch.Tensor | None = None
) -> torch.Tensor:
    """``log p(u)`` of Beta(α, β): ``(α − 1)·log u + (β − 1)·log(1 − u) + log Γ(α + β) − log Γ(α) − log Γ(β)``."""
    if log_norm is None:
        log_norm = torch.lgamma(alpha + beta) - torch.lgamma(alpha) - torch.lgamma(beta)
    return torch.xlogy(alpha - 1, u) + torch.xlogy(beta - 1, 1 - u) + log_norm


def beta_mode(alpha: torch.Tensor, beta: torch.Tensor) -> torch.Tensor:
    """The mode of Beta(α, β) for α, β > 1 (the mean where both are 1), kept inside ``[ε, 1 − ε]``."""
    unique = (alpha > 1) & (beta > 1)
    mode = torch.where(unique, (alpha - 1) / (alpha + beta - 2).clamp_min(1e-12), alpha / (alpha + beta))
    return mode.clamp(BETA_EPS, 1.0 - BETA_EPS)


SpeedHead = LevelSpeeds | BetaSpeeds
SpeedDistribution = Levels | MixedBeta


def speed_head(algo: str, max_speed: float, margin: float, atoms: bool) -> SpeedHead:
    """The speed head of a learner: ``dppo`` the integer speeds ``0..vmax``; ``hppo`` a (mixed) Beta."""
    if algo == "dppo":
        return LevelSpeeds(max_speed, int(max_speed) + 1)
    return BetaSpeeds(max_speed, margin, atoms)


# --------------------------------------------------------------------------- the whole action


class ActionDistribution:
    """The per-robot distribution of a batch: the speed head's distribution of ``speed_params (..., n, P)`` and a
    categorical guard over ``guard_logits (..., n, m)``. Every method returns per-robot values ``(..., n)``; sums
    over robots are the caller's."""

    def __init__(self, head: SpeedHead, speed_params: torch.Tensor, guard_logits: torch.Tensor) -> None:
        self.head = head
        self.speed: SpeedDistribution = head.distribution(speed_params)
        self.guard_logits = _normalised(guard_logits)

    @torch.no_grad()
    def sample(self) -> Action:
        guard = Categorical(logits=self.guard_logits).sample()  # first: a seeded run draws as it always has
        speed, mode = self.speed.sample()
        return Action(speed, guard, mode)

    @torch.no_grad()
    def deterministic(self) -> Action:
        """The most likely action: each head's deterministic choice, the guard of the highest score."""
        speed, mode = self.speed.mode()
        return Action(speed, self.guard_logits.argmax(dim=-1), mode)

    def head_log_probs(self, action: Action) -> tuple[torch.Tensor, torch.Tensor]:
        """Per-robot log-probabilities of the speed (its density for a Beta) and of the guard, ``(..., n)`` each."""
        return self.speed.log_prob(action.speed, action.mode), _pick(self.guard_logits, action.guard)

    def log_prob(self, action: Action) -> torch.Tensor:
        speed, guard = self.head_log_probs(action)
        return speed + guard

    def entropy(self) -> torch.Tensor:
        return self.speed.entropy() + _categorical_entropy(self.guard_logits)

    def score(self, action: Action) -> tuple[torch.Tensor, torch.Tensor]:
        """``(log_prob, entropy)`` per robot in one pass, sharing the terms they have in common (the PPO update
        needs both for every minibatch)."""
        guard_entropy = _categorical_entropy(self.guard_logits)
        speed_lp, speed_entropy = self.speed.score(action.speed, action.mode)
        return speed_lp + _pick(self.guard_logits, action.guard), speed_entropy + guard_entropy


def _normalised(logits: torch.Tensor) -> torch.Tensor:
    return logits - logits.logsumexp(dim=-1, keepdim=True)


def _pick(log_probs: torch.Tensor, value: torch.Tensor) -> torch.Tensor:
    """``log_probs[..., value]`` for normalised logits."""
    return log_probs.gather(-1, value.long().unsqueeze(-1)).squeeze(-1)


def _categorical_entropy(log_probs: torch.Tensor) -> torch.Tensor:
    return -(log_probs.clamp(min=torch.finfo(log_probs.dtype).min) * log_probs.exp()).sum(-1)
