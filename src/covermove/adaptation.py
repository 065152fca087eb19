"""The paper's adaptation experiment: an adversary moves mid-episode.

A closed-loop method (its registry entry says so) answers with its feedback policy, which re-plans as soon as the
placement changes. Open-loop methods keep the plan they made for the initial placement, replayed under the new one.
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from typing import Any

import numpy as np

from covermove.errors import CovermoveError
from covermove.route.scenario import Scenario
from covermove.route.trajectory import replay, simulate
from covermove.solvers import SolveResult, check_crossable, get_method, solve


def schedule(scenario: Scenario, moves: Sequence[tuple[int, Sequence[float]]]) -> np.ndarray:
    """Adversary positions per step ``(max_steps, m)``: the reference, then each ``(step, positions)`` move (one
    per step: two at the same step are an error)."""
    rows = np.tile(np.array(scenario.reference_positions), (scenario.max_steps, 1))
    seen: dict[int, Sequence[float]] = {}
    for step, positions in moves:  # two moves at one step: which one is meant?
        if step in seen:
            given = " and ".join(",".join(f"{float(v):g}" for v in zs) for zs in (seen[step], positions))
            raise CovermoveError(f"--move: step {step} is given twice ({given}); give one move per step")
        seen[step] = positions
    for step, positions in sorted(moves, key=lambda move: move[0]):
        if not 0 <= step < scenario.max_steps:
            raise CovermoveError(f"--move: step {step} lies outside 0..{scenario.max_steps - 1}")
        rows[step:] = scenario.check_adversary_positions(positions, source="--move")
    return rows


def run(scenario: Scenario, method: str, moves: Sequence[tuple[int, Sequence[float]]], **options: Any) -> SolveResult:
    """Cross the route while adversaries move as ``moves`` say; the cost is the replayed one, as always.

    The result's ``details`` say ``mode`` (closed or open loop) and the ``moves``; its trajectory records the
    adversary positions of every step, and its JSON carries them as ``adversary_schedule``. A closed-loop episode
    that does not bring every robot to ``L`` within ``max_steps`` is reported as unfinished.
    """
    entry, argument = get_method(method)
    options = entry.check_options({**options, **argument})
    z = schedule(scenario, moves)
    check_crossable(scenario)
    start = time.perf_counter()
    if entry.closed_loop:
        trajectory = simulate(scenario, entry.policy(scenario, **options), adversary_positions=z)
        mode = "closed loop"
    else:
        planned = solve(scenario, method, **options).trajectory
        trajectory = replay(scenario, z[: planned.steps], planned.speeds, planned.guards)
        mode = "open loop"
    details = {"mode": mode, "moves": [[int(step), [float(v) for v in zs]] for step, zs in moves]}
    return SolveResult(method, scenario, tuple(z[0]), trajectory, time.perf_counter() - start, details=details)
