"""Scenarios (docs/model.md §1.2, §4–§5): presets, TOML round trips, overrides and validation messages."""

from __future__ import annotations

import dataclasses
import re

import numpy as np
import pytest

from covermove.envs.route import RouteEnv
from covermove.errors import CovermoveError, ScenarioError
from covermove.route.scenario import PRESETS, RiskProfile, dumps, load_scenario, loads, save_scenario
from covermove.solvers import solve

COMMON = {
    "dt": 1.0,
    "max_speed": 3.0,
    "risk_scale": 1.0,
    "time_penalty": 1.0,
    "guard_strength": 0.6,
    "max_steps": 100,
    "n_robots": 3,
    "allow_reverse": False,
    "start": (0.0, 0.0, 0.0),
}
# docs/model.md §4: L, then per adversary (name, z-set, left, right, peak), then the reference placement.
PRESET_TABLE = {
    "M1": (50, [("red", range(20, 31), 12, 12, 12)], (25,)),
    "M2": (70, [("red", range(20, 26), 15, 15, 15), ("blue", range(45, 51), 15, 15, 15)], (25, 45)),
    "M3": (
        50,
        [("red", [22], 12, 12, 12), ("blue", [38], 12, 12, 12), ("green", [40], 30, 10, 8)],
        (22, 38, 40),
    ),
}


@pytest.mark.parametrize("preset", PRESETS)
def test_presets_have_the_spec_values(preset):
    scn = load_scenario(preset)
    length, adversaries, reference = PRESET_TABLE[preset]
    assert scn.name == preset
    assert scn.route_length == length
    for key, value in COMMON.items():
        assert getattr(scn, key) == value, key
    assert scn.n_adversaries == len(adversaries)
    for adv, (name, zs, left, right, peak) in zip(scn.adversaries, adversaries, strict=True):
        assert adv.name == name
        assert adv.positions == tuple(float(z) for z in zs)
        assert adv.profile == RiskProfile(kind="triangle", left=left, right=right, peak=peak, power=1.0)
    assert scn.reference_positions == tuple(float(z) for z in reference)


def test_m2_reference_zones_overlap_and_touch():
    scn = load_scenario("M2")
    red, blue = scn.adversaries
    assert red.zone(25) == (10, 40) and blue.zone(45) == (30, 60)
    assert red.zone(20) == (5, 35) and blue.zone(50) == (35, 65)


def test_m3_zones():
    red, blue, green = load_scenario("M3").adversaries
    assert red.zone(22) == (10, 34) and blue.zone(38) == (26, 50) and green.zone(40) == (10, 50)


def test_triangle_profile_values():
    # The M1 tent f(s) = 12 − |s − 25|, as a function of the offset s − z.
    profile = load_scenario("M1").adversaries[0].profile
    np.testing.assert_allclose(profile(np.array([-13, -12, -6, 0, 6, 12, 13])), [0, 0, 6, 12, 6, 0, 0])


# --------------------------------------------------------------------------- round trips


CUSTOM = """
name = "custom"
route_length = 40
n_robots = 2
max_speed = 2.5
dt = 0.5
time_penalty = 0.75
guard_strength = 0.3
risk_scale = 1.5
max_steps = 60
allow_reverse = true
start = [1.5, 0]

[[adversaries]]
name = "tent"
positions = [12, 14, 16]
reference = 12
left = 6
right = 4
peak = 9
power = 2.0

[[adversaries]]
positions = [24, 25, 26]
profile = [[-5, 0], [0, 3], [2.5, 1], [10, 0]]
"""


def _custom():
    return loads(CUSTOM)


def test_custom_scenario_fields_and_defaults():
    scn = _custom()
    assert (scn.route_length, scn.n_robots, scn.max_speed, scn.dt) == (40, 2, 2.5, 0.5)
    assert (scn.time_penalty, scn.guard_strength, scn.risk_scale, scn.max_steps) == (0.75, 0.3, 1.5, 60)
    assert scn.allow_reverse and scn.start == (1.5, 0.0) and scn.min_speed == -2.5
    tent, table = scn.adversaries
    assert tent.reference == 12 and tent.profile.power == 2.0
    assert table.name == "a1"  # default name a<index>
    assert table.reference == 25  # the middle element of [24, 25, 26]
    assert table.profile.kind == "table" and table.zone(25) == (20, 35)


