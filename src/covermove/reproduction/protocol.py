"""What a reproduction runs: the paper's Table I rows, their settings, and the independent jobs they make.

A :class:`Protocol` is plain data (saved as ``protocol.json`` in the output folder, so a rerun resumes only the
same protocol). :func:`build_jobs` turns it into :class:`Job` s — one per solver run and one per training seed —
that can run in any order, in any process, on any machine.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import Any

from covermove import checks
from covermove.errors import CovermoveError
from covermove.reproduction.rows import ABLATIONS, BASE_LEARNER, LEARNERS, SOLVERS
from covermove.route.scenario import Scenario

PROTOCOL_FILE = "protocol.json"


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
    shipped_runs: bool = False
    """The learners' rows evaluate the trained runs shipped with covermove (made by ``scripts/ship_runs.py`` from
    this protocol's full settings) instead of training them; ``seeds`` of them. The ablation is still trained,
    beside an H-PPO run of the same budget."""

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
    seeds=1,
    train_minutes=0.5,
    minlp_time_limit=20.0,
    surrogate_budget=60,
    surrogate_time_limit=20.0,
    ablation_scenarios=("M2",),
    ablation_seeds=1,
    shipped_runs=True,
)
"""Everything in a few minutes on two cores: the learners' shipped runs evaluated (not retrained), short time
limits for the optimisers, and a short ablation trained here."""

FULL = Protocol(name="full")
"""The paper-scale protocol: 3 seeds × 30 minutes per learner, SCIP's 10-minute limit (hours on two cores)."""

PROTOCOLS = {"quick": QUICK, "full": FULL}


RESERVED_TRAIN_OPTIONS = ("scenario", "n_robots", "algo", "seed", "minutes", "total_steps")
"""Training settings the protocol sets itself (per row, seed and budget): not allowed in ``train_options``."""
MAX_TRAIN_STEPS = 10**15


_NAMES = checks.Check("a list of preset names or scenario files", lambda v: checks.several(checks.text(),
                      distinct=False, minimum=0).accept(v))  # fmt: skip
_MAYBE_MINUTES = checks.optional(checks.NUMBER)
FIELD_RULES: dict[str, checks.Check] = {
    "name": checks.text(),
    "scenarios": _NAMES,
    "n_robots": checks.optional(checks.POSITIVE_INTEGER),
    "seeds": checks.integer(),
    "train_minutes": _MAYBE_MINUTES,
    "train_steps": checks.integer(),
    "train_options": checks.Check("an object of training settings", lambda v: _object(v)),
    "minlp_time_limit": checks.NUMBER,
    "surrogate_budget": checks.integer(),
    "surrogate_time_limit": checks.NUMBER,
    "half_integer": checks.switch(),
    "ablation_scenarios": _NAMES,
    "ablation_seeds": checks.integer(),
    "shipped_runs": checks.switch(),
}
"""The JSON type of every :class:`Protocol` setting (``protocol.json``); :func:`check` then checks the ranges."""


def _object(value: Any) -> dict[str, Any]:
    if not isinstance(value, dict):
        raise checks.Rejected
    return value


def protocol_from_json(data: Any, source: str) -> Protocol:
    """The protocol a ``protocol.json`` holds, or a one-line error naming ``source``, the key and the rule."""
    if not isinstance(data, dict):
        raise CovermoveError(f"{source}: expected a JSON object of reproduction settings")
    names = [f.name for f in dataclasses.fields(Protocol)]
    assert set(names) == set(FIELD_RULES), "every Protocol field has its rule"
    for key in data:
        if key not in FIELD_RULES:
            raise CovermoveError(f"{source}: {key}: unknown setting (the settings: {', '.join(names)})")
    for key in names:
        if key not in data:
            raise CovermoveError(f"{source}: {key}: missing")
        problem = FIELD_RULES[key].problem(data[key])
        if problem is not None:
            raise CovermoveError(f"{source}: {key}: {problem}")
    values = {**data, "scenarios": tuple(data["scenarios"]), "ablation_scenarios": tuple(data["ablation_scenarios"])}
    try:
        return check(Protocol(**values))
    except CovermoveError as exc:
        raise CovermoveError(f"{source}: {exc}") from None


