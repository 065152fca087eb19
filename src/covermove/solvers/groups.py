"""The group planner (docs/model.md §3.5): the exact optimum over the plans in which the robots move in at most
``K`` groups.

A *split* of the team is a partition of ``n`` into at most ``K`` group sizes. Under a split, each group is a fixed
set of robots that share position and speed at every step; its robots may guard different adversaries. Groups
never split or merge (two groups may stand on one cell and move alike for a while, but stay two groups). For each
split the planner solves the dynamic programme over the groups' joint positions with the compiled kernel of the
exact solver (one slot per group, weighted by its size; groups of equal size are interchangeable) and returns
the best split's plan.

Every grouped plan is a crossing, so its cost bounds the team optimum from above; the two are equal whenever an
optimal plan moves the robots in at most ``K`` groups (always when ``n ≤ K``). The plan's guards are the exact
best of each step (:func:`best_group_guards`), and it is replayed through the cost model like every method.
"""

from __future__ import annotations

import itertools
import math
import time
from collections.abc import Iterator, Sequence
from dataclasses import dataclass

import numpy as np

from covermove.errors import CovermoveError, ProblemTooLarge
from covermove.route import cost
from covermove.route.scenario import Scenario
from covermove.solvers.lattice import (
    CANDIDATE_LIMIT,
    MEMORY_LIMIT_BYTES,
    CostTables,
    PositionGrid,
    SlotLayout,
    SweepModel,
    check_levels,
    contest,
    coset_counts,
    duration,
    slot_choices,
    threads,
)
from covermove.solvers.result import Plan

DEFAULT_GROUPS = 3
MAX_TEAM = 64
"""The largest team the group planner takes."""
MAX_TRANSITIONS = 2e10
"""Default refusal threshold: the transitions of all splits together."""
MAX_SPLITS = 10_000
"""The most splits the planner walks (each is a sweep of its own); more are refused before any is listed."""
_KERNEL_NS = (100.0, 0.0, 37.0)
"""CPU nanoseconds per transition: ``a + b·m + c·E[guard work]`` (see :func:`problem_size`), fitted on the
project's 2-core machine to the sweep times of 47 splits of M1–M3 with 8–16 robots (within 25 % on all but the
smallest)."""
_NS_PER_STATE = 400.0
_OVERHEAD_SECONDS = 1.0
_PARALLEL_EFFICIENCY = 0.9


def splits(n: int, groups: int) -> list[tuple[int, ...]]:
    """Every split of ``n`` robots into at most ``groups`` group sizes, each sorted heaviest first."""
    out: list[tuple[int, ...]] = []

    def extend(left: int, largest: int, parts: tuple[int, ...]) -> None:
        if left == 0:
            out.append(parts)
            return
        if len(parts) == groups:
            return
        for size in range(min(left, largest), 0, -1):
            extend(left - size, size, (*parts, size))

    extend(n, n, ())
    return out


def split_counts(n: int, groups: int) -> list[int]:
    """How many splits of ``n`` robots have exactly ``j`` groups, for ``j = 0 … groups``: the partitions of ``n``
    into ``j`` parts, by the recurrence ``p(n, j) = p(n − 1, j − 1) + p(n − j, j)`` (no split is listed)."""
    groups = min(groups, n)
    table = [[0] * (groups + 1) for _ in range(n + 1)]
    table[0][0] = 1
    for total in range(1, n + 1):
        for parts in range(1, min(total, groups) + 1):
            table[total][parts] = table[total - 1][parts - 1] + table[total - parts][parts]
    return table[n]


def split_count(n: int, groups: int) -> int:
    """How many splits :func:`splits` lists: the partitions of ``n`` into at most ``groups`` parts."""
    return sum(split_counts(n, groups))


def _multisets(items: float, k: int) -> float:
    return float(math.comb(round(items) + k - 1, k)) if items < 1e15 else math.inf


