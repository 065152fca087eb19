"""The team's action distribution: per robot a speed head and a guard head, one joint log-probability.

D-PPO: a categorical over the speed lattice per robot. H-PPO: a Beta on ``u ∈ (0, 1)`` per robot, the speed being
an affine map of ``u`` over a span ``w`` (``w = vmax``, or wider so that the clipped ends 0 and ``vmax`` are reachable;
see :class:`covermove.learning.team.TeamInterface`): ``log p(v) = log p(u) − log w`` and ``H(v) = H(u) + log w``.
Both add a categorical over guard targets per robot. The log-probability of a team action is the sum over robots
and heads; the sample that is stored is exactly the one whose probability is evaluated (the Beta sample is kept
inside ``[ε, 1 − ε]``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch
from torch.distributions import Beta, Categorical

BETA_EPS = 1e-6
"""Beta samples are kept inside ``[ε, 1 − ε]`` so that their log-density stays finite in float32."""


@dataclass
class TeamAction:
    """A batch of team actions: ``speed`` ``(B, n)`` (D-PPO: lattice index; H-PPO: ``u`` in (0, 1)) and
    ``guard`` ``(B, n)`` (adversary index)."""

    speed: torch.Tensor
    guard: torch.Tensor


class TeamDistribution:
    """Independent per-robot heads; :meth:`log_prob` and :meth:`entropy` sum over robots and heads, ``(B,)``."""

    def __init__(self, speed: Categorical | Beta, guard: Categorical, speed_span: float) -> None:
        self.speed, self.guard, self.speed_span = speed, guard, speed_span
        self.continuous = isinstance(speed, Beta)

    def sample(self) -> TeamAction:
        speed = self.speed.sample()
        if self.continuous:
            speed = speed.clamp(BETA_EPS, 1.0 - BETA_EPS)
        return TeamAction(speed, self.guard.sample())

    def mode(self) -> TeamAction:
        """The most likely action (deterministic evaluation): Beta mode (its mean where the mode is not unique),
        categorical argmax."""
        if self.continuous:
            a, b = self.speed.concentration1, self.speed.concentration0
            unique = (a > 1) & (b > 1)
            mode = torch.where(unique, (a - 1) / (a + b - 2).clamp_min(1e-12), a / (a + b))
            speed = mode.clamp(BETA_EPS, 1.0 - BETA_EPS)
        else:
            speed = self.speed.probs.argmax(dim=-1)
        return TeamAction(speed, self.guard.probs.argmax(dim=-1))

    def head_log_probs(self, action: TeamAction) -> tuple[torch.Tensor, torch.Tensor]:
        """Per-head log-probabilities summed over robots, ``(B,)`` each; the speed's is that of ``v = vmax·u``."""
        speed = self.speed.log_prob(action.speed)
        if self.continuous:
            speed = speed - math.log(self.speed_span)
        return speed.sum(dim=-1), self.guard.log_prob(action.guard).sum(dim=-1)

    def log_prob(self, action: TeamAction) -> torch.Tensor:
        speed, guard = self.head_log_probs(action)
        return speed + guard

    def head_entropies(self) -> tuple[torch.Tensor, torch.Tensor]:
        speed = self.speed.entropy()
        if self.continuous:
            speed = speed + math.log(self.speed_span)
        return speed.sum(dim=-1), self.guard.entropy().sum(dim=-1)

    def entropy(self) -> torch.Tensor:
        speed, guard = self.head_entropies()
        return speed + guard


def score(
    speed: torch.Tensor, guard_logits: torch.Tensor, action: TeamAction, continuous: bool, speed_span: float
) -> tuple[torch.Tensor, torch.Tensor]:
    """``(log_prob, entropy)`` ``(B,)`` of a team action, as :class:`TeamDistribution` computes them, in one pass
    that shares the terms the two have in common (the PPO update needs both for every minibatch).

    ``speed``: the Beta's concentrations ``(B, n, 2)`` (α, β) for H-PPO, the speed logits ``(B, n, levels)`` for
    D-PPO; ``guard_logits`` ``(B, n, m)``. The values are those of ``torch.distributions`` (the same operations in
    the same order); only the gradient's summation order differs.
    """
    if continuous:
        # Beta(α, β) is Dirichlet([α, β]) at [u, 1 − u]: log p = Σ (c − 1)·log x + lgamma(Σ c) − Σ lgamma(c) and
        # H = Σ lgamma(c) − lgamma(Σ c) − (2 − Σ c)·ψ(Σ c) − Σ (c − 1)·ψ(c).
        total = speed.sum(-1)
        lgamma_total, lgamma_sum = torch.lgamma(total), torch.lgamma(speed).sum(-1)
        excess = speed - 1.0
        value = torch.stack([action.speed, 1.0 - action.speed], -1)
        speed_log_prob = torch.xlogy(excess, value).sum(-1) + lgamma_total - lgamma_sum - math.log(speed_span)
        speed_entropy = (
            lgamma_sum - lgamma_total - (2 - total) * torch.digamma(total) - (excess * torch.digamma(speed)).sum(-1)
        ) + math.log(speed_span)
    else:
        speed_log_prob, speed_entropy = _categorical(speed, action.speed)
    guard_log_prob, guard_entropy = _categorical(guard_logits, action.guard)
    return speed_log_prob.sum(-1) + guard_log_prob.sum(-1), speed_entropy.sum(-1) + guard_entropy.sum(-1)


def _categorical(logits: torch.Tensor, value: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Log-probability of ``value`` and entropy of ``Categorical(logits=logits)``, computed as it computes them."""
    logits = logits - logits.logsumexp(dim=-1, keepdim=True)
    log_prob = logits.gather(-1, value.long().unsqueeze(-1)).squeeze(-1)
    entropy = -(torch.clamp(logits, min=torch.finfo(logits.dtype).min) * torch.softmax(logits, dim=-1)).sum(-1)
    return log_prob, entropy
