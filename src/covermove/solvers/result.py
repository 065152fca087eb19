"""What methods return: a :class:`Plan` (speeds and guards, before replay), and the :class:`SolveResult` that
:func:`covermove.solvers.solve` makes of it (the trajectory replayed through the cost model, and its cost)."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from covermove.route.scenario import Scenario
from covermove.route.trajectory import Trajectory


@dataclass(frozen=True)
class Plan:
    """What a method returns before replay: speeds ``(T, n)``, guards ``(T, n)`` or ``None`` (best per step)."""

    speeds: np.ndarray
    guards: np.ndarray | None = None
    lower_bound: float | None = None
    objective: float | None = None  # the method's own value of its plan, checked against the replay
    details: dict[str, Any] = field(default_factory=dict)


@dataclass(frozen=True)
class SolveResult:
    """A method's plan for one adversary placement; ``cost`` is the replayed team cost (docs/model.md §1).

    ``lower_bound`` is set by solvers that bound the optimum over crossings in their search space; ``details``
    holds method-specific facts (lattice, state counts, certificates, …). An unfinished episode (some robot did
    not reach ``L``) is not a crossing: its JSON has no cost and no gap (docs/model.md §2.7).
    """

    method: str
    scenario: Scenario
    adversary_positions: tuple[float, ...]
    trajectory: Trajectory
    solve_seconds: float
    lower_bound: float | None = None
    details: dict[str, Any] = field(default_factory=dict)

    @property
    def cost(self) -> float | None:
        """The team cost J of the crossing; ``None`` for an unfinished episode, which has no cost."""
        return self.trajectory.cost if self.finished else None

    @property
    def accumulated_cost(self) -> float:
        """The cost the episode's steps accumulated (J itself for a crossing)."""
        return self.trajectory.cost

    @property
    def finished(self) -> bool:
        """Whether every robot reached ``L``: only then is the episode a crossing with a cost."""
        return self.trajectory.finished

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
        """The solver's optimality certificate: the relative distance of ``cost`` above its own ``lower_bound``,
        ``(cost − lb)/|cost|`` as SCIP reports it (crossings only). What a cost is measured against otherwise — the
        gap to a reference — is :mod:`covermove.ruler`'s."""
        if self.lower_bound is None or not self.finished:
            return None
        cost = self.accumulated_cost
        above = cost - self.lower_bound
        if above <= 1e-9 * max(1.0, abs(cost)):  # floating-point noise of the replay: the bound is met
            return 0.0
        return above / max(abs(cost), 1e-12)

    def to_json(self) -> dict[str, Any]:
        """The JSON object of docs/model.md §8 (strict JSON: no NaN or infinity)."""
        finished = self.finished
        out: dict[str, Any] = {
            "method": self.method,
            "scenario": self.scenario.name,
            "positions": [float(z) for z in self.adversary_positions],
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
        out["finished"] = finished
        if not finished:
            out["accumulated_cost"] = self.accumulated_cost
            out["robot_final_positions"] = [float(s) for s in self.trajectory.robot_final_positions]
        if self.details:
            out["details"] = self.details
        placements = self.trajectory.adversary_positions
        if len(placements) and not np.all(placements == placements[0]):  # adversaries moved mid-episode
            out["adversary_schedule"] = placements.tolist()
        out["trajectory"] = self.trajectory.to_dict()
        return out