@dataclass(frozen=True)
class GroupProblemSize:
    """The group planner's work, known before any work is done: summed over every split of the team.

    Where there are more than :data:`MAX_SPLITS` splits they are counted, not listed, and the sizes are lower
    bounds (``at_least``): each split of ``j`` groups has at least as many joint states and transitions as ``j``
    interchangeable groups.
    """

    splits: int
    states: float  # summed over the splits
    largest_states: float  # of the largest split (the planner keeps one split's tables at a time)
    transitions: float
    memory_bytes: float
    seconds: float  # estimated wall time
    at_least: bool = False

    def describe(self) -> str:
        """One line: the splits, states and transitions, the estimated wall time and the peak memory."""
        bound = "at least " if self.at_least else ""
        return (
            f"{self.splits:,} splits, {bound}{_shown(self.states)} joint states and {bound}{self.transitions:.3g} "
            f"transitions in all (roughly {bound}{duration(self.seconds)}), about {bound}"
            f"{self.memory_bytes / 2**30:.2g} GiB"
        )


def _shown(count: float) -> str:
    return f"{count:,.0f}" if count < 1e15 else f"{count:.3g}"


def problem_size(scenario: Scenario, groups: int = DEFAULT_GROUPS, speed_levels: int | None = None) -> GroupProblemSize:
    """Estimate states, transitions, peak memory and wall time of :func:`plan` (cheap: no grid is built, and no
    split is listed where there are more than :data:`MAX_SPLITS`). No limit is checked (:func:`estimate` does).

    ``size.seconds`` is the estimated wall time (the kernel's one-time compilation, cached afterwards, excluded).
    """
    levels = check_levels(scenario, speed_levels)
    groups = _check_groups(groups)
    n, m = scenario.n_robots, scenario.n_adversaries
    step = scenario.max_speed * scenario.dt / levels
    counts = coset_counts(scenario, step)
    cells = sum(counts) + 1.0
    pairs = slot_choices(counts, levels)
    a, b, c = _KERNEL_NS
    count = split_count(n, groups)
    if count > MAX_SPLITS:
        return _lower_bound(n, groups, count, cells, pairs)
    share, targets = contest(scenario, levels)
    r = max(2, round(targets))
    total_states = total_transitions = largest = cpu = 0.0
    for split in splits(n, min(groups, n)):
        sizes = [split.count(w) for w in sorted(set(split), reverse=True)]
        states = math.prod(_multisets(cells, s) for s in sizes)
        transitions = math.prod(_multisets(pairs, s) for s in sizes)
        # guard work per transition: the outer groups' ways to split over contested targets, and slot 0's greedy
        candidates = math.prod(1.0 + share * (math.comb(w + r - 1, r - 1) - 1) for w in split[1:])
        work = candidates * (1.0 + share * split[0])
        total_states += states
        total_transitions += transitions
        largest = max(largest, states)
        cpu += transitions * (a + b * m + c * work) * 1e-9 + states * _NS_PER_STATE * 1e-9
    memory = largest * 24 + 150 * 2**20
    seconds = cpu / (_PARALLEL_EFFICIENCY * threads()) + _OVERHEAD_SECONDS
    return GroupProblemSize(count, total_states, largest, total_transitions, memory, seconds)


def _lower_bound(n: int, groups: int, count: int, cells: float, pairs: float) -> GroupProblemSize:
    """Sizes at least those of ``count`` splits, from how many have each number of groups (none is listed): the
    fewest states and transitions of a ``j``-group split are those of ``j`` interchangeable groups."""
    per_groups = split_counts(n, groups)
    states = sum(k * _multisets(cells, j) for j, k in enumerate(per_groups) if k)
    transitions = sum(k * _multisets(pairs, j) for j, k in enumerate(per_groups) if k)
    largest = max(_multisets(cells, j) for j, k in enumerate(per_groups) if k)
    cpu = transitions * _KERNEL_NS[0] * 1e-9
    seconds = cpu / (_PARALLEL_EFFICIENCY * threads()) + _OVERHEAD_SECONDS
    return GroupProblemSize(count, states, largest, transitions, largest * 24 + 150 * 2**20, seconds, at_least=True)


