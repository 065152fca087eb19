"""Benchmark: one shared policy for any team size, measured against the certified optimum at every size.

Trains the runs of the protocol (each a ``covermove train`` run for a wall-clock budget, one torch thread, in its own
worker process), then evaluates every final deterministic policy at every placement of ``D``:

* team runs (the shared policy on a mixture of sizes): at every size 2 … 16 on M1 — against the exact optimum where
  it can be computed (n ≤ 5), beside the paper's baseline at every placement and the group planner (``groups``,
  K = 3) at the reference placement;
* ``n = 3`` runs of the shared and the centralised learner on M1, M2, M3: against the exact optimum;
* partial observation: the team runs trained and evaluated with ``--observe-radius R`` (one radius, or a mixture of
  radii evaluated at each), at n = 3, 4.

Writes ``benchmarks/results/learning_teams.md`` and the figures ``learning_teams.png`` (mean gap against the team
size) and ``learning_teams_radius.png`` (gap against the observation radius); ``--results NAME`` writes ``NAME.md``,
``NAME.png`` and ``NAME_radius.png`` there instead.

    python benchmarks/learning_teams.py                          # the protocol below (hours on 2 cores)
    python benchmarks/learning_teams.py --jobs M1:dppo:shared:2-4:1:5 --sizes 2-8   # a short look
    python benchmarks/learning_teams.py --report-only            # evaluate and write from the existing runs
    python benchmarks/learning_teams.py --jobs M1:dppo:shared:2-4:3:20:ae --results learning_teams_summed

A job is ``SCENARIO:ALGO:POLICY:SIZES:SEEDS:MINUTES[:RADIUS][:vn][:ae][:mean][:lrRATE]``:

- ``SIZES``: ``3``, ``2-4`` or ``2-4+6+8`` (the sizes 2, 3, 4, 6 and 8);
- ``RADIUS``: one, or a mixture such as ``20/10/5/inf``, evaluated at each of its radii;
- ``vn``: with ``--value-norm on``; ``ae``: with ``--critic-encoder actor`` (otherwise ``own``); ``mean``: with
  ``--teammates mean`` (otherwise ``mean+sum``); ``lr1e-3``: with ``--lr 1e-3``.

Runs already trained (a finished run folder under ``--out``) are not trained again.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import platform
import time
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from covermove.files import write_text_atomic

HERE = Path(__file__).resolve().parent
RESULTS_NAME = "learning_teams"
"""The results' file name (``.md``) and figures' stem (``.png``, ``_radius.png``) under ``results/``."""


def results_path(name: str, suffix: str) -> Path:
    """``results/NAME`` + ``suffix`` (``.md``, ``.png``, ``_radius.png``) beside this script."""
    return HERE / "results" / f"{name}{suffix}"


PROTOCOL = ",".join(
    [
        "M1:dppo:shared:2-4:3:20",
        "M1:hppo:shared:2-4:3:20",
        "M1:hppo:shared:3:3:10",
        "M2:hppo:shared:3:2:30",
        "M3:hppo:shared:3:2:30",
        "M1:hppo:central:3:3:10",
        "M2:hppo:central:3:2:30",
        "M3:hppo:central:3:2:30",
        "M1:dppo:shared:2-4:1:20:20",
        "M1:dppo:shared:2-4:1:20:10",
        "M1:dppo:shared:2-4:1:20:5",
        "M1:dppo:shared:2-4:1:20:20/10/5/inf",
        "M1:dppo:shared:2-4:1:20:20/10/5/inf:ae",
        "M1:dppo:shared:2-4:3:20:ae",
        "M1:hppo:shared:2-4:3:20:ae",
        "M1:hppo:shared:3:3:10:ae",
        "M1:hppo:shared:2-4:3:20:ae:lr1e-3",
        "M1:hppo:shared:3:3:10:ae:lr1e-3",
        "M2:hppo:shared:3:1:30:vn:ae",
        "M2:hppo:shared:3:2:30:vn:ae:lr1e-3",
        "M3:hppo:shared:3:1:30:vn:ae",
        "M3:hppo:shared:3:1:30:vn:ae:lr1e-3",
        "M1:hppo:central:3:3:10:lr1e-3",
        "M1:dppo:shared:5:1:20:ae",
        "M1:dppo:shared:8:1:20:ae",
        "M1:hppo:shared:3:1:10:ae:mean:lr1e-3",
        "M2:hppo:shared:3:2:30:vn:ae:mean:lr1e-3",
        "M3:hppo:shared:3:1:30:vn:ae:mean:lr1e-3",
        "M1:dppo:shared:5:2:20:ae:mean",
        "M1:dppo:shared:8:1:20:ae:mean",
        "M1:dppo:shared:2-8:3:20:ae",
        "M1:hppo:shared:2-8:1:20:ae",
        "M1:dppo:shared:2-4+8:2:20:ae",
    ]
)
EXACT_UP_TO = 5
"""Team sizes whose references are the certified optimum (the exact solver's reach on M1 in minutes)."""
ENCODER_WORDS = {"own": "critic's own encoder", "actor": "critic on the actor's encoder"}
"""The shared critic's encoder in a table's learner column."""
ACTOR_COLOURS = {"tab:blue": "tab:cyan", "tab:red": "tab:orange"}
"""The headline figure's colour of a D-PPO (blue) or H-PPO (red) run whose critic reads the actor's encoder."""
WIDER_COLOURS = {"dppo": ("tab:purple", "tab:green", "tab:pink"), "hppo": ("tab:brown", "tab:olive", "tab:gray")}
"""The headline figure's colours of the runs on the second, third, … mixture of team sizes (the line style tells
the critic's encoders apart)."""


@dataclass(frozen=True)
class Job:
    scenario: str
    algo: str
    policy: str
    sizes: tuple[int, ...]
    seed: int
    minutes: float
    radius: float | None
    evaluated_only: bool = False
    """A run trained without a radius, evaluated here with ``radius`` (zero-shot partial observation)."""
    value_norm: bool = False
    """Trained with value normalisation (``vn`` as the job's last field)."""
    critic_encoder: str = "own"
    """``actor``: the critic reads the actor's encoder (``ae`` as a last field)."""
    mixture: tuple[float | None, ...] = ()
    """The radii of a run trained on a mixture of them (``radius`` is then the one it is evaluated with)."""
    learning_rate: str | None = None
    """Adam's step size at the start, as the job spells it (``lr1e-3`` as a last field; ``None``: the default)."""
    teammates: str = "mean+sum"
    """How the shared policy reads its teammates (``mean`` as a last field: averaged only)."""

    @property
    def name(self) -> str:
        sizes = _sizes_text(self.sizes)
        radius = "" if self.radius is None or self.evaluated_only else f"-R{self.radius:g}"
        if self.mixture:
            radius = "-Rmix" + "+".join(_radius_text(r) for r in self.mixture)
        norm = ("-vn" if self.value_norm else "") + ("-ae" if self.critic_encoder == "actor" else "")
        norm += "-mean" if self.teammates == "mean" else ""
        norm += f"-lr{self.learning_rate}" if self.learning_rate else ""
        return f"{self.scenario}-{self.policy}-{self.algo}-n{sizes}{radius}{norm}-seed{self.seed}-{self.minutes:g}min"

    @property
    def result_key(self) -> str:
        """The key of this job's evaluation in the results: the run's name, with ``@R…`` for a run trained without
        a radius and evaluated with one."""
        return self.name + (f"@R{_radius_text(self.radius)}" if self.evaluated_only else "")

    @property
    def sight(self) -> str:
        """How the run was trained to see: ``full`` (every teammate), ``radius`` (the radius it is evaluated with)
        or ``mixture``."""
        if self.mixture:
            return "mixture"
        return "full" if self.radius is None or self.evaluated_only else "radius"


def _sizes_text(sizes: tuple[int, ...]) -> str:
    """Team sizes as runs of consecutive sizes joined by ``+``: ``(2, 3, 4, 6, 8)`` → ``2-4+6+8``."""
    spans: list[list[int]] = []
    for n in sizes:
        if spans and n == spans[-1][-1] + 1:
            spans[-1].append(n)
        else:
            spans.append([n])
    return "+".join(f"{s[0]}-{s[-1]}" if len(s) > 1 else str(s[0]) for s in spans)


def _radius_text(radius: float | None) -> str:
    return "inf" if radius is None else f"{radius:g}"


def parse_jobs(text: str) -> list[Job]:
    from covermove.learning.config import parse_team_sizes

    jobs = []
    for spec in text.split(","):
        parts = spec.split(":")
        flags, rate = set(), None
        while parts[-1] in ("vn", "ae", "mean") or parts[-1].startswith("lr"):
            flag = parts.pop()
            if flag.startswith("lr"):
                rate = flag[2:]
                float(rate)  # a number, or the job is refused
            flags.add(flag)
        norm = "vn" in flags
        scenario, algo, policy, sizes, seeds, minutes = parts[:6]
        radii = [None if r == "inf" else float(r) for r in parts[6].split("/")] if len(parts) > 6 else [None]
        mixture = tuple(radii) if len(radii) > 1 else ()
        parsed = parse_team_sizes(sizes.replace("+", ","))  # jobs are split on commas: 2-4+6+8 is {2, 3, 4, 6, 8}
        sizes_tuple = (parsed,) if isinstance(parsed, int) else parsed
        for seed in range(int(seeds)):
            job = Job(scenario, algo, policy, sizes_tuple, seed, float(minutes), radii[0], value_norm=norm)
            encoder = "actor" if "ae" in flags else "own"
            pool = "mean" if "mean" in flags else "mean+sum"
            jobs.append(
                dataclasses.replace(job, mixture=mixture, critic_encoder=encoder, learning_rate=rate, teammates=pool)
            )
    return list(dict.fromkeys(jobs))  # a run listed twice (2 seeds, then 1 of them again) is one run


def train_job(job: Job, out: str) -> str:
    """Train one run (in a worker process); a finished run is left as it is, an interrupted one resumed."""
    os.environ["OMP_NUM_THREADS"] = "1"
    from covermove.learning.config import TrainConfig
    from covermove.learning.trainer import Trainer

    run_dir = Path(out) / job.name
    sizes = job.sizes if len(job.sizes) > 1 else job.sizes[0]
    config = TrainConfig(
        scenario=job.scenario,
        algo=job.algo,
        policy=job.policy,
        n_robots=sizes,
        seed=job.seed,
        minutes=job.minutes,
        total_steps=10**12,
        observe_radius=job.mixture or job.radius,
        value_norm=job.value_norm,
        critic_encoder=job.critic_encoder,
        teammates=job.teammates if job.policy == "shared" else None,
        torch_threads=1,
        **({"learning_rate": float(job.learning_rate)} if job.learning_rate else {}),
    )
    resume = (run_dir / "checkpoint.pt").exists()
    trainer = Trainer(config, run_dir, resume=resume, log=lambda line: None)
    if resume and trainer.budget_spent():
        trainer.close()
        return str(run_dir)
    trainer.train(progress_bar=False)
    return str(run_dir)


def evaluate_run(run_dir: Path, sizes: list[int], radius: float | None = None) -> dict:
    """Every size's per-placement costs, references (exact ≤ EXACT_UP_TO), baseline and, at the reference placement
    beyond, the group planner; ``radius``: the observation radius (``inf``: every teammate; ``None``: the run's)."""
    import torch

    from covermove import ruler as references
    from covermove.learning import evaluation
    from covermove.learning.runs import load_agent
    from covermove.methods import METHODS

    torch.set_num_threads(2)
    agent, config = load_agent(run_dir)
    if radius is not None:
        agent.observe_radius = None if radius == float("inf") else radius
    out: dict[str, dict] = {}
    for n in sizes:
        scenario = agent.scenario.with_overrides(n_robots=n)
        if agent.accepts(scenario) is not None:
            continue
        rows = evaluation.placements(scenario, 256)
        rollout = evaluation.roll_out(agent, scenario, rows)
        baseline = references.references(scenario, rows, "baseline")
        exact = references.references(scenario, rows, "exact") if n <= EXACT_UP_TO else None
        reference = [list(map(float, scenario.reference_positions))]
        groups = None
        if n > EXACT_UP_TO and "groups" in METHODS:
            groups = references.references(scenario, np.array(reference), "groups")[0].cost
        ref_index = next(k for k, z in enumerate(rows.tolist()) if z == reference[0])
        cost = [float(c) if f else None for c, f in zip(rollout.cost, rollout.finished, strict=True)]
        out[str(n)] = {
            "placements": rows.tolist(),
            "cost": cost,
            "finished": int(rollout.finished.sum()),
            "baseline": [b.cost for b in baseline],
            "exact": None if exact is None else [e.cost for e in exact],
            "exact_method": None if exact is None else sorted({e.method for e in exact}),
            "groups_at_reference": groups,
            "reference_index": ref_index,
        }
    return {"run": str(run_dir), "config": config.to_json(), "sizes": out, "radius": radius}


def _gap(cost: float | None, best: float | None) -> float | None:
    return None if cost is None or best is None else (cost - best) / abs(best)


def size_summary(result: dict, n: int) -> dict | None:
    data = result["sizes"].get(str(n))
    if data is None:
        return None
    costs, k = data["cost"], data["reference_index"]
    summary: dict = {"finished": data["finished"], "placements": len(costs)}
    if data["exact"] is not None:
        gaps = [_gap(c, e) for c, e in zip(costs, data["exact"], strict=True)]
        summary["mean_gap"] = float(np.mean(gaps)) if all(g is not None for g in gaps) else None
        done = [g for g in gaps if g is not None]
        summary["mean_gap_finished"] = float(np.mean(done)) if done else None
        summary["gap_at_reference"] = gaps[k]
    below = [c is not None and c < b - 1e-9 for c, b in zip(costs, data["baseline"], strict=True)]
    summary["below_baseline"] = int(sum(below))
    summary["baseline_gap_mean"] = (
        float(np.mean([_gap(c, b) for c, b in zip(costs, data["baseline"], strict=True)]))
        if all(c is not None for c in costs)
        else None
    )
    if data["groups_at_reference"] is not None:
        summary["groups_gap_at_reference"] = _gap(costs[k], data["groups_at_reference"])
    return summary


def _pct(value: float | None) -> str:
    return "–" if value is None else f"{100 * value:+.2f} %"


def _mean_pct(values: list[float | None]) -> str:
    if not values or any(v is None for v in values):
        return f"{sum(v is None for v in values)} of {len(values)} unfinished" if values else "–"
    return f"{100 * np.mean(values):+.2f} %" + (f" ({', '.join(_pct(v) for v in values)})" if len(values) > 1 else "")


def report(jobs: list[Job], results: dict[str, dict], sizes: list[int], started: str, argv: str) -> str:
    from covermove.drawing.curves import read_metrics

    lines = [
        "## One shared policy for any team size",
        "",
        f"Report written {started}; {os.cpu_count()} cores ({platform.processor() or platform.machine()}). Each run "
        "trained in its own process with one torch thread, beside other runs (two at a time by default, "
        "`--workers`); its steps/s below is its own. "
        f"`python benchmarks/learning_teams.py {argv}`. Every number is the "
        "final deterministic policy at every placement of `D`. Gaps are against the certified optimum over integer "
        f"speeds where it was computed (n ≤ {EXACT_UP_TO}); beyond, the cost is compared with the paper's baseline "
        "at every placement and with the group planner (`groups`, K = 3, an upper bound on the optimum) at the "
        "reference placement.",
        "",
        "### Runs",
        "",
        "| run | minutes | env-steps | steps/s (with updates) | final mean gap over D (trained sizes) |",
        "|---|---|---|---|---|",
    ]
    for job in jobs:
        result = results.get(job.name)
        if result is None or job.evaluated_only:
            continue
        metrics = read_metrics(result["run"])
        steps, wall = metrics["env_steps"][-1], metrics["wall_seconds"][-1]
        summaries = {n: size_summary(result, n) for n in job.sizes}
        trained = {n: s for n, s in summaries.items() if s is not None}  # a radius run is evaluated at 3 and 4 only
        if all("mean_gap" in s for s in trained.values()):
            final = _mean_pct([s["mean_gap"] for s in trained.values()])
        else:  # sizes beyond the exact optimum's reach: how many finish, and the group planner at the reference
            final = "; ".join(
                f"n = {n}: {_pct(s['mean_gap'])}"
                if "mean_gap" in s
                else f"n = {n}: {s['finished']}/{s['placements']} finish, {_pct(s.get('groups_gap_at_reference'))} "
                "to the group planner at the reference"
                for n, s in trained.items()
            )
        lines.append(f"| {job.name} | {job.minutes:g} | {steps:,.0f} | {steps / wall:,.0f} | {final} |")
    # Team runs over sizes.
    groups: dict[Job, list[Job]] = {}  # the seeds of one setting
    for job in jobs:
        if job.name in results and not job.evaluated_only:
            groups.setdefault(dataclasses.replace(job, seed=0), []).append(job)
    for head, members in groups.items():
        if len(head.sizes) < 2 or head.radius is not None or head.mixture:
            continue
        trained = head.sizes
        learner = head.algo.upper().replace("PPO", "-PPO") + "".join(f", {v}" for v in _variant(head))
        lines += [
            "",
            f"### {head.scenario}, shared {learner}, trained on n ∈ {{{', '.join(map(str, trained))}}}, "
            f"{len(members)} seed(s) × {head.minutes:g} min",
            "",
            "| n | trained? | finished | mean gap over D (exact) | gap at reference (exact) | below baseline | "
            "gap to the group planner at reference |",
            "|---|---|---|---|---|---|---|",
        ]
        for n in sizes:
            per_seed = [size_summary(results[j.name], n) for j in members]
            if any(s is None for s in per_seed):
                continue
            finished = f"{sum(s['finished'] for s in per_seed)}/{sum(s['placements'] for s in per_seed)}"
            below = f"{sum(s['below_baseline'] for s in per_seed)}/{sum(s['placements'] for s in per_seed)}"
            mean_gap = _mean_pct([s.get("mean_gap") for s in per_seed]) if "mean_gap" in per_seed[0] else "–"
            ref_gap = (
                _mean_pct([s.get("gap_at_reference") for s in per_seed]) if "gap_at_reference" in per_seed[0] else "–"
            )
            groups_gap = (
                _mean_pct([s.get("groups_gap_at_reference") for s in per_seed])
                if "groups_gap_at_reference" in per_seed[0]
                else "–"
            )
            mark = "trained" if n in trained else "held out"
            lines.append(f"| {n} | {mark} | {finished} | {mean_gap} | {ref_gap} | {below} | {groups_gap} |")
    # n = 3, shared against central (where the jobs have such runs).
    single = []
    for head, members in groups.items():
        if head.sizes != (3,) or head.radius is not None or head.mixture:
            continue
        per_seed = [size_summary(results[j.name], 3) for j in members]
        name = f"{head.policy} {head.algo}" + "".join(f" ({v})" for v in _variant(head))
        at_reference = _mean_pct([s.get("gap_at_reference") for s in per_seed])
        mean_gap = _mean_pct([s.get("mean_gap") for s in per_seed])
        single.append(f"| {head.scenario} | {name} | {len(members)} × {head.minutes:g} | {at_reference} | {mean_gap} |")
    if single:
        lines += [
            "",
            "### n = 3: the shared policy beside the centralised learner",
            "",
            "| scenario | learner | seeds × minutes | gap at reference | mean gap over D |",
            "|---|---|---|---|---|",
            *single,
        ]
    # Partial observation: runs trained with a radius, and team runs trained without one evaluated with it; the
    # seeds of one setting in one row.
    radius_rows: dict[tuple, list[dict]] = {}
    limited = _radius_sizes(jobs)
    for job in jobs:
        if len(job.sizes) < 2 or job.scenario != "M1" or job.value_norm or job.learning_rate:
            continue
        if job.sight == "full" and not job.evaluated_only and job.sizes not in limited:
            continue
        key = job.result_key
        if key not in results:
            continue
        if job.sight == "mixture":
            trained_with = "mixture of " + ", ".join(_r(r) for r in job.mixture)
        else:
            trained_with = "∞" if job.sight == "full" else _r(job.radius)
        for n in (3, 4):
            s = size_summary(results[key], n)
            if s is not None:
                setting = (job.algo, job.radius, trained_with, n, job.critic_encoder, job.minutes, job.sizes)
                radius_rows.setdefault(setting, []).append(s)
    if any(setting[1] is not None or setting[2] != "∞" for setting in radius_rows):  # some robot saw within a radius
        lines += [
            "",
            "### Partial observation: each robot sees only the teammates within R",
            "",
            "| R at evaluation | R in training | n | learner | seeds × minutes | finished | mean gap over the "
            "finished placements |",
            "|---|---|---|---|---|---|---|",
        ]

        def order(row: tuple) -> tuple:  # by learner, radius (largest first), how it was trained, n, encoder, sizes
            algo, radius, trained_with, n, encoder, minutes, sizes = row[0]
            return algo, -(radius or 1e9), _trained_order(trained_with), n, ENCODER_WORDS[encoder], minutes, sizes

        for (algo, radius, trained_with, n, encoder, minutes, sizes), seeds in sorted(radius_rows.items(), key=order):
            learner = f"shared {algo} on {_sizes_text(sizes).replace('-', '–')} ({ENCODER_WORDS[encoder]})"
            finished = f"{sum(x['finished'] for x in seeds)}/{sum(x['placements'] for x in seeds)}"
            gaps = [x["mean_gap_finished"] for x in seeds if x["mean_gap_finished"] is not None]
            gap = _mean_pct(gaps)  # "–" where no seed finished a placement
            cells = [_r(radius), trained_with, str(n), learner, f"{len(seeds)} × {minutes:g}", finished, gap]
            lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def _variant(job: Job) -> list[str]:
    """What sets a run apart from the learner's defaults, in words: value normalisation, the shared critic's encoder
    and how the shared policy reads its teammates (each named either way: their defaults changed), a learning
    rate."""
    words = ["value normalisation"] if job.value_norm else []
    if job.policy == "shared":
        words.append("the " + ENCODER_WORDS[job.critic_encoder])
        words.append("teammates averaged only" if job.teammates == "mean" else "teammates averaged and summed")
    return words + ([f"lr {job.learning_rate}"] if job.learning_rate else [])


def _radius_sizes(jobs: list[Job]) -> set[tuple[int, ...]]:
    """The team sizes of the runs that saw within a radius (trained or only evaluated so): the partial-observation
    table and figure set full-sight runs beside them on those sizes only."""
    return {j.sizes for j in jobs if j.sight != "full" or j.evaluated_only}


def _r(value: float | None) -> str:
    return "∞" if value is None else f"{value:g}"


def _trained_order(text: str) -> tuple[int, float]:
    """Rows of the radius table: trained with full sight, then with one radius (largest first), then mixtures."""
    if text == "∞":
        return (0, 0.0)
    return (2, 0.0) if text.startswith("mixture") else (1, -float(text))


def _longest(jobs: list[Job]) -> list[Job]:
    """The runs of the longest budget among ``jobs``."""
    most = max(j.minutes for j in jobs)
    return [j for j in jobs if j.minutes == most]


def figures(jobs: list[Job], results: dict[str, dict], sizes: list[int], name: str = RESULTS_NAME) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from covermove.drawing.plots import save_figure

    fig, ax = plt.subplots(figsize=(10, 4.5), layout="constrained")
    styles = {"dppo": ("tab:blue", "o"), "hppo": ("tab:red", "s")}
    trained_sizes: set[int] = set()
    unfinished: list[str] = []
    team_runs = [
        j
        for j in jobs
        if j.name in results
        and len(j.sizes) > 1
        and j.radius is None
        and not j.evaluated_only
        and not j.value_norm
        and not j.mixture
        and not j.learning_rate
        and j.teammates == "mean+sum"
    ]
    mixtures = sorted({j.sizes for j in team_runs}, key=lambda t: (len(t), t))
    series = [(a, e, t) for t in mixtures for e in ("own", "actor") for a in styles]
    for algo, encoder, mixture in series:
        colour, marker = styles[algo]
        if encoder == "actor":
            colour = ACTOR_COLOURS[colour]
        if mixture != mixtures[0]:  # a wider mixture of team sizes than the first: a colour of its own
            palette = WIDER_COLOURS[algo]
            colour = palette[(mixtures.index(mixture) - 1) % len(palette)]
        members = [j for j in team_runs if j.algo == algo and j.critic_encoder == encoder and j.sizes == mixture]
        if not members:
            continue
        members = _longest(members)  # runs of different budgets are not averaged together
        if mixture == mixtures[0]:  # the shaded span; a wider mixture's sizes are in its label
            trained_sizes |= set(mixture)
        xs, ys, lows, highs, kinds = [], [], [], [], []
        for n in sizes:
            values = []
            kind = "exact"
            for job in members:
                s = size_summary(results[job.name], n)
                if s is None:
                    continue
                if "mean_gap" in s and s["mean_gap"] is not None:
                    values.append(s["mean_gap"])
                elif s.get("groups_gap_at_reference") is not None:
                    values.append(s["groups_gap_at_reference"])
                    kind = "groups"
            if not values and any(size_summary(results[job.name], n) is not None for job in members):
                unfinished.append(f"{n} ({algo.upper()[:1]}-PPO{', actor encoder' if encoder == 'actor' else ''})")
            if values:
                xs.append(n)
                ys.append(100 * np.mean(values))
                lows.append(100 * np.min(values))
                highs.append(100 * np.max(values))
                kinds.append(kind)
        ys_arr = np.array(ys)
        ax.plot(
            xs,
            ys,
            color=colour,
            lw=1.5,
            ls="-" if encoder == "own" else "--" if mixture == mixtures[0] else ":",
            label=f"shared {algo.upper()[:1]}-PPO trained on {_sizes_text(mixture).replace('-', '–')}, "
            f"{members[0].minutes:g} min, {len(members)} seed(s), {ENCODER_WORDS[encoder]}",
        )
        ax.fill_between(xs, lows, highs, color=colour, alpha=0.15, lw=0)
        for x, y, kind in zip(xs, ys_arr, kinds, strict=True):
            ax.plot(x, y, marker=marker, color=colour, mfc=colour if kind == "exact" else "white", ms=6)
    alone = [
        j
        for j in jobs
        if j.name in results
        and len(j.sizes) == 1
        and j.policy == "shared"
        and j.scenario == "M1"
        and j.radius is None
        and not j.value_norm
        and not j.mixture
        and not j.learning_rate
    ]
    for job in alone:
        s = size_summary(results[job.name], job.sizes[0])
        if s is not None:
            value = s.get("mean_gap") if s.get("mean_gap") is not None else s.get("groups_gap_at_reference")
            if value is not None:
                colour = styles.get(job.algo, ("black", ""))[0]
                if job.critic_encoder == "actor":  # the colour of the mixture's series with the same encoder
                    colour = ACTOR_COLOURS.get(colour, colour)
                star = "*" if job.teammates == "mean+sum" else "D"  # a diamond: teammates averaged only
                ax.plot(job.sizes[0], 100 * value, marker=star, color=colour, mec="black", ms=12 if star == "*" else 7,
                        ls="none")  # fmt: skip
            else:
                unfinished.append(f"{job.sizes[0]} ({job.algo.upper()[:1]}-PPO trained at that size alone)")
    legend_only = (  # marker, face, edge, label
        ("*", "grey", "black", "shared policy trained at that size alone (one star a seed)"),
        ("D", "grey", "black", "… with its teammates averaged only (--teammates mean)"),
        ("o", "grey", "grey", f"gap to the exact optimum (n ≤ {EXACT_UP_TO}), mean over D"),
        ("o", "white", "grey", "gap to the group planner (K = 3), reference placement"),
    )
    averaged = any(j.teammates == "mean" for j in alone)
    for marker, face, edge, label in legend_only:
        if (marker == "*" and not alone) or (marker == "D" and not averaged):
            continue  # the star and the diamond only where a size trained alone (with that encoder)
        ax.plot([], [], marker=marker, color="grey", mfc=face, mec=edge, ls="none", label=label)
    if trained_sizes:
        ax.axvspan(min(trained_sizes) - 0.5, max(trained_sizes) + 0.5, color="grey", alpha=0.12, lw=0)
        ax.text(np.mean(sorted(trained_sizes)), ax.get_ylim()[0], "trained sizes", ha="center", va="bottom", fontsize=8)
    if unfinished:
        ax.text(
            1.01,
            0.02,
            "the reference episode did not finish at\nn = " + ", ".join(unfinished),
            transform=ax.transAxes,
            fontsize=7,
            va="bottom",
        )
    ax.axhline(0, color="black", lw=0.8)
    ax.set_xlabel("team size n")
    ax.set_ylabel("gap (%)")
    ax.set_title("M1: one shared policy, every team size (held-out sizes zero-shot)")
    ax.legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.01, 1.0))
    save_figure(fig, results_path(name, ".png"))

    # The radius figure: a panel per critic encoder that has runs trained with a radius.
    radius_jobs = [
        j
        for j in jobs
        if j.result_key in results
        and len(j.sizes) > 1
        and j.algo == "dppo"
        and not j.value_norm
        and not j.learning_rate
        and j.teammates == "mean+sum"
    ]
    encoders = [e for e in ENCODER_WORDS if any(j.critic_encoder == e and j.sight != "full" for j in radius_jobs)]
    if not encoders:
        return
    fig, axes = plt.subplots(
        1, len(encoders), figsize=(6.5 * len(encoders), 4), sharey=True, squeeze=False, layout="constrained"
    )
    for ax, encoder in zip(axes[0], encoders, strict=True):
        _radius_panel(ax, [j for j in radius_jobs if j.critic_encoder == encoder], results)
        ax.set_title(ENCODER_WORDS[encoder], fontsize=9)
    axes[0][0].set_ylabel("mean gap over the finished placements (%)")
    fig.suptitle("M1, shared D-PPO trained on n = 2–4: teammates beyond R hidden", fontsize=10)
    save_figure(fig, results_path(name, "_radius.png"))


