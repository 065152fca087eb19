"""The speed lattice ``{0, vmax/K, …, vmax}``, the finite set of positions it reaches from the start, and what
the lattice solvers (``exact``, ``groups``) share: the sizes of their problems before any grid is built, and the
sweep of their compiled kernel (docs/model.md §3)."""

from __future__ import annotations

import math
import os
import time
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass

import numpy as np

from covermove.errors import CovermoveError, ProblemTooLarge
from covermove.route import cost
from covermove.route.scenario import Scenario

MEMORY_LIMIT_BYTES = 8 * 2**30
"""The lattice solvers' default refusal threshold for the estimated peak memory."""


def default_levels(scenario: Scenario) -> int:
    """``K = vmax`` (the integer speeds of D-PPO) when ``vmax`` is an integer."""
    if not float(scenario.max_speed).is_integer():
        raise CovermoveError(f"max_speed = {scenario.max_speed:g} is not an integer: give --speed-levels K")
    return int(scenario.max_speed)


def long_decimal_step(scenario: Scenario, levels: int | None) -> str | None:
    """Why a lattice plan may not replay exactly, or ``None``: a speed step ``max_speed·dt/K`` with more decimals
    than positions keep (docs/model.md §2.2) lets the rounded positions drift off the lattice — harmless mostly,
    but a robot that should reach ``L`` or a zone's edge can stop just short of it."""
    if levels is None:
        return None
    step = scenario.max_speed * scenario.dt / levels
    scaled = step * 10**cost.POSITION_DECIMALS
    if abs(scaled - round(scaled)) <= 1e-3:
        return None
    return (
        f"K = {levels} makes the speed step max_speed·dt/K = {step:.10g}, which has more than "
        f"{cost.POSITION_DECIMALS} decimals, so positions drift off the lattice; choose K so that max_speed·dt/K is "
        f"a short decimal (max_speed = {scenario.max_speed:g}, dt = {scenario.dt:g})"
    )


def check_levels(scenario: Scenario, levels: int | None) -> int:
    """The number of speed intervals ``K`` (speeds ``k·vmax/K``, ``k = 0..K``), validated."""
    if levels is None:
        return default_levels(scenario)
    from covermove.methods import SPEED_LEVELS

    return SPEED_LEVELS.check(levels)


@dataclass(frozen=True)
class PositionGrid:
    """Every position a robot can reach on the speed lattice, and where each speed level takes it.

    ``values`` are sorted; ``next_index[g, k]`` is the grid index after one step at speed ``speeds[k]`` from
    ``values[g]`` (clipped at ``L``; a robot at ``L`` stays). Robots that start apart may live on different
    cosets of the lattice; the grid is their union.
    """

    values: np.ndarray  # (G,)
    next_index: np.ndarray  # (G, K+1)
    speeds: np.ndarray  # (K+1,)
    start_index: np.ndarray  # (n,)

    @property
    def size(self) -> int:
        return len(self.values)

    @property
    def finish_index(self) -> int:
        return len(self.values) - 1

    @classmethod
    def build(cls, scenario: Scenario, levels: int) -> PositionGrid:
        if scenario.allow_reverse:
            raise CovermoveError("the lattice solvers plan forward speeds only: set allow_reverse = false")
        length = scenario.route_length
        step = scenario.max_speed * scenario.dt / levels
        cosets = sorted(set(scenario.start))
        points: dict[tuple[int, int], float] = {}
        for c, s0 in enumerate(cosets):
            count = int(np.ceil((length - s0) / step - 1e-9)) if s0 < length else 0
            for k in range(count):
                points[(c, k)] = float(cost.snap(s0 + k * step))  # as cost.move computes them
        keys = sorted(points, key=lambda key: points[key])
        values: list[float] = []
        index: dict[tuple[int, int], int] = {}
        for key in keys:
            value = points[key]
            if not values or abs(value - values[-1]) > 1e-9:
                values.append(value)
            index[key] = len(values) - 1
        finish = len(values)
        values.append(length)
        next_index = np.full((len(values), levels + 1), finish, dtype=np.int64)
        for (c, k), g in index.items():
            for lvl in range(levels + 1):
                next_index[g, lvl] = index.get((c, k + lvl), finish)
        start_index = np.array(
            [index[(cosets.index(s0), 0)] if s0 < length else finish for s0 in scenario.start], dtype=np.int64
        )
        speeds = np.arange(levels + 1) * (scenario.max_speed / levels)
        return cls(np.array(values), next_index, speeds, start_index)


