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
