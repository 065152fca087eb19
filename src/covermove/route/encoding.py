"""Observation encodings (docs/model.md §6): the multi-weighted-hot vector of the paper and the scalar ablation."""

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
