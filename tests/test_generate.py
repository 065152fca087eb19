"""Generated routes (covermove.route.generate, ``covermove scenarios generate``) against the family docs/scenarios.md
writes down: every bound, the same routes from the same seed, files that load back, and bad input."""

from __future__ import annotations

import itertools
import subprocess
import sys

import numpy as np
import pytest

import covermove
from covermove.errors import CovermoveError
from covermove.route.generate import generate_scenarios
from covermove.route.scenario import dumps, load_scenario
from covermove.solvers import solve


@pytest.fixture(scope="module")
def routes():
    return generate_scenarios(400, seed=11)


def test_every_route_lies_in_the_documented_family(routes):
    kinds, powers, sizes, counts = set(), set(), set(), set()
    for route in routes:
        assert 40 <= route.route_length <= 100 and float(route.route_length).is_integer()
        assert (route.max_speed, route.time_penalty, route.max_steps, route.dt) == (3.0, 1.0, 150, 1.0)
        assert 0.4 <= route.guard_strength <= 0.8 and round(100 * route.guard_strength) / 100 == route.guard_strength
        assert [a.name for a in route.adversaries] == ["red", "blue", "green"][: route.n_adversaries]
        counts.add(route.n_adversaries)
        for adversary in route.adversaries:
            profile = adversary.profile
            kinds.add(profile.kind)
            lo, hi = profile.zone_offsets
            assert 6 <= -lo <= 20 and 6 <= hi <= 20
            if profile.kind == "triangle":
                assert 4 <= profile.peak <= 16
                powers.add(profile.power)
            else:
                (a, h0), (b, h1), (c, h2), (d, h3) = profile.points
                assert h0 == h3 == 0 and a < b < c < d and 4 <= h1 <= 16 and 4 <= h2 <= 16
            z = np.array(adversary.positions)
            sizes.add(len(z))
            assert 1 <= len(z) <= 11 and np.all(np.diff(z) == 1) and adversary.reference in adversary.positions
            assert z[0] + lo >= 0 and z[-1] + hi <= route.route_length  # every zone on the route
    # The draws reach every choice the family names.
    assert counts == {1, 2, 3} and kinds == {"triangle", "table"} and powers == {0.5, 1.0, 2.0}
    assert sizes == set(range(1, 12))


def test_the_same_seed_gives_the_same_routes_and_other_seeds_others(routes):
    assert [dumps(r) for r in generate_scenarios(400, seed=11)] == [dumps(r) for r in routes]
    assert [dumps(r) for r in generate_scenarios(5, seed=11)] == [dumps(r) for r in routes[:5]]  # a prefix
    other = {dumps(r).split("\n", 1)[1] for r in generate_scenarios(400, seed=12)}
    assert not other & {dumps(r).split("\n", 1)[1] for r in routes}  # disjoint, names aside


def test_route_0_of_seed_0_is_the_same_on_every_machine():
    """Written down once; Python keeps ``random.Random(text).random()`` the same across versions and machines."""
    route = generate_scenarios(1, seed=0)[0]
    assert route.name == "gen-0-0000" and route.route_length == 64 and route.guard_strength == 0.41
    red, blue = route.adversaries
    assert red.positions == tuple(float(z) for z in range(38, 49)) and red.reference == 43
    assert (red.profile.left, red.profile.right, red.profile.peak, red.profile.power) == (13, 7, 9, 0.5)
    assert blue.profile.points == ((-11, 0), (1, 5), (5, 15), (12, 0)) and blue.positions[0] == 20


def test_generated_routes_are_files_a_solver_takes(routes):
    for route in routes[:3]:
        assert load_scenario(route) == route
        exact = solve(route.with_overrides(n_robots=2), "exact")
        baseline = solve(route.with_overrides(n_robots=2), "baseline")
        assert exact.finished and exact.cost <= baseline.cost + 1e-9


def test_the_python_api_checks_its_arguments():
    assert covermove.generate_scenarios(2, seed=3, n_robots=5)[1].n_robots == 5
    for bad in ({"count": 0}, {"count": 1.5}, {"count": 1, "seed": -1}, {"count": 1, "n_robots": 0}):
        with pytest.raises(CovermoveError):
            generate_scenarios(**bad)


def run(*args):
    return subprocess.run([sys.executable, "-m", "covermove.cli", *args], capture_output=True, text=True, timeout=120)


def test_the_command_writes_files_keeps_them_and_refuses_bad_input(tmp_path):
    out = tmp_path / "routes"
    done = run("scenarios", "generate", "--count", "3", "--seed", "4", "--out", str(out))
    assert done.returncode == 0, done.stderr
    files = sorted(out.iterdir())
    assert [f.name for f in files] == ["gen-4-0000.toml", "gen-4-0001.toml", "gen-4-0002.toml"]
    assert [dumps(load_scenario(f)) for f in files] == [dumps(r) for r in generate_scenarios(3, seed=4)]
    assert run("scenarios", "generate", "--count", "3", "--seed", "4", "--out", str(out)).returncode == 0  # same
    files[1].write_text(files[1].read_text() + "# mine\n")
    for args, message in [
        (("--count", "4", "--seed", "4", "--out", str(out)), "gen-4-0001.toml: already there with other content"),
        (("--count", "0", "--out", str(out)), "--count: expected an integer in 1..100000"),
        (("--count", "2", "--seed", "x", "--out", str(out)), "--seed: expected an integer"),
        (("--out", str(out)), "give --count N and --out DIR"),
        (("--count", "1", "--out", str(files[0])), "is not a folder"),
        (("--count", "1", "--out", ""), "--out: expected a folder"),
        (("--count", "1", "--out", str(files[0] / "inside")), "--out: cannot make"),
    ]:
        done = run("scenarios", "generate", *args)
        assert done.returncode == 2 and message in done.stderr and "Traceback" not in done.stderr
        assert len(done.stderr.strip().splitlines()) == 1
    assert files[1].read_text().endswith("# mine\n") and not (out / "gen-4-0003.toml").exists()  # nothing lost
    done = run("scenarios", "M1", "--count", "3")
    assert done.returncode == 2 and "--count is an option of 'covermove scenarios generate'" in done.stderr


def test_two_routes_of_one_seed_differ(routes):
    assert all(dumps(a) != dumps(b) for a, b in itertools.pairwise(routes[:50]))
