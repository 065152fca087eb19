"""The MINLP method (``--method minlp``): SCIP on the open-loop model of docs/model.md §1 over a horizon.

On tiny instances whose continuous optimum lies on a speed lattice, SCIP proves the lattice optimum; its dual
bound never exceeds the exact optimum; the model's objective at a plan is the plan's replayed cost; the time
limit holds; the command line takes the method's options.
"""

from __future__ import annotations

import json
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np
import pytest

pytest.importorskip("pyscipopt")

from covermove.errors import CovermoveError
from covermove.route.scenario import load_scenario
from covermove.route.trajectory import replay
from covermove.solvers import minlp, solve

COVERMOVE = Path(sys.executable).with_name("covermove")
M1_OPTIMUM = 111.92  # docs/model.md §2.7: M1, 3 robots, integer speeds

TRIANGLE = {"position": 3, "left": 2, "right": 2, "peak": 4}
# id → (adversaries, top-level parameters, speed levels of the lattice that holds the continuous optimum)
TINY: dict[str, tuple[list[dict[str, Any]], dict[str, Any], int | None]] = {
    "triangle": ([TRIANGLE], {"route_length": 6, "max_speed": 2.0, "n_robots": 2}, None),
    # Zones [0, 4] and [2, 6] overlap on [2, 4]; the optimum moves at speeds 1/3 and 5/3 (6 speed intervals).
    "two-overlapping": (
        [{"position": 2, "left": 2, "right": 2, "peak": 4}, {"position": 4, "left": 2, "right": 2, "peak": 4}],
        {"route_length": 6, "max_speed": 2.0, "n_robots": 2},
        6,
    ),
    # Zone [2, 6] ends at L with f(L) = 2: the arriving robots pay it until the last one is in.
    "table-end-at-L": (
        [{"position": 4, "profile": [[-2, 0], [0, 4], [2, 2]]}],
        {"route_length": 6, "max_speed": 2.0, "n_robots": 2},
        None,
    ),
    "table-asymmetric": (
        [{"position": 3, "profile": [[-2, 0], [-1, 5], [2, 0]]}],
        {"route_length": 6, "max_speed": 2.0, "n_robots": 2},
        None,
    ),
}


@pytest.mark.parametrize("key", list(TINY))
def test_minlp_proves_the_lattice_optimum_on_tiny_instances(make_scenario, key):
    adversaries, top, levels = TINY[key]
    scenario = make_scenario(adversaries, **top)
    exact = solve(scenario, "exact", **({} if levels is None else {"speed_levels": levels}))
    result = solve(scenario, "minlp", time_limit=60.0, warm_start="none", horizon=exact.steps)
    assert result.details["status"] == "optimal"
    assert result.finished
    assert result.cost == pytest.approx(exact.cost, abs=1e-6)
    assert result.details["scip_objective"] == pytest.approx(exact.cost, abs=1e-5)
    # SCIP proves the optimum over the crossings of at most T steps; a longer crossing's robots pay the time
    # penalty on T steps (the last one) and on 2 steps each (the others: L = 6 needs 3 steps at vmax·dt = 2), so
    # the bound over every crossing is the smaller of the two.
    assert result.details["scip_dual_bound"] == pytest.approx(exact.cost, abs=1e-5)
    longer = scenario.dt * scenario.time_penalty * (exact.steps + (scenario.n_robots - 1) * 2)
    assert result.lower_bound == pytest.approx(min(exact.cost, longer), abs=1e-5)
    assert result.gap == pytest.approx((result.cost - result.lower_bound) / result.cost, abs=1e-6)


