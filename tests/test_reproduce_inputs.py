"""A reproduction's inputs and interruptions: bad arguments are refused before anything runs; its folder's files
(protocol.json, job records) are input, checked and refused in one line; one writer per folder; a killed or
stopped reproduction leaves no worker writing and a resumable folder.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

pytest.importorskip("torch")

from conftest import REPRODUCTION_TINY as TINY

from covermove.errors import CovermoveError
from covermove.locks import FolderLock
from covermove.reproduction import QUICK, reproduce
from covermove.reproduction.protocol import PROTOCOL_FILE, build_jobs
from covermove.reproduction.rows import FIGURE_ROWS, PAPER_TABLE, ROWS, TABLE_I
from covermove.route.scenario import load_scenario

CLI = [sys.executable, "-m", "covermove.cli"]


@pytest.fixture
def tiny(tmp_path: Path) -> str:
    path = tmp_path / "tiny.toml"
    path.write_text(TINY)
    return str(path)


def protocol(tiny: str):
    return QUICK.with_changes(scenarios=(tiny,), n_robots=2, seeds=1, ablation_seeds=0, half_integer=False)


def one_line_error(proc: subprocess.CompletedProcess, *expected: str) -> None:
    assert proc.returncode == 2, proc.stderr
    assert proc.stderr.startswith("covermove: error: ") and proc.stderr.count("\n") == 1, proc.stderr
    for text in expected:
        assert text in proc.stderr, (text, proc.stderr)


# --------------------------------------------------------------------------- arguments and the API


@pytest.mark.parametrize(
    ("args", "expected"),
    [
        (["--scenarios", ""], "--scenarios: expected comma-separated presets or TOML files"),
        (["--scenarios", "M1,,M2"], "--scenarios: expected comma-separated"),
        (["--scenarios", "M1,M1"], "--scenarios: M1 is given twice"),
        (["--out", ""], "--out: an empty folder name"),
        (["--out", "  "], "--out: an empty folder name"),
    ],
)
def test_cli_refuses_empty_and_duplicate_arguments_instead_of_defaults(tmp_path, args, expected):
    proc = subprocess.run([*CLI, "reproduce", *args], capture_output=True, text=True, timeout=60, cwd=tmp_path)
    one_line_error(proc, expected)
    assert list(tmp_path.iterdir()) == []  # nothing started: no default folder either


def test_api_refuses_unknown_protocols_duplicates_and_an_empty_out(tmp_path, tiny):
    with pytest.raises(CovermoveError, match="unknown protocol 'fast': the protocols are quick, full"):
        reproduce(tmp_path / "a", "fast")
    with pytest.raises(CovermoveError, match="'M1' is given twice"):
        QUICK.with_changes(scenarios=("M1", "M2", "M1"))
    with pytest.raises(CovermoveError, match="given twice"):  # one file by two paths
        QUICK.with_changes(scenarios=(tiny, str(Path(tiny).parent / "." / "tiny.toml")))
    with pytest.raises(CovermoveError, match="out: an empty folder name"):
        reproduce("", protocol(tiny))
    with pytest.raises(CovermoveError, match="train options: algo is set by the protocol"):
        QUICK.with_changes(train_options={"algo": "dppo"})
    with pytest.raises(CovermoveError, match="train options: "):
        QUICK.with_changes(train_options={"hiden": 64})
    assert not (tmp_path / "a").exists()


def test_table_rows_are_declared_once():
    assert ROWS == ("baseline", "D-PPO", "H-PPO", "MINLP", "surrogate", "exact", "exact (half-integer)")
    assert FIGURE_ROWS[0] == "exact" and sorted(FIGURE_ROWS) == sorted(ROWS)
    assert set(PAPER_TABLE) == {"baseline", "D-PPO", "H-PPO", "MINLP", "surrogate"}
    assert PAPER_TABLE["surrogate"]["M2"] is None  # the paper's N/A
    assert len({row.stem for row in TABLE_I}) == len(TABLE_I)
    jobs = build_jobs(QUICK.with_changes(scenarios=("M1",)), {"M1": ("M1", load_scenario("M1", n_robots=3))})
    assert {job.row for job in jobs if job.table} == set(ROWS)
    assert {job.id for job in jobs} >= {"M1-exact", "M1-exact-half", "M1-MINLP", "M1-hppo-seed0", "M1-dppo-seed0"}
    assert {job.shipped for job in jobs if job.row in ("D-PPO", "H-PPO")} == {"M1-dppo-seed0", "M1-hppo-seed0"}
    minlp = next(job for job in jobs if job.row == "MINLP")
    assert minlp.method == "minlp" and minlp.options == {"time_limit": QUICK.minlp_time_limit}


# --------------------------------------------------------------------------- the folder's files are input


def claimed(out: Path, p) -> None:
    """``out`` as a reproduction of ``p`` leaves it after writing its protocol (before any job finished)."""
    out.mkdir()
    (out / PROTOCOL_FILE).write_text(json.dumps(p.to_json()))
    (out / "jobs").mkdir()


PROTOCOL_DAMAGE = [
    ("[1, 2]", "protocol.json: expected a JSON object"),
    ('{"name": "quick"', "protocol.json: malformed JSON"),
    ({"seeds": "2"}, "protocol.json: seeds: must be an integer"),
    ({"train_minutes": float("nan")}, "protocol.json: malformed JSON (NaN is not JSON)"),
    ({"scenarios": ["M1", "M1"]}, "protocol.json: scenarios: 'M1' is given twice"),
    ({"colour": "red"}, "protocol.json: colour: unknown setting"),
    ({"train_options": {"hidden": 0}}, "protocol.json: train options: training config: hidden must be"),
]


@pytest.mark.parametrize(("damage", "expected"), PROTOCOL_DAMAGE)
def test_a_malformed_protocol_json_is_refused_with_file_key_and_rule(tmp_path, tiny, damage, expected):
    out, p = tmp_path / "out", protocol(tiny)
    claimed(out, p)
    if isinstance(damage, dict):
        (out / PROTOCOL_FILE).write_text(json.dumps({**p.to_json(), **damage}))
    else:
        (out / PROTOCOL_FILE).write_text(damage)
    before = (out / PROTOCOL_FILE).read_bytes()
    with pytest.raises(CovermoveError) as info:
        reproduce(out, p, workers=1, progress=False)
    assert expected in str(info.value) and "\n" not in str(info.value)
    assert (out / PROTOCOL_FILE).read_bytes() == before and sorted(os.listdir(out)) == ["jobs", PROTOCOL_FILE]


def test_another_protocol_is_refused_naming_the_setting(tmp_path, tiny):
    out, p = tmp_path / "out", protocol(tiny)
    claimed(out, p)
    with pytest.raises(CovermoveError, match=r"other settings \(quick; seeds: 1 there, 2 asked\)"):
        reproduce(out, p.with_changes(seeds=2), workers=1, progress=False)


RECORD_DAMAGE = [
    ("{", "malformed JSON"),
    ([], "expected a JSON object"),
    ({"row": "MINLP"}, 'row: must be "baseline"'),
    ({"cost": "12"}, "cost: must be a finite number or null"),
    ({"cost": None}, "cost: a number exactly when finished is true"),
    ({"steps": -1}, "steps: must be a non-negative integer"),
    ({"wall_seconds": float("inf")}, "malformed JSON (Infinity is not JSON)"),
    ({"surprise": 1}, "surprise: not a key of this job's record"),
    ({"refused": "x", "failed": "y"}, "refused or failed, not both"),
]


@pytest.mark.parametrize(("damage", "expected"), RECORD_DAMAGE)
def test_a_malformed_job_record_is_refused_with_file_key_and_rule(tmp_path, tiny, damage, expected):
    out, p = tmp_path / "out", protocol(tiny)
    claimed(out, p)
    good = {"id": "tiny-baseline", "row": "baseline", "scenario": "tiny", "table": True, "cost": 41.5,
            "finished": True, "risk": 20.5, "time_penalty": 21.0, "steps": 11, "solve_seconds": 0.1,
            "wall_seconds": 0.5}  # fmt: skip
    path = out / "jobs" / "tiny-baseline.json"
    text = damage if isinstance(damage, str) else json.dumps({**good, **damage} if isinstance(damage, dict) else damage)
    path.write_text(text)
    with pytest.raises(CovermoveError) as info:
        reproduce(out, p, workers=1, progress=False)
    message = str(info.value)
    assert message.startswith(f"{path}: ") and expected in message and "\n" not in message
    assert "delete" in message  # what to do about it


def test_cli_refuses_a_malformed_record_and_a_folder_in_use_in_one_line(tmp_path, tiny):
    out, p = tmp_path / "out", protocol(tiny)
    claimed(out, p.with_changes(train_minutes=0.5))  # the protocol the command line below asks for
    args = [*CLI, "reproduce", "--scenarios", tiny, "--robots", "2", "--seeds", "1", "--train-minutes", "0.5"]
    quick = json.loads((out / PROTOCOL_FILE).read_text())
    (out / PROTOCOL_FILE).write_text(json.dumps({**quick, "ablation_seeds": 1, "ablation_scenarios": ["M2"]}))
    proc = subprocess.run([*args, "--out", str(out)], capture_output=True, text=True, timeout=60)
    one_line_error(proc, "protocol.json: ablation scenario 'M2' is not one of the scenarios")
    other = tmp_path / "other"
    with FolderLock(other, "reproduction folder"):  # another covermove process is writing there
        proc = subprocess.run([*args, "--out", str(other)], capture_output=True, text=True, timeout=60)
    one_line_error(proc, f"{other}: this reproduction folder is in use by another covermove process (pid {os.getpid()}")
    assert sorted(os.listdir(other)) == [".covermove.lock"]


# --------------------------------------------------------------------------- kill -9 and SIGTERM


def _alive(pid: int) -> bool:
    """Whether ``pid`` runs (a zombie, dead but not yet reaped by its new parent, counts as gone)."""
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return False
    return stat.rsplit(")", 1)[1].split()[0] != "Z"


def _workers(parent: int) -> list[int]:
    """The pool's worker processes of ``parent`` (multiprocessing's spawned children, not its resource tracker)."""
    found = []
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit():
            continue
        try:
            stat = (entry / "stat").read_text()
            command = (entry / "cmdline").read_bytes()
        except OSError:
            continue
        if int(stat.rsplit(")", 1)[1].split()[1]) == parent and b"spawn_main" in command:
            found.append(int(entry.name))
    return found


def _default_sigint() -> None:
    """In the child: SIGINT at its default, as in a terminal. A suite started in the background (``make test &``)
    passes SIGINT on ignored, and Python then leaves it ignored, so Ctrl-C would never reach the reproduction."""
    signal.signal(signal.SIGINT, signal.SIG_DFL)


def _start_solving(tmp_path: Path, tiny: str) -> tuple[subprocess.Popen, Path, list[int]]:
    """``covermove reproduce`` of two scenarios with two workers, returned once both workers are inside SCIP.

    The longest jobs go first: the two MINLP solves (the quick protocol's 20 s limit, which SCIP spends in full
    on this scenario). A worker inside SCIP has made its options folder ``covermove-scip-*`` in its TMPDIR.
    """
    twin = tmp_path / "twin.toml"
    twin.write_text(TINY)
    out, scratch = tmp_path / "out", tmp_path / "scratch"
    scratch.mkdir()
    proc = subprocess.Popen(
        [*CLI, "reproduce", "--scenarios", f"{tiny},{twin}", "--robots", "2", "--seeds", "1", "--train-minutes",
         "0.05", "--workers", "2", "--out", str(out), "--quiet"],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env={**os.environ, "TMPDIR": str(scratch)},
        preexec_fn=_default_sigint,
    )  # fmt: skip
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline:
        workers = _workers(proc.pid)
        if len(workers) == 2 and len(list(scratch.glob("covermove-scip-*"))) == 2:
            return proc, out, workers
        assert proc.poll() is None, proc.communicate()
        time.sleep(0.1)
    proc.kill()
    raise AssertionError("the workers did not reach SCIP in 2 minutes")


def _gone(pids: list[int], seconds: float) -> bool:
    deadline = time.monotonic() + seconds
    while time.monotonic() < deadline:
        if not any(_alive(pid) for pid in pids):
            return True
        time.sleep(0.1)
    return False


def _assert_resumable(out: Path) -> None:
    """Nothing writes any more, no lock is held, and only finished jobs are recorded (not the MINLP solves)."""
    sizes = {path: path.stat().st_size for path in out.rglob("*") if path.is_file()}
    time.sleep(1.0)
    assert {path: path.stat().st_size for path in out.rglob("*") if path.is_file()} == sizes
    FolderLock(out).acquire().release()  # free
    assert json.loads((out / PROTOCOL_FILE).read_text())["name"] == "quick"
    assert not (out / "report.md").exists()
    recorded = {path.stem: json.loads(path.read_text()) for path in out.glob("jobs/*.json")}
    assert not {"tiny-MINLP", "twin-MINLP"} & set(recorded)
    assert all(record["finished"] and (out / "solutions" / f"{job}.json").is_file() for job, record in recorded.items())


linux_only = pytest.mark.skipif(not sys.platform.startswith("linux"), reason="reads /proc for the workers")


@linux_only
def test_kill_9_of_the_parent_stops_its_workers(tmp_path, tiny):
    proc, out, workers = _start_solving(tmp_path, tiny)
    proc.send_signal(signal.SIGKILL)
    proc.wait(timeout=30)
    try:  # well before their SCIP solves end (20 s), which would let an orphan notice at its next job
        assert _gone(workers, 5), "workers outlived their parent"
    finally:
        for pid in workers:  # never leave them behind, even when the test fails
            if _alive(pid):
                os.kill(pid, signal.SIGKILL)
        proc.communicate(timeout=30)  # the workers held its pipes too
    _assert_resumable(out)


@linux_only
@pytest.mark.parametrize("signum", [signal.SIGTERM, signal.SIGINT])
def test_sigterm_or_sigint_stops_the_workers_and_leaves_the_folder_resumable(tmp_path, tiny, signum):
    proc, out, workers = _start_solving(tmp_path, tiny)
    proc.send_signal(signum)  # to the parent alone (Ctrl-C in a terminal reaches the workers too; they ignore it)
    try:
        proc.wait(timeout=60)  # the parent stops its workers (SIGTERM, SIGKILL after 10 s), then exits
        assert _gone(workers, 1), "workers outlived their parent"
    finally:
        for pid in workers:
            if _alive(pid):
                os.kill(pid, signal.SIGKILL)
        _, stderr = proc.communicate(timeout=30)
    assert proc.returncode == 128 + signum, stderr
    lines = stderr.strip().splitlines()
    assert lines[-2:] == [
        f"reproduce: stopped; the finished jobs are kept in {out}: rerun the same command to resume",
        f"covermove: interrupted ({signal.Signals(signum).name})",
    ]
    assert "Traceback" not in stderr
    _assert_resumable(out)
