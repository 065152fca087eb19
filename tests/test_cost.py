"""The batched cost model (docs/model.md §1) against hand-computed values and a brute-force oracle.

Unless a test says otherwise: L = 50, vmax = 3, β = 0.6, p = 1, dt = 1, η = 1, so the guard factor is
α(v) = 1 − 0.6·(3 − |v|)/3:  α(0) = 0.4, α(1) = 0.6, α(1.5) = 0.7, α(2) = 0.8, α(3) = 1.
RED is the M1 adversary at z = 25: zone [13, 37], f(s) = 12 − |s − 25|.
"""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from covermove.errors import PlanError
from covermove.route import cost
from covermove.route.scenario import load_scenario

RED = {"position": 25, "left": 12, "right": 12, "peak": 12}
# Table adversary at 45: zone [35, 50] ending at L = 50 with f(50) = 4 > 0; f(45) = 10, f(40) = 5.
END_TABLE = {"position": 45, "profile": [[-10, 0], [0, 10], [5, 4]]}


def step1(scenario, start, speeds, z, guards=None):
    """One world through the batched step (batch of 1)."""
    g = None if guards is None else np.array([guards])
    return cost.step(scenario, np.array([start], float), np.array([speeds], float), np.array([z], float), g)


def check(out, risk, time_penalty):
    assert out.risk[0] == pytest.approx(risk, abs=1e-12)
    assert out.time_penalty[0] == pytest.approx(time_penalty, abs=1e-12)
    assert out.cost[0] == pytest.approx(risk + time_penalty, abs=1e-12)


# --------------------------------------------------------------------------- guards


def test_two_guards_stack_multiplicatively(make_scenario):
    scn = make_scenario([RED], n_robots=2)
    # Both at rest at 20 and 30 (f = 7 each), both guard: G = 0.4·0.4 = 0.16; risk 0.16·(7 + 7) = 2.24; p·2 = 2.
    check(step1(scn, [20, 30], [0, 0], [25], [0, 0]), 2.24, 2.0)
    # Arriving at 20 and 30 at speeds 1 and 2: G = 0.6·0.8 = 0.48; risk 0.48·14 = 6.72.
    check(step1(scn, [19, 28], [1, 2], [25], [0, 0]), 6.72, 2.0)
    # One guard only: G = 0.4; risk 0.4·14 = 5.6.  No guard: 14.
    check(step1(scn, [20, 30], [0, 0], [25], [0, -1]), 5.6, 2.0)
    check(step1(scn, [20, 30], [0, 0], [25], [-1, 0]), 5.6, 2.0)
    check(step1(scn, [20, 30], [0, 0], [25], [-1, -1]), 14.0, 2.0)


def test_three_guards_stack(make_scenario):
    scn = make_scenario([RED], n_robots=3)
    # At 25, 25, 37 (f = 12, 12, 0) at speeds 0, 1, 2: G = 0.4·0.6·0.8 = 0.192; risk 0.192·24 = 4.608.
    check(step1(scn, [25, 24, 35], [0, 1, 2], [25], [0, 0, 0]), 4.608, 3.0)


def test_own_guard_discounts_own_risk(make_scenario):
    scn = make_scenario([RED])
    check(step1(scn, [20], [0], [25], [0]), 0.4 * 7, 1.0)  # 2.8
    check(step1(scn, [20], [0], [25], [-1]), 7.0, 1.0)
    # 22 → 23 at speed 1: f(23) = 10, α = 0.6: 6.0.
    check(step1(scn, [22], [1], [25], [0]), 6.0, 1.0)
    # Full speed: α = 1, the guard is worthless: f(28) = 9.
    check(step1(scn, [25], [3], [25], [0]), 9.0, 1.0)


