"""The certified optimum over a speed lattice, by dynamic programming over joint positions (docs/model.md §3).

Once speeds lie on the lattice ``{0, vmax/K, …, vmax}`` the robots' positions live on a finite grid; guards never
change the next state (they are optimised per step by the cost model); every move only advances robots. The joint
state is a multiset of grid positions (robots are homogeneous), and the sum of grid indices grows with every step
that moves a robot. So the best plan is a shortest path in a DAG, solved exactly by one backward sweep over
states grouped by that sum.

Two kernels run the sweep (``kernel=``):

* ``"numba"``: the compiled kernel of :mod:`covermove.solvers._kernels`, on every core; co-located robots take
  multisets of speeds and dominated speeds are skipped (§3.2); the guard search is exact (§3.3);
* ``"numpy"``: the reference — vectorised over all states and joint speed *tuples* of a stage, with the guard
  search of :func:`covermove.route.cost.best_guard_risk_rm`. The tests check the kernel against it.

``"auto"`` (the default) runs the one :func:`estimate` says is faster, the kernel's start-up in a fresh process
included: the numpy sweep for the paper's small teams, the compiled kernel beyond.

Both read the cost model's ingredients (:class:`~covermove.solvers.lattice.CostTables`); ties between joint speeds
go to the lexicographically smallest speed vector over the robots in sorted order, within a relative tolerance of
1e-12, so that both kernels pick the same plan. The value function ``V`` (optimal cost-to-go from every joint
state) and the optimal joint speed per state are kept, so the solution is also a closed-loop feedback policy
(:class:`ExactPolicy`).
"""

from __future__ import annotations

import itertools
import math
import time
from collections.abc import Sequence
from dataclasses import dataclass
from math import comb

import numpy as np

from covermove.errors import CovermoveError, ProblemTooLarge
from covermove.route import cost
from covermove.route.scenario import Scenario
from covermove.solvers.lattice import (
    MEMORY_LIMIT_BYTES,
    TIE_TOLERANCE,
    CostTables,
    PositionGrid,
    SlotLayout,
    SweepModel,
    check_levels,
    contest,
    coset_counts,
    duration,
    scientific,
    slot_choices,
    threads,
)
from covermove.solvers.result import Plan

__all__ = [
    "DEFAULT_KERNEL",
    "KERNELS",
    "KERNEL_STARTUP_SECONDS",
    "MAX_TRANSITIONS",
    "MEMORY_LIMIT_BYTES",
    "NUMPY_MAX_TRANSITIONS",
    "ExactPolicy",
    "ExactSolution",
    "ProblemSize",
    "decode_joint",
    "estimate",
    "plan",
    "policy",
    "problem_size",
    "solve_horizon",
    "solve_lattice",
    "threads",
    "unfinished_bound",
]

KERNELS = ("numba", "numpy")
"""The sweep's implementations: the compiled kernel and the numpy reference."""
DEFAULT_KERNEL = "auto"
"""``kernel="auto"`` runs whichever of :data:`KERNELS` its estimate says is faster (the kernel's start-up
included): the numpy sweep for the small problems, the compiled kernel for the others."""

MAX_TRANSITIONS = 1e11
"""Default refusal threshold: the transitions (joint states × the joint speeds tried there) one sweep evaluates.
The numpy reference refuses above :data:`NUMPY_MAX_TRANSITIONS` unless a limit is given."""
NUMPY_MAX_TRANSITIONS = 2e9
"""The numpy reference's default threshold (it evaluates every joint speed tuple)."""
MAX_STAGES = 1e6
"""The sweep visits states in stages of equal grid-index sum (about n·G of them); each costs Python overhead."""
_LAYER_COST = 0.1
"""A time layer over stored transitions (gather, add, argmin) costs about a tenth of a costed transition."""
_CHUNK_ROWS = 1 << 18
"""Transitions evaluated per vectorised batch (bounds the working memory)."""


