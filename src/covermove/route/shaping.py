"""The paper's reshaped reward (docs/model.md §6.2), vectorised over worlds.

``R̃ = −cost + Q + F`` with ``Q = q`` once, on the step where every robot has reached ``L``, and
``F = c·Σ_i (γ·s'_i − s_i)``, all scaled by ``scale``. ``F`` is ``γΦ(s') − Φ(s)`` with ``Φ(s) = c·Σ_i s_i``: it
is potential-based, so it leaves the optimal policy unchanged; the discounted shaped return differs from the
true one by ``γ^T·Φ(s_T) − Φ(s_0) + γ^(T−1)·q`` (for an episode that terminates after ``T`` steps).
Evaluation never uses it: reported numbers are the true team cost.
"""

from __future__ import annotations

import numpy as np


def shaped_reward(
    cost: np.ndarray,
    before: np.ndarray,
    after: np.ndarray,
    terminated: np.ndarray,
    gamma: float,
    terminal_reward: float,
    progress_coef: float,
    scale: float,
) -> np.ndarray:
    """``scale·(−cost + q·terminated + c·Σ_i(γ·s'_i − s_i))`` per world; positions ``(B, n)``, the rest ``(B,)``."""
    progress = (gamma * after - before).sum(axis=-1)
    return scale * (-cost + terminal_reward * terminated + progress_coef * progress)


def plain_reward(cost: np.ndarray, scale: float) -> np.ndarray:
    """``scale·(−cost)``: the ablation without shaping."""
    return -scale * cost