def test_guard_outside_its_zone_has_no_effect(make_scenario):
    # M2-like: red z = 25 on [10, 40], blue z = 45 on [30, 60], f = 15 − |s − z|, L = 70.
    red = {"position": 25, "left": 15, "right": 15, "peak": 15}
    blue = {"position": 45, "left": 15, "right": 15, "peak": 15}
    scn = make_scenario([red, blue], route_length=70, n_robots=2)
    # Robot 0 at 20 guards blue but is only in red's zone: no effect. Robot 1 at 50 (blue only, f = 10).
    # risk = f_red(20) + f_blue(50) = 10 + 10 = 20.
    check(step1(scn, [20, 50], [0, 0], [25, 45], [1, -1]), 20.0, 2.0)
    # Robot 1 guards blue instead: G_blue = 0.4; risk = 10 + 0.4·10 = 14.
    check(step1(scn, [20, 50], [0, 0], [25, 45], [1, 1]), 14.0, 2.0)


def test_two_adversaries_split_guards(make_scenario):
    red = {"position": 25, "left": 15, "right": 15, "peak": 15}
    blue = {"position": 45, "left": 15, "right": 15, "peak": 15}
    scn = make_scenario([red, blue], route_length=70, n_robots=2)
    # Both at rest at 35, in both zones: f_red = f_blue = 5 for each robot, unguarded risk 2·(5 + 5) = 20.
    # Guards (0, 1): G_red = G_blue = 0.4: 2·(0.4·5 + 0.4·5) = 8.0.
    check(step1(scn, [35, 35], [0, 0], [25, 45], [0, 1]), 8.0, 2.0)
    # Guards (0, 0): G_red = 0.16, G_blue = 1: 2·(0.16·5 + 5) = 11.6.
    check(step1(scn, [35, 35], [0, 0], [25, 45], [0, 0]), 11.6, 2.0)
    # Best guards split: 8.0.
    best = step1(scn, [35, 35], [0, 0], [25, 45])
    check(best, 8.0, 2.0)
    assert sorted(best.guards[0].tolist()) == [0, 1]


def test_no_guard_minus_one_and_best_guards_of_nobody_in_zone(make_scenario):
    scn = make_scenario([RED], n_robots=2)
    out = step1(scn, [0, 40], [3, 3], [25])  # ends at 3 and 43, both outside [13, 37]
    check(out, 0.0, 2.0)
    assert out.guards[0].tolist() == [-1, -1]


@pytest.mark.parametrize("bad", [[1], [-2], [7], [0.5], [float("nan")]])
def test_invalid_guard_raises(make_scenario, bad):
    scn = make_scenario([RED])
    with pytest.raises(PlanError):
        step1(scn, [20], [0], [25], bad)


# --------------------------------------------------------------------------- finished robots and L


def test_finished_robot_guards_at_end_of_zone(make_scenario):
    scn = make_scenario([END_TABLE], n_robots=2)
    # Robot 0 finished at 50 (f = 4), robot 1 at 45 (f = 10); robot 0 commands speed 0 and guards: G = 0.4.
    # risk = 0.4·(4 + 10) = 5.6; only robot 1 pays the time penalty: 1.
    out = step1(scn, [50, 45], [0, 0], [45], [0, -1])
    check(out, 5.6, 1.0)
    assert out.next_positions[0].tolist() == [50.0, 45.0]
    # Commanded speed 1.5 sets α = 0.7: 0.7·14 = 9.8.  Speed 3: α = 1: 14.  No guard: 14.
    check(step1(scn, [50, 45], [1.5, 0], [45], [0, -1]), 9.8, 1.0)
    check(step1(scn, [50, 45], [3, 0], [45], [0, -1]), 14.0, 1.0)
    check(step1(scn, [50, 45], [0, 0], [45], [-1, -1]), 14.0, 1.0)


def test_finished_robot_alone_still_carries_risk(make_scenario):
    scn = make_scenario([END_TABLE])
    # f(50) = 4 > 0: guarding at rest 0.4·4 = 1.6, no time penalty.
    check(step1(scn, [50], [0], [45], [0]), 1.6, 0.0)
    check(step1(scn, [50], [0], [45], [-1]), 4.0, 0.0)


