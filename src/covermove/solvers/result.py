"""The answer every method gives: a trajectory replayed through the cost model, and its cost."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from covermove.scenario import Scenario
from covermove.trajectory import Trajectory


@dataclass(frozen=True)
class SolveResult:
    """A method's plan for one adversary placement; ``cost`` is the replayed team cost (SPEC §1).

    ``lower_bound`` is set by solvers that bound the optimum over their search space; ``details`` holds
    method-specific facts (lattice, state counts, certificates, …).
    """

    method: str
    scenario: Scenario
    positions: tuple[float, ...]
    trajectory: Trajectory
    solve_seconds: float
    lower_bound: float | None = None
    details: dict[str, Any] = field(default_factory=dict)

    @property
    def cost(self) -> float:
        return self.trajectory.cost

    @property
    def risk(self) -> float:
        return self.trajectory.total_risk

    @property
    def time_penalty(self) -> float:
        return self.trajectory.total_time_penalty

    @property
    def steps(self) -> int:
        return self.trajectory.steps

    @property
    def gap(self) -> float | None:
        """Relative distance of ``cost`` above ``lower_bound``, ``(cost − lb)/|cost|``."""
        if self.lower_bound is None:
            return None
        return max(0.0, self.cost - self.lower_bound) / max(abs(self.cost), 1e-12)

    def to_json(self) -> dict[str, Any]:
        """The JSON object of SPEC §6."""
        out: dict[str, Any] = {
            "method": self.method,
            "scenario": self.scenario.name,
            "positions": [float(z) for z in self.positions],
            "cost": self.cost,
            "risk": self.risk,
            "time_penalty": self.time_penalty,
            "steps": self.steps,
            "solve_seconds": round(self.solve_seconds, 6),
        }
        if self.lower_bound is not None:
            out["lower_bound"] = self.lower_bound
            out["gap"] = self.gap
        out["n_robots"] = self.scenario.n_robots
        out["finished"] = self.trajectory.finished
        if self.details:
            out["details"] = self.details
        placements = self.trajectory.adversary_positions
        if len(placements) and not np.all(placements == placements[0]):  # adversaries moved mid-episode
            out["adversary_schedule"] = placements.tolist()
        out["trajectory"] = self.trajectory.to_dict()
        return out
