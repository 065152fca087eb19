"""Benchmark: one policy for any route — trained on generated routes only, zero-shot on M1–M3 and on routes it never
saw, against the certified optimum (docs/learning.md, "One policy for any route").

First builds the teachers of every training route and team size once (two worker processes, one thread each) —
their time is reported and counted in each any-route run's total — then trains (each a ``covermove train`` run for
a wall-clock budget, one torch thread, in its own worker process, two at a time):

* the any-route policy as it was first measured (``any-route-seed0``, ``-seed1``): the shared D-PPO that reads the
  route without the zone ends and with the adversaries averaged (``BEFORE_ENDS``), taught (``--teacher auto``), on
  the training routes of ``generated:1:72`` (64 routes; its last 8 held out for the run's own evaluation), team
  sizes 2, 3, 4 and 8, reading the teachers built beforehand;
* the variants of ``VARIANTS`` (seed 0 each, more where ``VARIANT_SEEDS`` says): before the zone ends, 256 wide
  with imitation alone; every route's labels replayed (``--imitation-replay 16``), also 128 wide imitating for half
  the budget; 4x the imitation epochs imitating for half the budget, also 128 wide for 40 minutes, and also with
  ``--lr 1e-3`` (``TAUGHT``); with the zone ends, ``TAUGHT`` with the adversaries averaged, imitating alone, 128
  wide, 16 routes a batch, and ``TAUGHT`` with today's defaults (the zone ends, the adversaries' mean and maximum),
  three seeds; then the next routes at every update (``--route-every 1``: a run of 25 minutes on a slow machine had
  trained on 40 of its 64 routes) with lean imitation (``--imitation-lean on``), also with 4x the states labelled
  per roll-out, and ``FINAL`` (the first of those two), three seeds, on which the targets are measured;
* the fine-tuned ceiling: the same learner with the positions observation, trained on one preset alone (M1, M2,
  M3) for the same time, its teacher (every placement of D) computed inside its budget.

Then evaluates every final deterministic policy:

* zero-shot on the presets, M1, M2 and M3 at n = 2, 3, 4, every placement of D (the certified optimum);
* on 100 held-out generated routes (``generated:2:100``, a seed never trained on) at their reference placement,
  n = 3 (the optimum) and n = 8 (the group planner, and the baseline), with each plan's time;
* on the 64 routes it trained on, n = 3, against the optimum (how well it fits them, beside the held-out ones);
* out of the family: 10 routes of length 150 with 4 adversaries and guard strength 0.9 (``generated`` with those
  bounds, seed 3), n = 3, against the group planner — reported, not targeted.

Writes ``benchmarks/results/learning_routes.md``.

    python benchmarks/learning_routes.py                    # train every run (hours on 2 cores) and report
    python benchmarks/learning_routes.py --only any-route-ends-max-seed0,M1-ceiling-seed0   # some of them
    python benchmarks/learning_routes.py --report-only      # evaluate the runs that exist and write the report
    python benchmarks/learning_routes.py --minutes 5 --seeds 1 --out /tmp/routes   # a short look
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import platform
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

from covermove.files import write_text_atomic

HERE = Path(__file__).resolve().parent
RESULTS = HERE / "results"
NAME = "learning_routes"
TRAIN_SET = "generated:1:72"
HELD_OUT = "generated:2:100"
SIZES = "2,3,4,8"
COMMON = ["--policy", "shared", "--algo", "dppo", "--teacher", "auto", "--threads", "1", "--eval-every", "20",
          "--quiet"]  # fmt: skip
OUT_OF_FAMILY = {"route_length": (150, 150), "adversaries": (4, 4), "guard_strength": (0.9, 0.9)}
OUT_OF_FAMILY_COUNT = 10


BEFORE_ENDS = ["--no-zone-ends", "--adversary-pool", "mean"]
"""The runs from before the zone ends and the adversaries' maximum were observed (the defaults since)."""
TAUGHT = ["--lr", "1e-3", "--imitation-epochs", "4", "--imitation-phase", "0.5"]
"""The taught recipe of the zone-ends runs: a larger step, 4x the imitation epochs, imitating for half the budget."""

