"""Replaying plans and simulating policies through the cost model (docs/model.md §1, §7–§8).

M1 at its reference: one adversary at z = 25, zone [13, 37], f(s) = 12 − |s − 25|; L = 50, vmax = 3,
β = 0.6, p = 1: α(0) = 0.4, α(1) = 0.6, α(3) = 1.
"""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from covermove.errors import CovermoveError, PlanError
from covermove.route import cost
from covermove.route.scenario import load_scenario
from covermove.route.trajectory import replay, simulate

# The docs/model.md §1 worked check: an optimal bounding overwatch for M1 with 2 robots, found by an exact dynamic
# programme over integer positions and speeds written independently of covermove. Rows: (speeds, guards).
# Step costs by hand (time penalty 2 while both robots are short of 50):
OVERWATCH_86 = [
    ((3, 3), (-1, -1)),  # t1  → (3, 3)     2
    ((3, 3), (-1, -1)),  # t2  → (6, 6)     2
    ((3, 3), (-1, -1)),  # t3  → (9, 9)     2
    ((3, 3), (-1, -1)),  # t4  → (12, 12)   2
    ((1, 3), (0, -1)),  # t5  → (13, 15)   A at the near edge, α(1) = 0.6: 0.6·f(15) = 0.6·2 = 1.2, + 2 = 3.2
    ((0, 3), (0, -1)),  # t6  → (13, 18)   0.4·f(18) = 0.4·5 = 2.0, + 2 = 4.0
    ((0, 3), (0, -1)),  # t7  → (13, 21)   0.4·8  = 3.2, + 2 = 5.2
    ((0, 3), (0, -1)),  # t8  → (13, 24)   0.4·11 = 4.4, + 2 = 6.4
    ((0, 3), (0, -1)),  # t9  → (13, 27)   0.4·10 = 4.0, + 2 = 6.0
    ((0, 3), (0, -1)),  # t10 → (13, 30)   0.4·7  = 2.8, + 2 = 4.8
    ((0, 3), (0, -1)),  # t11 → (13, 33)   0.4·4  = 1.6, + 2 = 3.6
    ((1, 3), (0, -1)),  # t12 → (14, 36)   0.6·(f(14) + f(36)) = 0.6·(1 + 1) = 1.2, + 2 = 3.2
    ((3, 1), (-1, 0)),  # t13 → (17, 37)   B at the far edge, α(1) = 0.6: 0.6·f(17) = 0.6·4 = 2.4, + 2 = 4.4
    ((3, 0), (-1, 0)),  # t14 → (20, 37)   0.4·7  = 2.8, + 2 = 4.8
    ((3, 0), (-1, 0)),  # t15 → (23, 37)   0.4·10 = 4.0, + 2 = 6.0
    ((3, 0), (-1, 0)),  # t16 → (26, 37)   0.4·11 = 4.4, + 2 = 6.4
    ((3, 0), (-1, 0)),  # t17 → (29, 37)   0.4·8  = 3.2, + 2 = 5.2
    ((3, 0), (-1, 0)),  # t18 → (32, 37)   0.4·5  = 2.0, + 2 = 4.0
    ((3, 0), (-1, 0)),  # t19 → (35, 37)   0.4·2  = 0.8, + 2 = 2.8
    ((3, 1), (-1, -1)),  # t20 → (38, 38)   outside the zone: 2
    ((3, 3), (-1, -1)),  # t21 → (41, 41)   2
    ((3, 3), (-1, -1)),  # t22 → (44, 44)   2
    ((3, 3), (-1, -1)),  # t23 → (47, 47)   2
    ((3, 3), (-1, -1)),  # t24 → (50, 50)   both finished: 0
]
# Risk 1.2 + 2.0 + 3.2 + 4.4 + 4.0 + 2.8 + 1.6 + 1.2 + 2.4 + 2.8 + 4.0 + 4.4 + 3.2 + 2.0 + 0.8 = 40;
# time penalty 23·2 = 46;  J = 86.0 in 24 steps, the optimum of docs/model.md §2.9.
OVERWATCH_86_STEP_COSTS = [2, 2, 2, 2, 3.2, 4.0, 5.2, 6.4, 6.0, 4.8, 3.6, 3.2, 4.4]
OVERWATCH_86_STEP_COSTS += [4.8, 6.0, 6.4, 5.2, 4.0, 2.8, 2, 2, 2, 2, 0]


