"""The certified optimum over a speed lattice, by dynamic programming over joint positions.

Once speeds lie on the lattice ``{0, vmax/K, …, vmax}`` the robots' positions live on a finite grid; guards never
change the next state (they are optimised per step by the cost model); every move only advances robots. The joint
state is a multiset of grid positions (robots are homogeneous), and the sum of grid indices grows with every step
that moves a robot. So the best plan is a shortest path in a DAG, solved exactly by one backward sweep over
states grouped by that sum — vectorised over all states and joint speeds of a group, no Python loop per state.

The value function ``V`` (optimal cost-to-go from every joint state) and the optimal joint speed per state are
kept, so the solution is also a closed-loop feedback policy (:class:`ExactPolicy`).
"""

from __future__ import annotations

import itertools
import math
import time
from collections.abc import Sequence
from dataclasses import dataclass
from math import comb

import numpy as np

from covermove import cost
from covermove.errors import CovermoveError, ProblemTooLarge
from covermove.scenario import Scenario
from covermove.solvers import Plan
from covermove.solvers.lattice import PositionGrid, check_levels

MAX_TRANSITIONS = 2_000_000_000
"""Default refusal threshold: joint states × joint speeds evaluated by one sweep."""
MAX_STAGES = 1e6
"""The sweep visits states in stages of equal grid-index sum (about n·G of them); each costs Python overhead."""
MEMORY_LIMIT_BYTES = 8 * 2**30
"""Default refusal threshold for the estimated peak memory."""
_LAYER_COST = 0.1
"""A time layer over stored transitions (gather, add, argmin) costs about a tenth of a costed transition."""
_CHUNK_ROWS = 1 << 18
"""Transitions evaluated per vectorised batch (bounds the working memory)."""


@dataclass(frozen=True)
class ProblemSize:
    """How big the dynamic programme is, known before any work is done.

    Counts are floats (estimates, exact while below 2**53); astronomically large ones are ``inf``, with their
    decimal logarithm kept in ``log10_transitions``.
    """

    grid_points: float
    states: float
    joint_speeds: float
    transitions: float
    memory_bytes: float
    log10_states: float
    log10_joint_speeds: float

    @property
    def _log10_memory(self) -> float:
        per_state = math.log10(self.memory_bytes / self.states) if math.isfinite(self.memory_bytes) else 1.5
        return self.log10_states + per_state

    @property
    def log10_transitions(self) -> float:
        return self.log10_states + self.log10_joint_speeds

    def describe(self) -> str:
        seconds = self.log10_transitions + math.log10(_SECONDS_PER_TRANSITION)
        return (
            f"{_count(self.states, self.log10_states)} joint states × "
            f"{_count(self.joint_speeds, self.log10_joint_speeds)} joint speeds = "
            f"{_scientific(self.log10_transitions)} transitions (roughly {_duration(seconds)}), "
            f"about {_scientific(self._log10_memory - math.log10(2**30), 3)} GiB"
        )


def _exp10(log10_value: float) -> float:
    return 10.0**log10_value if log10_value < 300 else math.inf


def _scientific(log10_value: float, digits: int = 3) -> str:
    """``10**log10_value`` printed without overflow (``3.4e+1200`` for huge values)."""
    if log10_value < 15:
        return f"{10.0**log10_value:.{digits}g}"
    exponent = math.floor(log10_value)
    return f"{10.0 ** (log10_value - exponent):.{digits}g}e+{exponent}"


def _count(value: float, log10_value: float) -> str:
    return f"{value:,.0f}" if value < 1e15 else _scientific(log10_value)


def _duration(log10_seconds: float) -> str:
    if log10_seconds > 12:
        return f"{_scientific(log10_seconds - math.log10(365 * 86400), 2)} years"
    seconds = 10.0**log10_seconds
    for unit, size in (("years", 365 * 86400), ("days", 86400), ("h", 3600), ("min", 60)):
        if seconds >= 2 * size:
            return f"{seconds / size:,.0f} {unit}"
    return f"{seconds:.0f} s"


