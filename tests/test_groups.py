"""The group planner (``covermove.solvers.groups``, docs/model.md §3.5) against independent expectations.

The reference for tiny instances is a brute force written here in plain Python: for every split of the team it
explores every sequence of group speeds on the lattice (memoised on the groups' positions, groups kept apart by
index), and scores each step with the docs/model.md §1 oracle of ``conftest`` (best guards by enumerating every
assignment of every robot).
"""

from __future__ import annotations

import itertools
import json
import math
import time
from functools import cache
from typing import Any

import numpy as np
import pytest

from covermove.adaptation import run
from covermove.cli import main
from covermove.compare import compare
from covermove.errors import CovermoveError, ProblemTooLarge
from covermove.methods import get_method
from covermove.route import cost
from covermove.route.scenario import load_scenario
from covermove.route.trajectory import replay
from covermove.solvers import groups, solve
from covermove.solvers.groups import best_group_guards, solve_split, splits

BASE = {"route_length": 50, "n_robots": 1, "max_speed": 3.0, "time_penalty": 1.0, "guard_strength": 0.6}


def grouped_brute_force(spec: Any, params: dict[str, Any], z: list[float], split: tuple[int, ...]) -> float:
    """Least team cost over every plan in which group ``g`` (``split[g]`` robots) moves as one, every step."""
    top = {**BASE, **params}
    length, vmax = float(top["route_length"]), float(top["max_speed"])
    lattice = [float(v) for v in range(int(vmax) + 1)]
    members = [g for g, size in enumerate(split) for _ in range(size)]
    first = [members.index(g) for g in range(len(split))]

    @cache
    def value(state: tuple[float, ...]) -> float:
        if all(s >= length for s in state):
            return 0.0
        best = math.inf
        for group_speeds in itertools.product(lattice, repeat=len(split)):
            robots = [state[g] for g in members]
            speeds = [group_speeds[g] for g in members]
            nxt, _, time_penalty = spec.step(params, robots, speeds, z, [-1] * len(members))
            moved = tuple(nxt[k] for k in first)
            if moved == state:
                continue  # standing still never helps
            step_cost = spec.best_risk(params, robots, speeds, z) + time_penalty
            best = min(best, step_cost + value(moved))
        return best

    return value(tuple(0.0 for _ in split))


TINY = {
    "L6-n3-one": ([{"position": 3, "left": 2, "right": 2, "peak": 4}], {"route_length": 6, "max_speed": 2.0}),
    "L6-n3-two": (
        [{"position": 3, "left": 2, "right": 2, "peak": 4}, {"position": 4, "profile": [[-1, 2], [0, 3], [2, 0]]}],
        {"route_length": 6, "max_speed": 2.0, "time_penalty": 0.25},
    ),
    "L5-end-risk": (
        [{"position": 3, "profile": [[-2, 0], [0, 3], [2, 2]]}],
        {"route_length": 5, "max_speed": 2.0, "guard_strength": 0.75},
    ),
}


@pytest.mark.parametrize(("key", "n", "k"), [("L6-n3-one", 3, 2), ("L6-n3-two", 3, 2), ("L5-end-risk", 4, 2)])
def test_group_planner_equals_brute_force_over_grouped_plans(make_scenario, spec, key, n, k):
    adversaries, top = TINY[key]
    top = {**top, "n_robots": n}
    params = {**top, "adversaries": adversaries}
    scn = make_scenario(adversaries, **top)
    z = [float(a["position"]) for a in adversaries]
    per_split = {split: grouped_brute_force(spec, params, z, split) for split in splits(n, k)}
    for split, expected in per_split.items():
        assert solve_split(scn, z, split).start_value() == pytest.approx(expected, abs=1e-9)
    result = solve(scn, "groups", groups=k)
    assert result.cost == pytest.approx(min(per_split.values()), abs=1e-9)
    assert result.details["split"] == list(min(per_split, key=per_split.__getitem__))
    assert result.lower_bound is None and result.gap is None  # an upper bound, not a certificate
    # The plan keeps its groups together at every step.
    positions = result.trajectory.robot_positions
    members = np.repeat(np.arange(len(result.details["split"])), result.details["split"])
    for g in range(len(result.details["split"])):
        assert np.all(positions[:, members == g] == positions[:, members == g][:, :1])


def test_splits_are_the_partitions_into_at_most_k_parts():
    assert splits(4, 2) == [(4,), (3, 1), (2, 2)]
    assert len(splits(6, 3)) == 7  # 6, 5+1, 4+2, 3+3, 4+1+1, 3+2+1, 2+2+2
    assert len(splits(16, 3)) == 30
    assert splits(3, 5) == [(3,), (2, 1), (1, 1, 1)]
    for n, k in [(7, 3), (10, 4)]:
        got = splits(n, k)
        brute = {
            tuple(sorted(c, reverse=True))
            for r in range(1, k + 1)
            for c in itertools.product(range(1, n + 1), repeat=r)
            if sum(c) == n
        }
        assert sorted(got) == sorted(brute) and len(got) == len(set(got))