# --------------------------------------------------------------------------- sizes, before any grid is built


def coset_counts(scenario: Scenario, step: float) -> list[float]:
    """Grid cells short of ``L`` per coset of the lattice (one coset per distinct start short of ``L``), for the
    speed step ``step = vmax·dt/K``; the grid has their sum plus one cell (``L``)."""
    return [
        max(0.0, math.ceil((scenario.route_length - s0) / step - 1e-9))
        for s0 in sorted(set(scenario.start))
        if s0 < scenario.route_length
    ]


def slot_choices(counts: list[float], levels: int) -> float:
    """The (cell, useful speed level) pairs a slot can take (docs/model.md §3.2), the goal cell's one included,
    for cosets of ``counts`` cells (:func:`coset_counts`): the kernel's transitions are the multisets of them."""
    k = levels
    pairs = sum(c * (k + 1) - (k + 1) * (k - 2) / 2 - 1 if c > k else c * (c + 3) / 2 for c in counts)
    return pairs + 1.0


def contest(scenario: Scenario, levels: int) -> tuple[float, float]:
    """At the reference placement: the share of the route where a robot could guard two or more adversaries, and
    the mean number of adversaries there (sampled on 512 points; it sizes the guard search in the estimates)."""
    lo = min(scenario.start) if scenario.start else 0.0
    points = np.linspace(lo, scenario.route_length, 512)
    _, zones = cost.risk_and_zones(scenario, points[None, :], np.array(scenario.reference_positions)[None, :])
    count = zones[0].sum(axis=-1)
    several = count >= 2
    share = float(several.mean()) * levels / (levels + 1)  # a robot at full speed guards no one
    return share, float(count[several].mean()) if several.any() else 1.0


def scientific(log10_value: float, digits: int = 3) -> str:
    """``10**log10_value`` printed without overflow (``3.4e+1200`` for huge values)."""
    if log10_value < 15:
        return f"{10.0**log10_value:.{digits}g}"
    exponent = math.floor(log10_value)
    return f"{10.0 ** (log10_value - exponent):.{digits}g}e+{exponent}"


def duration(seconds: float) -> str:
    """An estimated wall time in words: "under a second", "40 s", "3 min", "7 h", …, "2.1e+05 years"."""
    log10_seconds = math.log10(seconds) if 0 < seconds < math.inf else (-math.inf if seconds <= 0 else 400.0)
    if log10_seconds > 12:
        return f"{scientific(log10_seconds - math.log10(365 * 86400), 2)} years"
    seconds = 10.0**log10_seconds
    for unit, size in (("years", 365 * 86400), ("days", 86400), ("h", 3600), ("min", 60)):
        if seconds >= 2 * size:
            return f"{seconds / size:,.0f} {unit}"
    return f"{seconds:.0f} s" if seconds >= 1 else "under a second"


def threads() -> int:
    """The threads the compiled kernel uses (numba's default: the usable cores, or ``NUMBA_NUM_THREADS``)."""
    try:
        cores = len(os.sched_getaffinity(0))
    except AttributeError:  # pragma: no cover - not Linux
        cores = os.cpu_count() or 1
    configured = os.environ.get("NUMBA_NUM_THREADS", "")
    return max(1, min(cores, int(configured))) if configured.isdigit() and int(configured) > 0 else max(1, cores)


# --------------------------------------------------------------------------- joint states over the grid


def _comb_table(rows: int, cols: int) -> np.ndarray:
    """``table[x, i] = C(x, i)`` as int64 (Pascal's triangle; the callers keep every entry below 2**63)."""
    table = np.zeros((rows, cols), dtype=np.int64)
    table[:, 0] = 1
    for x in range(1, rows):
        table[x, 1:] = table[x - 1, 1:] + table[x - 1, :-1]
    return table


