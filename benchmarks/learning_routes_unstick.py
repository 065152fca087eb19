"""Benchmark: the policy that reads the route, deterministic, unstuck (``covermove evaluate RUN --scenarios SET
--unstick``: a team that stood still a whole step draws its next actions from the policy) and kept moving (the
deterministic rule ``keep_moving`` of new runs: a team whose every robot would wait sends on the one likeliest to
move), on the 100 held-out routes of ``benchmarks/learning_routes.py`` (``generated:2:100``, reference placement)
at n = 3 (against the optimum) and n = 8 (the group planner).

Measures the shipped ``any-route`` and, where they are there, the runs of ``learning_routes.py``
(``benchmarks/runs-routes/any-route-*seed*``), each trained before the rule and measured with and without it.
Unstuck or kept moving, a crossing the deterministic policy finishes is unchanged (tested), so the tables give how
many more finish and what those cost. Writes ``benchmarks/results/learning_routes_unstick.md``.

    python benchmarks/learning_routes_unstick.py
"""

from __future__ import annotations

import os
import platform
import time
from pathlib import Path

import numpy as np

from covermove.files import write_text_atomic

HERE = Path(__file__).resolve().parent
RESULTS = HERE / "results"
HELD_OUT = "generated:2:100"


def main() -> None:
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    import torch

    torch.set_num_threads(1)
    from covermove.learning.runs import load_agent
    from covermove.learning.zero_shot import evaluate_route_set
    from covermove.route.generate import route_set

    runs = ["any-route"] + sorted(str(p) for p in (HERE / "runs-routes").glob("any-route-*seed*"))
    lines = [
        "# The policy that reads the route, deterministic and unstuck",
        "",
        f"Measured on {platform.machine()}, {os.cpu_count()} cores, {time.strftime('%Y-%m-%d')}, `python "
        f"benchmarks/learning_routes_unstick.py` (one torch thread): {HELD_OUT} at the reference placement, the "
        "final deterministic policy, the same with `--unstick`, and the same kept moving. *Newly finished*: the "
        "crossings only the unstuck (kept moving) policy finishes, and their mean gap.",
        "",
        "### Unstuck on 100 held-out routes",
        "",
        "| run | n | reference | finished | finished, unstuck | mean gap (finished) | mean gap unstuck (finished) "
        "| newly finished: mean gap |",
        "|---|---|---|---|---|---|---|---|",
    ]
    kept = [
        "",
        "### Kept moving on 100 held-out routes",
        "",
        "| run | n | reference | finished | finished, kept moving | mean gap (finished) | mean gap kept moving "
        "(finished) | mean gap kept moving (all) | worst, kept moving | newly finished: mean gap |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for run in runs:
        agent, _ = load_agent(run)
        name = "any-route (shipped)" if run == "any-route" else Path(run).name
        for n in (3, 8):
            routes = route_set(HELD_OUT, n_robots=n)
            agent.keep_moving = False
            plain = evaluate_route_set(agent, routes, timed=False)
            unstuck = evaluate_route_set(agent, routes, timed=False, unstick=True)
            agent.keep_moving = True
            moving = evaluate_route_set(agent, routes, timed=False)
            lines.append(_row(name, n, plain, unstuck))
            kept.append(_row(name, n, plain, moving, whole=True))
            print(lines[-1], kept[-1], sep="\n", flush=True)
    write_text_atomic(RESULTS / "learning_routes_unstick.md", "\n".join(lines + kept) + "\n")


def _row(name: str, n: int, plain: list[dict], other: list[dict], whole: bool = False) -> str:
    """One table row: the deterministic policy's crossings against the same policy unstuck or kept moving."""
    gap = [r["gap"] for r in plain if r["finished"]]
    gap_o = [r["gap"] for r in other if r["finished"]]
    new = [o["gap"] for p, o in zip(plain, other, strict=True) if o["finished"] and not p["finished"]]
    mean = f"+{100 * np.mean(new):.2f} %" if new else "–"
    gaps = f"+{100 * np.mean(gap):.2f} % | +{100 * np.mean(gap_o):.2f} %"
    if whole:  # every crossing's gap where all finished, and the worst
        every = f"+{100 * np.mean(gap_o):.2f} %" if len(gap_o) == len(other) else "not all finished"
        gaps += f" | {every} | +{100 * max(gap_o):.2f} %"
    return (f"| {name} | {n} | {plain[0]['reference']} | {len(gap)}/{len(plain)} | {len(gap_o)}/{len(other)} | "
            f"{gaps} | {len(new)}: {mean} |")  # fmt: skip


if __name__ == "__main__":
    main()
