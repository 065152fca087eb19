"""``covermove reproduce``: the paper's Table I and figures, end to end, with the certified optimum as the ruler.

One output folder holds everything::

    OUT/protocol.json      the settings (a rerun resumes only the same protocol)
    OUT/jobs/<job>.json    one record per finished job: what makes a rerun skip it
    OUT/solutions/, OUT/figures/, OUT/runs/
    OUT/table.md, table.csv, table.json, report.md
    OUT/.covermove.lock    held while a reproduction writes (covermove.locks): one writer at a time

The jobs (solver runs, training seeds) are independent; they run in local worker processes, or on a Ray cluster.
"""

from __future__ import annotations

import json
import signal
import sys
import threading
import time
from collections.abc import Callable, Iterator
from contextlib import closing, contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from covermove.errors import CovermoveError
from covermove.files import read_json, write_text_atomic
from covermove.locks import LOCK_NAME, FolderLock
from covermove.reproduction.executors import executor
from covermove.reproduction.jobs import discard_run, run_job
from covermove.reproduction.protocol import (
    FULL,
    PROTOCOL_FILE,
    PROTOCOLS,
    QUICK,
    Job,
    Protocol,
    build_jobs,
    check,
    protocol_from_json,
)
from covermove.reproduction.records import missing_output, read_record, record_path
from covermove.reproduction.table import Cell, cells, scenario_table, summary_table, to_csv
from covermove.ruler import Reference, reference


@dataclass(frozen=True)
class Reproduction:
    """What :func:`reproduce` wrote."""

    out: Path
    table: list[Cell]
    records: list[dict[str, Any]]
    ran: int  # jobs run by this call (the others were already done)
    failed: int


class Stopped(KeyboardInterrupt):
    """A reproduction stopped by SIGTERM or SIGHUP, as by Ctrl-C: its workers stopped, its folder resumable."""

    def __init__(self, signum: int) -> None:
        super().__init__(f"stopped by {signal.Signals(signum).name}")
        self.signum = signum


def reproduce(
    out: str | Path,
    protocol: Protocol | str = QUICK,
    workers: int | None = None,
    ray: str | None = None,
    progress: bool = True,
    log: Callable[[str], None] | None = None,
) -> Reproduction:
    """Run every job of ``protocol`` not yet done in ``out``, then write the table, figures and report.

    ``out`` is claimed for the call (:class:`covermove.locks.FolderLock`): a second reproduction into it is
    refused. Interrupted (Ctrl-C, SIGTERM, SIGHUP), the call stops its workers and raises ``KeyboardInterrupt``
    (:class:`Stopped` for a signal); the jobs that finished are kept, and a rerun resumes the others. ``log``
    receives one line once everything is validated, before the work starts, and one per job that runs again
    because its files are gone."""
    from covermove.compare import file_stems
    from covermove.route.scenario import load_scenario

    protocol = check(_protocol(protocol))
    if isinstance(out, str) and not out.strip():
        raise CovermoveError("out: an empty folder name")
    loaded = [load_scenario(name, n_robots=protocol.n_robots) for name in protocol.scenarios]
    keys = file_stems([Path(name).stem if name.endswith(".toml") else name for name in protocol.scenarios])
    scenarios = {name: (key, s) for name, key, s in zip(protocol.scenarios, keys, loaded, strict=True)}
    jobs = build_jobs(protocol, scenarios)
    out = Path(out)
    settings = json.loads(json.dumps(protocol.to_json()))  # tuples as lists, as stored
    _check_folder(out, settings)  # before anything is written into it
    place = executor(workers, ray)
    say = log or (lambda line: None)
    with FolderLock(out, "reproduction folder"), _stop_on_signals():
        _check_folder(out, settings)  # again, now that no other process can write
        write_text_atomic(out / PROTOCOL_FILE, json.dumps(settings, indent=1) + "\n")
        records = _done(out, jobs, say)
        todo = sorted((job for job in jobs if job.id not in records), key=lambda j: -j.estimate_seconds)
        say(
            f"reproducing Table I ({protocol.name}) into {out}: {len(todo)} of {len(jobs)} jobs to run, "
            f"{place.description}; rerun the same command to resume"
        )
        start = time.perf_counter()
        bar = _bar(progress, len(jobs), len(records), place.description)
        failed = 0
        try:
            with closing(place.run(todo, str(out))) as results:
                for job, record in results:
                    write_text_atomic(record_path(out, job), json.dumps(record, indent=1) + "\n")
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
        table = cells(ordered, keys, {key: _reference(s, say) for key, s in scenarios.values()})
        _write_tables(out, table, ordered, keys)
        from covermove.reproduction.page import draw_figures, write_report

        by_key = {key: s for key, s in scenarios.values()}
        figures = draw_figures(out, ordered, by_key)
        write_report(out, protocol, table, ordered, by_key, figures, place.description, seconds)
    return Reproduction(out, table, ordered, ran=len(todo), failed=failed)


