"""Benchmark: the exact dynamic programme against SCIP on the MINLP (``--method minlp``).

M1, M2, M3 with 3 robots at their reference placements. For each, the exact optimum over integer speeds (its
cost and wall time) and SCIP within a time limit (its replayed cost, dual bound, status and wall time), for each
warm start asked for. Writes ``benchmarks/results/optimisers.md``.

    python benchmarks/optimisers.py [--time-limit SECONDS] [--warm-starts none,baseline] [--scenarios M1,M2]
"""

from __future__ import annotations

import argparse
import os
import platform
import time
from pathlib import Path

import numpy as np
import pyscipopt

from covermove import load_scenario
from covermove.solvers import solve

RESULTS = Path(__file__).parent / "results" / "optimisers.md"


def run_exact(name: str) -> dict:
    scenario = load_scenario(name)
    start = time.perf_counter()
    result = solve(scenario, "exact")
    return {"wall": time.perf_counter() - start, "cost": result.cost, "steps": result.steps}


def run_minlp(name: str, time_limit: float, warm_start: str, horizon: int | None) -> dict:
    scenario = load_scenario(name)
    options = {"time_limit": time_limit, "warm_start": warm_start}
    if horizon is not None:
        options["horizon"] = horizon
    start = time.perf_counter()
    result = solve(scenario, "minlp", **options)
    details = result.details
    return {
        "wall": time.perf_counter() - start,
        "cost": result.cost,
        "steps": result.steps,
        "bound": result.lower_bound,
        "dual": details.get("scip_dual_bound"),
        "status": details["status"],
        "nodes": details["nodes"],
        "horizon": details["horizon"],
        "binaries": details["binaries"],
        "variables": details["variables"],
        "plan_from": details["plan_from"],
        "warm_cost": details.get("warm_start_cost"),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--time-limit", type=float, default=120.0, help="SCIP's wall-clock limit per case (s)")
    parser.add_argument("--warm-starts", default="none", help="comma-separated: none, baseline, exact")
    parser.add_argument("--scenarios", default="M1,M2,M3", help="comma-separated presets")
    parser.add_argument("--horizon", type=int, help="steps of the MINLP (default: the method's default)")
    args = parser.parse_args()
    warm_starts = args.warm_starts.split(",")
    lines = [
        "## Optimisers: the exact dynamic programme and SCIP on the MINLP",
        "",
        f"Measured {time.strftime('%Y-%m-%d')} on {os.cpu_count()} cores "
        f"({platform.processor() or platform.machine()}), Python {platform.python_version()}, "
        f"numpy {np.__version__}, PySCIPOpt {pyscipopt.__version__} (SCIP {pyscipopt.Model().version()}), "
        f"one thread; `python benchmarks/optimisers.py --time-limit {args.time_limit:g} "
        f"--warm-starts {args.warm_starts}`. 3 robots, reference placements. *exact* is the certified optimum over "
        "integer speeds (docs/model.md §3); *SCIP* plans over continuous speeds in [0, vmax] within the horizon "
        "T and is stopped at the time limit. Its cost is the replayed team cost J; its bound is SCIP's dual bound, "
        "a lower bound on every crossing of at most T steps. *reached* says whether SCIP's cost is at most the "
        "exact optimum (+1e-6). *wall ratio* is SCIP's wall time over the exact solver's.",
        "",
        "| scenario | exact J | exact s | steps | warm start | T | binaries | SCIP J | SCIP bound | bound gap | "
        "status | nodes | SCIP s | wall ratio | reached | plan from |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for name in args.scenarios.split(","):
        exact = run_exact(name)
        print(name, "exact", exact, flush=True)
        for warm_start in warm_starts:
            row = run_minlp(name, args.time_limit, warm_start, args.horizon)
            print(name, warm_start, row, flush=True)
            bound = row["bound"]
            gap = "" if bound is None else f"{(row['cost'] - bound) / row['cost']:.1%}"
            reached = "yes" if row["cost"] <= exact["cost"] + 1e-6 else "no"
            lines.append(
                f"| {name} | {exact['cost']:.2f} | {exact['wall']:.2f} | {exact['steps']} | {warm_start} | "
                f"{row['horizon']} | {row['binaries']:,} | {row['cost']:.2f} ({row['steps']} steps) | "
                f"{'' if bound is None else f'{bound:.2f}'} | {gap} | {row['status']} | {row['nodes']:,} | "
                f"{row['wall']:.1f} | {row['wall'] / exact['wall']:,.0f} | {reached} | {row['plan_from']} |"
            )
    from covermove.files import write_text_atomic

    write_text_atomic(RESULTS, "\n".join(lines) + "\n")
    print("\n".join(lines))


if __name__ == "__main__":
    main()
