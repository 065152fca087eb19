"""The speed lattice ``{0, vmax/K, …, vmax}`` and the finite set of positions it reaches from the start."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from covermove import cost
from covermove.errors import CovermoveError
from covermove.scenario import Scenario


def default_levels(scenario: Scenario) -> int:
    """``K = vmax`` (the integer speeds of D-PPO) when ``vmax`` is an integer."""
    if not float(scenario.max_speed).is_integer():
        raise CovermoveError(f"max_speed = {scenario.max_speed:g} is not an integer: give --speed-levels K")
    return int(scenario.max_speed)


def check_levels(scenario: Scenario, levels: int | None) -> int:
    """The number of speed intervals ``K`` (speeds ``k·vmax/K``, ``k = 0..K``), validated."""
    if levels is None:
        return default_levels(scenario)
    from covermove.methods import SPEED_LEVELS

    return SPEED_LEVELS.check(levels)


@dataclass(frozen=True)
class PositionGrid:
    """Every position a robot can reach on the speed lattice, and where each speed level takes it.

    ``values`` are sorted; ``next_index[g, k]`` is the grid index after one step at speed ``speeds[k]`` from
    ``values[g]`` (clipped at ``L``; a robot at ``L`` stays). Robots that start apart may live on different
    cosets of the lattice; the grid is their union.
    """

    values: np.ndarray  # (G,)
    next_index: np.ndarray  # (G, K+1)
    speeds: np.ndarray  # (K+1,)
    start_index: np.ndarray  # (n,)

    @property
    def size(self) -> int:
        return len(self.values)

    @property
    def finish_index(self) -> int:
        return len(self.values) - 1

    @classmethod
    def build(cls, scenario: Scenario, levels: int) -> PositionGrid:
        if scenario.allow_reverse:
            raise CovermoveError("the lattice solvers plan forward speeds only: set allow_reverse = false")
        length = scenario.route_length
        step = scenario.max_speed * scenario.dt / levels
        cosets = sorted(set(scenario.start))
        points: dict[tuple[int, int], float] = {}
        for c, s0 in enumerate(cosets):
            count = int(np.ceil((length - s0) / step - 1e-9)) if s0 < length else 0
            for k in range(count):
                points[(c, k)] = float(cost.snap(s0 + k * step))  # as cost.move computes them
        keys = sorted(points, key=lambda key: points[key])
        values: list[float] = []
        index: dict[tuple[int, int], int] = {}
        for key in keys:
            value = points[key]
            if not values or abs(value - values[-1]) > 1e-9:
                values.append(value)
            index[key] = len(values) - 1
        finish = len(values)
        values.append(length)
        next_index = np.full((len(values), levels + 1), finish, dtype=np.int64)
        for (c, k), g in index.items():
            for lvl in range(levels + 1):
                next_index[g, lvl] = index.get((c, k + lvl), finish)
        start_index = np.array(
            [index[(cosets.index(s0), 0)] if s0 < length else finish for s0 in scenario.start], dtype=np.int64
        )
        speeds = np.arange(levels + 1) * (scenario.max_speed / levels)
        return cls(np.array(values), next_index, speeds, start_index)
