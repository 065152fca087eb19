"""Benchmark: the exact solver's numpy reference sweep and its compiled kernel side by side, the small cases from the
command line with each kernel, the largest team each preset solves within 10 minutes and 8 GiB, and the group
planner's cost for 2 … 16 robots.

Every case runs in a fresh subprocess, so that its peak resident memory is its own (Python, numpy, numba and the
compiled kernel included); a first child compiles the kernel into numba's cache, so no case pays for that.
Writes ``benchmarks/results/exact_solver.md``.

    python benchmarks/exact_solver.py              # side by side (n = 2, 3, 4), CLI times, group planner n = 2 … 16
    python benchmarks/exact_solver.py --long       # also n = 5, M2 n = 4 half-integer, and the largest teams
    python benchmarks/exact_solver.py --cases M2:4:3 --no-groups
    python benchmarks/exact_solver.py --cli-only   # only the command-line table, updated in the results file
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

from covermove.files import write_text_atomic

RESULTS = Path(__file__).parent / "results" / "exact_solver.md"
LIMIT_SECONDS = 600.0
LIMIT_GIB = 8.0

CHILD = r"""
import json, resource, sys, time
from covermove import load_scenario, replay, solve
from covermove.errors import ProblemTooLarge
from covermove.solvers import exact, groups
job, name, n, k, extra = sys.argv[1], sys.argv[2], int(sys.argv[3]), int(sys.argv[4]), sys.argv[5]
scenario = load_scenario(name, n_robots=n)
z = scenario.reference_positions
out = {}
try:
    if job == "exact":
        size = exact.problem_size(scenario, k, kernel=extra)
        out.update(states=size.states, transitions=size.transitions, estimate=size.seconds)
        t0 = time.perf_counter()
        plan = exact.plan(scenario, z, k, kernel=extra)
        seconds = time.perf_counter() - t0
        replayed = replay(scenario, z, plan.speeds, plan.guards)  # every method is scored by the cost model
        assert abs(replayed.cost - plan.objective) <= 1e-9 * max(1.0, abs(plan.objective))
        out.update(seconds=seconds, evaluated=plan.details["transitions"], cost=replayed.cost, steps=replayed.steps)
    elif job == "groups":
        size = groups.problem_size(scenario, int(extra), k)
        out.update(states=size.states, transitions=size.transitions, estimate=size.seconds)
        result = solve(scenario, "groups", groups=int(extra), speed_levels=k)
        out.update(seconds=result.solve_seconds, cost=result.cost, steps=result.steps, split=result.details["split"])
    else:
        result = solve(scenario, "baseline", speed_levels=k)
        out.update(seconds=result.solve_seconds, cost=result.cost, steps=result.steps)
except ProblemTooLarge as exc:
    out["refused"] = str(exc)
out["peak_rss_mib"] = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
print(json.dumps(out))
"""


def run_child(job: str, name: str, n: int, levels: int, extra: str, timeout: float) -> dict:
    start = time.perf_counter()
    try:
        proc = subprocess.run(
            [sys.executable, "-c", CHILD, job, name, str(n), str(levels), extra],
            capture_output=True,
            text=True,
            timeout=timeout,
        )
    except subprocess.TimeoutExpired:
        return {"timeout": timeout, **_size(job, name, n, levels, extra)}
    if proc.returncode != 0:
        lines = proc.stderr.strip().splitlines()
        return {"error": lines[-1] if lines else f"exit {proc.returncode}"}
    row = json.loads(proc.stdout.strip().splitlines()[-1])
    row["wall"] = time.perf_counter() - start
    return row


def _size(job: str, name: str, n: int, levels: int, extra: str) -> dict:
    """The case's size and estimate, computed here (for a case whose process did not finish)."""
    from covermove import load_scenario
    from covermove.solvers import exact, groups

    scenario = load_scenario(name, n_robots=n)
    if job == "exact":
        size = exact.problem_size(scenario, levels, kernel=extra)
    elif job == "groups":
        size = groups.problem_size(scenario, int(extra), levels)
    else:
        return {}
    return {"states": size.states, "transitions": size.transitions, "estimate": size.seconds}


