"""Inputs at the limits: numbers beyond the float range, costs that would overflow, horizons that bind or are
zero, and problems too large to solve or replay — each a clean error at once, or a correct result."""

from __future__ import annotations

import json
import time

import numpy as np
import pytest

from covermove import load_scenario, replay, simulate, solve
from covermove.cli import main
from covermove.envs.route import RouteEnv
from covermove.errors import CovermoveError

BASE = """
route_length = {L}
n_robots = {n}
max_speed = 3.0
time_penalty = {p}
guard_strength = 0.6
max_steps = {T}
{extra}
[[adversaries]]
position = {z}
left = 12
right = 12
peak = {peak}
"""


def scenario_file(tmp_path, name="s.toml", L=50, n=3, p=1.0, T=100, z=25, peak=12, extra=""):
    path = tmp_path / name
    path.write_text(BASE.format(L=L, n=n, p=p, T=T, z=z, peak=peak, extra=extra))
    return path


def cli(capsys, *argv: str) -> tuple[int, str, str, float]:
    start = time.perf_counter()
    rc = main(list(argv))
    seconds = time.perf_counter() - start
    out = capsys.readouterr()
    return rc, out.out, out.err, seconds


def assert_clean_error(rc: int, err: str, *words: str) -> None:
    assert rc == 2, err
    assert err.count("\n") == 1 and err.startswith("covermove"), err
    for word in words:
        assert word in err, err


@pytest.mark.parametrize("key", ["route_length", "peak", "time_penalty"])
def test_integers_beyond_the_float_range_are_not_finite(tmp_path, capsys, key):
    """A 401-digit integer in a scenario file is 'not finite', not an OverflowError."""
    values = {"route_length": "L", "peak": "peak", "time_penalty": "p"}
    path = scenario_file(tmp_path, **{values[key]: 10**400})
    rc, _, err, _ = cli(capsys, "solve", str(path), "--method", "full-speed")
    assert_clean_error(rc, err, key, "finite")


def test_huge_integers_in_the_api_and_on_the_command_line(capsys):
    """Positions, overrides and option values of 10**400 are clean errors."""
    with pytest.raises(CovermoveError, match="finite"):
        solve("M1", "full-speed", adversary_positions=[10**400])
    with pytest.raises(CovermoveError, match="finite"):
        load_scenario("M1", route_length=10**400)
    with pytest.raises(CovermoveError, match="max_transitions"):
        solve("M1", "exact", max_transitions=10**400)
    with pytest.raises(CovermoveError, match="finite"):
        RouteEnv("M1", adversary_positions=[10**400])
    rc, _, err, _ = cli(capsys, "solve", "M1", "--speed-levels", str(10**400))
    assert_clean_error(rc, err, "--speed-levels")


@pytest.mark.parametrize(("peak", "p"), [(1e308, 1.0), (12, 1e307)])
def test_numbers_whose_costs_overflow_are_refused(tmp_path, capsys, peak, p):
    """A profile or penalty so large that the team cost would overflow is refused when the scenario loads."""
    path = scenario_file(tmp_path, peak=peak, p=p)
    for method in ("exact", "baseline", "full-speed"):
        rc, _, err, _ = cli(capsys, "solve", str(path), "--method", method)
        assert_clean_error(rc, err, "too large")


def test_closed_loop_exact_refuses_where_the_horizon_binds(tmp_path, capsys):
    """The feedback policy ignores max_steps; where the horizon binds it says so rather than end unfinished."""
    path = scenario_file(tmp_path, T=20)
    rc, out, err, _ = cli(capsys, "solve", str(path), "--json")
    assert rc == 0 and json.loads(out)["finished"]  # the open-loop optimum within 20 steps exists
    rc, _, err, _ = cli(capsys, "solve", str(path), "--move", "5:25")
    assert_clean_error(rc, err, "max_steps", "closed-loop")


def test_zero_step_episodes_replay(tmp_path, capsys):
    """All robots at L: a solver's empty plan replays; a roll-out of 0 steps is an empty trajectory."""
    path = scenario_file(tmp_path, extra="start = [50, 50, 50]")
    rc, out, err, _ = cli(capsys, "solve", str(path), "--json")
    assert rc == 0, err
    data = json.loads(out)
    assert data["steps"] == 0 and data["cost"] == 0 and data["finished"]
    plan = tmp_path / "plan.json"
    plan.write_text(out)
    rc, out, err, _ = cli(capsys, "simulate", str(path), "--plan", str(plan), "--json")
    assert rc == 0, err
    assert json.loads(out)["steps"] == 0
    m1 = load_scenario("M1")
    trajectory = simulate(m1, lambda s, z, t: (np.full(3, 3.0), None), max_steps=0)
    assert trajectory.steps == 0 and trajectory.robot_positions.shape == (1, 3)
    assert replay(m1, np.zeros((0, 1)), []).steps == 0


@pytest.mark.parametrize(
    ("argv", "words"),
    [
        (["--method", "baseline", "--speed-levels", "800"], ("baseline refused", "work")),
        (["--method", "exact", "--speed-levels", "1000000"], ("exact solver refused",)),
    ],
)
def test_crossable_but_huge_problems_are_refused_within_a_second(tmp_path, capsys, argv, words):
    """Estimators refuse, at once, crossable instances whose work is too large (not only uncrossable ones)."""
    path = scenario_file(tmp_path, L=30, z=15, T=8000)
    rc, _, err, seconds = cli(capsys, "solve", str(path), *argv)
    assert_clean_error(rc, err, *words)
    assert seconds < 1.0


@pytest.mark.slow
def test_large_teams_replay_in_bounded_time_or_are_refused(tmp_path, capsys):
    """10,000 robots over 1,000 steps run without hanging; a crossing too long to replay is refused at once."""
    path = scenario_file(tmp_path, L=3000, n=10_000, T=1000, z=1500)
    rc, out, err, seconds = cli(capsys, "solve", str(path), "--method", "full-speed", "--json")
    assert rc == 0, err
    assert json.loads(out)["steps"] == 1000 and seconds < 120  # a guard against hangs, not a speed target
    path = scenario_file(tmp_path, "long.toml", L=300_000, n=10_000, T=1_000_000, z=1500)
    rc, _, err, seconds = cli(capsys, "solve", str(path), "--method", "full-speed")
    assert_clean_error(rc, err, "fastest crossing")
    assert seconds < 1.0