def test_model_objective_at_a_plan_is_its_replayed_cost(make_scenario):
    """Hand-check: the model's objective at the exact plan (padded to the horizon) is the plan's replay."""
    m1 = load_scenario("M1")
    z = m1.reference_positions
    exact = solve(m1, "exact")
    model, handles = minlp.build_model(m1, z, 32)
    trajectory = exact.trajectory
    values = minlp.solution_values(m1, z, handles, trajectory.speeds, trajectory.guards)
    assert minlp.objective_value(handles, values) == pytest.approx(trajectory.cost, abs=1e-9)
    assert trajectory.cost == pytest.approx(M1_OPTIMUM, abs=1e-9)
    sol = model.createSol()
    for var in model.getVars():
        model.setSolVal(sol, var, values[var.name])
    assert model.checkSol(sol, printreason=False, original=True)
    # A table profile with risk at L (step binaries switch it off once every robot is in), padded by 3 steps.
    adversaries, top, _ = TINY["table-end-at-L"]
    scenario = make_scenario(adversaries, **top)
    z = scenario.reference_positions
    plan = solve(scenario, "exact").trajectory
    model, handles = minlp.build_model(scenario, z, plan.steps + 3)
    assert handles.active, "f(L) > 0: the model needs its step binaries"
    values = minlp.solution_values(scenario, z, handles, plan.speeds, plan.guards)
    assert minlp.objective_value(handles, values) == pytest.approx(plan.cost, abs=1e-9)
    again = replay(scenario, z, plan.speeds, plan.guards)
    assert again.cost == pytest.approx(plan.cost, abs=1e-12)


def test_build_model_is_pure():
    """Same inputs, same model; nothing is solved and the scenario is untouched."""
    m1 = load_scenario("M1")
    sizes = []
    for _ in range(2):
        model, handles = minlp.build_model(m1, m1.reference_positions, 28)
        assert model.getStatus() == "unknown" and model.getNSols() == 0
        sizes.append((model.getNVars(), model.getNBinVars(), model.getNConss(), handles.counts()))
    assert sizes[0] == sizes[1]
    assert m1 == load_scenario("M1")
    # M1: 4 route segments (cut at 13, 25, 37); reach bounds leave fewer binaries than 28 × 3 × 4.
    assert sizes[0][3]["route_segments"] == 4 and sizes[0][3]["segment_binaries"] < 28 * 3 * 4


def test_time_limit_is_respected_and_the_plan_is_replayed():
    m1 = load_scenario("M1")
    start = time.perf_counter()
    result = solve(m1, "minlp", time_limit=2.0)
    wall = time.perf_counter() - start
    assert wall < 2.0 + 8.0  # SCIP stops at its limit; replay and start-up are the rest
    assert result.finished
    trajectory = result.trajectory
    assert result.cost == pytest.approx(replay(m1, None, trajectory.speeds, trajectory.guards).cost, abs=1e-12)
    assert result.lower_bound is not None and result.lower_bound <= M1_OPTIMUM + 1e-6
    assert result.details["status"] in ("timelimit", "optimal")
    assert result.cost <= result.details["warm_start_cost"] + 1e-9  # never worse than the baseline it started from
    assert not np.all(trajectory.robot_positions[-2] >= m1.route_length)  # trimmed: no step after all finished


def test_warm_start_from_exact_is_never_lost():
    m1 = load_scenario("M1")
    result = solve(m1, "minlp", time_limit=3.0, warm_start="exact", horizon=28)
    details = result.details
    assert details["warm_start_feasible"] and details["warm_start_objective"] == pytest.approx(M1_OPTIMUM, abs=1e-9)
    assert result.cost <= M1_OPTIMUM + 1e-6
    assert result.lower_bound is not None and result.lower_bound <= result.cost


