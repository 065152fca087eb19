"""Make the trained runs that ship with covermove (``src/covermove/reproduction/shipped/``), from the full protocol.

``covermove reproduce --quick`` (``make demo``) evaluates these runs instead of training its learners, so that the
first thing a user sees is the paper's method at its trained quality, in a few minutes. This script trains them:
the full protocol's learner rows (D-PPO and H-PPO on M1, M2 and M3, its training settings), ``--seeds`` seeds each,
for the minutes given (the full protocol's 30 by default), two runs at a time on one core each; then it ships each
run's folder — config, scenario, references, metrics, evaluation — with its actor's weights in half precision
(``policy.pt``: what acting needs) and a ``provenance.json`` (command, commit, date, machine, budget), and checks
that everything shipped fits in 5 MB. Rerun it whenever the learner changes.

    python scripts/ship_runs.py                              # the full protocol's 30 minutes per run
    python scripts/ship_runs.py --minutes M1=10,M2=20,M3=20  # shorter budgets (recorded in the provenance)
    python scripts/ship_runs.py --minutes M2=40 --only M2-hppo-seed0   # train on one run further, ship them all
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import shutil
import subprocess
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
SHIPPED = ROOT / "src" / "covermove" / "reproduction" / "shipped"
LIMIT_BYTES = 5 * 2**20
COPIED = ("config.json", "scenario.toml", "references.json", "metrics.csv", "evaluation.json")


def train(job: dict) -> dict:
    """One run of the full protocol's settings (in a worker process, one torch thread)."""
    os.environ["OMP_NUM_THREADS"] = "1"
    from covermove.learning.config import TrainConfig
    from covermove.learning.trainer import Trainer
    from covermove.reproduction.protocol import FULL

    config = TrainConfig(scenario=job["scenario"], n_robots=FULL.n_robots, algo=job["algo"], seed=job["seed"],
                         minutes=job["minutes"], total_steps=FULL.train_steps, torch_threads=1,
                         **FULL.train_options)  # fmt: skip
    run_dir = Path(job["work"]) / job["name"]
    resume = (run_dir / "checkpoint.pt").exists()
    trainer = Trainer(config, run_dir, resume=resume, log=lambda line: None)
    if resume and trainer.budget_spent():  # trained already: keep it as it is
        trainer.close()
        return {**job, "summary": {}}
    summary = trainer.train(progress_bar=False)
    return {**job, "summary": summary}


def run_command(job: dict, minutes: float) -> str:
    """The command that trains this run alone for the ``minutes`` it trained, with its training seed (and ships
    every run)."""
    row = job["name"].rsplit("-seed", 1)[0]
    seed = f" --seed {row}={job['seed']}" if job["seed"] != int(job["shipped_as"].rsplit("seed", 1)[1]) else ""
    return f"python scripts/ship_runs.py --minutes {job['scenario']}={minutes:g}{seed} --only {job['name']}"


def ship(job: dict, shipped_by: str, commit: str) -> Path:
    """Copy a trained run into the package, with its actor in half precision and its provenance."""
    from covermove.files import read_json
    from covermove.learning.runs import load_agent, save_policy

    source = Path(job["work"]) / job["name"]
    target = SHIPPED / job["shipped_as"]  # the quick protocol's job: its seed index (the training seed is recorded)
    if target.exists():
        shutil.rmtree(target)
    target.mkdir(parents=True)
    for name in COPIED:
        shutil.copy2(source / name, target / name)
    agent, _ = load_agent(source)
    save_policy(agent, target / "policy.pt")
    evaluation = read_json(source / "evaluation.json")
    minutes = round(float(evaluation.get("wall_seconds", 0.0)) / 60, 1)  # as trained, resumes included
    provenance = {
        "command": run_command(job, minutes),  # what trains this run; the invocation that shipped it trained others
        "shipped_by": shipped_by,
        "commit": commit,
        "date": time.strftime("%Y-%m-%d", time.gmtime()),
        "machine": f"{os.cpu_count()} cores, {platform.processor() or platform.machine()}",
        "protocol": "full",
        "scenario": job["scenario"],
        "algo": job["algo"],
        "seed": job["seed"],
        "train_minutes": minutes,
        "env_steps": evaluation.get("env_steps"),
        "mean_gap_over_placements": evaluation.get("mean_gap"),
        "weights": "the actor's, in half precision (policy.pt)",
    }
    (target / "provenance.json").write_text(json.dumps(provenance, indent=1) + "\n")
    return target


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--minutes", default="", help="SCENARIO=MINUTES,… (default: the full protocol's)")
    parser.add_argument("--seeds", type=int, default=1)
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--work", type=Path, default=ROOT / "runs" / "ship", help="where the runs are trained")
    parser.add_argument(
        "--seed",
        default="",
        help="ROW=SEED[+SEED…],… a row's training seeds (default 0, 1, …), shipped under the protocol's seed index",
    )
    parser.add_argument("--only", default="", help="train only these runs (comma-separated names); ship them all")
    args = parser.parse_args()
    from covermove.reproduction.protocol import FULL
    from covermove.reproduction.rows import LEARNERS

    minutes = {scenario: FULL.train_minutes for scenario in FULL.scenarios}
    for item in filter(None, args.minutes.split(",")):
        scenario, _, value = item.partition("=")
        minutes[scenario] = float(value)
    seeds = {}  # a row's training seeds, where they are not 0, 1, …
    for item in filter(None, args.seed.split(",")):
        row_name, _, value = item.partition("=")
        seeds[row_name] = [int(v) for v in value.split("+")]
    jobs = [
        {"scenario": scenario, "algo": row.algo, "seed": seed, "minutes": minutes[scenario], "work": str(args.work),
         "name": f"{scenario}-{row.stem}-seed{seed}", "shipped_as": f"{scenario}-{row.stem}-seed{index}"}
        for scenario in FULL.scenarios for row in LEARNERS
        for index, seed in enumerate(seeds.get(f"{scenario}-{row.stem}", range(args.seeds)))
    ]  # fmt: skip
    only = set(filter(None, args.only.split(",")))
    training = [job for job in jobs if not only or job["name"] in only]
    with ProcessPoolExecutor(max_workers=args.workers) as pool:
        for done in pool.map(train, sorted(training, key=lambda j: -j["minutes"])):
            print(f"trained {done['name']}: mean gap {done['summary'].get('mean_gap')}", flush=True)
    commit = subprocess.run(["git", "rev-parse", "HEAD"], cwd=ROOT, capture_output=True, text=True).stdout.strip()
    command = "python scripts/ship_runs.py " + " ".join(sys.argv[1:])
    shipped = [ship(job, command.strip(), commit) for job in jobs]
    size = sum(f.stat().st_size for path in shipped for f in path.iterdir())
    print(f"shipped {len(shipped)} runs into {SHIPPED}: {size / 2**20:.2f} MiB")
    if size > LIMIT_BYTES:
        raise SystemExit(f"the shipped runs take {size / 2**20:.2f} MiB, more than the 5 MiB they may")


if __name__ == "__main__":
    main()
