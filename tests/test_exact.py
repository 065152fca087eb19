"""The exact lattice solver (``covermove.solvers.exact``) against independent expectations.

The reference for tiny instances is a brute force written here in plain Python: it explores every sequence of
joint speeds on the lattice ``{0, vmax/K, …, vmax}`` (memoised on the sorted joint position, which is sound
because the robots are homogeneous), and finds the best guards of every step by enumerating all ``(m+1)^n``
guard assignments with the docs/model.md §1 formula of ``conftest.spec_step`` (which reads the plain parameter
dictionary, never covermove's parsed scenario or cost model).
"""

from __future__ import annotations

import itertools
import math
import time
from functools import cache
from typing import Any

import numpy as np
import pytest

from covermove.errors import CovermoveError, ProblemTooLarge
from covermove.route.scenario import load_scenario
from covermove.route.trajectory import replay, simulate
from covermove.solvers import exact, solve
from covermove.solvers.exact import ExactPolicy, problem_size, solve_lattice

# --------------------------------------------------------------------------- independent brute force

BASE = {"route_length": 50, "n_robots": 1, "max_speed": 3.0, "time_penalty": 1.0, "guard_strength": 0.6}


def brute_force(
    spec: Any,
    params: dict[str, Any],
    z: list[float],
    levels: int | None = None,
    horizon: int | None = None,
    start: list[float] | None = None,
) -> float:
    """Least team cost over every joint-speed plan on the lattice that brings every robot to ``L``.

    ``horizon``: only plans with at most that many steps. Standing still (no robot moves) is skipped: it returns
    to the same state at a non-negative cost, so it never lowers the optimum.
    """
    top = {**BASE, **params}
    length, vmax, n = float(top["route_length"]), float(top["max_speed"]), int(top["n_robots"])
    k = int(vmax) if levels is None else levels
    lattice = [i * vmax / k for i in range(k + 1)]
    if start is None:
        start = [float(s) for s in top.get("start", [0.0] * n)]

    @cache
    def step_cost(state: tuple[float, ...], speeds: tuple[float, ...]) -> tuple[tuple[float, ...], float]:
        nxt, _, time_penalty = spec.step(params, list(state), list(speeds), z, [-1] * n)
        return tuple(nxt), spec.best_risk(params, list(state), list(speeds), z) + time_penalty

    @cache
    def value(state: tuple[float, ...], left: int | None) -> float:
        if all(s >= length for s in state):
            return 0.0
        if left == 0:
            return math.inf
        best = math.inf
        for speeds in itertools.product(lattice, repeat=n):
            nxt, c = step_cost(state, speeds)
            if nxt == state:
                continue
            best = min(best, c + value(tuple(sorted(nxt)), None if left is None else left - 1))
        return best

    return value(tuple(sorted(start)), horizon)


def tiny(make_scenario: Any, adversaries: list[dict[str, Any]], **top: Any):
    """``(params, scenario, z)`` for a scenario given as plain values (every adversary at one position)."""
    params = {**top, "adversaries": adversaries}
    return params, make_scenario(adversaries, **top), [float(a["position"]) for a in adversaries]


TRI_MID = {"position": 3, "left": 2, "right": 2, "peak": 4}
TRI_POWER2 = {"position": 3, "left": 3, "right": 2, "peak": 6, "power": 2.0}
TABLE_END = {"position": 5, "profile": [[-2, 0], [0, 4], [3, 1]]}  # zone [3, 8], f(8) = 1: risk at the goal
TABLE_END5 = {"position": 3, "profile": [[-2, 0], [0, 3], [2, 2]]}  # zone [1, 5], f(5) = 2

