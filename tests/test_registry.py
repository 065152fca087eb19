"""The method registry: methods declare their options and nature; the CLI, compare and adaptation ask them."""

from __future__ import annotations

import ast
import inspect
import json
import re
import textwrap
from pathlib import Path

import pytest

import covermove.solvers as registry_solvers
from covermove import checks
from covermove.cli import main
from covermove.errors import CovermoveError, ProblemTooLarge
from covermove.route.scenario import load_scenario
from covermove.solvers import METHODS, Method, Option, Plan, WorkEstimate, get_method, register, solve

SRC = Path(__file__).resolve().parents[1] / "src" / "covermove"

PLUGIN = '''
"""A method written outside covermove: a fixed common speed, as an open- and a closed-loop method."""

import numpy as np

from covermove.solvers.result import Plan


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
    speed = Option("speed", checks.POSITIVE, "a common speed")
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
    assert rows[1]["steps"] == 34 and "above the optimum" in Path("cmp/costs.md").read_text()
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
    """Each shipped method says what it is: the exact optimum is closed-loop; the baseline is not."""
    exact, _ = get_method("exact")
    assert exact.closed_loop
    assert set(exact.option_names) == {"speed_levels", "max_transitions", "kernel"}
    baseline, _ = get_method("baseline")
    assert not baseline.closed_loop and baseline.option_names == ("speed_levels",)
    with pytest.raises(CovermoveError, match="open-loop"):
        baseline.policy(None)
    missing = Method("needs-extra", "covermove.solvers.full_speed", "x", requires=(("no_such_package_xyz", "minlp"),))
    with pytest.raises(CovermoveError, match=r"pip install 'covermove\[minlp\]'"):
        missing.load()


def test_the_registry_is_true():
    """Every declared option is a keyword of the module's ``plan`` (and ``policy``, ``estimate`` where it has
    them); ``solve`` names no method; the solver modules reach into no other module's private names."""
    for method in METHODS.values():
        try:
            module = method.load()
        except CovermoveError:  # an optional package is missing
            continue
        closed_loop = [module.policy] if method.closed_loop else []
        entry_points = [module.plan, *closed_loop, getattr(module, "estimate", None)]
        for function in filter(None, entry_points):
            takes = inspect.signature(function).parameters
            for name in method.option_names:
                assert name in takes, (method.name, function.__name__, name)
    text = (SRC / "solvers" / "__init__.py").read_text()
    for method in METHODS:
        assert not re.search(rf"[\"']{method}[\"']|\b{method}\.", text), method
    for path in [SRC / "methods.py", *sorted((SRC / "solvers").glob("*.py"))]:
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.ImportFrom) and (node.module or "").startswith("covermove"):
                private = [a.name for a in node.names if a.name.startswith("_") and a.name != "_kernels"]
                assert not private, (path.name, node.module, private)
            if isinstance(node, ast.Attribute) and isinstance(node.value, ast.Name) and node.value.id in METHOD_MODULES:
                assert not node.attr.startswith("_") or node.value.id == "_kernels", (path.name, ast.unparse(node))


METHOD_MODULES = {"exact", "groups", "baseline", "lattice", "minlp", "surrogate", "full_speed", "methods", "registry"}


def test_method_estimate_asks_the_module():
    """``Method.estimate`` is the module's estimate (what ``solve`` announces and refuses by), or ``None``."""
    scenario = load_scenario("M2", n_robots=4)
    exact, _ = get_method("exact")
    work = exact.estimate(scenario)
    assert isinstance(work, WorkEstimate) and work.seconds > 0 and "transitions" in work.describe()
    assert work == exact.load().estimate(scenario) and work.kernel == "numba"
    assert exact.estimate(scenario, kernel="numpy").kernel == "numpy"
    assert get_method("baseline")[0].estimate(scenario) is None
    assert get_method("groups")[0].estimate(scenario, groups=2).splits == 3
    with pytest.raises(ProblemTooLarge) as refused:
        exact.estimate(scenario, max_transitions=1e3)
    with pytest.raises(ProblemTooLarge) as by_solve:
        solve(scenario, "exact", max_transitions=1e3)
    assert str(refused.value) == str(by_solve.value) and "\n" not in str(refused.value)
    with pytest.raises(CovermoveError, match="does not take 'groups'"):
        exact.estimate(scenario, groups=2)


def test_plan_lives_beside_the_results():
    from covermove.solvers import result

    assert Plan is result.Plan and registry_solvers.Plan is result.Plan
    assert registry_solvers.SolveResult is result.SolveResult


BAD_LIMITS = [float("nan"), float("inf"), -1.0, 0, "1e9", True, [1e9]]


@pytest.mark.parametrize("value", BAD_LIMITS, ids=repr)
def test_bad_limits_are_one_line_errors_naming_the_option(value):
    """In Python too: NaN, infinity, strings, bools are refused (NaN used to mean "no limit")."""
    from covermove.solvers import exact, groups

    scenario = load_scenario("M1", n_robots=2)
    z = scenario.reference_positions
    calls = {
        "max_transitions": [
            lambda: exact.plan(scenario, z, max_transitions=value),
            lambda: exact.estimate(scenario, max_transitions=value),
            lambda: exact.ExactPolicy(scenario, max_transitions=value),
            lambda: groups.plan(scenario, z, max_transitions=value),
            lambda: solve(scenario, "exact", max_transitions=value),
        ],
        "memory_limit": [
            lambda: exact.plan(scenario, z, memory_limit=value),
            lambda: exact.solve_lattice(scenario, z, memory_limit=value),
            lambda: groups.plan(scenario, z, memory_limit=value),
        ],
    }
    for option, attempts in calls.items():
        for attempt in attempts:
            with pytest.raises(CovermoveError, match=option) as info:
                attempt()
            assert "\n" not in str(info.value) and not isinstance(info.value, ProblemTooLarge)