def estimate(
    scenario: Scenario,
    groups: int = DEFAULT_GROUPS,
    speed_levels: int | None = None,
    max_transitions: float | None = None,
    memory_limit: float = MEMORY_LIMIT_BYTES,
) -> GroupProblemSize:
    """The work of :func:`plan` with these options, before any is done.

    Raises :class:`~covermove.errors.ProblemTooLarge` (one line, with the estimate) above :data:`MAX_TEAM`
    robots, :data:`MAX_SPLITS` splits, ``max_transitions`` over all splits (default :data:`MAX_TRANSITIONS`) or
    ``memory_limit`` bytes, and :class:`~covermove.errors.CovermoveError` where the robots do not share a start or
    an option is bad. :func:`plan` applies this same check first, so an estimate and a solve never disagree.
    """
    from covermove.methods import MAX_TRANSITIONS as TRANSITIONS_OPTION
    from covermove.methods import check_memory_limit

    levels = check_levels(scenario, speed_levels)
    groups = _check_groups(groups)
    limit = MAX_TRANSITIONS if max_transitions is None else TRANSITIONS_OPTION.check(max_transitions)
    memory_limit = check_memory_limit(memory_limit)
    _check_team(scenario)
    size = problem_size(scenario, groups, levels)
    what = f"group planner refused {scenario.name} with {scenario.n_robots} robots in at most {groups} groups"
    if size.splits > MAX_SPLITS:
        raise ProblemTooLarge(
            f"{what}: {size.describe()} (limit {MAX_SPLITS:,} splits); use fewer groups (docs/model.md §3.5)"
        )
    if size.transitions > limit or size.memory_bytes > memory_limit:
        raise ProblemTooLarge(
            f"{what} and K = {levels}: {size.describe()} (limits {limit:.3g} transitions, "
            f"{memory_limit / 2**30:.1f} GiB); use fewer groups or speed levels, or raise --max-transitions"
        )
    return size


def _check_groups(groups: int) -> int:
    from covermove.methods import GROUPS

    return GROUPS.check(groups)


def _check_team(scenario: Scenario) -> None:
    if len(set(scenario.start)) > 1:
        raise CovermoveError(
            "the group planner needs every robot to start at the same position (a group shares its position; "
            "docs/model.md §3.5)"
        )
    if scenario.n_robots > MAX_TEAM:
        raise ProblemTooLarge(
            f"group planner refused {scenario.name} with {scenario.n_robots} robots: it takes at most {MAX_TEAM}"
        )


# --------------------------------------------------------------------------- one split