# id → (adversaries, top-level parameters). Routes 4–8, vmax 1–2, 1–3 robots, 1–2 adversaries.
TINY: dict[str, tuple[list[dict[str, Any]], dict[str, Any]]] = {
    "L6-v2-n2-triangle": ([TRI_MID], {"route_length": 6, "max_speed": 2.0, "n_robots": 2}),
    "L8-v2-n2-power2+table-end": (
        [TRI_POWER2, TABLE_END],
        {"route_length": 8, "max_speed": 2.0, "n_robots": 2, "time_penalty": 0.5, "guard_strength": 0.5},
    ),
    "L5-v1-n3-table-end": (
        [TABLE_END5],
        {"route_length": 5, "max_speed": 1.0, "n_robots": 3, "guard_strength": 0.75},
    ),
    "L7-v2-n1-two-overlapping": (
        [{"position": 3, "left": 3, "right": 3, "peak": 5}, {"position": 5, "left": 2, "right": 2, "peak": 3}],
        {"route_length": 7, "max_speed": 2.0, "n_robots": 1, "time_penalty": 0.05, "risk_scale": 2.0},
    ),
    "L6-v2-n3-two-adversaries": (
        [TRI_MID, {"position": 4, "profile": [[-1, 2], [0, 3], [2, 0]]}],
        {"route_length": 6, "max_speed": 2.0, "n_robots": 3, "time_penalty": 0.25},
    ),
    "L6-v2-dt0.5-n2-table": (
        [{"position": 3, "profile": [[-3, 0], [-1, 5], [2, 1]]}],
        {"route_length": 6, "max_speed": 2.0, "dt": 0.5, "n_robots": 2, "time_penalty": 0.5, "guard_strength": 0.4},
    ),
    "L4-v2-n2-p0": (
        [{"position": 2, "left": 2, "right": 2, "peak": 4}],
        {"route_length": 4, "max_speed": 2.0, "n_robots": 2, "time_penalty": 0.0},
    ),
    "L8-v2-n2-long-wait": (
        [{"position": 4, "left": 4, "right": 4, "peak": 10}],
        {"route_length": 8, "max_speed": 2.0, "n_robots": 2, "time_penalty": 0.1, "guard_strength": 0.9},
    ),
}


@pytest.mark.parametrize("key", list(TINY))
def test_exact_equals_brute_force(make_scenario, spec, key):
    adversaries, top = TINY[key]
    params, scn, z = tiny(make_scenario, adversaries, **top)
    expected = brute_force(spec, params, z)
    result = solve(scn, "exact")
    assert result.cost == pytest.approx(expected, abs=1e-9)
    # The bound is over crossings (docs/model.md §2.7): the optimum itself, so the gap is exactly 0.
    assert result.lower_bound == pytest.approx(expected, abs=1e-9)
    assert result.gap == 0.0
    assert result.trajectory.finished
    # The value function at the start is the optimum as well, for both kernels.
    for kernel in exact.KERNELS:
        solution = solve_lattice(scn, z, kernel=kernel)
        assert solution.cost_to_go(scn.start_positions) == pytest.approx(expected, abs=1e-9)


@pytest.mark.parametrize("key", ["L6-v2-n2-triangle", "L8-v2-n2-power2+table-end", "L6-v2-dt0.5-n2-table"])
def test_exact_half_integer_lattice_equals_brute_force(make_scenario, spec, key):
    adversaries, top = TINY[key]
    params, scn, z = tiny(make_scenario, adversaries, **top)
    k = 2 * int(top["max_speed"])
    expected = brute_force(spec, params, z, levels=k)
    result = solve(scn, "exact", speed_levels=k)
    assert result.cost == pytest.approx(expected, abs=1e-9)
    # Every speed of the plan is a multiple of vmax/K.
    grid = np.asarray(result.trajectory.speeds) * k / top["max_speed"]
    assert np.allclose(grid, np.round(grid))


def test_exact_with_distinct_starts_equals_brute_force(make_scenario, spec):
    # Robots on two cosets of the lattice (step 1): 0 and 0.5.
    adversaries, top = TINY["L6-v2-n2-triangle"]
    top = {**top, "start": [0.0, 0.5]}
    params, scn, z = tiny(make_scenario, adversaries, **top)
    expected = brute_force(spec, params, z)
    result = solve(scn, "exact")
    assert result.cost == pytest.approx(expected, abs=1e-9)
    assert result.trajectory.robot_positions[0].tolist() == [0.0, 0.5]
    assert result.trajectory.finished


# --------------------------------------------------------------------------- presets and the worked check (model §2.9)


