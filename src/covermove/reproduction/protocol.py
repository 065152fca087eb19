"""What a reproduction runs: the paper's Table I rows, their settings, and the independent jobs they make.

A :class:`Protocol` is plain data (saved as ``protocol.json`` in the output folder, so a rerun resumes only the
same protocol). :func:`build_jobs` turns it into :class:`Job` s — one per solver run and one per training seed —
that can run in any order, in any process, on any machine.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from typing import Any

from covermove.errors import CovermoveError
from covermove.scenario import Scenario

PAPER_TABLE: dict[str, dict[str, tuple[float, float | None] | None]] = {
    "D-PPO": {"M1": (-5.80, 0.2), "M2": (-8.63, 0.7), "M3": (-40.13, 8.5)},
    "H-PPO": {"M1": (-5.78, 0.0), "M2": (-8.22, 0.4), "M3": (-26.87, 2.0)},
    "baseline": {"M1": (-9.94, None), "M2": (-20.18, None), "M3": (-44.70, None)},
    "MINLP": {"M1": (-5.78, None), "M2": (-8.03, None), "M3": (-30.32, None)},  # BONMIN, stopped at 10 min
    "surrogate": {"M1": (-6.11, None), "M2": None, "M3": None},  # MATLAB surrogateopt: N/A beyond M1
}
"""The paper's Table I: mean reward (and its ± over seeds) on the paper's scale, −J/20, per row and preset."""

PAPER_SCALE = 20.0
"""The paper reports rewards −J/20 (its reshaped reward's scale, docs/model.md §6.2)."""

ROWS = ("baseline", "D-PPO", "H-PPO", "MINLP", "surrogate", "exact", "exact (half-integer)")
"""Table I's rows, in order; the exact rows are what the paper could not report."""

RULER = "exact"
"""The row every gap is measured against: the certified optimum over integer speeds."""


@dataclass(frozen=True)
class Protocol:
    """The settings of one reproduction (``quick`` and ``full`` are the two named ones)."""

    name: str
    scenarios: tuple[str, ...] = ("M1", "M2", "M3")
    n_robots: int | None = 3
    seeds: int = 3
    """Training seeds per learner and preset (the table reports mean ± std over them)."""
    train_minutes: float | None = 30.0
    """Wall-clock budget of one training run (``None``: steps only)."""
    train_steps: int = 10**12
    """Budget of one training run in env-steps (it stops at this or at ``train_minutes``)."""
    train_options: dict[str, Any] = field(default_factory=dict)
    """Further :class:`~covermove.learning.config.TrainConfig` fields for every run (e.g. ``num_envs``)."""
    minlp_time_limit: float = 600.0
    surrogate_budget: int = 500
    surrogate_time_limit: float = 600.0
    half_integer: bool = True
    """Also run the exact optimum over half-integer speeds (K = 2·vmax)."""
    ablation_scenarios: tuple[str, ...] = ("M1", "M2")
    """Presets of the ablation (the paper's Fig. 6): H-PPO without shaping and with the scalar encoding."""
    ablation_seeds: int = 2

    def to_json(self) -> dict[str, Any]:
        return dataclasses.asdict(self)

    def with_changes(self, **changes: Any) -> Protocol:
        """This protocol with some settings replaced (its ablation keeps only scenarios that remain)."""
        given = dict(changes)
        if "scenarios" in given:
            given["scenarios"] = tuple(given["scenarios"])
            given.setdefault("ablation_scenarios", tuple(s for s in self.ablation_scenarios if s in given["scenarios"]))
        return check(dataclasses.replace(self, **given))


QUICK = Protocol(
    name="quick",
    seeds=2,
    train_minutes=0.5,
    minlp_time_limit=20.0,
    surrogate_budget=60,
    surrogate_time_limit=20.0,
    ablation_scenarios=("M2",),
    ablation_seeds=1,
)
"""Everything in about ten minutes on two cores: short training, short time limits (a preview, not the table)."""

FULL = Protocol(name="full")
"""The paper-scale protocol: 3 seeds × 30 minutes per learner, SCIP's 10-minute limit (hours on two cores)."""

PROTOCOLS = {"quick": QUICK, "full": FULL}


def check(protocol: Protocol) -> Protocol:
    """The protocol itself, or a one-line error naming the first bad setting."""

    def positive(value: Any) -> bool:
        return isinstance(value, int | float) and not isinstance(value, bool) and math.isfinite(value) and value > 0

    p = protocol
    if not p.scenarios:
        raise CovermoveError("reproduce needs at least one scenario")
    if not (isinstance(p.seeds, int) and 1 <= p.seeds <= 100):
        raise CovermoveError(f"seeds must be an integer in 1..100, got {p.seeds!r}")
    if not (isinstance(p.ablation_seeds, int) and 0 <= p.ablation_seeds <= 100):
        raise CovermoveError(f"ablation seeds must be an integer in 0..100, got {p.ablation_seeds!r}")
    if p.train_minutes is not None and not positive(p.train_minutes):
        raise CovermoveError(f"train minutes must be a positive number, got {p.train_minutes!r}")
    for name in ("train_steps", "minlp_time_limit", "surrogate_budget", "surrogate_time_limit"):
        if not positive(getattr(p, name)):
            raise CovermoveError(f"{name.replace('_', ' ')} must be positive, got {getattr(p, name)!r}")
    stray = [s for s in p.ablation_scenarios if s not in p.scenarios]
    if stray:
        raise CovermoveError(f"ablation scenario {stray[0]!r} is not one of the scenarios {', '.join(p.scenarios)}")
    return p


@dataclass(frozen=True)
class Job:
    """One independent piece of a reproduction: a solver run, or one training seed and its evaluation."""

    id: str  # also the stem of its files
    row: str  # the Table I row (or the ablation group) it belongs to
    scenario: str  # a preset name or a scenario file
    scenario_key: str  # the column it is reported in (the stem of ``scenario``)
    n_robots: int | None
    method: str | None = None  # a solver job: the method spec and its options
    options: dict[str, Any] = field(default_factory=dict)
    train: dict[str, Any] | None = None  # a training job: TrainConfig fields
    table: bool = True  # part of Table I (False: an ablation run only)
    estimate_seconds: float = 1.0  # for scheduling the longest jobs first

    def to_json(self) -> dict[str, Any]:
        return dataclasses.asdict(self)

    @classmethod
    def from_json(cls, data: dict[str, Any]) -> Job:
        return cls(**data)


LEARNERS = {"D-PPO": "dppo", "H-PPO": "hppo"}
ABLATIONS = {"no shaping": {"shaping": False}, "scalar encoding": {"encoding": "scalar"}}


def build_jobs(protocol: Protocol, scenarios: dict[str, tuple[str, Scenario]]) -> list[Job]:
    """Every job of ``protocol``; ``scenarios`` maps each of its scenarios to its column name (a file-safe stem)
    and the loaded scenario."""
    p = protocol
    jobs: list[Job] = []
    for scenario in p.scenarios:
        key, loaded = scenarios[scenario]

        half = 2 * loaded.max_speed
        solvers: list[tuple[str, str, float, dict[str, Any]]] = [
            ("baseline", "baseline", 2.0, {}),
            ("exact", "exact", 5.0, {}),
            ("MINLP", "minlp", p.minlp_time_limit + 10, {"time_limit": p.minlp_time_limit}),
            ("surrogate", "surrogate", p.surrogate_time_limit + 5,
             {"budget": p.surrogate_budget, "time_limit": p.surrogate_time_limit}),
        ]  # fmt: skip
        if p.half_integer and float(half).is_integer():  # speeds 0, 0.5, 1, …, vmax
            solvers.insert(2, ("exact (half-integer)", "exact", 40.0, {"speed_levels": int(half)}))
        for row, method, estimate, options in solvers:
            slug = row.replace(" (half-integer)", "-half").replace(" ", "-")
            job = Job(f"{key}-{slug}", row, scenario, key, p.n_robots, method, options, estimate_seconds=estimate)
            jobs.append(job)
        train_seconds = 60 * p.train_minutes if p.train_minutes else 600.0
        for row, algo in LEARNERS.items():
            for seed in range(p.seeds):
                settings = {**p.train_options, "algo": algo, "seed": seed}
                jobs.append(_train_job(p, scenario, key, row, f"{key}-{algo}-seed{seed}", settings, train_seconds))
        if scenario in p.ablation_scenarios:
            for group, change in ABLATIONS.items():
                for seed in range(p.ablation_seeds):
                    settings = {**p.train_options, "algo": "hppo", "seed": seed, **change}
                    slug = group.replace(" ", "-")
                    job = _train_job(p, scenario, key, group, f"{key}-hppo-{slug}-seed{seed}", settings, train_seconds)
                    jobs.append(dataclasses.replace(job, table=False))
    return jobs


def _train_job(
    p: Protocol, scenario: str, key: str, row: str, job_id: str, settings: dict[str, Any], seconds: float
) -> Job:
    train = {**settings, "minutes": p.train_minutes, "total_steps": p.train_steps}
    return Job(job_id, row, scenario, key, p.n_robots, train=train, estimate_seconds=seconds + 20)
