"""``--method surrogate``: the waypoint decoder, and Optuna's GP sampler over it (small budgets, so fast)."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest

from covermove.errors import CovermoveError
from covermove.route.scenario import load_scenario
from covermove.route.trajectory import replay
from covermove.solvers import solve
from covermove.solvers.surrogate import Waypoints, decode, horizon_steps, waypoints

pytest.importorskip("optuna")

FULL_SPEED_M1 = 192.0  # 3 robots at the reference placement
EXACT_M1 = 111.92
BUDGET = 13
"""The full-speed trial, 10 random ones, then 2 from the Gaussian process (each GP trial takes seconds)."""


@pytest.fixture(scope="module")
def small():
    """``solve M1 --method surrogate --budget 13`` (3 robots, reference placement)."""
    return solve("M1", "surrogate", budget=BUDGET, seed=3)


def test_waypoints_are_the_start_and_the_zone_edges_inside_the_route():
    m1, m2, m3 = (load_scenario(name) for name in ("M1", "M2", "M3"))
    assert waypoints(m1, m1.reference_positions).points == ((0.0, 13.0, 37.0),) * 3
    assert waypoints(m2, m2.reference_positions).points == ((0.0, 10.0, 30.0, 40.0, 60.0),) * 3
    # M3: green's zone [10, 50] repeats red's near edge and ends at L, so neither adds a waypoint.
    assert waypoints(m3, m3.reference_positions).points == ((0.0, 10.0, 26.0, 34.0),) * 3
    later = load_scenario("M1", n_robots=2, start=[0, 20])
    assert waypoints(later, (25,)).points == ((0.0, 13.0, 37.0), (20.0, 37.0))


def test_decode_by_hand():
    """Robot 0 waits 2 steps, runs at 3 to 12, is cut to land on 13, waits 1, crosses at 2, runs at 3 to 50 (its
    last move trimmed to land on L); robot 1 runs at full speed and then stands at L at speed 0."""
    scenario = load_scenario("M1", n_robots=2)
    points = waypoints(scenario, (25,))
    speeds = decode(scenario, points, [[2, 1, 0], [0, 0, 0]], [[3, 2, 3], [3, 3, 3]], horizon=100)
    robot0 = [0, 0] + [3] * 4 + [1] + [0] + [2] * 12 + [3] * 4 + [1]
    robot1 = [3] * 16 + [2] + [0] * (len(robot0) - 17)
    np.testing.assert_array_equal(speeds, np.array([robot0, robot1]).T)
    trajectory = replay(scenario, (25,), speeds)
    assert trajectory.finished and trajectory.robot_positions[7, 0] == 13 and trajectory.robot_positions[20, 0] == 37


def test_decode_keeps_the_horizon():
    """A robot that would miss the horizon runs at full speed from the last step that still arrives in time."""
    scenario = load_scenario("M1", n_robots=1)
    points = Waypoints(((0.0,),))
    speeds = decode(scenario, points, [[10]], [[3.0]], horizon=20)
    np.testing.assert_array_equal(speeds[:, 0], [0] * 3 + [3] * 16 + [2])
    # A segment speed of 0 is a wait until the deadline, too: every decoded plan is a crossing.
    speeds = decode(scenario, points, [[0]], [[0.0]], horizon=18)
    assert len(speeds) == 18 and replay(scenario, (25,), speeds).finished


def test_horizon_is_checked():
    scenario = load_scenario("M1")
    assert horizon_steps(scenario, None) == 100 and horizon_steps(scenario, 17) == 17
    with pytest.raises(CovermoveError, match="shorter than the 17 steps"):
        solve("M1", "surrogate", horizon=16, budget=1)
    with pytest.raises(CovermoveError, match="exceeds max_steps = 100"):
        solve("M1", "surrogate", horizon=101, budget=1)


def test_a_small_budget_gives_a_crossing_between_the_optimum_and_full_speed(small):
    assert small.finished
    assert EXACT_M1 - 1e-9 <= small.cost <= FULL_SPEED_M1 + 1e-9
    again = replay(small.scenario, small.adversary_positions, small.trajectory.speeds)  # best guards per step
    assert again.cost == pytest.approx(small.cost, abs=1e-9)
    details = small.details
    assert details["trials"] == BUDGET and 0 <= details["best_trial"] < BUDGET
    assert details["bins"] == [[0.0, 13.0, 37.0]] * 3 and details["dimensions"] == 18


def test_deterministic_for_a_seed(small):
    again = solve("M1", "surrogate", budget=BUDGET, seed=3)
    np.testing.assert_array_equal(again.trajectory.speeds, small.trajectory.speeds)
    assert again.details["best_trial"] == small.details["best_trial"]


def test_budget_of_one_is_full_speed():
    result = solve("M1", "surrogate", budget=1)
    assert result.details["trials"] == 1 and result.cost == FULL_SPEED_M1


def test_time_limit_stops_the_study():
    result = solve("M1", "surrogate", budget=10_000, time_limit=1.5)
    assert 1 <= result.details["trials"] < 10_000 and result.solve_seconds < 15
    assert result.finished and result.cost <= FULL_SPEED_M1


def test_cli(tmp_path):
    def covermove(*args: str) -> subprocess.CompletedProcess[str]:
        return subprocess.run(
            [sys.executable, "-m", "covermove.cli", "solve", "M1", "--method", "surrogate", *args],
            cwd=tmp_path,
            capture_output=True,
            text=True,
            timeout=120,
        )

    out = covermove("--budget", "10", "--json")
    assert out.returncode == 0, out.stderr
    data = json.loads(out.stdout)
    assert data["method"] == "surrogate" and data["finished"] and data["details"]["trials"] == 10
    assert EXACT_M1 <= data["cost"] <= FULL_SPEED_M1
    out = covermove("--budget", "0")
    assert out.returncode == 2 and out.stderr.count("\n") == 1 and "budget" in out.stderr
