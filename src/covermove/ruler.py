"""One ruler: what every gap in covermove is measured against, and how such a gap is computed.

For a scenario (its team size included) and an adversary placement, the **reference** is the best crossing that
can be certified or computed in the time given (docs/model.md §6.8):

1. ``exact`` — the certified optimum over the speed lattice (the gap is then a gap to the optimum);
2. ``groups`` — the group planner, the exact optimum over plans in at most ``K`` groups: an upper bound on the
   optimum, equal to it whenever the optimum moves in few groups;
3. ``baseline`` — the paper's naive baseline, always available.

The choice is made up front from the solvers' own estimates (:meth:`covermove.methods.Method.estimate`), said in
one line, and recorded with every reference (:attr:`Reference.method`), so a gap always says what it is a gap to.
The comparison report (``covermove compare``), the reproduction's Table I, the trainer's evaluations and
``covermove evaluate`` all ask this module; no other module decides what a gap is measured against.

References are cached on disk (``$COVERMOVE_CACHE``, default ``~/.cache/covermove``) with their plan. An entry is
keyed by the scenario's whole content, the team size, the placement, the method with its options and the covermove
version, so an edited scenario or another release never reuses it. On every read its digest is checked and its
plan is replayed through the cost model: an entry that was edited or damaged is recomputed, and a cached cost is
always the cost of a real crossing.
"""

from __future__ import annotations

import hashlib
import json
import math
import os
import sys
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from covermove import checks
from covermove.errors import CovermoveError

if TYPE_CHECKING:
    from covermove.route.scenario import Scenario

CERTIFIED = "exact"
"""The method whose reference is the certified optimum."""
PREFERENCE = (CERTIFIED, "groups", "baseline")
"""The reference methods, best first."""
FLOOR_SECONDS = 30.0
"""References estimated to take less than this are always computed, whatever the budget."""
BUDGET_SHARE = 0.25
"""Otherwise they may take at most this share of a training budget."""
EVALUATE_SECONDS = 2400.0
"""``covermove evaluate`` weighs reference work against this budget (so it spends at most 10 minutes on it)."""
CACHE_FORMAT = 2
"""The layout of a cache entry (a key, a cost, the plan, a digest)."""

NAMES = {"exact": "the exact optimum", "groups": "the group planner", "baseline": "the baseline"}


# --------------------------------------------------------------------------- gaps


def gap(cost: float | None, reference: float | None) -> float | None:
    """How far ``cost`` is above the reference: ``(cost − reference)/|reference|``; ``None`` where either is missing
    (an unfinished episode has no cost) or the reference is 0."""
    if cost is None or reference is None or reference == 0:
        return None
    return (cost - reference) / abs(reference)


@dataclass(frozen=True)
class Reference:
    """The reference of one placement: the method that gave it and its crossing's cost."""

    method: str
    cost: float

    @property
    def certified(self) -> bool:
        """Whether the reference is the certified optimum."""
        return certifies(self.method)

    def gap(self, cost: float | None) -> float | None:
        """``cost``'s gap to this reference (:func:`gap`)."""
        return gap(cost, self.cost)

    def to_json(self) -> dict[str, Any]:
        return {"method": self.method, "cost": self.cost}

    @classmethod
    def from_json(cls, data: Any) -> Reference:
        """A reference read back (a run's ``references.json``); a malformed one is a one-line error."""
        if not isinstance(data, dict) or data.get("method") not in PREFERENCE or not checks.finite(data.get("cost")):
            raise CovermoveError(f"a reference is {{method: {', '.join(PREFERENCE)}, cost: a finite number}}")
        return cls(data["method"], float(data["cost"]))


def certifies(method: str) -> bool:
    """Whether a reference of ``method`` is the certified optimum."""
    return method == CERTIFIED


def describe(method: str) -> str:
    """How a gap measured against ``method`` reads: "the certified optimum" or "the baseline (not the optimum)"."""
    if method == "mixed":
        return "each team size's reference (not the optimum for every size)"
    return "the certified optimum" if certifies(method) else f"{NAMES.get(method, method)} (not the optimum)"


def summary_method(references: Sequence[Reference]) -> str:
    """The method of a set of references: the one they share, or ``"mixed"``."""
    methods = {r.method for r in references}
    return methods.pop() if len(methods) == 1 else "mixed"


# --------------------------------------------------------------------------- choosing and computing


def options(method: str, scenario: Scenario) -> dict[str, Any]:
    """The options every reference solve of ``method`` uses on ``scenario``: the lattice of
    :func:`lattice_levels`."""
    levels = lattice_levels(scenario)
    return {"speed_levels": levels} if levels is not None else {}