VARIANTS = {
    "any-route-wide-imitation": ["--hidden", "256", "--imitation-phase", "1", *BEFORE_ENDS],  # imitation, 256 wide
    "any-route-replay": ["--imitation-replay", "16", *BEFORE_ENDS],  # 16 earlier (route, size) pairs' labels
    "any-route-replay-w128-half": [
        "--imitation-replay",
        "16",
        "--hidden",
        "128",
        "--imitation-phase",
        "0.5",
        *BEFORE_ENDS,
    ],
    "any-route-ie4-half": ["--imitation-epochs", "4", "--imitation-phase", "0.5", *BEFORE_ENDS],
    "any-route-lr1e-3-ie4-half": [*TAUGHT, *BEFORE_ENDS],
    "any-route-ie4-half-w128-40min": [
        "--imitation-epochs",
        "4",
        "--imitation-phase",
        "0.5",
        "--hidden",
        "128",
        "--minutes",
        "40",
        *BEFORE_ENDS,
    ],
    "any-route-ends": [*TAUGHT, "--adversary-pool", "mean"],  # the zone ends, the adversaries averaged
    "any-route-ends-imitation": [
        "--lr",
        "1e-3",
        "--imitation-epochs",
        "4",
        "--imitation-phase",
        "1",
        "--adversary-pool",
        "mean",
    ],
    "any-route-ends-w128": [*TAUGHT, "--hidden", "128", "--adversary-pool", "mean"],
    "any-route-ends-rb16": [*TAUGHT, "--route-batch", "16", "--adversary-pool", "mean"],
    "any-route-ends-max": TAUGHT,  # the zone ends, the adversaries' mean and maximum: today's defaults
    "any-route-ends-max-re1": [*TAUGHT, "--route-every", "1"],  # the next routes at every update: 4x the routes
    "any-route-ends-max-re1-lean": [*TAUGHT, "--route-every", "1", "--imitation-lean", "on"],  # and lean imitation
    "any-route-ends-max-re1-lean-is16k": [  # and 4x the states labelled per roll-out
        *TAUGHT,
        "--route-every",
        "1",
        "--imitation-lean",
        "on",
        "--imitation-samples",
        "16384",
    ],
}
"""The variants measured beside the any-route runs: their settings beyond the benchmark's common ones (one that gives
``--minutes`` trains for that instead of the benchmark's ``--minutes``)."""


VARIANT_SEEDS = {"any-route-ends": 2, "any-route-ends-max": 3, "any-route-ends-max-re1-lean": 3}
"""The variants run with more seeds than seed 0."""
FINAL = "any-route-ends-max-re1-lean"
"""The variant whose seeds the targets are measured on: the defaults of ``covermove train`` on a set of routes, with
the taught recipe, the next routes at every update and lean imitation."""


def jobs(minutes: float, seeds: int, out: Path) -> list[dict]:
    """The runs: the any-route policy per seed, then the fine-tuned ceiling per preset (seed 0)."""
    runs = [
        {"name": f"any-route-seed{s}", "args": [TRAIN_SET, "--robots", SIZES, "--seed", str(s), *COMMON, *BEFORE_ENDS]}
        for s in range(seeds)
    ]
    for name, extra in VARIANTS.items():  # seed 0 of each variant, and more of some
        for s in range(VARIANT_SEEDS.get(name, 1)):
            args = [TRAIN_SET, "--robots", SIZES, "--seed", str(s), *COMMON, *extra]
            runs.append({"name": f"{name}-seed{s}", "args": args})
    presets = ("M1", "M2", "M3")
    runs += [{"name": f"{p}-ceiling-seed0", "args": [p, "--robots", SIZES, "--seed", "0", *COMMON]} for p in presets]
    for job in runs:
        own = "--minutes" in job["args"]
        job["args"] += ([] if own else ["--minutes", f"{minutes:g}"]) + ["--out", str(out / job["name"])]
        shared = job["name"].startswith("any-route")  # the training routes' teachers, built once beforehand
        job["cache"] = str(out / "caches" / ("routes" if shared else job["name"]))
    return runs