@pytest.mark.parametrize("preset", ["M1", "M2", "M3"])
def test_as_many_groups_as_robots_is_the_exact_optimum(preset):
    for n in (2, 3):
        scn = load_scenario(preset, n_robots=n)
        exact = solve(scn, "exact")
        grouped = solve(scn, "groups", groups=n)
        assert grouped.cost == pytest.approx(exact.cost, abs=1e-9)
        assert solve(scn, "groups", groups=n - 1).cost >= exact.cost - 1e-9  # an upper bound


def test_equal_to_exact_where_the_optimum_uses_at_most_k_groups():
    # M1 with 4 robots: the optimal plan moves them in 3 groups (two robots cross together).
    scn = load_scenario("M1", n_robots=4)
    exact = solve(scn, "exact")
    trajectories = {tuple(column) for column in exact.trajectory.robot_positions.T}
    assert len(trajectories) == 3
    assert solve(scn, "groups", groups=3).cost == pytest.approx(exact.cost, abs=1e-9)
    assert solve(scn, "groups", groups=2).cost > exact.cost + 1e-6


def test_replayed_and_guards_exact():
    scn = load_scenario("M3", n_robots=5)
    result = solve(scn, "groups", groups=2)  # solve() checks the replay against the planner's own value
    data = result.to_json()
    again = replay(scn, data["positions"], data["trajectory"]["speeds"], data["trajectory"]["guards"])
    assert again.cost == pytest.approx(result.cost, abs=1e-9)
    # The planner's guards are the best of each step: replaying without guards (best per step) gives the same.
    assert replay(scn, None, result.trajectory.speeds).cost == pytest.approx(result.cost, abs=1e-9)


def test_best_group_guards_against_brute_force():
    """Robots in a few groups (equal position and speed) in up to three overlapping zones."""
    rng = np.random.default_rng(11)
    scn = load_scenario("M3", n_robots=6)
    z = scn.reference_positions
    for _ in range(40):
        cells = rng.choice([12.0, 20.0, 28.0, 30.0, 33.0, 44.0, 50.0], size=3)
        levels = rng.choice([0.0, 1.0, 2.0, 3.0], size=3)
        group = rng.integers(0, 3, size=6)
        positions, speeds = cells[group], levels[group]
        guards = best_group_guards(scn, positions, speeds, z)
        raw, in_zone = cost.risk_and_zones(scn, positions[None], np.array(z)[None])
        alpha = cost.guard_alpha(scn, speeds)[None]
        every = np.array(list(itertools.product(range(-1, 3), repeat=6)))  # all 4^6 assignments, "none" included
        wide = len(every)
        risks = cost.robot_risk(
            np.repeat(raw, wide, axis=0), np.repeat(in_zone, wide, axis=0), np.repeat(alpha, wide, axis=0), every
        ).sum(axis=1)
        best = risks.min()
        got = cost.robot_risk(raw, in_zone, alpha, guards[None]).sum()
        assert got == pytest.approx(best, rel=1e-12, abs=1e-12)


def test_sixteen_robots_in_two_groups_is_quick_and_consistent():
    scn = load_scenario("M1", n_robots=16)
    assert 0 < groups.estimate(scn, 2).seconds < groups.estimate(scn, 3).seconds < 600
    start = time.perf_counter()
    result = solve(scn, "groups", groups=2)
    assert time.perf_counter() - start < 60
    assert result.details["groups"] == 2 and len(result.details["split"]) <= 2 and result.trajectory.finished
    assert result.details["splits"] == 9  # 16, and 15+1 … 8+8
    assert result.cost <= solve(scn, "baseline").cost + 1e-9  # the baseline is a one-group plan with worse guards


def test_closed_loop_replans_after_the_move():
    scn = load_scenario("M1", n_robots=3)
    move_at = 7
    result = run(scn, "groups", [(move_at, [29])], groups=2)
    traj = result.trajectory
    assert traj.finished and result.details["mode"] == "closed loop"
    again = replay(scn, traj.adversary_positions, traj.speeds, traj.guards)
    assert again.cost == pytest.approx(traj.cost, abs=1e-9)
    split = tuple(solve(scn, "groups", groups=2).details["split"])
    after = solve_split(scn, [29.0], split)
    rank = after.model.layout.rank(after.slot_cells(traj.robot_positions[move_at]))[0]
    assert float(traj.step_cost[move_at:].sum()) == pytest.approx(after.value[rank], abs=1e-9)


