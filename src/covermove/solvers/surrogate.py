"""Surrogate-model global optimisation of the open-loop speeds (Optuna's Gaussian-process sampler).

The counterpart of MATLAB's ``surrogateopt``. A per-step, per-robot speed vector has ``T·n`` dimensions, too many
for a Gaussian process in a few hundred evaluations, so the plan is parametrised by *waypoints*:

* **Waypoints.** Robot ``k``'s waypoints are its start and every zone edge ``z_j − left_j``, ``z_j + right_j``
  strictly between its start and ``L`` (docs/model.md §1.1) — where bounding overwatch waits: at a zone's edge
  a robot's guard counts while a triangle's risk is zero (docs/model.md §2.9). Waypoint ``b`` opens segment ``b``,
  which runs to the next waypoint (the last one to ``L``).
* **Variables.** For each robot ``k`` and waypoint ``b``: ``wait[k, b] ∈ {0, …, T − T_min}``, the steps it stands at
  the waypoint (speed 0), and ``speed[k, b] ∈ [0, vmax]``, its speed along the segment. ``T`` is the horizon and
  ``T_min`` the full-speed crossing time.
* **Decoding** (:func:`decode`), one step at a time for all robots at once. A robot waits out its wait, then moves
  at its segment's speed (the segment that holds its position at the start of the step). A move that would pass a
  waypoint with a positive wait ends on it, so the robot waits exactly there (and the last move ends on ``L``,
  which can only strengthen its guard). A robot that would no longer reach ``L`` by step ``T`` at full speed
  moves at ``vmax`` instead (its remaining waits lapse). So every decoded plan is a crossing within the horizon
  (docs/model.md §2.7), by construction. A finished robot stands at ``L`` at speed 0, its strongest guard
  (docs/model.md §2.4).

Guards are the best of each step (``Plan.guards = None``), so each trial is scored by replaying the decoded
speeds through the cost model (:func:`covermove.route.trajectory.replay`, docs/model.md §1.5–§1.6). The first trial is
the full-speed plan (every wait 0, every speed ``vmax``), so the result is never worse than full speed. The study
stops after ``budget`` trials or ``time_limit`` seconds, whichever comes first; with a fixed seed and a budget that
the time limit does not cut, the result is deterministic.
"""

from __future__ import annotations

import time
import warnings
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from covermove.errors import CovermoveError
from covermove.route import cost
from covermove.route.scenario import Scenario
from covermove.route.trajectory import replay
from covermove.solvers import crossing_steps
from covermove.solvers.result import Plan

PARAMETRISATION = "waypoint waits and segment speeds"
N_STARTUP_TRIALS = 10
"""Trials drawn at random (after the enqueued full-speed trial) before the Gaussian process proposes them."""
_TOL = 1e-9


@dataclass(frozen=True)
class Waypoints:
    """Each robot's waypoints: its start, then the zone edges strictly between its start and ``L``, ascending."""

    points: tuple[tuple[float, ...], ...]  # one tuple per robot

    @property
    def count(self) -> int:
        return sum(len(p) for p in self.points)


def waypoints(scenario: Scenario, adversary_positions: Sequence[float]) -> Waypoints:
    """The waypoints of every robot for one adversary placement."""
    edges: list[float] = []
    for adversary, z in zip(scenario.adversaries, adversary_positions, strict=True):
        edges.extend(float(e) for e in adversary.zone(float(z)))
    unique: list[float] = []
    for e in sorted(edges):
        if not unique or e - unique[-1] > _TOL:
            unique.append(e)
    length = scenario.route_length
    return Waypoints(
        tuple((float(s),) + tuple(e for e in unique if s + _TOL < e < length - _TOL) for s in scenario.start_positions)
    )


def horizon_steps(scenario: Scenario, horizon: int | None) -> int:
    """The horizon ``T``: ``max_steps`` by default; it must leave room for the full-speed crossing."""
    need = int(crossing_steps(scenario))
    if horizon is None:
        return scenario.max_steps
    if horizon > scenario.max_steps:
        raise CovermoveError(f"horizon T = {horizon} exceeds max_steps = {scenario.max_steps} (docs/model.md §2.6)")
    if horizon < need:
        raise CovermoveError(
            f"horizon T = {horizon} is shorter than the {need} steps the robots need at full speed (docs/model.md §2.7)"
        )
    return horizon


def _pad(rows: Sequence[Sequence[float]], fill: float) -> np.ndarray:
    width = max(len(r) for r in rows)
    return np.array([list(r) + [fill] * (width - len(r)) for r in rows], dtype=np.float64)