@dataclass
class SplitSolution:
    """The value function and best joint speeds of one split, over every joint state of its groups."""

    split: tuple[int, ...]
    model: SweepModel
    value: np.ndarray
    best: np.ndarray

    @property
    def grid(self) -> PositionGrid:
        return self.model.grid

    @property
    def robot_slot(self) -> np.ndarray:
        """The group (slot) of each robot: robots ``0 … split[0]−1`` form group 0, and so on."""
        return np.repeat(np.arange(len(self.split)), self.split)

    def start_cells(self) -> np.ndarray:
        return np.full(len(self.split), self.grid.start_index[0], dtype=np.int64)

    def start_value(self) -> float:
        return float(self.value[self.model.layout.rank(self.start_cells())[0]])

    def slot_cells(self, robot_positions: np.ndarray) -> np.ndarray:
        """Each group's grid cell from the robots' positions; the robots of a group must stand together."""
        positions = np.asarray(robot_positions, dtype=np.float64)
        grid = self.grid
        idx = np.minimum(np.searchsorted(grid.values, positions - 1e-9), grid.size - 1)
        if not np.allclose(grid.values[idx], positions, atol=1e-7):
            raise CovermoveError(f"robot positions {positions.tolist()} are not on the planner's speed lattice")
        slot = self.robot_slot
        cells = np.empty(len(self.split), dtype=np.int64)
        for k in range(len(self.split)):
            mine = idx[slot == k]
            if np.any(mine != mine[0]):
                raise CovermoveError(
                    f"robot positions {positions.tolist()} do not keep the groups {list(self.split)} together"
                )
            cells[k] = mine[0]
        return cells

    def slot_levels(self, cells: np.ndarray, joint_of) -> np.ndarray:
        """The speed level of each group (in group order) chosen at the state of ``cells``."""
        rank, order = self.model.layout.rank(cells)
        joint = joint_of(rank)
        levels = np.zeros(len(self.split), dtype=np.int64)
        if joint >= 0:
            levels[order] = self.model.decode(joint)
        return levels

    def action(self, robot_positions: np.ndarray) -> np.ndarray:
        """The robots' speeds from the given positions (their groups' optimal speeds)."""
        levels = self.slot_levels(self.slot_cells(robot_positions), lambda rank: int(self.best[rank]))
        return self.grid.speeds[levels[self.robot_slot]]

    def rollout(self, layers: list[np.ndarray] | None = None) -> np.ndarray:
        """The robots' speeds ``(T, n)`` from the start to ``L``: the stationary optimum, or with ``layers`` (the
        best joint per state for ``1 … H`` steps left) the optimum within ``H`` steps."""
        grid, cells, rows = self.grid, self.start_cells(), []
        finish = grid.finish_index
        horizon = len(layers) if layers is not None else None
        for t in range(len(self.split) * grid.size + 1):
            if np.all(cells == finish):
                return np.array(rows).reshape(-1, sum(self.split))
            if layers is None:
                levels = self.slot_levels(cells, lambda rank: int(self.best[rank]))
            else:
                layer = layers[horizon - t - 1]
                levels = self.slot_levels(cells, lambda rank, layer=layer: int(layer[rank]))
            rows.append(grid.speeds[levels[self.robot_slot]])
            cells = grid.next_index[cells, levels]
        raise RuntimeError("the grouped plan did not reach the goal")  # unreachable: every step moves a group


def _split_model(scenario: Scenario, grid: PositionGrid, tables: CostTables, split: tuple[int, ...]) -> SweepModel:
    return SweepModel(SlotLayout.build(split, grid.size), grid, tables, scenario)


def solve_split(
    scenario: Scenario, adversary_positions: Sequence[float], split: Sequence[int], speed_levels: int | None = None
) -> SplitSolution:
    """The optimum over the plans of one split (group sizes, heaviest first), ignoring ``max_steps``."""
    levels = check_levels(scenario, speed_levels)
    _check_team(scenario)
    split = tuple(sorted((int(w) for w in split), reverse=True))
    if sum(split) != scenario.n_robots or min(split) < 1:
        raise CovermoveError(f"a split must divide the {scenario.n_robots} robots into groups, got {list(split)}")
    z = scenario.check_adversary_positions(adversary_positions)
    grid = PositionGrid.build(scenario, levels)
    model = _split_model(scenario, grid, CostTables.build(scenario, grid, z), split)
    value, best = model.sweep()
    return SplitSolution(split, model, value, best)


# --------------------------------------------------------------------------- guards of a grouped step


