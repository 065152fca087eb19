"""Methods that plan a crossing. Each is one module with a ``plan(scenario, positions, **options)`` function.

A plan is speeds and guards per step; :func:`solve` replays it through the cost model and reports the replayed
cost, so every method is scored by the one cost function of SPEC §1. Adding a method is adding one entry to
:data:`METHODS` and one module.
"""

from __future__ import annotations

import importlib
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from covermove.errors import CovermoveError
from covermove.scenario import Scenario, load_scenario
from covermove.solvers.result import SolveResult
from covermove.trajectory import replay

METHODS: dict[str, str] = {
    "exact": "covermove.solvers.exact",
    "baseline": "covermove.solvers.baseline",
    "full-speed": "covermove.solvers.full_speed",
}
"""Method name → module that defines ``plan``."""

__all__ = ["METHODS", "Plan", "SolveResult", "solve"]


@dataclass(frozen=True)
class Plan:
    """What a method returns before replay: speeds ``(T, n)``, guards ``(T, n)`` or ``None`` (best per step)."""

    speeds: np.ndarray
    guards: np.ndarray | None = None
    lower_bound: float | None = None
    objective: float | None = None  # the method's own value of its plan, checked against the replay
    details: dict[str, Any] = field(default_factory=dict)


def solve(
    scenario: Scenario | str,
    method: str = "exact",
    positions: Sequence[float] | None = None,
    **options: Any,
) -> SolveResult:
    """Plan with ``method`` for one adversary placement (default: the reference) and replay the plan.

    ``options`` go to the method (``speed_levels=`` for ``exact`` and ``baseline``).
    """
    if method not in METHODS:
        raise CovermoveError(f"unknown method {method!r} (known: {', '.join(METHODS)})")
    if not isinstance(scenario, Scenario):
        scenario = load_scenario(scenario)
    z = scenario.check_positions(scenario.reference_positions if positions is None else positions)
    module = importlib.import_module(METHODS[method])
    start = time.perf_counter()
    plan: Plan = module.plan(scenario, z, **options)
    seconds = time.perf_counter() - start
    trajectory = replay(scenario, z, plan.speeds, plan.guards)
    if plan.objective is not None and not np.isclose(trajectory.cost, plan.objective, rtol=1e-9, atol=1e-9):
        raise RuntimeError(
            f"{method}: the replayed cost {trajectory.cost!r} differs from the method's value {plan.objective!r}"
        )
    return SolveResult(
        method=method,
        scenario=scenario,
        positions=z,
        trajectory=trajectory,
        solve_seconds=seconds,
        lower_bound=plan.lower_bound,
        details=plan.details,
    )
