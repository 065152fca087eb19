"""The teacher: the certified optimum — or, beyond its reach, the group planner — as a labeller of the joint states
a learner visits (docs/model.md §6.9).

For one scenario (its team size) and the training placements, the teacher holds per placement what the solvers
computed over every joint state of the speed lattice: the exact solver's value function and optimal joint speed
(the tables of :class:`~covermove.solvers.exact.ExactPolicy`), or the group planner's for every split of the team
(:func:`~covermove.solvers.groups.solve_splits`). :meth:`Teacher.label` gives, for a batch of states, every robot's
teacher speed (and its level on the lattice, D-PPO's class), its guard (the exact best guards of that step, by the
cost model) and the teacher's cost-to-go.

What a state is covered by:

* ``exact``: every state on the lattice. A position off the lattice (H-PPO's continuous speeds) is snapped to the
  nearest lattice point, and the label is the teacher's action there.
* ``groups``: every state whose robots (snapped) stand on at most ``K`` distinct cells. Its value is the best over
  the splits of the team and the ways the robots at each cell divide into that split's groups — what the group
  planner can do from there. A state on more than ``K`` cells is labelled at the nearest state on ``K`` cells:
  its sorted cells cut at their ``K − 1`` widest gaps, each run of robots moved to its median cell.

The tables are computed once per (scenario, placement, method, lattice) and cached on disk
(``$COVERMOVE_CACHE/teachers``), keyed by the scenario's whole content and the covermove version; a cached entry
whose arrays do not match their recorded digest is computed again.
"""

from __future__ import annotations

import hashlib
import io
import itertools
import json
import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from covermove.errors import CovermoveError
from covermove.route import cost
from covermove.route.scenario import Scenario

GROUPS = 3
"""The group planner's K when it teaches."""
FLOOR_SECONDS = 60.0
"""A teacher estimated to take less than this (all its placements) is always computed."""
BUDGET_SHARE = 0.25
"""Otherwise it may take at most this share of the training budget."""
CACHE_FORMAT = 1


@dataclass
class Labels:
    """The teacher's labels of a batch of states ``(B, …)``."""

    speeds: np.ndarray  # (B, n) float64: each robot's teacher speed (0 for a finished robot)
    levels: np.ndarray  # (B, n) int64: its level on the lattice {0, vmax/K, …, vmax}
    guards: np.ndarray  # (B, n) int64: the best guards of the step at those speeds (-1: none counts)
    covered: np.ndarray  # (B,) bool: the teacher has an answer for the state
    value: np.ndarray  # (B,) float64: the teacher's cost-to-go (NaN where not covered)


@dataclass
class _Tables:
    """One layout's solution at one placement: the exact solver's (one slot per robot) or one split's."""

    split: tuple[int, ...]
    layout: Any  # covermove.solvers.lattice.SlotLayout
    value: np.ndarray
    best: np.ndarray
    radix: np.ndarray


@dataclass
class _Placement:
    grid: Any  # covermove.solvers.lattice.PositionGrid
    tables: list[_Tables]


