"""Methods that plan a crossing. Each is one module with a ``plan(scenario, adversary_positions, **options)``
function, declared in the method registry (:mod:`covermove.methods`).

A plan is speeds and guards per step; :func:`solve` replays it through the cost model and reports the replayed
cost, so every method is scored by the one cost function of docs/model.md §1.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np

from covermove.errors import CovermoveError, ProblemTooLarge
from covermove.methods import DEFAULT_METHOD, METHODS, Method, Option, WorkEstimate, get_method, register
from covermove.route.scenario import Scenario, load_scenario
from covermove.route.trajectory import replay
from covermove.solvers.result import Plan, SolveResult

__all__ = [
    "METHODS",
    "Method",
    "Option",
    "Plan",
    "SolveResult",
    "WorkEstimate",
    "check_crossable",
    "get_method",
    "register",
    "solve",
]


def crossing_steps(scenario: Scenario) -> float:
    """The fewest steps in which every robot can reach ``L`` (at full speed), as a float (it may be huge)."""
    reach = scenario.max_speed * scenario.dt
    remaining = scenario.route_length - min(scenario.start)
    return math.ceil(remaining / reach - 1e-9) if remaining / reach < 1e15 else remaining / reach


def _steps(count: float) -> str:
    return f"{count:,.0f}" if count < 1e12 else f"{count:.3g}"


REPLAY_LIMIT = 5e8
"""Robot × adversary × step evaluations a replay may take (a few minutes at most); larger plans are refused."""


def check_crossable(scenario: Scenario) -> None:
    """Refuse at once a scenario in which no crossing exists (the route is too long for ``max_steps``), or whose
    shortest crossing is already too long to replay."""
    need = crossing_steps(scenario)
    if need > scenario.max_steps:
        raise CovermoveError(
            f"max_steps: no crossing exists: at full speed the robots need {_steps(need)} steps to reach L = "
            f"{scenario.route_length:g}, but max_steps = {scenario.max_steps} (docs/model.md §2.7)"
        )
    work = need * scenario.n_robots * scenario.n_adversaries
    if work > REPLAY_LIMIT:
        raise ProblemTooLarge(
            f"{scenario.name}: even the fastest crossing takes {_steps(need)} steps of {scenario.n_robots} robots and "
            f"{scenario.n_adversaries} adversaries ({work:.3g} evaluations, limit {REPLAY_LIMIT:.0e}); "
            "use fewer robots or a coarser dt"
        )


NOTICE_SECONDS = 10.0
"""A solve estimated to take longer than this is announced (see :func:`solve`'s ``notify``)."""


def solve(
    scenario: Scenario | str,
    method: str = DEFAULT_METHOD,
    adversary_positions: Sequence[float] | None = None,
    notify: Callable[[str], None] | None = None,
    **options: Any,
) -> SolveResult:
    """Plan with ``method`` for one adversary placement (default: the reference) and replay the plan.

    ``options`` go to the method (its registry entry lists them, e.g. ``speed_levels=``); an
    option the method does not take is an error. A method with an up-front estimate (:meth:`Method.estimate`)
    refuses a problem over its limits here, before any work; ``notify`` is then told, in one line, of a solve
    estimated to take longer than :data:`NOTICE_SECONDS` before it starts.
    """
    entry, argument = get_method(method)
    options = entry.check_options({**options, **argument})
    scenario = load_scenario(scenario)  # a Scenario built in code is validated like a file
    z = scenario.check_adversary_positions(
        scenario.reference_positions if adversary_positions is None else adversary_positions
    )
    check_crossable(scenario)
    module = entry.load()
    work = entry.estimate(scenario, **options)  # the method's own limits: a refusal comes before any notice
    if notify is not None and work is not None and work.seconds > NOTICE_SECONDS:
        notify(f"{scenario.name} {method}: {work.describe()}; solving")
    start = time.perf_counter()
    plan: Plan = module.plan(scenario, z, **options)
    seconds = time.perf_counter() - start
    trajectory = replay(scenario, z, plan.speeds, plan.guards)
    if plan.objective is not None and not np.isclose(trajectory.cost, plan.objective, rtol=1e-9, atol=1e-9):
        from covermove.solvers.lattice import long_decimal_step

        note = long_decimal_step(scenario, options.get("speed_levels"))
        if note is not None:  # positions rounded each step drifted off the lattice (docs/model.md §2.2)
            raise CovermoveError(
                f"{method}: the plan's replayed cost {trajectory.cost:.6f} differs from the solver's value "
                f"{plan.objective:.6f}: {note}"
            )
        raise RuntimeError(
            f"{method}: the replayed cost {trajectory.cost!r} differs from the method's value {plan.objective!r}"
        )
    return SolveResult(
        method=method,
        scenario=scenario,
        adversary_positions=z,
        trajectory=trajectory,
        solve_seconds=seconds,
        lower_bound=plan.lower_bound,
        details=plan.details,
    )
