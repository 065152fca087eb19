"""Observation encodings (docs/model.md §6.1): the paper's multi-weighted-hot vector, its scalar ablation and
covermove's relative code, one source for the environments and the learners."""

from __future__ import annotations

import numpy as np


def weighted_hot(x: np.ndarray, route_length: float) -> np.ndarray:
    """Weighted-hot ``h(x) ∈ [0,1]^(L+1)`` of every value: ``h[⌊x⌋] = 1 − frac(x)``, ``h[⌊x⌋+1] = frac(x)``.

    ``x`` has any shape ``(..., k)``; the result is ``(..., k, L+1)``. ``L`` is rounded up to an integer so
    that every position in ``[0, L]`` has its two cells.
    """
    x = np.asarray(x, dtype=np.float64)
    size = int(np.ceil(route_length)) + 1
    x = np.clip(x, 0.0, size - 1)
    low = np.minimum(np.floor(x).astype(np.int64), size - 2) if size > 1 else np.zeros(x.shape, np.int64)
    frac = (x - low).astype(np.float32)
    out = np.zeros(x.size * size, dtype=np.float32)
    flat = np.arange(x.size) * size + low.reshape(-1)  # cell ⌊x⌋ of each value in the flattened output
    out[flat] = 1.0 - frac.reshape(-1)
    if size > 1:
        out[flat + 1] = frac.reshape(-1)
    return out.reshape(x.shape + (size,))


def multi_weighted_hot(robots: np.ndarray, adversaries: np.ndarray, route_length: float) -> np.ndarray:
    """Concatenate ``h(s_1..s_n)`` and ``h(z_1..z_m)``: shape ``(..., (n+m)(L+1))``."""
    both = np.concatenate([np.asarray(robots, np.float64), np.asarray(adversaries, np.float64)], axis=-1)
    encoded = weighted_hot(both, route_length)
    return encoded.reshape(encoded.shape[:-2] + (-1,))


def scalar(robots: np.ndarray, adversaries: np.ndarray, route_length: float) -> np.ndarray:
    """The ablation: positions divided by ``L``, shape ``(..., n+m)``."""
    both = np.concatenate([np.asarray(robots, np.float64), np.asarray(adversaries, np.float64)], axis=-1)
    return (both / route_length).astype(np.float32)


def relative(robots: np.ndarray, adversaries: np.ndarray, route_length: float) -> np.ndarray:
    """covermove's code: :func:`multi_weighted_hot`, then the weighted-hot code of every robot's offset from every
    adversary, ``s_i − z_j + ⌈L⌉ ∈ [0, 2⌈L⌉]`` (robot-major): the zone then sits in the same cells at every
    placement, so what is learnt at one placement carries over to the others. Shape ``(..., size("relative"))``."""
    robots = np.asarray(robots, np.float64)
    adversaries = np.asarray(adversaries, np.float64)
    span = np.ceil(route_length)
    offsets = (robots[..., :, None] - adversaries[..., None, :] + span).reshape(*robots.shape[:-1], -1)
    absolute = multi_weighted_hot(robots, adversaries, route_length)
    relative_code = weighted_hot(offsets, 2 * span)
    return np.concatenate([absolute, relative_code.reshape(*robots.shape[:-1], -1)], axis=-1)


ENCODINGS = ("relative", "weighted_hot", "scalar")
"""Every observation code (docs/model.md §6.1): ``relative`` (covermove's: the paper's code and each robot's offset
from each adversary), ``weighted_hot`` (the paper's multi-weighted-hot code) and ``scalar`` (the paper's ablation)."""
_ENCODERS = {"relative": relative, "weighted_hot": multi_weighted_hot, "scalar": scalar}


def encode(name: str, robots: np.ndarray, adversaries: np.ndarray, route_length: float) -> np.ndarray:
    """The observation ``(..., size(name, n, m, L))`` (float32) of robot and adversary positions in code ``name``."""
    return _ENCODERS[name](robots, adversaries, route_length)


def size(name: str, n: int, m: int, route_length: float) -> int:
    """The length of code ``name`` for ``n`` robots and ``m`` adversaries on a route of length ``L``."""
    cells = int(np.ceil(route_length)) + 1
    if name == "scalar":
        return n + m
    return (n + m) * cells + (n * m * (2 * cells - 1) if name == "relative" else 0)