class Teacher:
    """Labels of joint states from the tables of one method (``exact`` or ``groups``) at every placement given."""

    def __init__(
        self, scenario: Scenario, method: str, placements: np.ndarray, levels: int, parts: dict[tuple, _Placement]
    ):
        self.scenario, self.method, self.levels = scenario, method, levels
        self.placements = np.asarray(placements, dtype=np.float64).reshape(-1, scenario.n_adversaries)
        self._parts = parts
        self._memo: dict[tuple, tuple[int, np.ndarray, int, float] | None] = {}

    # ------------------------------------------------------------------ building

    @classmethod
    def build(
        cls,
        scenario: Scenario,
        placements: np.ndarray,
        method: str,
        levels: int | None = None,
        log: Callable[[str], None] | None = None,
    ) -> Teacher:
        """The teacher of ``method`` (``exact`` or ``groups``) at every placement ``(P, m)``, from the cache where it
        holds a valid entry."""
        from covermove.solvers.lattice import check_levels

        if method not in ("exact", "groups"):
            raise CovermoveError(f"a teacher is exact or groups, got {method!r}")
        levels = check_levels(scenario, levels)
        rows = np.asarray(placements, dtype=np.float64).reshape(-1, scenario.n_adversaries)
        parts: dict[tuple, _Placement] = {}
        started = time.perf_counter()
        for z in rows:
            key = tuple(float(v) for v in z)
            if key not in parts:
                parts[key] = _placement(scenario, key, method, levels)
        if log is not None:
            log(f"teacher for {scenario.n_robots} robots: {_NAMES[method]} at {len(parts)} placement(s) in "
                f"{time.perf_counter() - started:.1f} s")  # fmt: skip
        return cls(scenario, method, rows, levels, parts)

    # ------------------------------------------------------------------ labels

    def label(self, robots: np.ndarray, adversaries: np.ndarray) -> Labels:
        """The teacher's labels of the states ``robots (B, n)``, ``adversaries (B, m)``; a state at a placement
        the teacher was not built for is not covered."""
        robots = np.asarray(robots, dtype=np.float64)
        adversaries = np.asarray(adversaries, dtype=np.float64)
        b, _ = robots.shape
        # Robots in order of position (index order among equals): robots that snap onto one cell take the slots
        # there in the order they really stand in, which the policy sees, not in the order of their indices.
        order = np.argsort(robots, axis=1, kind="stable")
        ordered = np.take_along_axis(robots, order, axis=1)
        target = ordered.copy()
        covered = np.zeros(b, dtype=bool)
        value = np.full(b, np.nan)
        keys = [tuple(row) for row in adversaries.tolist()]
        by_placement: dict[tuple, list[int]] = {}
        for k, key in enumerate(keys):
            by_placement.setdefault(key, []).append(k)
        for key, members in by_placement.items():
            part = self._parts.get(key)
            if part is None:
                continue
            rows = np.array(members)
            cells = _snap(part.grid.values, ordered[rows])
            if self.method == "exact":
                lv, val, ok = _exact_levels(part.tables[0], cells, self.levels)
            else:
                cells, lv, val, ok = self._group_levels(key, part, cells)
            # The teacher's next position from the state it labelled, and the speed that takes each robot there
            # from where it really is (the same speed on the lattice; off it, back onto it).
            target[rows] = part.grid.values[part.grid.next_index[cells, lv]]
            value[rows], covered[rows] = val, ok
        np.put_along_axis(target, order, target.copy(), axis=1)
        sc = self.scenario
        speeds = np.clip((target - robots) / sc.dt, 0.0, sc.max_speed)
        speeds = np.where(covered[:, None] & (robots < sc.route_length), speeds, 0.0)
        step = sc.max_speed / self.levels
        levels = np.clip(np.rint(speeds / step), 0, self.levels).astype(np.int64)
        # The exact best guards of the step, over every robot (a finished one at speed 0): the solvers' step cost.
        guards = cost.step(self.scenario, robots, speeds, adversaries, None).guards.astype(np.int64)
        return Labels(speeds, levels, guards, covered, value)

    def _group_levels(self, key: tuple, part: _Placement, cells: np.ndarray) -> tuple[np.ndarray, ...]:
        b, n = cells.shape
        levels = np.zeros((b, n), dtype=np.int64)
        value = np.full(b, np.nan)
        covered = np.zeros(b, dtype=bool)
        grouped = _grouped(cells, GROUPS)
        for row in range(b):
            state = tuple(sorted(grouped[row].tolist()))
            memo_key = (key, state)
            if memo_key not in self._memo:
                self._memo[memo_key] = _best_grouping(part, state)
            found = self._memo[memo_key]
            if found is None:
                continue
            index, slot_cells, rank, val = found
            tables = part.tables[index]
            joint = int(tables.best[rank])
            slot_levels = np.zeros(len(slot_cells), dtype=np.int64)
            if joint >= 0:
                _, order = tables.layout.rank(slot_cells)
                slot_levels[order] = (joint // tables.radix) % (self.levels + 1)
            levels[row] = _robot_levels(grouped[row], slot_cells, tables.split, slot_levels)
            value[row], covered[row] = val, True
        return grouped, levels, value, covered

    # ------------------------------------------------------------------ returns

    def returns(
        self,
        robots: np.ndarray,
        adversaries: np.ndarray,
        reward: Callable[[np.ndarray, np.ndarray, np.ndarray, np.ndarray], np.ndarray],
        gamma: float,
        steps: int | None = None,
    ) -> tuple[np.ndarray, np.ndarray]:
        """The discounted return ``Σ_t γ^t r_t`` of the teacher's own crossing from each state, with the learner's
        reward ``reward(cost, before, after, terminated)`` (the critic's target), and whether the teacher covered
        every state of it. ``steps`` caps the roll-out (default: the scenario's ``max_steps``)."""
        s = np.asarray(robots, dtype=np.float64).copy()
        z = np.asarray(adversaries, dtype=np.float64)
        total = np.zeros(len(s))
        discount = np.ones(len(s))
        live = np.any(s < self.scenario.route_length, axis=1)
        good = np.ones(len(s), dtype=bool)
        for _ in range(self.scenario.max_steps if steps is None else steps):
            if not live.any():
                break
            rows = np.flatnonzero(live)
            labels = self.label(s[rows], z[rows])
            good[rows] &= labels.covered
            out = cost.transition(self.scenario, s[rows], labels.speeds, z[rows], labels.guards)
            after = out.next_positions
            done = np.all(after >= self.scenario.route_length, axis=1)
            r = reward(out.risk + out.time_penalty, s[rows], after, done)
            total[rows] += discount[rows] * r
            discount[rows] *= gamma
            s[rows] = after
            live[rows] = ~done
        good &= ~live  # a crossing the cap cut short is no target
        return total, good


_NAMES = {"exact": "the exact optimum", "groups": f"the group planner (K = {GROUPS})"}


def teacher_method(
    scenario: Scenario, placements: np.ndarray, choice: str, budget_seconds: float | None, levels: int | None = None
) -> tuple[str | None, str]:
    """The teacher of a team size for ``choice`` (``auto``, ``exact``, ``groups``) at the placements ``(P, m)``,
    and a sentence saying why: ``auto`` takes the exact optimum where its estimated work for the placements not yet
    cached fits the time (a minute, or a quarter of the budget if that is more), else the group planner, else
    none."""
    from covermove.methods import METHODS
    from covermove.ruler import duration
    from covermove.solvers.lattice import check_levels

    rows = np.asarray(placements, dtype=np.float64).reshape(-1, scenario.n_adversaries)
    levels = check_levels(scenario, levels)
    allowed = FLOOR_SECONDS if budget_seconds is None else max(FLOOR_SECONDS, BUDGET_SHARE * budget_seconds)
    wanted = ("exact", "groups") if choice == "auto" else (choice,)
    unique = {tuple(float(v) for v in z) for z in rows}
    skipped = []
    for method in wanted:
        options = {"speed_levels": levels} | ({"groups": GROUPS} if method == "groups" else {})
        try:
            work = METHODS[method].estimate(scenario, **options)
        except CovermoveError as exc:
            if choice != "auto":
                raise CovermoveError(f"--teacher {choice}: {exc}") from None
            continue  # it refuses this team size
        missing = sum(not _path(_key(scenario, z, method, levels)).is_file() for z in unique)
        seconds = (work.seconds if work is not None else 1.0) * missing
        if choice != "auto" or seconds <= allowed:
            cached = f", {len(unique) - missing} cached" if missing < len(unique) else ""
            why = f" ({'; '.join(skipped)})" if skipped else ""
            return method, f"{_NAMES[method]} at {len(unique)} placement(s){cached}, about {duration(seconds)}{why}"
        skipped.append(f"{_NAMES[method]} would take about {duration(seconds)}, more than {duration(allowed)}")
    return None, "no teacher (" + ("; ".join(skipped) or "no solver takes this team size") + ")"


# --------------------------------------------------------------------------- tables and their cache


def _placement(scenario: Scenario, z: tuple[float, ...], method: str, levels: int) -> _Placement:
    from covermove.solvers.lattice import PositionGrid, SlotLayout

    grid = PositionGrid.build(scenario, levels)
    arrays = _cached(scenario, z, method, levels)
    if arrays is None:
        arrays = _solve(scenario, z, method, levels)
        _store(scenario, z, method, levels, arrays)
    tables = []
    for split, value, best in arrays:
        layout = SlotLayout.build(split, grid.size)
        radix = np.array([(levels + 1) ** (len(split) - 1 - k) for k in range(len(split))], dtype=np.int64)
        tables.append(_Tables(split, layout, value, best, radix))
    return _Placement(grid, tables)


def _solve(scenario: Scenario, z: tuple[float, ...], method: str, levels: int) -> list[tuple]:
    if method == "exact":
        from covermove.solvers.exact import solve_lattice

        solution = solve_lattice(scenario, z, levels)
        return [((1,) * scenario.n_robots, solution.value, solution.best_joint.astype(np.int64))]
    from covermove.solvers.groups import solve_splits

    return [(s.split, s.value, np.asarray(s.best, dtype=np.int64)) for s in solve_splits(scenario, z, GROUPS, levels)]


def _key(scenario: Scenario, z: tuple[float, ...], method: str, levels: int) -> dict[str, Any]:
    from covermove import __version__
    from covermove.route.scenario import dumps

    return {"covermove": __version__, "format": CACHE_FORMAT, "scenario": dumps(scenario.with_overrides(name="_")),
            "method": method, "levels": levels, "groups": GROUPS if method == "groups" else None,
            "at": [float(v) for v in z]}  # fmt: skip


def _path(key: dict[str, Any]) -> Any:
    from covermove.ruler import cache_dir

    name = hashlib.sha256(json.dumps(key, sort_keys=True).encode()).hexdigest()[:32]
    return cache_dir().parent / "teachers" / f"{name}.npz"


def _digest(arrays: list[tuple]) -> str:
    h = hashlib.sha256()
    for split, value, best in arrays:
        h.update(repr(tuple(split)).encode())
        h.update(np.ascontiguousarray(value, dtype=np.float64).tobytes())
        h.update(np.ascontiguousarray(best, dtype=np.int64).tobytes())
    return h.hexdigest()


def _cached(scenario: Scenario, z: tuple[float, ...], method: str, levels: int) -> list[tuple] | None:
    """The cached tables, or ``None``: missing, of another key, or with arrays that do not match their digest."""
    from covermove.files import read_bytes

    key = _key(scenario, z, method, levels)
    try:
        data = np.load(io.BytesIO(read_bytes(_path(key), limit=2**31)), allow_pickle=False)
        meta = json.loads(str(data["meta"]))
        if meta.get("key") != key:
            return None
        arrays = [(tuple(split), data[f"value{k}"], data[f"best{k}"]) for k, split in enumerate(meta["splits"])]
    except (CovermoveError, OSError, ValueError, KeyError, TypeError):
        return None
    return arrays if _digest(arrays) == meta.get("digest") else None


def _store(scenario: Scenario, z: tuple[float, ...], method: str, levels: int, arrays: list[tuple]) -> None:
    from covermove.files import write_bytes_atomic

    key = _key(scenario, z, method, levels)
    meta = {"key": key, "splits": [list(split) for split, _, _ in arrays], "digest": _digest(arrays)}
    buffer = io.BytesIO()
    named = {f"value{k}": v for k, (_, v, _) in enumerate(arrays)} | {
        f"best{k}": b for k, (_, _, b) in enumerate(arrays)
    }
    np.savez_compressed(buffer, meta=np.array(json.dumps(meta)), **named)
    try:
        write_bytes_atomic(_path(key), buffer.getvalue())
    except OSError:
        pass  # a cache that cannot be written only costs time


# --------------------------------------------------------------------------- lookups


def _snap(values: np.ndarray, positions: np.ndarray) -> np.ndarray:
    """The nearest lattice cell of every position."""
    idx = np.clip(np.searchsorted(values, positions), 1, len(values) - 1)
    lower = values[idx - 1]
    return np.where(np.abs(positions - lower) <= np.abs(values[idx] - positions), idx - 1, idx).astype(np.int64)


def _grouped(cells: np.ndarray, k: int) -> np.ndarray:
    """The nearest state on at most ``k`` cells: where robots stand on more, the sorted cells are cut at their
    ``k − 1`` widest gaps and every robot of a run moves to its run's median cell (unchanged where they stand on at
    most ``k`` cells already)."""
    order = np.argsort(cells, axis=1, kind="stable")
    sorted_cells = np.take_along_axis(cells, order, axis=1)
    n = cells.shape[1]
    distinct = 1 + (np.diff(sorted_cells, axis=1) > 0).sum(axis=1)
    out = cells.copy()
    for row in np.flatnonzero(distinct > k):
        gaps = np.diff(sorted_cells[row])
        cuts = np.sort(np.argsort(-gaps, kind="stable")[: k - 1]) + 1
        snapped = np.empty(n, dtype=np.int64)
        for lo, hi in itertools.pairwise([0, *cuts.tolist(), n]):
            snapped[lo:hi] = sorted_cells[row, (lo + hi - 1) // 2]
        out[row, order[row]] = snapped
    return out


def _exact_levels(tables: _Tables, cells: np.ndarray, levels: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The optimal speed level of every robot (one slot each), batched."""
    ranks, order = tables.layout.ranks(cells)
    joint = tables.best[ranks]
    sorted_levels = (np.maximum(joint, 0)[:, None] // tables.radix) % (levels + 1)
    out = np.empty_like(sorted_levels)
    np.put_along_axis(out, order, sorted_levels, axis=1)
    out[joint < 0] = 0
    return out, tables.value[ranks].astype(np.float64), np.isfinite(tables.value[ranks])


def _best_grouping(part: _Placement, state: tuple[int, ...]) -> tuple[int, np.ndarray, int, float] | None:
    """The lowest-value way the robots of ``state`` (sorted cells) stand in one split's groups: ``(table index, slot
    cells, rank, value)``, or ``None`` where no split covers the state."""
    cells, counts = np.unique(np.array(state), return_counts=True)
    best: tuple[int, np.ndarray, int, float] | None = None
    for index, tables in enumerate(part.tables):
        for slot_cells in _assignments(tables.split, cells, counts):
            rank, _ = tables.layout.rank(slot_cells)
            value = float(tables.value[rank])
            if math.isfinite(value) and (best is None or value < best[3] - 1e-12 * max(1.0, abs(value))):
                best = (index, slot_cells, rank, value)
    return best


def _assignments(split: tuple[int, ...], cells: np.ndarray, counts: np.ndarray) -> list[np.ndarray]:
    """Every way to put the groups of ``split`` (heaviest first) on the cells so that each cell holds its count
    (groups of equal size in non-decreasing cell order: they are interchangeable)."""
    if len(split) < len(cells):
        return []
    out: list[np.ndarray] = []
    left = counts.copy()
    chosen = np.zeros(len(split), dtype=np.int64)

    def place(k: int) -> None:
        if k == len(split):
            if not left.any():
                out.append(cells[chosen].copy())
            return
        first = chosen[k - 1] if k and split[k] == split[k - 1] else 0
        for c in range(first, len(cells)):
            if left[c] >= split[k]:
                left[c] -= split[k]
                chosen[k] = c
                place(k + 1)
                left[c] += split[k]

    place(0)
    return out


def _robot_levels(robot_cells: np.ndarray, slot_cells: np.ndarray, split: Sequence[int], slot_levels: np.ndarray):
    """Each robot's level: the robots on a cell take, in index order, the groups on that cell in slot order."""
    out = np.zeros(len(robot_cells), dtype=np.int64)
    for cell in np.unique(robot_cells):
        robots = np.flatnonzero(robot_cells == cell)
        speeds = list(
            itertools.chain.from_iterable([slot_levels[k]] * split[k] for k in np.flatnonzero(slot_cells == cell))
        )
        out[robots] = speeds
    return out