def train(job: dict) -> dict:
    """One ``covermove train`` run in this worker (its own teacher cache; the references' cache is shared)."""
    from covermove import ruler

    os.environ["OMP_NUM_THREADS"] = "1"
    shared = ruler.cache_dir()  # the references: the ruler's, shared by every run
    shared.mkdir(parents=True, exist_ok=True)
    cache = Path(job["cache"])
    cache.mkdir(parents=True, exist_ok=True)
    if not (cache / "references").exists():
        (cache / "references").symlink_to(shared.resolve(), target_is_directory=True)
    os.environ["COVERMOVE_CACHE"] = str(cache)
    from covermove.cli import main

    run = Path(job["args"][job["args"].index("--out") + 1])
    args = ["train", *job["args"]] + (["--resume"] if (run / "checkpoint.pt").exists() else [])
    started = time.perf_counter()
    code = main(args)
    return {**job, "code": code, "seconds": time.perf_counter() - started}


def teach(task: tuple[str, int, int, float, str]) -> dict:
    """One training route's teacher at one team size, into the shared cache (a worker; one thread)."""
    os.environ["OMP_NUM_THREADS"] = "1"
    spec, index, n, budget, cache = task
    os.environ["COVERMOVE_CACHE"] = cache
    from covermove.learning.teacher import Teacher, teacher_method
    from covermove.learning.trainer import _lattice, _reference_row
    from covermove.route.generate import route_set

    route = route_set(spec, n_robots=n)[index]
    route = route.with_overrides(adversary_positions=route.reference_positions)
    row = _reference_row(route)
    started = time.perf_counter()
    method, _ = teacher_method(route, row, "auto", budget, _lattice(route))
    if method is not None:
        Teacher.build(route, row, method, _lattice(route))
    return {"route": route.name, "n": n, "method": method, "seconds": time.perf_counter() - started}


def build_teachers(out: Path, minutes: float, workers: int) -> dict:
    """The teachers of every training route and size, once, into ``out/caches/routes`` (what the any-route runs
    read): their time, measured here, is counted in each run's total."""
    from covermove import ruler

    saved = out / "teachers.json"
    if saved.is_file():
        return json.loads(saved.read_text())
    cache = out / "caches" / "routes"
    cache.mkdir(parents=True, exist_ok=True)
    if not (cache / "references").exists():
        shared = ruler.cache_dir()
        shared.mkdir(parents=True, exist_ok=True)
        (cache / "references").symlink_to(shared.resolve(), target_is_directory=True)
    count = int(TRAIN_SET.rsplit(":", 1)[1]) - 8
    tasks = [(TRAIN_SET, k, int(n), 60 * minutes, str(cache)) for k in range(count) for n in SIZES.split(",")]
    started = time.perf_counter()
    with ProcessPoolExecutor(workers) as pool:
        done = list(pool.map(teach, tasks))
    result = {"wall_seconds": time.perf_counter() - started, "workers": workers, "tasks": done}
    from covermove.files import write_json

    write_json(saved, result)
    return result


# --------------------------------------------------------------------------- evaluation


def out_of_family_routes(count: int) -> list:
    from covermove.route.generate import FAMILY, generate_route

    family = dataclasses.replace(FAMILY, **OUT_OF_FAMILY)
    return [generate_route(3, k, 3, family) for k in range(count)]


def evaluate_presets(run: Path) -> dict:
    """M1–M3 at n = 2, 3, 4, every placement, against the optimum."""
    from covermove import ruler
    from covermove.learning import evaluation
    from covermove.learning.runs import load_agent
    from covermove.route.scenario import load_scenario

    agent, _ = load_agent(run)
    out = {}
    for preset in ("M1", "M2", "M3"):
        for n in (2, 3, 4):
            scenario = load_scenario(preset, n_robots=n)
            if agent.accepts(scenario) is not None:  # a ceiling acts on its own preset only
                continue
            rows = evaluation.placements(scenario, 256)
            refs = ruler.references(scenario, rows, "exact")
            measured = evaluation.evaluate(agent, [scenario], rows, {n: refs})
            out[f"{preset}:{n}"] = {k: v for k, v in measured.items() if k != "rows"}
    return out


