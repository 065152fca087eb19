"""Benchmark: the taught learner (``covermove train --teacher``) against PPO from reward alone.

Trains the runs of the protocol (each a ``covermove train`` run for a wall-clock budget, one torch thread, in its own
worker process, two at a time), then evaluates every final deterministic policy at every placement of ``D``:

* against the certified optimum where it is computed (M1: n ≤ 5; M2, M3: n ≤ 4);
* against the group planner (``groups``, K = 3, an upper bound on the optimum) at every placement, at every size:
  the ratio cost ÷ planner and each placement where the policy is *below* the planner.

Every run computes its own teacher: each run's teacher cache is a folder of its own (the references, which are the
ruler's and not the learner's, are shared), so the teacher's computation is part of the run's budget.

Writes ``benchmarks/results/learning_teacher.md`` and the figures ``learning_teacher.png`` (gap against the team
size, taught and untaught), ``learning_teacher_curves.png`` (n = 3: gap against env-steps and wall-clock, with and
without the teacher) and ``learning_teacher_below.png`` (a crossing below the group planner, beside the planner's).

    python benchmarks/learning_teacher.py                                 # the protocol below (hours on 2 cores)
    python benchmarks/learning_teacher.py --jobs M1:dppo:3:1:3:taught     # a short look
    python benchmarks/learning_teacher.py --report-only                   # evaluate and write from the runs
    python benchmarks/learning_teacher.py --demo                          # make demo's live run, alone (4 min)

A job is ``SCENARIO:ALGO:SIZES:SEEDS:MINUTES:MODE[:vn][:lrRATE][:ieK][:mean][:capN][:ipF]``: ``SIZES`` as ``3``,
``2-8`` or ``2-4+8``; ``MODE`` is ``taught`` (``--teacher auto``: imitation, then PPO), ``imitation`` (imitation
alone for the whole budget: ``--imitation-phase 1``) or ``ppo`` (``--teacher none``, PPO from reward alone); ``vn``:
with ``--value-norm on``; ``lr1e-3``: with ``--lr 1e-3``; ``ie4``: with ``--imitation-epochs 4``; ``mean``: with
``--teammates mean``; ``cap7``: with ``--teammates-cap 7``; ``ip0.5``: with ``--imitation-phase 0.5``. Runs already
trained are not trained again; an interrupted one is resumed.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import platform
import shutil
import time
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from covermove.files import write_text_atomic

HERE = Path(__file__).resolve().parent
RESULTS = HERE / "results"
NAME = "learning_teacher"
PROTOCOL = ",".join(
    [
        "M1:dppo:2-8:3:20:taught:ie4:cap7:lr1e-3",
        "M1:hppo:2-8:3:20:taught:ie4:cap7:lr1e-3",
        "M1:dppo:2-8:3:20:taught",
        "M1:hppo:2-8:3:20:taught",
        "M1:dppo:2-8:3:20:ppo",
        "M1:hppo:2-8:3:20:ppo",
        "M1:dppo:2-8:3:20:imitation",
        "M1:hppo:2-8:3:20:imitation",
        "M1:dppo:3:3:10:taught",
        "M1:dppo:3:3:10:taught:ie8",
        "M1:dppo:3:3:10:ppo",
        "M2:dppo:2-4+8:3:30:taught:ie4:lr1e-3",
        "M3:dppo:2-4+8:3:30:taught:ie4:lr1e-3",
    ]
)
MODES = {"taught": "imitation, then PPO", "imitation": "imitation only", "ppo": "PPO only"}
EXACT_UP_TO = {"M1": 5}
"""The largest team whose references are the certified optimum (default 4: the exact solver's reach in minutes)."""
EVAL_SIZES = {"M1": list(range(2, 17))}
"""The team sizes a run is evaluated at (default: those it trained on, and 8)."""
SAMPLE_TARGET = 0.03
"""The sample-efficiency target: a mean gap over D of 3 % at n = 3."""


@dataclass(frozen=True)
class Job:
    scenario: str
    algo: str
    sizes: tuple[int, ...]
    seed: int
    minutes: float
    mode: str
    value_norm: bool = False
    learning_rate: str | None = None
    imitation_epochs: int = 1
    teammates: str | None = None  # None: the learner's default
    teammates_cap: int | None = None
    imitation_phase: float | None = None  # None: the learner's default

    @property
    def name(self) -> str:
        extra = ("-vn" if self.value_norm else "") + (f"-lr{self.learning_rate}" if self.learning_rate else "")
        extra += f"-ie{self.imitation_epochs}" if self.imitation_epochs != 1 else ""
        extra += "-mean" if self.teammates == "mean" else ""
        extra += f"-cap{self.teammates_cap}" if self.teammates_cap else ""
        extra += f"-ip{self.imitation_phase:g}" if self.imitation_phase is not None else ""
        sizes = sizes_text(self.sizes)
        return f"{self.scenario}-{self.algo}-n{sizes}-{self.mode}{extra}-seed{self.seed}-{self.minutes:g}min"

    @property
    def setting(self) -> Job:
        return dataclasses.replace(self, seed=0)

    @property
    def learner(self) -> str:
        words = [f"shared {self.algo[0].upper()}-PPO", MODES[self.mode]]
        words += ["value normalisation"] if self.value_norm else []
        words += [f"lr {self.learning_rate}"] if self.learning_rate else []
        words += [f"{self.imitation_epochs}× the imitation epochs"] if self.imitation_epochs != 1 else []
        words += ["teammates averaged only"] if self.teammates == "mean" else []
        words += [f"the teammates' sum capped at {self.teammates_cap}"] if self.teammates_cap else []
        phase = self.imitation_phase
        words += [f"imitation alone for {phase:.0%} of the budget"] if phase is not None else []
        return ", ".join(words)


def sizes_text(sizes: tuple[int, ...]) -> str:
    """``(2, 3, 4, 8)`` → ``2-4+8``."""
    spans: list[list[int]] = []
    for n in sizes:
        if spans and n == spans[-1][-1] + 1:
            spans[-1].append(n)
        else:
            spans.append([n])
    return "+".join(f"{s[0]}-{s[-1]}" if len(s) > 1 else str(s[0]) for s in spans)


def parse_jobs(text: str) -> list[Job]:
    from covermove.learning.config import parse_team_sizes

    jobs = []
    for spec in text.split(","):
        parts = spec.split(":")
        value_norm, rate, epochs, teammates, cap, phase = False, None, 1, None, None, None
        while parts and (parts[-1] in ("vn", "mean") or parts[-1].startswith(("lr", "ie", "cap", "ip"))):
            flag = parts.pop()
            if flag == "vn":
                value_norm = True
            elif flag.startswith("ip"):
                phase = float(flag[2:])
            elif flag.startswith("cap"):
                cap = int(flag[3:])
            elif flag == "mean":
                teammates = "mean"
            elif flag.startswith("ie"):
                epochs = int(flag[2:])
            else:
                rate = flag[2:]
                float(rate)
        if len(parts) != 6 or parts[5] not in MODES:
            raise SystemExit(f"--jobs: {spec!r} is not SCENARIO:ALGO:SIZES:SEEDS:MINUTES:{'|'.join(MODES)}")
        scenario, algo, sizes, seeds, minutes, mode = parts
        parsed = parse_team_sizes(sizes.replace("+", ","))
        team = (parsed,) if isinstance(parsed, int) else tuple(parsed)
        for seed in range(int(seeds)):
            jobs.append(
                Job(scenario, algo, team, seed, float(minutes), mode, value_norm, rate, epochs, teammates, cap, phase)
            )
    return list(dict.fromkeys(jobs))


# --------------------------------------------------------------------------- training


def train_job(job: Job, out: str) -> str:
    """Train one run in a worker process, its teacher in a cache of its own; a finished run is left as it is."""
    run_dir = Path(out) / job.name
    shared = Path(os.environ.get("COVERMOVE_CACHE", Path.home() / ".cache" / "covermove"))
    own = Path(out) / "caches" / job.name
    (shared / "references").mkdir(parents=True, exist_ok=True)
    own.mkdir(parents=True, exist_ok=True)
    if not (own / "references").exists():
        (own / "references").symlink_to(shared / "references", target_is_directory=True)
    os.environ["COVERMOVE_CACHE"] = str(own)
    os.environ["OMP_NUM_THREADS"] = "1"
    os.environ["NUMBA_NUM_THREADS"] = "1"  # one core per run, its teacher's solves included
    from covermove.learning.config import TrainConfig
    from covermove.learning.trainer import Trainer

    sizes = job.sizes if len(job.sizes) > 1 else job.sizes[0]
    phase = TrainConfig.imitation_phase if job.imitation_phase is None else job.imitation_phase
    config = TrainConfig(
        scenario=job.scenario,
        algo=job.algo,
        policy="shared",
        n_robots=sizes,
        seed=job.seed,
        minutes=job.minutes,
        total_steps=10**12,
        value_norm=job.value_norm,
        torch_threads=1,
        eval_every=2 if job.sizes == (3,) else 10,  # n = 3 alone: the sample-efficiency curve, finely
        teacher="none" if job.mode == "ppo" else "auto",
        imitation_phase=1.0 if job.mode == "imitation" else phase,
        **({"learning_rate": float(job.learning_rate)} if job.learning_rate else {}),
        imitation_epochs=job.imitation_epochs,
        teammates=job.teammates,
        teammates_cap=job.teammates_cap,
    )
    resume = (run_dir / "checkpoint.pt").exists()
    lines: list[str] = []
    trainer = Trainer(config, run_dir, resume=resume, log=lines.append)
    if resume and trainer.budget_spent():
        trainer.close()
        return str(run_dir)
    try:
        trainer.train(progress_bar=False)
    finally:
        log = run_dir / "train.log"
        old = log.read_text() if log.exists() else ""
        write_text_atomic(log, old + "".join(f"{line}\n" for line in lines))
        shutil.rmtree(own / "teachers", ignore_errors=True)  # its tables are large; the next run computes its own
    return str(run_dir)


# --------------------------------------------------------------------------- evaluation


def evaluate_run(run_dir: Path, sizes: list[int], exact_up_to: int) -> dict:
    """Every size's per-placement costs, the certified optimum (n ≤ exact_up_to) and the group planner."""
    import torch

    from covermove import ruler
    from covermove.learning import evaluation
    from covermove.learning.runs import load_agent

    torch.set_num_threads(2)
    agent, config = load_agent(run_dir)
    out: dict[str, dict] = {}
    for n in sizes:
        scenario = agent.scenario.with_overrides(n_robots=n)
        if agent.accepts(scenario) is not None:
            continue
        rows = evaluation.placements(scenario, 10**6)
        rollout = evaluation.roll_out(agent, scenario, rows)
        exact = [r.cost for r in ruler.references(scenario, rows, "exact")] if n <= exact_up_to else None
        groups = [r.cost for r in ruler.references(scenario, rows, "groups")]
        reference = [float(v) for v in scenario.reference_positions]
        out[str(n)] = {
            "placements": rows.tolist(),
            "cost": [float(c) if f else None for c, f in zip(rollout.cost, rollout.finished, strict=True)],
            "exact": exact,
            "groups": groups,
            "reference_index": next(k for k, z in enumerate(rows.tolist()) if z == reference),
        }
    return {"run": str(run_dir), "config": config.to_json(), "sizes": out}


def size_summary(result: dict, n: int) -> dict | None:
    """Finished placements, the mean gap to the optimum, the mean of cost ÷ the planner's, and below-planner count."""
    data = result["sizes"].get(str(n))
    if data is None:
        return None
    costs, k = data["cost"], data["reference_index"]
    done = [c is not None for c in costs]
    out: dict = {"finished": sum(done), "placements": len(costs)}
    if data["exact"] is not None and all(done):
        out["mean_gap"] = float(np.mean([(c - e) / abs(e) for c, e in zip(costs, data["exact"], strict=True)]))
    if all(done):
        out["ratio"] = float(np.mean([c / g for c, g in zip(costs, data["groups"], strict=True)]))
    out["ratio_at_reference"] = None if costs[k] is None else costs[k] / data["groups"][k]
    out["below"] = [
        (z, c, g) for z, c, g in zip(data["placements"], costs, data["groups"], strict=True)
        if c is not None and c < g - 1e-9
    ]  # fmt: skip
    return out


# --------------------------------------------------------------------------- the report


def _pct(value: float | None) -> str:
    return "–" if value is None else f"{100 * value:+.2f} %"


def _seeds(values: list[float | None], fmt=_pct) -> str:
    if not values:
        return "–"
    if any(v is None for v in values):
        return f"{sum(v is None for v in values)} of {len(values)} seeds not all finished"
    text = fmt(float(np.mean(values)))
    return text + (f" ({', '.join(fmt(v) for v in values)})" if len(values) > 1 else "")


def _ratio(value: float | None) -> str:
    return "–" if value is None else f"{value:.4f}"


def crossing_steps(run_dir: Path, target: float) -> tuple[float | None, float | None]:
    """The env-steps and wall-clock seconds at the first evaluation whose mean gap over D is ≤ ``target``."""
    from covermove.learning.runs import read_metrics

    metrics = read_metrics(run_dir)
    gaps = metrics["eval_mean_gap"]
    hit = np.flatnonzero(np.isfinite(gaps) & (gaps <= target))
    if not len(hit):
        return None, None
    return float(metrics["env_steps"][hit[0]]), float(metrics["wall_seconds"][hit[0]])


def teacher_seconds(run_dir: Path) -> float | None:
    """The seconds the run's teachers took (its log's ``teachers ready in … s``), summed over its sessions."""
    log = run_dir / "train.log"
    if not log.exists():
        return None
    found = [float(line.split("teachers ready in ")[1].split(" s")[0]) for line in log.read_text().splitlines()
             if "teachers ready in " in line]  # fmt: skip
    return sum(found) if found else None


def _group(jobs: list[Job], results: dict[str, dict]) -> dict[Job, list[Job]]:
    """The runs of each setting (a job with seed 0 stands for its setting), in protocol order."""
    settings: dict[Job, list[Job]] = {}
    for job in jobs:
        if job.name in results:
            settings.setdefault(job.setting, []).append(job)
    return settings


def at_other_budget(a: Job, b: Job) -> bool:
    """Whether ``a`` and ``b`` are one setting, whatever their budgets."""
    return dataclasses.replace(a, minutes=b.minutes) == b


def heading(head: Job, settings: dict[Job, list[Job]] | None = None) -> str:
    """A setting's section heading: stable across seeds and budgets, so that the docs can quote it; where
    ``settings`` has the same setting at an earlier listed budget, this one's budget is added."""
    text = f"{head.scenario}, {head.learner}, n = {sizes_text(head.sizes)}"
    earlier = next((h for h in settings or () if at_other_budget(h, head)), head)
    return text if earlier == head else f"{text}, {head.minutes:g} min"


def report(jobs: list[Job], results: dict[str, dict], started: str, argv: str, caption: str | None = None) -> str:
    from covermove.learning.runs import read_metrics

    lines = [
        "## Learning from the optimum: the taught shared policy",
        "",
        f"Report written {started}; {os.cpu_count()} cores ({platform.processor() or platform.machine()}). Each run "
        "trained in its own process with one torch thread, two runs at a time; its budget counts its teacher's "
        f"computation (a teacher cache of its own). `python benchmarks/learning_teacher.py {argv}`. Every number is "
        "the final deterministic policy at every placement of `D`: the gap to the certified optimum where it is "
        "computed, and cost ÷ the group planner's (`groups`, K = 3, an upper bound on the optimum) at every size.",
        "",
        "### Runs",
        "",
        "| run | minutes | teacher (s) | env-steps | steps/s |",
        "|---|---|---|---|---|",
    ]
    for job in jobs:
        if job.name not in results:
            continue
        metrics = read_metrics(results[job.name]["run"])
        steps, wall = metrics["env_steps"][-1], metrics["wall_seconds"][-1]
        taught = teacher_seconds(Path(results[job.name]["run"]))
        teacher = "–" if taught is None else f"{taught:.0f}"
        lines.append(f"| {job.name} | {job.minutes:g} | {teacher} | {steps:,.0f} | {steps / wall:,.0f} |")
    settings = _group(jobs, results)
    below_rows = []
    for head, members in settings.items():
        if head.sizes == (3,):
            continue  # the n = 3 ablation has a table of its own
        sizes = sorted({int(n) for j in members for n in results[j.name]["sizes"]})
        exact_up_to = EXACT_UP_TO.get(head.scenario, 4)
        lines += [
            "",
            f"### {heading(head, settings)}",
            "",
            f"{len(members)} seed(s) × {head.minutes:g} min; the mean over seeds, each seed in brackets.",
            "",
            "| n | trained? | finished | mean gap over D (optimum) | mean cost ÷ group planner over D | "
            "÷ planner at reference | placements below the planner |",
            "|---|---|---|---|---|---|---|",
        ]
        for n in sizes:
            per_seed = [size_summary(results[j.name], n) for j in members]
            if any(s is None for s in per_seed):
                continue
            finished = f"{sum(s['finished'] for s in per_seed)}/{sum(s['placements'] for s in per_seed)}"
            exact = _seeds([s.get("mean_gap") for s in per_seed]) if n <= exact_up_to else "–"
            ratio = _seeds([s.get("ratio") for s in per_seed], _ratio)
            at_ref = _seeds([s.get("ratio_at_reference") for s in per_seed], _ratio)
            below = sum(len(s["below"]) for s in per_seed)
            mark = "trained" if n in head.sizes else "held out"
            lines.append(f"| {n} | {mark} | {finished} | {exact} | {ratio} | {at_ref} | {below} |")
            for job, s in zip(members, per_seed, strict=True):
                below_rows += [(job.name, n, z, c, g) for z, c, g in s["below"] if n >= 6]
    lines += ["", "### Below the group planner", ""]
    if below_rows:
        lines += [
            "Every size n ≥ 6 and placement where a run's crossing costs less than the group planner's.",
            "",
            "| run | n | placement | cost | group planner | below by |",
            "|---|---|---|---|---|---|",
        ]
        lines += [
            f"| {r} | {n} | {z} | {c:.2f} | {g:.2f} | {100 * (g - c) / g:.2f} % |" for r, n, z, c, g in below_rows
        ]
    else:
        lines.append("No run crossed below the group planner at any size n ≥ 6 and placement.")
    if caption is not None:
        lines += ["", f"![The crossing furthest below the group planner]({NAME}_below.png)", "", f"*{caption}.*"]
    reached = steps_to_target(settings, results)
    lines += ablation(settings, results, reached)
    lines += targets(settings, results, reached)
    return "\n".join(lines) + "\n"


Hits = dict[Job, list[tuple[float | None, float | None]]]


def steps_to_target(settings: dict[Job, list[Job]], results: dict[str, dict]) -> Hits:
    """M1, n = 3: each setting's env-steps and seconds to its first evaluation ≤ ``SAMPLE_TARGET``, per seed."""
    return {
        head: [crossing_steps(Path(results[j.name]["run"]), SAMPLE_TARGET) for j in members]
        for head, members in settings.items()
        if head.sizes == (3,) and head.scenario == "M1"
    }


def taught_against_ppo(reached: Hits) -> list[tuple[Job, list[float], list[float | None]]]:
    """Each taught setting that reached the target in every seed, with its env-steps and PPO alone's (same
    algorithm; ``None`` for a seed that did not reach it)."""
    out = []
    for head, hits in reached.items():
        taught = [steps for steps, _ in hits]
        plain = next(([s for s, _ in h] for j, h in reached.items() if j.algo == head.algo and j.mode == "ppo"), None)
        if head.mode == "taught" and plain and None not in taught:
            out.append((head, taught, plain))
    return out


def ablation(settings: dict[Job, list[Job]], results: dict[str, dict], reached: Hits) -> list[str]:
    """M1, n = 3: PPO only, imitation only and imitation then PPO; env-steps and seconds to a 3 % mean gap."""
    from covermove.learning.runs import read_metrics

    alone = [(h, m) for h, m in settings.items() if h.sizes == (3,) and h.scenario == "M1"]
    if not alone:
        return []
    lines = [
        "",
        "### Ablation and sample efficiency: M1, n = 3",
        "",
        f"Env-steps and wall-clock seconds (the teacher's included) to the first evaluation with a mean gap over D "
        f"≤ {100 * SAMPLE_TARGET:g} %, per seed, and the final mean gap over D.",
        "",
        "| learner | seeds × minutes | env-steps to the target | seconds to it | final mean gap over D |",
        "|---|---|---|---|---|",
    ]
    for head, members in alone:
        hits = reached[head]
        steps = ", ".join("not reached" if s is None else f"{s:,.0f}" for s, _ in hits)
        walls = ", ".join("–" if w is None else f"{w:.0f}" for _, w in hits)
        final = _seeds([size_summary(results[j.name], 3).get("mean_gap") for j in members])
        lines.append(f"| {head.learner} | {len(members)} × {head.minutes:g} | {steps} | {walls} | {final} |")
    for head, taught, plain in taught_against_ppo(reached):
        name = f"{head.algo[0].upper()}-PPO"
        if None not in plain:
            lines += ["", f"{name}: PPO alone needed {np.mean(plain) / np.mean(taught):.1f}× the env-steps of the "
                      f"{head.learner} learner to the target (means over seeds)."]  # fmt: skip
        else:
            most = max(read_metrics(results[j.name]["run"])["env_steps"][-1] for h, m in alone
                       if h.algo == head.algo and h.mode == "ppo" for j in m)  # fmt: skip
            lines += ["", f"{name}: PPO alone did not reach the target in every seed within its budget (up to "
                      f"{most:,.0f} env-steps), at least {most / np.mean(taught):.1f}× the {head.learner} "
                      "learner's env-steps to it."]  # fmt: skip
    return lines


def below_at_reference(result: dict, n: int) -> bool:
    """Whether the run's crossing of ``n`` robots at the reference placement costs less than the planner's."""
    ratio = (size_summary(result, n) or {}).get("ratio_at_reference")
    return ratio is not None and ratio < 1 - 1e-12


def targets(settings: dict[Job, list[Job]], results: dict[str, dict], reached: Hits) -> list[str]:
    """The issue's targets, each with what the runs reached."""
    lines = ["", "### Targets", "", "| target | learner | reached? | measured |", "|---|---|---|---|"]

    def mean_over_seeds(members: list[Job], n: int, key: str) -> float | None:
        values = [(size_summary(results[j.name], n) or {}).get(key) for j in members]
        return None if any(v is None for v in values) else float(np.mean(values))

    for head, members in settings.items():
        if len(head.sizes) < 2:
            continue
        learner = heading(head, settings)
        if head.scenario == "M1":
            gaps = {n: mean_over_seeds(members, n, "mean_gap") for n in range(2, 6)}
            worst = max(gaps.items(), key=lambda kv: np.inf if kv[1] is None else kv[1])
            ok = all(v is not None and v <= 0.02 for v in gaps.values())
            lines.append(f"| mean gap over D ≤ 2 % at n = 2…5 | {learner} | {'yes' if ok else 'no'} | worst n = "
                         f"{worst[0]}: {_pct(worst[1])} |")  # fmt: skip
            finished = [
                (n, sum(size_summary(results[j.name], n)["finished"] for j in members),
                 sum(size_summary(results[j.name], n)["placements"] for j in members))
                for n in range(6, 17) if all(str(n) in results[j.name]["sizes"] for j in members)
            ]  # fmt: skip
            ok = bool(finished) and all(f == p for _, f, p in finished)
            short = ", ".join(f"n = {n}: {f}/{p}" for n, f, p in finished if f < p) or "all"
            lines.append(f"| every placement finishes at n = 6…16 | {learner} | {'yes' if ok else 'no'} | {short} |")
            ratios = {n: mean_over_seeds(members, n, "ratio") for n in (6, 8, 12, 16)}
            ok = all(v is not None and v <= 1.02 for v in ratios.values())
            text = ", ".join(f"{n}: {_ratio(v)}" for n, v in ratios.items())
            lines.append(f"| mean cost ÷ planner ≤ 1.02 at n = 6, 8, 12, 16 | {learner} | {'yes' if ok else 'no'} "
                         f"| {text} |")  # fmt: skip
            below = sorted({n for j in members for n in range(6, 17) if below_at_reference(results[j.name], n)})
            lines.append(f"| below the planner at the reference at some n ≥ 6 | {learner} | "
                         f"{'yes' if below else 'no'} | {', '.join(map(str, below)) or 'none'} |")  # fmt: skip
        else:
            gaps = {n: mean_over_seeds(members, n, "mean_gap") for n in (2, 3, 4)}
            ok = all(v is not None and v <= 0.03 for v in gaps.values())
            text = ", ".join(f"{n}: {_pct(v)}" for n, v in gaps.items())
            lines.append(f"| mean gap over D ≤ 3 % at n = 2, 3, 4 | {learner} | {'yes' if ok else 'no'} | {text} |")
            at_ref = mean_over_seeds(members, 8, "ratio_at_reference")
            ok = at_ref is not None and at_ref <= 1.03
            lines.append(f"| n = 8 within 3 % of the planner at the reference | {learner} | {'yes' if ok else 'no'} "
                         f"| {_ratio(at_ref)} |")  # fmt: skip
    for head, taught, plain in taught_against_ppo(reached):  # M1, n = 3: env-steps to a 3 % gap
        if None in plain:
            continue
        ratio = float(np.mean(plain) / np.mean(taught))
        lines.append(f"| ≥ 10× fewer env-steps than PPO alone to a 3 % mean gap at n = 3 | {heading(head, settings)} | "
                     f"{'yes' if ratio >= 10 else 'no'} | {ratio:.1f}× ({np.mean(taught):,.0f} against "
                     f"{np.mean(plain):,.0f}) |")  # fmt: skip
    return lines


# --------------------------------------------------------------------------- figures


def figures(jobs: list[Job], results: dict[str, dict], out: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from covermove.drawing.curves import plot_training_curves
    from covermove.drawing.plots import save_figure

    settings = _group(jobs, results)
    fig, ax = plt.subplots(figsize=(10, 6), layout="constrained")
    colours = {
        ("dppo", "taught"): "tab:blue",
        ("hppo", "taught"): "tab:red",
        ("dppo", "ppo"): "tab:cyan",
        ("hppo", "ppo"): "tab:orange",
        ("dppo", "imitation"): "tab:purple",
        ("hppo", "imitation"): "tab:brown",
    }
    for head, members in settings.items():
        if head.scenario != "M1" or len(head.sizes) < 2 or len(members) < 3:
            continue  # the settings of 3 seeds, each at its longest budget
        if any(at_other_budget(h, head) and h.minutes > head.minutes and len(m) >= 3 for h, m in settings.items()):
            continue
        xs, ys, lows, highs, marks = [], [], [], [], []
        for n in range(2, 17):
            summaries = [size_summary(results[j.name], n) for j in members]
            if any(s is None for s in summaries):
                continue
            exact = n <= EXACT_UP_TO["M1"]
            values = [s.get("mean_gap") if exact else (None if s.get("ratio") is None else s["ratio"] - 1.0)
                      for s in summaries]  # fmt: skip
            if any(v is None for v in values):
                continue
            xs.append(n)
            ys.append(100 * np.mean(values))
            lows.append(100 * min(values))
            highs.append(100 * max(values))
            marks.append(exact)
        colour = colours.get((head.algo, head.mode), "grey")
        if head.teammates_cap and head.learning_rate:  # the recommended recipe: a colour of its own
            colour = {"dppo": "darkgreen", "hppo": "darkmagenta"}[head.algo]
        elif head.teammates_cap:  # a variant of the encoder: a colour of its own
            colour = {"dppo": "tab:green", "hppo": "tab:pink"}[head.algo]
        elif head.teammates == "mean":
            colour = "tab:olive"
        style = "-" if head.mode == "taught" else "--" if head.mode == "ppo" else ":"
        ax.plot(xs, ys, color=colour, ls=style, lw=1.5,
                label=f"{head.learner}, trained on {sizes_text(head.sizes)}, {head.minutes:g} min, "
                f"{len(members)} seed(s)")  # fmt: skip
        ax.fill_between(xs, lows, highs, color=colour, alpha=0.12, lw=0)
        for x, y, exact in zip(xs, ys, marks, strict=True):
            ax.plot(x, y, "o", color=colour, mfc=colour if exact else "white", ms=5)
    for algo, colour in (("D", "tab:cyan"), ("H", "tab:orange")):
        untaught = reward_alone(algo)
        if untaught:
            xs, ys = zip(*untaught, strict=True)
            ax.plot(xs, ys, color=colour, ls="--", lw=1.5, marker=".",
                    label=f"shared {algo}-PPO, PPO only, trained on 2-8, 20 min ({UNTAUGHT}; n ≥ 6: at the reference "
                    "placement)")  # fmt: skip
    ax.plot([], [], "o", color="grey", label=f"gap to the certified optimum (n ≤ {EXACT_UP_TO['M1']}), mean over D")
    ax.plot([], [], "o", color="grey", mfc="white", label="cost ÷ group planner − 1 (n ≥ 6), mean over D")
    ax.axhline(0, color="black", lw=0.8)
    ax.set_yscale("symlog", linthresh=1.0)
    ax.set_xlabel("team size n")
    ax.set_ylabel("gap (%)")
    ax.set_title("M1: one shared policy for every team size, taught by the optimum and the group planner")
    fig.legend(*ax.get_legend_handles_labels(), fontsize=7, loc="outside lower center", ncol=2)
    save_figure(fig, out / f"{NAME}.png")
    plt.close(fig)

    alone = {h: m for h, m in settings.items() if h.sizes == (3,) and h.scenario == "M1" and h.algo == "dppo"}
    if alone:
        panels = []
        for x in ("env_steps", "wall_seconds"):
            groups = {_short(h.learner): [results[j.name]["run"] for j in m] for h, m in alone.items()}
            panels.append(plot_training_curves(groups, x, targets=[100 * SAMPLE_TARGET],
                                               title=f"M1, n = 3: gap against {x.replace('_', ' ')}"))  # fmt: skip
        for k, figure in enumerate(panels):
            save_figure(figure, out / f"{NAME}_curves{'' if k == 0 else '_wall'}.png")


def _short(learner: str) -> str:
    """A learner's name short enough for a legend."""
    return learner.replace("imitation, then PPO", "taught").replace("× the imitation epochs", "× epochs")


UNTAUGHT = "learning_teams_summed.md"
"""Today's shared learners on 2-8 robots, from reward alone (``benchmarks/learning_teams.py``), for the figure."""


def reward_alone(algo: str) -> list[tuple[int, float]]:
    """(n, gap %) of the untaught shared ``algo``-PPO trained on 2-8 robots of M1, read from its results file: the
    mean gap over D to the optimum (n ≤ 5) and the gap to the group planner at the reference placement (n ≥ 6)."""
    path = RESULTS / UNTAUGHT
    if not path.exists():
        return []
    lines = path.read_text().splitlines()
    title = f"### M1, shared {algo}-PPO, "
    start = next(
        (k for k, line in enumerate(lines) if line.startswith(title) and "{2, 3, 4, 5, 6, 7, 8}" in line), None
    )
    if start is None:
        return []
    points = []
    for line in lines[start + 1 :]:
        if line.startswith("#"):
            break
        cells = [c.strip() for c in line.strip("|").split("|")]
        if not cells[0].isdigit():
            continue
        value = cells[3] if int(cells[0]) <= 5 else cells[6]
        if value.endswith("%") or " % " in value:
            points.append((int(cells[0]), float(value.split(" %")[0])))
    return points


def below_figure(results: dict[str, dict], out: Path) -> str | None:
    """The taught run's crossing furthest below the group planner (at n ≥ 6), beside the planner's; the caption."""
    best = None
    for result in results.values():
        if result["config"].get("teacher", "none") == "none":
            continue
        for n_text in result["sizes"]:
            n = int(n_text)
            for z, c, g in size_summary(result, n)["below"]:
                if n >= 6 and (best is None or (g - c) / g > best[0]):
                    best = ((g - c) / g, result["run"], n, z, c, g)
    if best is None:
        return None
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from covermove.drawing.plots import plot_trajectory, save_figure
    from covermove.learning.runs import run_scenario
    from covermove.solvers import solve

    _, run, n, z, _, _ = best
    scenario = run_scenario(Path(run)).with_overrides(n_robots=n)
    learned = solve(scenario, f"policy:{run}", adversary_positions=z)
    planner = solve(scenario, "groups", adversary_positions=z)
    fig, axes = plt.subplots(1, 2, figsize=(13, 4.8), layout="constrained", sharey=True)
    for ax, result, name in ((axes[0], learned, "the taught policy"), (axes[1], planner, "the group planner")):
        plot_trajectory(scenario, result.trajectory, title=f"{name}: J = {result.cost:.2f}", ax=ax,
                        legend=ax is axes[1])  # fmt: skip
    where = " (the reference placement)" if [float(v) for v in scenario.reference_positions] == list(z) else ""
    noun = "adversary" if len(z) == 1 else "adversaries"
    fig.suptitle(f"{scenario.name}, {n} robots, {noun} at {z}{where}")
    save_figure(fig, out / f"{NAME}_below.png")
    plt.close(fig)
    return (
        f"{Path(run).name}, {n} robots at {z}{where}: the taught policy's crossing costs {learned.cost:.2f}, the "
        f"group planner's {planner.cost:.2f} ({100 * (planner.cost - learned.cost) / planner.cost:.2f} % below)"
    )


# --------------------------------------------------------------------------- make demo's live run


def demo() -> str:
    """Run ``make demo``'s live training command (read from the Makefile) with an empty cache, as on a fresh
    machine, and the same command with ``--teacher none``; the report of their evaluations."""
    import shlex
    import subprocess
    import tempfile

    from covermove.learning.runs import read_metrics

    makefile = (HERE.parent / "Makefile").read_text().splitlines()
    line = next(x for x in makefile if "covermove train" in x and "live-m1" in x).strip()
    words = shlex.split(line.replace("$(BIN)/covermove", "covermove"))[1:]
    untaught = list(words)
    untaught[untaught.index("--teacher") + 1] = "none"
    lines = [
        "## make demo: the live run",
        "",
        f"`covermove {' '.join(words)}` (the Makefile's line) and the same with `--teacher none`, each with an "
        f"empty cache as on a fresh machine, {time.strftime('%Y-%m-%d', time.gmtime())}, {os.cpu_count()} cores, "
        "one after the other, nothing else running. Each evaluation is the deterministic policy at every placement "
        "of D against the certified optimum.",
    ]
    binary = Path(os.sys.executable).parent / "covermove"
    for title, command in (("Taught by the exact optimum", words), ("PPO from reward alone", untaught)):
        with tempfile.TemporaryDirectory() as tmp:
            out = Path(tmp) / "live"
            command = list(command)
            command[command.index("--out") + 1] = str(out)
            env = {**os.environ, "COVERMOVE_CACHE": str(Path(tmp) / "cache")}
            begun = time.perf_counter()
            subprocess.run([str(binary), *command], env=env, check=True, capture_output=True)
            took = time.perf_counter() - begun
            metrics = read_metrics(out)
            evaluation = json.loads((out / "evaluation.json").read_text())
        lines += [
            "",
            f"### {title}",
            "",
            f"{took:.0f} s in all (set-up and references included), {metrics['env_steps'][-1]:,.0f} env-steps.",
            "",
            "| seconds | env-steps | finished | mean gap over D | worst gap |",
            "|---|---|---|---|---|",
        ]
        for k in np.flatnonzero(np.isfinite(metrics["eval_finished"])):
            gap, worst = metrics["eval_mean_gap"][k], metrics["eval_worst_gap"][k]
            shown_gap = "–" if np.isnan(gap) else f"{100 * gap:.2f} %"
            shown_worst = "–" if np.isnan(worst) else f"{100 * worst:.2f} %"
            lines.append(
                f"| {metrics['wall_seconds'][k]:.0f} | {metrics['env_steps'][k]:,.0f} | "
                f"{metrics['eval_finished'][k]:.0%} | {shown_gap} | {shown_worst} |"
            )
        gap = "–" if evaluation["mean_gap"] is None else f"{100 * evaluation['mean_gap']:.2f} %"
        worst = "–" if evaluation["worst_gap"] is None else f"{100 * evaluation['worst_gap']:.2f} %"
        lines += ["", f"Final: {evaluation['finished']}/{evaluation['placements']} finished, mean gap {gap}, "
                  f"worst {worst}."]  # fmt: skip
    return "\n".join(lines) + "\n"


# --------------------------------------------------------------------------- main


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--jobs", default=PROTOCOL)
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--out", type=Path, default=HERE / "runs-teacher")
    parser.add_argument("--report-only", action="store_true", help="evaluate and report the runs already trained")
    parser.add_argument("--demo", action="store_true", help="measure make demo's live run alone, and stop")
    args = parser.parse_args()
    if args.demo:
        text = demo()
        write_text_atomic(RESULTS / f"{NAME}_demo.md", text)
        print(text)
        return
    jobs = parse_jobs(args.jobs)
    started = time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime())
    if not args.report_only:
        with ProcessPoolExecutor(max_workers=args.workers) as pool:
            for name in pool.map(train_job, jobs, [str(args.out)] * len(jobs)):
                print("trained", name, flush=True)
    cache = args.out / "evaluations.json"
    stored = json.loads(cache.read_text()) if cache.exists() else {}
    results: dict[str, dict] = {}
    for job in jobs:
        run_dir = args.out / job.name
        if not (run_dir / "model.pt").exists():
            continue
        key = f"{job.name}@{(run_dir / 'model.pt').stat().st_mtime_ns}"
        if key not in stored:
            sizes = EVAL_SIZES.get(job.scenario, sorted({*job.sizes, 8}))
            stored[key] = evaluate_run(run_dir, sizes, EXACT_UP_TO.get(job.scenario, 4))
            write_text_atomic(cache, json.dumps(stored))
            print("evaluated", job.name, flush=True)
        results[job.name] = stored[key]
    argv = "" if args.jobs == PROTOCOL else f"--jobs {args.jobs}"
    caption = below_figure(results, RESULTS)
    text = report(jobs, results, started, argv, caption)
    write_text_atomic(RESULTS / f"{NAME}.md", text)
    print(text)
    figures(jobs, results, RESULTS)


if __name__ == "__main__":
    main()