def test_defaults_of_optional_keys():
    scn = loads(
        """
route_length = 50
n_robots = 2
max_speed = 3
time_penalty = 1
guard_strength = 0.6
[[adversaries]]
positions = [20, 21, 22, 23, 24]
left = 12
right = 12
peak = 12
""",
        source="nameless",
    )
    assert scn.name == "nameless"
    assert (scn.dt, scn.risk_scale, scn.max_steps, scn.allow_reverse) == (1.0, 1.0, 100, False)
    assert scn.start == (0.0, 0.0)
    adv = scn.adversaries[0]
    assert adv.name == "a0" and adv.reference == 22 and adv.profile.power == 1.0


def test_name_defaults_to_the_file_stem(tmp_path):
    text = CUSTOM.replace('name = "custom"\n', "", 1)
    path = tmp_path / "my_route.toml"
    path.write_text(text)
    assert load_scenario(path).name == "my_route"


@pytest.mark.parametrize("preset", PRESETS)
def test_dumps_loads_round_trip_presets(preset):
    scn = load_scenario(preset)
    assert loads(dumps(scn)) == scn
    two = load_scenario(preset, n_robots=2, max_steps=40)
    assert loads(dumps(two)) == two


def test_dumps_loads_round_trip_custom():
    scn = _custom()
    assert loads(dumps(scn)) == scn


@pytest.mark.parametrize("preset", PRESETS)
def test_save_load_round_trip(tmp_path, preset):
    scn = load_scenario(preset, n_robots=4)
    path = tmp_path / f"{preset}_copy.toml"
    save_scenario(scn, path)
    assert load_scenario(path) == scn
    save_scenario(_custom(), tmp_path / "custom.toml")
    assert load_scenario(tmp_path / "custom.toml") == _custom()
    assert load_scenario(str(tmp_path / "custom.toml")) == _custom()


@pytest.mark.parametrize("name", ['say "hi"', "back\\slash", "tab\there", "new\nline", "ünï"])
def test_round_trip_of_names_that_need_escaping(name):
    text = CUSTOM.replace('name = "custom"', f"name = {_basic_string(name)}").replace(
        'name = "tent"', f"name = {_basic_string(name + '!')}"
    )
    scn = loads(text)
    assert scn.name == name and scn.adversaries[0].name == name + "!"
    assert loads(dumps(scn)) == scn


def _basic_string(value: str) -> str:
    """A TOML basic string with every special character escaped (written here, not by covermove)."""
    escapes = {'"': '\\"', "\\": "\\\\", "\n": "\\n", "\t": "\\t"}
    return '"' + "".join(escapes.get(c, c) for c in value) + '"'


# --------------------------------------------------------------------------- overrides


def test_overrides():
    scn = load_scenario("M1", n_robots=2, max_steps=60)
    assert scn.n_robots == 2 and scn.start == (0.0, 0.0) and scn.max_steps == 60
    assert load_scenario("M1", n_robots=None) == load_scenario("M1")


@pytest.mark.parametrize(("preset", "positions"), [("M1", [22]), ("M2", [20, 50]), ("M3", [22, 38, 40])])
def test_positions_override_fixes_every_adversary(preset, positions):
    scn = load_scenario(preset, adversary_positions=positions)
    assert scn.position_sets() == [(float(z),) for z in positions]
    assert scn.reference_positions == tuple(float(z) for z in positions)
    base = load_scenario(preset)
    assert [a.profile for a in scn.adversaries] == [a.profile for a in base.adversaries]
    assert loads(dumps(scn)) == scn


@pytest.mark.parametrize(("preset", "positions"), [("M1", [25, 25]), ("M2", [25]), ("M3", []), ("M1", [])])
def test_positions_override_with_the_wrong_count(preset, positions):
    with pytest.raises(ScenarioError) as info:
        load_scenario(preset, adversary_positions=positions)
    assert "positions" in str(info.value) and "\n" not in str(info.value)


def test_positions_override_outside_the_route():
    with pytest.raises(ScenarioError, match="outside"):
        load_scenario("M1", adversary_positions=[5])  # zone [−7, 17]
    with pytest.raises(ScenarioError, match="outside"):
        load_scenario("M2", adversary_positions=[25, 60])  # blue zone [45, 75] beyond L = 70


