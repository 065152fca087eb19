"""The bad-input contract of the command line and the Python API, on explicit and generated inputs.

* CLI: every ``covermove`` invocation either succeeds (exit 0; with ``--json`` exactly one line of strict JSON on
  stdout) or fails with exit status 2 and exactly one line on stderr (``covermove: error: …``, or argparse's
  ``covermove CMD: error: …``): never a traceback, an uncaught exception or a warning beside the error line.
* API: bad input raises :class:`covermove.errors.CovermoveError` with a message; never another exception, and
  never a number computed from invalid input (such as risk 0 from a NaN adversary position).
* Resource guards: problems that cannot be solved in memory or time are refused quickly, not attempted.

Most CLI checks call ``covermove.cli.main`` in-process (fast); the process contract and the resource guards run
``python -m covermove.cli`` (and the ``covermove`` script) as subprocesses under a memory limit.
"""

from __future__ import annotations

import contextlib
import datetime as dt
import io
import json
import math
import os
import re
import resource
import subprocess
import sys
import tempfile
import time
import traceback
import warnings
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from covermove.cli import main
from covermove.errors import CovermoveError

FUZZ: dict[str, Any] = {
    "deadline": None,
    "derandomize": True,
    "database": None,
    "suppress_health_check": [
        HealthCheck.too_slow,
        HealthCheck.data_too_large,
        HealthCheck.filter_too_much,
        HealthCheck.large_base_example,
    ],
}
NAN, INF = float("nan"), float("inf")
QUICK_SECONDS = 5.0  # generous: the target for a refusal is well under a second
MEMORY_LIMIT = 4 << 30  # address-space limit of the subprocesses: a runaway allocation fails instead of swapping
IGNORED_WARNINGS = (DeprecationWarning, PendingDeprecationWarning, ImportWarning, ResourceWarning)  # hidden by default
ERROR_LINE = re.compile(r"^covermove(?: [\w-]+)?: error")
SCRIPT = Path(sys.executable).with_name("covermove")

M1_TOML = """\
name = "m1-file"
route_length = 50
n_robots = 3
max_speed = 3.0
dt = 1.0
time_penalty = 1.0
guard_strength = 0.6
risk_scale = 1.0
max_steps = 100
allow_reverse = false

[[adversaries]]
name = "red"
positions = [20, 21, 22, 23, 24, 25, 26, 27, 28, 29, 30]
reference = 25
left = 12
right = 12
peak = 12
"""

OK_TOML = """\
name = "ok"
route_length = 30
n_robots = 2
max_speed = 3.0
time_penalty = 1.0
guard_strength = 0.6
max_steps = 40

[[adversaries]]
name = "red"
position = 15
left = 6
right = 6
peak = 8
"""


def m1_with(**values: str) -> str:
    """``M1_TOML`` with top-level values replaced (given as TOML text) or added before the adversary table."""
    text = M1_TOML
    for key, value in values.items():
        line = f"{key} = {value}"
        pattern = re.compile(rf"^{key} = .*$", re.MULTILINE)
        if pattern.search(text):
            text = pattern.sub(lambda _, line=line: line, text, count=1)
        else:
            text = text.replace("\n[[adversaries]]", f"{line}\n\n[[adversaries]]", 1)
    return text


def nested(depth: int, leaf: str = "0", open_: str = "[", close: str = "]") -> str:
    return open_ * depth + leaf + close * depth


# --------------------------------------------------------------------------- running the CLI


@dataclass
class Run:
    """One invocation of the command line and everything it did."""

    argv: list[str]
    rc: int | None = None
    out: str = ""
    err: str = ""
    exc: str | None = None  # "Type: message (at file:line)" of an exception that escaped main
    warnings: list[str] = field(default_factory=list)
    seconds: float = 0.0
    timed_out: bool = False

    def describe(self) -> str:
        argv = [a if len(a) <= 80 else a[:60] + f"…<{len(a)} chars>" for a in self.argv]
        parts = [f"argv={argv!r}", f"rc={self.rc!r}", f"{self.seconds:.2f} s"]
        if self.timed_out:
            parts.append("TIMED OUT")
        if self.exc:
            parts.append(f"exception={self.exc}")
        if self.warnings:
            parts.append(f"warnings={self.warnings[:3]!r}")
        parts.append(f"stderr={self.err[-700:]!r}")
        parts.append(f"stdout={self.out[:200]!r}")
        return " ".join(parts)


def _exception_text(exc: BaseException) -> str:
    frames = traceback.extract_tb(exc.__traceback__)
    where = f" (at {Path(frames[-1].filename).name}:{frames[-1].lineno})" if frames else ""
    return f"{type(exc).__name__}: {str(exc)[:300]}{where}"


def run_cli(argv: Sequence[str]) -> Run:
    """``covermove.cli.main(argv)`` in-process, with stdout, stderr and warnings captured."""
    run = Run([str(a) for a in argv])
    out, err = io.StringIO(), io.StringIO()
    start = time.perf_counter()
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
            try:
                run.rc = main(run.argv)
            except SystemExit as exc:  # argparse: --help, --version and usage errors
                code = exc.code
                run.rc = 0 if code is None else code if isinstance(code, int) else 1
                if isinstance(code, str):
                    print(code, file=sys.stderr)
            except Exception as exc:  # anything else escaping main breaks the contract
                run.exc = _exception_text(exc)
    run.seconds = time.perf_counter() - start
    run.out, run.err = out.getvalue(), err.getvalue()
    run.warnings = [
        f"{w.category.__name__}: {str(w.message)[:200]}" for w in caught if not issubclass(w.category, IGNORED_WARNINGS)
    ]
    return run


def _limit_memory() -> None:
    _, hard = resource.getrlimit(resource.RLIMIT_AS)
    resource.setrlimit(resource.RLIMIT_AS, (MEMORY_LIMIT, hard))