def check(protocol: Protocol) -> Protocol:
    """The protocol itself, or a one-line error naming the first bad setting."""
    p = protocol
    if not isinstance(p, Protocol):
        raise CovermoveError(f"a protocol is a Protocol or one of the names {', '.join(PROTOCOLS)}")
    for key, rule in FIELD_RULES.items():
        rule(getattr(p, key), key.replace("_", " "))
    if not p.scenarios:
        raise CovermoveError("reproduce needs at least one scenario")
    if "" in p.scenarios:
        raise CovermoveError("scenarios: an empty name; give preset names or scenario files")
    twice = _duplicate(p.scenarios)
    if twice is not None:
        raise CovermoveError(f"scenarios: {twice!r} is given twice (each scenario is one column of the table)")
    if not 1 <= p.seeds <= 100:
        raise CovermoveError(f"seeds must be an integer in 1..100, got {p.seeds!r}")
    if not 0 <= p.ablation_seeds <= 100:
        raise CovermoveError(f"ablation seeds must be an integer in 0..100, got {p.ablation_seeds!r}")
    if p.train_minutes is not None and not p.train_minutes > 0:
        raise CovermoveError(f"train minutes must be a positive number, got {p.train_minutes!r}")
    if not 1 <= p.train_steps <= MAX_TRAIN_STEPS:
        raise CovermoveError(f"train steps must be an integer in 1..{MAX_TRAIN_STEPS:.0e}, got {p.train_steps!r}")
    for name in ("minlp_time_limit", "surrogate_budget", "surrogate_time_limit"):
        if not getattr(p, name) > 0:
            raise CovermoveError(f"{name.replace('_', ' ')} must be positive, got {getattr(p, name)!r}")
    stray = [s for s in p.ablation_scenarios if s not in p.scenarios]
    if stray:
        raise CovermoveError(f"ablation scenario {stray[0]!r} is not one of the scenarios {', '.join(p.scenarios)}")
    twice = _duplicate(p.ablation_scenarios)
    if twice is not None:
        raise CovermoveError(f"ablation scenarios: {twice!r} is given twice")
    reserved = [key for key in p.train_options if key in RESERVED_TRAIN_OPTIONS]
    if reserved:
        raise CovermoveError(f"train options: {reserved[0]} is set by the protocol, not by train options")
    from covermove.learning.config import TrainConfig

    try:
        TrainConfig(**p.train_options)
    except TypeError as exc:  # an unknown setting
        raise CovermoveError(f"train options: {' '.join(str(exc).split())}") from None
    except CovermoveError as exc:
        raise CovermoveError(f"train options: {exc}") from None
    return p


def _duplicate(names: tuple[str, ...]) -> str | None:
    """The first scenario given twice: by name, or a file given by two paths."""
    from pathlib import Path

    seen: set[str] = set()
    for name in names:
        key = str(Path(name).resolve()) if name.endswith(".toml") else name
        if key in seen:
            return name
        seen.add(key)
    return None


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
    shipped: str | None = None  # a shipped run's name: the job evaluates it instead of training
    table: bool = True  # part of Table I (False: an ablation run only)
    estimate_seconds: float = 1.0  # for scheduling the longest jobs first

    def to_json(self) -> dict[str, Any]:
        return dataclasses.asdict(self)

    @classmethod
    def from_json(cls, data: dict[str, Any]) -> Job:
        return cls(**data)


def build_jobs(protocol: Protocol, scenarios: dict[str, tuple[str, Scenario]]) -> list[Job]:
    """Every job of ``protocol``, from Table I's rows (:mod:`covermove.reproduction.rows`); ``scenarios`` maps each
    of its scenarios to its column name (a file-safe stem) and the loaded scenario."""
    p = protocol
    jobs: list[Job] = []
    for scenario in p.scenarios:
        key, loaded = scenarios[scenario]
        for row in SOLVERS:
            options = row.options(p, loaded)
            if options is None:  # the row does not apply here
                continue
            assert row.method is not None
            job = Job(f"{key}-{row.stem}", row.label, scenario, key, p.n_robots, row.method, options,
                      estimate_seconds=row.estimate(p))  # fmt: skip
            jobs.append(job)
        for row in LEARNERS:
            for seed in range(p.seeds):
                job_id = f"{key}-{row.stem}-seed{seed}"
                if p.shipped_runs:
                    jobs.append(Job(job_id, row.label, scenario, key, p.n_robots, shipped=job_id, estimate_seconds=15))
                    continue
                settings = {**p.train_options, "algo": row.algo, "seed": seed}
                jobs.append(_train_job(p, scenario, key, row.label, job_id, settings, row.estimate(p)))
        if scenario in p.ablation_scenarios:
            if p.shipped_runs:  # the ablation's base, trained here for the same budget as the ablation
                for seed in range(p.ablation_seeds):
                    settings = {**p.train_options, "algo": BASE_LEARNER.algo, "seed": seed}
                    job_id = f"{key}-{BASE_LEARNER.stem}-here-seed{seed}"
                    job = _train_job(p, scenario, key, BASE_LEARNER.label, job_id, settings, BASE_LEARNER.estimate(p))
                    jobs.append(dataclasses.replace(job, table=False))
            for group in ABLATIONS:
                for seed in range(p.ablation_seeds):
                    settings = {**p.train_options, "algo": BASE_LEARNER.algo, "seed": seed, **group.changes}
                    job_id = f"{key}-{group.stem}-seed{seed}"
                    job = _train_job(p, scenario, key, group.label, job_id, settings, BASE_LEARNER.estimate(p))
                    jobs.append(dataclasses.replace(job, table=False))
    return jobs


def _train_job(
    p: Protocol, scenario: str, key: str, row: str, job_id: str, settings: dict[str, Any], seconds: float
) -> Job:
    train = {**settings, "minutes": p.train_minutes, "total_steps": p.train_steps}
    return Job(job_id, row, scenario, key, p.n_robots, train=train, estimate_seconds=seconds)
