"""Benchmark: the certified optimum on graphs with risky edges (covermove.graph.exact, A* over the joint state
graph compiled with numba) and the published baselines (covermove.graph.baselines) on generated graphs of the five
families. Writes ``benchmarks/results/graph_exact.md``:

* the one-time compile (a fresh numba cache) and the first call that loads the cache, each in a fresh process;
* for each family, node count and team size: the median and worst solve time after warm-up over ``--graphs``
  seeded graphs, the joint states expanded, and each baseline's gap (the mean over the graphs of its cost ÷ the
  optimum, minus 1);
* the speed targets, and the joint-step search on one thread against every core;
* with ``--ladder``: for each family and team size, the largest graph of a ladder solved within ``--limit`` seconds
  and the memory budget, each rung in a process of its own (its peak RSS by ``resource.getrusage``). Without
  ``--ladder`` the file's previous ladder section is kept.

Run it alone (a second job on 2 cores halves it); the file says how loaded the machine was.

    python benchmarks/graph_exact.py [--graphs 5] [--ladder] [--limit 600]
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import platform
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from covermove.files import write_text_atomic

HERE = Path(__file__).resolve().parent
OUT = HERE / "results" / "graph_exact.md"
CASES = [(10, 2), (20, 2), (30, 2), (10, 3), (20, 3), (30, 3), (10, 4), (20, 4), (30, 4)]
GRAPHS = 5
COSTLY = [(30, 2), (30, 3), (20, 4)]
TARGETS = [((30, 2), 0.5), ((30, 3), 10.0), ((20, 4), 60.0)]
RUNGS = {2: (100, 300, 1000, 3000, 6000, 6500, 10000), 3: (50, 100, 200, 300, 450, 500, 1000, 3000, 10000),
         4: (30, 60, 90, 120, 140, 150, 200, 300, 1000, 3000), 6: (15, 25, 35, 45, 50, 60, 75, 100, 300),
         8: (10, 15, 20, 25, 30, 45, 60, 75, 100, 150, 200), 12: (10, 15, 20, 25, 30, 35),
         16: (10, 12, 14)}  # fmt: skip
"""Each team's node counts, up to where the state numbers pass 62 bits (16 robots beyond 14 nodes, 12 beyond 35,
8 beyond 214) or the generator's 10,000 nodes."""
DENSE = {"nearest-neighbour": (100, 300, 1000, 2000, 3000), "random-connection": (100, 300, 1000, 2000, 3000)}
"""The two robots' rungs of the dense families (a third to a half of all node pairs joined): beyond 3000 nodes
generating the graph alone would take gigabytes."""
LADDER = "The largest graph and team solved"
CORRIDOR = {"nodes": 3, "starts": [0, 0], "goals": [2, 2],
            "edges": [{"between": [0, 1], "cost": 10, "support": [0, 2]}, {"between": [1, 2], "cost": 10}]}  # fmt: skip


def first_call() -> None:
    """(A child.) Print the seconds of importing the solver and its first solve, then of a second."""
    started = time.perf_counter()
    from covermove.graph import exact
    from covermove.graph.problem import from_dict

    problem = from_dict(CORRIDOR)
    exact.solve(problem)
    first = time.perf_counter() - started
    again = time.perf_counter()
    exact.solve(problem)
    print(json.dumps({"first": first, "again": time.perf_counter() - again}))


def rung(family: str, nodes: int, robots: int) -> None:
    """(A child.) Generate graph 0 of seed 0 and solve it; print what it took."""
    from covermove.errors import ProblemTooLarge
    from covermove.graph import exact
    from covermove.graph.generate import generate_graph

    exact.solve(generate_graph("grid", 10, 0, 0, 2))  # load the compiled kernels
    problem = generate_graph(family, nodes, 0, 0, robots)
    before = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 2**20  # GiB (Linux: KiB)
    bounded = exact.bounded_states(problem)
    out = {"nodes": problem.n_nodes, "edges": len(problem.edges), "states": exact.joint_states(problem),
           "bounded": bounded, "rss_before": before}  # fmt: skip
    try:
        plan = exact.solve(problem)
        out.update(ok=True, seconds=plan.solve_seconds, expanded=plan.expanded, cost=plan.cost)
    except ProblemTooLarge as exc:
        out.update(
            ok=False,
            why=f"refused: {bounded:,} states within the bound, about "
            f"{exact.memory_estimate(problem, bounded) / 2**30:.1f} GiB at worst",
        )
        print(exc, file=sys.stderr)
    out["rss"] = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 2**20
    print(json.dumps(out))


