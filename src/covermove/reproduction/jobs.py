"""Running one job of a reproduction, in whatever process or machine it lands on.

A job writes its files into the output folder (which a Ray cluster must share) and returns a small JSON record;
the driver stores that record as ``jobs/<id>.json``, which is what marks the job done. A training job that was
interrupted resumes from its run folder's last checkpoint.
"""

from __future__ import annotations

import json
import os
import time
import traceback
from pathlib import Path
from typing import Any

from covermove.errors import CovermoveError
from covermove.files import write_text_atomic
from covermove.reproduction.protocol import Job

SOLUTIONS, FIGURES, RUNS = "solutions", "figures", "runs"


def run_job(job_data: dict[str, Any], out: str) -> dict[str, Any]:
    """Run one job (given as :meth:`Job.to_json`) with its files under ``out``; returns its record.

    A method that refuses (too large, a missing optional package) gives a record with ``refused``; an
    unexpected error gives ``failed`` with its traceback's last line, so the other jobs still run.
    """
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    job = Job.from_json(job_data)
    start = time.perf_counter()
    record: dict[str, Any] = {"id": job.id, "row": job.row, "scenario": job.scenario_key, "table": job.table}
    try:
        if job.train is not None:
            result = _train(job, Path(out))
        elif job.shipped is not None:
            result = _shipped(job, Path(out))
        else:
            result = _solve(job, Path(out))
        record.update(result)
    except CovermoveError as exc:
        record["refused"] = str(exc)
    except Exception as exc:  # a bug must not lose the other jobs' work: it is reported, and the run exits 1
        last = traceback.format_exc().strip().splitlines()[-1]
        record["failed"] = f"{type(exc).__name__}: {exc}" if str(exc) else last
    record["wall_seconds"] = round(time.perf_counter() - start, 3)
    return record


def _solve(job: Job, out: Path) -> dict[str, Any]:
    from covermove.route.scenario import load_scenario
    from covermove.ruler import remember
    from covermove.solvers import solve

    scenario = load_scenario(job.scenario, n_robots=job.n_robots)
    assert job.method is not None
    result = solve(scenario, job.method, **job.options)
    remember(result, job.options)  # the exact row's solve is the table's reference: not solved again
    _write_solution(out, job, scenario, result)
    return _result_fields(result)


def _train(job: Job, out: Path) -> dict[str, Any]:
    import torch

    from covermove.learning.config import TrainConfig
    from covermove.learning.trainer import Trainer
    from covermove.route.scenario import load_scenario
    from covermove.solvers import solve

    torch.set_num_threads(1)  # one job per core
    assert job.train is not None
    run_dir = out / RUNS / job.id
    config = TrainConfig(scenario=job.scenario, n_robots=job.n_robots, torch_threads=1, **job.train)
    resume = (run_dir / "checkpoint.pt").is_file()
    if not resume:  # a start interrupted before its first checkpoint: nothing to resume, start again
        discard_run(out, job)
    summary = Trainer(config, run_dir, resume=resume).train(progress_bar=False)
    scenario = load_scenario(job.scenario, n_robots=job.n_robots)
    result = solve(scenario, f"policy:{run_dir}")
    _write_solution(out, job, scenario, result)
    return _run_record(out, run_dir, result, summary)


def _run_record(out: Path, run_dir: Path, result: Any, summary: dict[str, Any]) -> dict[str, Any]:
    """A learner job's record: the replayed result, where its run is, how long it trained, how it evaluated."""
    metrics = _last_metrics(run_dir)
    return {
        **_result_fields(result),
        "run_dir": str(run_dir.relative_to(out)),
        "train_seconds": metrics.get("wall_seconds"),
        "env_steps": metrics.get("env_steps"),
        "mean_gap_over_placements": summary.get("mean_gap"),
        "placements": summary.get("placements"),
        "placements_finished": summary.get("finished"),
    }


SHIPPED = "shipped"
"""The package folder (``covermove/reproduction/shipped/``) of the trained runs shipped with covermove."""


def shipped_runs() -> Path:
    """Where the shipped runs are (made by ``scripts/ship_runs.py``; each with its ``provenance.json``)."""
    from importlib.resources import files

    return Path(str(files("covermove.reproduction"))) / SHIPPED


def _shipped(job: Job, out: Path) -> dict[str, Any]:
    """A shipped run: copied into the reproduction's folder and evaluated here — at the reference placement (the
    table's cell) and at every evaluation placement of its config, against this covermove's references
    (:mod:`covermove.ruler`; never the run's own ``references.json``) — not retrained."""
    import shutil

    from covermove import ruler
    from covermove.files import read_json
    from covermove.learning import evaluation
    from covermove.learning.runs import load_agent
    from covermove.route.scenario import load_scenario
    from covermove.solvers import solve

    assert job.shipped is not None
    source = shipped_runs() / job.shipped
    if not (source / "provenance.json").is_file():
        have = sorted(p.name for p in shipped_runs().glob("*") if p.is_dir()) if shipped_runs().is_dir() else []
        raise CovermoveError(
            f"no shipped run {job.shipped} in this covermove (it has: {', '.join(have) or 'none'}); "
            "run the protocol that trains its learners (covermove reproduce --full)"
        )
    run_dir = out / RUNS / job.id
    discard_run(out, job)
    shutil.copytree(source, run_dir)
    scenario = load_scenario(job.scenario, n_robots=job.n_robots)
    result = solve(scenario, f"policy:{run_dir}")
    _write_solution(out, job, scenario, result)
    agent, config = load_agent(run_dir)
    rows = evaluation.placements(scenario, config.eval_placements, config.seed)
    references = {scenario.n_robots: ruler.references(scenario, rows, budget_seconds=ruler.EVALUATE_SECONDS)}
    summary = evaluation.evaluate(agent, [scenario], rows, references)
    record = _run_record(out, run_dir, result, summary)
    return {**record, "source": "shipped", "provenance": read_json(run_dir / "provenance.json")}


def discard_run(out: Path, job: Job) -> None:
    """Remove a training job's run folder (its own, inside the reproduction's folder) so that it starts afresh."""
    import shutil

    run_dir = out / RUNS / job.id
    if run_dir.is_symlink() or run_dir.is_file():
        run_dir.unlink()
    elif run_dir.exists():
        shutil.rmtree(run_dir)


def _result_fields(result: Any) -> dict[str, Any]:
    data = result.to_json()
    keep = ("cost", "finished", "risk", "time_penalty", "steps", "solve_seconds", "lower_bound", "accumulated_cost")
    return {key: data[key] for key in keep if key in data}


def _write_solution(out: Path, job: Job, scenario: Any, result: Any) -> None:
    from covermove.drawing.plots import plot_trajectory, save_figure

    write_text_atomic(out / SOLUTIONS / f"{job.id}.json", json.dumps(result.to_json()) + "\n")
    title = f"{scenario.name}, {job.row}" + (f" (seed {job.train['seed']})" if job.train else "")
    fig = plot_trajectory(scenario, result.trajectory, title=title, method=job.row)
    save_figure(fig, out / FIGURES / f"{job.id}.png")


def _last_metrics(run_dir: Path) -> dict[str, float]:
    import csv

    with (run_dir / "metrics.csv").open() as handle:
        rows = list(csv.DictReader(handle))
    if not rows:
        return {}
    return {"wall_seconds": float(rows[-1]["wall_seconds"]), "env_steps": int(rows[-1]["env_steps"])}
