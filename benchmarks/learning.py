"""Benchmark: time-to-quality of D-PPO and H-PPO on this machine's CPU, against the certified optimum.

Each job trains one seed for a wall-clock budget (``covermove train --minutes``) in its own worker process with
one torch thread, evaluates the final deterministic policy at every placement of ``D`` (and at the reference
placement), and reads from its ``metrics.csv`` when the evaluation gap first fell below the targets. Writes
``benchmarks/results/learning.md`` and the training-curve figure ``benchmarks/results/learning_curves.png``.

    python benchmarks/learning.py                       # the issue's protocol (M1: 3 seeds × 10 min; M2, M3: 2 × 30)
    python benchmarks/learning.py --jobs M1:hppo:1:3    # SCENARIO:ALGO:SEEDS:MINUTES[:ENCODING[:plain]], …

``plain`` trains on the plain reward (the no-shaping ablation). The ablation figure
``benchmarks/results/learning_ablation.png`` is drawn from the M1 runs.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
RESULTS = HERE / "results" / "learning.md"
FIGURE = HERE / "results" / "learning_curves.png"
ABLATION = HERE / "results" / "learning_ablation.png"
PROTOCOL = "M1:hppo:3:10,M1:dppo:3:10,M2:hppo:2:30,M3:hppo:2:30"
TARGETS = (0.02, 0.03, 0.05)


def run_job(job: dict) -> dict:
    """Train one seed and evaluate it; runs in a worker process."""
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    from covermove.learning.config import TrainConfig
    from covermove.learning.trainer import Trainer

    out = Path(job["out"])
    config = TrainConfig(
        scenario=job["scenario"], algo=job["algo"], seed=job["seed"], minutes=job["minutes"],
        total_steps=10**12, encoding=job["encoding"], torch_threads=1, device=job["device"], shaping=job["shaping"],
    )  # fmt: skip
    resume = (out / "checkpoint.pt").exists()
    start = time.perf_counter()
    summary = Trainer(config, out, resume=resume).train(progress_bar=False)
    seconds = time.perf_counter() - start
    evaluation = json.loads((out / "evaluation.json").read_text())
    reference = _reference_row(job["scenario"], evaluation["rows"])
    return {**job, "summary": summary, "reference": reference, "seconds": seconds, "first_below": _first_below(out)}


def _reference_row(scenario: str, rows: list[dict]) -> dict:
    from covermove.route.scenario import load_scenario

    ref = [float(z) for z in load_scenario(scenario).reference_positions]
    return next(r for r in rows if r["adversary_positions"] == ref)


def _first_below(out: Path) -> dict[str, float | None]:
    """Wall minutes at which the mean evaluation gap first fell to each target (None: never)."""
    import csv

    with (out / "metrics.csv").open() as handle:
        rows = [r for r in csv.DictReader(handle) if r["eval_mean_gap"]]
    found: dict[str, float | None] = {}
    for target in TARGETS:
        hit = next((float(r["wall_seconds"]) / 60 for r in rows if float(r["eval_mean_gap"]) <= target), None)
        found[f"{100 * target:g}%"] = hit
    return found


def _percent(value: float | None) -> str:
    return "unfinished" if value is None else f"{100 * value:+.2f} %"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--jobs", default=PROTOCOL, help="SCENARIO:ALGO:SEEDS:MINUTES[:ENCODING], comma-separated")
    parser.add_argument("--workers", type=int, default=os.cpu_count() or 1, help="parallel training processes")
    parser.add_argument("--out", type=Path, default=HERE / "runs", help="where the run folders go")
    parser.add_argument("--device", default="cpu", choices=("cpu", "cuda"))
    parser.add_argument("--encoding", default="relative", help="default observation encoding")
    parser.add_argument("--tag", help="write results/learning_TAG.md and its figures (default: learning.md)")
    args = parser.parse_args()
    results_file, figure_file, ablation_file = RESULTS, FIGURE, ABLATION
    if args.tag:
        results_file = RESULTS.with_name(f"learning_{args.tag}.md")
        figure_file = FIGURE.with_name(f"learning_{args.tag}_curves.png")
        ablation_file = ABLATION.with_name(f"learning_{args.tag}_ablation.png")

    jobs = []
    for spec in args.jobs.split(","):
        parts = spec.split(":")
        scenario, algo, seeds, minutes = parts[0], parts[1], int(parts[2]), float(parts[3])
        encoding = parts[4] if len(parts) > 4 else args.encoding
        shaping = not (len(parts) > 5 and parts[5] == "plain")
        for seed in range(seeds):
            name = f"{scenario}-{algo}-{encoding}{'' if shaping else '-plain'}-seed{seed}-{minutes:g}min"
            jobs.append(dict(scenario=scenario, algo=algo, seed=seed, minutes=minutes, encoding=encoding,
                             shaping=shaping, device=args.device, out=str(args.out / name), name=name))  # fmt: skip
    started = time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime())
    with ProcessPoolExecutor(max_workers=args.workers) as pool:
        results = list(pool.map(run_job, jobs))
    for r in results:
        print(r["name"], _percent(r["summary"]["mean_gap"]), _percent(r["reference"]["gap"]), flush=True)

    lines = [
        "## Learning: time to quality on CPU",
        "",
        f"Started {started}; {os.cpu_count()} cores ({platform.processor() or platform.machine()}), "
        f"{args.workers} training process(es) at once, one torch thread each; device {args.device}. "
        "`python benchmarks/learning.py --jobs " + args.jobs + "`. Gaps are those of the final deterministic "
        "policy to the certified optimum over integer speeds (H-PPO's continuous speeds can go below it).",
        "",
        "| run | minutes | env-steps | steps/s (with updates) | gap at reference | mean gap over D | worst gap | "
        "finished | first ≤ 5 % / 3 % / 2 % (min) |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for r in results:
        s = r["summary"]
        first = r["first_below"]
        hits = " / ".join("–" if first[k] is None else f"{first[k]:.1f}" for k in ("5%", "3%", "2%"))
        rate = s["env_steps"] / max(s["wall_seconds"], 1e-9)
        at_reference = r["reference"]["gap"] if r["reference"]["finished"] else None
        lines.append(
            f"| {r['name']} | {r['minutes']:g} | {s['env_steps']:,} | {rate:,.0f} "
            f"| {_percent(at_reference)} | {_percent(s['mean_gap'])} "
            f"| {_percent(s['worst_gap'])} | {s['finished']}/{s['placements']} | {hits} |"
        )
    lines += ["", "Mean over seeds:", "",
              "| scenario | algo | encoding | reward | seeds | gap at reference | mean gap over D |",
              "|---|---|---|---|---|---|---|"]  # fmt: skip
    groups: dict[tuple, list[dict]] = {}
    for r in results:
        groups.setdefault((r["scenario"], r["algo"], r["encoding"], r["shaping"], r["minutes"]), []).append(r)
    for (scenario, algo, encoding, shaping, _), rs in groups.items():
        ref = [r["reference"]["gap"] for r in rs if r["reference"]["finished"]]
        mean = [r["summary"]["mean_gap"] for r in rs if r["summary"]["mean_gap"] is not None]
        ref_text = f"{100 * np.mean(ref):+.2f} %" if len(ref) == len(rs) else f"{len(rs) - len(ref)} unfinished"
        mean_text = f"{100 * np.mean(mean):+.2f} %" if len(mean) == len(rs) else f"{len(rs) - len(mean)} unfinished"
        reward = "reshaped" if shaping else "plain"
        lines.append(f"| {scenario} | {algo} | {encoding} | {reward} | {len(rs)} | {ref_text} | {mean_text} |")
    text = "\n".join(lines) + "\n"
    from covermove.files import write_text_atomic

    write_text_atomic(results_file, text)
    print(text)
    try:
        from covermove.drawing.curves import plot_ablation, plot_training_curves, run_label
        from covermove.drawing.plots import save_figure

        by_group: dict[str, list[str]] = {}
        for r in results:
            by_group.setdefault(f"{r['scenario']} {run_label(r['out'])}", []).append(r["out"])
        save_figure(plot_training_curves(by_group, x="wall_seconds", targets=(2, 3, 5)), figure_file)
        m1 = {k: v for k, v in by_group.items() if k.startswith("M1 ")}
        if len(m1) > 1:
            save_figure(plot_ablation(m1, x="wall_seconds"), ablation_file)
    except Exception as exc:  # the table is the result; a figure problem must not lose it
        print(f"figure not written: {exc}")


if __name__ == "__main__":
    main()