def evaluate_routes(run: Path, routes: list, reference: str = "auto", timed: bool = True) -> dict:
    from covermove.learning.runs import load_agent
    from covermove.learning.zero_shot import evaluate_route_set, summary

    agent, _ = load_agent(run)
    rows = evaluate_route_set(agent, routes, reference, timed=timed)
    return {"rows": rows, "summary": summary(rows)}


def evaluate_run(run: Path, cache: Path) -> dict:
    """Every measurement of one run (cached in ``evaluation-benchmark.json`` in the run folder)."""
    from covermove.route.generate import route_set

    saved = run / "evaluation-benchmark.json"
    fresh = saved.is_file() and saved.stat().st_mtime >= (run / "model.pt").stat().st_mtime
    result = json.loads(saved.read_text()) if fresh else {}
    before = set(result)
    if "presets" not in result:
        result["presets"] = evaluate_presets(run)
    if "any-route" in run.name:
        if "held_out:3" not in result:
            result["held_out:3"] = evaluate_routes(run, route_set(HELD_OUT, n_robots=3))
        if "held_out:8" not in result:
            result["held_out:8"] = evaluate_routes(run, route_set(HELD_OUT, n_robots=8), timed=False)
        if "out_of_family:3" not in result:
            result["out_of_family:3"] = evaluate_routes(
                run, out_of_family_routes(OUT_OF_FAMILY_COUNT), "groups", timed=False
            )
        if "trained_on:3" not in result:  # the routes it trained on: how well it fits them, beside the held-out
            trained = route_set(TRAIN_SET, n_robots=3)[:-8]
            result["trained_on:3"] = evaluate_routes(run, trained, "exact", timed=False)
    result["metrics"] = _last_metrics(run)
    result["keep_moving"] = _keeps_moving(run)
    if "any-route" in run.name:
        result["visited"] = _visited(run, result["metrics"]["updates"])
    if set(result) != before or not fresh:
        from covermove.files import write_json

        write_json(saved, result)
    return result


def _evaluate_job(job: dict) -> dict:
    os.environ["OMP_NUM_THREADS"] = os.environ["NUMBA_NUM_THREADS"] = "1"
    import torch

    torch.set_num_threads(1)
    run = Path(job["args"][job["args"].index("--out") + 1])
    result = evaluate_run(run, Path(job["cache"]))
    print(f"evaluated {job['name']}", flush=True)
    return result


def _keeps_moving(run: Path) -> bool:
    from covermove.learning.runs import read_config

    return read_config(run).keep_moving


def _last_metrics(run: Path) -> dict:
    import csv

    rows = list(csv.DictReader((run / "metrics.csv").open()))
    last = rows[-1] if rows else {}
    return {"env_steps": int(last.get("env_steps") or 0), "wall_seconds": float(last.get("wall_seconds") or 0),
            "updates": int(last.get("update") or 0)}  # fmt: skip


def _visited(run: Path, updates: int) -> list[int]:
    """The training routes (indices) that the run's updates trained on: its budget may end before every route of
    the set had its turn."""
    from covermove.learning.route_set import RouteSet
    from covermove.learning.runs import read_config

    config = read_config(run)
    routes = RouteSet.load(config, config.team_sizes or (), run)  # the run folder's copy of its set
    return sorted({k for u in range(updates) for k in routes.active(u)})


# --------------------------------------------------------------------------- the report


def _seconds(x: float | None) -> str:
    return "(not timed)" if x is None else f"{x:.3f} s"


def _mean(summary: dict) -> float | None:
    """A route set's mean gap: over every route, or over the finished ones where some did not finish."""
    return summary["mean_gap"] if summary["mean_gap"] is not None else summary["mean_gap_finished"]


def pct(x: float | None) -> str:
    return "—" if x is None else f"{100 * x:+.2f} %"