def best_group_guards(
    scenario: Scenario, next_positions: np.ndarray, speeds: np.ndarray, adversary_positions: Sequence[float]
) -> np.ndarray:
    """The exact best guards ``(n,)`` of one step (docs/model.md §3.3), for robots that come in a few groups.

    Robots with equal guard factors are interchangeable: only how many of each kind guard each adversary matters.
    The kinds with one useful target take it; the compositions of every contested kind but the largest are
    enumerated, and the largest is placed by the greedy rule (exact for interchangeable robots). The factors and
    risks are the cost model's (:func:`covermove.route.cost.risk_and_zones`, :func:`~covermove.route.cost.guard_alpha`,
    :func:`~covermove.route.cost.guard_factors`); ``-1`` marks a robot whose guard cannot lower the risk.
    """
    z = np.asarray(adversary_positions, dtype=np.float64)
    raw, in_zone = cost.risk_and_zones(scenario, np.asarray(next_positions, dtype=np.float64)[None], z[None])
    factor = cost.guard_factors(in_zone[0], cost.guard_alpha(scenario, np.asarray(speeds, dtype=np.float64)))
    total = raw[0].sum(axis=0)  # (m,)
    useful = (factor < 1.0) & (total > 0)
    guards = np.full(len(factor), cost.NO_GUARD, dtype=np.int64)
    terms = total.copy()
    kinds: dict[bytes, list[int]] = {}
    for k in range(len(factor)):
        targets = np.flatnonzero(useful[k])
        if len(targets) == 1:
            guards[k] = targets[0]
            terms[targets[0]] *= factor[k, targets[0]]
        elif len(targets) >= 2:
            kinds.setdefault(np.where(useful[k], factor[k], 1.0).tobytes(), []).append(k)
    if not kinds:
        return guards
    groups = [(np.array(robots), np.flatnonzero(useful[robots[0]])) for robots in kinds.values()]
    groups.sort(key=lambda g: -math.comb(len(g[0]) + len(g[1]) - 1, len(g[1]) - 1))
    heavy, others = groups[0], groups[1:]
    options = [_compositions(len(robots), len(targets)) for robots, targets in others]
    if math.prod(len(o) for o in options) > CANDIDATE_LIMIT:
        raise ProblemTooLarge(
            f"group guard search: {len(kinds)} kinds of robots compete for overlapping zones "
            f"({math.prod(len(o) for o in options):,} candidates, limit {CANDIDATE_LIMIT:,})"
        )
    best_value, best_choice = math.inf, None
    h_robots, h_targets = heavy
    h_factor = factor[h_robots[0], h_targets]
    for choice in itertools.product(*options):
        weight = terms.copy()
        for (robots, targets), counts in zip(others, choice, strict=True):
            weight[targets] *= factor[robots[0], targets] ** np.array(counts)
        counts = np.zeros(len(h_targets), dtype=np.int64)
        for _ in range(len(h_robots)):  # the greedy rule: each robot to the largest remaining gain
            gains = weight[h_targets] * (1.0 - h_factor)
            pick = int(np.argmax(gains))
            counts[pick] += 1
            weight[h_targets[pick]] *= h_factor[pick]
        value = float(weight.sum())
        if value < best_value:
            best_value, best_choice = value, (choice, counts)
    assert best_choice is not None
    for (robots, targets), counts in zip([*others, heavy], [*best_choice[0], best_choice[1]], strict=True):
        guards[robots] = np.repeat(targets, counts)
    return guards


def _compositions(total: int, parts: int) -> list[tuple[int, ...]]:
    """Every way to write ``total`` as an ordered sum of ``parts`` non-negative integers."""
    return [
        tuple(b - a - 1 for a, b in itertools.pairwise((-1, *cut, total + parts - 1)))
        for cut in itertools.combinations(range(total + parts - 1), parts - 1)
    ]


def _guards_for(scenario: Scenario, z: Sequence[float], speeds: np.ndarray) -> np.ndarray:
    """The best guards of every step of a plan (positions followed through :func:`covermove.route.cost.move`)."""
    positions = scenario.start_positions.copy()
    rows = []
    for v in speeds:
        nxt = cost.move(scenario, positions[None], v[None])[0]
        rows.append(best_group_guards(scenario, nxt, v, z))
        positions = nxt
    return np.array(rows, dtype=np.int64).reshape(len(speeds), scenario.n_robots)


# --------------------------------------------------------------------------- the planner


@dataclass
class GroupResult:
    """The best split for one placement, its value, its plan and the stationary value of every split."""

    solution: SplitSolution
    value: float
    speeds: np.ndarray
    split_values: dict[tuple[int, ...], float]
    horizon_binding: bool


