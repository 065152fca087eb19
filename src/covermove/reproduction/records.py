"""A job's record (``OUT/jobs/<id>.json``): what marks a job done, read back as input and checked.

A record of the wrong shape is refused in one line naming the file, the key and the rule. A well-formed record
counts only while what it records is still there: its solution file and, for a training job, a run folder that
the figures can read; otherwise the job runs again.
"""

from __future__ import annotations

import json
import math
from collections.abc import Callable
from pathlib import Path
from typing import Any

from covermove.errors import CovermoveError
from covermove.reproduction.jobs import RUNS, SOLUTIONS
from covermove.reproduction.protocol import Job

JOBS = "jobs"


def _number(value: Any) -> bool:
    return isinstance(value, int | float) and not isinstance(value, bool) and math.isfinite(value)


def _count(value: Any) -> bool:
    return isinstance(value, int) and not isinstance(value, bool) and value >= 0


def _maybe(rule: Callable[[Any], bool]) -> Callable[[Any], bool]:
    return lambda value: value is None or rule(value)


def _text(value: Any) -> bool:
    return isinstance(value, str)


RESULT_RULES: dict[str, tuple[Callable[[Any], bool], str]] = {
    "cost": (_maybe(_number), "must be null or a finite number"),
    "finished": (lambda v: isinstance(v, bool), "must be true or false"),
    "risk": (_maybe(_number), "must be null or a finite number"),
    "time_penalty": (_maybe(_number), "must be null or a finite number"),
    "steps": (_count, "must be a non-negative integer"),
    "solve_seconds": (lambda v: _number(v) and v >= 0, "must be a non-negative number"),
    "lower_bound": (_maybe(_number), "must be null or a finite number"),
    "accumulated_cost": (_maybe(_number), "must be null or a finite number"),
}
TRAIN_RULES: dict[str, tuple[Callable[[Any], bool], str]] = {
    "run_dir": (_text, "must be the run folder"),
    "train_seconds": (_maybe(lambda v: _number(v) and v >= 0), "must be null or a non-negative number"),
    "env_steps": (_maybe(_count), "must be null or a non-negative integer"),
    "mean_gap_over_placements": (_maybe(_number), "must be null or a finite number"),
    "placements": (_maybe(_count), "must be null or a non-negative integer"),
    "placements_finished": (_maybe(_count), "must be null or a non-negative integer"),
}
SHIPPED_RULES: dict[str, tuple[Callable[[Any], bool], str]] = {
    "source": (lambda v: v == "shipped", 'must be "shipped"'),
    "provenance": (lambda v: isinstance(v, dict), "must be an object (how the shipped run was made)"),
}
OUTCOME_RULES: dict[str, tuple[Callable[[Any], bool], str]] = {
    "refused": (_text, "must be the refusal's message"),
    "failed": (_text, "must be the failure's message"),
}


def record_path(out: Path, job: Job) -> Path:
    return out / JOBS / f"{job.id}.json"


def read_record(out: Path, job: Job) -> dict[str, Any] | None:
    """The job's record, or ``None`` where there is none (the job runs). A malformed record is refused."""
    path = record_path(out, job)
    if not path.exists() and not path.is_symlink():
        return None
    if not path.is_file():
        raise CovermoveError(f"{path}: not a regular file; remove it to run the job again")
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError, RecursionError) as exc:
        raise CovermoveError(f"{path}: unreadable ({type(exc).__name__}); delete it to run the job again") from None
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
            raise CovermoveError(f"{key}: must be {json.dumps(value)} (this job's), got {_shown(data[key])}")
    if "wall_seconds" not in data:
        raise CovermoveError("wall_seconds: missing")
    if not (_number(data["wall_seconds"]) and data["wall_seconds"] >= 0):
        raise CovermoveError("wall_seconds: must be a non-negative number")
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
        rule, text = rules[key]
        if not rule(value):
            raise CovermoveError(f"{key}: {text}, got {_shown(value)}")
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


def _shown(value: Any) -> str:
    text = json.dumps(value) if not isinstance(value, dict | list) else f"a JSON {type(value).__name__}"
    return text if len(text) <= 40 else text[:39] + "…"