def targets(results: dict[str, dict], runs: list[str]) -> list[str]:
    """The issue's targets against what the seeds of the final variant reached (each seed, then their mean)."""

    def each(get) -> str:
        values = [get(results[r]) for r in runs]
        known = [v for v in values if v is not None]
        mean = pct(sum(known) / len(known)) if len(known) == len(values) else "—"
        return " / ".join(pct(v) for v in values) + f" (mean {mean})"

    held3 = [results[r]["held_out:3"]["summary"] for r in runs]
    held8 = [results[r]["held_out:8"]["rows"] for r in runs]
    lines = [f"## Targets: `{FINAL}`, seeds {', '.join(r.rsplit('-seed', 1)[1] for r in runs)}", "",
             "Each seed's value, then their mean; the target, and whether every seed reaches it.", "",
             "| target | reached | met |", "|---|---|---|"]  # fmt: skip
    for p in ("M1", "M2", "M3"):
        for n, bound in ((3, 0.03), (2, 0.05), (4, 0.05)):
            got = [results[r]["presets"][f"{p}:{n}"]["mean_gap"] for r in runs]
            met = all(g is not None and g <= bound for g in got)
            gap = each(lambda r, key=f"{p}:{n}": r["presets"][key]["mean_gap"])
            lines.append(f"| {p}, n = {n}: mean gap over D ≤ {100 * bound:g} % | {gap} | "
                         f"{'yes' if met else 'no'} |")  # fmt: skip
    mean3 = [s["mean_gap"] for s in held3]
    gap = each(lambda r: r["held_out:3"]["summary"]["mean_gap"])
    lines.append(f"| 100 held-out routes, n = 3: mean gap ≤ 3 % | {gap} | "
                 f"{'yes' if all(g is not None and g <= 0.03 for g in mean3) else 'no'} |")  # fmt: skip
    fin = [f"{s['finished']}/{s['routes']}" for s in held3]
    lines.append(f"| the same: every crossing finishes | {' / '.join(fin)} | "
                 f"{'yes' if all(s['finished'] == s['routes'] for s in held3) else 'no'} |")  # fmt: skip
    worst = [s["worst_gap"] for s in held3]
    lines.append(f"| the same: the worst route ≤ 15 % | {' / '.join(pct(w) for w in worst)} | "
                 f"{'yes' if all(w is not None and w <= 0.15 for w in worst) else 'no'} |")  # fmt: skip
    within = [sum(1 for row in rows if row["gap"] is not None and row["gap"] <= 0.05) for rows in held8]
    mean8 = [results[r]["held_out:8"]["summary"]["mean_gap"] for r in runs]
    lines.append(f"| the same, n = 8: within 5 % of the group planner (mean gap) | "
                 f"{each(lambda r: r['held_out:8']['summary']['mean_gap'])}; routes within 5 %: "
                 f"{' / '.join(f'{w}/100' for w in within)} | "
                 f"{'yes' if all(g is not None and g <= 0.05 for g in mean8) else 'no'} |")  # fmt: skip
    below = [results[r]["held_out:8"]["summary"]["below_baseline"] for r in runs]
    lines.append(f"| the same, n = 8: below the baseline on every route | {' / '.join(f'{b}/100' for b in below)} | "
                 f"{'yes' if all(b == 100 for b in below) else 'no'} |")  # fmt: skip
    times = [f"{s['median_policy_seconds']:.3f} s / {_seconds(s['median_reference_seconds'])}" for s in held3]
    lines += [f"| time to a plan, n = 3, median over the 100 routes: policy / exact solve | {' / '.join(times)} | "
              "(reported) |", ""]  # fmt: skip
    return lines


