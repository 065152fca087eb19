"""Trajectories: a plan replayed through the cost model, and closed-loop roll-outs of a policy."""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from covermove import checks
from covermove.errors import PlanError
from covermove.route import cost
from covermove.route.scenario import Scenario


@dataclass(frozen=True)
class Trajectory:
    """One episode: ``steps + 1`` rows of robot positions (start included), ``steps`` rows of actions and costs.

    ``adversary_positions`` has one row per step (the placement during that step), so an adversary that moves
    mid-episode is recorded. An episode is a *crossing* only if it is :attr:`finished` (docs/model.md §2.7).
    """

    robot_positions: np.ndarray  # (T+1, n)
    speeds: np.ndarray  # (T, n)
    guards: np.ndarray  # (T, n), -1 = no guard
    adversary_positions: np.ndarray  # (T, m)
    risk: np.ndarray  # (T,) the risk part of each step's cost
    time_penalty: np.ndarray  # (T,) the time-penalty part of each step's cost
    route_length: float

    @property
    def steps(self) -> int:
        return len(self.speeds)

    @property
    def step_cost(self) -> np.ndarray:
        return self.risk + self.time_penalty

    @property
    def cost(self) -> float:
        """Team cost ``J = Σ_t cost_t`` (for an unfinished episode, the cost accumulated so far)."""
        return float(self.step_cost.sum())

    @property
    def total_risk(self) -> float:
        return float(self.risk.sum())

    @property
    def total_time_penalty(self) -> float:
        return float(self.time_penalty.sum())

    @property
    def finished(self) -> bool:
        """Whether every robot reached the end of the route."""
        return bool(np.all(self.robot_positions[-1] >= self.route_length))

    @property
    def robot_final_positions(self) -> np.ndarray:
        """How far each robot got, ``(n,)``."""
        return self.robot_positions[-1].copy()

    def to_dict(self) -> dict[str, list]:
        """The ``trajectory`` object of the JSON output (docs/model.md §8), numbers as plain Python values."""
        return {
            "positions": _plain(self.robot_positions),
            "speeds": _plain(self.speeds),
            "guards": self.guards.astype(int).tolist(),
        }


def _plain(array: np.ndarray) -> list:
    """Floats that are integers print as integers (``3`` not ``3.0``); the rest as floats."""
    return [[int(x) if float(x).is_integer() else float(x) for x in row] for row in np.asarray(array)]


def _check_steps(scenario: Scenario, max_steps: Any) -> int:
    """A horizon for a roll-out: an integer in ``0..scenario.max_steps`` (``None`` = the scenario's)."""
    if max_steps is None:
        return scenario.max_steps
    problem = checks.COUNT.problem(max_steps)
    if problem is not None:
        raise PlanError(f"max_steps {problem}")
    return min(int(max_steps), scenario.max_steps)


def _rows(values: Sequence[Sequence[float]] | np.ndarray, n: int, what: str, dtype: type | None) -> np.ndarray:
    """A plan's rows as a ``(T, n)`` array, one value per robot in every row."""
    try:
        array = np.asarray(values)
    except (TypeError, ValueError, RecursionError):
        raise PlanError(f"{what}: expected one row of {n} numbers per step") from None
    if array.size == 0:
        return np.zeros((0, n), dtype=dtype or np.int64)
    if array.dtype.kind not in "iuf":
        raise PlanError(f"{what}: expected one row of {n} numbers per step")
    if dtype is not None:
        array = array.astype(dtype)
    if array.ndim != 2 or array.shape[1] != n:
        raise PlanError(f"{what}: expected rows of {n} values (one per robot), got shape {array.shape}")
    return array


def replay(
    scenario: Scenario,
    adversary_positions: Sequence[float] | np.ndarray | None,
    speeds: Sequence[Sequence[float]] | np.ndarray,
    guards: Sequence[Sequence[int]] | np.ndarray | None = None,
) -> Trajectory:
    """Replay a plan through the cost model and return its trajectory and cost.

    ``adversary_positions``: one placement, or one row per step (a shorter schedule holds its last row;
    ``None`` = the reference). ``speeds`` and ``guards`` have one row per step; ``guards=None`` takes the best
    guards of each step. The plan is applied as given (docs/model.md §2.5). It may stop before the robots finish
    (the trajectory is then unfinished), but not go on after they all have, nor past ``max_steps``.
    """
    n = scenario.n_robots
    speeds = _rows(speeds, n, "speeds", np.float64)
    steps = len(speeds)
    if steps > scenario.max_steps:
        raise PlanError(f"the plan has {steps} steps, more than max_steps = {scenario.max_steps}")
    if guards is not None:
        guards = _rows(guards, n, "guards", None)
        if len(guards) != steps:
            raise PlanError(f"the plan has {steps} rows of speeds but {len(guards)} rows of guards")
        guards = cost.check_guards(scenario, guards)
    z = scenario.adversary_schedule(adversary_positions, steps)
    path = np.empty((steps + 1, n))
    path[0] = scenario.start_positions
    used = np.empty((steps, n), dtype=np.int64)
    risk, time_penalty = np.empty(steps), np.empty(steps)
    clipped = cost.clip_speeds(scenario, speeds)
    for t in range(steps):
        if np.all(path[t] >= scenario.route_length):
            raise PlanError(f"the plan goes on after every robot finished (step {t} of {steps})")
        g = None if guards is None else guards[t : t + 1]
        out = cost.step(scenario, path[t : t + 1], clipped[t : t + 1], z[t : t + 1], g)
        path[t + 1] = out.next_positions[0]
        used[t] = out.guards[0]
        risk[t], time_penalty[t] = out.risk[0], out.time_penalty[0]
    return Trajectory(path, clipped, used, z, risk, time_penalty, scenario.route_length)


Policy = Callable[[np.ndarray, np.ndarray, int], tuple[np.ndarray, np.ndarray | None]]
"""A closed-loop policy: ``(robot positions (n,), adversary positions (m,), step) -> (speeds, guards | None)``."""


def simulate(
    scenario: Scenario,
    policy: Policy,
    adversary_positions: Sequence[float] | np.ndarray | None = None,
    max_steps: int | None = None,
) -> Trajectory:
    """Roll a closed-loop policy out until every robot finishes or the horizon is reached.

    ``adversary_positions`` is one placement or a schedule with one row per step (an adversary may move
    mid-episode; a shorter schedule holds its last row); the policy sees the placement of the current step.
    The policy's actions are applied as given; an episode cut by the horizon is unfinished.
    """
    horizon = _check_steps(scenario, max_steps)
    z = scenario.adversary_schedule(adversary_positions, horizon)
    speeds, guards = [], []
    s = scenario.start_positions
    for t in range(horizon):
        if np.all(s >= scenario.route_length):
            break
        v, g = policy(s.copy(), z[t].copy(), t)
        v = cost.clip_speeds(scenario, _rows(np.reshape(v, (1, -1)), scenario.n_robots, "policy speeds", np.float64))
        g = None if g is None else _rows(np.reshape(g, (1, -1)), scenario.n_robots, "policy guards", None)
        out = cost.step(scenario, s[None], v, z[t : t + 1], g)
        speeds.append(v[0])
        guards.append(out.guards[0])
        s = out.next_positions[0]
    steps, n = len(speeds), scenario.n_robots
    return replay(scenario, z[:steps], np.array(speeds).reshape(steps, n), np.array(guards).reshape(steps, n))