@pytest.mark.slow
def test_short_horizon_and_bad_input():
    m1 = load_scenario("M1")
    # 17 steps is the fastest crossing (51 ≥ 50 at full speed); the baseline's 21 steps do not fit. The one unit
    # of slack lets a robot slow down inside the zone and guard, which full speed cannot.
    result = solve(m1, "minlp", time_limit=5.0, horizon=17)
    assert result.finished and result.steps == 17
    assert result.cost < solve(m1, "full-speed").cost - 1.0
    assert "not given to SCIP" in result.details["warm_start_note"]
    # SCIP's bound holds for crossings of at most 17 steps only (it lies above the certified optimum 111.92); the
    # lower bound is the least time penalty of a longer crossing: 18+ steps for the last robot (17 paid), 17+ for
    # each other one (16 paid each): 17 + 16 + 16 = 49.
    assert result.details["scip_dual_bound"] > M1_OPTIMUM
    assert result.lower_bound == pytest.approx(49.0) and result.lower_bound <= M1_OPTIMUM
    assert result.gap == pytest.approx((result.cost - 49.0) / result.cost)
    assert "longer than the horizon" in result.details["bound_over"]
    with pytest.raises(CovermoveError, match="shorter than the fastest crossing"):
        solve(m1, "minlp", horizon=16)
    with pytest.raises(CovermoveError, match="exceeds max_steps"):
        solve(m1, "minlp", horizon=101)
    with pytest.raises(CovermoveError, match="forward speeds only"):
        minlp.build_model(m1.with_overrides(allow_reverse=True), m1.reference_positions, 30)
    with pytest.raises(CovermoveError, match="warm_start must be one of"):
        solve(m1, "minlp", warm_start="full-speed")


def test_cli_solve_with_minlp():
    proc = subprocess.run(
        [str(COVERMOVE), "solve", "M1", "--method", "minlp", "--time-limit", "3", "--json"],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert proc.returncode == 0, proc.stderr
    data = json.loads(proc.stdout)
    assert data["method"] == "minlp" and data["finished"] and data["cost"] is not None
    assert data["lower_bound"] <= M1_OPTIMUM + 1e-6 and data["details"]["horizon"] >= 28
    proc = subprocess.run(
        [str(COVERMOVE), "solve", "M1", "--method", "minlp", "--warm-start", "bogus"],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert proc.returncode == 2 and proc.stderr.count("\n") == 1 and "--warm-start" in proc.stderr


def test_longer_crossing_bound_by_hand(make_scenario):
    m1 = load_scenario("M1")  # L = 50, vmax·dt = 3: each robot needs 17 steps, 16 of them short of L
    assert minlp.longer_crossing_bound(m1, 17) == 17 + 16 + 16
    assert minlp.longer_crossing_bound(m1, 40) == 40 + 32
    assert minlp.longer_crossing_bound(m1, 100) == float("inf")  # max_steps: no crossing is longer
    # dt = 0.5, p = 2: dt·p = 1 per robot-step; robots start at 0 and 5 of L = 6 with reach 1 (waits 5 and 0).
    tiny = make_scenario([TRIANGLE], route_length=6, max_speed=2.0, n_robots=2, dt=0.5, time_penalty=2.0,
                         start=[0, 5], max_steps=20)  # fmt: skip
    assert minlp.longer_crossing_bound(tiny, 6) == 6 + 0
    bound, why = minlp.crossing_bound(tiny, 6, dual=10.0, plan_cost=12.0)
    assert bound == 6.0 and "longer than the horizon" in why
    bound, why = minlp.crossing_bound(tiny, 6, dual=4.0, plan_cost=12.0)
    assert bound == 4.0 and why.startswith("every crossing: SCIP's bound 4")


def test_time_limit_above_scips_maximum_is_refused_in_one_line():
    for limit in ("1e21", "1e300"):
        proc = subprocess.run(
            [sys.executable, "-m", "covermove.cli", "solve", "M1", "--method", "minlp", "--time-limit", limit],
            capture_output=True,
            text=True,
            timeout=60,
        )
        assert proc.returncode == 2 and proc.stderr.count("\n") == 1, proc.stderr
        assert "(0, 1e+20]" in proc.stderr and "Traceback" not in proc.stderr
    with pytest.raises(CovermoveError, match=r"\(0, 1e\+20\]"):
        solve(load_scenario("M1"), "minlp", time_limit=1e21)
