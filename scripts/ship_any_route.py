"""Ship an any-route run with covermove (``src/covermove/learning/shipped/any-route/``): ``policy:any-route``.

Copies the run's config, scenario, references, metrics and evaluation, writes its actor's weights in half precision
(``policy.pt``: what acting needs) and a ``provenance.json`` (the command that trained it, commit, date, machine,
budget), and checks that the folder fits in 1 MB. The run is one of ``benchmarks/learning_routes.py``'s.

    python scripts/ship_any_route.py benchmarks/runs-routes/any-route-seed0
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import shutil
import subprocess
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
TARGET = ROOT / "src" / "covermove" / "learning" / "shipped" / "any-route"
LIMIT_BYTES = 2**20
COPIED = ("config.json", "scenario.toml", "references.json", "metrics.csv", "evaluation.json")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("run_dir", type=Path)
    args = parser.parse_args()
    from covermove.files import read_json
    from covermove.learning.config import TrainConfig
    from covermove.learning.runs import load_agent, read_config, save_policy

    source = args.run_dir
    config = read_config(source)
    if config.observation != "route":
        raise SystemExit(f"{source}: not a policy that reads the route (observation = {config.observation})")
    if TARGET.exists():
        shutil.rmtree(TARGET)
    TARGET.mkdir(parents=True)
    for name in COPIED:
        shutil.copy2(source / name, TARGET / name)
    agent, _ = load_agent(source)
    save_policy(agent, TARGET / "policy.pt")
    evaluation = read_json(source / "evaluation.json")
    commit = subprocess.run(["git", "rev-parse", "HEAD"], cwd=ROOT, capture_output=True, text=True).stdout.strip()
    minutes = round(float(evaluation.get("wall_seconds", 0.0)) / 60, 1)
    sizes = ",".join(map(str, config.team_sizes or ()))
    flags = {"learning_rate": "--lr", "hidden": "--hidden", "imitation_epochs": "--imitation-epochs",
             "imitation_phase": "--imitation-phase", "imitation_replay": "--imitation-replay",
             "route_batch": "--route-batch", "route_every": "--route-every",
             "imitation_samples": "--imitation-samples"}  # fmt: skip
    extra = "".join(
        f" {flag} {getattr(config, name):g}"
        for name, flag in flags.items()
        if getattr(config, name) != getattr(TrainConfig, name)
    )
    if config.imitation_lean:
        extra += " --imitation-lean on"
    if not config.zone_ends:
        extra += " --no-zone-ends"
    if config.adversary_pool != "mean+max":
        extra += f" --adversary-pool {config.adversary_pool}"
    provenance = {
        "command": f"covermove train {config.scenario} --policy shared --algo {config.algo} --robots {sizes} "
        f"--teacher {config.teacher} --seed {config.seed} --threads 1 --minutes {config.minutes:g}{extra}",
        "benchmark": "python benchmarks/learning_routes.py (benchmarks/results/learning_routes.md)",
        "shipped_by": "python scripts/ship_any_route.py " + str(source),
        "commit": commit,
        "date": time.strftime("%Y-%m-%d", time.gmtime()),
        "machine": f"{os.cpu_count()} cores, {platform.processor() or platform.machine()}",
        "train_minutes": minutes,
        "env_steps": evaluation.get("env_steps"),
        "held_out_mean_gap": evaluation.get("mean_gap"),
        "weights": "the actor's, in half precision (policy.pt)",
    }
    (TARGET / "provenance.json").write_text(json.dumps(provenance, indent=1) + "\n")
    size = sum(p.stat().st_size for p in TARGET.iterdir())
    if size > LIMIT_BYTES:
        raise SystemExit(f"{TARGET}: {size:,} bytes, more than {LIMIT_BYTES:,}")
    print(f"shipped {source} as {TARGET} ({size / 1024:.0f} KiB)")


if __name__ == "__main__":
    main()