def run_process(argv: Sequence[str], cwd: Path, timeout: float = 20.0, script: bool = False) -> Run:
    """The command line as a real process (``python -m covermove.cli`` or the ``covermove`` script)."""
    run = Run([str(a) for a in argv])
    command = [str(SCRIPT)] if script else [sys.executable, "-m", "covermove.cli"]
    env = {**os.environ, "OPENBLAS_NUM_THREADS": "1", "OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}
    start = time.perf_counter()
    try:
        proc = subprocess.run(
            [*command, *run.argv],
            cwd=cwd,
            capture_output=True,
            text=True,
            timeout=timeout,
            env=env,
            preexec_fn=_limit_memory,
        )
    except subprocess.TimeoutExpired as exc:
        run.timed_out = True
        run.out = exc.stdout.decode(errors="replace") if isinstance(exc.stdout, bytes) else exc.stdout or ""
        run.err = exc.stderr.decode(errors="replace") if isinstance(exc.stderr, bytes) else exc.stderr or ""
    else:
        run.rc, run.out, run.err = proc.returncode, proc.stdout, proc.stderr
    run.seconds = time.perf_counter() - start
    return run


def _reject_constant(token: str) -> Any:
    raise ValueError(f"non-finite number {token} in the JSON output")


def strict_json(text: str) -> Any:
    """``json.loads`` that refuses NaN, Infinity and -Infinity (not JSON, though Python writes them)."""
    return json.loads(text, parse_constant=_reject_constant)


def _is_number(value: Any) -> bool:
    return isinstance(value, int | float) and not isinstance(value, bool)


def check_result_json(data: Any, where: str) -> None:
    """The JSON result of ``solve``/``simulate --json`` is complete and consistent."""
    assert isinstance(data, dict), f"--json did not print an object: {where}"
    for key in ("method", "scenario", "positions", "cost", "risk", "time_penalty", "steps", "n_robots", "finished"):
        assert key in data, f"--json output lacks {key!r}: {where}"
    trajectory = data.get("trajectory")
    assert isinstance(trajectory, dict), f"--json output lacks the trajectory: {where}"
    steps, n = data["steps"], data["n_robots"]
    assert isinstance(steps, int) and isinstance(n, int), f"steps and n_robots must be integers: {where}"
    assert steps == len(trajectory["speeds"]) == len(trajectory["guards"]), f"steps != len(speeds): {where}"
    assert len(trajectory["positions"]) == steps + 1, f"positions need steps + 1 rows: {where}"
    assert all(len(row) == n for key in ("positions", "speeds", "guards") for row in trajectory[key]), where
    assert isinstance(data["finished"], bool), f"finished must be true or false: {where}"
    for key in ("risk", "time_penalty"):
        assert _is_number(data[key]), f"{key} is not a number: {where}"
    cost = data["cost"]
    if data["finished"]:
        assert _is_number(cost) and math.isfinite(cost), f"a finished run needs a finite cost: {where}"
    else:  # an unfinished episode is no crossing: no cost, no gap (docs/model.md §2.7, §8)
        assert cost is None and data.get("gap") is None, f"an unfinished run must not have a cost: {where}"
        final = data.get("robot_final_positions")
        assert isinstance(final, list) and len(final) == n, f"an unfinished run says where the robots got: {where}"
        assert final == trajectory["positions"][-1], f"robot_final_positions is the last row: {where}"
        cost = data.get("accumulated_cost")
    if cost is not None:
        assert _is_number(cost), f"the accumulated cost is not a number: {where}"
        assert cost == pytest.approx(data["risk"] + data["time_penalty"], rel=1e-9, abs=1e-9), where


def check_contract(run: Run, json_output: bool = False) -> Any:
    """Exit 0, or exit 2 with one ``covermove…: error`` line; nothing else. Returns the parsed ``--json`` object."""
    where = run.describe()
    assert run.exc is None, f"an exception escaped main: {where}"
    assert not run.timed_out, f"the command did not finish: {where}"
    assert "Traceback" not in run.err, f"a traceback on stderr: {where}"
    assert not run.warnings, f"warnings on stderr: {where}"
    assert run.rc in (0, 2), f"exit status {run.rc!r}, expected 0 or 2: {where}"
    if run.rc == 2:
        lines = run.err.splitlines()
        assert len(lines) == 1, f"a refusal needs exactly one line on stderr, got {len(lines)}: {where}"
        assert ERROR_LINE.match(lines[0]), f"the error line must start with 'covermove: error': {where}"
        return None
    if not json_output:
        return None
    lines = run.out.splitlines()
    assert len(lines) == 1, f"--json must print exactly one line, got {len(lines)}: {where}"
    try:
        data = strict_json(lines[0])
    except ValueError as exc:
        raise AssertionError(f"--json printed no strict JSON ({exc}): {where}") from None
    check_result_json(data, where)
    return data


def check_refused(run: Run, quick: bool = True) -> None:
    """Bad input: exit 2 with one error line (and, by default, quickly)."""
    check_contract(run)
    assert run.rc == 2, f"bad input was accepted (exit {run.rc}): {run.describe()}"
    if quick:
        assert run.seconds < QUICK_SECONDS, f"the refusal took {run.seconds:.1f} s: {run.describe()}"


def expect_refusal(call: Callable[[], Any], what: str) -> CovermoveError:
    """``call()`` must raise CovermoveError with a message: not another exception, and not return."""
    problem = None
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            value = call()
    except CovermoveError as exc:
        assert str(exc).strip(), f"{what}: CovermoveError without a message"
        return exc
    except Exception as exc:
        problem = f"{what}: raised {_exception_text(exc)}; expected CovermoveError"
    else:
        problem = f"{what}: accepted bad input and returned {_short(value)}"
    pytest.fail(problem)


def _short(value: Any) -> str:
    text = repr(getattr(value, "cost", value))
    return text if len(text) < 200 else text[:200] + "…"


# --------------------------------------------------------------------------- input files

DEEP_TOML = 10_000
DEEP_JSON = 100_000


def _plan(**parts: Any) -> str:
    return json.dumps({"speeds": [[3, 3, 3], [3, 3, 3]], **parts})


TOML_FILES: dict[str, str | bytes] = {
    "deep_start.toml": m1_with(start=nested(DEEP_TOML)),
    "deep_positions.toml": M1_TOML.replace("positions = [20, 21", "positions = " + nested(DEEP_TOML, "25") + "\n#"),
    "deep_inline_table.toml": m1_with(extra=nested(DEEP_TOML // 2, "1", "{a = ", "}")),
    "deep_name.toml": m1_with(name=nested(DEEP_TOML, '"x"')),
    "huge_digits.toml": m1_with(route_length="9" * 5000),
    "n_robots_2e63.toml": m1_with(n_robots=str(2**63 - 1)),
    "n_robots_1e30.toml": m1_with(n_robots=str(10**30)),
    "route_nan.toml": m1_with(route_length="nan"),
    "route_inf.toml": m1_with(route_length="inf"),
    "route_datetime.toml": m1_with(route_length="1979-05-27T07:32:00Z"),
    "start_nan.toml": m1_with(start="[nan, 0, 0]"),
    "position_inf.toml": M1_TOML.replace(
        "positions = [20, 21, 22, 23, 24, 25, 26, 27, 28, 29, 30]", "position = inf"
    ).replace("reference = 25\n", ""),
    "empty_adversaries.toml": M1_TOML.split("\n[[adversaries]]")[0] + "\nadversaries = []\n",
    "empty.toml": "",
    "utf16.toml": M1_TOML.encode("utf-16"),
    "binary.toml": bytes(range(256)) * 4,
}
TOML_COMMANDS = {
    "scenarios": ["scenarios", "@FILE"],
    "baseline": ["solve", "@FILE", "--method", "baseline", "--json"],
    "full-speed": ["solve", "@FILE", "--method", "full-speed", "--json"],
}

PLAN_FILES: dict[str, str | bytes] = {
    "deep_speeds.json": '{"speeds": ' + nested(DEEP_JSON, "") + "}",
    "deep_speeds_leaf.json": '{"speeds": ' + nested(DEEP_JSON, "3") + "}",
    "deep_positions.json": '{"speeds": [[3, 3, 3]], "positions": ' + nested(DEEP_JSON, "25") + "}",
    "deep_guards.json": '{"speeds": [[3, 3, 3]], "guards": ' + nested(DEEP_JSON, "0") + "}",
    "deep_object.json": '{"speeds": ' + nested(DEEP_JSON, "1", '{"a": ', "}") + "}",
    "speeds_1e400.json": '{"speeds": [[1e400, 3, 3]]}',
    "speeds_nan.json": '{"speeds": [[NaN, 3, 3]]}',
    "speeds_infinity.json": '{"speeds": [[Infinity, 3, 3]]}',
    "speeds_minus_infinity.json": '{"speeds": [[-Infinity, 3, 3]]}',
    "speeds_empty_row.json": '{"speeds": [[]]}',
    "speeds_ragged.json": '{"speeds": [[3, 3, 3], [3]]}',
    "speeds_strings.json": '{"speeds": [["a", "b", "c"]]}',
    "speeds_numeric_strings.json": '{"speeds": [["3", "3", "3"]]}',
    "speeds_bool.json": '{"speeds": [[true, true, true]]}',
    "speeds_null.json": '{"speeds": [[null, 3, 3]]}',
    "speeds_object.json": '{"speeds": {"0": [3, 3, 3]}}',
    "speeds_row_objects.json": '{"speeds": [{"a": 3}, {"b": 3}, {"c": 3}]}',
    "speeds_3d.json": '{"speeds": [[[3], [3], [3]]]}',
    "speeds_null_rows.json": '{"speeds": null}',
    "guards_5.json": _plan(guards=[[5, 0, 0], [0, 0, 0]]),
    "guards_minus_2.json": _plan(guards=[[-2, 0, 0], [0, 0, 0]]),
    "guards_half.json": _plan(guards=[[0.5, 0, 0], [0, 0, 0]]),
    "guards_bool.json": _plan(guards=[[True, False, True], [True, False, True]]),
    "guards_strings.json": _plan(guards=[["a", "b", "c"], ["a", "b", "c"]]),
    "guards_nan.json": '{"speeds": [[3, 3, 3]], "guards": [[NaN, 0, 0]]}',
    "guards_1e400.json": '{"speeds": [[3, 3, 3]], "guards": [[1e400, 0, 0]]}',
    "guards_empty_row.json": '{"speeds": [[3, 3, 3]], "guards": [[]]}',
    "guards_ragged.json": _plan(guards=[[0, 0, 0], [0]]),
    "guards_object.json": _plan(guards={"a": 1}),
    "guards_rows_short.json": _plan(guards=[[0, 0, 0]]),
    "top_list.json": "[[3, 3, 3]]",
    "top_number.json": "3",
    "top_string.json": '"speeds"',
    "top_null.json": "null",
    "top_true.json": "true",
    "empty.json": "",
    "utf16.json": _plan().encode("utf-16"),
    "binary.json": bytes(range(256)) * 4,
    "positions_nan.json": '{"speeds": [[3, 3, 3], [3, 3, 3]], "positions": [NaN]}',
    "positions_infinity.json": '{"speeds": [[3, 3, 3]], "positions": [Infinity]}',
    "positions_1e400.json": '{"speeds": [[3, 3, 3]], "positions": [1e400]}',
    "positions_outside.json": _plan(positions=[45]),
    "positions_wrong_count.json": _plan(positions=[25, 25]),
    "positions_empty.json": _plan(positions=[]),
    "positions_mixed.json": _plan(positions=[[25], 25]),
    "positions_mixed_scalar_first.json": _plan(positions=[25, [25]]),
    "positions_ragged.json": _plan(positions=[[25], [25, 30]]),
    "positions_bool.json": _plan(positions=[True]),
    "positions_string.json": _plan(positions="25"),
    "positions_object.json": _plan(positions={"red": 25}),
    "schedule_nan.json": '{"speeds": [[3, 3, 3], [3, 3, 3]], "positions": [[25], [NaN]]}',
    "schedule_outside.json": _plan(positions=[[25], [45]]),
    "schedule_empty_rows.json": _plan(positions=[[], []]),
    "solve_output_nan_speeds.json": '{"trajectory": {"speeds": [[NaN, 3, 3]]}, "positions": [25]}',
    "solve_output_nan_schedule.json": (
        '{"trajectory": {"speeds": [[3, 3, 3], [3, 3, 3]]}, "positions": [25], "adversary_schedule": [[25], [NaN]]}'
    ),
    "solve_output_trajectory_list.json": '{"trajectory": [[3, 3, 3]], "speeds": 5}',
}

OTHER_FILES: dict[str, str | bytes] = {
    "ok.toml": OK_TOML,
    "plan_ok.json": _plan(),
    "big.toml": m1_with(n_robots="1000", route_length="1e300"),
    "tiny_dt.toml": m1_with(dt="1e-12"),
    "long.toml": m1_with(route_length="1e12"),
    "short.toml": m1_with(max_steps="5"),
    "tiny_speed.toml": m1_with(max_speed="5e-324"),
    "long_name.toml": m1_with(name='"' + "x" * 5000 + '"'),
}


def write_inputs(folder: Path) -> Path:
    for name, content in {**TOML_FILES, **PLAN_FILES, **OTHER_FILES}.items():
        path = folder / name
        if isinstance(content, bytes):
            path.write_bytes(content)
        else:
            path.write_text(content)
    (folder / "adir").mkdir(exist_ok=True)
    return folder


@pytest.fixture(scope="module")
def inputs(tmp_path_factory) -> Path:
    """A folder with every input file of this module (read-only use)."""
    return write_inputs(tmp_path_factory.mktemp("contract_inputs"))


@pytest.fixture(scope="module", autouse=True)
def _matplotlib_ready():
    """Build matplotlib's font cache first, so that its one-off log line never lands in a checked stderr."""
    from matplotlib import font_manager

    assert font_manager.fontManager is not None


@pytest.fixture
def workdir(tmp_path, monkeypatch) -> Path:
    """A fresh current folder for what a command writes (--plot, compare --out)."""
    monkeypatch.chdir(tmp_path)
    return tmp_path


def resolve(argv: Sequence[str], folder: Path) -> list[str]:
    """``@name`` stands for ``folder/name``."""
    return [str(folder / a[1:]) if a.startswith("@") else a for a in argv]


# --------------------------------------------------------------------------- explicit CLI cases

SIM = ["simulate", "M1", "--json"]
BAD_ARGV: dict[str, list[str]] = {
    # adversary positions on the command line
    **{
        f"solve {method} --positions={value}": ["solve", "M1", "--method", method, f"--positions={value}", "--json"]
        for method in ("baseline", "full-speed", "exact")
        for value in ("nan", "-nan", "inf", "-inf", "1e400", "45", "5", "25,25", "", "x", "25;26")
    },
    **{
        f"simulate --positions={value}": [*SIM, "--speeds", "3,3,3", f"--positions={value}"]
        for value in ("nan", "inf", "1e400", "45", "25,25", "x")
    },
    # speeds and guards on the command line
    **{
        f"simulate --speeds={value}": [*SIM, "--robots", "1", f"--speeds={value}"]
        for value in ("nan", "inf", "-inf", "1e400", "-1e400", "x", "3,3", "3;3,3")
    },
    **{
        f"simulate --speeds={value} (3 robots)": [*SIM, f"--speeds={value}"]
        for value in ("nan,3,3", "3,3,inf", "3,3,1e400", "3,3,3;3", "a,b,c", "3,3")
    },
    **{
        f"simulate --guards={value}": [*SIM, "--speeds", "3,3,3", f"--guards={value}"]
        for value in ("5,0,0", "-2,0,0", "0.5,0,0", "nan,0,0", "inf,0,0", "1e400,0,0", "0,0", "a,0,0", "0,0,0;0,0,0")
    },
    # --move
    **{
        f"solve {method} --move={value}": ["solve", "M1", "--method", method, f"--move={value}", "--json"]
        for method in ("exact", "baseline")
        for value in (
            "²:25",
            "٣:25",
            "5:nan",
            "5:inf",
            "5:1e400",
            "-1:25",
            "1000:25",
            "100:25",
            "5:",
            ":25",
            "5:25,25",
            "5.0:25",
            "x:25",
            "5:45",
            "5:²",
        )
    },
    "solve --move -1:25 (an option to argparse)": ["solve", "M1", "--move", "-1:25"],
    # options a method does not take, and bad option values
    "full-speed --speed-levels 6": ["solve", "M1", "--method", "full-speed", "--speed-levels", "6"],
    "full-speed --speed-levels 3": ["solve", "M1", "--method", "full-speed", "--speed-levels", "3", "--json"],
    "baseline --max-transitions 10": ["solve", "M1", "--method", "baseline", "--max-transitions", "10"],
    "full-speed --max-transitions 10": ["solve", "M1", "--method", "full-speed", "--max-transitions", "10"],
    "full-speed --move + --speed-levels": [
        "solve",
        "M1",
        "--method",
        "full-speed",
        "--speed-levels",
        "6",
        "--move",
        "5:22",
    ],
    **{
        f"{method} --speed-levels {value}": ["solve", "M1", "--method", method, f"--speed-levels={value}"]
        for method in ("exact", "baseline")
        for value in ("0", "-1", "2.5", "x", "")
    },
    **{
        f"exact --max-transitions {value}": ["solve", "M1", f"--max-transitions={value}"]
        for value in ("nan", "inf", "0", "-1", "x", "1")
    },
    **{f"solve --robots {value}": ["solve", "M1", f"--robots={value}"] for value in ("0", "-1", "x", "1.5", "")},
    **{f"solve --method {value!r}": ["solve", "M1", "--method", value] for value in ("simplex", "", "FULL-SPEED")},
    # compare
    "compare --speed-levels -1": ["compare", "M1", "--speed-levels", "-1", "--out", "out"],
    "compare --speed-levels 0": ["compare", "M1", "--speed-levels", "0", "--out", "out"],
    "compare --speed-levels -1 full-speed": ["compare", "M1", "--methods", "full-speed", "--speed-levels=-1"],
    "compare --robots 0": ["compare", "M1", "--robots", "0", "--out", "out"],
    "compare unknown method": ["compare", "M1", "--methods", "simplex", "--out", "out"],
    "compare missing file": ["compare", "M1", "@missing.toml", "--out", "out"],
    # "--flag=--": argparse hands such a value over as a list (found by the generated argument lists)
    **{
        f"{command[0]} {flag}=--": [*command, f"{flag}=--"]
        for command, flag in (
            (["solve", "M1"], "--positions"),
            (["plot", "M1", "-o", "out.png"], "--positions"),
            (["simulate", "M1"], "--speeds"),
            (["simulate", "M1", "--speeds", "3,3,3"], "--guards"),
            (["simulate", "M1"], "--plan"),
            (["solve", "M1"], "--move"),
            (["solve", "M1"], "--robots"),
            (["solve", "M1"], "--plot"),
            (["compare", "M1", "--out", "out"], "--methods"),
        )
    },
    # scenarios and plan files that are not there
    "solve a directory": ["solve", "@adir"],
    "solve a missing file": ["solve", "@missing.toml"],
    "simulate --plan missing": [*SIM, "--plan", "@missing.json"],
    "simulate --plan a directory": [*SIM, "--plan", "@adir"],
    "plot --plan missing": ["plot", "M1", "--plan", "@missing.json", "-o", "out.png"],
}


@pytest.mark.parametrize("case", list(BAD_ARGV))
def test_bad_command_line_is_refused_with_one_line(case, inputs, workdir):
    """A bad command-line value exits 2 with exactly one error line, quickly."""
    check_refused(run_cli(resolve(BAD_ARGV[case], inputs)))


@pytest.mark.parametrize("command", list(TOML_COMMANDS))
@pytest.mark.parametrize("name", list(TOML_FILES))
def test_bad_scenario_file_is_refused_with_one_line(name, command, inputs, workdir):
    """A malformed, deeply nested, non-finite, huge or undecodable scenario file exits 2 with one error line."""
    argv = [str(inputs / name) if a == "@FILE" else a for a in TOML_COMMANDS[command]]
    check_refused(run_cli(argv))


@pytest.mark.parametrize("command", ["simulate", "plot"])
@pytest.mark.parametrize("name", [*PLAN_FILES, "missing.json", "adir"])
def test_bad_plan_file_is_refused_with_one_line(name, command, inputs, workdir):
    """A broken plan file (nesting, NaN/inf, types, shapes, bad positions, encoding) exits 2 with one error line."""
    plan = str(inputs / name)
    argv = [*SIM, "--plan", plan] if command == "simulate" else ["plot", "M1", "--plan", plan, "-o", "out.png"]
    run = run_cli(argv)
    check_refused(run)
    assert not (workdir / "out.png").exists(), f"a figure was written for a refused plan: {run.describe()}"


def test_compare_long_scenario_name_puts_no_warnings_on_stderr(inputs, workdir):
    """compare on a scenario whose name is 5000 characters long succeeds or refuses cleanly, with no warnings."""
    run = run_cli(["compare", str(inputs / "long_name.toml"), "--methods", "full-speed", "--out", "out"])
    check_contract(run)
    assert "Warning" not in run.err, run.describe()


def test_good_command_lines_still_work(inputs, workdir):
    """Valid invocations succeed with consistent JSON (a control for the refusal tests)."""
    cases = [
        ["solve", "M1", "--method", "exact", "--robots", "2", "--json"],
        ["solve", "M1", "--method", "baseline", "--speed-levels", "6", "--json"],
        ["solve", "M2", "--method", "full-speed", "--positions", "20,50", "--json"],
        ["solve", "M1", "--method", "exact", "--robots", "2", "--move", "5:22", "--json"],
        ["solve", "M1", "--method", "exact", "--max-transitions", "1e9", "--robots", "1", "--json"],
        ["simulate", "M1", "--plan", str(inputs / "plan_ok.json"), "--json"],
        ["simulate", "M1", "--speeds", "3,3,3;3,3,3", "--guards=0,-1,0;0,0,0", "--json"],
        ["solve", str(inputs / "ok.toml"), "--method", "exact", "--json"],
    ]
    for argv in cases:
        run = run_cli(argv)
        data = check_contract(run, json_output=True)
        assert run.rc == 0 and data is not None, run.describe()
    run = run_cli(["compare", "M1", "--methods", "baseline,full-speed", "--robots", "2", "--out", "out"])
    check_contract(run)
    assert run.rc == 0, run.describe()


# --------------------------------------------------------------------------- real processes and resource guards

PROCESS_CASES: dict[str, list[str]] = {
    "deep TOML": ["solve", "@deep_start.toml"],
    "deep plan JSON": ["simulate", "M1", "--plan", "@deep_speeds.json", "--json"],
    "--move ²:25": ["solve", "M1", "--move=²:25"],
    "full-speed --speed-levels 6": ["solve", "M1", "--method", "full-speed", "--speed-levels", "6"],
    "plan positions NaN": ["simulate", "M1", "--plan", "@positions_nan.json", "--json"],
    "compare --speed-levels 0": ["compare", "M1", "--speed-levels", "0", "--out", "out"],
}


@pytest.mark.parametrize("script", [False, True], ids=["python -m", "script"])
@pytest.mark.parametrize("case", list(PROCESS_CASES))
def test_bad_input_as_a_real_process(case, script, inputs, tmp_path):
    """As a real process, representative bad inputs exit 2 with exactly one stderr line and no traceback."""
    if script and not SCRIPT.is_file():
        pytest.skip(f"no covermove script at {SCRIPT}")
    check_refused(run_process(resolve(PROCESS_CASES[case], inputs), cwd=tmp_path, script=script))


GUARD_CASES: dict[str, list[str]] = {
    **{
        f"{name} {method}": ["solve", f"@{name}.toml", "--method", method, "--json"]
        for name in ("big", "tiny_dt", "long", "short", "tiny_speed")
        for method in ("exact", "baseline", "full-speed")
    },
    "exact --robots 1000000": ["solve", "M1", "--method", "exact", "--robots", "1000000"],
    "baseline --speed-levels 1000000": ["solve", "M1", "--method", "baseline", "--speed-levels", "1000000"],
    "exact --speed-levels 1000000": ["solve", "M1", "--method", "exact", "--speed-levels", "1000000"],
}


@pytest.mark.parametrize("case", list(GUARD_CASES))
def test_resource_guard_refuses_quickly(case, inputs, tmp_path):
    """An instance too large for memory or time (1000 robots on 1e300, dt 1e-12, L 1e12, …) is refused quickly."""
    run = run_process(resolve(GUARD_CASES[case], inputs), cwd=tmp_path, timeout=15)
    check_refused(run)


def test_compare_with_an_oversized_scenario_is_quick(inputs, tmp_path):
    """compare on 1000 robots over L = 1e300 refuses (per method or as a whole) quickly and keeps the contract."""
    run = run_process(["compare", str(inputs / "big.toml"), "--out", "out"], cwd=tmp_path, timeout=15)
    check_contract(run)
    assert run.seconds < QUICK_SECONDS, f"took {run.seconds:.1f} s: {run.describe()}"


def _team(value: str, n: int, rows: int) -> str:
    return ";".join([",".join([value] * n)] * rows)


BEST_GUARD_CASES: dict[str, list[str]] = {
    **{
        f"M3 full-speed {n} robots": ["solve", "M3", "--method", "full-speed", "--robots", str(n), "--json"]
        for n in (18, 40)
    },
    **{
        f"M3 simulate speed 2, {n} robots": [
            "simulate",
            "M3",
            "--robots",
            str(n),
            "--speeds",
            _team("2", n, 6),
            "--json",
        ]
        for n in (18, 40)
    },
    **{
        f"M3 simulate speed 1, {n} robots": [
            "simulate",
            "M3",
            "--robots",
            str(n),
            "--speeds",
            _team("1", n, 12),
            "--json",
        ]
        for n in (18, 40)
    },
}


@pytest.mark.parametrize("case", list(BEST_GUARD_CASES))
def test_best_guard_search_with_many_robots_is_quick(case, tmp_path):
    """Many robots in overlapping zones (M3): a valid result or a refusal, quickly, never MemoryError."""
    run = run_process(BEST_GUARD_CASES[case], cwd=tmp_path, timeout=15)
    check_contract(run, json_output=True)
    assert run.seconds < QUICK_SECONDS, f"took {run.seconds:.1f} s: {run.describe()}"


# --------------------------------------------------------------------------- Python API: adversary positions


def _m1():
    from covermove.route.scenario import load_scenario

    return load_scenario("M1")


def _full_speed(robots: np.ndarray, adversaries: np.ndarray, t: int) -> tuple[np.ndarray, None]:
    return np.full(len(robots), 3.0), None


def _api_solve(method: str) -> Callable[[Any], np.ndarray]:
    def call(z: Any) -> np.ndarray:
        from covermove.solvers import solve

        result = solve("M1", method, adversary_positions=z)
        return np.asarray(result.trajectory.adversary_positions)

    return call


def _api_replay(z: Any) -> np.ndarray:
    from covermove.route.trajectory import replay

    return replay(_m1(), z, [[3, 3, 3], [3, 3, 3]]).adversary_positions


def _api_replay_with_guards(z: Any) -> np.ndarray:
    from covermove.route.trajectory import replay

    return replay(_m1(), z, [[3, 3, 3], [3, 3, 3]], [[0, 0, 0], [0, 0, 0]]).adversary_positions


def _api_simulate(z: Any) -> np.ndarray:
    from covermove.route.trajectory import simulate

    return simulate(_m1(), _full_speed, adversary_positions=z).adversary_positions


def _gym_step(env: Any) -> dict[str, Any]:
    env.action_space.seed(0)
    return env.step(env.action_space.sample())[-1]


def _api_gym_make(z: Any) -> np.ndarray:
    import gymnasium as gym

    env = gym.make("covermove/Route-v0", scenario="M1", adversary_positions=z)
    try:
        env.reset(seed=0)
        return _gym_step(env)["adversary_positions"]
    finally:
        env.close()


def _api_gym_reset(z: Any) -> np.ndarray:
    import gymnasium as gym

    env = gym.make("covermove/Route-v0", scenario="M1")
    try:
        env.reset(seed=0, options={"adversary_positions": z})
        return _gym_step(env)["adversary_positions"]
    finally:
        env.close()


def _api_gym_move(z: Any) -> np.ndarray:
    import gymnasium as gym

    env = gym.make("covermove/Route-v0", scenario="M1")
    try:
        env.reset(seed=0)
        env.unwrapped.move_adversaries(z)
        return _gym_step(env)["adversary_positions"]
    finally:
        env.close()


def _pz_step(env: Any) -> np.ndarray:
    actions = {}
    for agent in env.agents:
        space = env.action_space(agent)
        space.seed(0)
        actions[agent] = space.sample()
    infos = env.step(actions)[-1]
    return np.array([info["adversary_positions"] for info in infos.values()])


def _api_parallel(z: Any) -> np.ndarray:
    import covermove

    env = covermove.parallel_env(scenario="M1", adversary_positions=z)
    env.reset(seed=0)
    return _pz_step(env)


def _api_parallel_reset(z: Any) -> np.ndarray:
    import covermove

    env = covermove.parallel_env(scenario="M1")
    env.reset(seed=0, options={"adversary_positions": z})
    return _pz_step(env)


def _api_parallel_move(z: Any) -> np.ndarray:
    import covermove

    env = covermove.parallel_env(scenario="M1")
    env.reset(seed=0)
    env.move_adversaries(z)
    return _pz_step(env)


def _vec_step(env: Any) -> np.ndarray:
    env.action_space.seed(0)
    return env.step(env.action_space.sample())[-1]["adversary_positions"]


def _api_vector(z: Any) -> np.ndarray:
    from covermove.envs.route import RouteVectorEnv

    env = RouteVectorEnv(4, scenario="M1", adversary_positions=z)
    env.reset(seed=0)
    return _vec_step(env)


def _api_vector_reset(z: Any) -> np.ndarray:
    from covermove.envs.route import RouteVectorEnv

    env = RouteVectorEnv(4, scenario="M1")
    env.reset(seed=0, options={"adversary_positions": z})
    return _vec_step(env)


def _api_vector_move(z: Any) -> np.ndarray:
    from covermove.envs.route import RouteVectorEnv

    env = RouteVectorEnv(4, scenario="M1")
    env.reset(seed=0)
    env.move_adversaries(z)
    return _vec_step(env)


PLACEMENT_APIS: dict[str, Callable[[Any], np.ndarray]] = {
    "solve(exact)": _api_solve("exact"),
    "solve(baseline)": _api_solve("baseline"),
    "solve(full-speed)": _api_solve("full-speed"),
    "replay": _api_replay,
    "replay(guards)": _api_replay_with_guards,
    "simulate": _api_simulate,
    "gym.make": _api_gym_make,
    "env.reset(options)": _api_gym_reset,
    "env.move_adversaries": _api_gym_move,
    "parallel_env": _api_parallel,
    "parallel.reset(options)": _api_parallel_reset,
    "parallel.move_adversaries": _api_parallel_move,
    "RouteVectorEnv": _api_vector,
    "vector.reset(options)": _api_vector_reset,
    "vector.move_adversaries": _api_vector_move,
}
SCHEDULE_APIS = ("replay", "replay(guards)", "simulate")
VECTOR_APIS = ("RouteVectorEnv", "vector.reset(options)", "vector.move_adversaries")

BAD_PLACEMENTS: dict[str, Any] = {
    "nan": [NAN],
    "inf": [INF],
    "-inf": [-INF],
    "1e400": [float("1e400")],
    "zone past L": [45],
    "zone before 0": [5],
    "two values": [25, 25],
    "empty": [],
    "string": ["a"],
    "None": [None],
    "ragged": [[25], [25, 30]],
    "mixed": [25, [25]],
    "3-d": [[[25]]],
    "nan array": np.array([NAN]),
}
BAD_SCHEDULES: dict[str, Any] = {
    "schedule nan": [[25], [NAN]],
    "schedule inf": [[25], [INF]],
    "schedule zone past L": [[25], [45]],
    "schedule ragged": [[25], [25, 30]],
    "schedule mixed": [[25], 25],
    "schedule two columns": [[25, 25], [25, 25]],
    "schedule empty rows": [[], []],
}
BAD_BATCHES: dict[str, Any] = {
    "batch nan": [[25], [25], [25], [NAN]],
    "batch zone past L": [[25], [25], [25], [45]],
    "batch wrong rows": [[25], [25]],
    "batch ragged": [[25], [25], [25], [25, 30]],
}


@pytest.mark.parametrize("api", list(PLACEMENT_APIS))
def test_api_honours_valid_adversary_positions(api):
    """adversary_positions=[22] is accepted and used, by every entry point that takes it (a control)."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        observed = PLACEMENT_APIS[api]([22])
    assert np.size(observed) > 0 and np.allclose(observed, 22.0), observed


@pytest.mark.parametrize("z", list(BAD_PLACEMENTS))
@pytest.mark.parametrize("api", list(PLACEMENT_APIS))
def test_api_refuses_bad_adversary_positions(api, z):
    """NaN, infinite, off-route, wrongly counted or shaped adversary positions raise CovermoveError everywhere."""
    expect_refusal(lambda: PLACEMENT_APIS[api](BAD_PLACEMENTS[z]), f"{api}(adversary_positions={z})")


@pytest.mark.parametrize("z", list(BAD_SCHEDULES))
@pytest.mark.parametrize("api", SCHEDULE_APIS)
def test_api_refuses_bad_adversary_schedules(api, z):
    """A per-step adversary schedule with a NaN, off-route, ragged or mixed row raises CovermoveError."""
    expect_refusal(lambda: PLACEMENT_APIS[api](BAD_SCHEDULES[z]), f"{api}(adversary_positions={z})")


@pytest.mark.parametrize("z", list(BAD_BATCHES))
@pytest.mark.parametrize("api", VECTOR_APIS)
def test_vector_env_refuses_bad_batches_of_positions(api, z):
    """One placement per sub-environment with a NaN, off-route or misshapen row raises CovermoveError."""
    expect_refusal(lambda: PLACEMENT_APIS[api](BAD_BATCHES[z]), f"{api}(adversary_positions={z})")


# --------------------------------------------------------------------------- Python API: options and plans

BAD_SOLVE_OPTIONS: dict[str, tuple[Any, dict[str, Any]]] = {
    "full-speed speed_levels=6": ("full-speed", {"speed_levels": 6}),
    "full-speed speed_levels=3": ("full-speed", {"speed_levels": 3}),
    "full-speed max_transitions=10": ("full-speed", {"max_transitions": 10}),
    "baseline max_transitions=10": ("baseline", {"max_transitions": 10}),
    "exact max_transitions=nan": ("exact", {"max_transitions": NAN}),
    "exact max_transitions=-1": ("exact", {"max_transitions": -1}),
    "exact max_transitions='10'": ("exact", {"max_transitions": "10"}),
    "exact bogus=1": ("exact", {"bogus": 1}),
    "baseline bogus=1": ("baseline", {"bogus": 1}),
    "full-speed bogus=1": ("full-speed", {"bogus": 1}),
    **{
        f"{method} speed_levels={value!r}": (method, {"speed_levels": value})
        for method in ("exact", "baseline")
        for value in (0, -1, 2.5, True, "6", NAN)
    },
    "method None": (None, {}),
    "method ['exact']": (["exact"], {}),
    "method 3": (3, {}),
    "method 'EXACT'": ("EXACT", {}),
}


@pytest.mark.parametrize("case", list(BAD_SOLVE_OPTIONS))
def test_solve_refuses_bad_options(case):
    """solve() raises CovermoveError for an option the method does not take or an invalid option value."""
    from covermove.solvers import solve

    method, options = BAD_SOLVE_OPTIONS[case]
    expect_refusal(lambda: solve("M1", method, **options), f"solve('M1', {method!r}, **{options!r})")


@pytest.mark.parametrize("max_steps", [-5, 2.5, NAN, "10"], ids=repr)
def test_simulate_refuses_bad_max_steps(max_steps):
    """simulate(..., max_steps=…) with a negative, fractional, NaN or string horizon raises CovermoveError."""
    from covermove.route.trajectory import simulate

    expect_refusal(lambda: simulate(_m1(), _full_speed, max_steps=max_steps), f"simulate(max_steps={max_steps!r})")


BAD_REPLAYS: dict[str, tuple[Any, Any]] = {
    "speeds nan": ([[NAN, 3, 3]], None),
    "speeds inf": ([[INF, 3, 3]], None),
    "speeds -inf": ([[-INF, 3, 3]], None),
    "speeds ragged": ([[3, 3, 3], [3]], None),
    "speeds strings": ([["a", "b", "c"]], None),
    "speeds None": ([[None, 3, 3]], None),
    "speeds 3-d": ([[[3], [3], [3]]], None),
    "speeds one row of 2": ([[3, 3]], None),
    "guards 5": ([[3, 3, 3]], [[5, 0, 0]]),
    "guards -2": ([[3, 3, 3]], [[-2, 0, 0]]),
    "guards 0.5": ([[3, 3, 3]], [[0.5, 0, 0]]),
    "guards nan": ([[3, 3, 3]], [[NAN, 0, 0]]),
    "guards inf": ([[3, 3, 3]], [[INF, 0, 0]]),
    "guards bool": ([[3, 3, 3]], [[True, False, True]]),
    "guards strings": ([[3, 3, 3]], [["a", "b", "c"]]),
    "guards ragged": ([[3, 3, 3], [3, 3, 3]], [[0, 0, 0], [0]]),
    "guards too few rows": ([[3, 3, 3], [3, 3, 3]], [[0, 0, 0]]),
    "guards row of 2": ([[3, 3, 3]], [[0, 0]]),
}


@pytest.mark.parametrize("case", list(BAD_REPLAYS))
def test_replay_refuses_bad_plans(case):
    """replay() raises CovermoveError for non-finite, ragged, misshapen or non-numeric speeds and guards."""
    from covermove.route.trajectory import replay

    speeds, guards = BAD_REPLAYS[case]
    expect_refusal(lambda: replay(_m1(), None, speeds, guards), f"replay(M1, None, {speeds!r}, {guards!r})")


BAD_OVERRIDES: dict[str, dict[str, Any]] = {
    "n_robots=10**30": {"n_robots": 10**30},
    "n_robots=2**63-1": {"n_robots": 2**63 - 1},
    "n_robots=0": {"n_robots": 0},
    "n_robots=-1": {"n_robots": -1},
    "n_robots=2.5": {"n_robots": 2.5},
    "n_robots='3'": {"n_robots": "3"},
    "n_robots=True": {"n_robots": True},
    "positions=[nan]": {"positions": [NAN]},
    "positions=[inf]": {"positions": [INF]},
    "positions=[[25], [25, 3]]": {"positions": [[25], [25, 3]]},
    "max_steps=nan": {"max_steps": NAN},
    "route_length=inf": {"route_length": INF},
    "bogus=1": {"bogus": 1},
}


@pytest.mark.parametrize("case", list(BAD_OVERRIDES))
def test_load_scenario_refuses_bad_overrides(case):
    """load_scenario('M1', **overrides) raises CovermoveError for huge, non-integer or non-finite overrides."""
    from covermove.route.scenario import load_scenario

    expect_refusal(lambda: load_scenario("M1", **BAD_OVERRIDES[case]), f"load_scenario('M1', {case})")


# --------------------------------------------------------------------------- generated inputs: values


@dataclass(frozen=True)
class Deep:
    """A value nested ``depth`` arrays deep, written out without recursion."""

    depth: int
    leaf: str = "0"


EDGE_INTS = [0, 1, -1, 2**63 - 1, -(2**63), 10**30, 10**12, 10**400]
EDGE_FLOATS = [NAN, INF, -INF, 0.0, -0.0, 1e300, -1e300, 5e-324, 1.7976931348623157e308, 1e-12, 1e12, 0.6]
DEPTHS = [3, 40, 5000]

ints = st.one_of(st.integers(-5, 60), st.sampled_from(EDGE_INTS))
floats = st.one_of(st.integers(-400, 400).map(lambda k: k / 4), st.sampled_from(EDGE_FLOATS))
texts = st.one_of(st.text(max_size=8), st.sampled_from(["", "M1", "nan", "1", "red"]))
moments = st.one_of(
    st.datetimes(),
    st.datetimes(timezones=st.just(dt.UTC)),
    st.dates(),
    st.times(),
)
deep = st.builds(Deep, st.sampled_from(DEPTHS), st.sampled_from(["0", "25", '"x"', ""]))
toml_scalars = st.one_of(ints, floats, texts, st.booleans(), moments)
toml_values = st.one_of(
    st.recursive(
        toml_scalars,
        lambda inner: st.one_of(
            st.lists(inner, max_size=3),
            st.dictionaries(st.sampled_from(["a", "b", "left", "position", "x y"]), inner, max_size=2),
        ),
        max_leaves=6,
    ),
    deep,
    st.just([]),
    st.sampled_from(EDGE_INTS + EDGE_FLOATS),  # the values most likely to break a solver, drawn more often
)

_BARE_KEY = re.compile(r"^[A-Za-z0-9_-]+$")


def toml_key(key: str) -> str:
    return key if _BARE_KEY.match(key) else json.dumps(key)


def toml_value(value: Any) -> str:
    """A TOML value: numbers (nan and inf included), strings, booleans, dates and times, arrays, inline tables."""
    if isinstance(value, Deep):
        return nested(value.depth, value.leaf or "0")
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int):
        return str(value)
    if isinstance(value, float):
        if math.isnan(value):
            return "nan"
        if math.isinf(value):
            return "inf" if value > 0 else "-inf"
        return repr(value)
    if isinstance(value, str):
        return json.dumps(value)
    if isinstance(value, dt.datetime | dt.date | dt.time):
        return value.isoformat()
    if isinstance(value, list | tuple):
        return "[" + ", ".join(toml_value(v) for v in value) + "]"
    if isinstance(value, dict):
        return "{" + ", ".join(f"{toml_key(k)} = {toml_value(v)}" for k, v in value.items()) + "}"
    raise TypeError(f"no TOML for {value!r}")


def toml_document(doc: dict[str, Any]) -> str:
    """A scenario document ``{"top": {...}, "adversaries": [...] | anything}`` as TOML text."""
    lines = [f"{toml_key(k)} = {toml_value(v)}" for k, v in doc["top"].items()]
    adversaries = doc.get("adversaries", None)
    if isinstance(adversaries, list) and adversaries and all(isinstance(a, dict) for a in adversaries):
        for adversary in adversaries:
            lines += ["", "[[adversaries]]"] + [f"{toml_key(k)} = {toml_value(v)}" for k, v in adversary.items()]
    elif "adversaries" in doc:
        lines.insert(0, f"adversaries = {toml_value(adversaries)}")
    return "\n".join(lines) + "\n"


@st.composite
def valid_documents(draw) -> dict[str, Any]:
    """A small valid scenario: route 10–40, 1–3 robots, 1–2 adversaries, max_steps 30."""
    length = draw(st.integers(10, 40))
    n = draw(st.integers(1, 3))
    top: dict[str, Any] = {
        "name": draw(st.sampled_from(["fuzz", "r-1", "a b"])),
        "route_length": length,
        "n_robots": n,
        "max_speed": draw(st.sampled_from([2, 3, 2.0, 3.0])),
        "time_penalty": draw(st.sampled_from([0.0, 1.0, 2.5])),
        "guard_strength": draw(st.sampled_from([0.25, 0.6, 0.9])),
        "max_steps": 30,
    }
    if draw(st.booleans()):
        top["dt"] = draw(st.sampled_from([1.0, 0.5]))
    if draw(st.booleans()):
        top["start"] = [draw(st.sampled_from([0, 0.0, 1.5])) for _ in range(n)]
    adversaries = []
    for j in range(draw(st.integers(1, 2))):
        left, right = draw(st.integers(1, length // 4)), draw(st.integers(1, length // 4))
        z = draw(st.integers(left, length - right))
        adversary: dict[str, Any] = {"name": f"a{j}"}
        if draw(st.booleans()):
            adversary["position"] = z
        else:
            others = draw(st.sets(st.integers(left, length - right), max_size=3))
            adversary["positions"] = sorted({z, *others})
            adversary["reference"] = z
        peak = draw(st.sampled_from([0, 4, 12.5]))
        if draw(st.booleans()):
            adversary.update(left=left, right=right, peak=peak)
        else:
            adversary["profile"] = [[-left, 0], [0, peak], [right, 0]]
        adversaries.append(adversary)
    return {"top": top, "adversaries": adversaries}


TOP_KEYS = ["name", "route_length", "n_robots", "max_speed", "time_penalty", "guard_strength", "max_steps", "dt"]
NUMERIC_TOP_KEYS = ["route_length", "n_robots", "max_speed", "dt", "max_steps"]  # drawn twice as often
EXTRA_TOP_KEYS = ["start", "risk_scale", "allow_reverse", "colour", "Route_length", "adversary"]
ADV_KEYS = ["name", "position", "positions", "reference", "left", "right", "peak", "power", "profile", "colour"]


@st.composite
def mutated_documents(draw) -> str:
    """A valid scenario with 0–3 mutations: keys dropped or added, values replaced by any TOML value."""
    doc = draw(valid_documents())
    top, adversaries = doc["top"], doc["adversaries"]
    for _ in range(draw(st.integers(0, 3))):
        op = draw(st.sampled_from(["drop", "set", "set", "adv drop", "adv set", "adv set", "adversaries"]))
        if op == "drop" and top:
            del top[draw(st.sampled_from(sorted(top)))]
        elif op == "set":
            top[draw(st.sampled_from(TOP_KEYS + NUMERIC_TOP_KEYS + EXTRA_TOP_KEYS))] = draw(toml_values)
        elif op.startswith("adv") and isinstance(adversaries, list) and adversaries:
            adversary = adversaries[draw(st.integers(0, len(adversaries) - 1))]
            if not isinstance(adversary, dict):
                continue
            if op == "adv drop" and adversary:
                del adversary[draw(st.sampled_from(sorted(adversary)))]
            elif op == "adv set":
                adversary[draw(st.sampled_from(ADV_KEYS))] = draw(toml_values)
        elif op == "adversaries":
            adversaries = doc["adversaries"] = draw(st.one_of(toml_values, st.just([]), st.just([{}])))
    return toml_document(doc)


TOML_FRAGMENTS = [
    "[[adversaries]]",
    "[adversaries]",
    "route_length = ",
    "= 1",
    "x = [",
    "n_robots = 2",
    "start = [[[[0]]]]",
    '"a" = 1',
    "max_steps = 1e3",
    "dt = 0",
    "position = nan",
    "n_robots = 3\nn_robots = 3",
]


@st.composite
def spliced_documents(draw) -> str:
    """A valid scenario's TOML with one random or tricky line inserted (duplicate keys, broken syntax, …)."""
    lines = toml_document(draw(valid_documents())).splitlines()
    line = draw(st.one_of(st.sampled_from(TOML_FRAGMENTS), st.text(max_size=30)))
    lines.insert(draw(st.integers(0, len(lines))), line)
    return "\n".join(lines) + "\n"


def _scenario_commands(path: str) -> list[tuple[list[str], bool]]:
    return [
        (["scenarios", path], False),
        (["solve", path, "--method", "baseline", "--json"], True),
        (["solve", path, "--method", "full-speed", "--json"], True),
    ]


def check_scenario_file(content: str | bytes) -> None:
    with tempfile.TemporaryDirectory() as folder, contextlib.chdir(folder):
        path = Path(folder) / "scenario.toml"
        if isinstance(content, bytes):
            path.write_bytes(content)
        else:
            path.write_text(content, encoding="utf-8", errors="surrogatepass")
        for argv, json_output in _scenario_commands(str(path)):
            check_contract(run_cli(argv), json_output=json_output)


@settings(max_examples=150, **FUZZ)
@given(text=mutated_documents())
def test_generated_scenario_files_keep_the_contract(text):
    """Mutated scenario TOML (dropped/added keys, any value incl. nesting, NaN, huge ints, dates) keeps the contract."""
    check_scenario_file(text)


@settings(max_examples=60, **FUZZ)
@given(text=spliced_documents())
def test_spliced_scenario_files_keep_the_contract(text):
    """A valid scenario with a random or tricky line inserted keeps the contract."""
    check_scenario_file(text)


@settings(max_examples=60, **FUZZ)
@given(content=st.one_of(st.text(max_size=200), st.binary(max_size=200)))
def test_random_text_and_bytes_as_scenario_keep_the_contract(content):
    """Random text or bytes given as a scenario file keep the contract."""
    check_scenario_file(content)


# --------------------------------------------------------------------------- generated inputs: plans

HUGE = "@@1e400@@"  # a marker written out as the JSON number 1e400 (which Python reads as inf)


def plan_json(plan: Any) -> str:
    """JSON text with NaN/Infinity tokens for non-finite floats, 1e400 for HUGE and deep nesting for Deep."""

    def default(value: Any) -> Any:
        if isinstance(value, Deep):
            return f"@@deep:{value.depth}:{value.leaf or '3'}@@"
        raise TypeError(f"no JSON for {value!r}")

    text = json.dumps(plan, default=default)
    text = text.replace(f'"{HUGE}"', "1e400")
    return re.sub(r'"@@deep:(\d+):(.*?)@@"', lambda m: nested(int(m.group(1)), m.group(2).replace('\\"', '"')), text)


plan_values = st.sampled_from(
    [NAN, INF, -INF, HUGE, "3", "a", None, True, False, [3], {"a": 3}, -1, 4, 0.5, 1e308, -0.0, 10**30, Deep(40, "3")]
)
bad_positions = st.sampled_from(
    [
        [NAN],
        [HUGE],
        [-INF],
        [45],
        [5],
        [25, 25],
        [],
        [[25], 25],
        [25, [25]],
        [[25], [25, 30]],
        "25",
        25,
        None,
        {"z": 25},
        [True],
        Deep(40, "25"),
        Deep(100_000, "25"),
    ]
)


@st.composite
def plans(draw) -> Any:
    """A valid plan for M1 (3 robots) mutated 0–3 times: row widths, values, rows, positions, types, nesting."""
    steps = draw(st.integers(1, 12))
    speed = st.sampled_from([0, 1, 2, 3, 0.5, 2.5, 3.0])
    plan: Any = {"speeds": [[draw(speed) for _ in range(3)] for _ in range(steps)]}
    if draw(st.booleans()):
        plan["guards"] = [[draw(st.sampled_from([-1, 0])) for _ in range(3)] for _ in range(steps)]
    placement = draw(st.sampled_from(["none", "one", "schedule"]))
    if placement == "one":
        plan["positions"] = [draw(st.integers(12, 38))]
    elif placement == "schedule":
        plan["positions"] = [[draw(st.integers(12, 38))] for _ in range(steps)]
    for _ in range(draw(st.integers(0, 3))):
        op = draw(st.sampled_from(["width", "value", "value", "row", "positions", "drop", "top", "wrap", "extra"]))
        if not isinstance(plan, dict):
            break
        rows_keys = [k for k in ("speeds", "guards") if isinstance(plan.get(k), list) and plan[k]]
        if op in ("width", "value", "row") and rows_keys:
            rows = plan[draw(st.sampled_from(rows_keys))]
            i = draw(st.integers(0, len(rows) - 1))
            if op == "row":
                rows[i] = draw(st.sampled_from([[], 3, "row", None, {"a": 1}, Deep(40), Deep(100_000), [[3, 3, 3]]]))
            elif isinstance(rows[i], list) and op == "width":
                rows[i] = rows[i][:-1] if rows[i] and draw(st.booleans()) else [*rows[i], 3]
            elif isinstance(rows[i], list) and rows[i]:
                rows[i][draw(st.integers(0, len(rows[i]) - 1))] = draw(plan_values)
        elif op == "positions":
            plan["positions"] = draw(bad_positions)
        elif op == "drop" and plan:
            del plan[draw(st.sampled_from(sorted(plan)))]
        elif op == "top":
            plan = draw(st.sampled_from([plan.get("speeds"), 3, "x", None, True, [plan]]))
        elif op == "wrap":
            inner = {k: v for k, v in plan.items() if k != "positions"}
            plan = {"trajectory": inner, "positions": plan.get("positions", [25])}
            if draw(st.booleans()):
                plan["adversary_schedule"] = draw(st.one_of(bad_positions, st.just([[25]] * steps)))
        elif op == "extra":
            plan[draw(st.sampled_from(["bogus", "trajectory", "adversary_schedule"]))] = draw(plan_values)
    return plan


def _plan_steps(plan: Any) -> int | None:
    """The number of speed rows of a plain plan (None where the plan has another form)."""
    if isinstance(plan, dict) and "trajectory" not in plan and isinstance(plan.get("speeds"), list):
        return len(plan["speeds"])
    return None


@settings(max_examples=150, **FUZZ)
@given(plan=plans())
def test_generated_plans_keep_the_simulate_contract(plan):
    """simulate M1 --plan FILE --json keeps the contract on mutated plans; a success replays every speed row."""
    with tempfile.TemporaryDirectory() as folder, contextlib.chdir(folder):
        Path("plan.json").write_text(plan_json(plan))
        run = run_cli(["simulate", "M1", "--plan", "plan.json", "--json"])
        data = check_contract(run, json_output=True)
        steps = _plan_steps(plan)
        if data is not None and steps is not None:
            assert data["steps"] == steps, f"the replay dropped or added steps: {run.describe()}"


@settings(max_examples=10, **FUZZ)
@given(plan=plans())
def test_generated_plans_keep_the_plot_contract(plan):
    """plot M1 --plan FILE -o out.png keeps the contract on mutated plans; a success writes the figure."""
    with tempfile.TemporaryDirectory() as folder, contextlib.chdir(folder):
        Path("plan.json").write_text(plan_json(plan))
        run = run_cli(["plot", "M1", "--plan", "plan.json", "-o", "out.png"])
        check_contract(run)
        assert (run.rc == 0) == Path("out.png").is_file(), run.describe()


# --------------------------------------------------------------------------- generated inputs: argument lists

BAD_SCENARIO_ARGS = ["m1", "M4", "@missing.toml", "@adir", "", "-", "M1 ", "@binary.toml", "@deep_start.toml"]
POSITION_TEXT = st.one_of(
    st.sampled_from(["25", "22", "nan", "1e400", "inf", "45", "25,45", "20,50", "22,38,40", "25,25", "", "x"]),
    st.text(alphabet="0123456789.,-+einfa ;", max_size=8),
)
MOVE_TEXT = st.one_of(
    st.sampled_from(["5:22", "10:28", "0:22", "²:25", "٣:25", "5:nan", "-1:25", "1000:25", "5:", ":25", "5:25,25"]),
    st.text(alphabet="0123456789:,.-naif²٣ ", max_size=8),
)
ROWS_TEXT = st.text(alphabet="0123456789.,;-naif ", max_size=12)
SPEEDS_TEXT = st.one_of(
    st.sampled_from(["3,3,3", "3,3,3;3,3,3", "3", "3,3", "nan,3,3", "inf,3,3", "1e400", "3,3,3;3", "", "a", "0,0,0"]),
    ROWS_TEXT,
)
GUARDS_TEXT = st.one_of(
    st.sampled_from(["0,0,0", "-1,0,1", "5,0,0", "0.5,0,0", "nan,0,0", "0,0", "", "a", "0", "0;0"]), ROWS_TEXT
)
PLOT_NAMES = [None] * 10 + ["out.png", "out.svg", "out.xyz", "out", "sub/dir/out.pdf", ".png", "out.PNG"]
FIGURE_NAMES = ["out.png", "out.pdf", "out.svg", "out.xyz", "out", ".png", "sub/out.png"]
PLANS = ["@plan_ok.json", "@missing.json", "@deep_speeds.json", "@positions_nan.json", "@binary.json", "@adir"]


def _option(draw, flag: str, values: st.SearchStrategy) -> list[str]:
    """``[flag, value]`` or ``[flag=value]`` (the form argparse needs for values that start with '-')."""
    value = draw(values)
    return [f"{flag}={value}"] if draw(st.booleans()) else [flag, value]


@st.composite
def argument_lists(draw) -> list[str]:
    """Random subcommands, scenarios, flags and values; valid runs stay small (≤ 3 robots, exact only on M1)."""
    command = draw(st.sampled_from(["solve"] * 5 + ["simulate"] * 4 + ["scenarios"] * 2 + ["plot", "compare", "x"]))
    flags: list[list[str]] = []

    def maybe(flag: str, values: list[Any] | st.SearchStrategy, p: bool = True) -> None:
        strategy = values if isinstance(values, st.SearchStrategy) else st.sampled_from(values)
        if p and draw(st.booleans()):
            flags.append(_option(draw, flag, strategy))

    robots = ["1", "2", "3", "0", "-1", "x", "", "1.5", "٣"]
    if command == "solve":
        method = draw(st.sampled_from(["exact", "baseline", "full-speed"] * 2 + ["simplex", "", "Exact", "full_speed"]))
        exact = method == "exact"
        scenario = draw(
            st.sampled_from((["M1", "@ok.toml"] if exact else ["M1", "M2", "M3", "@ok.toml"]) + BAD_SCENARIO_ARGS)
        )
        argv = ["solve", scenario, "--method", method]
        maybe("--robots", robots + (["1000000"] if exact else []))
        maybe("--speed-levels", ["1", "2", "3", "0", "-1", "x", "2.5"] + (["1000000"] if exact else ["4", "6"]))
        maybe("--positions", POSITION_TEXT)
        maybe("--max-transitions", ["10", "1e12", "nan", "0", "-1", "x", "inf", "2e9"])
        for _ in range(draw(st.integers(0, 2))):
            flags.append(_option(draw, "--move", MOVE_TEXT))
    elif command == "simulate":
        scenario = draw(st.sampled_from(["M1", "M2", "M3", "@ok.toml", *BAD_SCENARIO_ARGS]))
        argv = ["simulate", scenario]
        maybe("--robots", robots)
        maybe("--speeds", SPEEDS_TEXT)
        maybe("--guards", GUARDS_TEXT)
        maybe("--plan", PLANS)
        maybe("--positions", POSITION_TEXT)
    elif command == "plot":
        argv = ["plot", draw(st.sampled_from(["M1", "M2", "M3", "@ok.toml", *BAD_SCENARIO_ARGS]))]
        maybe("--robots", robots)
        maybe("--plan", PLANS)
        maybe("--positions", POSITION_TEXT)
        flags.append(_option(draw, "-o", st.sampled_from(FIGURE_NAMES)))
    elif command == "scenarios":
        argv = ["scenarios"] + (
            [draw(st.sampled_from(["M1", "M2", "M3", "@ok.toml", *BAD_SCENARIO_ARGS]))] * draw(st.integers(0, 1))
        )
        maybe("--robots", robots)
    elif command == "compare":
        argv = [
            "compare",
            *draw(st.lists(st.sampled_from(["M1", "@ok.toml", "M4", "@missing.toml"]), min_size=1, max_size=2)),
        ]
        maybe("--methods", ["full-speed", "baseline", "baseline,full-speed", "simplex", "full-speed,full-speed"])
        maybe("--robots", ["1", "2", "0", "x", "-1"])
        maybe("--speed-levels", ["1", "3", "0", "-1", "x"])
        flags.append(["--out", draw(st.sampled_from(["out", "out/sub"]))])
    else:
        argv = list(draw(st.sampled_from([["--version"], ["--help"], [], ["bogus"], ["solve"], ["simulate", "M1"]])))
    if command in ("solve", "simulate"):
        if draw(st.booleans()):
            flags.append(["--json"])
        plot = draw(st.sampled_from(PLOT_NAMES))
        if plot is not None:
            flags.append(["--plot", plot])
    if draw(st.integers(0, 9)) == 0:
        flags.append([draw(st.sampled_from(["--bogus", "-x", "--json=1", "--robots", "--speeds"]))])
    for group in draw(st.permutations(flags)):
        argv += group
    return argv


@settings(max_examples=200, **FUZZ)
@given(argv=argument_lists())
def test_generated_argument_lists_keep_the_contract(argv, inputs):
    """Random subcommands, scenarios and flag values exit 0 (with sane JSON under --json) or 2 with one line."""
    with tempfile.TemporaryDirectory() as folder, contextlib.chdir(folder):
        argv = resolve(argv, inputs)
        json_output = argv[:1] in (["solve"], ["simulate"]) and "--json" in argv
        check_contract(run_cli(argv), json_output=json_output)