def test_unknown_override():
    with pytest.raises(ScenarioError, match="colour"):
        load_scenario("M1", colour="red")


def test_invalid_override_value():
    with pytest.raises(ScenarioError, match="n_robots"):
        load_scenario("M1", n_robots=0)
    with pytest.raises(ScenarioError, match="guard_strength"):
        load_scenario("M1", guard_strength=1.0)


def test_unknown_preset():
    with pytest.raises(ScenarioError) as info:
        load_scenario("M4")
    message = str(info.value)
    assert "M4" in message and "no such preset" in message and "\n" not in message


# --------------------------------------------------------------------------- validation messages

GOOD = """\
name = "bad"
route_length = 50
n_robots = 2
max_speed = 3.0
time_penalty = 1.0
guard_strength = 0.6

[[adversaries]]
name = "red"
positions = [20, 25, 30]
left = 12
right = 12
peak = 12
"""


def _with(old: str, new: str) -> str:
    assert old in GOOD, old
    return GOOD.replace(old, new, 1)


# (TOML text, the key the message must name, a pattern for the rule it must state)
INVALID = {
    "malformed": (GOOD + "oops = = 3\n", "<toml>", r"malformed"),
    "unterminated": (_with('name = "bad"', 'name = "bad'), "<toml>", r"malformed"),
    "unknown top key": (_with("n_robots = 2", "n_robots = 2\ncolour = 1"), "colour", r"unknown"),
    "unknown adversary key": (_with("peak = 12", "peak = 12\ncolour = 1"), "colour", r"unknown"),
    "missing route_length": (_with("route_length = 50\n", ""), "route_length", r"missing"),
    "missing n_robots": (_with("n_robots = 2\n", ""), "n_robots", r"missing"),
    "missing max_speed": (_with("max_speed = 3.0\n", ""), "max_speed", r"missing"),
    "missing time_penalty": (_with("time_penalty = 1.0\n", ""), "time_penalty", r"missing"),
    "missing guard_strength": (_with("guard_strength = 0.6\n", ""), "guard_strength", r"missing"),
    "missing adversaries": (GOOD.split("[[adversaries]]")[0], "adversaries", r"missing|required"),
    "missing left": (_with("left = 12\n", ""), "left", r"missing"),
    "missing right": (_with("right = 12\n", ""), "right", r"missing"),
    "missing peak": (_with("peak = 12\n", ""), "peak", r"missing"),
    "missing positions": (_with("positions = [20, 25, 30]\n", ""), "position", r"position"),
    "zone below 0": (_with("positions = [20, 25, 30]", "positions = [5, 25]"), "positions", r"outside"),
    "zone above L": (_with("positions = [20, 25, 30]", "positions = [25, 45]"), "positions", r"outside"),
    "single zone above L": (_with("positions = [20, 25, 30]", "position = 40"), "position", r"outside"),
    "zero left": (_with("left = 12", "left = 0"), "left", r"positive"),
    "negative right": (_with("right = 12", "right = -1"), "right", r"positive"),
    "beta 0": (_with("guard_strength = 0.6", "guard_strength = 0"), "guard_strength", r"\(0, 1\)"),
    "beta 1": (_with("guard_strength = 0.6", "guard_strength = 1"), "guard_strength", r"\(0, 1\)"),
    "beta 1.5": (_with("guard_strength = 0.6", "guard_strength = 1.5"), "guard_strength", r"\(0, 1\)"),
    "beta -0.1": (_with("guard_strength = 0.6", "guard_strength = -0.1"), "guard_strength", r"\(0, 1\)"),
    "beta nan": (_with("guard_strength = 0.6", "guard_strength = nan"), "guard_strength", r"finite|\(0, 1\)"),
    "route nan": (_with("route_length = 50", "route_length = nan"), "route_length", r"finite"),
    "route inf": (_with("route_length = 50", "route_length = inf"), "route_length", r"finite"),
    "vmax inf": (_with("max_speed = 3.0", "max_speed = inf"), "max_speed", r"finite"),
    "penalty -inf": (_with("time_penalty = 1.0", "time_penalty = -inf"), "time_penalty", r"finite"),
    "peak nan": (_with("peak = 12", "peak = nan"), "peak", r"finite"),
    "left inf": (_with("left = 12", "left = +inf"), "left", r"finite"),
    "position nan": (_with("positions = [20, 25, 30]", "positions = [20, nan]"), "positions", r"finite"),
    "n_robots inf": (_with("n_robots = 2", "n_robots = inf"), "n_robots", r"integer|finite"),
    "start nan": (_with("n_robots = 2", "n_robots = 2\nstart = [0, nan]"), "start", r"finite"),
    "empty positions": (_with("positions = [20, 25, 30]", "positions = []"), "positions", r"empty"),
    "both position keys": (_with("positions = [20, 25, 30]", "position = 25\npositions = [25]"), "position", "one"),
    "table not increasing": (
        _with("left = 12\nright = 12\npeak = 12", "profile = [[-5, 0], [5, 3], [5, 0]]"),
        "profile",
        r"increasing",
    ),
    "table decreasing": (
        _with("left = 12\nright = 12\npeak = 12", "profile = [[5, 0], [0, 3], [-5, 0]]"),
        "profile",
        r"increasing",
    ),
    "table negative risk": (
        _with("left = 12\nright = 12\npeak = 12", "profile = [[-5, 0], [0, -1], [5, 0]]"),
        "profile",
        r"negative",
    ),
    "negative peak": (_with("peak = 12", "peak = -1"), "peak", r"negative"),
    "table and triangle": (_with("peak = 12", "peak = 12\nprofile = [[-5, 0], [5, 0]]"), "adversaries", "not both"),
    "start too short": (_with("n_robots = 2", "n_robots = 2\nstart = [0]"), "start", r"2"),
    "start too long": (_with("n_robots = 2", "n_robots = 2\nstart = [0, 0, 0]"), "start", r"2"),
    "start outside": (_with("n_robots = 2", "n_robots = 2\nstart = [0, 51]"), "start", r"\[0, 50\]"),
    "reference not a position": (_with("peak = 12", "peak = 12\nreference = 26"), "reference", r"not one"),
    "n_robots 0": (_with("n_robots = 2", "n_robots = 0"), "n_robots", r"in 1\.\.10000"),
    "n_robots fractional": (_with("n_robots = 2", "n_robots = 2.5"), "n_robots", r"integer"),
    "route string": (_with("route_length = 50", 'route_length = "50"'), "route_length", r"number"),
}