def child(args: list[str], limit: float, env: dict | None = None) -> dict | None:
    """Run this script as a child; its last line of output, or None where it ran past ``limit``."""
    try:
        done = subprocess.run([sys.executable, __file__, *args], capture_output=True, text=True, timeout=limit,
                              env=env, check=True)  # fmt: skip
    except subprocess.TimeoutExpired:
        return None
    except subprocess.CalledProcessError as exc:
        last = (exc.stderr.strip().splitlines() or ["no message"])[-1]
        return {"ok": False, "why": f"failed: {last}", "nodes": args[-2] if len(args) > 2 else "?", "states": 0}
    return json.loads(done.stdout.strip().splitlines()[-1])


def compile_lines() -> list[str]:
    with tempfile.TemporaryDirectory() as cache:
        fresh = child(["--first-call"], 900, {**os.environ, "NUMBA_CACHE_DIR": cache})
    child(["--first-call"], 900)  # fill the package's own cache, then time loading it
    cached = child(["--first-call"], 900)
    assert fresh is not None and cached is not None
    return ["## Compile time", "",
            f"A fresh process's first solve (importing the solver included): **{fresh['first']:.1f} s** with an "
            f"empty numba cache (compiling every kernel, once per machine and source), **{cached['first']:.2f} s** "
            f"with the cache (`cache=True`, `__pycache__`); the next solve of the same tiny graph "
            f"{1e3 * cached['again']:.1f} ms. Every time below is after that warm-up.", ""]  # fmt: skip


CORES = [("grid", 1000, 2, 1.0), ("grid", 150, 3, 1.0), ("grid", 100, 4, 1.0), ("voronoi", 3000, 4, 1.0),
         ("grid", 1000, 2, 0.0)]  # fmt: skip
"""The solves timed on one thread and on every core: joint steps (``c′ = 1``) on the costlier rungs, and single moves
(``c′ = 0``) on one."""


def cores_lines(pairs: int = 3) -> list[str]:
    """Each of :data:`CORES` solved on one thread and on every core in turn, ``pairs`` times: the median seconds,
    their ratio, and whether the plans are the same."""
    import numba

    from covermove.graph import exact
    from covermove.graph.generate import generate_graph

    cores = numba.config.NUMBA_NUM_THREADS
    lines = ["## Cores", "",
             f"The search expands up to {exact.BATCH} states of one key side by side, on numba's threads (here "
             f"{cores}); storing their successors, the heap and the popping run on one. Graph 0 of seed 0, all "
             f"robots from node 0 to the last; each solve on one thread and then on {cores}, {pairs} times in turn; "
             "medians.", "",
             f"| family | nodes | robots | c′ | expanded | 1 thread s | {cores} threads s | speed-up | same plan |",
             "|---|---|---|---|---|---|---|---|---|"]  # fmt: skip
    for family, nodes, n, supporter_cost in CORES:
        problem = generate_graph(family, nodes, 0, 0, n)
        problem = dataclasses.replace(problem, starts=(0,) * n, goals=(nodes - 1,) * n, supporter_cost=supporter_cost)
        times: dict[int, list[float]] = {1: [], cores: []}
        plans = {}
        try:
            for _ in range(pairs):
                for threads in (1, cores):
                    numba.set_num_threads(threads)
                    plans[threads] = exact.solve(problem)
                    times[threads].append(plans[threads].solve_seconds)
        finally:
            numba.set_num_threads(cores)
        one, every = float(np.median(times[1])), float(np.median(times[cores]))
        same = np.array_equal(plans[1].path, plans[cores].path) and plans[1].expanded == plans[cores].expanded
        lines.append(f"| {family} | {nodes} | {n} | {supporter_cost:g} | {plans[1].expanded:,} | {one:.2f} | "
                     f"{every:.2f} | {one / every:.2f}× | {'yes' if same else 'no'} |")  # fmt: skip
        print(lines[-1], flush=True)
    return lines + [""]


