"""Trajectories: a plan replayed through the cost model, and closed-loop roll-outs of a policy."""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np

from covermove import cost
from covermove.errors import PlanError
from covermove.scenario import Scenario


@dataclass(frozen=True)
class Trajectory:
    """One episode: ``steps + 1`` rows of positions (start included), ``steps`` rows of actions and costs.

    ``adversary_positions`` has one row per step (the placement during that step), so an adversary that moves
    mid-episode is recorded.
    """

    positions: np.ndarray  # (T+1, n)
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
        """Team cost ``J = Σ_t cost_t``."""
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
        return bool(np.all(self.positions[-1] >= self.route_length))

    def to_dict(self) -> dict[str, list]:
        """The ``trajectory`` object of SPEC §6 (numbers as plain Python values)."""
        return {
            "positions": _plain(self.positions),
            "speeds": _plain(self.speeds),
            "guards": self.guards.astype(int).tolist(),
        }


def _plain(array: np.ndarray) -> list:
    """Floats that are integers print as integers (``3`` not ``3.0``); the rest as floats."""
    return [[int(x) if float(x).is_integer() else float(x) for x in row] for row in np.asarray(array)]


def _placements(scenario: Scenario, positions: Sequence[float] | np.ndarray | None, steps: int) -> np.ndarray:
    """Adversary positions per step ``(steps, m)`` from one placement ``(m,)`` or a schedule ``(steps, m)``."""
    if positions is None:
        positions = scenario.reference_positions
    z = np.asarray(positions, dtype=np.float64)
    if z.ndim == 1:
        z = np.broadcast_to(scenario.check_positions(z), (steps, scenario.n_adversaries))
    elif z.shape != (steps, scenario.n_adversaries):
        raise PlanError(
            f"adversary positions must have shape ({scenario.n_adversaries},) or ({steps}, "
            f"{scenario.n_adversaries}), got {z.shape}"
        )
    return np.array(z)


def _rows(values: Sequence[Sequence[float]] | np.ndarray, n: int, what: str, dtype: type | None) -> np.ndarray:
    """A plan's rows as a ``(T, n)`` array, one value per robot in every row."""
    try:
        array = np.asarray(values, dtype=dtype)
    except (TypeError, ValueError):
        raise PlanError(f"{what}: expected one row of {n} numbers per step") from None
    if array.size == 0:
        return np.zeros((0, n), dtype=array.dtype)
    if array.ndim != 2 or array.shape[1] != n:
        raise PlanError(f"{what}: expected rows of {n} values (one per robot), got shape {array.shape}")
    return array


def replay(
    scenario: Scenario,
    positions: Sequence[float] | np.ndarray | None,
    speeds: Sequence[Sequence[float]] | np.ndarray,
    guards: Sequence[Sequence[int]] | np.ndarray | None = None,
) -> Trajectory:
    """Replay a plan through the cost model and return its trajectory and cost.

    ``positions`` are the adversary positions (one placement, or one row per step; ``None`` = reference).
    ``speeds`` and ``guards`` have one row per step; ``guards=None`` takes the best guards of each step.
    The plan may stop before the robots finish, but not go on after they all have, nor past ``max_steps``.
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
    z = _placements(scenario, positions, steps)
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
    positions: Sequence[float] | np.ndarray | None = None,
    max_steps: int | None = None,
) -> Trajectory:
    """Roll a closed-loop policy out until every robot finishes or the horizon is reached.

    ``positions`` is one adversary placement or a schedule with one row per step of the horizon (an adversary
    may move mid-episode); the policy sees the placement of the current step.
    """
    horizon = scenario.max_steps if max_steps is None else min(max_steps, scenario.max_steps)
    z = _placements(scenario, positions, horizon) if positions is None or np.ndim(positions) == 1 else None
    if z is None:
        z = np.asarray(positions, dtype=np.float64)
        if z.ndim != 2 or z.shape[1] != scenario.n_adversaries or len(z) < 1:
            raise PlanError("an adversary schedule needs one row of positions per step")
        for row in z:
            scenario.check_positions(row)
        z = np.concatenate([z, np.repeat(z[-1:], max(0, horizon - len(z)), axis=0)])[:horizon]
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
    steps = len(speeds)
    return replay(scenario, z[:steps], np.array(speeds).reshape(steps, -1), np.array(guards).reshape(steps, -1))
