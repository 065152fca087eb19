"""The ``covermove`` command line (docs/model.md §8), run as a subprocess: outputs, files and error handling."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time
from pathlib import Path

import pytest

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"
PNG_END = b"IEND\xaeB`\x82"
M1_TOML = """\
name = "mine"
route_length = 50
n_robots = 2
max_speed = 3.0
time_penalty = 1.0
guard_strength = 0.6

[[adversaries]]
position = 25
left = 12
right = 12
peak = 12
"""


def covermove(*args: str, cwd: Path, timeout: float = 60) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "covermove.cli", *args], cwd=cwd, capture_output=True, text=True, timeout=timeout
    )


def complete_png(path: Path) -> bool:
    data = path.read_bytes()
    return data.startswith(PNG_MAGIC) and data.endswith(PNG_END)


def leftovers(folder: Path) -> list[str]:
    """Temporary files that an atomic write may have left behind."""
    return sorted(p.name for p in folder.iterdir() if p.name.startswith(".") or ".tmp" in p.name)


@pytest.fixture(scope="module")
def solved(tmp_path_factory):
    """``solve M1 --robots 2 --method exact --json --plot`` onto an existing file: (result, JSON file, folder)."""
    folder = tmp_path_factory.mktemp("solve")
    figure = folder / "solve.png"
    figure.write_bytes(b"not a png " * 1000)
    out = covermove("solve", "M1", "--robots", "2", "--method", "exact", "--json", "--plot", str(figure), cwd=folder)
    assert out.returncode == 0, out.stderr
    plan = folder / "plan.json"
    plan.write_text(out.stdout)
    return out, plan, folder


# --------------------------------------------------------------------------- help and scenarios


def test_help(tmp_path):
    out = covermove("--help", cwd=tmp_path)
    assert out.returncode == 0
    for command in ("solve", "simulate", "plot", "compare", "scenarios"):
        assert command in out.stdout


def test_scenarios_lists_the_presets(tmp_path):
    out = covermove("scenarios", cwd=tmp_path)
    assert out.returncode == 0, out.stderr
    for name in ("M1", "M2", "M3"):
        assert name in out.stdout


def test_scenarios_shows_m2_zones(tmp_path):
    out = covermove("scenarios", "M2", cwd=tmp_path)
    assert out.returncode == 0, out.stderr
    assert "[10, 40]" in out.stdout
    assert "[30, 60]" in out.stdout


# --------------------------------------------------------------------------- solve, simulate, plot


def test_solve_json(solved):
    out, _, _ = solved
    lines = out.stdout.strip().splitlines()
    assert len(lines) == 1
    data = json.loads(lines[0])
    for key in ("method", "scenario", "positions", "cost", "risk", "time_penalty", "steps", "solve_seconds"):
        assert key in data
    assert data["method"] == "exact"
    assert data["scenario"] == "M1"
    assert data["positions"] == [25.0]
    assert data["cost"] == pytest.approx(86.0, abs=1e-9)
    assert data["risk"] + data["time_penalty"] == pytest.approx(86.0, abs=1e-9)
    assert data["steps"] == 24
    assert data["lower_bound"] == pytest.approx(86.0, abs=1e-9)
    assert data["gap"] == pytest.approx(0.0, abs=1e-12)
    trajectory = data["trajectory"]
    assert len(trajectory["positions"]) == data["steps"] + 1
    assert len(trajectory["speeds"]) == len(trajectory["guards"]) == data["steps"]
    assert trajectory["positions"][0] == [0, 0]
    assert trajectory["positions"][-1] == [50, 50]
    assert all(len(row) == 2 for key in ("positions", "speeds", "guards") for row in trajectory[key])


def test_solve_plot_replaces_an_existing_file_whole(solved):
    out, _, folder = solved
    assert complete_png(folder / "solve.png")
    assert leftovers(folder) == []
    assert "Traceback" not in out.stderr


def test_simulate_the_solved_plan(solved):
    _, plan, folder = solved
    out = covermove("simulate", "M1", "--robots", "2", "--plan", str(plan), "--json", cwd=folder)
    assert out.returncode == 0, out.stderr
    data = json.loads(out.stdout)
    assert data["cost"] == pytest.approx(86.0, abs=1e-9)
    assert data["steps"] == 24
    assert data["trajectory"]["guards"] == json.loads(plan.read_text())["trajectory"]["guards"]


def test_simulate_speeds_and_guards(tmp_path):
    # Two steps at full speed: positions 3 and 6, outside the zone [13, 37]; time penalty 2 per step.
    out = covermove("simulate", "M1", "--robots", "2", "--speeds", "3,3;3,3", "--json", cwd=tmp_path)
    assert out.returncode == 0, out.stderr
    data = json.loads(out.stdout)
    # Two steps do not cross the route: the episode is unfinished, so it has no cost (docs/model.md §2.7).
    assert data["finished"] is False and data["cost"] is None
    assert data["accumulated_cost"] == pytest.approx(4.0, abs=1e-12)
    assert data["robot_final_positions"] == [6.0, 6.0]
    out = covermove(
        "simulate", "M1", "--robots", "2", "--speeds", "3,3;3,3", "--guards=0,-1;0,0", "--json", cwd=tmp_path
    )
    assert out.returncode == 0, out.stderr
    data = json.loads(out.stdout)
    assert data["accumulated_cost"] == pytest.approx(4.0, abs=1e-12)
    # Both robots are outside the zone: a reported guard is the given one or -1 (it does not count).
    for row, given in zip(data["trajectory"]["guards"], [[0, -1], [0, 0]], strict=True):
        assert all(g in (want, -1) for g, want in zip(row, given, strict=True))


def test_plot_environment_and_trajectory(solved, tmp_path):
    _, plan, _ = solved
    out = covermove("plot", "M3", "-o", str(tmp_path / "env.png"), cwd=tmp_path)
    assert out.returncode == 0, out.stderr
    assert complete_png(tmp_path / "env.png")
    out = covermove("plot", "M1", "--robots", "2", "--plan", str(plan), "-o", str(tmp_path / "traj.png"), cwd=tmp_path)
    assert out.returncode == 0, out.stderr
    assert complete_png(tmp_path / "traj.png")
    assert leftovers(tmp_path) == []


def test_compare_writes_complete_outputs(tmp_path):
    folder = tmp_path / "out"
    folder.mkdir()
    (folder / "costs.md").write_text("stale " * 500)  # replaced whole
    out = covermove("compare", "M1", "--robots", "2", "--methods", "exact,baseline", "--out", str(folder), cwd=tmp_path)
    assert out.returncode == 0, out.stderr
    table = (folder / "costs.md").read_text()
    assert "stale" not in table
    assert table.endswith("\n")
    rows = [line for line in table.splitlines() if line.startswith("| M1 ")]
    assert len(rows) == 2
    exact_row = next(r for r in rows if "| exact |" in r)
    assert "| 86.00 |" in exact_row
    data = json.loads((folder / "costs.json").read_text())
    assert {r["method"] for r in data} == {"exact", "baseline"}
    exact = next(r for r in data if r["method"] == "exact")
    baseline = next(r for r in data if r["method"] == "baseline")
    assert exact["cost"] == pytest.approx(86.0, abs=1e-9)
    assert baseline["cost"] >= exact["cost"] - 1e-9
    for name in ("M1_environment.png", "M1_exact.png", "M1_baseline.png"):
        assert complete_png(folder / name), name
    for name in ("M1_exact.json", "M1_baseline.json"):
        assert json.loads((folder / name).read_text())["scenario"] == "M1"
    assert leftovers(folder) == []


# --------------------------------------------------------------------------- errors

SCENARIO_FILES = {
    "malformed.toml": "route_length = [\n",
    "unknown_key.toml": M1_TOML + "colour = 1\n",
    "zone_outside.toml": M1_TOML.replace("position = 25", "position = 45"),
    "beta.toml": M1_TOML.replace("guard_strength = 0.6", "guard_strength = 1.5"),
    "nan.toml": M1_TOML.replace("time_penalty = 1.0", "time_penalty = nan"),
    "empty_positions.toml": M1_TOML.replace("position = 25", "positions = []"),
}

ERRORS = {
    "unknown preset": ["solve", "M9"],
    "unknown method": ["solve", "M1", "--method", "simplex"],
    "malformed TOML": ["solve", "malformed.toml"],
    "TOML unknown key": ["solve", "unknown_key.toml"],
    "zone outside route": ["solve", "zone_outside.toml"],
    "beta 1.5": ["solve", "beta.toml"],
    "nan in TOML": ["solve", "nan.toml"],
    "empty positions": ["solve", "empty_positions.toml"],
    "wrong number of positions": ["solve", "M2", "--positions", "25"],
    "robots 0": ["solve", "M1", "--robots", "0"],
    "robots x": ["solve", "M1", "--robots", "x"],
    "speeds row width": ["simulate", "M1", "--robots", "2", "--speeds", "3,3;3"],
    "speeds nan": ["simulate", "M1", "--robots", "2", "--speeds", "nan,nan"],
    "guards 1.5": ["simulate", "M1", "--robots", "2", "--speeds", "3,3", "--guards=1.5,0"],
    "guards 7": ["simulate", "M1", "--robots", "2", "--speeds", "3,3", "--guards=7,0"],
    "plan not found": ["simulate", "M1", "--robots", "2", "--plan", "missing.json"],
    "plan malformed": ["simulate", "M1", "--robots", "2", "--plan", "bad.json"],
    "plan speeds not rows": ["simulate", "M1", "--robots", "2", "--plan", "speeds_number.json"],
    "plan empty positions": ["simulate", "M1", "--robots", "2", "--plan", "empty_positions.json"],
    "too large": ["solve", "M2", "--robots", "6", "--speed-levels", "6"],
    "plot suffix": ["solve", "M1", "--robots", "2", "--method", "full-speed", "--plot", "out.xyz"],
    "plot suffix before solving": ["solve", "M1", "--robots", "2", "--json", "--plot", "out.txt"],
    "plan guards not numbers": ["simulate", "M1", "--robots", "2", "--plan", "guards_text.json"],
    "max-transitions nan": ["solve", "M1", "--max-transitions", "nan"],
    "kernel fortran": ["solve", "M1", "--kernel", "fortran"],
    "kernel for groups": ["solve", "M1", "--method", "groups", "--kernel", "numpy"],
    "groups of 1000 robots": ["solve", "M1", "--robots", "1000", "--groups", "64", "--method", "groups"],
    "1,741,630 splits": ["solve", "M1", "--robots", "64", "--groups", "64", "--method", "groups"],
    "move outside horizon": ["solve", "M1", "--move", "100:25"],
    "empty name: --animate": ["solve", "M1", "--robots", "2", "--method", "full-speed", "--animate", ""],
    "empty name: --plot": ["solve", "M1", "--robots", "2", "--method", "full-speed", "--plot", ""],
    "empty name: plot --out": ["plot", "M1", "--out", ""],
    "empty name: compare --out": ["compare", "M1", "--methods", "full-speed", "--out", ""],
    "--animate under a file": [
        "solve",
        "M1",
        "--robots",
        "2",
        "--method",
        "full-speed",
        "--animate",
        "bad.json/x.gif",
    ],
    "--plot under a file": ["simulate", "M1", "--robots", "2", "--speeds", "3,3", "--plot", "bad.json/a/x.png"],
    "two moves at one step": ["solve", "M1", "--method", "exact", "--move", "5:22", "--move", "5:28"],
    "max_steps not an integer": ["solve", "max_steps_float.toml"],
    "simulate --plan a FIFO": ["simulate", "M1", "--robots", "2", "--plan", "plan.fifo"],
    "plot --plan a FIFO": ["plot", "M1", "--robots", "2", "--plan", "plan.fifo", "--out", "x.png"],
    "plan with NaN": ["simulate", "M1", "--robots", "2", "--plan", "nan.json"],
    "compare a method twice": ["compare", "M1", "--methods", "exact,exact"],  # it would overwrite its own files
}


@pytest.fixture(scope="module")
def error_folder(tmp_path_factory):
    folder = tmp_path_factory.mktemp("errors")
    for name, text in SCENARIO_FILES.items():
        (folder / name).write_text(text)
    (folder / "bad.json").write_text('{"speeds": [[3, 3], ')
    (folder / "speeds_number.json").write_text('{"speeds": 5}')
    (folder / "empty_positions.json").write_text('{"speeds": [[3, 3]], "positions": []}')
    (folder / "guards_text.json").write_text('{"speeds": [[3, 3]], "guards": [["a", 0]]}')
    (folder / "nan.json").write_text('{"speeds": [[3, NaN]]}')  # Python's json writes it; it is not JSON
    os.mkfifo(folder / "plan.fifo")  # nothing ever writes into it: a reader would block forever
    (folder / "max_steps_float.toml").write_text(
        M1_TOML.replace("guard_strength = 0.6", "guard_strength = 0.6\nmax_steps = 1e30")
    )
    return folder


@pytest.mark.parametrize("case", list(ERRORS))
def test_bad_input_is_one_line_and_status_2(error_folder, case):
    before = set(error_folder.iterdir())
    t0 = time.perf_counter()
    out = covermove(*ERRORS[case], cwd=error_folder, timeout=30)
    seconds = time.perf_counter() - t0
    assert out.returncode == 2, (out.returncode, out.stderr)
    lines = out.stderr.splitlines()
    assert len(lines) == 1, out.stderr
    assert lines[0].startswith("covermove"), out.stderr
    assert "Traceback" not in out.stderr
    assert set(error_folder.iterdir()) == before  # nothing written, no partial file
    if case == "plot suffix before solving" or case.startswith("empty name") or "under a file" in case:
        assert out.stdout == ""  # refused before any result is printed
    if "FIFO" in case:
        assert lines[0].endswith("plan.fifo: not a regular file") and seconds < 10
    if case in ("too large", "groups of 1000 robots", "1,741,630 splits"):
        assert "refused" in out.stderr and "solving" not in out.stderr
        assert seconds < 10  # refused before any work (the start-up of Python included)
    if case == "too large":
        assert "states" in out.stderr and "GiB" in out.stderr
    if case.startswith("empty name"):
        assert lines[0].endswith((": an empty file name", ": an empty folder name")), lines[0]
    if "under a file" in case:
        assert lines[0].endswith(": bad.json is not a folder"), lines[0]
    if case == "two moves at one step":
        assert "--move: step 5 is given twice (22 and 28)" in lines[0]
        assert seconds < 10  # refused before solving
    if ERRORS[case][1].endswith(".toml"):
        assert ERRORS[case][1] in lines[0]  # the message names the file


def test_the_json_says_which_kernel_ran(tmp_path):
    """``--kernel auto`` (the default) runs the numpy sweep for the paper's size; ``--kernel numba`` the compiled
    kernel; both give the same plan."""
    runs = {}
    for kernel in ("auto", "numba"):
        proc = covermove("solve", "M2", "--method", "exact", "--kernel", kernel, "--json", cwd=tmp_path)
        assert proc.returncode == 0, proc.stderr
        runs[kernel] = json.loads(proc.stdout)
    assert runs["auto"]["details"]["kernel"] == "numpy" and runs["numba"]["details"]["kernel"] == "numba"
    assert runs["auto"]["trajectory"] == runs["numba"]["trajectory"] and runs["auto"]["cost"] == runs["numba"]["cost"]


@pytest.mark.skipif(os.geteuid() == 0, reason="root writes into read-only folders")
def test_a_read_only_folder_is_one_line_before_solving(tmp_path):
    folder = tmp_path / "read-only"
    folder.mkdir()
    folder.chmod(0o555)
    try:
        for flag, name in (("--animate", "x.gif"), ("--plot", "x.png")):
            out = covermove(
                "solve", "M1", "--robots", "2", "--method", "full-speed", flag, str(folder / name), cwd=tmp_path
            )
            assert out.returncode == 2 and out.stdout == "", out.stderr
            why = f"cannot write into {folder} (no permission, or a read-only file system)"
            assert out.stderr == f"covermove: error: {flag}: {folder / name}: {why}\n"
    finally:
        folder.chmod(0o755)
    assert list(folder.iterdir()) == []


def test_solve_with_a_moving_adversary_replans(tmp_path):
    figure = tmp_path / "adapt.png"
    proc = covermove("solve", "M1", "--robots", "2", "--move", "8:29", "--json", "--plot", str(figure), cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    out = json.loads(proc.stdout)
    assert out["method"] == "exact"
    assert out["details"]["mode"] == "closed loop"
    assert out["adversary_schedule"][7] == [25.0] and out["adversary_schedule"][8] == [29.0]
    assert out["trajectory"]["positions"][-1] == [50, 50]
    assert complete_png(figure)


def test_compare_keeps_outputs_inside_the_folder_and_reports_methods_that_do_not_apply(tmp_path):
    odd = tmp_path / "inputs" / "scen"  # no .toml suffix: the name is the file's stem
    odd.parent.mkdir()
    odd.write_text(M1_TOML.replace('name = "mine"', 'name = "../escape"').replace("max_speed = 3.0", "max_speed = 2.5"))
    out = tmp_path / "out"
    proc = covermove(
        "compare", str(odd), "M1", "--robots", "2", "--methods", "exact,full-speed", "--out", str(out), cwd=tmp_path
    )
    assert proc.returncode == 0, proc.stderr
    assert sorted(p.name for p in tmp_path.iterdir()) == ["inputs", "out"]  # nothing escaped
    rows = json.loads((out / "costs.json").read_text())
    odd_exact = next(r for r in rows if r["scenario"] == "../escape" and r["method"] == "exact")
    assert "speed-levels" in odd_exact["refused"]  # non-integer vmax: exact needs a lattice, the run goes on
    assert (out / "escape_full-speed.json").is_file() and (out / "M1_exact.json").is_file()


def test_compare_keeps_a_result_per_method_where_their_names_flatten_to_one(tmp_path):
    """``policy:runs/a`` and ``policy:runs_a`` both flatten to ``policy_runs_a``: each keeps its own plan and figure
    (the second used to overwrite the first), and ``costs.json`` names each row's file."""
    import shutil

    from covermove import reproduction

    shipped = Path(reproduction.__file__).parent / "shipped"
    (tmp_path / "runs").mkdir()
    shutil.copytree(shipped / "M1-dppo-seed0", tmp_path / "runs" / "a")
    shutil.copytree(shipped / "M1-hppo-seed0", tmp_path / "runs_a")
    proc = covermove("compare", "M1", "--methods", "policy:runs/a,policy:runs_a", "--out", "R", cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    rows = json.loads((tmp_path / "R" / "costs.json").read_text())
    assert [r["file"] for r in rows] == ["M1_policy_runs_a.json", "M1_policy_runs_a-2.json"]
    for row in rows:
        result = json.loads((tmp_path / "R" / row["file"]).read_text())
        assert result["method"] == row["method"] and result["details"]["run_dir"] == row["method"][len("policy:") :]
        assert result["cost"] == row["cost"]
        assert complete_png(tmp_path / "R" / row["file"].replace(".json", ".png"))
    assert rows[0]["cost"] != rows[1]["cost"]  # two different teams: a lost result would show
    assert sorted(p.name for p in tmp_path.iterdir()) == ["R", "runs", "runs_a"]
    assert leftovers(tmp_path / "R") == []


# --------------------------------------------------------------------------- a closed pipe


@pytest.mark.parametrize("command", [["scenarios"], ["solve", "M1", "--json"]])
def test_output_into_a_closed_pipe_ends_quietly(command):
    read, write = os.pipe()
    os.close(read)  # the reader has gone before the first byte (as `| head -1` after its line)
    try:
        proc = subprocess.run(
            [sys.executable, "-m", "covermove.cli", *command],
            stdout=write,
            stderr=subprocess.PIPE,
            text=True,
            timeout=60,
        )
    finally:
        os.close(write)
    assert proc.returncode == 141 and proc.stderr == ""
