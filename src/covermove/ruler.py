"""What a learned team is measured against: the certified optimum at every evaluation placement, or — where that
would take too long for the team size — the best reference that fits (the group planner, then the baseline).

The choice is made up front from the solvers' own work estimates, said in one line, and recorded with every
reference (``method``), so a gap always says what it is a gap to. Computed references are cached on disk
(``$COVERMOVE_CACHE``, default ``~/.cache/covermove``), keyed by the scenario, team size, placement and method: a
second run on the same problem does not recompute them.
"""

from __future__ import annotations

import hashlib
import json
import math
import os
import sys
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from covermove.errors import CovermoveError
from covermove.route.scenario import Scenario, dumps

PREFERENCE = ("exact", "groups", "baseline")
"""Reference methods, best first: the certified optimum, the group planner (an upper bound, exact when the optimum
moves in few groups), the paper's baseline."""
FLOOR_SECONDS = 30.0
"""References estimated to take less than this are always computed, whatever the budget."""
BUDGET_SHARE = 0.25
"""Otherwise they may take at most this share of the training budget."""
EVALUATE_SECONDS = 2400.0
"""``covermove evaluate`` weighs reference work against this budget (so it spends at most 10 minutes on it)."""


def estimate_seconds(method: str, scenario: Scenario) -> float | None:
    """The estimated wall time of one reference solve (``None``: the method refuses the size, or is missing)."""
    from covermove.errors import ProblemTooLarge
    from covermove.solvers import METHODS

    if method not in METHODS:
        return None
    if method == "baseline":
        return 0.05
    try:
        if method == "exact":
            from covermove.solvers import exact

            size = exact.problem_size(scenario, lattice_levels(scenario) or int(scenario.max_speed))
            seconds = getattr(size, "seconds", None)
            if seconds is None:  # an older solver without its own estimate
                seconds = size.transitions * 2e-7
            limit = getattr(exact, "MAX_TRANSITIONS", float("inf"))
            return None if size.transitions > limit or size.memory_bytes > exact.MEMORY_LIMIT_BYTES else float(seconds)
        module = METHODS[method].load()
        estimate = getattr(module, "estimate_seconds", None)
        return None if estimate is None else float(estimate(scenario, 3, lattice_levels(scenario)))
    except (ProblemTooLarge, CovermoveError):
        return None


def choose_method(scenario: Scenario, placements: int | np.ndarray, budget_seconds: float | None) -> tuple[str, str]:
    """The reference method for the placements (their number, or the rows ``(P, m)``: those already in the cache
    cost nothing) on ``scenario``, and a sentence saying what was chosen."""
    allowed = FLOOR_SECONDS if budget_seconds is None else max(FLOOR_SECONDS, BUDGET_SHARE * budget_seconds)
    rows = None if isinstance(placements, int) else np.asarray(placements, dtype=np.float64)
    count = placements if rows is None else len(rows)
    skipped = []
    for method in PREFERENCE:
        seconds = estimate_seconds(method, scenario)
        if seconds is None:
            continue
        missing = (
            count if rows is None else sum(_cache_get(scenario, method, list(map(float, z))) is None for z in rows)
        )
        total = seconds * missing
        if total <= allowed or method == "baseline":
            cached = f", {count - missing} cached" if missing < count else ""
            note = f"{_method_name(method)} at {count} placement(s){cached}, about {_duration(total)}"
            if skipped:
                note += f" ({'; '.join(skipped)})"
            return method, note
        skipped.append(f"{_method_name(method)} would take about {_duration(total)}, more than {_duration(allowed)}")
    raise CovermoveError(f"{scenario.name}: no reference method can measure {scenario.n_robots} robots")


def compute(
    scenario: Scenario,
    rows: np.ndarray,
    method: str,
    progress: bool = False,
    log: Callable[[str], None] | None = None,
) -> list[dict[str, Any]]:
    """``{"method", "cost"}`` of ``method`` at every placement of ``rows`` (cached); a placement that the method
    refuses after all falls back to the baseline."""
    from covermove.solvers import solve

    out: list[dict[str, Any]] = []
    bar = _bar(progress, len(rows), f"references ({_method_name(method)}, {scenario.n_robots} robots)")
    try:
        for z in rows:
            placement = [float(v) for v in z]
            cached = _cache_get(scenario, method, placement)
            if cached is None:
                try:
                    cost = solve(scenario, method, adversary_positions=placement, **_options(method, scenario)).cost
                    cached = {"method": method, "cost": cost}
                except CovermoveError as exc:
                    if log is not None:
                        log(f"{method} refused {placement}: {exc}; using the baseline there")
                    options = _options("baseline", scenario)
                    fallback = solve(scenario, "baseline", adversary_positions=placement, **options)
                    cached = {"method": "baseline", "cost": fallback.cost}
                _cache_put(scenario, method, placement, cached)
            out.append(cached)
            if bar is not None:
                bar.update(1)
    finally:
        if bar is not None:
            bar.close()
    return out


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


def _options(method: str, scenario: Scenario) -> dict[str, Any]:
    levels = lattice_levels(scenario)
    return {"speed_levels": levels} if levels is not None and method in ("exact", "groups", "baseline") else {}


def describe(method: str) -> str:
    """How a gap measured against ``method`` reads: "the optimum" or "the baseline (not the optimum)"."""
    if method == "mixed":
        return "each team size's reference (not the optimum for every size)"
    return "the certified optimum" if method == "exact" else f"{_method_name(method)} (not the optimum)"


# --------------------------------------------------------------------------- the cache


def cache_dir() -> Path:
    return Path(os.environ.get("COVERMOVE_CACHE") or Path.home() / ".cache" / "covermove") / "references"


def _key(scenario: Scenario, method: str, placement: Sequence[float]) -> str:
    text = json.dumps({"scenario": dumps(scenario.with_overrides(name="_")), "method": method, "at": list(placement)})
    return hashlib.sha256(text.encode()).hexdigest()[:32]


def _cache_get(scenario: Scenario, method: str, placement: Sequence[float]) -> dict[str, Any] | None:
    try:
        data = json.loads((cache_dir() / f"{_key(scenario, method, placement)}.json").read_text())
    except (OSError, ValueError):
        return None
    valid = isinstance(data, dict) and data.get("method") in PREFERENCE and isinstance(data.get("cost"), int | float)
    return data if valid and np.isfinite(data["cost"]) else None


def _cache_put(scenario: Scenario, method: str, placement: Sequence[float], entry: dict[str, Any]) -> None:
    from covermove.files import write_text_atomic

    try:
        write_text_atomic(cache_dir() / f"{_key(scenario, method, placement)}.json", json.dumps(entry) + "\n")
    except OSError:
        pass  # a cache that cannot be written only costs time


# --------------------------------------------------------------------------- wording


def _method_name(method: str) -> str:
    return {"exact": "the exact optimum", "groups": "the group planner", "baseline": "the baseline"}.get(method, method)


def _duration(seconds: float) -> str:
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