def test_spec_worked_check_m1_two_robots():
    scn = load_scenario("M1", n_robots=2)
    result = solve(scn, "exact")
    assert result.adversary_positions == (25.0,)
    assert result.cost == pytest.approx(86.0, abs=1e-9)
    assert result.steps == 24
    assert result.lower_bound == pytest.approx(result.cost, abs=1e-9)
    assert result.gap == 0
    data = result.to_json()
    assert data["cost"] == pytest.approx(86.0, abs=1e-9)
    assert data["lower_bound"] == pytest.approx(86.0, abs=1e-9)
    assert data["gap"] == 0
    trajectory = data["trajectory"]
    again = replay(scn, data["positions"], trajectory["speeds"], trajectory["guards"])
    assert again.cost == pytest.approx(86.0, abs=1e-9)
    assert again.robot_positions.tolist() == trajectory["positions"]


@pytest.mark.parametrize(
    ("preset", "robots", "expected"),
    [("M1", 2, 86.0), ("M2", 2, None), ("M3", 2, None), ("M1", 3, 111.92)],
)
def test_plan_replay_equals_reported_cost(preset, robots, expected):
    scn = load_scenario(preset, n_robots=robots)
    result = solve(scn, "exact")
    data = result.to_json()
    trajectory = data["trajectory"]
    assert len(trajectory["positions"]) == result.steps + 1
    assert len(trajectory["speeds"]) == len(trajectory["guards"]) == result.steps
    again = replay(scn, data["positions"], trajectory["speeds"], trajectory["guards"])
    assert again.cost == pytest.approx(result.cost, abs=1e-9)
    assert again.finished
    assert result.cost == pytest.approx(result.risk + result.time_penalty, abs=1e-9)
    assert result.lower_bound == pytest.approx(result.cost, abs=1e-9)
    assert result.gap == 0.0 and data["gap"] == 0.0
    # The bound on unfinished episodes stays a detail; in M2 and M3 halting "costs" less than any crossing.
    bound = result.details["unfinished_bound"]
    # One robot unfinished for 100 steps; each other one pays until it could arrive (ceil(L/3) − 1 steps).
    assert bound == pytest.approx(100 + (math.ceil(scn.route_length / 3) - 1) * (robots - 1))
    if preset != "M1":
        assert bound < result.cost
    if expected is not None:
        assert result.cost == pytest.approx(expected, abs=1e-9)


def test_exact_beats_the_full_speed_and_baseline_plans_on_presets():
    for preset in ("M1", "M2", "M3"):
        scn = load_scenario(preset, n_robots=2)
        exact = solve(scn, "exact").cost
        assert exact <= solve(scn, "baseline").cost + 1e-9
        assert exact <= solve(scn, "full-speed").cost + 1e-9


# --------------------------------------------------------------------------- finer lattice, homogeneity


def test_half_integer_lattice_never_worse_on_m1():
    scn = load_scenario("M1", n_robots=2)
    assert solve(scn, "exact", speed_levels=6).cost <= solve(scn, "exact", speed_levels=3).cost + 1e-9


@pytest.mark.parametrize("key", ["L6-v2-n2-triangle", "L8-v2-n2-power2+table-end", "L7-v2-n1-two-overlapping"])
def test_half_integer_lattice_never_worse_tiny(make_scenario, key):
    adversaries, top = TINY[key]
    _, scn, _ = tiny(make_scenario, adversaries, **top)
    k = int(top["max_speed"])
    assert solve(scn, "exact", speed_levels=2 * k).cost <= solve(scn, "exact", speed_levels=k).cost + 1e-9


def test_cost_does_not_depend_on_robot_order_same_start():
    # All robots at 0: relabelling the robots of the optimal plan (permuting columns) gives the same cost.
    for robots in (2, 3):
        scn = load_scenario("M1", n_robots=robots)
        result = solve(scn, "exact")
        speeds, guards = result.trajectory.speeds, result.trajectory.guards
        for perm in itertools.permutations(range(robots)):
            again = replay(scn, None, speeds[:, perm], guards[:, perm])
            assert again.cost == pytest.approx(result.cost, abs=1e-9)


