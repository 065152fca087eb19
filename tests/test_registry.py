"""The method registry: methods declare their options and nature; the CLI, compare and adaptation ask them."""

from __future__ import annotations

import json
import re
import textwrap
from pathlib import Path

import pytest

import covermove.methods as registry
from covermove.cli import main
from covermove.errors import CovermoveError
from covermove.solvers import METHODS, Method, Option, get_method, register, solve

SRC = Path(__file__).resolve().parents[1] / "src" / "covermove"

PLUGIN = '''
"""A method written outside covermove: a fixed common speed, as an open- and a closed-loop method."""

import numpy as np

from covermove.solvers import Plan


def plan(scenario, adversary_positions, speed=3.0, run_dir=None):
    steps = int(np.ceil(scenario.route_length / (speed * scenario.dt)))
    return Plan(speeds=np.full((steps, scenario.n_robots), speed), details={"run_dir": run_dir})


def policy(scenario, speed=3.0, run_dir=None):
    return lambda robots, adversaries, t: (np.full(scenario.n_robots, speed), None)
'''


@pytest.fixture
def plugin(tmp_path, monkeypatch):
    """Register two methods from a module on a temporary path, and remove them afterwards."""
    (tmp_path / "covermove_test_plugin.py").write_text(textwrap.dedent(PLUGIN))
    monkeypatch.syspath_prepend(str(tmp_path))
    speed = Option("speed", registry.parse_float("--speed"), registry.positive_number("speed"), "a common speed")
    added = [
        register(Method("steady", "covermove_test_plugin", "a steady pace", options=(speed,))),
        register(
            Method("steady-policy", "covermove_test_plugin", "a learned run", closed_loop=True, argument="run_dir")
        ),
    ]
    monkeypatch.chdir(tmp_path)
    yield added
    for method in added:
        METHODS.pop(method.name)


def run(capsys, *argv: str) -> tuple[int, str, str]:
    rc = main(list(argv))
    out = capsys.readouterr()
    return rc, out.out, out.err


def test_no_method_name_in_the_cli_report_or_adaptation():
    """The CLI, the report and the adaptation experiment name no method: they ask the registry."""
    for name in ("cli.py", "compare.py", "adaptation.py"):
        text = (SRC / name).read_text()
        for method in ("exact", "baseline", "full-speed", "full_speed"):
            assert not re.search(rf"\b{method}\b", text), (name, method)


def test_a_new_method_plugs_in_with_its_options(plugin, capsys):
    """A registered method gets its CLI flag, validation, compare rows and a closed-loop adaptation run."""
    rc, out, err = run(capsys, "solve", "M1", "--method", "steady", "--speed", "2.5", "--json")
    assert rc == 0, err
    data = json.loads(out)
    assert data["method"] == "steady" and data["finished"] and data["steps"] == 20
    rc, _, err = run(capsys, "solve", "M1", "--method", "steady", "--speed", "-1")
    assert rc == 2 and err.count("\n") == 1 and "speed" in err
    rc, _, err = run(capsys, "solve", "M1", "--method", "baseline", "--speed", "2")
    assert rc == 2 and "--speed does not apply to --method baseline" in err
    rc, out, err = run(capsys, "compare", "M1", "--methods", "exact,steady", "--speed", "1.5", "--out", "cmp")
    assert rc == 0, err
    rows = json.loads(Path("cmp/costs.json").read_text())
    assert [r["method"] for r in rows] == ["exact", "steady"]
    assert rows[1]["steps"] == 34 and "above optimum" in Path("cmp/costs.md").read_text()
    # A method with an argument (like a learned policy:RUN_DIR) and a closed-loop policy.
    rc, out, err = run(capsys, "solve", "M1", "--method", "steady-policy:runs/a", "--move", "3:22", "--json")
    assert rc == 0, err
    data = json.loads(out)
    assert data["details"]["mode"] == "closed loop" and data["finished"]


def test_unknown_methods_and_options_are_clean_errors():
    """Unknown names, arguments where none is taken, and options a method does not take are CovermoveErrors."""
    with pytest.raises(CovermoveError, match="unknown method"):
        get_method("simplex")
    with pytest.raises(CovermoveError, match="takes no ':' argument"):
        get_method("exact:x")
    with pytest.raises(CovermoveError, match="does not take 'speed_levels'"):
        solve("M1", "full-speed", speed_levels=6)
    for bad in (0, -1, 2.5, True, "3"):
        with pytest.raises(CovermoveError, match="speed levels"):
            solve("M1", "exact", speed_levels=bad)
    for bad in (float("nan"), float("inf"), -1.0, 0):
        with pytest.raises(CovermoveError, match="max_transitions"):
            solve("M1", "exact", max_transitions=bad)


def test_registry_declarations():
    """Each shipped method says what it is: the exact optimum certifies and is closed-loop; the others are not."""
    exact, _ = get_method("exact")
    assert exact.closed_loop and exact.certifies_optimum
    assert set(exact.option_names) == {"speed_levels", "max_transitions"}
    baseline, _ = get_method("baseline")
    assert not baseline.closed_loop and not baseline.certifies_optimum and baseline.option_names == ("speed_levels",)
    with pytest.raises(CovermoveError, match="open-loop"):
        baseline.policy(None)
    missing = Method("needs-extra", "covermove.solvers.full_speed", "x", requires=(("no_such_package_xyz", "minlp"),))
    with pytest.raises(CovermoveError, match=r"pip install 'covermove\[minlp\]'"):
        missing.load()
