"""Generalised advantage estimation over a roll-out, with termination and truncation told apart."""

from __future__ import annotations

import torch


def compute_gae(
    rewards: torch.Tensor,
    values: torch.Tensor,
    terminated: torch.Tensor,
    ended: torch.Tensor,
    next_value: torch.Tensor,
    gamma: float,
    lam: float,
) -> tuple[torch.Tensor, torch.Tensor]:
    """Advantages and returns, ``(T, B)`` each.

    Step ``t`` goes from the state valued ``values[t]`` to the one valued ``values[t + 1]`` (``next_value`` after
    the last step). ``terminated[t]``: the episode ended there in a terminal state (its value is 0).
    ``ended[t]``: the episode ended there at all (terminated or truncated); no advantage flows back across it.
    A truncated step therefore bootstraps from the value of the state it reached::

        δ_t = r_t + γ·V(s_{t+1})·(1 − terminated_t) − V(s_t)
        A_t = δ_t + γλ·(1 − ended_t)·A_{t+1}
    """
    steps = rewards.shape[0]
    advantages = torch.zeros_like(rewards)
    following = torch.zeros_like(next_value)
    for t in reversed(range(steps)):
        value_next = next_value if t == steps - 1 else values[t + 1]
        delta = rewards[t] + gamma * value_next * (1.0 - terminated[t]) - values[t]
        following = delta + gamma * lam * (1.0 - ended[t]) * following
        advantages[t] = following
    return advantages, advantages + values
