"""covermove reproduce: every file written, the table right, resumption after an interruption, the executors agree."""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("torch")

from conftest import REPRODUCTION_TINY as TINY

from covermove.errors import CovermoveError
from covermove.reproduction import QUICK, reproduce
from covermove.reproduction import executors as executors_module
from covermove.reproduction.protocol import build_jobs
from covermove.route.scenario import load_scenario
from covermove.solvers import solve


@pytest.fixture
def tiny(tmp_path: Path) -> str:
    path = tmp_path / "tiny.toml"
    path.write_text(TINY)
    return str(path)


def protocol(tiny: str, **changes):
    """A reproduction of the tiny scenario that takes seconds: short training by steps, short solver limits (SCIP
    does not prove this one within 20 s, and its row's cost is left out of the comparisons)."""
    settings = dict(
        scenarios=(tiny,), n_robots=2, seeds=2, train_minutes=None, train_steps=32 * 16 * 3,
        train_options={"num_envs": 32, "rollout_steps": 16, "eval_every": 2, "checkpoint_seconds": 1e9},
        minlp_time_limit=2.0, surrogate_budget=8, surrogate_time_limit=20.0,
        ablation_scenarios=(tiny,), ablation_seeds=1, shipped_runs=False,
    )  # fmt: skip
    settings.update(changes)
    return QUICK.with_changes(**settings)


def comparable(cells):
    """The table without what depends on the wall clock: wall times, and the cost and bound of the time-limited
    MINLP (SCIP stopped at its limit; its row must still be a crossing)."""
    timed = {"wall_seconds"}
    return [
        {k: v for k, v in c.to_json().items() if k not in timed and not (c.row == "MINLP" and k in CLOCKED)}
        for c in cells
    ]


CLOCKED = {"cost", "gap", "lower_bound", "reward"}


def test_reproduction_writes_every_file_and_a_right_table(tiny, tmp_path):
    out = tmp_path / "out"
    p = protocol(tiny)
    done = reproduce(out, p, workers=1, progress=False)
    scenario = load_scenario(tiny, n_robots=2)
    jobs = build_jobs(p, {tiny: ("tiny", scenario)})
    assert done.ran == len(jobs) and done.failed == 0
    for name in ("protocol.json", "table.md", "table.csv", "table.json", "report.md"):
        assert (out / name).is_file(), name
    for job in jobs:
        assert (out / "jobs" / f"{job.id}.json").is_file()
        record = json.loads((out / "jobs" / f"{job.id}.json").read_text())
        if "refused" in record:  # an optional package is missing: the row says so, nothing else is written
            continue
        assert (out / "solutions" / f"{job.id}.json").is_file()
        assert (out / "figures" / f"{job.id}.png").stat().st_size > 1000
        if job.train is not None:
            assert (out / "runs" / job.id / "model.pt").is_file()
    for figure in ("tiny_environment.png", "tiny_training.png", "tiny_ablation.png"):
        assert (out / "figures" / figure).stat().st_size > 1000, figure
    report = (out / "report.md").read_text()
    for figure in ("tiny_training.png", "tiny_ablation.png", "tiny-exact.png"):
        assert f"figures/{figure}" in report

    by_row = {c.row: c for c in done.table}
    exact = solve(scenario, "exact").cost
    assert by_row["exact"].cost == pytest.approx(exact) and by_row["exact"].gap == 0
    assert by_row["baseline"].cost == pytest.approx(solve(scenario, "baseline").cost)
    assert by_row["baseline"].gap == pytest.approx((by_row["baseline"].cost - exact) / exact)
    assert by_row["exact (half-integer)"].cost <= exact + 1e-9
    assert by_row["D-PPO"].runs == 2 and by_row["H-PPO"].runs == 2
    for cell in done.table:  # every reported bound is below the certified optimum (continuous speeds included)
        if cell.lower_bound is not None:
            assert cell.lower_bound <= exact + 1e-6
    for record in done.records:  # every cost is a replayed crossing, never below the finer optima
        if record.get("cost") is not None and record["row"] not in ("MINLP", "exact (half-integer)"):
            assert record["cost"] >= by_row["exact (half-integer)"].cost - 1e-9
    csv_lines = (out / "table.csv").read_text().splitlines()
    assert len(csv_lines) == 1 + len(done.table)
    data = json.loads((out / "table.json").read_text())
    assert len(data["jobs"]) == len(jobs)