def report(results: dict[str, dict], minutes: float, teachers: dict | None) -> str:
    lines = [
        "# One policy for any route",
        "",
        f"Measured on {platform.processor() or platform.machine()}, {os.cpu_count()} cores, one torch thread per run, "
        "two runs at a time, "
        f"{time.strftime('%Y-%m-%d')}. Every run trained for {minutes:g} minutes of wall-clock time (unless the "
        "Training table below gives `--minutes`) with `python benchmarks/learning_routes.py`, the shared D-PPO taught "
        f"by `--teacher auto`, team sizes {SIZES}: the any-route runs on the 64 training routes of `{TRAIN_SET}` only "
        "(never on M1–M3; 64 wide, imitating for a quarter of the budget, then PPO, unless the Training table below "
        "says otherwise), "
        "a ceiling run on its preset alone, with its teacher computed inside its budget. Every number is the final "
        "deterministic policy's crossing, replayed through the cost model; the runs trained with the moving rule "
        "(`keep_moving`, docs/model.md §6.3) act with it, the earlier ones without it. The runs given "
        "`--no-zone-ends --adversary-pool mean` read the route as it was first observed; the others also read each "
        "zone's ends, and those not given `--adversary-pool mean` pool the adversaries by their mean and maximum "
        "(today's defaults, docs/model.md §6.10).",
        "",
    ]
    if teachers:
        methods = sorted({f"{t['method']} at n = {t['n']}" for t in teachers["tasks"]})
        lines += [f"The teachers of the 64 training routes at every size ({'; '.join(methods)}) were built once "
                  f"beforehand in {teachers['wall_seconds'] / 60:.1f} minutes ({teachers['workers']} processes): "
                  f"each any-route run's total is its {minutes:g} minutes plus that.", ""]  # fmt: skip
        if teachers.get("note"):
            lines += [teachers["note"], ""]
    seeds = sorted(k for k in results if k.startswith("any-route"))
    final = sorted(k for k in seeds if k.rsplit("-seed", 1)[0] == FINAL)
    if final:
        lines += targets(results, final)
    lines += ["## Zero-shot on the presets", "",
              "Mean gap to the certified optimum over every placement of D (finished placements of all, where "
              "some did not finish).", ""]  # fmt: skip
    head = "| policy | " + " | ".join(f"{p} n={n}" for p in ("M1", "M2", "M3") for n in (2, 3, 4)) + " |"
    lines += [head, "|---|" + "---|" * 9]
    for name in seeds + [k for k in results if "ceiling" in k]:
        cells = []
        for p in ("M1", "M2", "M3"):
            for n in (2, 3, 4):
                s = results[name]["presets"].get(f"{p}:{n}")
                if s is None:
                    cells.append("—")
                    continue
                text = (
                    pct(s["mean_gap"])
                    if s["mean_gap"] is not None
                    else (f"{s['finished']}/{s['placements']} fin., {pct(s['mean_gap_finished'])}")
                )
                own = "ceiling" in name and name.startswith(p)
                cells.append(f"**{text}**" if own else text)
        label = name if "ceiling" not in name else f"{name.split('-')[0]} alone (fine-tuned ceiling)"
        lines.append(f"| {label} | " + " | ".join(cells) + " |")
    lines += ["", "A ceiling run is trained on its own preset (in bold) and acts on no other (—).", ""]
    if seeds:
        lines += ["## Held-out generated routes", "",
                  f"100 routes of `{HELD_OUT}` (a seed never trained on), each at its reference placement.", "",
                  "| policy | n | routes finished | below the baseline | mean gap | worst gap | reference | "
                  "median time to a plan: policy / reference |", "|---|---|---|---|---|---|---|---|"]  # fmt: skip
        for name in seeds:
            for n in (3, 8):
                r = results[name][f"held_out:{n}"]
                s = r["summary"]
                methods = sorted({row["reference"] for row in r["rows"]})
                lines.append(
                    f"| {name} | {n} | {s['finished']}/{s['routes']} | {s['below_baseline']}/{s['routes']} | "
                    f"{pct(_mean(s))} | "
                    f"{pct(s['worst_gap'])} | {', '.join(methods)} | {s['median_policy_seconds']:.3f} s / "
                    f"{_seconds(s['median_reference_seconds'])} |"
                )
        lines += ["", "## The training routes beside the held-out ones", "",
                  "n = 3, the certified optimum, each route at its reference placement: the 64 routes a run trained "
                  "on against the 100 held-out ones. A gap on the training routes is a fit the learner did not "
                  "reach; the difference is what did not carry over to routes never seen.", "",
                  "A run whose budget ends before every training route had its turn (`--route-every` updates "
                  "for each `--route-batch` routes) trained on some of them only: the last two columns split the "
                  "training routes' gap into those it trained on and those it never did.", "",
                  "| policy | training routes: mean gap | worst | held-out: mean gap | worst | routes trained on | "
                  "their mean gap | the others' |", "|---|---|---|---|---|---|---|---|"]  # fmt: skip
        for name in seeds:
            fit, held = results[name]["trained_on:3"]["summary"], results[name]["held_out:3"]["summary"]
            visited = set(results[name].get("visited") or ())
            split = [[row["gap"] for k, row in enumerate(results[name]["trained_on:3"]["rows"])
                      if (k in visited) == inside and row["gap"] is not None] for inside in (True, False)]  # fmt: skip
            on, off = (pct(sum(g) / len(g)) if g else "—" for g in split)
            lines.append(f"| {name} | {pct(_mean(fit))} | {pct(fit['worst_gap'])} | {pct(_mean(held))} | "
                         f"{pct(held['worst_gap'])} | {len(visited)}/{fit['routes']} | {on} | {off} |")  # fmt: skip
        lines += ["", "## Out of the family", "",
                  f"{OUT_OF_FAMILY_COUNT} routes of length 150, 4 adversaries, guard strength 0.9 (seed 3), n = 3, "
                  "at the reference placement, against the group planner (reported, not targeted).", "",
                  "| policy | finished | below the baseline | mean gap to the planner | worst |",
                  "|---|---|---|---|---|"]  # fmt: skip
        for name in seeds:
            s = results[name]["out_of_family:3"]["summary"]
            lines.append(f"| {name} | {s['finished']}/{s['routes']} | {s['below_baseline']}/{s['routes']} | "
                         f"{pct(_mean(s))} | {pct(s['worst_gap'])} |")  # fmt: skip
    lines += ["", "## Training", "",
              "| run | settings beyond the benchmark's common ones | moving rule | env-steps | wall-clock s |",
              "|---|---|---|---|---|"]  # fmt: skip
    for name, r in results.items():
        m = r["metrics"]
        base = name.rsplit("-seed", 1)[0]
        extra = " ".join(VARIANTS.get(base, BEFORE_ENDS if base == "any-route" else [])) or "–"
        rule = "yes" if r.get("keep_moving") else "no"
        lines.append(f"| {name} | `{extra}` | {rule} | {m['env_steps']:,} | {m['wall_seconds']:.0f} |")
    return "\n".join(lines) + "\n"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--minutes", type=float, default=25.0)
    parser.add_argument("--seeds", type=int, default=3)
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--out", type=Path, default=HERE / "runs-routes")
    parser.add_argument("--only", help="comma-separated run names to train")
    parser.add_argument("--report-only", action="store_true")
    parser.add_argument("--no-report", action="store_true", help="train only")
    args = parser.parse_args()
    todo = jobs(args.minutes, args.seeds, args.out)
    if args.only:
        todo = [j for j in todo if j["name"] in args.only.split(",")]
    if not args.report_only:
        teachers = build_teachers(args.out, args.minutes, args.workers)
        print(f"teachers of the training routes: {teachers['wall_seconds'] / 60:.1f} min", flush=True)
        with ProcessPoolExecutor(args.workers) as pool:
            for done in pool.map(train, todo):
                print(f"{done['name']}: exit {done['code']} after {done['seconds'] / 60:.1f} min", flush=True)
    if args.no_report:
        return
    ready = [job for job in jobs(args.minutes, args.seeds, args.out) if (args.out / job["name"] / "model.pt").is_file()]
    with ProcessPoolExecutor(args.workers) as pool:  # one thread each: a run's plan times are measured on one core
        results = dict(zip([job["name"] for job in ready], pool.map(_evaluate_job, ready), strict=True))
    RESULTS.mkdir(exist_ok=True)
    path = RESULTS / f"{NAME}.md"
    saved = args.out / "teachers.json"
    teachers = json.loads(saved.read_text()) if saved.is_file() else None
    write_text_atomic(path, report(results, args.minutes, teachers))
    print(f"wrote {path}")


if __name__ == "__main__":
    main()
