"""The centralised learner's team observation: the paper's multi-weighted-hot code (and covermove's relative code)
built from positions, with the robots optionally presented sorted by position.

Robots are interchangeable, so with ``sort_robots`` the network sees them sorted by position and its slot ``k``
acts for the robot at rank ``k``. Observations use the project's encodings (:mod:`covermove.route.encoding`), the
same the environments use.

The weighted-hot codes (``weighted_hot`` and ``relative``) are mostly zeros: every block of cells holds at most
two non-zero weights, those of the two cells around the value. The network therefore receives them compactly, as a
:class:`~covermove.learning.networks.SparseObs` — per block the two cell indices (columns of the dense vector) and
their weights — which its first layer (:class:`~covermove.learning.networks.SparseLinear`) reads as the dense
vector. :meth:`TeamInterface.observe` still gives the dense vector, and ``SparseObs.dense`` turns one into the other.
"""

from __future__ import annotations

import numpy as np
import torch

from covermove.learning.networks import SparseObs
from covermove.route import encoding
from covermove.route.scenario import Scenario

ENCODINGS = ("relative", "weighted_hot", "scalar")
"""The centralised learner's observation codes (docs/model.md §6.1): the environments' ``weighted_hot`` and
``scalar``, and ``relative``, the weighted-hot code followed by each robot's offset from each adversary."""


class TeamInterface:
    """Encodes team states for the centralised network, in robot order or sorted by position."""

    def __init__(self, scenario: Scenario, encoding_name: str, sort_robots: bool) -> None:
        self.scenario = scenario
        self.encoding = encoding_name
        self.sort_robots = sort_robots
        self.n, self.m = scenario.n_robots, scenario.n_adversaries
        length = int(np.ceil(scenario.route_length)) + 1
        dims = {
            "weighted_hot": (self.n + self.m) * length,
            "scalar": self.n + self.m,
            "relative": (self.n + self.m) * length + self.n * self.m * (2 * length - 1),
        }
        self.obs_dim = dims[encoding_name]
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

    def order(self, robots: np.ndarray) -> np.ndarray:
        """``(B, n)``: the robot in each slot (sorted by position when ``sort_robots``)."""
        if not self.sort_robots:
            return np.broadcast_to(np.arange(self.n), robots.shape).copy()
        return np.argsort(robots, axis=-1, kind="stable")

    def observe(self, robots: np.ndarray, adversaries: np.ndarray, order: np.ndarray | None) -> np.ndarray:
        """The network's input ``(B, obs_dim)`` float32 for robot positions ``(B, n)`` seen in ``order``
        (``None``: robot order)."""
        seen = robots if order is None else np.take_along_axis(robots, order, axis=-1)
        length = self.scenario.route_length
        if self.encoding == "scalar":
            return encoding.scalar(seen, adversaries, length)
        absolute = encoding.multi_weighted_hot(seen, adversaries, length)
        if self.encoding == "weighted_hot":
            return absolute
        # Each robot's offset from each adversary, s_i − z_j + L ∈ [0, 2L], weighted-hot: the zone is then in the
        # same cells at every placement, so what is learnt at one placement carries over to the others.
        relative = encoding.weighted_hot(self._offsets(seen, adversaries), 2 * np.ceil(length))
        return np.concatenate([absolute, relative.reshape(*seen.shape[:-1], -1)], axis=-1)

    def observe_sparse(
        self,
        robots: np.ndarray,
        adversaries: np.ndarray,
        order: np.ndarray | None,
        out: tuple[np.ndarray, np.ndarray] | None = None,
    ) -> tuple[np.ndarray, np.ndarray]:
        """:meth:`observe` in compact form: ``(index (B, K) int64, weight (B, K) float32)`` whose scatter into
        ``(B, obs_dim)`` zeros is exactly :meth:`observe` (the same cells and the same float32 weights), written
        into ``out`` if given."""
        seen = robots if order is None else np.take_along_axis(robots, order, axis=-1)
        seen = np.asarray(seen, dtype=np.float64)
        adversaries = np.asarray(adversaries, dtype=np.float64)
        rows = seen.shape[0]
        if out is None:
            out = np.empty((rows, self.sparse_width), np.int64), np.empty((rows, self.sparse_width), np.float32)
        index, weight = out
        both = np.concatenate([seen, adversaries], axis=-1)
        blocks = [(both, self._absolute_size, self._absolute_start)]
        if self.encoding == "relative":
            blocks.append((self._offsets(seen, adversaries), self._relative_size, self._relative_start))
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

    def _offsets(self, seen: np.ndarray, adversaries: np.ndarray) -> np.ndarray:
        """``s_i − z_j + ⌈L⌉`` for every robot ``i`` and adversary ``j`` (robot-major), ``(B, n·m)``."""
        offsets = seen[..., :, None] - adversaries[..., None, :] + np.ceil(self.scenario.route_length)
        return offsets.reshape(*seen.shape[:-1], -1)

    def state(
        self, robots: np.ndarray, adversaries: np.ndarray, device: torch.device
    ) -> tuple[torch.Tensor | SparseObs, np.ndarray | None]:
        """The network's input on ``device`` and the slot order it was built in (``None``: robot order)."""
        order = self.order(robots) if self.sort_robots else None
        if self.sparse:
            index, weight = self.observe_sparse(robots, adversaries, order)
            return SparseObs(torch.from_numpy(index).to(device), torch.from_numpy(weight).to(device)), order
        dense = np.ascontiguousarray(self.observe(robots, adversaries, order), dtype=np.float32)
        return torch.from_numpy(dense).to(device), order


def _cells(x: np.ndarray, size: int) -> tuple[np.ndarray, np.ndarray]:
    """The lower cell ``⌊x⌋`` (int64) and ``frac(x)`` (float32) of every value, exactly as
    :func:`covermove.route.encoding.weighted_hot` computes them for a code of ``size`` cells."""
    x = np.clip(x, 0.0, size - 1)
    low = np.minimum(np.floor(x).astype(np.int64), size - 2) if size > 1 else np.zeros(x.shape, np.int64)
    return low, (x - low).astype(np.float32)