@dataclass(frozen=True)
class ProblemSize:
    """How big the dynamic programme is, known before any work is done (cheap: no grid, no big integers).

    Counts are floats (estimates, exact while below 2**53); astronomically large ones are ``inf``, with their
    decimal logarithms kept. ``transitions`` counts what ``kernel`` evaluates: joint speed *multisets* with
    dominated speeds skipped for ``"numba"`` (docs/model.md §3.2), every joint speed *tuple* for ``"numpy"``.
    ``seconds`` is the estimated wall time of the solve on this machine, the kernel's start-up included (its
    one-time compilation, cached afterwards, is not).
    """

    grid_points: float
    states: float
    joint_speeds: float  # joint speed tuples per state, (K+1)^n
    transitions: float
    memory_bytes: float
    log10_states: float
    log10_joint_speeds: float
    log10_transitions: float
    seconds: float
    kernel: str = "numba"

    @property
    def _log10_memory(self) -> float:
        per_state = math.log10(self.memory_bytes / self.states) if math.isfinite(self.memory_bytes) else 1.5
        return self.log10_states + per_state

    def describe(self) -> str:
        """One line: states, transitions, the estimated wall time with this kernel and the peak memory."""
        per_state = "joint speeds" if self.kernel == "numpy" else "speed multisets"
        log_per_state = self.log10_transitions - self.log10_states
        return (
            f"{_count(self.states, self.log10_states)} joint states × about "
            f"{scientific(log_per_state)} {per_state} = {scientific(self.log10_transitions)} transitions "
            f"(roughly {duration(self.seconds)} with the {self.kernel} kernel), "
            f"about {scientific(self._log10_memory - math.log10(2**30), 3)} GiB"
        )


def _exp10(log10_value: float) -> float:
    return 10.0**log10_value if log10_value < 300 else math.inf


def _count(value: float, log10_value: float) -> str:
    return f"{value:,.0f}" if value < 1e15 else scientific(log10_value)


_NUMPY_NS = (37.0, 8.5, 47.5)
"""The numpy sweep's nanoseconds per joint speed tuple, ``a + b·(m − 1)·n + c·(E[candidates] − 1)`` (m
adversaries, n robots; E[candidates] the guard assignments per tuple, ``(1 + share·(targets − 1))^n`` with the
contest of :func:`~covermove.solvers.lattice.contest`), fitted on this project's 2-core machine to 18 cases of
M1–M3 with 2–4 robots (2026-12-23, under load; within 30 % where it takes over 0.1 s)."""
_NUMPY_STAGE_SECONDS = 4e-5
"""Per stage of the numpy sweep and per adversary: Python's overhead of its vectorised batches."""
_KERNEL_NS = (0.0, 2.1, 10.5, 1.7)
"""The compiled kernel's CPU time per transition, ``a + b·m + c·E[candidates] + d·n²`` nanoseconds (m adversaries,
n robots; E[candidates] the guard products the guard search tries per transition), fitted on this project's
2-core machine to 13 cases of M1–M3 with 2–5 robots (2026-12-23, under load; within 25 %)."""
_KERNEL_NS_PER_STATE = 3900.0
"""Per state: ordering and unranking it, starting its enumeration and the sweep's calls."""
KERNEL_STARTUP_SECONDS = 0.5
"""The compiled kernel's start-up in a fresh process, measured on this project's 2-core machine (2026-12-23,
median of 5): importing numba and the kernels (0.15 s), loading the cached machine code and starting the threads
on the first calls (0.33 s). The one-time compilation (about a minute, then cached) is not included."""
_PARALLEL_EFFICIENCY = 0.9