def test_finished_robot_at_triangle_zone_edge(make_scenario):
    # Triangle at 38 with right 12: zone [26, 50]; f(50) = 0 but the finished robot can still guard.
    scn = make_scenario([{"position": 38, "left": 12, "right": 12, "peak": 12}], n_robots=2)
    # Robot 1 at 38 (f = 12) guarded by robot 0 at 50: 0.4·12 = 4.8.
    check(step1(scn, [50, 38], [0, 0], [38], [0, -1]), 4.8, 1.0)


def test_clip_at_route_end(make_scenario):
    scn = make_scenario([RED], n_robots=2)
    # 48 + 3 = 51 → 50: finished, no time penalty; 0 + 3 = 3 pays 1.  Nobody in [13, 37].
    out = step1(scn, [48, 0], [3, 3], [25])
    assert out.next_positions[0].tolist() == [50.0, 3.0]
    check(out, 0.0, 1.0)
    out = step1(scn, [47, 0], [3, 3], [25])
    assert out.next_positions[0].tolist() == [50.0, 3.0]
    check(out, 0.0, 1.0)


# --------------------------------------------------------------------------- zone boundaries


def test_closed_zone_boundaries(make_scenario):
    scn = make_scenario([RED], n_robots=2)
    # Robot 0 exactly at z − left = 13: in the zone, f = 0, its guard counts: 0.4·f(25) = 4.8.
    check(step1(scn, [13, 25], [0, 0], [25], [0, -1]), 4.8, 2.0)
    # Exactly at z + right = 37: same.
    check(step1(scn, [37, 25], [0, 0], [25], [0, -1]), 4.8, 2.0)
    # Just outside (12, 12.75, 37.25, 38): the guard is void, risk f(25) = 12.
    for outside in (12.0, 12.75, 37.25, 38.0):
        check(step1(scn, [outside, 25], [0, 0], [25], [0, -1]), 12.0, 2.0)
    # Landing on 13 from 11.5 at speed 1.5: α = 0.7: 0.7·12 = 8.4.
    check(step1(scn, [11.5, 25], [1.5, 0], [25], [0, -1]), 8.4, 2.0)


def test_best_guards_use_the_zone_edge(make_scenario):
    scn = make_scenario([RED], n_robots=2)
    # Both at rest, at 13 and 25: both guard: G = 0.16; risk 0.16·12 = 1.92.
    out = step1(scn, [13, 25], [0, 0], [25])
    check(out, 1.92, 2.0)
    assert out.guards[0].tolist() == [0, 0]


def test_risk_is_zero_at_the_edges_and_outside(make_scenario):
    scn = make_scenario([RED], n_robots=4)
    check(step1(scn, [13, 37, 12.5, 40], [0, 0, 0, 0], [25], [-1] * 4), 0.0, 4.0)


# --------------------------------------------------------------------------- profiles


def test_power_profile(make_scenario):
    # power 2, left 12, right 6, peak 12 at 25: zone [13, 31]; f = 12·(1 − d/half)².
    adversary = {"position": 25, "left": 12, "right": 6, "peak": 12, "power": 2.0}
    scn = make_scenario([adversary], n_robots=4)
    # f(16) = 12·(1 − 9/12)² = 0.75; f(25) = 12; f(28) = 12·(1 − 3/6)² = 3; f(31) = 0. Sum 15.75.
    check(step1(scn, [16, 25, 28, 31], [0] * 4, [25], [-1] * 4), 15.75, 4.0)
    # f(19) = 12·(1 − 6/12)² = 3; f(32) = 0 (outside).
    check(step1(scn, [19, 32, 0, 0], [0] * 4, [25], [-1] * 4), 3.0, 4.0)


def test_power_half_profile(make_scenario):
    adversary = {"position": 25, "left": 12, "right": 12, "peak": 12, "power": 0.5}
    scn = make_scenario([adversary], n_robots=3)
    # f(16) = 12·sqrt(1 − 9/12) = 12·0.5 = 6; f(34) = 6; f(13) = 0. Sum 12.
    check(step1(scn, [16, 34, 13], [0] * 3, [25], [-1] * 3), 12.0, 3.0)


