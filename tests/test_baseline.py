"""The paper's naive baseline (docs/model.md §6) and the full-speed reference, against independent expectations.

Independent references: hand arithmetic, and a brute force over every common-speed sequence written here in
plain Python, with the greedy guard rule re-implemented from docs/model.md §6 on the plain parameter dictionary and the
step cost from ``conftest.spec_step`` (the docs/model.md §1 formula, independent of ``covermove.route.cost``).
"""

from __future__ import annotations

import math
from functools import cache
from typing import Any

import numpy as np
import pytest

from covermove.route import cost
from covermove.route.scenario import load_scenario
from covermove.solvers import solve
from covermove.solvers.baseline import greedy_guards

BASE = {"route_length": 50, "n_robots": 1, "max_speed": 3.0, "time_penalty": 1.0, "guard_strength": 0.6}


def zone(adversary: dict[str, Any]) -> tuple[float, float]:
    z = adversary["position"]
    if "profile" in adversary:
        return z + adversary["profile"][0][0], z + adversary["profile"][-1][0]
    return z - adversary["left"], z + adversary["right"]


def greedy(spec: Any, adversaries: list[dict[str, Any]], s: float) -> int:
    """docs/model.md §6: the in-zone adversary with the highest risk at ``s`` (ties: lowest index), -1 outside all."""
    best, best_risk = -1, -math.inf
    for j, adversary in enumerate(adversaries):
        lo, hi = zone(adversary)
        if lo <= s <= hi:
            risk = spec.profile(adversary, adversary["position"], s)
            if risk > best_risk:
                best, best_risk = j, risk
    return best


def brute_force_common(spec: Any, params: dict[str, Any], levels: int | None = None) -> float:
    """Least cost over every common-speed sequence (greedy guards) that brings the team to ``L`` within
    ``max_steps`` steps."""
    top = {**BASE, **params}
    length, vmax, n = float(top["route_length"]), float(top["max_speed"]), int(top["n_robots"])
    k = int(vmax) if levels is None else levels
    lattice = [i * vmax / k for i in range(k + 1)]
    adversaries = params["adversaries"]
    z = [float(a["position"]) for a in adversaries]
    start = tuple(float(s) for s in top.get("start", [0.0] * n))

    @cache
    def value(state: tuple[float, ...], left: int) -> float:
        if all(s >= length for s in state):
            return 0.0
        if left == 0:
            return math.inf
        best = math.inf
        for v in lattice:
            nxt, _, _ = spec.step(params, list(state), [v] * n, z, [-1] * n)
            if tuple(nxt) == state:
                continue
            guards = [greedy(spec, adversaries, s) for s in nxt]
            _, risk, time_penalty = spec.step(params, list(state), [v] * n, z, guards)
            best = min(best, risk + time_penalty + value(tuple(nxt), left - 1))
        return best

    return value(start, int(top.get("max_steps", 100)))


def tiny(make_scenario: Any, adversaries: list[dict[str, Any]], **top: Any):
    return {**top, "adversaries": adversaries}, make_scenario(adversaries, **top)


# --------------------------------------------------------------------------- a case by hand

# L = 4, vmax = 2, two robots at 0, p = 0.25, β = 0.5; one adversary at 2 with left = right = 2, peak 4:
# zone [0, 4] (the whole route, closed), f(s) = 4 − 2|s − 2|: f(1) = 2, f(2) = 4, f(3) = 2, f(4) = 0.
# α(v) = 1 − 0.5·(2 − v)/2: α(1) = 0.75, α(2) = 1. Both robots share the position s' and both guard the
# adversary (always in its zone), so G = α², risk = 2·f(s')·α², time penalty 2·0.25 = 0.5 while s' < 4.
#   to 1 at v=1: 0.5 + 2·2·0.5625 = 2.75        to 2 at v=2: 0.5 + 2·4·1 = 8.5
#   to 2 at v=1: 0.5 + 2·4·0.5625 = 5.0         to 3 at v=2: 0.5 + 2·2·1 = 4.5
#   to 3 at v=1: 0.5 + 2·2·0.5625 = 2.75        to 4 (either speed, v=2 clipped from 3): 0
# Plans (shared positions):  0-2-4: 8.5   0-1-3-4: 2.75 + 4.5 = 7.25   0-1-2-4: 2.75 + 5.0 = 7.75
#                            0-2-3-4: 8.5 + 2.75 = 11.25   0-1-2-3-4: 2.75 + 5.0 + 2.75 = 10.5
# Optimum 7.25 via 0-1-3-4: risk 2.25 + 4 + 0 = 6.25, time 0.5 + 0.5 + 0 = 1.0; guards all 0 (4 is in the zone).
HAND = (
    [{"position": 2, "left": 2, "right": 2, "peak": 4}],
    {"route_length": 4, "max_speed": 2.0, "n_robots": 2, "time_penalty": 0.25, "guard_strength": 0.5},
)