def solve_splits(
    scenario: Scenario,
    adversary_positions: Sequence[float],
    groups: int = DEFAULT_GROUPS,
    speed_levels: int | None = None,
    max_transitions: float | None = None,
    memory_limit: float = MEMORY_LIMIT_BYTES,
) -> list[SplitSolution]:
    """The stationary optimum of **every** split (the value function and best joint speeds over its groups' joint
    states), ignoring ``max_steps``: what the group planner knows at any state whose robots stand in at most
    ``groups`` groups (a learner's teacher, :mod:`covermove.learning.teacher`)."""
    grid, tables, groups = _prepared(scenario, adversary_positions, groups, speed_levels, max_transitions, memory_limit)
    return list(_stationary(scenario, grid, tables, groups))


def _prepared(
    scenario: Scenario,
    adversary_positions: Sequence[float],
    groups: int,
    speed_levels: int | None,
    max_transitions: float | None,
    memory_limit: float,
) -> tuple[PositionGrid, CostTables, int]:
    """After the up-front estimate: the lattice, the placement's cost tables and the checked group count."""
    estimate(scenario, groups, speed_levels, max_transitions, memory_limit)
    levels, groups = check_levels(scenario, speed_levels), _check_groups(groups)
    z = scenario.check_adversary_positions(adversary_positions)
    grid = PositionGrid.build(scenario, levels)
    return grid, CostTables.build(scenario, grid, z), groups


def _stationary(scenario: Scenario, grid: PositionGrid, tables: CostTables, groups: int) -> Iterator[SplitSolution]:
    """Every split's stationary solution, one at a time, in the order of :func:`splits`."""
    for split in splits(scenario.n_robots, groups):
        model = _split_model(scenario, grid, tables, split)
        value, choice = model.sweep()
        yield SplitSolution(split, model, value, choice)


def solve_groups(
    scenario: Scenario,
    adversary_positions: Sequence[float],
    groups: int = DEFAULT_GROUPS,
    speed_levels: int | None = None,
    max_transitions: float | None = None,
    memory_limit: float = MEMORY_LIMIT_BYTES,
) -> GroupResult:
    """The best grouped crossing within ``max_steps``: every split is solved; where the best split's stationary
    optimum is too long, splits are solved over time layers in order of their stationary value (a lower bound on
    their constrained value) until no split left can do better."""
    grid, tables, groups = _prepared(scenario, adversary_positions, groups, speed_levels, max_transitions, memory_limit)
    values: dict[tuple[int, ...], float] = {}
    best: SplitSolution | None = None
    for solution in _stationary(scenario, grid, tables, groups):
        split = solution.split
        values[split] = solution.start_value()
        if best is None or values[split] < values[best.split] - 1e-12 * max(1.0, abs(values[split])):
            best = solution
    assert best is not None
    speeds = best.rollout()
    if len(speeds) <= scenario.max_steps:
        return GroupResult(best, values[best.split], speeds, values, False)
    horizon = scenario.max_steps
    winner: tuple[float, SplitSolution, np.ndarray] | None = None
    for split in sorted(values, key=values.__getitem__):
        if winner is not None and values[split] >= winner[0]:
            break  # its constrained value is at least its stationary one
        model = _split_model(scenario, grid, tables, split)
        value, layers = model.layers(horizon)
        start = model.layout.rank(np.full(len(split), grid.start_index[0]))[0]
        if np.isfinite(value[start]) and (winner is None or value[start] < winner[0]):
            solution = SplitSolution(split, model, value, layers[-1])
            winner = (float(value[start]), solution, solution.rollout(layers))
    if winner is None:
        raise CovermoveError(
            f"max_steps: no grouped plan on this speed lattice brings every robot to L within {horizon} steps"
        )
    return GroupResult(winner[1], winner[0], winner[2], values, True)


