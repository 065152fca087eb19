"""The centralised learner's team observation: the paper's multi-weighted-hot code (or covermove's relative code,
or the scalar ablation) built from positions, with the encodings of :mod:`covermove.route.encoding` — the same the
environments use.

The weighted-hot codes (``weighted_hot`` and ``relative``) are mostly zeros: every block of cells holds at most
two non-zero weights, those of the two cells around the value. The network therefore receives them compactly, as a
:class:`~covermove.learning.networks.SparseObs` — per block the two cell indices (columns of the dense vector) and
their weights — which its first layer (:class:`~covermove.learning.networks.SparseLinear`) reads as the dense
vector. :meth:`TeamInterface.observe` gives the dense vector, and ``SparseObs.dense`` turns one into the other.
"""

from __future__ import annotations

import numpy as np
import torch

from covermove.learning.networks import SparseObs
from covermove.route import encoding
from covermove.route.scenario import Scenario


class TeamInterface:
    """Encodes team states for the centralised network, in robot order."""

    def __init__(self, scenario: Scenario, encoding_name: str) -> None:
        self.scenario = scenario
        self.encoding = encoding_name
        self.n, self.m = scenario.n_robots, scenario.n_adversaries
        length = int(np.ceil(scenario.route_length)) + 1
        self.obs_dim = encoding.size(encoding_name, self.n, self.m, scenario.route_length)
        # The compact form: block sizes and the first column of every block of the dense vector.
        self._absolute_size, self._relative_size = length, 2 * length - 1
        self._absolute_start = np.arange(self.n + self.m, dtype=np.int64) * length
        relative = np.arange(self.n * self.m, dtype=np.int64) * self._relative_size
        self._relative_start = (self.n + self.m) * length + relative

    @property
    def sparse(self) -> bool:
        """Whether the network reads this encoding as a :class:`SparseObs` (every weighted-hot one)."""
        return self.encoding != "scalar"

    @property
    def sparse_width(self) -> int:
        """``K``: entries per row of a :class:`SparseObs` (two per block)."""
        blocks = self.n + self.m + (self.n * self.m if self.encoding == "relative" else 0)
        return 2 * blocks

    def observe(self, robots: np.ndarray, adversaries: np.ndarray) -> np.ndarray:
        """The network's input ``(B, obs_dim)`` float32 for robot positions ``(B, n)``."""
        return encoding.encode(self.encoding, robots, adversaries, self.scenario.route_length)

    def observe_sparse(
        self, robots: np.ndarray, adversaries: np.ndarray, out: tuple[np.ndarray, np.ndarray] | None = None
    ) -> tuple[np.ndarray, np.ndarray]:
        """:meth:`observe` in compact form: ``(index (B, K) int64, weight (B, K) float32)`` whose scatter into
        ``(B, obs_dim)`` zeros is exactly :meth:`observe` (the same cells and the same float32 weights), written
        into ``out`` if given."""
        robots = np.asarray(robots, dtype=np.float64)
        adversaries = np.asarray(adversaries, dtype=np.float64)
        rows = robots.shape[0]
        if out is None:
            out = np.empty((rows, self.sparse_width), np.int64), np.empty((rows, self.sparse_width), np.float32)
        index, weight = out
        both = np.concatenate([robots, adversaries], axis=-1)
        blocks = [(both, self._absolute_size, self._absolute_start)]
        if self.encoding == "relative":
            blocks.append((self._offsets(robots, adversaries), self._relative_size, self._relative_start))
        column = 0
        for values, size, start in blocks:
            low, frac = _cells(values, size)
            width = 2 * values.shape[-1]
            low += start
            index[:, column : column + width : 2] = low
            index[:, column + 1 : column + width : 2] = low + 1 if size > 1 else low
            weight[:, column : column + width : 2] = 1.0 - frac
            weight[:, column + 1 : column + width : 2] = frac
            column += width
        return index, weight

    def _offsets(self, robots: np.ndarray, adversaries: np.ndarray) -> np.ndarray:
        """``s_i − z_j + ⌈L⌉`` for every robot ``i`` and adversary ``j`` (robot-major), ``(B, n·m)``."""
        offsets = robots[..., :, None] - adversaries[..., None, :] + np.ceil(self.scenario.route_length)
        return offsets.reshape(*robots.shape[:-1], -1)

    def state(self, robots: np.ndarray, adversaries: np.ndarray, device: torch.device) -> torch.Tensor | SparseObs:
        """The network's input on ``device``."""
        if self.sparse:
            index, weight = self.observe_sparse(robots, adversaries)
            return SparseObs(torch.from_numpy(index).to(device), torch.from_numpy(weight).to(device))
        dense = np.ascontiguousarray(self.observe(robots, adversaries), dtype=np.float32)
        return torch.from_numpy(dense).to(device)


def _cells(x: np.ndarray, size: int) -> tuple[np.ndarray, np.ndarray]:
    """The lower cell ``⌊x⌋`` (int64) and ``frac(x)`` (float32) of every value, exactly as
    :func:`covermove.route.encoding.weighted_hot` computes them for a code of ``size`` cells."""
    x = np.clip(x, 0.0, size - 1)
    low = np.minimum(np.floor(x).astype(np.int64), size - 2) if size > 1 else np.zeros(x.shape, np.int64)
    return low, (x - low).astype(np.float32)
