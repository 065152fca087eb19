"""The cost model of docs/model.md §1 — the only implementation in covermove, batched over B worlds.

Every array carries a leading batch axis: robot positions and speeds are ``(B, n)``, adversary positions
``(B, m)``. One step, post-move convention::

    s'_i   = clip(s_i + v_i·dt, 0, L)            (robots with s_i = L stay at L)
    α_kj   = 1 − β·(vmax − |v_k|)/vmax           if g_k = j and s'_k ∈ M_j, else 1
    G_j    = Π_k α_kj
    cost   = dt·Σ_i [ p·1(s'_i < L) + Σ_j G_j·η·f_j(s'_i) ]

Replays and solvers call :func:`step` (or its parts below); the environments call :func:`transition`, which is
:func:`step` with the rule for finished robots (docs/model.md §2). Nothing else computes a cost.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from covermove.errors import PlanError
from covermove.route.guard_search import best_guard_risk_rm
from covermove.route.scenario import Scenario

NO_GUARD = -1


@dataclass(frozen=True)
class StepResult:
    """The outcome of one batched step: next positions, the guards used and the step cost split in two."""

    next_positions: np.ndarray  # (B, n)
    guards: np.ndarray  # (B, n) int: the guards that count (robot inside its target's zone), else -1
    risk: np.ndarray  # (B,)  dt·Σ_i Σ_j G_j·η·f_j(s'_i)
    time_penalty: np.ndarray  # (B,)  dt·p·#{i: s'_i < L}
    robot_risk: np.ndarray  # (B, n) each robot's guarded risk, dt-scaled

    @property
    def cost(self) -> np.ndarray:
        return self.risk + self.time_penalty


def clip_speeds(scenario: Scenario, speeds: np.ndarray) -> np.ndarray:
    """Speeds clipped to ``[0, vmax]`` (``[−vmax, vmax]`` with reversing); a non-finite speed is an error."""
    try:
        speeds = np.asarray(speeds, dtype=np.float64)
    except (TypeError, ValueError):
        raise PlanError("speeds must be numbers") from None
    if not np.isfinite(speeds).all():
        raise PlanError("speeds must be finite numbers (got NaN or infinity)")
    return np.clip(speeds, scenario.min_speed, scenario.max_speed)


POSITION_DECIMALS = 9
"""Positions are rounded to this many decimals after each move, so that float sums of speeds that are exact in
decimal (``13 = 65 × 0.2``) land exactly where the arithmetic says, not at ``12.999999999999996``."""


def snap(positions: np.ndarray) -> np.ndarray:
    """Round positions to :data:`POSITION_DECIMALS` decimals (floating-point noise only)."""
    return np.round(positions, POSITION_DECIMALS)


def move(scenario: Scenario, positions: np.ndarray, speeds: np.ndarray) -> np.ndarray:
    """Next positions ``clip(s + v·dt, 0, L)``, snapped; finished robots stay at ``L``. Speeds must be clipped."""
    length = scenario.route_length
    moved = np.clip(snap(positions + speeds * scenario.dt), 0.0, length)
    return np.where(positions >= length, length, moved)


def risk_and_zones(
    scenario: Scenario, positions: np.ndarray, adversary_positions: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Unguarded risk ``η·f_j(s_i)`` and zone membership ``s_i ∈ M_j``, both ``(B, n, m)``."""
    positions = np.asarray(positions, dtype=np.float64)
    adversary_positions = np.asarray(adversary_positions, dtype=np.float64)
    shape = positions.shape + (scenario.n_adversaries,)
    raw = np.empty(shape)
    in_zone = np.empty(shape, dtype=bool)
    for j, adversary in enumerate(scenario.adversaries):
        offset = positions - adversary_positions[..., j, None]
        lo, hi = adversary.profile.zone_offsets
        in_zone[..., j] = (offset >= lo) & (offset <= hi)
        raw[..., j] = scenario.risk_scale * adversary.profile(offset)
    return raw, in_zone


def guard_alpha(scenario: Scenario, speeds: np.ndarray) -> np.ndarray:
    """The guard factor ``1 − β·(vmax − |v|)/vmax`` a robot at speed ``v`` applies if it guards."""
    vmax = scenario.max_speed
    return 1.0 - scenario.guard_strength * (vmax - np.abs(speeds)) / vmax


def guard_factors(in_zone: np.ndarray, alpha: np.ndarray) -> np.ndarray:
    """``w_kj``: the factor robot ``k`` applies to ``G_j`` if it guards ``j`` — ``α_k`` inside ``M_j``, else 1."""
    return np.where(in_zone, alpha[..., None], 1.0)


