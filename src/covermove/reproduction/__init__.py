"""``covermove reproduce``: the paper's Table I and figures, end to end, with the certified optimum as the ruler.

One output folder holds everything::

    OUT/protocol.json      the settings (a rerun resumes only the same protocol)
    OUT/jobs/<job>.json    one record per finished job: what makes a rerun skip it
    OUT/solutions/, OUT/figures/, OUT/runs/
    OUT/table.md, table.csv, table.json, report.md

The jobs (solver runs, training seeds) are independent; they run in local worker processes, or on a Ray cluster.
"""

from __future__ import annotations

import json
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from covermove.errors import CovermoveError
from covermove.io import write_text_atomic
from covermove.reproduction.executors import executor
from covermove.reproduction.jobs import run_job
from covermove.reproduction.protocol import FULL, PROTOCOLS, QUICK, Job, Protocol, build_jobs, check
from covermove.reproduction.table import Cell, cells, scenario_table, summary_table, to_csv

JOBS = "jobs"


@dataclass(frozen=True)
class Reproduction:
    """What :func:`reproduce` wrote."""

    out: Path
    table: list[Cell]
    records: list[dict[str, Any]]
    ran: int  # jobs run by this call (the others were already done)
    failed: int


def reproduce(
    out: str | Path,
    protocol: Protocol | str = QUICK,
    workers: int | None = None,
    ray: str | None = None,
    progress: bool = True,
    log: Callable[[str], None] | None = None,
) -> Reproduction:
    """Run every job of ``protocol`` not yet done in ``out``, then write the table, figures and report.

    ``log`` receives one line once everything is validated, before the work starts."""
    from covermove.report import _file_stems
    from covermove.scenario import load_scenario

    protocol = check(PROTOCOLS[protocol] if isinstance(protocol, str) else protocol)
    loaded = [load_scenario(name, n_robots=protocol.n_robots) for name in protocol.scenarios]
    keys = _file_stems([Path(name).stem if name.endswith(".toml") else name for name in protocol.scenarios])
    scenarios = {name: (key, s) for name, key, s in zip(protocol.scenarios, keys, loaded, strict=True)}
    jobs = build_jobs(protocol, scenarios)
    out = Path(out)
    _claim(out, protocol)
    place = executor(workers, ray)

    records = {job.id: record for job in jobs if (record := _stored(out, job)) is not None}
    todo = sorted((job for job in jobs if job.id not in records), key=lambda j: -j.estimate_seconds)
    if log is not None:
        log(
            f"reproducing Table I ({protocol.name}) into {out}: {len(todo)} of {len(jobs)} jobs to run, "
            f"{place.description}; rerun the same command to resume"
        )
    start = time.perf_counter()
    bar = _bar(progress, len(jobs), len(records), place.description)
    failed = 0
    try:
        for job, record in place.run(todo, str(out)):
            write_text_atomic(out / JOBS / f"{job.id}.json", json.dumps(record, indent=1) + "\n")
            records[job.id] = record
            failed += "failed" in record
            if "failed" in record:
                print(f"{job.id}: failed: {record['failed']}", file=sys.stderr)
            if bar is not None:
                bar.set_postfix_str(f"{job.id}: {_outcome(record)}", refresh=False)
                bar.update(1)
    finally:
        if bar is not None:
            bar.close()
    seconds = time.perf_counter() - start

    ordered = [records[job.id] for job in jobs]
    table = cells(ordered, keys)
    _write_tables(out, table, ordered, keys)
    from covermove.reproduction.page import draw_figures, write_report

    by_key = {key: s for key, s in scenarios.values()}
    figures = draw_figures(out, ordered, by_key)
    write_report(out, protocol, table, ordered, by_key, figures, place.description, seconds)
    return Reproduction(out, table, ordered, ran=len(todo), failed=failed)


def _claim(out: Path, protocol: Protocol) -> None:
    """Record the protocol in ``out``, or refuse a folder that holds another one."""
    path = out / "protocol.json"
    settings = json.loads(json.dumps(protocol.to_json()))  # tuples as lists, as stored
    if path.is_file():
        try:
            stored = json.loads(path.read_text())
        except (OSError, ValueError):
            raise CovermoveError(f"{path}: unreadable; use another --out") from None
        if stored != settings:
            raise CovermoveError(
                f"{out}: holds a reproduction with other settings ({stored.get('name', '?')}); use another --out"
            )
        return
    if out.exists() and any(out.iterdir()):
        raise CovermoveError(f"{out}: not empty and not a reproduction folder; use another --out")
    write_text_atomic(path, json.dumps(settings, indent=1) + "\n")


def _stored(out: Path, job: Job) -> dict[str, Any] | None:
    """A finished job's record; ``None`` where the job has to run (again). Failed jobs run again."""
    path = out / JOBS / f"{job.id}.json"
    try:
        record = json.loads(path.read_text())
    except (OSError, ValueError):
        return None
    return None if not isinstance(record, dict) or "failed" in record or record.get("id") != job.id else record


def _write_tables(out: Path, table: list[Cell], records: list[dict[str, Any]], keys: list[str]) -> None:
    markdown = "# Table I\n\n" + summary_table(table, keys)
    for key in keys:
        markdown += f"\n## {key}\n\n" + scenario_table(table, key)
    write_text_atomic(out / "table.md", markdown)
    write_text_atomic(out / "table.csv", to_csv(table))
    data = {"cells": [c.to_json() for c in table], "jobs": records}
    write_text_atomic(out / "table.json", json.dumps(data, indent=1) + "\n")


def _outcome(record: dict[str, Any]) -> str:
    if record.get("cost") is not None:
        return f"J = {record['cost']:.2f}"
    for key in ("refused", "failed"):
        if key in record:
            return key
    return "unfinished"


def _bar(progress: bool, total: int, done: int, where: str) -> Any:
    if not progress:
        return None
    try:
        from tqdm import tqdm
    except ImportError:
        return None
    return tqdm(total=total, initial=done, desc=f"reproduce ({where})", unit="job", file=sys.stderr)


__all__ = ["FULL", "QUICK", "Job", "Protocol", "Reproduction", "build_jobs", "reproduce", "run_job"]