def test_an_interrupted_reproduction_resumes_where_it_stopped(tiny, tmp_path, monkeypatch):
    out = tmp_path / "out"
    p = protocol(tiny, seeds=1, ablation_seeds=0)
    real = executors_module.run_job
    calls: list[str] = []

    def interrupted_after_three(job_data, where):
        if len(calls) == 3:
            raise KeyboardInterrupt
        calls.append(job_data["id"])
        return real(job_data, where)

    monkeypatch.setattr(executors_module, "run_job", interrupted_after_three)
    with pytest.raises(KeyboardInterrupt):
        reproduce(out, p, workers=1, progress=False)
    first = sorted(path.name for path in (out / "jobs").iterdir())
    assert len(first) == 3 and not (out / "report.md").exists()
    stamps = {name: (out / "jobs" / name).stat().st_mtime_ns for name in first}

    resumed: list[str] = []

    def counting(job_data, where):
        resumed.append(job_data["id"])
        return real(job_data, where)

    monkeypatch.setattr(executors_module, "run_job", counting)
    done = reproduce(out, p, workers=1, progress=False)
    total = len(build_jobs(p, {tiny: ("tiny", load_scenario(tiny, n_robots=2))}))
    assert sorted(resumed + calls) == sorted(r["id"] for r in done.records) and len(resumed) == total - 3
    assert not set(resumed) & set(calls)  # nothing ran twice
    assert {name: (out / "jobs" / name).stat().st_mtime_ns for name in first} == stamps
    assert (out / "report.md").is_file() and done.ran == total - 3

    again = reproduce(out, p, workers=1, progress=False)  # everything done: nothing runs, the table is the same
    assert again.ran == 0 and comparable(again.table) == comparable(done.table)

    # A recorded job whose files are gone, or whose run folder the figures cannot read (metrics written by two
    # processes at once: wall_seconds decreases), runs again; the others stay done.
    (out / "solutions" / "tiny-exact.json").unlink()
    metrics = out / "runs" / "tiny-hppo-seed0" / "metrics.csv"
    lines = metrics.read_text().splitlines()
    metrics.write_text("\n".join([lines[0], *lines[2:], lines[1]]) + "\n")
    said: list[str] = []
    resumed.clear()
    fixed = reproduce(out, p, workers=1, progress=False, log=said.append)
    assert sorted(resumed) == ["tiny-exact", "tiny-hppo-seed0"] and fixed.ran == 2
    assert any(line.startswith("tiny-exact: runs again: its solution") for line in said)
    assert any("tiny-hppo-seed0: runs again: its run folder is unusable" in line and "decreases" in line
               for line in said)  # fmt: skip
    assert comparable([c for c in fixed.table if c.row == "exact"]) == comparable(
        [c for c in done.table if c.row == "exact"]
    )
    shutil.rmtree(out / "runs" / "tiny-dppo-seed0")
    resumed.clear()
    assert reproduce(out, p, workers=1, progress=False).ran == 1 and resumed == ["tiny-dppo-seed0"]


def test_a_folder_of_another_protocol_or_other_files_is_refused(tiny, tmp_path):
    out = tmp_path / "out"
    reproduce(out, protocol(tiny, seeds=1, ablation_seeds=0, half_integer=False), workers=1, progress=False)
    with pytest.raises(CovermoveError, match="other settings"):
        reproduce(out, protocol(tiny, seeds=2, ablation_seeds=0), workers=1, progress=False)
    stranger = tmp_path / "stranger"
    stranger.mkdir()
    (stranger / "notes.txt").write_text("mine")
    with pytest.raises(CovermoveError, match="not empty"):
        reproduce(stranger, protocol(tiny, seeds=1), workers=1, progress=False)
    assert (stranger / "notes.txt").read_text() == "mine"


@pytest.mark.parametrize(
    "changes, message",
    [
        ({"seeds": 0}, "seeds"),
        ({"train_minutes": -1.0}, "train minutes"),
        ({"minlp_time_limit": 0}, "minlp time limit"),
        ({"scenarios": ()}, "at least one scenario"),
    ],
)
def test_bad_protocols_are_refused_in_one_line(tiny, changes, message):
    with pytest.raises(CovermoveError, match=message):
        protocol(tiny, **changes)


@pytest.mark.slow
def test_worker_processes_and_ray_give_the_same_table_as_one_process(tiny, tmp_path):
    pytest.importorskip("ray")
    p = protocol(tiny, seeds=1, ablation_seeds=0, half_integer=False)
    serial = reproduce(tmp_path / "serial", p, workers=1, progress=False)
    pool = reproduce(tmp_path / "pool", p, workers=2, progress=False)
    ray = reproduce(tmp_path / "ray", p, ray="local", progress=False)
    assert comparable(pool.table) == comparable(serial.table)
    assert comparable(ray.table) == comparable(serial.table)


@pytest.mark.slow
def test_cli_reproduce_runs_and_rejects_bad_input(tiny, tmp_path):
    exe = [sys.executable, "-m", "covermove.cli", "reproduce"]
    out = tmp_path / "cli"
    args = ["--scenarios", tiny, "--robots", "2", "--seeds", "1", "--train-minutes", "0.02", "--workers", "1"]
    run = subprocess.run([*exe, *args, "--out", str(out), "--quiet"], capture_output=True, text=True, timeout=300)
    assert run.returncode == 0, run.stderr
    assert "H-PPO" in run.stdout and (out / "report.md").is_file()
    for bad, message in (
        (["--scenarios", "nope"], "nope"),
        (["--quick", "--full"], "not allowed"),
        (["--seeds", "0"], "--seeds"),
        ([*args, "--out", str(tmp_path / "cli" / "report.md")], "report.md"),
    ):
        run = subprocess.run([*exe, *bad], capture_output=True, text=True, timeout=60, cwd=tmp_path)
        assert run.returncode == 2, (bad, run.stderr)
        assert message in run.stderr and len(run.stderr.strip().splitlines()) == 1 and "Traceback" not in run.stderr