def _reference(scenario: Any, say: Callable[[str], None]) -> Reference | None:
    """What the table's gaps on ``scenario`` are measured against (the ``exact`` job's solve, cached)."""
    try:
        return reference(scenario, log=say)
    except CovermoveError as exc:
        say(f"{scenario.name}: no reference for the gaps ({exc})")
        return None


def _protocol(protocol: Protocol | str) -> Protocol:
    if isinstance(protocol, str):
        if protocol not in PROTOCOLS:
            raise CovermoveError(f"unknown protocol {protocol!r}: the protocols are {', '.join(PROTOCOLS)}")
        return PROTOCOLS[protocol]
    return protocol


def _check_folder(out: Path, settings: dict[str, Any]) -> None:
    """Refuse a folder that holds another reproduction, a malformed ``protocol.json``, or other files."""
    path = out / PROTOCOL_FILE
    if out.exists() and not out.is_dir():
        raise CovermoveError(f"{out}: not a folder; use another --out")
    if path.exists() or path.is_symlink():
        try:
            stored = read_json(path)
        except CovermoveError as exc:
            raise CovermoveError(f"{exc}; use another --out") from None
        protocol_from_json(stored, str(path))  # a malformed file: its key and rule
        differ = next((key for key in settings if stored.get(key) != settings[key]), None)
        if differ is not None:
            raise CovermoveError(
                f"{out}: holds a reproduction with other settings ({stored.get('name', '?')}; {differ}: "
                f"{_shown(stored.get(differ))} there, {_shown(settings[differ])} asked); use another --out"
            )
        return
    if out.is_dir() and any(item.name != LOCK_NAME for item in out.iterdir()):
        raise CovermoveError(f"{out}: not empty and not a reproduction folder; use another --out")


def _done(out: Path, jobs: list[Job], say: Callable[[str], None]) -> dict[str, dict[str, Any]]:
    """The records of the jobs that are done: failed jobs, and jobs whose files are gone, run again."""
    records = {}
    for job in jobs:
        record = read_record(out, job)
        if record is None or "failed" in record:
            continue
        why = missing_output(out, job, record)
        if why is not None:
            say(f"{job.id}: runs again: {why}")
            record_path(out, job).unlink()
            if job.train is not None or job.shipped is not None:
                discard_run(out, job)
            continue
        records[job.id] = record
    return records


@contextmanager
def _stop_on_signals() -> Iterator[None]:
    """SIGTERM and SIGHUP raise :class:`Stopped` in the main thread (as Ctrl-C raises ``KeyboardInterrupt``), so
    that the workers are stopped and the folder is left resumable; elsewhere nothing changes."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return

    def stop(signum: int, frame: Any) -> None:
        raise Stopped(signum)

    previous = {sig: signal.signal(sig, stop) for sig in (signal.SIGTERM, signal.SIGHUP)}
    try:
        yield
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)


def _shown(value: Any) -> str:
    text = json.dumps(value)
    return text if len(text) <= 40 else text[:39] + "…"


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


__all__ = [
    "FULL",
    "PROTOCOLS",
    "QUICK",
    "Job",
    "Protocol",
    "Reproduction",
    "Stopped",
    "build_jobs",
    "reproduce",
    "run_job",
]
