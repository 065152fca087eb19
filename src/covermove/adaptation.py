"""The paper's adaptation experiment: an adversary moves mid-episode.

The exact method answers closed-loop: its value function is a feedback policy that re-plans as soon as the
placement changes (:class:`covermove.solvers.exact.ExactPolicy`). Open-loop methods keep the plan they made for
the initial placement, replayed under the new one.
"""

from __future__ import annotations

import time
from collections.abc import Sequence

import numpy as np

from covermove.errors import CovermoveError
from covermove.scenario import Scenario
from covermove.solvers import SolveResult, solve
from covermove.trajectory import replay, simulate


def schedule(scenario: Scenario, moves: Sequence[tuple[int, Sequence[float]]]) -> np.ndarray:
    """Adversary positions per step ``(max_steps, m)``: the reference, then each ``(step, positions)`` move."""
    rows = np.tile(np.array(scenario.reference_positions), (scenario.max_steps, 1))
    for step, positions in sorted(moves, key=lambda move: move[0]):
        if not 0 <= step < scenario.max_steps:
            raise CovermoveError(f"--move: step {step} lies outside 0..{scenario.max_steps - 1}")
        rows[step:] = scenario.check_positions(positions, source="--move")
    return rows


def run(scenario: Scenario, method: str, moves: Sequence[tuple[int, Sequence[float]]], **options: float) -> SolveResult:
    """Cross the route while adversaries move as ``moves`` say; the cost is the replayed one, as always.

    The result's ``details`` say ``mode`` (closed or open loop) and the ``moves``; its trajectory records the
    adversary positions of every step, and its JSON carries them as ``adversary_schedule``.
    """
    z = schedule(scenario, moves)
    start = time.perf_counter()
    if method == "exact":
        from covermove.solvers.exact import MAX_TRANSITIONS, ExactPolicy

        policy = ExactPolicy(scenario, options.get("speed_levels"), options.get("max_transitions", MAX_TRANSITIONS))
        trajectory = simulate(scenario, policy, positions=z)
        if not trajectory.finished:
            raise CovermoveError(
                f"max_steps: the closed-loop policy (the stationary optimum) needs more than {scenario.max_steps} "
                "steps here; raise max_steps"
            )
        mode = "closed loop"
    else:
        planned = solve(scenario, method, **options).trajectory
        trajectory = replay(scenario, z[: planned.steps], planned.speeds, planned.guards)
        mode = "open loop"
    details = {"mode": mode, "moves": [[int(step), [float(v) for v in zs]] for step, zs in moves]}
    return SolveResult(method, scenario, tuple(z[0]), trajectory, time.perf_counter() - start, details=details)