@pytest.mark.slow
def test_shipped_runs_are_evaluated_not_retrained_and_the_report_says_so(tiny, tmp_path, monkeypatch):
    """With shipped runs, the learners' rows are the shipped runs (their actor alone, in half precision), copied and
    evaluated, not retrained; the ablation's base is trained here; the report names each row's source."""
    from covermove.learning.config import TrainConfig
    from covermove.learning.runs import load_agent, save_policy
    from covermove.learning.trainer import Trainer
    from covermove.reproduction import jobs as jobs_module

    shipped = tmp_path / "shipped"
    for algo in ("dppo", "hppo"):
        work = tmp_path / "train" / algo
        config = TrainConfig(
            scenario=tiny, n_robots=2, algo=algo, total_steps=32 * 16 * 3, num_envs=32, rollout_steps=16,
            eval_every=2, torch_threads=1,
        )  # fmt: skip
        Trainer(config, work, log=lambda line: None).train(progress_bar=False)
        target = shipped / f"tiny-{algo}-seed0"
        target.mkdir(parents=True)
        for name in ("config.json", "scenario.toml", "references.json", "metrics.csv", "evaluation.json"):
            shutil.copy(work / name, target / name)
        agent, _ = load_agent(work)
        save_policy(agent, target / "policy.pt")
        (target / "provenance.json").write_text(json.dumps({"command": "test", "commit": "abc", "date": "today"}))
        assert (target / "policy.pt").stat().st_size < (work / "model.pt").stat().st_size / 2
    monkeypatch.setattr(jobs_module, "shipped_runs", lambda: shipped)
    out = tmp_path / "out"
    p = protocol(tiny, seeds=1, shipped_runs=True)
    done = reproduce(out, p, workers=1, progress=False)
    assert done.failed == 0
    by_id = {r["id"]: r for r in done.records}
    for algo in ("dppo", "hppo"):
        record = by_id[f"tiny-{algo}-seed0"]
        assert record["source"] == "shipped" and record["provenance"]["commit"] == "abc"
        assert not (out / "runs" / f"tiny-{algo}-seed0" / "checkpoint.pt").exists()  # evaluated, not trained
        solved = solve(load_scenario(tiny, n_robots=2), f"policy:{out / 'runs' / f'tiny-{algo}-seed0'}")
        assert record["cost"] == pytest.approx(solved.cost) if solved.finished else record["cost"] is None
    assert by_id["tiny-hppo-here-seed0"]["table"] is False and "train_seconds" in by_id["tiny-hppo-here-seed0"]
    report = (out / "report.md").read_text()
    assert "a run shipped with covermove, evaluated here, not retrained" in report
    assert "trained in this run" in report
    monkeypatch.setattr(jobs_module, "shipped_runs", lambda: tmp_path / "nothing")
    missing = reproduce(tmp_path / "out2", p, workers=1, progress=False)
    refused = next(r for r in missing.records if r["id"] == "tiny-dppo-seed0")
    assert "no shipped run tiny-dppo-seed0" in refused["refused"]


def test_the_shipped_runs_are_the_quick_protocols_learner_rows_and_act():
    """The package ships one trained run per learner row of the quick protocol, at most 5 MB in all, each with its
    provenance, and each loads as a team that crosses its scenario at the reference placement."""
    from covermove.learning.evaluation import roll_out
    from covermove.learning.runs import load_agent
    from covermove.reproduction.jobs import shipped_runs
    from covermove.reproduction.rows import LEARNERS

    folder = shipped_runs()
    expected = {f"{s}-{row.stem}-seed0" for s in QUICK.scenarios for row in LEARNERS}
    assert expected <= {p.name for p in folder.iterdir() if p.is_dir()}
    assert sum(f.stat().st_size for f in folder.rglob("*") if f.is_file()) <= 5 * 2**20
    for name in sorted(expected):
        run = folder / name
        provenance = json.loads((run / "provenance.json").read_text())
        assert {"command", "commit", "date", "train_minutes", "seed"} <= set(provenance)
        # The command is the one that trains this run: its own name and training seed, its scenario's budget.
        row, trained = name.rsplit("-seed", 1)[0], f"{name.rsplit('-seed', 1)[0]}-seed{provenance['seed']}"
        command = provenance["command"]
        assert command.endswith(f"--only {trained}") and f"--minutes {provenance['scenario']}=" in command, command
        assert (f"--seed {row}={provenance['seed']}" in command) == (provenance["seed"] != int(name[-1]))
        agent, config = load_agent(run)
        assert config.scenario == name.split("-")[0] and config.n_robots == QUICK.n_robots
        scenario = agent.scenario
        rows = np.array([scenario.reference_positions], dtype=np.float64)
        assert roll_out(agent, scenario, rows).finished.all(), name