def _seconds(row: dict) -> str:
    if row.get("skipped"):
        return f"not run (estimate {row['estimate']:.0f} s)"
    if "refused" in row:
        return "refused"
    if "timeout" in row:
        return f"> {row['timeout']:.0f}"
    if "error" in row:
        return "error"
    return f"{row['seconds']:.2f}"


def _rate(row: dict, key: str = "evaluated") -> str:
    return f"{row[key] / row['seconds']:.3g}" if "seconds" in row and row.get(key) else ""


def _estimate(row: dict) -> str:
    return f"{row['estimate']:.3g}" if "estimate" in row else ""


def _mib(row: dict) -> str:
    return f"{row['peak_rss_mib']:.0f}" if "peak_rss_mib" in row and "refused" not in row else ""


MAX_SECONDS: float | None = None
"""Cases whose estimate exceeds this are not run (``--max-seconds``): their row gives the estimate alone."""


def _estimated(name: str, n: int, k: int) -> dict | None:
    """The case's size and estimate, if it is over ``MAX_SECONDS`` (then it is not run)."""
    if MAX_SECONDS is None:
        return None
    from covermove import load_scenario
    from covermove.solvers.exact import problem_size

    size = problem_size(load_scenario(name, n_robots=n), k, kernel="numba")
    if size.seconds <= MAX_SECONDS:
        return None
    return {"states": size.states, "transitions": size.transitions, "estimate": size.seconds, "skipped": True}