def _radius_panel(ax, radius_jobs: list[Job], results: dict[str, dict]) -> None:
    """Gap against the observation radius at evaluation, at n = 3 and 4, for runs trained with full sight (the
    longest budget), with that radius, or on a mixture of radii."""
    limited = _radius_sizes(radius_jobs)
    full_sight = [j for j in radius_jobs if j.sight == "full" and j.sizes in limited]
    kept = _longest(full_sight) if full_sight else []
    radius_jobs = [j for j in radius_jobs if j in kept or j.sight != "full"]
    order = sorted({j.radius for j in radius_jobs}, key=lambda r: -1e9 if r is None else -r)
    zero_shot_failed: set[int] = set()
    series = (("full", "-", "trained with R = ∞"), ("radius", "--", "trained with R"),
              ("mixture", ":", "trained on a mixture of R"))  # fmt: skip
    for n, colour in ((3, "tab:blue"), (4, "tab:green")):
        for sight, style, how in series:
            xs, ys, notes = [], [], []
            for x, radius in enumerate(order):
                members = [
                    j
                    for j in radius_jobs
                    if j.radius == radius and (j.sight == sight or (sight == "radius" and j.sight == "full"))
                ]
                summaries = [size_summary(results[j.result_key], n) for j in members]
                summaries = [s for s in summaries if s is not None and s.get("mean_gap_finished") is not None]
                if not summaries:
                    continue
                xs.append(x)
                ys.append(100 * np.mean([s["mean_gap_finished"] for s in summaries]))
                done = sum(s["finished"] for s in summaries)
                total = sum(s["placements"] for s in summaries)
                notes.append("" if done == total else f"{done}/{total} finish")
            if len(xs) < 2:
                if sight == "full" and any(j.evaluated_only and j.sight == "full" for j in radius_jobs):
                    zero_shot_failed.add(n)
                continue
            ax.plot(xs, ys, style, marker="o", color=colour, label=f"n = {n}, {how}")
            for x, y, note in zip(xs, ys, notes, strict=True):
                if note:
                    ax.annotate(note, (x, y), textcoords="offset points", xytext=(4, 4), fontsize=7, color=colour)
    ax.set_xticks(range(len(order)), ["∞" if r is None else f"{r:g}" for r in order])
    ax.set_xlabel("observation radius R at evaluation")
    if zero_shot_failed:
        ax.text(
            0.4,
            0.06,
            f"trained with R = ∞ and evaluated with a finite R:\nno placement finished "
            f"(n = {', '.join(map(str, sorted(zero_shot_failed)))})",
            transform=ax.transAxes,
            fontsize=7,
        )
    ax.legend(fontsize=8)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--jobs", default=PROTOCOL)
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--out", type=Path, default=HERE / "runs-teams")
    parser.add_argument("--sizes", default="2-16", help="team sizes the team runs are evaluated at")
    parser.add_argument("--results", default=RESULTS_NAME, help="the results' name under results/ (.md, .png)")
    parser.add_argument("--report-only", action="store_true", help="evaluate and report the runs already trained")
    parser.add_argument(
        "--eval-radii",
        default="",
        help="radii at which the M1 team runs trained without one are also evaluated (n = 3, 4), comma-separated",
    )
    args = parser.parse_args()
    from covermove.learning.config import parse_team_sizes

    parsed = parse_team_sizes(args.sizes)
    sizes = [parsed] if isinstance(parsed, int) else list(parsed)
    jobs = parse_jobs(args.jobs)
    started = time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime())
    if not args.report_only:
        with ProcessPoolExecutor(max_workers=args.workers) as pool:
            for name in pool.map(train_job, jobs, [str(args.out)] * len(jobs)):
                print("trained", name, flush=True)
    results: dict[str, dict] = {}
    cache = args.out / "evaluations.json"
    stored = json.loads(cache.read_text()) if cache.exists() else {}
    extras: list[Job] = []
    for job in jobs:
        run_dir = args.out / job.name
        if not (run_dir / "model.pt").exists():
            continue
        key = f"{job.name}@{(run_dir / 'model.pt').stat().st_mtime_ns}"
        if key not in stored:
            evaluate_at = (
                sizes if len(job.sizes) > 1 and job.scenario == "M1" and job.sight == "full" else list(job.sizes)
            )
            if job.sight != "full":
                evaluate_at = [n for n in (3, 4) if n in sizes or n in job.sizes]
            stored[key] = evaluate_run(run_dir, evaluate_at, job.radius)
            write_text_atomic(cache, json.dumps(stored))
            print("evaluated", job.name, flush=True)
        results[job.name] = stored[key]
        # Other radii: a mixture run at the rest of its radii; an M1 team run trained with full sight at --eval-radii.
        other: list[float | None] = list(job.mixture[1:])
        plain = not job.value_norm and job.critic_encoder == "own"
        if len(job.sizes) > 1 and job.scenario == "M1" and job.sight == "full" and plain:
            other += [float(r) for r in filter(None, args.eval_radii.split(","))]
        for radius in other:
            extra = dataclasses.replace(job, radius=radius, evaluated_only=True)
            rkey = f"{key}@R{_radius_text(radius)}"
            if rkey not in stored:
                stored[rkey] = evaluate_run(run_dir, [3, 4], float("inf") if radius is None else radius)
                write_text_atomic(cache, json.dumps(stored))
                print("evaluated", job.name, "with R =", _radius_text(radius), flush=True)
            results[extra.result_key] = stored[rkey]
            extras.append(extra)
    argv = " ".join(
        f"--{k.replace('_', '-')} {v}"
        for k, v in (
            ("jobs", args.jobs),
            ("sizes", args.sizes),
            ("eval_radii", args.eval_radii),
            ("results", args.results),
        )
        if v != parser.get_default(k)
    )
    text = report(jobs + extras, results, sizes, started, argv)
    write_text_atomic(results_path(args.results, ".md"), text)
    print(text)
    figures(jobs + extras, results, sizes, args.results)


if __name__ == "__main__":
    main()