def estimate_seconds(method: str, scenario: Scenario) -> float | None:
    """The estimated wall time of one reference solve (``None``: the method refuses the size, or is missing). A
    method without an up-front estimate (the baseline: one dynamic programme over the shared position) counts as
    quick."""
    from covermove.methods import METHODS

    if method not in METHODS:
        return None
    try:
        work = METHODS[method].estimate(scenario, **options(method, scenario))
    except CovermoveError:  # ProblemTooLarge included: it refuses this size
        return None
    return 0.05 if work is None else float(work.seconds)


def choose(scenario: Scenario, placements: int | np.ndarray, budget_seconds: float | None) -> tuple[str, str]:
    """The reference method for the placements (their number, or the rows ``(P, m)``: those already in the cache
    cost nothing) on ``scenario``, and a sentence saying what was chosen and why."""
    allowed = FLOOR_SECONDS if budget_seconds is None else max(FLOOR_SECONDS, BUDGET_SHARE * budget_seconds)
    rows = None if isinstance(placements, int) else np.asarray(placements, dtype=np.float64)
    count = placements if rows is None else len(rows)
    skipped = []
    for method in PREFERENCE:
        seconds = estimate_seconds(method, scenario)
        if seconds is None:
            continue
        missing = count if rows is None else sum(_cached(scenario, method, z) is None for z in rows)
        total = seconds * missing
        if total <= allowed or method == PREFERENCE[-1]:
            cached = f", {count - missing} cached" if missing < count else ""
            note = f"{NAMES[method]} at {count} placement(s){cached}, about {duration(total)}"
            if skipped:
                note += f" ({'; '.join(skipped)})"
            return method, note
        skipped.append(f"{NAMES[method]} would take about {duration(total)}, more than {duration(allowed)}")
    raise CovermoveError(f"{scenario.name}: no reference method can measure {scenario.n_robots} robots")


def references(
    scenario: Scenario,
    placements: np.ndarray | Sequence[Sequence[float]],
    method: str = "auto",
    budget_seconds: float | None = None,
    progress: bool = False,
    log: Callable[[str], None] | None = None,
) -> list[Reference]:
    """The reference at every placement ``(P, m)`` on ``scenario`` (cached). ``method``: ``"auto"`` (the best
    that fits ``budget_seconds``, said through ``log``) or one of :data:`PREFERENCE`. A placement that the method
    refuses after all is measured by the baseline, and says so."""
    rows = np.asarray(placements, dtype=np.float64).reshape(-1, scenario.n_adversaries)
    if method == "auto":
        method, note = choose(scenario, rows, budget_seconds)
        if log is not None:
            log(f"references for {scenario.n_robots} robots: {note}")
    elif method not in PREFERENCE:
        raise CovermoveError(f"reference must be auto or one of {', '.join(PREFERENCE)}, got {checks.shown(method)}")
    out: list[Reference] = []
    bar = _bar(progress, len(rows), f"references ({NAMES[method]}, {scenario.n_robots} robots)")
    try:
        for z in rows:
            out.append(_reference(scenario, z, method, log))
            if bar is not None:
                bar.update(1)
    finally:
        if bar is not None:
            bar.close()
    return out


def reference(scenario: Scenario, placement: Sequence[float] | None = None, **kwargs: Any) -> Reference:
    """The reference of one placement (default: the scenario's reference placement); see :func:`references`."""
    z = scenario.reference_positions if placement is None else placement
    return references(scenario, [list(z)], **kwargs)[0]


def remember(result: Any, options_given: dict[str, Any] | None = None) -> None:
    """Put a solve (a :class:`~covermove.solvers.SolveResult`) of a reference method into the cache, so that the
    ruler does not solve it again; a solve made with other options than the ruler's (another lattice) is not a
    reference and is left out."""
    if result.method not in PREFERENCE or not result.finished:
        return
    if dict(options_given or {}) != options(result.method, result.scenario):
        return
    _store(result.scenario, result.method, result.adversary_positions, result)


def _reference(scenario: Scenario, z: np.ndarray, method: str, log: Callable[[str], None] | None) -> Reference:
    from covermove.solvers import solve

    cached = _cached(scenario, method, z)
    if cached is not None:
        return cached
    placement = [float(v) for v in z]
    try:
        result = solve(scenario, method, adversary_positions=placement, **options(method, scenario))
    except CovermoveError as exc:
        if method == PREFERENCE[-1]:
            raise
        if log is not None:
            log(f"{method} refused {placement}: {exc}; using the baseline there")
        return _reference(scenario, z, PREFERENCE[-1], log)
    if not result.finished:
        raise CovermoveError(f"{scenario.name}: {method} found no crossing at {placement} (docs/model.md §2.7)")
    _store(scenario, method, result.adversary_positions, result)
    return Reference(method, float(result.cost))