def test_baseline_by_hand(make_scenario, spec):
    adversaries, top = HAND
    params, scn = tiny(make_scenario, adversaries, **top)
    result = solve(scn, "baseline")
    assert result.cost == pytest.approx(7.25, abs=1e-12)
    assert result.risk == pytest.approx(6.25, abs=1e-12)
    assert result.time_penalty == pytest.approx(1.0, abs=1e-12)
    assert result.steps == 3
    assert result.trajectory.robot_positions.tolist() == [[0, 0], [1, 1], [3, 3], [4, 4]]
    speeds = result.trajectory.speeds.tolist()
    assert speeds[:2] == [[1, 1], [2, 2]]
    assert speeds[2] in ([1, 1], [2, 2])  # from 3 either speed reaches 4 at the same cost
    assert result.trajectory.guards.tolist() == [[0, 0], [0, 0], [0, 0]]
    assert brute_force_common(spec, params) == pytest.approx(7.25, abs=1e-12)


# --------------------------------------------------------------------------- structure and optimality

TINY = {
    "L6-v2-n2": (
        [{"position": 3, "left": 2, "right": 2, "peak": 4}],
        {"route_length": 6, "max_speed": 2.0, "n_robots": 2},
    ),
    "L8-v2-n3-two-tie": (
        # f_0(4) = f_1(4) = 2: a robot at 4 guards adversary 0 (lowest index).
        [{"position": 3, "left": 3, "right": 3, "peak": 3}, {"position": 5, "left": 3, "right": 3, "peak": 3}],
        {"route_length": 8, "max_speed": 2.0, "n_robots": 3, "time_penalty": 0.2},
    ),
    "L8-v2-n2-power2+table": (
        [
            {"position": 3, "left": 3, "right": 2, "peak": 6, "power": 2.0},
            {"position": 5, "profile": [[-2, 0], [0, 4], [3, 1]]},
        ],
        {"route_length": 8, "max_speed": 2.0, "n_robots": 2, "time_penalty": 0.5, "guard_strength": 0.5},
    ),
    "L6-v2-dt0.5-start01": (
        [{"position": 3, "profile": [[-3, 0], [-1, 5], [2, 1]]}],
        {"route_length": 6, "max_speed": 2.0, "dt": 0.5, "n_robots": 2, "time_penalty": 0.5, "start": [0.0, 1.0]},
    ),
    "L8-v2-n2-horizon": (
        [{"position": 4, "left": 4, "right": 4, "peak": 10}],
        {
            "route_length": 8,
            "max_speed": 2.0,
            "n_robots": 2,
            "time_penalty": 0.1,
            "guard_strength": 0.9,
            "max_steps": 6,
        },
    ),
}


@pytest.mark.parametrize("key", list(TINY))
def test_baseline_equals_brute_force_over_common_speeds(make_scenario, spec, key):
    adversaries, top = TINY[key]
    params, scn = tiny(make_scenario, adversaries, **top)
    expected = brute_force_common(spec, params)
    result = solve(scn, "baseline")
    assert result.cost == pytest.approx(expected, abs=1e-9)
    assert result.trajectory.finished
    assert result.steps <= scn.max_steps
    speeds = result.trajectory.speeds
    assert np.all(speeds == speeds[:, :1])  # one common speed per step
    # The guards are the greedy ones at every post-move position.
    for t in range(result.steps):
        for k, s in enumerate(result.trajectory.robot_positions[t + 1]):
            assert result.trajectory.guards[t, k] == greedy(spec, adversaries, float(s)), (t, k, s)
    # The exact optimum over joint speeds and guards is never worse.
    assert solve(scn, "exact").cost <= result.cost + 1e-9


def test_baseline_half_integer_lattice_equals_brute_force(make_scenario, spec):
    adversaries, top = TINY["L8-v2-n2-power2+table"]
    params, scn = tiny(make_scenario, adversaries, **top)
    result = solve(scn, "baseline", speed_levels=4)
    assert result.cost == pytest.approx(brute_force_common(spec, params, levels=4), abs=1e-9)
    assert result.cost <= solve(scn, "baseline").cost + 1e-9