def problem_size(scenario: Scenario, levels: int, kernel: str = DEFAULT_KERNEL) -> ProblemSize:
    """Estimate states, transitions, peak memory and wall time of the exact solver with ``kernel`` (cheap: no
    grid, no big integers); ``"auto"`` gives the faster kernel's. No limit is checked (:func:`estimate` does)."""
    kernel = _check_kernel(kernel)
    if kernel == "auto":
        return min((problem_size(scenario, levels, k) for k in KERNELS), key=lambda size: size.seconds)
    n, m = scenario.n_robots, scenario.n_adversaries
    step = scenario.max_speed * scenario.dt / levels
    counts = coset_counts(scenario, step)
    points = sum(counts) + 1.0
    log_states = _log10_comb(points + n - 1, n)
    log_joint = n * math.log10(levels + 1)
    states, joint = _exp10(log_states), _exp10(log_joint)
    if log_states < 15:
        states = float(comb(int(points) + n - 1, n))
    if log_joint < 15:
        joint = float((levels + 1) ** n)
    share, targets = contest(scenario, levels)
    if kernel == "numpy":
        log_transitions = log_states + log_joint
        transitions = states * joint
        per_state = 8 + 8 + 2 * n + 8  # value, policy, grid indices, sweep order
        per_row = 2 * (n * (8 * 5 + 2 * m * 9) + 8 * 8)  # one transition's working arrays and their temporaries
        memory = states * per_state + _CHUNK_ROWS * per_row
        a, b, c = _NUMPY_NS
        candidates = (1.0 + share * (targets - 1.0)) ** n
        per_transition = (a + b * (m - 1) * n + c * (candidates - 1.0)) * 1e-9
        seconds = transitions * per_transition + n * points * m * _NUMPY_STAGE_SECONDS
    else:
        # a slot's choices: every (cell, useful speed level) pair; the transitions are the multisets of n of them
        pairs = slot_choices(counts, levels)
        log_transitions = _log10_comb(pairs + n - 1, n)
        transitions = _exp10(log_transitions)
        if log_transitions < 15:
            transitions = float(comb(round(pairs) + n - 1, n))
        memory = states * 24 + 150 * 2**20  # value, policy and the stage order; numba and its compiled code
        candidates = (1.0 + share * (targets - 1.0)) ** max(0, n - 1)
        a, b, c, d = _KERNEL_NS
        cpu = transitions * (a + b * m + c * candidates + d * n * n) * 1e-9 + states * _KERNEL_NS_PER_STATE * 1e-9
        seconds = cpu / (_PARALLEL_EFFICIENCY * threads()) + KERNEL_STARTUP_SECONDS
    return ProblemSize(
        points, states, joint, transitions, memory, log_states, log_joint, log_transitions, seconds, kernel
    )


def _log10_comb(top: float, k: int) -> float:
    """``log10 C(top, k) = Σ_{i<k} log10(top − i) − log10 k!`` for a possibly huge ``top`` (no big integers, no
    cancellation between huge ``lgamma`` values)."""
    return sum(math.log10(top - i) for i in range(k)) - math.lgamma(k + 1) / math.log(10)


def _check_kernel(kernel: str) -> str:
    from covermove.methods import KERNEL

    return KERNEL.check(kernel)


def _refusal(scenario: Scenario, levels: int, size: ProblemSize, max_transitions: float | None, memory: float) -> str:
    """Why ``size`` is over its limits (``max_transitions=None``: its kernel's default), or ``""`` if within them."""
    limit = max_transitions
    if limit is None:
        limit = NUMPY_MAX_TRANSITIONS if size.kernel == "numpy" else MAX_TRANSITIONS
    stages = scenario.n_robots * size.grid_points
    what = f"exact solver refused {scenario.name} with {scenario.n_robots} robots and K = {levels}"
    if stages > MAX_STAGES:
        return f"{what}: the sweep has {stages:.3g} stages (limit {MAX_STAGES:.0e}); use fewer robots or speed levels"
    if size.transitions > limit or size.memory_bytes > memory:
        return (
            f"{what} ({levels + 1} speeds): {size.describe()} (limits {limit:.3g} transitions, "
            f"{memory / 2**30:.1f} GiB); use fewer robots or speed levels, raise --max-transitions, or plan with "
            "--method groups (docs/model.md §3.5)"
        )
    return ""


def estimate(
    scenario: Scenario,
    speed_levels: int | None = None,
    max_transitions: float | None = None,
    memory_limit: float = MEMORY_LIMIT_BYTES,
    kernel: str = DEFAULT_KERNEL,
) -> ProblemSize:
    """The work of :func:`plan` with these options, before any is done: the size and wall time with the kernel
    that will run (``"auto"``: the faster of those within the limits).

    Raises :class:`~covermove.errors.ProblemTooLarge` (one line, with the estimate) where the problem is over the
    limits: ``max_transitions`` (default :data:`MAX_TRANSITIONS`, :data:`NUMPY_MAX_TRANSITIONS` for numpy),
    ``memory_limit`` bytes and :data:`MAX_STAGES`. :func:`plan` applies this same check first, so an estimate and
    a solve never disagree. A bad option is a :class:`~covermove.errors.CovermoveError` naming it.
    """
    levels = check_levels(scenario, speed_levels)
    max_transitions, memory_limit = _check_limits(max_transitions, memory_limit)
    kernel = _check_kernel(kernel)
    sizes = [problem_size(scenario, levels, k) for k in (KERNELS if kernel == "auto" else (kernel,))]
    reasons = [_refusal(scenario, levels, size, max_transitions, memory_limit) for size in sizes]
    accepted = [size for size, reason in zip(sizes, reasons, strict=True) if not reason]
    if not accepted:
        raise ProblemTooLarge(reasons[0])
    return min(accepted, key=lambda size: size.seconds)


