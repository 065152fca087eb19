"""Value normalisation (MAPPO's ValueNorm): the critic learns its targets scaled by their running mean and deviation.

A team's return on M2 and M3 is a few tens of reward units. A small critic whose last layer starts near zero spends
much of a short run growing its output to that size (the shared policy's 64-wide critic still had a value loss of
4.6 after 10 minutes on M3). With normalisation the critic's output is ``(V − μ)/σ`` of running statistics of the
returns: it starts at the right scale. Off by default (``TrainConfig.value_norm``); docs/learning.md has what it
changes.

The statistics are exponential averages of each update's returns with a debiasing term (Yu et al., *The Surprising
Effectiveness of PPO in Cooperative Multi-Agent Games*, 2022; their ``beta = 0.99999`` makes the average close to
the mean of every update so far). GAE uses the denormalised values; the value loss compares the critic's output with
the normalised returns (the trainer normalises them before :func:`covermove.learning.ppo.update`).
"""

from __future__ import annotations

import math
from typing import Any

import torch

from covermove.errors import CovermoveError

MIN_VARIANCE = 1e-2
"""The variance is never taken below this (a team whose returns are all alike does not blow the scale up)."""


class ValueNorm:
    """Running mean and variance of the value targets, with :meth:`normalize` and :meth:`denormalize`."""

    def __init__(self, beta: float = 0.99999, eps: float = 1e-5) -> None:
        self.beta, self.eps = beta, eps
        self.mean_sum = 0.0  # the debiased averages are these over ``weight``
        self.square_sum = 0.0
        self.weight = 0.0

    def update(self, targets: torch.Tensor) -> None:
        """Fold one update's targets (any shape) into the running statistics."""
        x = targets.detach().double()
        b = self.beta
        self.mean_sum = b * self.mean_sum + (1 - b) * float(x.mean())
        self.square_sum = b * self.square_sum + (1 - b) * float((x * x).mean())
        self.weight = b * self.weight + (1 - b)

    def stats(self) -> tuple[float, float]:
        """``(μ, σ)``; ``(0, 1)`` before the first update."""
        if self.weight <= 0:
            return 0.0, 1.0
        weight = max(self.weight, self.eps)
        mean = self.mean_sum / weight
        variance = max(self.square_sum / weight - mean * mean, MIN_VARIANCE)
        return mean, math.sqrt(variance)

    def normalize(self, x: torch.Tensor) -> torch.Tensor:
        mean, std = self.stats()
        return (x - mean) / std

    def denormalize(self, x: torch.Tensor) -> torch.Tensor:
        mean, std = self.stats()
        return x * std + mean

    def state_dict(self) -> dict[str, float]:
        return {"mean_sum": self.mean_sum, "square_sum": self.square_sum, "weight": self.weight}

    def load_state_dict(self, state: Any) -> None:
        keys = ("mean_sum", "square_sum", "weight")
        if not isinstance(state, dict) or not all(isinstance(state.get(k), float) for k in keys):
            raise CovermoveError(f"expected the numbers {', '.join(keys)}")
        if not all(math.isfinite(state[k]) for k in keys) or state["weight"] < 0 or state["square_sum"] < 0:
            raise CovermoveError("values must be finite, weight and square_sum non-negative")
        self.mean_sum, self.square_sum, self.weight = (state[k] for k in keys)
