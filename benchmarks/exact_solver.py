"""Benchmark: time and peak memory of the exact dynamic-programming solver.

M1, M2, M3 with 2, 3 and 4 robots, integer speeds (K = vmax) and half-integer speeds (K = 2·vmax), each case in
a fresh subprocess so that its peak resident memory is its own. Writes ``benchmarks/results/exact_solver.md``.

    python benchmarks/exact_solver.py [--timeout SECONDS] [--cases M2:3:3,M2:4:3]
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

from covermove.io import write_text_atomic

RESULTS = Path(__file__).parent / "results" / "exact_solver.md"

CHILD = r"""
import json, resource, sys, time
from covermove import load_scenario, solve
from covermove.errors import ProblemTooLarge
from covermove.solvers.exact import problem_size
name, n, k = sys.argv[1], int(sys.argv[2]), int(sys.argv[3])
scenario = load_scenario(name, n_robots=n)
size = problem_size(scenario, k)
out = {"states": size.states, "transitions": size.transitions, "estimate_gib": size.memory_bytes / 2**30}
try:
    t0 = time.perf_counter()
    result = solve(scenario, "exact", speed_levels=k)
    out.update(seconds=time.perf_counter() - t0, solve_seconds=result.solve_seconds, cost=result.cost,
               steps=result.steps)
except ProblemTooLarge as exc:
    out["refused"] = str(exc)
out["peak_rss_mib"] = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
print(json.dumps(out))
"""


def run_case(name: str, n: int, levels: int, timeout: float) -> dict:
    start = time.perf_counter()
    try:
        proc = subprocess.run(
            [sys.executable, "-c", CHILD, name, str(n), str(levels)],
            capture_output=True,
            text=True,
            timeout=timeout,
        )
    except subprocess.TimeoutExpired:
        return {"timeout": timeout}
    if proc.returncode != 0:
        return {"error": proc.stderr.strip().splitlines()[-1] if proc.stderr else f"exit {proc.returncode}"}
    row = json.loads(proc.stdout.strip().splitlines()[-1])
    row["wall"] = time.perf_counter() - start
    return row


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--timeout", type=float, default=600.0, help="seconds allowed per case")
    parser.add_argument("--cases", help="comma-separated SCENARIO:ROBOTS:K (default: the full grid)")
    args = parser.parse_args()
    if args.cases:
        cases = [(c.split(":")[0], int(c.split(":")[1]), int(c.split(":")[2])) for c in args.cases.split(",")]
    else:
        cases = [(name, n, k) for name in ("M1", "M2", "M3") for k in (3, 6) for n in (2, 3, 4)]
    lines = [
        "## Exact solver: time and peak memory",
        "",
        f"Measured {time.strftime('%Y-%m-%d')} on {os.cpu_count()} cores "
        f"({platform.processor() or platform.machine()}), "
        f"Python {platform.python_version()}, numpy {np.__version__}; `python benchmarks/exact_solver.py`. "
        "Each case runs in its own process; *peak memory* is that process's maximum resident set (Python and "
        "numpy included). K = speed intervals: speeds {0, vmax/K, …, vmax}; K = 3 is integer speeds, K = 6 "
        "half-integer.",
        "",
        "| scenario | robots | K | joint states | transitions | solve s | peak memory MiB | cost J | steps |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for name, n, k in cases:
        row = run_case(name, n, k, args.timeout)
        print(name, n, k, row, flush=True)
        states = f"{row['states']:,.0f}" if "states" in row else ""
        transitions = f"{row['transitions']:.3g}" if "transitions" in row else ""
        if "refused" in row:
            cells = ["refused at once (over the 2e9-transition limit)", f"{row['peak_rss_mib']:.0f}", "", ""]
        elif "timeout" in row or "error" in row:
            cells = [f"timeout {row['timeout']:.0f} s" if "timeout" in row else row["error"], "", "", ""]
        else:
            cells = [
                f"{row['solve_seconds']:.2f}",
                f"{row['peak_rss_mib']:.0f}",
                f"{row['cost']:.2f}",
                str(row["steps"]),
            ]
        lines.append(f"| {name} | {n} | {k} | {states} | {transitions} | " + " | ".join(cells) + " |")
    write_text_atomic(RESULTS, "\n".join(lines) + "\n")
    print("\n".join(lines))


if __name__ == "__main__":
    main()
