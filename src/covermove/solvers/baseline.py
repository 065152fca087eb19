"""The paper's naive baseline (docs/model.md §6): one common speed per step, greedy guards, exact 1-D search.

All robots move together at one common speed per step (each still clipped at ``L``); each robot guards the
adversary with the highest risk at its position after the move (ties: lowest index; ``-1`` outside every zone).
The common speed sequence over the speed lattice is chosen by exact dynamic programming over the shared
displacement, with the horizon ``max_steps`` enforced.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from covermove.errors import CovermoveError, ProblemTooLarge
from covermove.route import cost
from covermove.route.scenario import Scenario
from covermove.solvers.lattice import check_levels
from covermove.solvers.result import Plan


def greedy_guards(raw: np.ndarray, in_zone: np.ndarray) -> np.ndarray:
    """Each robot guards the in-zone adversary of highest risk at its position (lowest index on ties)."""
    masked = np.where(in_zone, raw, -np.inf)
    return np.where(in_zone.any(axis=-1), masked.argmax(axis=-1), cost.NO_GUARD)


MEMORY_LIMIT_BYTES = 2 * 2**30
"""The baseline refuses problems whose tables would exceed this."""


WORK_LIMIT = 1e10
"""The baseline refuses searches over more (time layer × displacement × speed) cells than this."""


def problem_work(scenario: Scenario, levels: int) -> float:
    """Cells of the backward search: time layers × displacements × speeds."""
    step = scenario.max_speed * scenario.dt / levels
    displacements = (scenario.route_length - min(scenario.start)) / step + 2
    return min(scenario.max_steps, displacements) * displacements * (levels + 1)


def problem_bytes(scenario: Scenario, levels: int) -> float:
    """Estimated peak memory of :func:`plan`: the costed (displacement, speed) pairs and the time layers."""
    step = scenario.max_speed * scenario.dt / levels
    displacements = (scenario.route_length - min(scenario.start)) / step + 2
    n, m = scenario.n_robots, scenario.n_adversaries
    horizon = min(scenario.max_steps, displacements)
    return displacements * (levels + 1) * (n * (3 * m + 8) * 8 + 64) + (horizon + 1) * displacements * 16


def plan(scenario: Scenario, adversary_positions: Sequence[float], speed_levels: int | None = None) -> Plan:
    """The best common-speed plan with greedy guards."""
    levels = check_levels(scenario, speed_levels)
    if scenario.allow_reverse:
        raise CovermoveError("the baseline plans forward speeds only: set allow_reverse = false")
    need = problem_bytes(scenario, levels)
    work = problem_work(scenario, levels)
    if work > WORK_LIMIT:
        raise ProblemTooLarge(
            f"baseline refused {scenario.name} with K = {levels} ({levels + 1} speeds): its search needs about "
            f"{work:.3g} steps of work (limit {WORK_LIMIT:.0e}, under a minute); use fewer speed levels"
        )
    if need > MEMORY_LIMIT_BYTES:
        raise ProblemTooLarge(
            f"baseline refused {scenario.name} with K = {levels} ({levels + 1} speeds): its tables need about "
            f"{need / 2**30:.3g} GiB (limit {MEMORY_LIMIT_BYTES / 2**30:.0f} GiB); use fewer speed levels"
        )
    positions = adversary_positions
    n, length = scenario.n_robots, scenario.route_length
    step = scenario.max_speed * scenario.dt / levels
    start = scenario.start_positions
    last = int(np.ceil((length - start.min()) / step - 1e-9))  # displacement index at which all have arrived
    shift = np.arange(last + 1)
    here = np.minimum(cost.snap(start[None, :] + shift[:, None] * step), length)  # (D, n) positions per displacement
    speeds = np.arange(levels + 1) * (scenario.max_speed / levels)

    # Every (displacement, common speed) pair, costed in one batched call of the cost model.
    pairs = np.stack(np.meshgrid(shift, np.arange(levels + 1), indexing="ij"), axis=-1).reshape(-1, 2)
    v = np.repeat(speeds[pairs[:, 1], None], n, axis=1)
    z = np.broadcast_to(np.asarray(positions, dtype=np.float64), (len(pairs), scenario.n_adversaries))
    moved = cost.move(scenario, here[pairs[:, 0]], v)
    guards = greedy_guards(*cost.risk_and_zones(scenario, moved, z))
    step_cost = cost.step(scenario, here[pairs[:, 0]], v, z, guards).cost.reshape(last + 1, levels + 1)
    target = np.minimum(shift[:, None] + np.arange(levels + 1)[None, :], last)
    guards = guards.reshape(last + 1, levels + 1, n)

    # Backward over time: value[t, d] = least cost to finish from displacement d within t steps.
    horizon = min(scenario.max_steps, last)  # every step but standing still advances the team
    value = np.full((horizon + 1, last + 1), np.inf)
    value[:, last] = 0.0
    choice = np.zeros((horizon + 1, last + 1), dtype=np.int64)
    for left in range(1, horizon + 1):
        total = step_cost + value[left - 1][target]
        total[:, 0] = np.where(target[:, 0] == shift, np.inf, total[:, 0])  # standing still is never a step
        choice[left] = total.argmin(axis=1)
        value[left] = total[np.arange(last + 1), choice[left]]
        value[left, last] = 0.0
    if not np.isfinite(value[horizon, 0]):
        raise CovermoveError(f"max_steps: the baseline cannot bring the team to L within {scenario.max_steps} steps")
    # Forward: take the fewest steps that reach the optimal value.
    d, left = 0, int(np.argmax(value[:, 0] <= value[horizon, 0]))
    levels_used, guard_rows = [], []
    while d < last:
        k = choice[left, d]
        levels_used.append(k)
        guard_rows.append(guards[d, k])
        d, left = int(target[d, k]), left - 1
    return Plan(
        speeds=speeds[np.array(levels_used, dtype=np.int64)][:, None].repeat(n, axis=1).reshape(-1, n),
        guards=np.array(guard_rows, dtype=np.int64).reshape(-1, n),
        objective=float(value[horizon, 0]),
        details={"speed_levels": levels},
    )