def test_cost_does_not_depend_on_robot_order_distinct_starts(make_scenario, spec):
    adversaries = [{"position": 4, "left": 3, "right": 3, "peak": 6}]
    top = {"route_length": 8, "max_speed": 2.0, "n_robots": 3, "time_penalty": 0.5}
    costs = []
    for start in ([0.0, 2.0, 4.0], [4.0, 0.0, 2.0], [2.0, 4.0, 0.0]):
        scn = make_scenario(adversaries, **top, start=start)
        result = solve(scn, "exact")
        assert result.trajectory.robot_positions[0].tolist() == start
        assert result.trajectory.finished
        costs.append(result.cost)
    params = {**top, "start": [0.0, 2.0, 4.0], "adversaries": adversaries}
    expected = brute_force(spec, params, [4.0])
    assert costs == pytest.approx([expected] * 3, abs=1e-9)


def test_start_zero_two_works(make_scenario, spec):
    adversaries, top = TINY["L6-v2-n2-triangle"]
    params, scn, z = tiny(make_scenario, adversaries, **{**top, "start": [0.0, 2.0]})
    result = solve(scn, "exact")
    assert result.trajectory.robot_positions[0].tolist() == [0.0, 2.0]
    assert result.cost == pytest.approx(brute_force(spec, params, z), abs=1e-9)
    assert replay(scn, z, result.trajectory.speeds, result.trajectory.guards).cost == pytest.approx(result.cost)
    # And on M1 (route 50) with start = [0, 2]: the plan finishes and replays to its cost.
    m1 = load_scenario("M1").with_overrides(n_robots=2, start=[0.0, 2.0])
    r = solve(m1, "exact")
    assert r.trajectory.finished
    assert r.trajectory.robot_positions[0].tolist() == [0.0, 2.0]
    assert replay(m1, None, r.trajectory.speeds, r.trajectory.guards).cost == pytest.approx(r.cost, abs=1e-9)
    swapped = load_scenario("M1").with_overrides(n_robots=2, start=[2.0, 0.0])
    assert solve(swapped, "exact").cost == pytest.approx(r.cost, abs=1e-9)


# --------------------------------------------------------------------------- closed-loop policy


def test_exact_policy_reproduces_open_loop_optimum():
    scn = load_scenario("M1", n_robots=2)
    z = scn.reference_positions
    trajectory = simulate(scn, ExactPolicy(scn), adversary_positions=z)
    assert trajectory.finished
    assert trajectory.cost == pytest.approx(86.0, abs=1e-9)
    assert trajectory.cost == pytest.approx(solve(scn, "exact").cost, abs=1e-9)
    assert solve_lattice(scn, z).cost_to_go(scn.start_positions) == pytest.approx(86.0, abs=1e-9)


def test_exact_policy_replans_when_the_adversary_moves():
    scn = load_scenario("M1", n_robots=2)
    switch = 7
    schedule = np.array([[25.0]] * switch + [[29.0]])  # (T, m): moves from 25 to 29 at step 7, then stays
    policy = ExactPolicy(scn)
    trajectory = simulate(scn, policy, adversary_positions=schedule)
    assert trajectory.finished
    assert trajectory.adversary_positions[:switch, 0].tolist() == [25.0] * switch
    assert np.all(trajectory.adversary_positions[switch:, 0] == 29.0)
    again = replay(scn, trajectory.adversary_positions, trajectory.speeds, trajectory.guards)
    assert again.cost == pytest.approx(trajectory.cost, abs=1e-9)
    # Before the move it follows the plan for 25, after it the optimal continuation for 29.
    before = solve_lattice(scn, (25.0,))
    after = solve_lattice(scn, (29.0,))
    for t in range(switch):
        assert trajectory.speeds[t].tolist() == before.action(trajectory.robot_positions[t]).tolist()
    rest = float(trajectory.step_cost[switch:].sum())
    assert rest == pytest.approx(after.cost_to_go(trajectory.robot_positions[switch]), abs=1e-9)