def _check_limits(max_transitions: float | None, memory_limit: float) -> tuple[float | None, float]:
    from covermove.methods import MAX_TRANSITIONS as TRANSITIONS_OPTION
    from covermove.methods import check_memory_limit

    transitions = None if max_transitions is None else TRANSITIONS_OPTION.check(max_transitions)
    return transitions, check_memory_limit(memory_limit)


def _multisets(points: int, n: int) -> np.ndarray:
    """All sorted n-tuples from ``range(points)`` in colex rank order (row r has rank r), ``(C(points+n−1, n), n)``."""
    top = points + n - 1  # strictly increasing c_i = b_i + i live in range(top)
    combos = np.arange(top, dtype=np.int32)[:, None]
    for r in range(2, n + 1):
        blocks = [
            np.hstack([combos[: comb(t, r - 1)], np.full((comb(t, r - 1), 1), t, dtype=np.int32)])
            for t in range(r - 1, top)
        ]
        combos = np.vstack(blocks)
    return (combos - np.arange(n, dtype=np.int32)).astype(np.int16 if points < 2**15 else np.int32)


class _Ranker:
    """Colex rank of sorted n-tuples of grid indices (the combinatorial number system)."""

    def __init__(self, points: int, n: int) -> None:
        top = points + n
        self.table = np.array([[comb(x, i + 1) for i in range(n)] for x in range(top)], dtype=np.int64)
        self.shift = np.arange(n)
        self.column = np.arange(n)
        self.columns = [np.ascontiguousarray(self.table[:, i]) for i in range(n)]

    def __call__(self, sorted_indices: np.ndarray) -> np.ndarray:
        return self.table[sorted_indices + self.shift, self.column].sum(axis=-1)


@dataclass
class ExactSolution:
    """Value function and optimal joint speeds over every joint state, for one adversary placement."""

    scenario: Scenario
    adversary_positions: tuple[float, ...]
    grid: PositionGrid
    value: np.ndarray  # (S,) optimal cost-to-go by state rank
    best_joint: np.ndarray  # (S,) the optimal joint speed (see :func:`decode_joint`), -1 at the goal
    speed_levels: int
    size: ProblemSize
    seconds: float
    kernel: str = "numba"  # the kernel that ran
    evaluated: int = 0  # the transitions the sweep tried

    def __post_init__(self) -> None:
        self._rank = _Ranker(self.grid.size, self.scenario.n_robots)

    def joint_levels(self, joint: int) -> np.ndarray:
        """The speed level of each robot slot (robots sorted by position) of a joint speed index."""
        return decode_joint(joint, self.scenario.n_robots, self.speed_levels)

    def state_index(self, robot_positions: np.ndarray) -> tuple[int, np.ndarray]:
        """Rank of the joint state holding the robots, and the robots' order by position."""
        positions = np.asarray(robot_positions, dtype=np.float64)
        idx = np.searchsorted(self.grid.values, positions - 1e-9)
        idx = np.minimum(idx, self.grid.size - 1)
        if not np.allclose(self.grid.values[idx], positions, atol=1e-7):
            raise CovermoveError(f"robot positions {positions.tolist()} are not on the solver's speed lattice")
        order = np.argsort(idx, kind="stable")
        return int(self._rank(idx[order])), order

    def action(self, robot_positions: np.ndarray) -> np.ndarray:
        """Optimal speeds of the robots (in their own order) from the given positions."""
        rank, order = self.state_index(robot_positions)
        joint = self.best_joint[rank]
        speeds = np.zeros(self.scenario.n_robots)
        if joint >= 0:
            speeds[order] = self.grid.speeds[self.joint_levels(joint)]
        return speeds

    def start_value(self) -> float:
        """The optimal cost from the scenario's start (the state looked up by grid index, not by position)."""
        return float(self.value[self._rank(np.sort(self.grid.start_index)[None, :])[0]])

    def cost_to_go(self, robot_positions: np.ndarray) -> float:
        return float(self.value[self.state_index(robot_positions)[0]])

    def rollout(self) -> np.ndarray:
        """Optimal speeds ``(T, n)`` from the start until every robot is at ``L`` (followed on grid indices)."""
        return _follow(self.grid, self.joint_levels, self._rank, lambda rank, _: self.best_joint[rank])