def plan(
    scenario: Scenario,
    adversary_positions: Sequence[float],
    groups: int = DEFAULT_GROUPS,
    speed_levels: int | None = None,
    max_transitions: float | None = None,
    memory_limit: float = MEMORY_LIMIT_BYTES,
) -> Plan:
    """The best crossing in which the robots move in at most ``groups`` groups (docs/model.md §3.5).

    An upper bound on the team optimum over the lattice, equal to it where an optimal plan uses at most
    ``groups`` groups. No lower bound is claimed. Refused as :func:`estimate` refuses.
    """
    t0 = time.perf_counter()
    size = estimate(scenario, groups, speed_levels, max_transitions, memory_limit)
    result = solve_groups(scenario, adversary_positions, groups, speed_levels, max_transitions, memory_limit)
    z = scenario.check_adversary_positions(adversary_positions)
    guards = _guards_for(scenario, z, result.speeds)
    ranked = sorted(result.split_values.items(), key=lambda item: item[1])
    details = {
        "groups": _check_groups(groups),
        "split": list(result.solution.split),
        "splits": len(result.split_values),
        "split_costs": {"+".join(map(str, split)): value for split, value in ranked[:5]},
        "speed_levels": check_levels(scenario, speed_levels),
        "joint_states": int(size.states),
        "transitions": int(size.transitions),
        "horizon_binding": result.horizon_binding,
        "seconds": time.perf_counter() - t0,
    }
    return Plan(speeds=result.speeds, guards=guards, objective=result.value, details=details)


def policy(
    scenario: Scenario,
    groups: int = DEFAULT_GROUPS,
    speed_levels: int | None = None,
    max_transitions: float | None = None,
) -> GroupPolicy:
    """The closed-loop group planner (the method registry's feedback policy for ``groups``)."""
    closed = GroupPolicy(scenario, groups, speed_levels, max_transitions)
    result = closed.result(scenario.reference_positions)
    if result.horizon_binding:
        raise CovermoveError(
            f"max_steps: the closed-loop grouped optimum needs more than max_steps = {scenario.max_steps} steps here "
            "(it ignores the horizon); raise max_steps, or plan open-loop"
        )
    return closed


class GroupPolicy:
    """Closed-loop grouped plan: the groups (the best split at the placement seen at the first step) stay fixed;
    every step looks their optimal speeds up in that split's value function for the current placement, re-planning
    when an adversary moves. Guards are the exact best of each step.

    Call it as a :data:`covermove.route.trajectory.Policy`: ``policy(robot_positions, adversary_positions, t)``.
    """

    def __init__(
        self,
        scenario: Scenario,
        groups: int = DEFAULT_GROUPS,
        speed_levels: int | None = None,
        max_transitions: float | None = None,
    ) -> None:
        estimate(scenario, groups, speed_levels, max_transitions)  # refused at once, as plan() is
        self.scenario = scenario
        self.groups = _check_groups(groups)
        self.speed_levels = check_levels(scenario, speed_levels)
        self.max_transitions = max_transitions
        self._results: dict[tuple[float, ...], GroupResult] = {}
        self._splits: dict[tuple[tuple[float, ...], tuple[int, ...]], SplitSolution] = {}
        self.split: tuple[int, ...] | None = None

    def result(self, adversary_positions: Sequence[float]) -> GroupResult:
        key = self.scenario.check_adversary_positions(adversary_positions)
        if key not in self._results:
            self._results[key] = solve_groups(self.scenario, key, self.groups, self.speed_levels, self.max_transitions)
            solution = self._results[key].solution
            self._splits[(key, solution.split)] = solution
        return self._results[key]

    def solution(self, adversary_positions: Sequence[float], split: tuple[int, ...]) -> SplitSolution:
        key = self.scenario.check_adversary_positions(adversary_positions)
        if (key, split) not in self._splits:
            self._splits[(key, split)] = solve_split(self.scenario, key, split, self.speed_levels)
        return self._splits[(key, split)]

    def __call__(
        self, robot_positions: np.ndarray, adversary_positions: np.ndarray, t: int
    ) -> tuple[np.ndarray, np.ndarray]:
        z = tuple(float(v) for v in adversary_positions)
        if t == 0 or self.split is None:  # a new episode: choose the groups
            self.split = self.result(z).solution.split
        speeds = self.solution(z, self.split).action(robot_positions)
        positions = np.asarray(robot_positions, dtype=np.float64)
        nxt = cost.move(self.scenario, positions[None], speeds[None])[0]
        return speeds, best_group_guards(self.scenario, nxt, speeds, z)