def side_by_side(cases: list[tuple[str, int, int]], timeout: float, log, rows: dict) -> list[str]:
    lines = [
        "| scenario | robots | K | joint states | numpy: transitions | s | transitions/s | MiB | "
        "kernel: transitions | s | transitions/s | MiB | estimate s | speed-up | cost J | steps |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for name, n, k in cases:
        ref = run_child("exact", name, n, k, "numpy", timeout)
        new = _estimated(name, n, k) or run_child("exact", name, n, k, "numba", timeout)
        rows[(name, n, k)] = new
        log(f"{name} n={n} K={k} numpy {ref}\n    numba {new}")
        cost = new.get("cost", ref.get("cost"))
        if "cost" in new and "cost" in ref:
            assert abs(new["cost"] - ref["cost"]) <= 1e-9, (name, n, k, new["cost"], ref["cost"])
        ratio = ref["seconds"] / new["seconds"] if "seconds" in ref and "seconds" in new else None
        speedup = "" if ratio is None else f"{ratio:.1f}×" if ratio < 10 else f"{ratio:.0f}×"
        states = new.get("states", ref.get("states"))
        lines.append(
            f"| {name} | {n} | {k} | {states:,.0f} | {ref.get('evaluated', ref.get('transitions', 0)):.3g} | "
            f"{_seconds(ref)} | {_rate(ref)} | {_mib(ref)} | {new.get('evaluated', new.get('transitions', 0)):.3g} | "
            f"{_seconds(new)} | {_rate(new)} | {_mib(new)} | {_estimate(new)} | {speedup} | "
            f"{'' if cost is None else f'{cost:.2f}'} | {new.get('steps', ref.get('steps', ''))} |"
        )
    return lines


def kernel_only(cases: list[tuple[str, int, int]], timeout: float, log, rows: dict) -> list[str]:
    lines = [
        "| scenario | robots | K | joint states | transitions | s | transitions/s | peak MiB | estimate s | cost J |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for name, n, k in cases:
        row = _estimated(name, n, k) or run_child("exact", name, n, k, "numba", timeout)
        rows[(name, n, k)] = row
        log(f"{name} n={n} K={k} numba {row}")
        cost = f"{row['cost']:.2f}" if "cost" in row else ""
        lines.append(
            f"| {name} | {n} | {k} | {row.get('states', 0):,.0f} | "
            f"{row.get('evaluated', row.get('transitions', 0)):.3g} | {_seconds(row)} | {_rate(row)} | {_mib(row)} | "
            f"{_estimate(row)} | {cost} |"
        )
    return lines


def largest_teams(timeout: float, log, known: dict) -> list[str]:
    """Per preset and lattice: grow the team while the estimate allows 10 minutes (or ``--max-seconds``) and 8 GiB,
    and run it (rows already measured are reused)."""
    from covermove import load_scenario
    from covermove.solvers.exact import problem_size

    lines = [
        "| scenario | K | largest team solved | its wall s | peak MiB | the next team |",
        "|---|---|---|---|---|---|",
    ]
    for name in ("M1", "M2", "M3"):
        for k in (3, 6):
            solved, last = None, None
            for n in range(2, 12):
                size = problem_size(load_scenario(name, n_robots=n), k, kernel="numba")
                too_long = MAX_SECONDS if MAX_SECONDS is not None else 1.5 * LIMIT_SECONDS
                if size.seconds > too_long or size.memory_bytes > LIMIT_GIB * 2**30:
                    last = f"n = {n}: estimated {size.seconds / 60:,.0f} min, {size.memory_bytes / 2**30:.2g} GiB"
                    break
                row = known.get((name, n, k)) or run_child("exact", name, n, k, "numba", timeout)
                log(f"largest {name} n={n} K={k} {row}")
                if "seconds" not in row or row["seconds"] > LIMIT_SECONDS or row["peak_rss_mib"] > LIMIT_GIB * 1024:
                    last = f"n = {n}: {_seconds(row)} s measured"
                    break
                known[(name, n, k)] = row
                solved = (n, row)
            cell = f"{solved[0]} | {solved[1]['seconds']:.1f} | {solved[1]['peak_rss_mib']:.0f}" if solved else "– | | "
            lines.append(f"| {name} | {k} | {cell} | {last or ''} |")
    return lines


CLI_CASES = [(name, n) for name in ("M1", "M2", "M3") for n in (2, 3)]
CLI_HEADING = "### Small cases from the command line"


def cli_seconds(name: str, n: int, kernel: str) -> float:
    """Wall time of ``covermove solve NAME --robots n --method exact --kernel KERNEL`` in a fresh process."""
    command = [sys.executable, "-m", "covermove.cli", "solve", name, "--robots", str(n), "--method", "exact"]
    start = time.perf_counter()
    subprocess.run([*command, "--kernel", kernel], check=True, capture_output=True)
    return time.perf_counter() - start


def cli_table(runs: int, log) -> list[str]:
    """The small cases from the command line, numpy and the compiled kernel alternating (so that a change of the
    machine's load hits both alike): medians of ``runs`` each, and which kernel ``auto`` (the default) runs."""
    from covermove import load_scenario
    from covermove.solvers import exact

    lines = [
        "| scenario | robots | `auto` runs | numpy s | numba s | numba / numpy (median of pairs) |",
        "|---|---|---|---|---|---|",
    ]
    for name, n in CLI_CASES:
        auto = exact.estimate(load_scenario(name, n_robots=n)).kernel
        pairs = [(cli_seconds(name, n, "numpy"), cli_seconds(name, n, "numba")) for _ in range(runs)]
        numpy_s, numba_s = (statistics.median(column) for column in zip(*pairs, strict=True))
        ratio = statistics.median(b / a for a, b in pairs)
        log(f"cli {name} n={n}: auto {auto}, numpy {numpy_s:.2f} s, numba {numba_s:.2f} s")
        lines.append(f"| {name} | {n} | {auto} | {numpy_s:.2f} | {numba_s:.2f} | {ratio:.2f} |")
    return lines


def cli_section(runs: int, log) -> list[str]:
    load = os.getloadavg()[0]
    return [
        CLI_HEADING,
        "",
        f"`covermove solve SCENARIO --robots N --method exact --kernel numpy|numba`, each run a fresh process "
        f"(Python's start-up and the imports included), {runs} runs of each kernel alternating, medians; measured "
        f"{time.strftime('%Y-%m-%d')}, load average {load:.1f} at the start. `auto` is the default kernel; the "
        "numba column includes the compiled kernel's start-up (importing numba, loading its cached code, starting "
        "its threads).",
        "",
        *cli_table(runs, log),
        "",
    ]


def with_section(text: str, heading: str, section: list[str]) -> str:
    """``text`` (a results file) with the section under ``heading`` replaced by ``section``, or added after the
    first table."""
    lines = text.splitlines()
    if heading in lines:
        start = lines.index(heading)
        end = next((i for i in range(start + 1, len(lines)) if lines[i].startswith("#")), len(lines))
        lines = [*lines[:start], *section, *lines[end:]]
    else:
        first_table_end = next(i for i, line in enumerate(lines) if line.startswith("|")) + 1
        while first_table_end < len(lines) and lines[first_table_end].startswith("|"):
            first_table_end += 1
        lines = [*lines[:first_table_end], "", *section, *lines[first_table_end + 1 :]]
    return "\n".join(lines) + "\n"


def group_table(robots: list[int], k: int, timeout: float, optimum: dict, log) -> list[str]:
    lines = [
        f"| scenario | robots | groups (K = {k}) J | its split | s | estimate s | baseline J | exact J | "
        "groups above exact | baseline above groups |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for name in ("M1", "M2", "M3"):
        for n in robots:
            grouped = run_child("groups", name, n, 3, str(k), timeout)
            base = run_child("baseline", name, n, 3, "", timeout)
            log(f"groups {name} n={n} {grouped} baseline {base}")
            best = optimum.get((name, n, 3))
            g_cost, b_cost = grouped.get("cost"), base.get("cost")
            above = f"{100 * (g_cost - best) / best:+.2f} %" if g_cost is not None and best else "–"
            worse = f"{100 * (b_cost - g_cost) / g_cost:+.1f} %" if g_cost is not None and b_cost is not None else "–"
            split = "+".join(map(str, grouped.get("split", []))) or _seconds(grouped)
            lines.append(
                f"| {name} | {n} | {'' if g_cost is None else f'{g_cost:.2f}'} | {split} | {_seconds(grouped)} | "
                f"{_estimate(grouped)} | "
                f"{'' if b_cost is None else f'{b_cost:.2f}'} | {'' if best is None else f'{best:.2f}'} | {above} | "
                f"{worse} |"
            )
    return lines


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--timeout", type=float, default=900.0, help="seconds allowed per case")
    parser.add_argument("--cases", help="comma-separated SCENARIO:ROBOTS:K for the side-by-side table only")
    parser.add_argument("--long", action="store_true", help="also n = 5, M2 n = 4 half-integer and the largest teams")
    parser.add_argument("--no-groups", action="store_true", help="skip the group planner's table")
    parser.add_argument("--long-cases", default="M1:5:3,M3:5:3,M2:5:3,M2:4:6", help="the cases of --long")
    parser.add_argument("--no-largest", action="store_true", help="with --long, skip the largest-team search")
    parser.add_argument("--max-seconds", type=float, help="run no kernel case whose estimate is above this")
    parser.add_argument("--groups-max", type=int, default=16, help="largest team of the group planner's table")
    parser.add_argument("--groups-sizes", help="the group planner's team sizes, comma-separated (default 2 … max)")
    parser.add_argument("--cli-runs", type=int, default=5, help="runs of each kernel per command-line case")
    parser.add_argument("--cli-only", action="store_true", help="only the command-line table, into the results file")
    args = parser.parse_args()
    global MAX_SECONDS
    MAX_SECONDS = args.max_seconds
    started = time.perf_counter()
    load_before = os.getloadavg()
    log_lines: list[str] = []

    def log(text: str) -> None:
        print(text, flush=True)
        log_lines.append(text)

    run_child("exact", "M1", 2, 3, "numba", args.timeout)  # compiles the kernel into numba's cache
    if args.cli_only:
        write_text_atomic(RESULTS, with_section(RESULTS.read_text(), CLI_HEADING, cli_section(args.cli_runs, log)))
        return
    if args.cases:
        cases = [(c.split(":")[0], int(c.split(":")[1]), int(c.split(":")[2])) for c in args.cases.split(",")]
    else:
        cases = [(name, n, k) for k in (3, 6) for name in ("M1", "M2", "M3") for n in (2, 3, 4)]
    rows: dict[tuple[str, int, int], dict] = {}
    table = side_by_side(cases, args.timeout, log, rows)
    long_table: list[str] = []
    largest: list[str] = []
    if args.long:
        long_cases = [(c.split(":")[0], int(c.split(":")[1]), int(c.split(":")[2])) for c in args.long_cases.split(",")]
        long_table = kernel_only(long_cases, args.timeout, log, rows)
        largest = [] if args.no_largest else largest_teams(args.timeout, log, rows)
    optimum = {key: row["cost"] for key, row in rows.items() if "cost" in row}
    group_sizes = (
        [int(v) for v in args.groups_sizes.split(",")] if args.groups_sizes else list(range(2, args.groups_max + 1))
    )
    groups_table = [] if args.no_groups else group_table(group_sizes, 3, args.timeout, optimum, log)
    minutes = (time.perf_counter() - started) / 60
    load_after = os.getloadavg()
    import numba

    command = " ".join(["python benchmarks/exact_solver.py", *sys.argv[1:]])
    lines = [
        "## Exact solver: the numpy reference and the compiled kernel",
        "",
        f"Measured {time.strftime('%Y-%m-%d')} on {os.cpu_count()} cores "
        f"({platform.processor() or platform.machine()}), Python {platform.python_version()}, numpy {np.__version__}, "
        f"numba {numba.__version__}; `{command}`, "
        f"{minutes:.0f} minutes; load average {load_before[0]:.1f} before, {load_after[0]:.1f} after (the machine "
        "is shared: wall times under load are longer than on an idle machine). Each case runs in its own process; "
        "*MiB* is that process's peak resident set (Python, numpy, numba and the compiled kernel included). "
        "K = speed intervals: speeds {0, vmax/K, …, vmax}; K = 3 is integer speeds, K = 6 half-integer. "
        "*Transitions* are what each sweep evaluates: joint speed tuples for numpy, speed multisets with dominated "
        "speeds skipped for the kernel (docs/model.md §3.2). *s* is the wall time of the whole plan (sweep, "
        "roll-out); the replayed cost equals the solver's value in every case, and both kernels give the same "
        "optimum. *Estimate s* is `problem_size(scenario, K).seconds`.",
        "",
        *table,
        "",
        *cli_section(args.cli_runs, log),
    ]
    if long_table:
        lines += ["### Larger teams (compiled kernel)", "", *long_table, ""]
        if largest:
            lines += ["### The largest team within 10 minutes and 8 GiB", "", *largest, ""]
    if groups_table:
        lines += [
            "### The group planner (`--method groups`, K = 3) beside the baseline and the optimum",
            "",
            "The group planner's cost is an upper bound on the optimum (docs/model.md §3.5), equal to it where an "
            "optimal plan moves in at most 3 groups; the baseline is a one-group plan with greedy guards.",
            "",
            *groups_table,
            "",
        ]
    write_text_atomic(RESULTS, "\n".join(lines))
    print("\n".join(lines))


if __name__ == "__main__":
    main()