def decode_joint(joint: int, n: int, levels: int) -> np.ndarray:
    """Speed levels ``(n,)`` of a joint index over sorted robot slots: mixed radix ``K+1``, slot 0 most significant
    (the order of ``itertools.product``)."""
    base = levels + 1
    radix = base ** np.arange(n - 1, -1, -1, dtype=np.int64)
    return (int(joint) // radix) % base


def _follow(grid: PositionGrid, decode, rank: _Ranker, choose) -> np.ndarray:
    """Speeds ``(T, n)`` of the path that ``choose(state rank, step) -> joint index`` takes from the start.

    The path is followed on grid indices, never on float positions; every step advances a robot, so it ends
    within ``n·G`` steps.
    """
    index = grid.start_index.copy()
    n, speeds = len(index), []
    for t in range(n * grid.size + 1):
        if np.all(index == grid.finish_index):
            return np.array(speeds).reshape(-1, n)
        order = np.argsort(index, kind="stable")
        levels = np.empty(n, dtype=np.int64)
        levels[order] = decode(choose(int(rank(index[order][None, :])[0]), t))
        speeds.append(grid.speeds[levels])
        index = grid.next_index[index, levels]
    raise RuntimeError("the optimal path did not reach the goal")  # unreachable: every step moves a robot


def _sort_rows(rows: np.ndarray) -> np.ndarray:
    """Sort the few rows of ``rows (n, B)`` elementwise across rows (an odd–even transposition network)."""
    rows = rows.copy()
    n = len(rows)
    for phase in range(n):
        for k in range(phase % 2, n - 1, 2):
            low = np.minimum(rows[k], rows[k + 1])
            np.maximum(rows[k], rows[k + 1], out=rows[k + 1])
            rows[k] = low
    return rows


def _step_costs(
    scenario: Scenario, nxt: np.ndarray, kind: np.ndarray, raw_t: np.ndarray, factor_t: np.ndarray, finish: int
) -> np.ndarray:
    """Step cost with the best guards, through the cost model, for robot-major next grid indices ``nxt (n, B)``.

    ``kind = nxt·(K+1) + speed level`` indexes ``factor_t (m, G·(K+1))``, the guard factors per grid point and
    speed; ``raw_t (m, G)`` holds the unguarded risk per grid point.
    """
    n, m = nxt.shape[0], raw_t.shape[0]
    raw = np.empty((n, m, nxt.shape[1]))
    factor = np.empty((n, m, nxt.shape[1]))
    for k in range(n):
        for j in range(m):
            np.take(raw_t[j], nxt[k], out=raw[k, j])
            np.take(factor_t[j], kind[k], out=factor[k, j])
    risk, _ = cost.best_guard_risk_rm(raw, factor, want_guards=False)
    unfinished = (nxt[0] < finish).astype(np.float64)
    for k in range(1, n):
        unfinished += nxt[k] < finish
    return scenario.dt * (risk + scenario.time_penalty * unfinished)


class _JointModel:
    """The joint-state graph of one placement: states, their ranks, and batched transition costs."""

    def __init__(self, scenario: Scenario, z: tuple[float, ...], levels: int) -> None:
        self.scenario, self.levels = scenario, levels
        self.grid = grid = PositionGrid.build(scenario, levels)
        self.n, self.finish = scenario.n_robots, grid.finish_index
        self.states = _multisets(grid.size, self.n)
        self.rank = _Ranker(grid.size, self.n)
        self.joint = np.array(list(itertools.product(range(levels + 1), repeat=self.n)), dtype=np.int64)
        self.goal = int(self.rank(np.full((1, self.n), self.finish))[0])
        self.start = int(self.rank(np.sort(grid.start_index)[None, :])[0])
        # Per grid point and per speed level, the cost model's ingredients (never a second formula).
        tables = CostTables.build(scenario, grid, z)
        self.raw_t = tables.raw_t  # (m, G)
        self.factor_t = tables.factor_t  # (m, G·(K+1))

    def transitions(self):
        """Yield ``(ranks (N,), next_rank (N·J,), step_cost (N·J,))`` for all states but the goal, in decreasing
        order of their grid-index sum, so every successor comes before its predecessors. Standing still (no robot
        moves) costs ``inf``: it never helps."""
        n, joint, grid = self.n, self.joint, self.grid
        level_of = self.states.sum(axis=1, dtype=np.int64)
        order = np.argsort(-level_of, kind="stable")
        bounds = np.flatnonzero(np.diff(level_of[order])) + 1
        per_chunk = max(1, _CHUNK_ROWS // len(joint))
        width = self.levels + 1
        next_flat = grid.next_index.astype(np.intp).ravel()  # [g·(K+1) + level]
        joint_t = joint.T.astype(np.intp)  # (n, J)
        for group in np.split(order, bounds):
            if level_of[group[0]] == n * self.finish:
                continue  # the goal
            for lo in range(0, len(group), per_chunk):
                ranks = group[lo : lo + per_chunk]
                here = self.states[ranks].T.astype(np.intp)  # (n, N)
                # Robot-major (n, N, J): robot k's next grid index and its (grid index, speed level) kind.
                nxt = np.take(next_flat, here[:, :, None] * width + joint_t[:, None, :])
                kind = nxt * width + joint_t[:, None, :]
                stay = nxt[0] == here[0, :, None]
                for k in range(1, n):
                    stay &= nxt[k] == here[k, :, None]
                nxt, kind, stay = nxt.reshape(n, -1), kind.reshape(n, -1), stay.reshape(-1)
                step_cost = _step_costs(self.scenario, nxt, kind, self.raw_t, self.factor_t, self.finish)
                step_cost[stay] = np.inf
                sorted_nxt = _sort_rows(nxt)
                next_rank = np.take(self.rank.columns[0], sorted_nxt[0])
                for k in range(1, n):
                    next_rank += np.take(self.rank.columns[k], sorted_nxt[k] + k)
                yield ranks, next_rank, step_cost


def _first_within_tolerance(total: np.ndarray) -> np.ndarray:
    """Per row, the first column whose total is within the tie tolerance of the row's minimum (docs/model.md
    §3.3: ties go to the lexicographically smallest joint speed, not to floating-point noise)."""
    low = total.min(axis=1, keepdims=True)
    return np.argmax(total <= low + TIE_TOLERANCE * np.maximum(1.0, np.abs(low)), axis=1)


def _numba_model(scenario: Scenario, z: tuple[float, ...], levels: int) -> SweepModel:
    grid = PositionGrid.build(scenario, levels)
    layout = SlotLayout.build((1,) * scenario.n_robots, grid.size)
    return SweepModel(layout, grid, CostTables.build(scenario, grid, z), scenario)


def solve_lattice(
    scenario: Scenario,
    adversary_positions: Sequence[float],
    levels: int | None = None,
    max_transitions: float | None = None,
    memory_limit: float = MEMORY_LIMIT_BYTES,
    kernel: str = DEFAULT_KERNEL,
) -> ExactSolution:
    """Optimal cost-to-go over all joint states for one adversary placement (ignores ``max_steps``).

    ``kernel``: ``"auto"`` (the default: the faster by :func:`estimate`), ``"numba"`` (compiled) or ``"numpy"``
    (the reference); the solution says which ran. Refused as :func:`estimate` refuses.
    """
    t0 = time.perf_counter()
    size = estimate(scenario, levels, max_transitions, memory_limit, kernel)
    levels, kernel = check_levels(scenario, levels), size.kernel
    z = scenario.check_adversary_positions(adversary_positions)
    if kernel == "numba":
        model = _numba_model(scenario, z, levels)
        value, best = model.sweep()
        seconds = time.perf_counter() - t0
        return ExactSolution(scenario, z, model.grid, value, best, levels, size, seconds, kernel, model.evaluated)
    reference = _JointModel(scenario, z, levels)
    value = np.full(len(reference.states), np.inf)
    best = np.full(len(reference.states), -1, dtype=np.int64)
    value[reference.goal] = 0.0
    n_joint = len(reference.joint)
    for ranks, next_rank, step_cost in reference.transitions():
        total = (step_cost + value[next_rank]).reshape(len(ranks), n_joint)
        choice = _first_within_tolerance(total)
        value[ranks] = total[np.arange(len(ranks)), choice]
        best[ranks] = choice
    seconds = time.perf_counter() - t0
    evaluated = (len(reference.states) - 1) * n_joint
    return ExactSolution(scenario, z, reference.grid, value, best, levels, size, seconds, kernel, evaluated)


def solve_horizon(
    scenario: Scenario,
    adversary_positions: Sequence[float],
    levels: int | None = None,
    max_transitions: float | None = None,
    memory_limit: float = MEMORY_LIMIT_BYTES,
    kernel: str = DEFAULT_KERNEL,
) -> tuple[np.ndarray, float]:
    """The optimal plan that brings every robot to ``L`` within ``max_steps`` steps, and its cost.

    Backward induction over time layers: ``V_t(s)`` is the least cost to finish from ``s`` within ``t`` steps.
    Used when the unconstrained optimum needs more than ``max_steps`` steps.
    """
    size = estimate(scenario, levels, max_transitions, memory_limit, kernel)
    levels, kernel = check_levels(scenario, levels), size.kernel
    z = scenario.check_adversary_positions(adversary_positions)
    max_transitions = _check_limits(max_transitions, memory_limit)[0]
    if max_transitions is None:
        max_transitions = NUMPY_MAX_TRANSITIONS if kernel == "numpy" else MAX_TRANSITIONS
    layer_work = size.transitions * scenario.max_steps * (_LAYER_COST if kernel == "numpy" else 1.0)
    if layer_work > max_transitions:
        raise ProblemTooLarge(
            f"the optimum within max_steps = {scenario.max_steps} needs {scenario.max_steps} sweeps over "
            f"{size.transitions:.3g} transitions (like {layer_work:.3g} transitions, limit {max_transitions:.3g}); "
            "raise max_steps, use fewer robots or speed levels, or raise --max-transitions"
        )
    if kernel == "numpy":
        stored = size.transitions * 16 + size.states * scenario.max_steps * 12
    else:
        stored = size.states * (scenario.max_steps * 8 + 16)
    if stored + size.memory_bytes > memory_limit:
        raise ProblemTooLarge(
            f"the optimum within max_steps = {scenario.max_steps} needs about "
            f"{(stored + size.memory_bytes) / 2**30:.1f} GiB (limit {memory_limit / 2**30:.1f} GiB)"
        )
    n = scenario.n_robots
    decode = lambda joint: decode_joint(joint, n, levels)  # noqa: E731
    if kernel == "numba":
        model = _numba_model(scenario, z, levels)
        value, layers = model.layers(scenario.max_steps)
        rank = _Ranker(model.grid.size, n)
        start = model.layout.rank(np.sort(model.grid.start_index))[0]
        grid = model.grid
    else:
        reference = _JointModel(scenario, z, levels)
        chunks = list(reference.transitions())
        n_joint = len(reference.joint)
        value = np.full(len(reference.states), np.inf)
        value[reference.goal] = 0.0
        layers = []  # layers[t-1][s]: the optimal joint speed from s with t steps left
        for _ in range(scenario.max_steps):
            new_value = value.copy()
            best = np.full(len(reference.states), -1, dtype=np.int64)
            for ranks, next_rank, step_cost in chunks:
                total = (step_cost + value[next_rank]).reshape(len(ranks), n_joint)
                choice = _first_within_tolerance(total)
                new_value[ranks] = total[np.arange(len(ranks)), choice]
                best[ranks] = choice
            layers.append(best)
            value = new_value
        rank, start, grid = reference.rank, reference.start, reference.grid
    optimum = float(value[start])
    if not np.isfinite(optimum):
        raise CovermoveError(
            f"max_steps: no plan on this speed lattice brings every robot to L within {scenario.max_steps} steps"
        )
    # Forward from the start: at step t, max_steps − t steps are left.
    speeds = _follow(grid, decode, rank, lambda r, t: layers[scenario.max_steps - t - 1][r])
    return speeds, optimum


def unfinished_bound(scenario: Scenario) -> float:
    """A lower bound on the cost accumulated by an episode cut at ``max_steps`` before every robot arrives.

    The unfinished robot pays ``p·dt`` in each of the ``max_steps`` steps; every other robot pays at least
    ``p·dt`` for each step before its earliest possible arrival. Such an episode is not a crossing and is never
    ranked (docs/model.md §2.7); where this bound is below the optimum, a learner on the plain reward can do
    "better" by halting, which is what the reshaped reward prevents.
    """
    reach = scenario.max_speed * scenario.dt
    earliest = sorted(max(0, math.ceil((scenario.route_length - s0) / reach - 1e-9) - 1) for s0 in scenario.start)
    return scenario.dt * scenario.time_penalty * (scenario.max_steps + sum(earliest[:-1]))


def plan(
    scenario: Scenario,
    adversary_positions: Sequence[float],
    speed_levels: int | None = None,
    max_transitions: float | None = None,
    memory_limit: float = MEMORY_LIMIT_BYTES,
    kernel: str = DEFAULT_KERNEL,
) -> Plan:
    """The optimal crossing over the speed lattice: every robot reaches ``L`` within ``max_steps``.

    ``lower_bound`` is the optimum itself (the value function at the start), so the gap is 0: the certificate is
    the dynamic programme. The replayed cost must equal it. ``kernel``: ``"auto"`` (default), ``"numba"`` or
    ``"numpy"``; ``details["kernel"]`` says which ran.
    """
    solution = solve_lattice(scenario, adversary_positions, speed_levels, max_transitions, memory_limit, kernel)
    speeds = solution.rollout()
    optimum = solution.start_value()
    horizon_bound = len(speeds) > scenario.max_steps
    if horizon_bound:  # the unconstrained optimum is too slow: solve over time layers (with the same kernel)
        speeds, optimum = solve_horizon(
            scenario, adversary_positions, speed_levels, max_transitions, memory_limit, solution.kernel
        )
    levels = check_levels(scenario, speed_levels)
    details = {
        "speed_levels": levels,
        "speeds": [float(v) for v in solution.grid.speeds],
        "grid_points": int(solution.size.grid_points),
        "joint_states": int(solution.size.states),
        "transitions": solution.evaluated,
        "kernel": solution.kernel,
        "horizon_binding": horizon_bound,
        "unfinished_bound": unfinished_bound(scenario),
    }
    return Plan(speeds=speeds, guards=None, lower_bound=optimum, objective=optimum, details=details)


def policy(
    scenario: Scenario,
    speed_levels: int | None = None,
    max_transitions: float | None = None,
    kernel: str = DEFAULT_KERNEL,
) -> ExactPolicy:
    """The closed-loop optimum (the method registry's feedback policy for ``exact``).

    It is the stationary optimum, which ignores ``max_steps``: where the horizon binds already at the reference
    placement it is refused (the open-loop plan then solves over time layers). After an adversary moves, a
    re-planned crossing that needs more steps than are left ends unfinished, and is reported so.
    """
    closed = ExactPolicy(scenario, speed_levels, max_transitions, kernel)
    steps = len(closed.solution(scenario.reference_positions).rollout())
    if steps > scenario.max_steps:
        raise CovermoveError(
            f"max_steps: the closed-loop optimum needs {steps} steps here, more than max_steps = {scenario.max_steps} "
            "(it ignores the horizon); raise max_steps, or plan open-loop"
        )
    return closed


class ExactPolicy:
    """Closed-loop optimal policy: looks up the value function; re-plans when an adversary moves.

    It is the stationary optimum (the shortest path to ``L``, without a horizon): where ``max_steps`` binds, use
    the open-loop :func:`plan`, which then solves over time layers.

    Call it as a :data:`covermove.route.trajectory.Policy`: ``policy(robot_positions, adversary_positions, t)``.
    """

    def __init__(
        self,
        scenario: Scenario,
        speed_levels: int | None = None,
        max_transitions: float | None = None,
        kernel: str = DEFAULT_KERNEL,
    ) -> None:
        self.scenario = scenario
        self.speed_levels = check_levels(scenario, speed_levels)
        self.max_transitions = _check_limits(max_transitions, MEMORY_LIMIT_BYTES)[0]
        self.kernel = _check_kernel(kernel)
        self._solutions: dict[tuple[float, ...], ExactSolution] = {}

    def solution(self, adversary_positions: Sequence[float]) -> ExactSolution:
        key = self.scenario.check_adversary_positions(adversary_positions)
        if key not in self._solutions:
            self._solutions[key] = solve_lattice(
                self.scenario, key, self.speed_levels, self.max_transitions, kernel=self.kernel
            )
        return self._solutions[key]

    def __call__(self, robot_positions: np.ndarray, adversary_positions: np.ndarray, t: int) -> tuple[np.ndarray, None]:
        return self.solution(adversary_positions).action(robot_positions), None