def _plan(rows):
    return [list(v) for v, _ in rows], [list(g) for _, g in rows]


def test_spec_worked_check_optimal_overwatch_costs_86():
    scn = load_scenario("M1", n_robots=2)
    speeds, guards = _plan(OVERWATCH_86)
    traj = replay(scn, [25], speeds, guards)
    assert traj.steps == 24
    assert traj.finished
    assert traj.robot_positions[-1].tolist() == [50.0, 50.0]
    assert traj.robot_positions[13].tolist() == [17.0, 37.0]
    np.testing.assert_allclose(traj.step_cost, OVERWATCH_86_STEP_COSTS, atol=1e-12)
    assert traj.total_risk == pytest.approx(40.0, abs=1e-9)
    assert traj.total_time_penalty == pytest.approx(46.0, abs=1e-12)
    assert traj.cost == pytest.approx(86.0, abs=1e-9)
    # With the best guards of each step the plan costs the same, and positions=None means the reference z = 25.
    best = replay(scn, None, speeds)
    assert best.cost == pytest.approx(86.0, abs=1e-9)


def test_simple_bounding_overwatch_by_phases():
    scn = load_scenario("M1", n_robots=2)
    # Phase 1, both to the near edge: (3,3)×4 → (12,12), (1,1) → (13,13); f(13) = 0: 5 steps × 2 = 10.
    rows = [((3, 3), (-1, -1))] * 4 + [((1, 1), (-1, -1))]
    # Phase 2, A rests at 13 guarding (α = 0.4), B crosses to 37 at full speed: B at 16, 19, …, 37,
    # f = 3, 6, 9, 12, 9, 6, 3, 0 (sum 48): risk 0.4·48 = 19.2, time 8·2 = 16 → 35.2.
    rows += [((0, 3), (0, -1))] * 8
    # Phase 3, roles swap: B rests at 37 guarding, A crosses 13 → 37: again 35.2.
    rows += [((3, 0), (-1, 0))] * 8
    # Phase 4, both 37 → 50 outside the zone: 40, 43, 46, 49, 50: time 2·4 + 0 = 8.
    rows += [((3, 3), (-1, -1))] * 5
    speeds, guards = _plan(rows)
    traj = replay(scn, [25], speeds, guards)
    # J = 10 + 35.2 + 35.2 + 8 = 88.4 in 26 steps; risk 38.4, time penalty 50.
    assert traj.steps == 26
    assert traj.robot_positions[13].tolist() == [13.0, 37.0]
    assert traj.robot_positions[21].tolist() == [37.0, 37.0]
    assert traj.total_risk == pytest.approx(38.4, abs=1e-9)
    assert traj.total_time_penalty == pytest.approx(50.0, abs=1e-12)
    assert traj.cost == pytest.approx(88.4, abs=1e-9)


def test_full_speed_m1_by_hand():
    scn = load_scenario("M1")
    # Three robots at full speed (α = 1, guards worthless): 3, 6, …, 48, 50 in 17 steps. In [13, 37]:
    # 15, 18, 21, 24, 27, 30, 33, 36 with f = 2, 5, 8, 11, 10, 7, 4, 1 (sum 48) per robot: risk 3·48 = 144;
    # time 16 steps × 3 = 48 (the 17th ends at 50). J = 192.
    traj = replay(scn, None, [[3, 3, 3]] * 17)
    assert traj.cost == pytest.approx(192.0, abs=1e-9)
    assert traj.total_risk == pytest.approx(144.0, abs=1e-9)
    assert traj.finished


