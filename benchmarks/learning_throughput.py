"""Benchmark: PPO training throughput (env-steps/s, updates included) on this machine, and where the time goes.

Each measurement trains a fresh run with the Trainer API (the default hyper-parameters: 256 worlds × 64 steps per
update, 4 epochs of 4 minibatches, 2 × 256 hidden units, the relative encoding) in its own process, for
``--warmup`` updates and then ``--updates`` timed ones; evaluation happens only after the last (one placement) and
no checkpoint is written on the way. The rate is ``batch × updates / seconds`` over the timed updates, measured
from the end of one update to the end of the next (roll-out, update, the metrics row and TensorBoard); the split
gives the seconds per update spent in the roll-out and in ``ppo.update``.

    python benchmarks/learning_throughput.py                        # M1, M2, M3 × H-PPO, D-PPO × 1, 2 threads
    python benchmarks/learning_throughput.py --baseline HEAD~3      # the same, interleaved with another revision
    python benchmarks/learning_throughput.py --scenarios M2 --algos hppo --threads 2 --repeats 3
    python benchmarks/learning_throughput.py --policies shared --robots 3,8,16 --scenarios M2   # the shared policy
    python benchmarks/learning_throughput.py --policies shared --critic-encoders own,actor --scenarios M2

``--baseline REV`` also measures the learner (``src/covermove/learning``) of a git revision, with everything else
from this checkout, in the same run, alternating with this checkout measurement by measurement so that both see the
same machine; the table then gives both rates and their ratio (medians over ``--repeats``). Writes
``benchmarks/results/learning_throughput.md``.
"""

from __future__ import annotations

import argparse
import itertools
import json
import os
import platform
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from vector_env import cpu_model  # this folder's benchmarks share it

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
RESULTS = HERE / "results" / "learning_throughput.md"


def worker(job: dict) -> dict:
    """One measurement (in its own process): train ``warmup + updates`` updates, time the last ``updates``."""
    import torch

    from covermove.learning import trainer as trainer_module
    from covermove.learning.config import TrainConfig

    config = TrainConfig(
        scenario=job["scenario"], algo=job["algo"], seed=job["seed"], device=job["device"],
        torch_threads=job["threads"], total_steps=256 * 64 * (job["warmup"] + job["updates"]),
        eval_every=10**9, eval_placements=1, checkpoint_seconds=1e9, policy=job["policy"], n_robots=job["robots"],
        **({"critic_encoder": job["critic_encoder"]} if job["critic_encoder"] else {}),  # the central: none
    )  # fmt: skip
    run_dir = Path(tempfile.mkdtemp(prefix="throughput-"))
    try:
        trainer = trainer_module.Trainer(config, run_dir / "run", log=lambda line: None)
        ends: list[float] = []
        cpu_ends: list[float] = []
        rollout: list[float] = []
        update_seconds: list[float] = []
        collect, update = trainer.collect, trainer_module.update

        def timed_collect(*args, **kwargs):  # type: ignore[no-untyped-def]
            start = time.perf_counter()
            result = collect(*args, **kwargs)
            rollout.append(time.perf_counter() - start)
            return result

        def timed_update(*args, **kwargs):  # type: ignore[no-untyped-def]
            start = time.perf_counter()
            result = update(*args, **kwargs)
            if job["device"] == "cuda":
                torch.cuda.synchronize()
            update_seconds.append(time.perf_counter() - start)
            ends.append(time.perf_counter())
            cpu_ends.append(time.process_time())
            return result

        trainer.collect = timed_collect  # type: ignore[method-assign]
        trainer_module.update = timed_update  # type: ignore[assignment]
        trainer.train(progress_bar=False)
    finally:
        shutil.rmtree(run_dir, ignore_errors=True)
    # The interval ending with update k (k > warmup ≥ 1) starts at the end of update k − 1.
    warm = job["warmup"]
    intervals = [b - a for a, b in itertools.pairwise(ends[warm - 1 :])]
    cpu = [b - a for a, b in itertools.pairwise(cpu_ends[warm - 1 :])]
    batch = config.batch_size
    return {
        **job,
        "steps_per_second": batch * len(intervals) / sum(intervals),
        "cpu_seconds_per_update": statistics.mean(cpu),
        "rollout_seconds": statistics.mean(rollout[warm:]),
        "update_seconds": statistics.mean(update_seconds[warm:]),
        "first_update_seconds": rollout[0] + update_seconds[0],
        "torch": torch.__version__,
        "parameters": sum(p.numel() for p in trainer.agent.parameters()),
    }


