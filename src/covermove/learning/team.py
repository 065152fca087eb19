"""Between the environment and the network: observations built from positions, actions mapped back to robots.

Robots are interchangeable, so with ``sort_robots`` the network sees them sorted by position and its slot ``k``
acts for the robot at rank ``k``: one policy then serves every ordering of the team. Observations use the
project's encodings (:mod:`covermove.encoding`), the same the environments use.

The weighted-hot codes (``weighted-hot`` and ``relative``) are mostly zeros: every block of cells holds at most
two non-zero weights, those of the two cells around the value. The network therefore receives them compactly, as a
:class:`SparseObs` — per block the two cell indices (columns of the dense vector) and their weights — and its first
layer gathers and weighs those columns of its weight matrix instead of multiplying by the whole vector
(:meth:`covermove.learning.agent.Agent`): the same layer, at a fraction of the cost. :meth:`TeamInterface.observe`
still gives the dense vector, and ``SparseObs.dense`` turns one into the other.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import torch

from covermove import encoding
from covermove.learning.distributions import TeamAction
from covermove.scenario import Scenario


class SparseObs:
    """A batch of weighted-hot observations in compact form: ``index`` ``(B, K)`` (int64) holds the columns of the
    dense observation that may be non-zero, ``weight`` ``(B, K)`` (float32) their values; the dense vector is
    ``Σ_k weight[b, k]·e_{index[b, k]}``. ``K`` is twice the number of blocks (a block's second cell may weigh 0)."""

    __slots__ = ("index", "weight")

    def __init__(self, index: torch.Tensor, weight: torch.Tensor) -> None:
        self.index, self.weight = index, weight

    def __len__(self) -> int:
        return self.index.shape[0]

    def __getitem__(self, rows: Any) -> SparseObs:
        return SparseObs(self.index[rows], self.weight[rows])

    def to(self, device: torch.device | str) -> SparseObs:
        return SparseObs(self.index.to(device), self.weight.to(device))

    def dense(self, dim: int) -> torch.Tensor:
        """The dense observation ``(B, dim)`` (for tests and for networks that want it)."""
        out = torch.zeros((len(self), dim), dtype=self.weight.dtype, device=self.weight.device)
        return out.scatter_add_(1, self.index, self.weight)


Observation = torch.Tensor | SparseObs
"""What the network reads: a dense ``(B, obs_dim)`` tensor (``scalar``) or a :class:`SparseObs`."""


class TeamInterface:
    """Encodes team states for the network and decodes its actions for the vector environment."""

    def __init__(
        self, scenario: Scenario, continuous: bool, encoding_name: str, sort_robots: bool, speed_margin: float = 0.0
    ) -> None:
        self.scenario = scenario
        self.continuous = continuous
        self.encoding = encoding_name
        self.sort_robots = sort_robots
        self.n, self.m = scenario.n_robots, scenario.n_adversaries
        self.max_speed = scenario.max_speed
        self.speed_margin = speed_margin if continuous else 0.0
        length = int(np.ceil(scenario.route_length)) + 1
        dims = {
            "weighted-hot": (self.n + self.m) * length,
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

    @property
    def speed_span(self) -> float:
        """The width of H-PPO's Beta in speed units, ``(1 + 2·margin)·vmax`` (its log-density's Jacobian)."""
        return (1.0 + 2.0 * self.speed_margin) * self.max_speed

    @property
    def speed_levels(self) -> int:
        """Categories of D-PPO's speed head: the integer speeds ``0..vmax``."""
        return int(self.max_speed) + 1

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
        if self.encoding == "weighted-hot":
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
    ) -> tuple[Observation, np.ndarray | None]:
        """The network's input on ``device`` and the slot order it was built in (``None``: robot order)."""
        order = self.order(robots) if self.sort_robots else None
        if self.sparse:
            index, weight = self.observe_sparse(robots, adversaries, order)
            return SparseObs(torch.from_numpy(index).to(device), torch.from_numpy(weight).to(device)), order
        return self.tensor(self.observe(robots, adversaries, order), device), order

    def env_action(self, action: TeamAction, order: np.ndarray | None) -> Any:
        """The vector environment's action for the network's ``action`` (slots mapped back to robots)."""
        speed = action.speed.detach().cpu().numpy()
        guard = action.guard.detach().cpu().numpy()
        if order is None:
            robot_speed, robot_guard = speed, guard
        else:
            robot_speed, robot_guard = np.empty_like(speed), np.empty_like(guard)
            np.put_along_axis(robot_speed, order, speed, axis=-1)
            np.put_along_axis(robot_guard, order, guard, axis=-1)
        if self.continuous:
            span = (1.0 + 2.0 * self.speed_margin) * robot_speed.astype(np.float64) - self.speed_margin
            return {"speed": np.clip(span, 0.0, 1.0) * self.max_speed, "guard": robot_guard}
        return np.concatenate([robot_speed, robot_guard], axis=-1).astype(np.int64)

    def speeds_and_guards(self, action: TeamAction, order: np.ndarray | None) -> tuple[np.ndarray, np.ndarray]:
        """Per-robot speeds and guards ``(B, n)`` of the network's ``action``."""
        env = self.env_action(action, order)
        if self.continuous:
            return env["speed"], env["guard"]
        return env[:, : self.n].astype(np.float64), env[:, self.n :]

    @staticmethod
    def tensor(array: np.ndarray, device: torch.device) -> torch.Tensor:
        return torch.from_numpy(np.ascontiguousarray(array, dtype=np.float32)).to(device)


def _cells(x: np.ndarray, size: int) -> tuple[np.ndarray, np.ndarray]:
    """The lower cell ``⌊x⌋`` (int64) and ``frac(x)`` (float32) of every value, exactly as
    :func:`covermove.encoding.weighted_hot` computes them for a code of ``size`` cells."""
    x = np.clip(x, 0.0, size - 1)
    low = np.minimum(np.floor(x).astype(np.int64), size - 2) if size > 1 else np.zeros(x.shape, np.int64)
    return low, (x - low).astype(np.float32)