def test_trajectory_shapes_and_dict():
    scn = load_scenario("M1", n_robots=2)
    traj = replay(scn, [25], [[3, 3], [3, 0]], [[-1, -1], [-1, -1]])
    assert traj.robot_positions.shape == (3, 2)
    assert traj.speeds.shape == traj.guards.shape == (2, 2)
    assert traj.adversary_positions.shape == (2, 1)
    assert not traj.finished
    d = traj.to_dict()
    assert d == {"positions": [[0, 0], [3, 3], [6, 3]], "speeds": [[3, 3], [3, 0]], "guards": [[-1, -1], [-1, -1]]}
    assert all(type(x) is int for row in d["positions"] for x in row)


def test_replay_with_an_adversary_schedule():
    scn = load_scenario("M1", n_robots=1, start=[20])
    # Resting at 20, unguarded: z = 25 → f = 7, then z = 22 → f = 10; time 1 each: J = 19.
    traj = replay(scn, [[25], [22]], [[0], [0]], [[-1], [-1]])
    assert traj.cost == pytest.approx(19.0, abs=1e-12)
    assert traj.adversary_positions.tolist() == [[25.0], [22.0]]


def test_replay_of_an_empty_plan():
    traj = replay(load_scenario("M1"), None, [])
    assert traj.steps == 0 and traj.cost == 0.0 and traj.robot_positions.tolist() == [[0.0, 0.0, 0.0]]


def test_replay_clips_speeds_and_records_them():
    scn = load_scenario("M1", n_robots=1)
    traj = replay(scn, [25], [[5], [-1]])
    assert traj.speeds.tolist() == [[3.0], [0.0]]
    assert traj.robot_positions[:, 0].tolist() == [0.0, 3.0, 3.0]


def test_replay_rejects_bad_plans():
    scn = load_scenario("M1", n_robots=2)
    with pytest.raises(PlanError):  # goes on after both finished
        replay(scn, [25], [[3, 3]] * 18)
    with pytest.raises(PlanError):  # longer than max_steps
        replay(load_scenario("M1", n_robots=2, max_steps=5), [25], [[0, 0]] * 6)
    with pytest.raises(PlanError):  # guards and speeds of different lengths
        replay(scn, [25], [[3, 3]] * 3, [[0, 0]] * 2)
    with pytest.raises(PlanError):  # guard index out of range
        replay(scn, [25], [[3, 3]], [[1, 0]])
    with pytest.raises(PlanError):
        replay(scn, [25], [[np.nan, 3]])


@pytest.mark.parametrize("speeds", [[[3, 3, 3]], [[3, 3, 3], [3, 3, 3]]])
def test_replay_rejects_speeds_of_the_wrong_width(speeds):
    # Two robots: a row of three speeds does not fit; it must be a PlanError, neither a bare numpy ValueError
    # (one row of 3) nor silently re-cut into rows of two (two rows of 3 → three steps of [3, 3]).
    scn = load_scenario("M1", n_robots=2)
    with pytest.raises(PlanError):
        replay(scn, [25], speeds)


@pytest.mark.parametrize("steps", [1, 2, 3])
def test_replay_rejects_guards_of_the_wrong_width(steps):
    scn = load_scenario("M1", n_robots=2)
    with pytest.raises(PlanError):
        replay(scn, [25], [[3, 3]] * steps, [[0, 0, 0]] * steps)


def test_replay_rejects_wrong_adversary_positions():
    scn = load_scenario("M2", n_robots=2)
    with pytest.raises(CovermoveError, match="positions"):
        replay(scn, [25], [[3, 3]])


# --------------------------------------------------------------------------- replay = Σ cost.step


@st.composite
def plans(draw, instances):
    inst = draw(instances(max_batch=1))
    n = inst["scenario"].n_robots
    steps = draw(st.integers(1, 8))
    speed = st.one_of(st.integers(-1, 4).map(float), st.integers(-12, 16).map(lambda k: k / 4))
    inst["plan_speeds"] = [[draw(speed) for _ in range(n)] for _ in range(steps)]
    m = inst["scenario"].n_adversaries
    inst["plan_guards"] = [[draw(st.integers(-1, m - 1)) for _ in range(n)] for _ in range(steps)]
    return inst