def lattice_levels(scenario: Scenario) -> int | None:
    """The speed lattice of the lattice references: ``None`` (the integer speeds) where ``vmax`` is an integer,
    else the fewest intervals ``K ≥ ⌈vmax⌉`` whose speed step ``vmax/K`` is a short decimal (so that positions on
    the lattice are exact after snapping, docs/model.md §2.2): ``K = 4`` for ``vmax = 2.5``."""
    vmax = float(scenario.max_speed)
    if vmax.is_integer():
        return None
    for levels in range(math.ceil(vmax), 100 * math.ceil(vmax)):
        step = vmax / levels * 1e6
        if abs(step - round(step)) < 1e-6:
            return levels
    return math.ceil(vmax)


# --------------------------------------------------------------------------- the cache


def cache_dir() -> Path:
    """Where references are cached: ``$COVERMOVE_CACHE/references`` (default ``~/.cache/covermove/references``)."""
    return Path(os.environ.get("COVERMOVE_CACHE") or Path.home() / ".cache" / "covermove") / "references"


def _key(scenario: Scenario, method: str, placement: Sequence[float]) -> dict[str, Any]:
    from covermove import __version__
    from covermove.route.scenario import dumps

    return {
        "covermove": __version__,
        "format": CACHE_FORMAT,
        "scenario": dumps(scenario.with_overrides(name="_")),
        "method": method,
        "options": options(method, scenario),
        "at": [float(v) for v in placement],
    }


def _path(key: dict[str, Any]) -> Path:
    return cache_dir() / f"{hashlib.sha256(_canonical(key).encode()).hexdigest()[:32]}.json"


def _canonical(data: Any) -> str:
    return json.dumps(data, sort_keys=True, separators=(",", ":"), allow_nan=False)


def _digest(body: dict[str, Any]) -> str:
    return hashlib.sha256(_canonical(body).encode()).hexdigest()


def _cached(scenario: Scenario, method: str, placement: Sequence[float]) -> Reference | None:
    """The cached reference, or ``None`` where there is none or the entry does not hold: another key, a digest
    that does not match, or a plan whose replay is not a crossing of the recorded cost."""
    from covermove.files import read_json

    key = _key(scenario, method, placement)
    try:
        entry = read_json(_path(key), limit=16 * 2**20)
    except CovermoveError:
        return None
    if not isinstance(entry, dict) or not isinstance(entry.get("body"), dict):
        return None
    body = entry["body"]
    if entry.get("digest") != _digest(body) or body.get("key") != key:
        return None
    try:
        cost = _replayed_cost(scenario, placement, body["speeds"], body["guards"])
    except (CovermoveError, KeyError, TypeError, ValueError):
        return None
    if cost is None or not checks.finite(body.get("cost")) or not np.isclose(cost, body["cost"], rtol=1e-9, atol=1e-9):
        return None
    return Reference(method, cost)


def _replayed_cost(scenario: Scenario, placement: Sequence[float], speeds: Any, guards: Any) -> float | None:
    """The team cost of a plan replayed through the cost model (``None`` if it is not a crossing)."""
    from covermove.route.trajectory import replay

    trajectory = replay(scenario, list(placement), speeds, guards)
    return float(trajectory.cost) if trajectory.finished else None


def _store(scenario: Scenario, method: str, placement: Sequence[float], result: Any) -> None:
    from covermove.files import write_text_atomic

    key = _key(scenario, method, placement)
    trajectory = result.trajectory
    body = {
        "key": key,
        "cost": float(result.cost),
        "speeds": np.asarray(trajectory.speeds, dtype=np.float64).tolist(),
        "guards": np.asarray(trajectory.guards, dtype=np.int64).tolist(),
    }
    try:
        write_text_atomic(_path(key), _canonical({"body": body, "digest": _digest(body)}) + "\n")
    except (OSError, ValueError):
        pass  # a cache that cannot be written only costs time


# --------------------------------------------------------------------------- wording


def duration(seconds: float) -> str:
    """A time estimate in words: seconds, minutes or hours."""
    if seconds < 90:
        return f"{seconds:.0f} s"
    if seconds < 5400:
        return f"{seconds / 60:.0f} min"
    return f"{seconds / 3600:.1f} h"


def _bar(enabled: bool, total: int, what: str) -> Any:
    if not enabled or total < 2:
        return None
    try:
        from tqdm import tqdm
    except ImportError:
        return None
    return tqdm(total=total, desc=what, unit="placement", file=sys.stderr, leave=False, mininterval=0.5)