def test_registry_and_cli(capsys, tmp_path, monkeypatch):
    entry, _ = get_method("groups")
    assert entry.closed_loop
    assert set(entry.option_names) == {"groups", "speed_levels", "max_transitions"}
    assert main(["solve", "M1", "--robots", "3", "--method", "groups", "--groups", "2", "--json"]) == 0
    data = json.loads(capsys.readouterr().out)
    assert data["method"] == "groups" and data["details"]["split"] == [2, 1] and "lower_bound" not in data
    for bad in ("0", "65", "x", "2.5"):
        assert main(["solve", "M1", "--method", "groups", "--groups", bad]) == 2
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and "groups" in err
    assert main(["solve", "M1", "--method", "exact", "--groups", "2"]) == 2
    assert "--groups does not apply to --method exact" in capsys.readouterr().err
    # compare: the gap of the grouped plan is measured against the certified optimum.
    monkeypatch.chdir(tmp_path)
    rows = compare(["M1"], ["exact", "groups", "baseline"], out=tmp_path / "cmp", n_robots=3, figures=False)
    by = {r["method"]: r for r in rows}
    assert by["groups"]["reference"] == {"method": "exact", "cost": by["exact"]["cost"]}
    assert by["groups"]["gap_to_reference"] == pytest.approx(0.0, abs=1e-12)
    table = (tmp_path / "cmp" / "costs.md").read_text()
    assert "| M1 | 3 | groups | 111.92 |" in table and "+0.0 %" in table


def test_refusals_come_at_once_with_the_estimate(make_scenario):
    big = load_scenario("M2", n_robots=40)
    start = time.perf_counter()
    with pytest.raises(ProblemTooLarge) as info:
        solve(big, "groups", groups=6, speed_levels=6)
    assert time.perf_counter() - start < 2.0
    message = str(info.value)
    assert "splits" in message and "roughly" in message and "\n" not in message
    size = groups.problem_size(big, 6, 6)
    assert size.seconds > 3600 and size.transitions > groups.MAX_TRANSITIONS
    with pytest.raises(ProblemTooLarge, match="at most 64"):
        solve(load_scenario("M1", n_robots=65), "groups")
    apart = load_scenario("M1").with_overrides(n_robots=2, start=[0.0, 2.0])
    with pytest.raises(CovermoveError, match="same position"):
        solve(apart, "groups")
    with pytest.raises(CovermoveError, match="groups K"):
        solve("M1", "groups", groups=0)


def test_split_counts_by_recurrence_match_the_listed_splits():
    for n in range(1, 21):
        for k in range(1, 7):
            assert groups.split_count(n, k) == len(splits(n, k)), (n, k)
    assert groups.split_count(64, 64) == 1_741_630  # p(64), the partitions of 64
    start = time.perf_counter()
    assert groups.split_count(1000, 64) > 10**20  # counted, never listed
    assert time.perf_counter() - start < 1.0


@pytest.mark.parametrize(
    ("robots", "k", "why"), [(1000, 64, "at most 64"), (64, 64, "1,741,630 splits"), (65, 3, "at most 64")]
)
def test_a_huge_split_space_is_refused_at_once(robots, k, why):
    """The splits are counted before any is listed: a refusal takes no time, whatever the team and K."""
    scn = load_scenario("M1", n_robots=robots)
    start = time.perf_counter()
    with pytest.raises(ProblemTooLarge, match=why) as info:
        solve(scn, "groups", groups=k)
    assert time.perf_counter() - start < 1.0
    assert "\n" not in str(info.value)
    with pytest.raises(ProblemTooLarge) as again:  # the estimate refuses with the same words
        get_method("groups")[0].estimate(scn, groups=k)
    assert str(again.value) == str(info.value)


def test_a_refused_solve_is_not_announced(monkeypatch, capsys):
    """``solve M1 --robots 65 --method groups`` said "solving" and then "refused": now only the refusal."""
    import covermove.solvers as solvers

    monkeypatch.setattr(solvers, "NOTICE_SECONDS", -1.0)  # any estimate counts as long
    assert main(["solve", "M1", "--robots", "65", "--method", "groups"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "refused" in err and "solving" not in err, err
    assert main(["solve", "M1", "--robots", "4", "--method", "groups", "--groups", "2"]) == 0  # and a solve is
    err = capsys.readouterr().err
    assert err.startswith("M1 groups: ") and err.rstrip().endswith("; solving"), err


def test_compare_refuses_a_huge_split_space_and_goes_on(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    start = time.perf_counter()
    code = main(["compare", "M1", "--robots", "200", "--groups", "64", "--methods", "groups,baseline", "--out", "c"])
    assert code == 0 and time.perf_counter() - start < 30
    rows = json.loads((tmp_path / "c" / "costs.json").read_text())
    assert "at most 64" in rows[0]["refused"] and rows[1]["cost"] > 0
    capsys.readouterr()


def test_estimate_is_the_plans_own_check():
    """``estimate`` refuses exactly what ``plan`` refuses, and their sizes agree."""
    scn = load_scenario("M2", n_robots=8)
    size = groups.estimate(scn, 3)
    assert size.splits == 10 and size.seconds > 0 and "10 splits" in size.describe()
    with pytest.raises(ProblemTooLarge) as by_estimate:
        groups.estimate(scn, 3, max_transitions=1e4)
    with pytest.raises(ProblemTooLarge) as by_plan:
        groups.plan(scn, scn.reference_positions, 3, max_transitions=1e4)
    assert str(by_estimate.value) == str(by_plan.value)
    apart = load_scenario("M1").with_overrides(n_robots=2, start=[0.0, 2.0])
    with pytest.raises(CovermoveError, match="same position"):
        groups.estimate(apart)