@given(data=st.data())
def test_replay_reproduces_the_sum_of_steps(instances, spec, data):
    inst = data.draw(plans(instances))
    scn, params = inst["scenario"], inst["params"]
    z = inst["z"][0]
    for guards in (inst["plan_guards"], None):
        s = scn.start_positions
        total, spec_total, rows = 0.0, 0.0, 0
        for t, v in enumerate(inst["plan_speeds"]):
            if np.all(s >= scn.route_length):
                break
            g = None if guards is None else np.array([guards[t]])
            out = cost.step(scn, s[None], np.array([v]), np.array([z]), g)
            used = out.guards[0].tolist()
            nxt, risk, time_penalty = spec.step(params, s.tolist(), v, z, used)
            assert out.next_positions[0].tolist() == nxt
            spec_total += risk + time_penalty
            total += float(out.cost[0])
            s = out.next_positions[0]
            rows += 1
        plan_guards = None if guards is None else guards[:rows]
        traj = replay(scn, z, inst["plan_speeds"][:rows], plan_guards)
        assert traj.steps == rows
        assert traj.cost == pytest.approx(total, abs=1e-9)
        assert traj.cost == pytest.approx(spec_total, abs=1e-9)
        assert traj.robot_positions[-1].tolist() == s.tolist()


# --------------------------------------------------------------------------- simulate


@pytest.mark.parametrize("preset", ["M1", "M2", "M3"])
def test_simulate_full_speed_equals_replay(preset):
    scn = load_scenario(preset)
    n = scn.n_robots

    def full_speed(s, z, t):
        return np.full(n, scn.max_speed), None

    sim = simulate(scn, full_speed)
    steps = int(np.ceil(scn.route_length / scn.max_speed))
    assert sim.steps == steps and sim.finished
    rep = replay(scn, None, [[scn.max_speed] * n] * steps)
    np.testing.assert_array_equal(sim.robot_positions, rep.robot_positions)
    np.testing.assert_array_equal(sim.speeds, rep.speeds)
    np.testing.assert_array_equal(sim.guards, rep.guards)
    np.testing.assert_allclose(sim.step_cost, rep.step_cost, atol=1e-12)
    assert sim.cost == pytest.approx(rep.cost, abs=1e-12)


def test_simulate_m1_full_speed_by_hand():
    sim = simulate(load_scenario("M1"), lambda s, z, t: (np.full(3, 3.0), None))
    assert sim.cost == pytest.approx(192.0, abs=1e-9)  # see test_full_speed_m1_by_hand


def test_simulate_follows_the_policy_guards_and_horizon():
    scn = load_scenario("M1", n_robots=2)
    speeds, guards = _plan(OVERWATCH_86)

    def overwatch(s, z, t):
        assert z.tolist() == [25.0]
        return np.array(speeds[t], float), np.array(guards[t])

    sim = simulate(scn, overwatch, [25])
    assert sim.steps == 24
    assert sim.guards.tolist() == guards
    assert sim.cost == pytest.approx(86.0, abs=1e-9)
    short = simulate(scn, overwatch, [25], max_steps=5)
    assert short.steps == 5 and not short.finished
    # 8 + 3.2 (see OVERWATCH_86).
    assert short.cost == pytest.approx(11.2, abs=1e-12)


def test_unfinished_results_have_no_cost():
    """SolveResult.cost is None for an unfinished episode; its accumulated cost and final positions are kept."""
    from covermove.solvers import SolveResult

    m1 = load_scenario("M1")
    trajectory = replay(m1, [25], [[3, 3, 3]] * 2)
    result = SolveResult("plan", m1, (25.0,), trajectory, 0.0)
    assert result.cost is None and result.accumulated_cost == pytest.approx(6.0)
    data = result.to_json()
    assert data["cost"] is None and data["robot_final_positions"] == [6.0, 6.0, 6.0]