def test_exact_policy_continuation_equals_brute_force(make_scenario, spec):
    adversaries = [{"positions": [2, 3, 4], "reference": 3, "left": 2, "right": 2, "peak": 4}]
    top = {"route_length": 7, "max_speed": 2.0, "n_robots": 2, "time_penalty": 0.5}
    scn = make_scenario(adversaries, **top)
    params = {**top, "adversaries": adversaries}
    schedule = np.array([[3.0], [3.0], [4.0]])
    trajectory = simulate(scn, ExactPolicy(scn), adversary_positions=schedule)
    assert trajectory.finished
    assert trajectory.cost == pytest.approx(
        replay(scn, trajectory.adversary_positions, trajectory.speeds, trajectory.guards).cost, abs=1e-9
    )
    # The first two steps are optimal for z = 3 from the start ...
    head = float(trajectory.step_cost[:2].sum())
    first = brute_force(spec, params, [3.0])
    assert head + brute_force(spec, params, [3.0], start=list(trajectory.robot_positions[2])) == pytest.approx(first)
    # ... and the rest is the optimal crossing for z = 4 from where the robots stood at the switch.
    rest = float(trajectory.step_cost[2:].sum())
    assert rest == pytest.approx(brute_force(spec, params, [4.0], start=list(trajectory.robot_positions[2])), abs=1e-9)


# --------------------------------------------------------------------------- refusal


def test_refuses_a_big_problem_quickly():
    scn = load_scenario("M2", n_robots=6)
    t0 = time.perf_counter()
    with pytest.raises(ProblemTooLarge) as info:
        solve(scn, "exact", speed_levels=6)
    assert time.perf_counter() - t0 < 1.0
    message = str(info.value)
    assert "states" in message
    assert "GiB" in message
    assert "\n" not in message


def test_tiny_max_transitions_forces_refusal():
    scn = load_scenario("M1", n_robots=2)
    t0 = time.perf_counter()
    with pytest.raises(ProblemTooLarge, match="states"):
        solve(scn, "exact", max_transitions=10)
    assert time.perf_counter() - t0 < 1.0
    assert isinstance(ProblemTooLarge("x"), CovermoveError)


# --------------------------------------------------------------------------- horizon


def test_exact_respects_max_steps(make_scenario, spec):
    # Strong, wide risk and a tiny time penalty: the optimum creeps and needs many steps.
    adversaries, top = TINY["L8-v2-n2-long-wait"]
    params, scn, z = tiny(make_scenario, adversaries, **top)
    free = solve(scn, "exact")
    horizon = free.steps - 2
    assert horizon >= 4  # at least the minimum crossing time ceil(8 / 2)
    unconstrained = brute_force(spec, params, z)
    constrained = brute_force(spec, params, z, horizon=horizon)
    assert free.cost == pytest.approx(unconstrained, abs=1e-9)
    assert constrained > unconstrained + 1e-6  # every optimal plan is longer than the horizon
    limited = make_scenario(adversaries, **top, max_steps=horizon)
    result = solve(limited, "exact")
    assert result.steps <= horizon
    assert result.trajectory.finished
    assert result.cost == pytest.approx(constrained, abs=1e-9)
    assert result.lower_bound is None or result.lower_bound <= result.cost + 1e-9


def test_exact_infeasible_horizon_is_a_clear_error(make_scenario):
    # Route 8 at vmax 2 needs 4 steps; 3 are not enough on any lattice.
    adversaries, top = TINY["L8-v2-n2-long-wait"]
    limited = make_scenario(adversaries, **top, max_steps=3)
    with pytest.raises(CovermoveError, match=r"max_steps|within 3 steps"):
        solve(limited, "exact")


@pytest.mark.parametrize("dt", [0.2, 0.1])
def test_time_steps_not_exact_in_binary_replay_exactly(dt):
    """Float sums of lattice speeds (65 × 0.2 = 12.999999999999996) must not move robots off the lattice."""
    scn = load_scenario("M1", n_robots=2, dt=dt, max_steps=1000)
    for method in ("exact", "baseline"):
        result = solve(scn, method)  # solve() raises if the replay differs from the method's own value
        assert result.trajectory.finished
        # The exact plan can wait exactly at the zone's near edge when the lattice reaches it.
        if method == "exact" and dt == 0.1:
            assert 13.0 in result.trajectory.robot_positions


# --------------------------------------------------------------------------- the compiled kernel against the reference