_SECONDS_PER_TRANSITION = 2e-7
"""Measured order of magnitude on the project's machine (M2, 4 robots: 2.9e8 transitions in about 55 s)."""


def _log10_comb(top: float, k: int) -> float:
    """``log10 C(top, k) = Σ_{i<k} log10(top − i) − log10 k!`` for a possibly huge ``top`` (no big integers, no
    cancellation between huge ``lgamma`` values)."""
    return sum(math.log10(top - i) for i in range(k)) - math.lgamma(k + 1) / math.log(10)


def problem_size(scenario: Scenario, levels: int) -> ProblemSize:
    """Estimate states, transitions and peak memory of the exact solver (cheap: no grid, no big integers)."""
    n, m = scenario.n_robots, scenario.n_adversaries
    step = scenario.max_speed * scenario.dt / levels
    points = sum(max(0.0, math.ceil((scenario.route_length - s0) / step - 1e-9)) for s0 in set(scenario.start)) + 1.0
    log_states = _log10_comb(points + n - 1, n)
    log_joint = n * math.log10(levels + 1)
    states, joint = _exp10(log_states), _exp10(log_joint)
    if log_states < 15:
        states = float(comb(int(points) + n - 1, n))
    if log_joint < 15:
        joint = float((levels + 1) ** n)
    per_state = 8 + 8 + 2 * n + 8  # value, policy, grid indices, sweep order
    per_row = 2 * (n * (8 * 5 + 2 * m * 9) + 8 * 8)  # one transition's working arrays and their temporaries
    memory = states * per_state + _CHUNK_ROWS * per_row
    return ProblemSize(points, states, joint, states * joint, memory, log_states, log_joint)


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
    best_joint: np.ndarray  # (S,) index into joint_speeds of the optimal move, -1 at the goal
    joint_speeds: np.ndarray  # (J, n) speed levels, one per sorted robot slot
    size: ProblemSize
    seconds: float

    def __post_init__(self) -> None:
        self._rank = _Ranker(self.grid.size, self.scenario.n_robots)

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
            speeds[order] = self.grid.speeds[self.joint_speeds[joint]]
        return speeds

    def start_value(self) -> float:
        """The optimal cost from the scenario's start (the state looked up by grid index, not by position)."""
        return float(self.value[self._rank(np.sort(self.grid.start_index)[None, :])[0]])

    def cost_to_go(self, robot_positions: np.ndarray) -> float:
        return float(self.value[self.state_index(robot_positions)[0]])

    def rollout(self) -> np.ndarray:
        """Optimal speeds ``(T, n)`` from the start until every robot is at ``L`` (followed on grid indices)."""
        return _follow(self.grid, self.joint_speeds, self._rank, lambda rank, _: self.best_joint[rank])


def _follow(grid: PositionGrid, joint: np.ndarray, rank: _Ranker, choose) -> np.ndarray:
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
        levels[order] = joint[choose(int(rank(index[order][None, :])[0]), t)]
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
        raw_table, zone_table = cost.risk_and_zones(scenario, grid.values[None, :], np.array(z)[None, :])
        self.raw_t = np.ascontiguousarray(raw_table[0].T)  # (m, G)
        alpha = np.broadcast_to(cost.guard_alpha(scenario, grid.speeds), (grid.size, levels + 1))
        factor = cost.guard_factors(zone_table[0][:, None, :], alpha)  # (G, K+1, m)
        self.factor_t = np.ascontiguousarray(factor.reshape(-1, scenario.n_adversaries).T)  # (m, G·(K+1))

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