def decode(
    scenario: Scenario,
    points: Waypoints,
    waits: Sequence[Sequence[int]],
    speeds: Sequence[Sequence[float]],
    horizon: int,
) -> np.ndarray:
    """The speed rows ``(steps, n)`` of a plan given per-robot, per-waypoint waits and segment speeds.

    ``waits[k][b]`` and ``speeds[k][b]`` belong to robot ``k``'s waypoint ``b`` (as in ``points``). The plan ends on
    the step at which the last robot reaches ``L``, at most ``horizon`` steps (see the module docstring).
    """
    n, length, dt, vmax = scenario.n_robots, scenario.route_length, scenario.dt, scenario.max_speed
    wp = _pad(points.points, np.inf)  # (n, W): waypoint positions, padded beyond L
    wait = _pad(waits, 0.0).astype(np.int64)
    speed = np.clip(_pad(speeds, vmax), 0.0, vmax)
    if wait.shape != wp.shape or speed.shape != wp.shape:
        raise CovermoveError("surrogate: one wait and one speed per robot and waypoint (docs/model.md §1.1)")
    rows = np.arange(n)
    s = scenario.start_positions.copy()
    left = wait[:, 0].copy()  # steps still to wait where the robot stands
    out: list[np.ndarray] = []
    for t in range(horizon):
        done = s >= length
        if done.all():
            break
        segment = (wp <= s[:, None] + _TOL).sum(axis=1) - 1
        v = np.where(left > 0, 0.0, speed[rows, segment])
        ahead = np.where((wp > s[:, None] + _TOL) & (wait > 0), wp, length).min(axis=1)  # the next stop
        v = np.minimum(v, (ahead - s) / dt)
        nxt = cost.move(scenario, s[None], v[None])[0]
        late = t + 1 + np.ceil((length - nxt) / (vmax * dt) - _TOL) > horizon
        v = np.where(late, vmax, v)
        left = np.where(late, 0, np.maximum(left - 1, 0))
        v = np.where(done, 0.0, v)
        nxt = cost.move(scenario, s[None], v[None])[0]
        landed = np.abs(wp - nxt[:, None]) <= _TOL  # (n, W): on a waypoint after the move
        arrive = landed.any(axis=1) & (v > 0) & ~late
        left = np.where(arrive, (wait * landed).sum(axis=1), left)
        out.append(v)
        s = nxt
    return np.array(out, dtype=np.float64).reshape(-1, n)


def _study_params(points: Waypoints, slack: int, vmax: float) -> dict[str, tuple[str, float, float]]:
    """Optuna parameter names → (kind, low, high); ``wait_k_b`` integer steps, ``speed_k_b`` a float."""
    params: dict[str, tuple[str, float, float]] = {}
    for k, robot in enumerate(points.points):
        for b in range(len(robot)):
            params[f"wait_{k}_{b}"] = ("int", 0, slack)
            params[f"speed_{k}_{b}"] = ("float", 0.0, vmax)
    return params


def _unpack(points: Waypoints, values: dict[str, Any]) -> tuple[list[list[int]], list[list[float]]]:
    waits = [[int(values[f"wait_{k}_{b}"]) for b in range(len(r))] for k, r in enumerate(points.points)]
    speeds = [[float(values[f"speed_{k}_{b}"]) for b in range(len(r))] for k, r in enumerate(points.points)]
    return waits, speeds


def plan(
    scenario: Scenario,
    adversary_positions: Sequence[float],
    time_limit: float = 60.0,
    budget: int = 200,
    horizon: int | None = None,
    seed: int = 0,
) -> Plan:
    """The best decoded plan found by Optuna's GP sampler within ``budget`` trials and ``time_limit`` seconds."""
    import optuna  # lazy: an optional dependency (the registry checks it is installed)
    import torch

    start = time.perf_counter()
    if budget < 1:
        raise CovermoveError(f"budget must be at least 1, got {budget}")
    z = tuple(float(v) for v in adversary_positions)
    steps = horizon_steps(scenario, horizon)
    points = waypoints(scenario, z)
    slack = steps - int(crossing_steps(scenario))
    params = _study_params(points, slack, scenario.max_speed)

    def speeds_of(values: dict[str, Any]) -> np.ndarray:
        return decode(scenario, points, *_unpack(points, values), steps)

    def objective(trial: Any) -> float:
        values = {
            name: trial.suggest_int(name, int(lo), int(hi)) if kind == "int" else trial.suggest_float(name, lo, hi)
            for name, (kind, lo, hi) in params.items()
        }
        trajectory = replay(scenario, z, speeds_of(values))
        if not trajectory.finished:  # impossible by construction (the decoder's deadline rule)
            raise RuntimeError("surrogate: a decoded plan did not finish within its horizon")
        return trajectory.cost

    threads = torch.get_num_threads()
    verbosity = optuna.logging.get_verbosity()
    try:
        torch.set_num_threads(1)  # deterministic, and polite on a shared machine
        optuna.logging.set_verbosity(optuna.logging.ERROR)  # e.g. no note that greenlet is missing
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", optuna.exceptions.ExperimentalWarning)
            sampler = optuna.samplers.GPSampler(
                seed=seed, n_startup_trials=N_STARTUP_TRIALS + 1, deterministic_objective=True
            )
            study = optuna.create_study(direction="minimize", sampler=sampler)
            study.enqueue_trial({name: (hi if name.startswith("speed") else 0) for name, (_, _, hi) in params.items()})
            remaining = time_limit - (time.perf_counter() - start)
            study.optimize(objective, n_trials=budget, timeout=max(remaining, 1e-3))
    finally:
        torch.set_num_threads(threads)
        optuna.logging.set_verbosity(verbosity)
    best = study.best_trial
    return Plan(
        speeds=speeds_of(best.params),
        guards=None,
        objective=float(best.value),
        details={
            "trials": len(study.trials),
            "best_trial": best.number,
            "parametrisation": PARAMETRISATION,
            "bins": [list(p) for p in points.points],
            "dimensions": len(params),
            "horizon": steps,
            "seconds": round(time.perf_counter() - start, 3),
        },
    )