@pytest.mark.parametrize(
    ("preset", "robots", "levels"),
    [("M1", 3, 3), ("M2", 3, 3), ("M3", 3, 3), ("M1", 2, 6), ("M2", 2, 6), ("M3", 2, 6)],
)
def test_kernel_equals_numpy_reference_on_presets(preset, robots, levels):
    """Same value in every joint state, same optimal joint speed (the shared tie rule), same replayed plan."""
    scn = load_scenario(preset, n_robots=robots)
    z = scn.reference_positions
    fast = solve_lattice(scn, z, levels, kernel="numba")
    slow = solve_lattice(scn, z, levels, kernel="numpy")
    assert np.max(np.abs(fast.value - slow.value)) <= 1e-9
    assert np.array_equal(fast.best_joint, slow.best_joint)
    plans = [exact.plan(scn, z, levels, kernel=k) for k in exact.KERNELS]
    assert np.array_equal(plans[0].speeds, plans[1].speeds)
    for p in plans:
        assert replay(scn, z, p.speeds, p.guards).cost == pytest.approx(p.objective, abs=1e-9)
    assert plans[0].objective == pytest.approx(plans[1].objective, abs=1e-9)
    assert plans[0].details["kernel"] == "numba" and plans[1].details["kernel"] == "numpy"


def test_closed_loop_behaviour_is_the_same_with_both_kernels():
    """``solve … --move``: the feedback policy re-plans at the move; both kernels give the same episode."""
    scn = load_scenario("M1", n_robots=3)
    schedule = np.array([[25.0]] * 6 + [[22.0]])
    runs = [simulate(scn, ExactPolicy(scn, kernel=k), adversary_positions=schedule) for k in exact.KERNELS]
    assert runs[0].finished and runs[1].finished
    assert np.array_equal(runs[0].speeds, runs[1].speeds)
    assert runs[0].cost == pytest.approx(runs[1].cost, abs=1e-9)


def _canonical_transitions(length: int, vmax: int, n: int) -> int:
    """Brute force: joint states × joint speed tuples, each mapped to its class under the two rules of
    docs/model.md §3.2 — co-located robots are interchangeable (sort their speeds), and of the speeds that land a
    robot on ``L`` only the lowest matters (a robot at ``L`` stands still) — counting the distinct classes."""
    cells = range(length + 1)
    seen = set()
    for state in itertools.combinations_with_replacement(cells, n):
        for speeds in itertools.product(range(vmax + 1), repeat=n):
            nxt = tuple(min(length, s + v) for s, v in zip(state, speeds, strict=True))
            if nxt == state:
                continue  # standing still
            canon = tuple(min(v, length - s) for s, v in zip(state, speeds, strict=True))
            seen.add((state, tuple(sorted(zip(state, canon, strict=True)))))
    return len(seen)


@pytest.mark.parametrize(("length", "vmax", "n"), [(5, 2, 3), (4, 3, 4), (6, 1, 2)])
def test_symmetry_reduction_counts_by_brute_force(make_scenario, length, vmax, n):
    scn = make_scenario(
        [{"position": 2, "left": 1, "right": 1, "peak": 1}], route_length=length, max_speed=float(vmax), n_robots=n
    )
    expected = _canonical_transitions(length, vmax, n)
    solution = solve_lattice(scn, (2.0,), kernel="numba")
    assert solution.evaluated == expected  # what the kernel tried
    size = problem_size(scn, vmax, kernel="numba")
    assert size.transitions - size.states == expected  # the estimate: every class, plus standing still per state
    # Five robots at the start: 56 multisets of the four integer speeds instead of 4**5 = 1,024 tuples.
    assert math.comb(4 + 5 - 1, 5) == 56