def measure(job: dict, source: Path) -> dict:
    """Run :func:`worker` in a fresh interpreter that imports covermove from ``source``."""
    env = {**os.environ, "PYTHONPATH": str(source), "OMP_NUM_THREADS": str(job["threads"]),
           "MKL_NUM_THREADS": str(job["threads"])}  # fmt: skip
    done = subprocess.run(
        [sys.executable, __file__, "--worker", json.dumps(job)], env=env, capture_output=True, text=True, check=False
    )
    if done.returncode != 0:
        raise SystemExit(f"measurement {job} failed:\n{done.stderr[-3000:]}")
    return json.loads(done.stdout.strip().splitlines()[-1])


def extract(revision: str, into: Path) -> Path:
    """This checkout's ``src/covermove`` with ``learning/`` as it was at a git revision, under ``into``; returns the
    folder to put on ``PYTHONPATH``. Only the learner differs: the environments and the rest are this checkout's."""
    package = into / "src" / "covermove"
    shutil.copytree(ROOT / "src" / "covermove", package, ignore=shutil.ignore_patterns("__pycache__"))
    shutil.rmtree(package / "learning")
    archive = subprocess.run(
        ["git", "-C", str(ROOT), "archive", revision, "src/covermove/learning"], capture_output=True, check=False
    )
    if archive.returncode != 0:
        raise SystemExit(f"--baseline {revision}: {archive.stderr.decode().strip()}")
    subprocess.run(["tar", "-x", "-C", str(into)], input=archive.stdout, check=True)
    return into / "src"