@pytest.mark.parametrize("case", sorted(INVALID))
def test_validation_error_names_file_key_and_rule(tmp_path, case):
    text, key, rule = INVALID[case]
    path = tmp_path / "bad_scenario.toml"
    path.write_text(text)
    with pytest.raises(ScenarioError) as info:
        load_scenario(path)
    error = info.value
    message = str(error)
    assert "\n" not in message, message
    assert str(path) in message, message
    assert key in message, message
    assert re.search(rule, error.rule, flags=re.IGNORECASE), message
    # The same text without a file names its source instead.
    with pytest.raises(ScenarioError) as info:
        loads(text, source="inline.toml")
    assert str(info.value).startswith("inline.toml: ")


def test_good_text_is_valid():
    scn = loads(GOOD)
    assert scn.name == "bad" and scn.reference_positions == (25.0,)


def test_unreadable_or_missing_file(tmp_path):
    with pytest.raises(ScenarioError) as info:
        load_scenario(tmp_path / "nope.toml")
    assert "nope.toml" in str(info.value) and "\n" not in str(info.value)


def test_overrides_accept_numpy_numbers():
    # A numpy integer is an integer: "must be an integer, got np.int64(2)" would contradict itself.
    assert load_scenario("M1", n_robots=np.int64(2)).n_robots == 2
    assert load_scenario("M1", max_steps=np.int64(40)).max_steps == 40
    assert load_scenario("M1", adversary_positions=np.array([22.0])).position_sets() == [(22.0,)]


def test_scenarios_built_in_code_are_validated():
    """A Scenario made with dataclasses.replace obeys the file rules: no numbers from a broken one."""
    m1 = load_scenario("M1")
    for change in ({"guard_strength": 2.0}, {"route_length": float("nan")}, {"n_robots": 0}, {"dt": -1.0}):
        with pytest.raises(CovermoveError):
            solve(dataclasses.replace(m1, **change), "exact")
    with pytest.raises(CovermoveError, match="preset"):
        RouteEnv(5)
