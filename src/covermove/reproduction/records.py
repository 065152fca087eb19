"""A job's record (``OUT/jobs/<id>.json``): what marks a job done, read back as input and checked.

A record of the wrong shape is refused in one line naming the file, the key and the rule. A well-formed record
counts only while what it records is still there: its solution file and, for a training job, a run folder that
the figures can read; otherwise the job runs again.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from covermove import checks
from covermove.errors import CovermoveError
from covermove.files import read_json
from covermove.reproduction.jobs import RUNS, SOLUTIONS
from covermove.reproduction.protocol import Job

JOBS = "jobs"


_COST = checks.optional(checks.NUMBER)
_COUNT = checks.COUNT
_SECONDS = checks.NON_NEGATIVE
_TEXT = checks.text(nonempty=False)

RESULT_RULES: dict[str, checks.Check] = {
    "cost": _COST,
    "finished": checks.switch(),
    "risk": _COST,
    "time_penalty": _COST,
    "steps": _COUNT,
    "solve_seconds": _SECONDS,
    "lower_bound": _COST,
    "accumulated_cost": _COST,
}
TRAIN_RULES: dict[str, checks.Check] = {
    "run_dir": checks.text(),
    "train_seconds": checks.optional(_SECONDS),
    "env_steps": checks.optional(_COUNT),
    "mean_gap_over_placements": _COST,
    "placements": checks.optional(_COUNT),
    "placements_finished": checks.optional(_COUNT),
}
SHIPPED_RULES: dict[str, checks.Check] = {
    "source": checks.choice("shipped"),
    "provenance": checks.Check("an object (how the shipped run was made)", lambda v: _object(v)),
}
OUTCOME_RULES: dict[str, checks.Check] = {"refused": _TEXT, "failed": _TEXT}


def _object(value: Any) -> dict[str, Any]:
    if not isinstance(value, dict):
        raise checks.Rejected
    return value


def record_path(out: Path, job: Job) -> Path:
    return out / JOBS / f"{job.id}.json"


def read_record(out: Path, job: Job) -> dict[str, Any] | None:
    """The job's record, or ``None`` where there is none (the job runs). A malformed record is refused."""
    path = record_path(out, job)
    if not path.exists() and not path.is_symlink():
        return None
    try:
        data = read_json(path)
    except CovermoveError as exc:
        raise CovermoveError(f"{exc}; delete it to run the job again") from None
    try:
        check_record(data, job)
    except CovermoveError as exc:
        raise CovermoveError(f"{path}: {exc}; delete the file to run the job again") from None
    return data


def check_record(data: Any, job: Job) -> None:
    """Raise ``key: rule`` for the first thing wrong with a record of ``job``."""
    if not isinstance(data, dict):
        raise CovermoveError("expected a JSON object (a job's record)")
    expected = {"id": job.id, "row": job.row, "scenario": job.scenario_key, "table": job.table}
    for key, value in expected.items():
        if key not in data:
            raise CovermoveError(f"{key}: missing")
        if data[key] != value or type(data[key]) is not type(value):
            raise CovermoveError(f"{key}: must be {json.dumps(value)} (this job's), got {checks.shown(data[key])}")
    if "wall_seconds" not in data:
        raise CovermoveError("wall_seconds: missing")
    problem = _SECONDS.problem(data["wall_seconds"])
    if problem is not None:
        raise CovermoveError(f"wall_seconds: {problem}")
    outcomes = [key for key in OUTCOME_RULES if key in data]
    rules = dict(OUTCOME_RULES)
    if len(outcomes) > 1:
        raise CovermoveError(f"{outcomes[1]}: a record is refused or failed, not both")
    if not outcomes:  # a result: the solver's or the trained team's crossing (or its unfinished episode)
        rules.update(RESULT_RULES)
        if _learner(job):
            rules.update(TRAIN_RULES)
        if job.shipped is not None:
            rules.update(SHIPPED_RULES)
        for key in ("cost", "finished", "steps", *(("run_dir",) if _learner(job) else ())):
            if key not in data:
                raise CovermoveError(f"{key}: missing")
    for key, value in data.items():
        if key in expected or key == "wall_seconds":
            continue
        if key not in rules:
            raise CovermoveError(f"{key}: not a key of this job's record")
        problem = rules[key].problem(value)
        if problem is not None:
            raise CovermoveError(f"{key}: {problem}")
    if not outcomes:
        if (data["cost"] is not None) != data["finished"]:
            raise CovermoveError("cost: a number exactly when finished is true (only crossings have a cost)")
        if _learner(job) and data["run_dir"] != f"{RUNS}/{job.id}":
            raise CovermoveError(f"run_dir: must be {RUNS}/{job.id} (this job's run folder)")


def missing_output(out: Path, job: Job, record: dict[str, Any]) -> str | None:
    """Why a well-formed record no longer stands for its job's files (the job must run again), or ``None``."""
    if "refused" in record or "failed" in record:
        return None
    solution = out / SOLUTIONS / f"{job.id}.json"
    if not solution.is_file():
        return f"its solution {solution} is missing"
    if _learner(job):
        run = out / record["run_dir"]
        if not run.is_dir():
            return f"its run folder {run} is missing"
        from covermove.drawing.curves import check_run

        try:
            check_run(run)
        except CovermoveError as exc:
            return f"its run folder is unusable ({' '.join(str(exc).split())})"
    return None


def _learner(job: Job) -> bool:
    """A job whose record points to a run folder: a training job, or a shipped run's evaluation."""
    return job.train is not None or job.shipped is not None