# The guard and risk algebra works in robot-major layout — ``raw[k, j]`` and ``factor[k, j]`` are batch vectors
# of shape (B,), ``guards[k]`` too — so that every operation spans the whole batch and the loops run only over
# the few robots and adversaries. The (B, n, m) functions further down are thin views onto it.


def guard_products_rm(factor: np.ndarray, guards: np.ndarray) -> np.ndarray:
    """``G_j = Π_k α_kj``, ``(m, B)``, from robot-major ``factor (n, m, B)`` and ``guards (n, B)``."""
    n, m = factor.shape[:2]
    if n > 8:  # large teams: one vectorised product over the robots instead of a Python loop
        targets = np.arange(m).reshape((1, m) + (1,) * (factor.ndim - 2))
        return np.where(guards[:, None] == targets, factor, 1.0).prod(axis=0)
    products = np.ones((m,) + factor.shape[2:])
    for j in range(m):
        for k in range(n):
            products[j] *= np.where(guards[k] == j, factor[k, j], 1.0)
    return products


def robot_risk_rm(raw: np.ndarray, factor: np.ndarray, guards: np.ndarray) -> np.ndarray:
    """Each robot's guarded risk ``Σ_j G_j·η·f_j(s'_i)`` (not scaled by dt), ``(n, B)``, robot-major."""
    products = guard_products_rm(factor, guards)
    risk = raw[:, 0] * products[0]
    for j in range(1, raw.shape[1]):
        risk += raw[:, j] * products[j]
    return risk


def _robot_major(a: np.ndarray, trailing: int) -> np.ndarray:
    """``(..., n[, m])`` → ``(n[, m], B)`` with the batch flattened last."""
    return np.moveaxis(a.reshape(-1, *a.shape[a.ndim - trailing :]), 0, -1)


def _batch_major(a: np.ndarray, batch: tuple[int, ...]) -> np.ndarray:
    return np.moveaxis(a, -1, 0).reshape(batch + a.shape[:-1])


def robot_risk(raw: np.ndarray, in_zone: np.ndarray, alpha: np.ndarray, guards: np.ndarray) -> np.ndarray:
    """Each robot's guarded risk ``Σ_j G_j·η·f_j(s'_i)`` (not yet scaled by dt), ``(B, n)``."""
    factor = _robot_major(guard_factors(in_zone, alpha), 2)
    guards = _robot_major(np.broadcast_to(guards, raw.shape[:-1]), 1)
    return _batch_major(robot_risk_rm(_robot_major(raw, 2), factor, guards), raw.shape[:-2])


def best_guards(raw: np.ndarray, in_zone: np.ndarray, alpha: np.ndarray) -> np.ndarray:
    """The guard assignment that minimises the team risk for given next positions and speeds, ``(B, n)``.

    Where a robot's guard matters it is chosen exactly (:func:`best_guard_risk_rm`); where it does not, the robot
    is labelled with the first adversary whose zone it is in, and ``-1`` outside every zone.
    """
    factor = guard_factors(in_zone, np.broadcast_to(alpha, raw.shape[:-1]))
    _, guards = best_guard_risk_rm(_robot_major(raw, 2), _robot_major(factor, 2))
    guards = _batch_major(guards, raw.shape[:-2])
    first_in_zone = np.full(guards.shape, NO_GUARD, dtype=np.int64)
    for j in reversed(range(raw.shape[-1])):
        first_in_zone[in_zone[..., j]] = j
    return np.where(guards >= 0, guards, first_in_zone)


def check_guards(scenario: Scenario, guards: np.ndarray) -> np.ndarray:
    """Guards as integers in ``{-1, 0, …, m−1}``; anything else is an error."""
    try:
        guards = np.asarray(guards)
    except (TypeError, ValueError):
        raise PlanError("guards must be integers (-1 = no guard)") from None
    if guards.dtype.kind not in "iuf":
        raise PlanError("guards must be integers (-1 = no guard)")
    if guards.dtype.kind == "f":
        if not np.isfinite(guards).all():
            raise PlanError("guards must be finite integers (-1 = no guard)")
        if not np.all(guards == np.round(guards)):
            raise PlanError("guards must be integers")
    if guards.size and (guards.min() < NO_GUARD or guards.max() >= scenario.n_adversaries):
        raise PlanError(f"guards must lie in -1..{scenario.n_adversaries - 1}")
    return guards.astype(np.int64)