def test_dominated_speeds_are_dominated_by_brute_force(make_scenario, spec):
    """§3.2's second rule: of two speeds that both land a robot on ``L``, the lower one costs no more (same next
    state, a guard at least as strong) — checked with the docs/model.md §1 oracle, risk at ``L`` included."""
    adversaries, top = TINY["L8-v2-n2-power2+table-end"]
    params = {**top, "adversaries": adversaries}
    length = float(top["route_length"])
    z = [float(a["position"]) for a in adversaries]
    for here in itertools.product([5.0, 6.0, 7.0, 8.0], repeat=2):
        for speeds in itertools.product([0.0, 1.0, 2.0], repeat=2):
            landing = [min(length, s + v) for s, v in zip(here, speeds, strict=True)]
            for k in range(2):
                if landing[k] < length or speeds[k] == max(0.0, length - here[k]):
                    continue
                lower = list(speeds)
                lower[k] = max(0.0, length - here[k])
                cost_high = spec.best_risk(params, list(here), list(speeds), z)
                cost_low = spec.best_risk(params, list(here), lower, z)
                assert spec.step(params, list(here), lower, z, [-1, -1])[0] == landing
                assert cost_low <= cost_high + 1e-12


def test_problem_size_carries_seconds_and_the_refusal_quotes_it():
    small = problem_size(load_scenario("M1", n_robots=2), 3, kernel="numba")
    assert 0 < small.seconds < 10 and small.kernel == "numba"
    sizes = [problem_size(load_scenario("M2", n_robots=n), 3, kernel="numba") for n in (3, 4, 5, 6)]
    assert all(a.seconds < b.seconds for a, b in itertools.pairwise(sizes))
    reference = problem_size(load_scenario("M2", n_robots=4), 3, kernel="numpy")
    assert reference.transitions == reference.states * 4**4  # every tuple
    assert reference.seconds > sizes[1].seconds
    with pytest.raises(ProblemTooLarge) as info:
        solve_lattice(load_scenario("M2", n_robots=7), (25.0, 45.0))
    message = str(info.value)
    assert "roughly" in message and "numba kernel" in message and "groups" in message
    with pytest.raises(CovermoveError, match="kernel"):
        solve_lattice(load_scenario("M1", n_robots=2), (25.0,), kernel="fortran")


def test_a_plan_that_drifts_off_a_long_decimal_lattice_fails_in_one_line():
    """vmax = 2.5 with K = 3 gives a step of 0.8333…: the rounded positions drift off the lattice and a robot stops
    just short of L, so the replayed cost differs from the solver's value; that is one CovermoveError naming the
    step, while K = 5 (step 0.5) plans and replays exactly."""
    scenario = load_scenario("M1").with_overrides(max_speed=2.5)
    with pytest.raises(CovermoveError, match="short decimal"):
        solve(scenario, "exact", speed_levels=3)
    plan = exact.plan(scenario, scenario.reference_positions, 5)
    replayed = replay(scenario, scenario.reference_positions, plan.speeds, plan.guards)
    assert abs(replayed.cost - plan.objective) <= 1e-9 * plan.objective


def test_a_long_solve_is_announced_in_one_line_before_it_starts(monkeypatch: pytest.MonkeyPatch) -> None:
    import covermove.solvers as solvers

    monkeypatch.setattr(solvers, "NOTICE_SECONDS", -1.0)  # every estimate counts as long
    said: list[str] = []
    result = solve("M1", "exact", notify=said.append, speed_levels=3)
    assert len(said) == 1 and said[0].startswith("M1 exact: ") and "transitions" in said[0], said
    assert result.cost == pytest.approx(solve("M1", "exact").cost)
    said.clear()
    solve("M1", "baseline", notify=said.append)  # no estimate up front: nothing is said
    assert said == []
    # a solve that is refused at once is not announced first
    with pytest.raises(ProblemTooLarge):
        solve(load_scenario("M1", n_robots=9), "exact", notify=said.append)
    assert said == []
    monkeypatch.setattr(solvers, "NOTICE_SECONDS", 1e9)
    solve("M1", "groups", notify=said.append)
    assert said == []


# --------------------------------------------------------------------------- which kernel runs, and stopping it


