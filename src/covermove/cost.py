"""The cost model of SPEC §1 — the only implementation in covermove, batched over B worlds.

Every array carries a leading batch axis: robot positions and speeds are ``(B, n)``, adversary positions
``(B, m)``. One step, post-move convention::

    s'_i   = clip(s_i + v_i·dt, 0, L)            (robots with s_i = L stay at L)
    α_kj   = 1 − β·(vmax − |v_k|)/vmax           if g_k = j and s'_k ∈ M_j, else 1
    G_j    = Π_k α_kj
    cost   = dt·Σ_i [ p·1(s'_i < L) + Σ_j G_j·η·f_j(s'_i) ]

Environments, solvers and replays all call :func:`step` (or its parts below); nothing else computes a cost.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from covermove.errors import PlanError
from covermove.scenario import Scenario

NO_GUARD = -1


@dataclass(frozen=True)
class StepResult:
    """The outcome of one batched step: next positions, the guards used and the step cost split in two."""

    next_positions: np.ndarray  # (B, n)
    guards: np.ndarray  # (B, n) int, -1 where a robot guards nothing
    risk: np.ndarray  # (B,)  dt·Σ_i Σ_j G_j·η·f_j(s'_i)
    time_penalty: np.ndarray  # (B,)  dt·p·#{i: s'_i < L}
    robot_risk: np.ndarray  # (B, n) each robot's guarded risk, dt-scaled

    @property
    def cost(self) -> np.ndarray:
        return self.risk + self.time_penalty


def clip_speeds(scenario: Scenario, speeds: np.ndarray) -> np.ndarray:
    """Speeds clipped to ``[0, vmax]`` (``[−vmax, vmax]`` with reversing); NaN is an error."""
    speeds = np.asarray(speeds, dtype=np.float64)
    if np.isnan(speeds).any():
        raise PlanError("speeds contain NaN")
    return np.clip(speeds, scenario.min_speed, scenario.max_speed)


def move(scenario: Scenario, positions: np.ndarray, speeds: np.ndarray) -> np.ndarray:
    """Next positions ``clip(s + v·dt, 0, L)``; finished robots stay at ``L``. Speeds must be clipped."""
    length = scenario.route_length
    moved = np.clip(positions + speeds * scenario.dt, 0.0, length)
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


def guard_products(in_zone: np.ndarray, alpha: np.ndarray, guards: np.ndarray) -> np.ndarray:
    """``G_j = Π_k α_kj`` for every adversary, ``(B, m)``; a guard counts only inside its zone."""
    m = in_zone.shape[-1]
    active = (guards[..., None] == np.arange(m)) & in_zone  # (B, n, m)
    return np.where(active, alpha[..., None], 1.0).prod(axis=-2)


def robot_risk(raw: np.ndarray, in_zone: np.ndarray, alpha: np.ndarray, guards: np.ndarray) -> np.ndarray:
    """Each robot's guarded risk ``Σ_j G_j·η·f_j(s'_i)`` (not yet scaled by dt), ``(B, n)``."""
    return (raw * guard_products(in_zone, alpha, guards)[..., None, :]).sum(axis=-1)


@lru_cache(maxsize=32)
def _assignments(n: int, m: int) -> tuple[np.ndarray, np.ndarray]:
    """All m^n guard assignments in lexicographic order and, per adversary, the bitmask of its guards."""
    table = np.array(list(itertools.product(range(m), repeat=n)), dtype=np.int64).reshape(-1, n)
    weights = 1 << np.arange(n)
    masks = np.stack([((table == j) * weights).sum(axis=1) for j in range(m)])  # (m, m^n)
    return table, masks


def _enumerate_best(total: np.ndarray, factor: np.ndarray) -> np.ndarray:
    """Exact minimiser of ``Σ_j total_j·Π_{k: g_k=j} factor_kj`` by enumeration (lowest lexicographic tie)."""
    rows, n, m = factor.shape
    table, masks = _assignments(n, m)
    best = np.empty((rows, n), dtype=np.int64)
    chunk = max(1, 4_000_000 // (len(table) + (1 << n)))
    for lo in range(0, rows, chunk):
        f = factor[lo : lo + chunk]
        value = np.zeros((len(f), len(table)))
        for j in range(m):
            subset = np.ones((len(f), 1 << n))  # products of factor[:, k, j] over robot subsets
            for mask in range(1, 1 << n):
                low = (mask & -mask).bit_length() - 1
                subset[:, mask] = subset[:, mask & (mask - 1)] * f[:, low, j]
            value += total[lo : lo + chunk, j, None] * subset[:, masks[j]]
        best[lo : lo + chunk] = table[value.argmin(axis=1)]
    return best


def best_guards(raw: np.ndarray, in_zone: np.ndarray, alpha: np.ndarray) -> np.ndarray:
    """The guard assignment that minimises the team risk for given next positions and speeds, ``(B, n)``.

    A robot guards an adversary whose zone it is in; where the choice matters it is found exactly (a robot with
    one useful target takes it; the rest is enumerated). Robots outside every zone get ``-1``.
    """
    total = raw.sum(axis=-2)  # (B, m) unguarded risk of each adversary over the team
    useful = in_zone & (total[..., None, :] > 0) & (alpha[..., None] < 1)
    first_useful = np.where(useful.any(-1), useful.argmax(-1), NO_GUARD)
    first_in_zone = np.where(in_zone.any(-1), in_zone.argmax(-1), NO_GUARD)
    guards = np.where(first_useful >= 0, first_useful, first_in_zone)
    ambiguous = np.flatnonzero((useful.sum(-1) >= 2).any(-1))
    if ambiguous.size:
        factor = np.where(useful[ambiguous], alpha[ambiguous, :, None], 1.0)
        chosen = _enumerate_best(total[ambiguous], factor)
        has_useful = useful[ambiguous].any(-1)
        guards[ambiguous] = np.where(has_useful, chosen, first_in_zone[ambiguous])
    return guards


def check_guards(scenario: Scenario, guards: np.ndarray) -> np.ndarray:
    """Guards as integers in ``{-1, 0, …, m−1}``; anything else is an error."""
    guards = np.asarray(guards)
    if guards.dtype.kind == "f":
        if np.isnan(guards).any():
            raise PlanError("guards contain NaN")
        if not np.all(guards == np.round(guards)):
            raise PlanError("guards must be integers")
    guards = guards.astype(np.int64)
    if guards.size and (guards.min() < NO_GUARD or guards.max() >= scenario.n_adversaries):
        raise PlanError(f"guards must lie in -1..{scenario.n_adversaries - 1}")
    return guards


def step(
    scenario: Scenario,
    positions: np.ndarray,
    speeds: np.ndarray,
    adversary_positions: np.ndarray,
    guards: np.ndarray | None = None,
) -> StepResult:
    """Step B worlds at once; ``guards=None`` picks the best guard assignment (:func:`best_guards`)."""
    positions = np.asarray(positions, dtype=np.float64)
    speeds = clip_speeds(scenario, speeds)
    next_positions = move(scenario, positions, speeds)
    raw, in_zone = risk_and_zones(scenario, next_positions, adversary_positions)
    alpha = guard_alpha(scenario, speeds)
    guards = best_guards(raw, in_zone, alpha) if guards is None else check_guards(scenario, guards)
    per_robot = scenario.dt * robot_risk(raw, in_zone, alpha, guards)
    unfinished = next_positions < scenario.route_length
    return StepResult(
        next_positions=next_positions,
        guards=guards,
        risk=per_robot.sum(axis=-1),
        time_penalty=scenario.dt * scenario.time_penalty * unfinished.sum(axis=-1),
        robot_risk=per_robot,
    )