def test_table_profile_interpolates(make_scenario):
    # Points (−10, 0), (0, 10), (5, 4) at z = 25: zone [15, 30].
    adversary = {"position": 25, "profile": [[-10, 0], [0, 10], [5, 4]]}
    scn = make_scenario([adversary], n_robots=4)
    # f(15) = 0, f(20) = 5, f(25) = 10, f(27) = 10 − 6·2/5 = 7.6. Sum 22.6.
    check(step1(scn, [15, 20, 25, 27], [0] * 4, [25], [-1] * 4), 22.6, 4.0)
    # f(30) = 4 at the last offset; f(30.5) = 0 and f(14.5) = 0 outside.
    check(step1(scn, [30, 30.5, 14.5, 0], [0] * 4, [25], [-1] * 4), 4.0, 4.0)


def test_table_zone_is_first_to_last_offset(make_scenario):
    adversary = {"position": 25, "profile": [[-10, 0], [0, 10], [5, 4]]}
    scn = make_scenario([adversary], n_robots=2)
    # Robot 0 at 30 (last offset, f = 4) guards, robot 1 at 27 (f = 7.6): 0.4·(4 + 7.6) = 4.64.
    check(step1(scn, [30, 27], [0, 0], [25], [0, -1]), 4.64, 2.0)
    # Robot 0 at 15 (first offset, f = 0) guards: 0.4·7.6 = 3.04.
    check(step1(scn, [15, 27], [0, 0], [25], [0, -1]), 3.04, 2.0)
    # Robot 0 at 31 or 14: outside, its guard is void: 7.6.
    check(step1(scn, [31, 27], [0, 0], [25], [0, -1]), 7.6, 2.0)
    check(step1(scn, [14, 27], [0, 0], [25], [0, -1]), 7.6, 2.0)


def test_flat_table_is_positive_on_its_closed_edges(make_scenario):
    adversary = {"position": 25, "profile": [[-5, 2], [5, 2]]}  # f = 2 on [20, 30]
    scn = make_scenario([adversary], n_robots=4)
    check(step1(scn, [20, 30, 19.75, 30.25], [0] * 4, [25], [-1] * 4), 4.0, 4.0)


def test_risk_scale_scales_every_profile(make_scenario):
    scn = make_scenario([RED], risk_scale=2.0)
    check(step1(scn, [20], [0], [25], [-1]), 14.0, 1.0)  # 2·7
    check(step1(scn, [20], [0], [25], [0]), 5.6, 1.0)  # 0.4·2·7


# --------------------------------------------------------------------------- speeds


def test_speeds_clipped_to_zero_and_vmax_by_default(make_scenario):
    scn = make_scenario([RED], n_robots=3)
    out = step1(scn, [0, 26, 5], [10, -1, 3], [25], [-1, 0, -1])
    # 10 → 3: 0 → 3; −1 → 0: stays at 26 (f = 11) with α(0) = 0.4: 4.4; 5 → 8.
    assert out.next_positions[0].tolist() == [3.0, 26.0, 8.0]
    check(out, 4.4, 3.0)


def test_reverse_speeds(make_scenario):
    scn = make_scenario([RED], n_robots=1, allow_reverse=True)
    # 26 − 1 = 25: f = 12, α(|−1|) = 0.6: 7.2.
    out = step1(scn, [26], [-1], [25], [0])
    assert out.next_positions[0].tolist() == [25.0]
    check(out, 7.2, 1.0)
    # −5 is clipped to −3: 30 → 27, f = 10, α(3) = 1: 10.
    out = step1(scn, [30], [-5], [25], [0])
    assert out.next_positions[0].tolist() == [27.0]
    check(out, 10.0, 1.0)
    # 2 − 3 = −1 → clipped at 0.
    out = step1(scn, [2], [-3], [25], [-1])
    assert out.next_positions[0].tolist() == [0.0]
    check(out, 0.0, 1.0)
    # −2: 27 → 25, α(2) = 0.8: 9.6.
    check(step1(scn, [27], [-2], [25], [0]), 9.6, 1.0)