def table_lines(graphs: int, cases: list[tuple[int, int]], supporter_cost: float = 0.0) -> tuple[list[str], dict]:
    """One row per family and case: solve times, joint states expanded, the baselines' gaps; the worst time per
    case."""
    from covermove.graph import baselines, exact
    from covermove.graph.generate import FAMILIES, generate_graph

    exact.solve(generate_graph("grid", 10, 0, 0, 2))  # warm-up: the cached kernels loaded
    lines = ["| family | nodes | robots | median s | worst s | joint states expanded (median) | "
             + " | ".join(f"{name} gap" for name in baselines.METHODS) + " |",
             "|---|---|---|---|---|---|" + "---|" * len(baselines.METHODS)]  # fmt: skip
    worst: dict[tuple[int, int], float] = {}
    for family in FAMILIES:
        for nodes, n in cases:
            times, expanded, gaps = [], [], {name: [] for name in baselines.METHODS}
            for k in range(graphs):
                problem = dataclasses.replace(generate_graph(family, nodes, 0, k, n), supporter_cost=supporter_cost)
                plan = exact.solve(problem)
                times.append(plan.solve_seconds)
                expanded.append(plan.expanded)
                for name, method in baselines.METHODS.items():
                    if name == "critical" and n != 2:
                        continue
                    gaps[name].append(method(problem).cost / plan.cost - 1)
            worst[(nodes, n)] = max(worst.get((nodes, n), 0.0), max(times))
            cells = [f"{np.mean(g):.3f}" if g else "—" for g in gaps.values()]
            lines.append(f"| {family} | {nodes} | {n} | {np.median(times):.4f} | {max(times):.4f} | "
                         f"{int(np.median(expanded)):,} | " + " | ".join(cells) + " |")  # fmt: skip
            print(lines[-1], flush=True)
    return lines + [""], worst


def target_lines(worst: dict) -> list[str]:
    lines = ["## Targets", "", "| robots | nodes | target s | worst s over the five families | met |",
             "|---|---|---|---|---|"]  # fmt: skip
    for (nodes, n), target in TARGETS:
        got = worst[(nodes, n)]
        lines.append(f"| {n} | {nodes} | {target:g} | {got:.4f} | {'yes' if got <= target else 'no'} |")
    lines += ["", "The first target was set against the public code's pure-Python joint state graph (`normalJSG.py`), "
              "quoted at 32–40 s for 2 robots on 30 nodes.", ""]  # fmt: skip
    return lines


def ladder_lines(limit: float) -> list[str]:
    from covermove.graph import exact
    from covermove.graph.generate import FAMILIES

    lines = [f"## {LADDER}", "",
             f"Graph 0 of seed 0 of each family, all robots from node 0 to the last; for each team size the node "
             f"counts {', '.join(f'{n}: {list(r)}' for n, r in RUNGS.items())} in turn (2 robots on the dense "
             f"nearest-neighbour and random-connection graphs: {list(DENSE['random-connection'])}; larger teams "
             f"on them: up to {DENSE['random-connection'][-1]} nodes), each in a fresh "
             "process, "
             f"until one is not solved within {limit:g} s or is refused at once (its states within the bound of "
             "docs/model.md §11.3 and the cost model's tables could take more than "
             f"{exact.MEMORY_BUDGET // 2**30} GiB at worst; an 8 GiB machine). Peak RSS: the process's, generating "
             "the graph included.", "",
             "| family | robots | largest solved (nodes) | edges | joint states | within the bound | s | expanded | "
             "peak RSS GiB | next rung | why not |",
             "|---|---|---|---|---|---|---|---|---|---|---|"]  # fmt: skip
    for family in FAMILIES:
        for n, rungs in RUNGS.items():
            if family in DENSE:
                rungs = DENSE[family] if n == 2 else tuple(r for r in rungs if r <= DENSE[family][-1])
            best, stop, why = None, "—", "the ladder's top"
            for nodes in rungs:
                got = child(["--rung", family, str(nodes), str(n)], limit + 120)
                if got is None or (got["ok"] and got["seconds"] > limit):
                    stop, why = str(nodes), f"over {limit:g} s"
                    break
                if not got["ok"]:
                    states = f" ({got['states']:,} states)" if got["states"] else ""
                    stop, why = f"{got['nodes']}{states}", got["why"]
                    break
                best = got
                print(family, n, nodes, json.dumps(got), flush=True)
            if best is None:
                lines.append(f"| {family} | {n} | — | | | | | | | {stop} | {why} |")
                continue
            lines.append(f"| {family} | {n} | {best['nodes']} | {best['edges']:,} | {best['states']:,} | "
                         f"{best['bounded']:,} | {best['seconds']:.2f} | {best['expanded']:,} | {best['rss']:.2f} | "
                         f"{stop} | {why} |")  # fmt: skip
            print(lines[-1], flush=True)
    return lines + [""]