def finished_guards(
    scenario: Scenario,
    raw: np.ndarray,
    in_zone: np.ndarray,
    alpha: np.ndarray,
    guards: np.ndarray,
    finished: np.ndarray,
) -> np.ndarray:
    """Guards ``(R, n)`` with the finished robots' replaced by their joint best given the other robots' guards.

    Finished robots stand at ``L`` at speed 0 (factor ``a = 1 − β``), so they are interchangeable and only how many
    guard each adversary whose zone holds ``L`` matters: the risk ``Σ_j W_j·a^{c_j}`` (``W_j`` the adversary's team
    risk under the other guards) is separable and convex in the counts ``c_j``, so giving each finished robot in
    turn to the adversary with the largest remaining ``W_j·a^{c_j}`` is exact. Ties go to the lower adversary.
    """
    m = raw.shape[-1]
    weight = raw.sum(axis=1)  # (R, m)
    for k in range(raw.shape[1]):  # the other robots' guards that count
        guarding = ~finished[:, k, None] & (guards[:, k, None] == np.arange(m)) & in_zone[:, k]
        weight = np.where(guarding, weight * alpha[:, k, None], weight)
    holds_end = (in_zone & finished[..., None]).any(axis=1)  # (R, m): the zones that hold L
    gain = np.where(holds_end, weight, -1.0)
    strongest = 1.0 - scenario.guard_strength
    out = guards.copy()
    rows = np.arange(len(guards))
    for k in range(raw.shape[1]):
        target = gain.argmax(axis=1)
        mine = finished[:, k]
        out[mine, k] = target[mine]
        gain[rows[mine], target[mine]] *= strongest
    return out


def step(
    scenario: Scenario,
    positions: np.ndarray,
    speeds: np.ndarray,
    adversary_positions: np.ndarray,
    guards: np.ndarray | None = None,
    finished: np.ndarray | None = None,
) -> StepResult:
    """Step B worlds at once with the given speeds and guards.

    ``guards=None`` picks the best guard assignment of every robot (:func:`best_guards`). ``finished`` ``(B, n)``
    marks robots standing at ``L`` at speed 0 whose guards are replaced by their joint best given the other
    robots' guards (:func:`finished_guards`; used by :func:`transition`).
    """
    positions = np.asarray(positions, dtype=np.float64)
    speeds = clip_speeds(scenario, speeds)
    next_positions = move(scenario, positions, speeds)
    raw, in_zone = risk_and_zones(scenario, next_positions, adversary_positions)
    alpha = guard_alpha(scenario, speeds)
    if guards is None:
        guards = best_guards(raw, in_zone, alpha)
    else:
        guards = np.broadcast_to(check_guards(scenario, guards), next_positions.shape)
        if finished is not None:
            n, m = scenario.n_robots, scenario.n_adversaries
            # Only a finished robot whose position L lies in some zone has a guard that can count.
            finished = (np.broadcast_to(finished, next_positions.shape) & in_zone.any(axis=-1)).reshape(-1, n)
            rows = np.flatnonzero(finished.any(axis=1))  # only the worlds with a finished robot to place
            if rows.size:
                flat = guards.reshape(-1, n).copy()
                flat[rows] = finished_guards(
                    scenario,
                    raw.reshape(-1, n, m)[rows],
                    in_zone.reshape(-1, n, m)[rows],
                    np.broadcast_to(alpha, next_positions.shape).reshape(-1, n)[rows],
                    flat[rows],
                    finished[rows],
                )
                guards = flat.reshape(next_positions.shape)
    per_robot = scenario.dt * robot_risk(raw, in_zone, alpha, guards)
    counts = np.take_along_axis(in_zone, np.maximum(guards, 0)[..., None], axis=-1)[..., 0]
    guards = np.where(counts & (guards >= 0), guards, NO_GUARD)  # report only guards that count
    unfinished = next_positions < scenario.route_length
    return StepResult(
        next_positions=next_positions,
        guards=guards,
        risk=per_robot.sum(axis=-1),
        time_penalty=scenario.dt * scenario.time_penalty * unfinished.sum(axis=-1),
        robot_risk=per_robot,
    )


def transition(
    scenario: Scenario,
    positions: np.ndarray,
    speeds: np.ndarray,
    adversary_positions: np.ndarray,
    guards: np.ndarray,
) -> StepResult:
    """The environments' step (docs/model.md §2): a finished robot's action is ignored.

    A robot already at ``L`` stands there at speed 0 (its strongest guard factor) and guards the adversary that
    minimises the step cost given the other robots' guards; the finished robots of a world choose jointly.
    The single, vector and PettingZoo environments all step through this function.
    """
    positions = np.asarray(positions, dtype=np.float64)
    finished = positions >= scenario.route_length
    if not finished.any():
        return step(scenario, positions, speeds, adversary_positions, guards)
    try:
        speeds = np.where(finished, 0.0, np.asarray(speeds, dtype=np.float64))
        guards = np.where(finished, NO_GUARD, np.asarray(guards))
    except (TypeError, ValueError):
        raise PlanError(f"an action needs {scenario.n_robots} speeds and {scenario.n_robots} guards") from None
    return step(scenario, positions, speeds, adversary_positions, guards, finished)