@pytest.mark.parametrize("preset", ["M1", "M2", "M3"])
def test_baseline_structure_and_above_exact_on_presets(preset):
    scn = load_scenario(preset, n_robots=2)
    result = solve(scn, "baseline")
    speeds = result.trajectory.speeds
    assert np.all(speeds == speeds[:, :1])
    assert set(np.unique(speeds)) <= {0.0, 1.0, 2.0, 3.0}
    assert result.trajectory.finished
    assert solve(scn, "exact").cost <= result.cost + 1e-9


def test_greedy_guards_on_the_m2_overlap(spec):
    # M2 at the reference: red z = 25, zone [10, 40]; blue z = 45, zone [30, 60]; f = 15 − |s − z|.
    expected = {
        5: -1,  # in no zone
        10: 0,  # red's near edge (f = 0), blue's zone not reached
        30: 0,  # red 10, blue 0 (its edge)
        33: 0,  # red 7 > blue 3
        35: 0,  # red 5 = blue 5: the tie goes to the lowest index
        36: 1,  # red 4 < blue 6
        40: 1,  # red 0 (its far edge) < blue 10
        45: 1,  # only blue
        60: 1,  # blue's far edge
        65: -1,
    }
    scn = load_scenario("M2")
    positions = np.array([list(expected)], dtype=np.float64)
    raw, in_zone = cost.risk_and_zones(scn, positions, np.array([[25.0, 45.0]]))
    assert greedy_guards(raw, in_zone)[0].tolist() == list(expected.values())
    red = {"position": 25, "left": 15, "right": 15, "peak": 15}
    blue = {"position": 45, "left": 15, "right": 15, "peak": 15}
    assert [greedy(spec, [red, blue], s) for s in expected] == list(expected.values())
    # And every step of the M2 baseline plan guards by that rule.
    result = solve(load_scenario("M2", n_robots=2), "baseline")
    for t in range(result.steps):
        for k, s in enumerate(result.trajectory.robot_positions[t + 1]):
            assert result.trajectory.guards[t, k] == greedy(spec, [red, blue], float(s))


# --------------------------------------------------------------------------- full speed


def test_full_speed_m1_three_robots_by_hand():
    # M1: L = 50, vmax = 3: positions 3, 6, …, 48, 50 (17 steps), all three robots together at α(3) = 1.
    # In the zone [13, 37]: s' = 15, 18, 21, 24, 27, 30, 33, 36 with f = 12 − |s − 25| = 2, 5, 8, 11, 10, 7, 4, 1
    # (sum 48): risk 3·48 = 144. Time penalty: 16 steps short of 50, three robots: 48.  J = 192.
    scn = load_scenario("M1", n_robots=3)
    result = solve(scn, "full-speed")
    assert result.steps == math.ceil(50 / 3) == 17
    assert np.all(result.trajectory.speeds == 3.0)
    assert result.risk == pytest.approx(144.0, abs=1e-9)
    assert result.time_penalty == pytest.approx(48.0, abs=1e-9)
    assert result.cost == pytest.approx(192.0, abs=1e-9)
    assert result.trajectory.finished


@pytest.mark.parametrize(
    ("top", "steps"),
    [
        ({"route_length": 7, "max_speed": 2.0, "n_robots": 2}, 4),  # ceil(7 / 2)
        ({"route_length": 6, "max_speed": 2.0, "dt": 0.5, "n_robots": 2}, 6),  # ceil(6 / 1)
        ({"route_length": 6, "max_speed": 2.0, "n_robots": 2, "start": [0.0, 3.0]}, 3),  # the farthest robot
    ],
)
def test_full_speed_steps(make_scenario, spec, top, steps):
    adversaries = [{"position": 3, "left": 2, "right": 2, "peak": 4}]
    params, scn = tiny(make_scenario, adversaries, **top)
    result = solve(scn, "full-speed")
    vmax = top["max_speed"]
    assert result.steps == steps
    assert np.all(result.trajectory.speeds == vmax)
    assert result.trajectory.finished
    # Cost by the model formula of docs/model.md §1 with the best guards of each step.
    n = top["n_robots"]
    state, total = [float(s) for s in top.get("start", [0.0] * n)], 0.0
    for _ in range(steps):
        nxt, _, time_penalty = spec.step(params, state, [vmax] * n, [3.0], [-1] * n)
        total += spec.best_risk(params, state, [vmax] * n, [3.0]) + time_penalty
        state = nxt
    assert result.cost == pytest.approx(total, abs=1e-9)