def test_reverse_does_not_unfinish(make_scenario):
    scn = make_scenario([RED], n_robots=2, allow_reverse=True)
    out = step1(scn, [50, 0], [-3, 0], [25], [-1, -1])
    assert out.next_positions[0].tolist() == [50.0, 0.0]
    check(out, 0.0, 1.0)


def test_nan_speed_raises(make_scenario):
    scn = make_scenario([RED], n_robots=2)
    with pytest.raises(PlanError):
        step1(scn, [0, 0], [float("nan"), 1], [25])
    with pytest.raises(PlanError):
        cost.step(scn, np.zeros((2, 2)), np.array([[1.0, 1.0], [1.0, np.nan]]), np.full((2, 1), 25.0))


def test_time_penalty_per_unfinished_robot(make_scenario):
    scn = make_scenario([RED], n_robots=3, time_penalty=2.5)
    # → 1, 11, 50: two unfinished, nobody in [13, 37]: 2·2.5 = 5.
    check(step1(scn, [0, 10, 49], [1, 1, 1], [25]), 0.0, 5.0)


def test_dt_scales_motion_and_cost(make_scenario):
    scn = make_scenario([RED], dt=0.5)
    # 19 + 2·0.5 = 20: f = 7, α(2) = 0.8 (α uses the commanded speed): risk 0.5·0.8·7 = 2.8; time 0.5·1.
    out = step1(scn, [19], [2], [25], [0])
    assert out.next_positions[0].tolist() == [20.0]
    check(out, 2.8, 0.5)


def test_robot_risk_sums_to_risk(make_scenario):
    scn = make_scenario([RED], n_robots=2)
    out = step1(scn, [20, 30], [0, 0], [25], [0, -1])
    # G = 0.4: 2.8 each.
    np.testing.assert_allclose(out.robot_risk[0], [2.8, 2.8], atol=1e-12)


def test_preset_m3_hand_step():
    scn = load_scenario("M3", n_robots=1)
    # At rest at 30: red (22, ±12): f = 12 − 8 = 4; blue (38, ±12): f = 12 − 8 = 4;
    # green (40, left 30, right 10, peak 8): f = 8·(1 − 10/30) = 16/3.  Guard blue: 4 + 0.4·4 + 16/3.
    out = step1(scn, [30], [0], [22, 38, 40], [1])
    check(out, 4 + 1.6 + 16 / 3, 1.0)


# --------------------------------------------------------------------------- best guards vs brute force


@settings(max_examples=150)
@given(data=st.data())
def test_best_guards_match_brute_force(instances, spec, data):
    inst = data.draw(instances(max_robots=4, max_adversaries=3, max_batch=3))
    scn, params = inst["scenario"], inst["params"]
    out = cost.step(scn, np.array(inst["start"]), np.array(inst["speeds"]), np.array(inst["z"]))
    for b in range(len(inst["start"])):
        best = spec.best_risk(params, inst["start"][b], inst["speeds"][b], inst["z"][b])
        assert out.risk[b] == pytest.approx(best, abs=1e-12)
        # The returned guards achieve it, by the oracle and by the model.
        _, risk, _ = spec.step(params, inst["start"][b], inst["speeds"][b], inst["z"][b], out.guards[b].tolist())
        assert risk == pytest.approx(best, abs=1e-12)
    again = cost.step(scn, np.array(inst["start"]), np.array(inst["speeds"]), np.array(inst["z"]), out.guards)
    np.testing.assert_allclose(again.risk, out.risk, rtol=0, atol=1e-12)