def _load() -> str:
    try:
        return " ".join(Path("/proc/loadavg").read_text().split()[:3])
    except OSError:
        return "?"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--worker", help=argparse.SUPPRESS)
    parser.add_argument("--scenarios", default="M1,M2,M3")
    parser.add_argument("--algos", default="hppo,dppo")
    parser.add_argument("--policies", default="central", help="central, shared or both, comma-separated")
    parser.add_argument("--critic-encoders", default="actor",
                        help="shared policy: own, actor or both, comma-separated (--critic-encoder)")  # fmt: skip
    parser.add_argument("--robots", default="3", help="team sizes, comma-separated (the scenario's default: 3)")
    parser.add_argument("--threads", default="1,2", help="torch threads, comma-separated")
    parser.add_argument("--updates", type=int, default=6, help="timed updates per measurement")
    parser.add_argument("--warmup", type=int, default=2, help="updates before the timed ones (at least 1)")
    parser.add_argument("--repeats", type=int, default=1, help="measurements of each setting (the median is shown)")
    parser.add_argument("--baseline", help="a git revision to measure alongside, interleaved")
    parser.add_argument("--device", default="cpu", choices=("cpu", "cuda"))
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", type=Path, default=RESULTS)
    args = parser.parse_args()
    if args.warmup < 1 or args.updates < 1:
        parser.error("--warmup and --updates must be at least 1")
    if args.worker:
        print(json.dumps(worker(json.loads(args.worker))))
        return

    settings = [
        {"scenario": s, "algo": a, "policy": p, "robots": int(n), "threads": int(t), "updates": args.updates,
         "warmup": args.warmup, "device": args.device, "seed": args.seed, "critic_encoder": e}
        for s in args.scenarios.split(",") for a in args.algos.split(",") for p in args.policies.split(",")
        for e in (args.critic_encoders.split(",") if p == "shared" else [None])
        for n in args.robots.split(",") for t in args.threads.split(",")
    ]  # fmt: skip
    started = time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime())
    load_before = _load()
    with tempfile.TemporaryDirectory(prefix="baseline-") as tmp:
        sources = {"this checkout": ROOT / "src"}
        if args.baseline:
            sources = {f"baseline {args.baseline}": extract(args.baseline, Path(tmp)), **sources}
        results: dict[tuple, dict[str, list[dict]]] = {}
        for repeat in range(args.repeats):
            for job in settings:
                encoder = {"actor": " (actor's encoder)", "own": " (own encoder)"}.get(job["critic_encoder"], "")
                policy = job["policy"] + encoder
                key = (job["scenario"], job["algo"], policy, job["robots"], job["threads"])
                # Alternate which tree goes first, so that neither always follows the other.
                names = list(sources) if repeat % 2 == 0 else list(reversed(sources))
                for name in names:
                    result = measure(job, sources[name])
                    results.setdefault(key, {}).setdefault(name, []).append(result)
                    print(f"{name:>24}: {' '.join(map(str, key))} thread(s): "
                          f"{result['steps_per_second']:,.0f} env-steps/s (roll-out {result['rollout_seconds']:.3f} s, "
                          f"update {result['update_seconds']:.3f} s)", flush=True)  # fmt: skip
    load_after = _load()

    def median(rows: list[dict], field: str) -> float:
        return statistics.median(r[field] for r in rows)

    some = next(iter(next(iter(results.values())).values()))[0]
    lines = [
        "## Learning: PPO training throughput",
        "",
        f"Started {started}; {os.cpu_count()} cores ({cpu_model()}), torch {some['torch']}, device {args.device}, "
        f"Python {platform.python_version()}. Load average {load_before} before, {load_after} after (the machine "
        "is shared: other work running at the same time slows both columns alike). `python "
        "benchmarks/learning_throughput.py " + " ".join(sys.argv[1:]) + "`.",
        "",
        f"Default hyper-parameters (256 worlds × 64 steps = 16,384 env-steps per update, 4 epochs × 4 minibatches; "
        f"central: 2 × 256 hidden, relative encoding; shared: 64 hidden); {args.warmup} warm-up update(s), then "
        f"{args.updates} timed; the median "
        f"of {args.repeats} measurement(s) per cell. env-steps/s include the PPO updates; roll-out and update are "
        "seconds per update.",
        "",
    ]
    names = list(sources)

    def pair(rows: dict[str, list[dict]], field: str, digits: int = 3) -> str:
        return " → ".join(f"{median(rows[name], field):.{digits}f}" for name in names)

    arrow = " → ".join(names)
    lines += [
        f"| scenario | algo | policy | robots | threads | parameters | env-steps/s ({arrow}) | ratio | roll-out s | "
        "update s | CPU s per update |",
        "|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for (scenario, algo, policy, robots, threads), by in results.items():
        rates = [median(by[name], "steps_per_second") for name in names]
        ratio = f"{rates[-1] / rates[0]:.2f}×" if len(rates) == 2 else ""
        lines.append(
            f"| {scenario} | {algo} | {policy} | {robots} | {threads} | {by[names[-1]][0]['parameters']:,} | "
            f"{' → '.join(f'{r:,.0f}' for r in rates)} | {ratio} | {pair(by, 'rollout_seconds')} | "
            f"{pair(by, 'update_seconds')} | {pair(by, 'cpu_seconds_per_update', 2)} |"
        )
    lines += [
        "",
        "CPU s per update: the process's CPU time (all its threads) per timed update; with one thread it hardly "
        "depends on what else runs on the machine, the wall-clock rates do.",
    ]
    text = "\n".join(lines) + "\n"
    from covermove.files import write_text_atomic

    write_text_atomic(args.out, text)
    print(text)


if __name__ == "__main__":
    main()