def _checked_size(scenario: Scenario, levels: int, max_transitions: float, memory_limit: float) -> ProblemSize:
    size = problem_size(scenario, levels)
    stages = scenario.n_robots * size.grid_points
    if stages > MAX_STAGES:
        raise ProblemTooLarge(
            f"exact solver refused {scenario.name} with {scenario.n_robots} robots and K = {levels}: the sweep has "
            f"{stages:.3g} stages (limit {MAX_STAGES:.0e}); use fewer robots or speed levels"
        )
    if size.transitions > max_transitions or size.memory_bytes > memory_limit:
        raise ProblemTooLarge(
            f"exact solver refused {scenario.name} with {scenario.n_robots} robots and K = {levels} "
            f"({levels + 1} speeds): {size.describe()} (limits {max_transitions:.3g} transitions, "
            f"{memory_limit / 2**30:.1f} GiB); use fewer robots or speed levels, or raise --max-transitions"
        )
    return size


def solve_lattice(
    scenario: Scenario,
    adversary_positions: Sequence[float],
    levels: int | None = None,
    max_transitions: float = MAX_TRANSITIONS,
    memory_limit: int = MEMORY_LIMIT_BYTES,
) -> ExactSolution:
    """Optimal cost-to-go over all joint states for one adversary placement (ignores ``max_steps``)."""
    t0 = time.perf_counter()
    levels = check_levels(scenario, levels)
    z = scenario.check_adversary_positions(adversary_positions)
    size = _checked_size(scenario, levels, max_transitions, memory_limit)
    model = _JointModel(scenario, z, levels)
    value = np.full(len(model.states), np.inf)
    best = np.full(len(model.states), -1, dtype=np.int32)
    value[model.goal] = 0.0
    n_joint = len(model.joint)
    for ranks, next_rank, step_cost in model.transitions():
        total = (step_cost + value[next_rank]).reshape(len(ranks), n_joint)
        choice = total.argmin(axis=1)
        value[ranks] = total[np.arange(len(ranks)), choice]
        best[ranks] = choice
    return ExactSolution(scenario, z, model.grid, value, best, model.joint, size, time.perf_counter() - t0)