@given(data=st.data())
def test_step_matches_spec_oracle_for_given_guards(instances, spec, data):
    inst = data.draw(instances())
    scn, params = inst["scenario"], inst["params"]
    out = cost.step(scn, np.array(inst["start"]), np.array(inst["speeds"]), np.array(inst["z"]), inst["guards"])
    for b in range(len(inst["start"])):
        nxt, risk, time_penalty = spec.step(
            params, inst["start"][b], inst["speeds"][b], inst["z"][b], inst["guards"][b]
        )
        assert out.next_positions[b].tolist() == nxt
        assert out.risk[b] == pytest.approx(risk, abs=1e-12)
        assert out.time_penalty[b] == pytest.approx(time_penalty, abs=1e-12)
        # Reported guards are the ones that count: the target's zone holds the robot after the move, else -1.
        for k, g in enumerate(inst["guards"][b]):
            inside = g >= 0 and spec.zone(params["adversaries"][g], inst["z"][b][g])[0] <= nxt[k]
            inside = inside and nxt[k] <= spec.zone(params["adversaries"][g], inst["z"][b][g])[1]
            assert out.guards[b][k] == (g if inside else -1)


# --------------------------------------------------------------------------- properties


@given(data=st.data())
def test_cost_is_non_negative(instances, data):
    inst = data.draw(instances())
    args = (inst["scenario"], np.array(inst["start"]), np.array(inst["speeds"]), np.array(inst["z"]))
    for guards in (None, np.array(inst["guards"])):
        out = cost.step(*args, guards)
        assert np.all(out.risk >= 0) and np.all(out.time_penalty >= 0) and np.all(out.cost >= 0)
        np.testing.assert_allclose(out.robot_risk.sum(axis=-1), out.risk, atol=1e-12)


@given(data=st.data())
def test_guarding_never_raises_the_cost(instances, data):
    inst = data.draw(instances())
    args = (inst["scenario"], np.array(inst["start"]), np.array(inst["speeds"]), np.array(inst["z"]))
    best = cost.step(*args).cost
    none = cost.step(*args, np.full_like(np.array(inst["guards"]), -1)).cost
    given_guards = cost.step(*args, np.array(inst["guards"])).cost
    assert np.all(best <= none + 1e-12)
    assert np.all(best <= given_guards + 1e-12)
    assert np.all(given_guards <= none + 1e-12)


@given(data=st.data())
def test_batched_equals_one_by_one(instances, data):
    inst = data.draw(instances(max_batch=6))
    scn = inst["scenario"]
    start, speeds, z, guards = (np.array(inst[k]) for k in ("start", "speeds", "z", "guards"))
    for g in (None, guards):
        batched = cost.step(scn, start, speeds, z, g)
        for b in range(len(start)):
            single = cost.step(
                scn, start[b : b + 1], speeds[b : b + 1], z[b : b + 1], None if g is None else g[b : b + 1]
            )
            assert single.next_positions[0].tolist() == batched.next_positions[b].tolist()
            assert single.guards[0].tolist() == batched.guards[b].tolist()
            assert single.risk[0] == pytest.approx(batched.risk[b], abs=1e-12)
            assert single.time_penalty[0] == batched.time_penalty[b]


@given(data=st.data())
def test_least_risk_without_guards_equals_the_risk_of_the_best_guards(instances, data):
    """The exact solver's guard-free path (risk only) agrees with step() and its best guards."""
    inst = data.draw(instances())
    scn = inst["scenario"]
    start, speeds, z = np.array(inst["start"]), np.array(inst["speeds"]), np.array(inst["z"])
    out = cost.step(scn, start, speeds, z)
    clipped = cost.clip_speeds(scn, speeds)
    raw, in_zone = cost.risk_and_zones(scn, cost.move(scn, start, clipped), z)
    factor = cost.guard_factors(in_zone, cost.guard_alpha(scn, clipped))
    risk, guards = cost.best_guard_risk_rm(np.moveaxis(raw, 0, -1), np.moveaxis(factor, 0, -1), want_guards=False)
    assert guards is None
    np.testing.assert_allclose(scn.dt * risk, out.risk, rtol=1e-12, atol=1e-12)