@dataclass(frozen=True)
class SlotLayout:
    """Joint states of ``S`` slots on a grid of ``G`` cells (docs/model.md §3.1).

    A slot carries ``weight`` robots that share its position and speed (1 for the exact solver, a group's size for
    the group planner). Slots of equal weight are interchangeable and form a *class*; a joint state is, per class,
    a multiset of cells. Slots are ordered by class, class 0 first (the heaviest); a state's rank is
    ``Σ_c stride_c · colex_c`` with class 0 least significant.
    """

    weights: tuple[int, ...]
    grid_size: int
    cls_start: np.ndarray  # (C,)
    cls_end: np.ndarray  # (C,)
    stride: np.ndarray  # (C,)
    count: np.ndarray  # (C,) multisets per class
    comb: np.ndarray  # (G + S, S + 2) binomials

    @classmethod
    def build(cls, weights: tuple[int, ...], grid_size: int) -> SlotLayout:
        if list(weights) != sorted(weights, reverse=True):
            raise ValueError("slot weights must be sorted, heaviest first")
        starts, ends = [], []
        for k, w in enumerate(weights):
            if not starts or weights[k - 1] != w:
                starts.append(k)
                ends.append(k)
            ends[-1] = k + 1
        n_slots = len(weights)
        comb = _comb_table(grid_size + n_slots, n_slots + 2)
        count = np.array([comb[grid_size + e - s - 1, e - s] for s, e in zip(starts, ends, strict=True)])
        stride = np.concatenate([[1], np.cumprod(count)[:-1]]).astype(np.int64)
        return cls(tuple(weights), grid_size, np.array(starts), np.array(ends), stride, count, comb)

    @property
    def n_states(self) -> int:
        return int(np.prod([int(c) for c in self.count]))

    @property
    def class_of(self) -> np.ndarray:
        out = np.empty(len(self.weights), dtype=np.int64)
        for c, (s, e) in enumerate(zip(self.cls_start, self.cls_end, strict=True)):
            out[s:e] = c
        return out

    def ranks(self, slot_cells: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """:meth:`rank` of many states at once: ``slot_cells (B, S)`` -> ranks ``(B,)`` (int64) and, per row, the
        slot permutation that sorts each class by cell ``(B, S)``."""
        cells = np.asarray(slot_cells, dtype=np.int64)
        rows = np.arange(len(cells))[:, None]
        order = np.broadcast_to(np.arange(cells.shape[1]), cells.shape).copy()
        ranks = np.zeros(len(cells), dtype=np.int64)
        for s, e, stride in zip(self.cls_start, self.cls_end, self.stride, strict=True):
            local = s + np.argsort(cells[:, s:e], axis=1, kind="stable")
            order[:, s:e] = local
            sorted_cells = cells[rows, local]
            offsets = np.arange(e - s)
            ranks += int(stride) * self.comb[sorted_cells + offsets, offsets + 1].sum(axis=1)
        return ranks, order

    def rank(self, slot_cells: np.ndarray) -> tuple[int, np.ndarray]:
        """Rank of the state with these slot cells, and the slot permutation that sorts each class by cell."""
        cells = np.asarray(slot_cells, dtype=np.int64)
        order = np.arange(len(cells))
        rank = 0
        for s, e, stride in zip(self.cls_start, self.cls_end, self.stride, strict=True):
            local = s + np.argsort(cells[s:e], kind="stable")
            order[s:e] = local
            sorted_cells = cells[local]
            rank += int(stride) * int(sum(int(self.comb[c + i, i + 1]) for i, c in enumerate(sorted_cells)))
        return rank, order


@dataclass(frozen=True)
class CostTables:
    """The cost model's ingredients per grid cell and speed level, for one adversary placement (never a second
    formula: :func:`covermove.route.cost.risk_and_zones`, :func:`~covermove.route.cost.guard_alpha` and
    :func:`~covermove.route.cost.guard_factors` build them)."""

    raw_t: np.ndarray  # (m, G) unguarded risk η·f_j at each cell
    factor_t: np.ndarray  # (m, G·(K+1)) guard factor at (cell, level): α inside the zone, 1 outside

    @classmethod
    def build(cls, scenario: Scenario, grid: PositionGrid, adversary_positions: tuple[float, ...]) -> CostTables:
        z = np.asarray(adversary_positions, dtype=np.float64)
        raw_table, zone_table = cost.risk_and_zones(scenario, grid.values[None, :], z[None, :])
        levels = len(grid.speeds)
        alpha = np.broadcast_to(cost.guard_alpha(scenario, grid.speeds), (grid.size, levels))
        factor = cost.guard_factors(zone_table[0][:, None, :], alpha)  # (G, K+1, m)
        return cls(
            np.ascontiguousarray(raw_table[0].T),
            np.ascontiguousarray(factor.reshape(-1, scenario.n_adversaries).T),
        )

    def targets(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Per (cell, level): how many adversaries a guard there weakens (factor < 1), which, and the factors."""
        m, kinds = self.factor_t.shape
        useful = self.factor_t < 1.0
        ntarg = useful.sum(axis=0).astype(np.int64)
        targ = np.zeros((kinds, max(1, m)), dtype=np.int64)
        tfac = np.ones((kinds, max(1, m)))
        for q in np.flatnonzero(ntarg):
            js = np.flatnonzero(useful[:, q])
            targ[q, : len(js)] = js
            tfac[q, : len(js)] = self.factor_t[js, q]
        return ntarg, targ, tfac


def useful_levels(grid: PositionGrid) -> np.ndarray:
    """The highest speed level worth trying at each cell (docs/model.md §3.2): at ``L`` only level 0; where
    several levels land on ``L``, only the lowest of them (the same next state with a stronger guard)."""
    finish = grid.finish_index
    levels = grid.next_index.shape[1] - 1
    out = np.full(grid.size, levels, dtype=np.int64)
    for g in range(grid.size):
        arrive = np.flatnonzero(grid.next_index[g] == finish)
        if g == finish:
            out[g] = 0
        elif arrive.size:
            out[g] = int(arrive[0])
    return out


def reduced_pairs(grid: PositionGrid) -> int:
    """Distinct (cell, speed level) pairs the kernel tries: a slot's choices."""
    return int((useful_levels(grid) + 1).sum())


TIE_TOLERANCE = 1e-12
"""Two totals within this relative distance are a tie: the lexicographically smaller joint speed wins (both
kernels of the exact solver use this rule, so floating-point noise never decides a tie)."""

CANDIDATE_LIMIT = 1 << 16
"""Guard-product vectors one depth of the kernel's guard search may hold."""


def candidate_bound(weights: tuple[int, ...], max_targets: int) -> int:
    """How many guard-product vectors the slots other than slot 0 can produce (before duplicates are dropped)."""
    bound = 1
    if max_targets >= 2:
        for w in weights[1:]:
            bound *= math.comb(w + max_targets - 1, max_targets - 1)
    return bound


CALL_SECONDS = 0.2
"""The wall time one call of the compiled sweep aims at. Numba code cannot be interrupted and Python's signal
handlers run between calls, so a long solve stops on Ctrl-C within about this."""
PARALLEL_SECONDS = 0.02
"""A stage whose work on one thread is estimated below this runs on one thread: a parallel launch costs more than
it saves (on a loaded machine, milliseconds each)."""
FIRST_CALL_STATES = 1024
"""The first call's states (near the goal, where states are cheapest), swept on one thread to measure the rate."""


class Pacer:
    """Sizes the calls of a sweep from the wall time per state that the last call took: each call about
    :data:`CALL_SECONDS`, growing at most fourfold from one call to the next; stages too small to gain from
    threads on one thread. The partition never changes a result: every state is evaluated alike."""

    def __init__(self) -> None:
        self.threads = threads()
        self.last_states = 0
        self.per_state = 0.0  # wall seconds per state in the last call

    def states(self) -> int:
        """How many states the next call sweeps."""
        if self.last_states == 0:
            return FIRST_CALL_STATES
        target = CALL_SECONDS / max(self.per_state, 1e-12)
        return max(FIRST_CALL_STATES, int(min(target, 4.0 * self.last_states)))

    def serial_below(self) -> int:
        """Stages with fewer states than this run on one thread (all of them in the first call)."""
        if self.last_states == 0:
            return 2**62
        return max(256, int(min(2.0**62, PARALLEL_SECONDS / max(self.per_state * self.threads, 1e-12))))

    @contextmanager
    def timing(self, states: int) -> Iterator[None]:
        """Time one call of ``states`` states."""
        start = time.perf_counter()
        yield
        self.last_states, self.per_state = states, (time.perf_counter() - start) / max(1, states)


@dataclass
class SweepModel:
    """Everything the compiled sweep needs for one layout and one adversary placement."""

    layout: SlotLayout
    grid: PositionGrid
    tables: CostTables
    scenario: Scenario

    def __post_init__(self) -> None:
        self.evaluated = 0
        self.ntarg, self.targ, self.tfac = self.tables.targets()
        self.max_lvl = useful_levels(self.grid)
        max_targets = int(self.ntarg.max()) if self.ntarg.size else 0
        self.cap = candidate_bound(self.layout.weights, max_targets)
        if self.cap > CANDIDATE_LIMIT:
            raise ProblemTooLarge(
                f"the guard search of {len(self.layout.weights)} slots of {list(self.layout.weights)} robots over "
                f"{max_targets} overlapping zones needs up to {self.cap:,} guard products per state (limit "
                f"{CANDIDATE_LIMIT:,}); use fewer robots or groups"
            )
        levels = self.grid.next_index.shape[1]
        n = len(self.layout.weights)
        self.radix = np.array([levels ** (n - 1 - k) for k in range(n)], dtype=np.int64)
        self.goal = self.layout.rank(np.full(n, self.grid.finish_index))[0]

    def _args(self) -> tuple:
        """The kernels' ``tables``, in the order of :data:`covermove.solvers._kernels.TABLES`."""
        lay, grid = self.layout, self.grid
        return (
            lay.class_of,
            lay.cls_start,
            lay.cls_end,
            lay.stride,
            lay.count,
            np.array(lay.weights, dtype=np.int64),
            self.radix,
            lay.comb,
            grid.size - 1,
            np.ascontiguousarray(grid.next_index, dtype=np.int64),
            self.max_lvl,
            self.tables.raw_t,
            self.ntarg,
            self.targ,
            self.tfac,
            grid.finish_index,
            float(self.scenario.dt),
            float(self.scenario.time_penalty),
            TIE_TOLERANCE,
        )

    def sweep(self) -> tuple[np.ndarray, np.ndarray]:
        """Optimal cost-to-go and its joint index (``-1`` at the goal) for every state; ``self.evaluated`` is then
        the number of transitions the kernel tried.

        The kernel runs in calls of about :data:`CALL_SECONDS` each, stage by stage: numba code cannot be
        interrupted, and Python acts on a pending Ctrl-C between calls.
        """
        from covermove.solvers import _kernels

        lay = self.layout
        order, bounds = _kernels.stage_order(
            lay.n_states, lay.cls_start, lay.cls_end, lay.stride, lay.count, lay.comb, self.grid.size - 1
        )
        value = np.full(lay.n_states, np.inf)
        best = np.full(lay.n_states, -1, dtype=np.int64)
        value[self.goal] = 0.0
        args, pacer, lo, stage = self._args(), Pacer(), 0, 0
        self.evaluated = 0
        while lo < lay.n_states:
            hi = min(lay.n_states, lo + pacer.states())
            with pacer.timing(hi - lo):
                self.evaluated += int(
                    _kernels.sweep(
                        order, bounds, stage, lo, hi, value, best, self.goal, self.cap, pacer.serial_below(), args
                    )
                )
            lo = hi
            stage = int(np.searchsorted(bounds, lo, side="right")) - 1
        return value, best

    def layers(self, horizon: int) -> tuple[np.ndarray, list[np.ndarray]]:
        """``V_horizon`` and the best joint index per state for each number of steps left, ``1 … horizon`` (each
        layer in calls of about :data:`CALL_SECONDS`, like :meth:`sweep`)."""
        from covermove.solvers import _kernels

        n_states = self.layout.n_states
        order = np.arange(n_states, dtype=np.int64)
        old = np.full(n_states, np.inf)
        old[self.goal] = 0.0
        args, pacer, layers = self._args(), Pacer(), []
        for _ in range(horizon):
            new = np.empty_like(old)
            best = np.empty(n_states, dtype=np.int64)
            new[self.goal], best[self.goal] = 0.0, -1
            lo = 0
            while lo < n_states:
                hi = min(n_states, lo + pacer.states())
                with pacer.timing(hi - lo):
                    _kernels.sweep_layer(order, lo, hi, old, new, best, self.goal, self.cap, pacer.serial_below(), args)
                lo = hi
            layers.append(best)
            old = new
        return old, layers

    def decode(self, joint: int) -> np.ndarray:
        """The speed level of every slot (in sorted slot order) of a joint index."""
        levels = self.grid.next_index.shape[1]
        return (int(joint) // self.radix) % levels