@pytest.mark.parametrize(
    ("preset", "robots", "levels", "expected"),
    [("M1", 2, 3, "numpy"), ("M2", 3, 3, "numpy"), ("M3", 3, 3, "numpy"), ("M1", 4, 3, "numba"), ("M2", 3, 6, "numba")],
)
def test_auto_runs_the_kernel_whose_estimate_is_lower(preset, robots, levels, expected):
    """``kernel="auto"`` (the default) is the faster of the two estimates, the compiled kernel's start-up
    included: the numpy sweep for the paper's small teams, the kernel from four robots or half-integer speeds."""
    scn = load_scenario(preset, n_robots=robots)
    sizes = {kernel: problem_size(scn, levels, kernel=kernel) for kernel in exact.KERNELS}
    assert min(sizes, key=lambda kernel: sizes[kernel].seconds) == expected
    assert sizes["numba"].seconds > exact.KERNEL_STARTUP_SECONDS
    assert exact.estimate(scn, levels).kernel == expected == problem_size(scn, levels).kernel
    assert exact.DEFAULT_KERNEL == "auto"


def test_the_details_say_which_kernel_ran_and_auto_gives_the_same_plan():
    scn = load_scenario("M2", n_robots=2)
    auto = solve(scn, "exact")
    assert auto.to_json()["details"]["kernel"] == "numpy"
    compiled = solve(scn, "exact", kernel="numba")
    assert compiled.details["kernel"] == "numba"
    assert np.array_equal(auto.trajectory.speeds, compiled.trajectory.speeds)
    assert auto.cost == pytest.approx(compiled.cost, abs=1e-9)
    with pytest.raises(CovermoveError, match="kernel must be one of auto, numba, numpy"):
        solve(scn, "exact", kernel="fortran")


def test_a_sweep_cut_into_many_calls_gives_the_same_solution(monkeypatch):
    """The compiled sweep runs in short calls so that Ctrl-C is acted on between them; cutting it anywhere, inside
    stages too, changes nothing."""
    from covermove.solvers import _kernels, lattice

    scn = load_scenario("M3", n_robots=3)
    z = scn.reference_positions
    whole = solve_lattice(scn, z, kernel="numba")
    calls = []
    original = _kernels.sweep
    monkeypatch.setattr(_kernels, "sweep", lambda *args: calls.append(args[3:5]) or original(*args))
    monkeypatch.setattr(lattice, "FIRST_CALL_STATES", 300)
    monkeypatch.setattr(lattice, "CALL_SECONDS", 0.0)  # every call takes FIRST_CALL_STATES states
    monkeypatch.setattr(lattice, "PARALLEL_SECONDS", 0.0)  # and the larger parts of its stages run on threads
    cut = solve_lattice(scn, z, kernel="numba")
    assert len(calls) == math.ceil(len(whole.value) / 300)
    assert [lo for lo, _ in calls[1:]] == [hi for _, hi in calls[:-1]]  # contiguous, every state once
    assert np.array_equal(cut.value, whole.value) and np.array_equal(cut.best_joint, whole.best_joint)
    assert cut.evaluated == whole.evaluated


def test_ctrl_c_stops_a_long_compiled_solve_within_seconds(tmp_path):
    """SIGINT during a solve estimated at a minute or more ends it within a few seconds: exit status 130 and the
    one-line message of ``covermove.cli.main`` (numba code cannot be interrupted; the sweep runs in short calls)."""
    import os
    import signal
    import subprocess
    import sys

    scn = load_scenario("M1", n_robots=5)
    assert exact.estimate(scn, kernel="numba").seconds > 30  # it would run for a long while
    exact.plan(load_scenario("M1", n_robots=2), (25.0,), kernel="numba")  # the kernel is compiled and cached
    proc = subprocess.Popen(
        [sys.executable, "-m", "covermove.cli", "solve", "M1", "--robots", "5", "--kernel", "numba"],
        cwd=tmp_path,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL),  # as in a terminal, even under `make &`
        env={**os.environ, "PYTHONUNBUFFERED": "1"},
    )
    notice = proc.stderr.readline()  # "M1 exact: … ; solving", printed just before the sweep starts
    assert notice.rstrip().endswith("solving"), notice
    time.sleep(3.0)  # inside the compiled sweep
    assert proc.poll() is None
    sent = time.perf_counter()
    proc.send_signal(signal.SIGINT)
    out, err = proc.communicate(timeout=60)
    assert time.perf_counter() - sent < 5.0
    assert proc.returncode == 130, err
    assert err == "covermove: interrupted (SIGINT)\n" and out == ""