def solve_horizon(
    scenario: Scenario,
    adversary_positions: Sequence[float],
    levels: int | None = None,
    max_transitions: float = MAX_TRANSITIONS,
    memory_limit: int = MEMORY_LIMIT_BYTES,
) -> tuple[np.ndarray, float]:
    """The optimal plan that brings every robot to ``L`` within ``max_steps`` steps, and its cost.

    Backward induction over time layers on stored transitions: ``V_t(s)`` is the least cost to finish from ``s``
    within ``t`` steps. Used when the unconstrained optimum needs more than ``max_steps`` steps.
    """
    levels = check_levels(scenario, levels)
    z = scenario.check_adversary_positions(adversary_positions)
    size = _checked_size(scenario, levels, max_transitions, memory_limit)
    layer_work = size.transitions * scenario.max_steps * _LAYER_COST
    if layer_work > max_transitions:
        raise ProblemTooLarge(
            f"the optimum within max_steps = {scenario.max_steps} needs {scenario.max_steps} sweeps over "
            f"{size.transitions:.3g} transitions (like {layer_work:.3g} transitions, limit {max_transitions:.3g}); "
            "raise max_steps, use fewer robots or speed levels, or raise --max-transitions"
        )
    stored = size.transitions * 16 + size.states * scenario.max_steps * 12
    if stored + size.memory_bytes > memory_limit:
        raise ProblemTooLarge(
            f"the optimum within max_steps = {scenario.max_steps} needs the transitions stored: about "
            f"{(stored + size.memory_bytes) / 2**30:.1f} GiB (limit {memory_limit / 2**30:.1f} GiB)"
        )
    model = _JointModel(scenario, z, levels)
    chunks = list(model.transitions())
    n_joint = len(model.joint)
    value = np.full(len(model.states), np.inf)
    value[model.goal] = 0.0
    layers = []  # layers[t-1][s]: the optimal joint speed from s with t steps left
    for _ in range(scenario.max_steps):
        new_value = value.copy()
        best = np.full(len(model.states), -1, dtype=np.int32)
        for ranks, next_rank, step_cost in chunks:
            total = (step_cost + value[next_rank]).reshape(len(ranks), n_joint)
            choice = total.argmin(axis=1)
            new_value[ranks] = total[np.arange(len(ranks)), choice]
            best[ranks] = choice
        layers.append(best)
        value = new_value
    optimum = float(value[model.start])
    if not np.isfinite(optimum):
        raise CovermoveError(
            f"max_steps: no plan on this speed lattice brings every robot to L within {scenario.max_steps} steps"
        )
    # Forward from the start: at step t, max_steps − t steps are left.
    speeds = _follow(model.grid, model.joint, model.rank, lambda rank, t: layers[scenario.max_steps - t - 1][rank])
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
    max_transitions: float = MAX_TRANSITIONS,
    memory_limit: int = MEMORY_LIMIT_BYTES,
) -> Plan:
    """The optimal crossing over the speed lattice: every robot reaches ``L`` within ``max_steps``.

    ``lower_bound`` is the optimum itself (the value function at the start), so the gap is 0: the certificate is
    the dynamic programme. The replayed cost must equal it.
    """
    solution = solve_lattice(scenario, adversary_positions, speed_levels, max_transitions, memory_limit)
    speeds = solution.rollout()
    optimum = solution.start_value()
    horizon_bound = len(speeds) > scenario.max_steps
    if horizon_bound:  # the unconstrained optimum is too slow: solve over time layers
        speeds, optimum = solve_horizon(scenario, adversary_positions, speed_levels, max_transitions, memory_limit)
    levels = check_levels(scenario, speed_levels)
    details = {
        "speed_levels": levels,
        "speeds": [float(v) for v in solution.grid.speeds],
        "grid_points": int(solution.size.grid_points),
        "joint_states": int(solution.size.states),
        "transitions": int(solution.size.transitions),
        "horizon_binding": horizon_bound,
        "unfinished_bound": unfinished_bound(scenario),
    }
    return Plan(speeds=speeds, guards=None, lower_bound=optimum, objective=optimum, details=details)


def policy(
    scenario: Scenario, speed_levels: int | None = None, max_transitions: float = MAX_TRANSITIONS
) -> ExactPolicy:
    """The closed-loop optimum (the method registry's feedback policy for ``exact``).

    It is the stationary optimum, which ignores ``max_steps``: where the horizon binds already at the reference
    placement it is refused (the open-loop plan then solves over time layers). After an adversary moves, a
    re-planned crossing that needs more steps than are left ends unfinished, and is reported so.
    """
    closed = ExactPolicy(scenario, speed_levels, max_transitions)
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

    Call it as a :data:`covermove.trajectory.Policy`: ``policy(robot_positions, adversary_positions, t)``.
    """

    def __init__(
        self, scenario: Scenario, speed_levels: int | None = None, max_transitions: float = MAX_TRANSITIONS
    ) -> None:
        from covermove.methods import MAX_TRANSITIONS as TRANSITIONS_OPTION

        self.scenario = scenario
        self.speed_levels = check_levels(scenario, speed_levels)
        self.max_transitions = TRANSITIONS_OPTION.check(max_transitions)
        self._solutions: dict[tuple[float, ...], ExactSolution] = {}

    def solution(self, adversary_positions: Sequence[float]) -> ExactSolution:
        key = self.scenario.check_adversary_positions(adversary_positions)
        if key not in self._solutions:
            self._solutions[key] = solve_lattice(self.scenario, key, self.speed_levels, self.max_transitions)
        return self._solutions[key]

    def __call__(self, robot_positions: np.ndarray, adversary_positions: np.ndarray, t: int) -> tuple[np.ndarray, None]:
        return self.solution(adversary_positions).action(robot_positions), None