def previous_ladder() -> list[str]:
    """The ladder section of the results file as it stands (kept by a run without ``--ladder``)."""
    if not OUT.is_file():
        return []
    text = OUT.read_text(encoding="utf-8")
    start = text.find(f"## {LADDER}")
    if start < 0:
        return []
    end = text.find("\n## ", start + 3)
    return text[start : end if end >= 0 else len(text)].rstrip("\n").split("\n") + [""]


def busy(load: float) -> str:
    """What the load says of the times."""
    if max(load, os.getloadavg()[0]) > (os.cpu_count() or 1) / 2:
        return ": the machine was shared with other jobs, so the times are upper bounds."
    return "."


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--graphs", type=int, default=GRAPHS, help="graphs per row of the table")
    parser.add_argument("--ladder", action="store_true", help="also climb the ladder of the largest graphs solved")
    parser.add_argument("--limit", type=float, default=600.0, help="seconds a rung of the ladder may take")
    parser.add_argument("--first-call", action="store_true", help=argparse.SUPPRESS)
    parser.add_argument("--rung", nargs=3, metavar=("FAMILY", "NODES", "ROBOTS"), help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.first_call:
        return first_call()
    if args.rung:
        return rung(args.rung[0], int(args.rung[1]), int(args.rung[2]))
    started, load = time.perf_counter(), os.getloadavg()[0]
    body = compile_lines()
    table, worst = table_lines(args.graphs, CASES)
    body += ["## The optimum and the baselines", "",
             f"{args.graphs} generated graphs per row (seed 0, graphs 0 … {args.graphs - 1}; `c′ = 0`, as generated); "
             "a gap is the mean over the graphs of the baseline's cost ÷ the optimum, minus 1 (—: the CJSG is "
             "built for two robots).", "", *table]  # fmt: skip
    costly, _ = table_lines(args.graphs, COSTLY, 1.0)
    body += ["## With a supporter's cost", "",
             "The same graphs with `c′ = 1`: the search takes joint steps, expanding states in parts (docs/model.md "
             "§11.3).", "", *costly]  # fmt: skip
    body += target_lines(worst) + cores_lines()
    body += ladder_lines(args.limit) if args.ladder else previous_ladder()
    command = "python benchmarks/graph_exact.py" + (f" --ladder --limit {args.limit:g}" if args.ladder else "")
    head = ["# The certified optimum on graphs with risky edges", "",
            f"Measured on {platform.processor() or platform.machine()}, {os.cpu_count()} cores, "
            f"{time.strftime('%Y-%m-%d')}, `{command}` ({(time.perf_counter() - started) / 60:.1f} min): A* over "
            f"the joint state graph compiled with numba. Load average {load:.1f} at the start and "
            f"{os.getloadavg()[0]:.1f} at the end{busy(load)}", ""]  # fmt: skip
    write_text_atomic(OUT, "\n".join(head + body).rstrip("\n") + "\n")
    print(f"wrote {OUT}")


if __name__ == "__main__":
    main()
