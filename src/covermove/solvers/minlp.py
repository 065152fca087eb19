"""The open-loop MINLP of docs/model.md §1 over a horizon of ``T`` steps, solved globally by SCIP (PySCIPOpt).

Formulation, for steps ``t = 1..T``, robots ``i`` and adversaries ``j`` (one placement):

* speeds ``v[t,i] ∈ [0, vmax]`` (forward only) and positions ``s[t,i] = s[t−1,i] + dt·v[t,i] ≤ L``, with
  ``s[T,i] = L``. A robot cannot leave ``L``, so a finished robot stands there at speed 0 (its best guard,
  docs/model.md §2.4) and the arriving step lands exactly on ``L`` (a slower speed only guards better). Reach
  bounds ``L − (T−t)·vmax·dt ≤ s[t,i] ≤ start + t·vmax·dt`` drop what no crossing can use.
* finishing binaries ``u[t,i]`` (1 while ``s[t,i] < L``): ``s ≥ L − (L − lb)·u``; time penalty ``dt·p·u``.
* position segments: ``[0, L]`` is cut at every zone end and profile break point (where one zone starts exactly
  where another ends, that point is a segment of its own). One binary ``w`` per segment and robot step selects
  the segment, and ``x ∈ [a·w, b·w]`` is the position in it (the disjunctive, convex-hull form). On a segment
  every profile is linear (``table``; ``triangle`` with power 1) or a power of the distance to the zone end
  (``triangle`` with power ``k ≠ 1``). Zone membership is the sum of the segments inside the closed zone, so a
  zone's end points belong to it (docs/model.md §1.1).
* guard binaries ``e[t,i,j] ≤ in_j``, ``Σ_j e[t,i,j] ≤ 1``; ``q = e·v`` (exact linearisation) and
  ``α = 1 − β·e + (β/vmax)·q``; the stacked discount ``G_j = Π_i α_ij`` is a chain ``P_k ≥ P_{k−1}·α_k``.
* risk ``W[t,j] ≥ η·Σ_i f_j(s[t,i])`` and ``C[t,j] ≥ G_j·W[t,j]``; objective ``dt·Σ_t (p·Σ_i u + Σ_j C)``, the
  team cost of docs/model.md §1.5–§1.6. Where ``L`` lies in a zone with ``f_j(L) > 0``, step binaries
  ``a[t] ≥ u[t−1,i]`` switch that risk off once every robot has finished (the episode has ended, §2.6).

Every crossing of at most ``T`` steps is a point of the model with the same objective, so SCIP's dual bound
bounds every such crossing, with any speeds in ``[0, vmax]`` (lattice plans included). At a break point a segment
may also take the limit from its side (a ``table`` profile jumps at its zone's ends), which lowers nothing
below the infimum over crossings. The plan is replayed by :func:`covermove.solvers.solve`, and the replayed cost
is the one reported.
"""

from __future__ import annotations

import itertools
import math
import tempfile
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pyscipopt
from pyscipopt import quicksum

from covermove.errors import CovermoveError
from covermove.route import cost
from covermove.route.scenario import Scenario
from covermove.route.trajectory import replay
from covermove.solvers import crossing_steps
from covermove.solvers.result import Plan

SEED = 12345
"""SCIP's random seed shift: fixed, so that a run (single-threaded) is repeatable."""
SNAP_TOLERANCE = 1e-6
"""SCIP's feasibility tolerance: a position this close to a break point is put on it."""
NUDGE = 1e-6
"""How far a position on a break point moves into the segment SCIP chose, where their zones differ."""
SCIP_SETTINGS: dict[str, Any] = {
    "parallel/maxnthreads": 1,
    "lp/threads": 1,
    "randomization/randomseedshift": SEED,
    "separating/maxroundsroot": 5,
    "propagating/obbt/freq": -1,
}
"""One thread and a fixed seed (repeatable runs). Root cut rounds and OBBT (bound tightening by LPs) are cut
short: on M1–M3 they took a whole 60 s limit at the root while the bound moved by a few units, and SCIP found
better crossings when it branched and ran its heuristics instead (M3: 413 against 553 in 60 s)."""
IPOPT_OPTIONS = "mumps_pivot_order 0\n"
"""Ipopt (SCIP's NLP solver, in its heuristics) orders MUMPS's factorisation by AMD instead of the default, which
picks METIS on larger systems: the METIS in the PySCIPOpt 6.3 wheels corrupted the heap on M3 and aborted the
process (``free(): invalid size``)."""


@dataclass(frozen=True)
class Segment:
    """A piece ``[a, b]`` of the route on which every profile is one formula; ``a == b`` for a single point.

    ``members``: the adversaries whose closed zone holds the piece. ``terms[j]``: ``("lin", f(a), slope)`` or
    ``("pow", peak, base, half, sign, power)`` for ``peak·(sign·(s − base)/half)^power``.
    """

    a: float
    b: float
    members: frozenset[int]
    terms: dict[int, tuple] = field(default_factory=dict)

    def value(self, j: int, s: float) -> float:
        """``f_j(s)`` by this piece's formula (0 for an adversary whose zone does not hold the piece)."""
        term = self.terms.get(j)
        if term is None:
            return 0.0
        if term[0] == "lin":
            return term[1] + term[2] * (s - self.a)
        _, peak, base, half, sign, power = term
        return peak * max(0.0, sign * (s - base) / half) ** power


@dataclass
class Handles:
    """The model's variables by index, to read a solution and to write a warm start.

    Keys: ``(t, i)`` for speed, position and unfinished (``t = 1..T``); ``(t, i, k)`` for segment ``k`` (its binary
    and the position in it); ``(t, i, j)`` for guards (binary, ``e·v``); ``(t, j)`` for the guard chain ``[(robot,
    P)]``, the risk ``W`` and its discounted cost ``C``; ``t`` for the step-active binaries.
    """

    horizon: int
    zones: list[tuple[float, float]]
    segments: list[Segment]
    speed: dict[tuple[int, int], Any] = field(default_factory=dict)
    position: dict[tuple[int, int], Any] = field(default_factory=dict)
    unfinished: dict[tuple[int, int], Any] = field(default_factory=dict)
    segment: dict[tuple[int, int, int], tuple[Any, Any]] = field(default_factory=dict)
    distance: dict[tuple[int, int, int, int], Any] = field(default_factory=dict)
    guard: dict[tuple[int, int, int], tuple[Any, Any]] = field(default_factory=dict)
    chain: dict[tuple[int, int], list[tuple[int, Any]]] = field(default_factory=dict)
    weight: dict[tuple[int, int], Any] = field(default_factory=dict)
    risk: dict[tuple[int, int], Any] = field(default_factory=dict)
    active: dict[int, Any] = field(default_factory=dict)
    objective: list[tuple[Any, float]] = field(default_factory=list)

    def counts(self) -> dict[str, int]:
        """Model size: variables by kind."""
        return {
            "route_segments": len(self.segments),
            "segment_binaries": len(self.segment),
            "guard_binaries": len(self.guard),
            "finish_binaries": len(self.unfinished),
            "step_binaries": len(self.active),
            "guard_products": sum(len(c) for c in self.chain.values()),
            "risk_products": len(self.risk),
        }

    def members(self, s: float) -> frozenset[int]:
        """The adversaries whose closed zone holds position ``s``."""
        return frozenset(j for j, (lo, hi) in enumerate(self.zones) if lo <= s <= hi)


def _segments(scenario: Scenario, z: Sequence[float]) -> list[Segment]:
    """The route cut at every zone end and profile break point (docs/model.md §1.2)."""
    length = scenario.route_length
    zones = [a.zone(zj) for a, zj in zip(scenario.adversaries, z, strict=True)]
    points = {0.0, float(length)}
    for adversary, zj, (lo, hi) in zip(scenario.adversaries, z, zones, strict=True):
        points.update((lo, hi))
        if adversary.profile.kind == "table":
            points.update(zj + x for x, _ in adversary.profile.points)
        else:
            points.add(zj)
    cuts = sorted(x for x in points if 0.0 <= x <= length)

    def piece(a: float, b: float) -> Segment:
        members = frozenset(j for j, (lo, hi) in enumerate(zones) if lo <= a and b <= hi)
        terms: dict[int, tuple] = {}
        for j in members:
            profile, zj = scenario.adversaries[j].profile, z[j]
            fa = float(profile(np.array(a - zj)))
            if profile.kind == "triangle" and profile.power != 1.0 and a < b:
                if b <= zj:
                    terms[j] = ("pow", profile.peak, zones[j][0], profile.left, 1.0, profile.power)
                else:
                    terms[j] = ("pow", profile.peak, zones[j][1], profile.right, -1.0, profile.power)
            else:
                fb = float(profile(np.array(b - zj)))
                terms[j] = ("lin", fa, (fb - fa) / (b - a) if b > a else 0.0)
        return Segment(a, b, members, terms)

    out = []
    for k, (a, b) in enumerate(itertools.pairwise(cuts)):
        if k > 0 and any(lo == a for lo, _ in zones) and any(hi == a for _, hi in zones):
            out.append(piece(a, a))  # neither neighbour holds both zones that meet here
        out.append(piece(a, b))
    return out


def _check_horizon(scenario: Scenario, horizon: Any) -> int:
    from covermove.methods import HORIZON

    horizon = HORIZON.check(horizon)
    need = crossing_steps(scenario)
    if horizon < need:
        raise CovermoveError(
            f"horizon: T = {horizon} is shorter than the fastest crossing ({need:.0f} steps, docs/model.md §2.7)"
        )
    if horizon > scenario.max_steps:
        raise CovermoveError(
            f"horizon: T = {horizon} exceeds max_steps = {scenario.max_steps} (a plan has at most max_steps steps, "
            "docs/model.md §2.5)"
        )
    return horizon


def _window(scenario: Scenario, start: float, t: int, horizon: int) -> tuple[float, float]:
    """Where a robot can be after step ``t`` of a crossing of ``horizon`` steps."""
    reach, length = scenario.max_speed * scenario.dt, scenario.route_length
    if start >= length or t == horizon:
        return length, length
    lo = max(start, length - (horizon - t) * reach - 1e-9)
    hi = min(length, start + t * reach + 1e-9)
    return lo, hi


def build_model(
    scenario: Scenario, adversary_positions: Sequence[float], horizon: int
) -> tuple[pyscipopt.Model, Handles]:
    """The MINLP of the module docstring for one placement and ``horizon`` steps; nothing is solved.

    SCIP is set quiet, with :data:`SCIP_SETTINGS`; the time limit is the caller's. Solve it with
    :func:`optimize`.
    """
    if scenario.allow_reverse:
        raise CovermoveError("the MINLP plans forward speeds only: set allow_reverse = false (docs/model.md §1.4)")
    z = scenario.check_adversary_positions(adversary_positions)
    horizon = _check_horizon(scenario, horizon)
    n, m = scenario.n_robots, scenario.n_adversaries
    length, vmax, dt = scenario.route_length, scenario.max_speed, scenario.dt
    beta, eta, p = scenario.guard_strength, scenario.risk_scale, scenario.time_penalty
    zones = [a.zone(zj) for a, zj in zip(scenario.adversaries, z, strict=True)]
    segments = _segments(scenario, z)
    end_risk = {
        j for j, (a, zj) in enumerate(zip(scenario.adversaries, z, strict=True))
        if zones[j][1] >= length and float(a.profile(np.array(length - zj))) > 0
    }  # fmt: skip

    model = pyscipopt.Model(f"covermove-{scenario.name}")
    model.hideOutput()
    for key, value in SCIP_SETTINGS.items():
        model.setParam(key, value)
    h = Handles(horizon, zones, segments)
    starts = scenario.start
    unfinished_before: list[Any] = [1.0 if s0 < length else 0.0 for s0 in starts]
    previous_order: list[Any] = [0.0] * n
    for t in range(1, horizon + 1):
        in_zone: dict[int, list[int]] = {j: [] for j in range(m)}  # robots that can guard j at this step
        risk_terms: dict[int, list[Any]] = {j: [] for j in range(m)}
        risk_top = [0.0] * m  # the most risk j can put on the team at this step
        for i in range(n):
            lo, hi = _window(scenario, starts[i], t, horizon)
            v = model.addVar(f"v[{t},{i}]", lb=0.0, ub=vmax)
            s = model.addVar(f"s[{t},{i}]", lb=lo, ub=hi)
            model.addCons(s == (starts[i] if t == 1 else h.position[t - 1, i]) + dt * v, name=f"move[{t},{i}]")
            h.speed[t, i], h.position[t, i] = v, s
            if hi < length or lo >= length:  # surely short of L, or surely there
                fixed = float(hi < length)
                u = model.addVar(f"u[{t},{i}]", vtype="B", lb=fixed, ub=fixed)
            else:
                u = model.addVar(f"u[{t},{i}]", vtype="B")
                model.addCons(s >= length - (length - lo) * u, name=f"finish[{t},{i}]")
                if t > 1:
                    model.addCons(u <= h.unfinished[t - 1, i], name=f"stay[{t},{i}]")
            h.unfinished[t, i] = u
            h.objective.append((u, dt * p))
            inside: dict[int, list[Any]] = {j: [] for j in range(m)}
            robot_top = [0.0] * m
            picks, parts = [], []
            for k, seg in enumerate(segments):
                a, b = max(seg.a, lo), min(seg.b, hi)
                if a > b:
                    continue
                w = model.addVar(f"w[{t},{i},{k}]", vtype="B")
                x = model.addVar(f"x[{t},{i},{k}]", lb=0.0, ub=b)
                model.addCons(x >= a * w, name=f"seg_lo[{t},{i},{k}]")
                model.addCons(x <= b * w, name=f"seg_hi[{t},{i},{k}]")
                h.segment[t, i, k] = (w, x)
                picks.append(w)
                parts.append(x)
                for j in seg.members:
                    inside[j].append(w)
                    robot_top[j] = max(robot_top[j], seg.value(j, a), seg.value(j, b))
                    term = seg.terms[j]
                    if term[0] == "lin":
                        risk_terms[j].append(term[1] * w + term[2] * (x - seg.a * w))
                    else:  # peak·(distance to the zone end / half)^power, the distance 0 off the segment
                        _, peak, base, half, sign, power = term
                        d = model.addVar(f"d[{t},{i},{k},{j}]", lb=0.0, ub=max(abs(a - base), abs(b - base)))
                        model.addCons(d == sign * (x - base * w), name=f"dist[{t},{i},{k},{j}]")
                        h.distance[t, i, k, j] = d
                        risk_terms[j].append(peak * (d * (1.0 / half)) ** power)
            risk_top = [r + eta * top_j for r, top_j in zip(risk_top, robot_top, strict=True)]
            model.addCons(quicksum(picks) == 1, name=f"one_segment[{t},{i}]")
            model.addCons(quicksum(parts) == s, name=f"position[{t},{i}]")
            order = quicksum(k * h.segment[t, i, k][0] for k in range(len(segments)) if (t, i, k) in h.segment)
            if t > 1:  # robots only advance: a break point's two sides cannot alternate (docs/model.md §1.4)
                model.addCons(order >= previous_order[i], name=f"advance[{t},{i}]")
            previous_order[i] = order
            guards = []
            for j in range(m):
                if not inside[j]:
                    continue
                e = model.addVar(f"e[{t},{i},{j}]", vtype="B")
                q = model.addVar(f"q[{t},{i},{j}]", lb=0.0, ub=vmax)
                model.addCons(e <= quicksum(inside[j]), name=f"guard_in_zone[{t},{i},{j}]")
                model.addCons(q <= v, name=f"q_v[{t},{i},{j}]")
                model.addCons(q <= vmax * e, name=f"q_e[{t},{i},{j}]")
                model.addCons(q >= v - vmax * (1 - e), name=f"q_ve[{t},{i},{j}]")
                h.guard[t, i, j] = (e, q)
                guards.append(e)
                in_zone[j].append(i)
            if len(guards) > 1:
                model.addCons(quicksum(guards) <= 1, name=f"one_guard[{t},{i}]")
        active = None
        if end_risk:
            active = model.addVar(f"a[{t}]", vtype="B")
            for i in range(n):
                model.addCons(active >= unfinished_before[i], name=f"active[{t},{i}]")
            h.active[t] = active
        unfinished_before = [h.unfinished[t, i] for i in range(n)]
        for j in range(m):
            if not risk_terms[j]:
                continue
            weight = model.addVar(f"W[{t},{j}]", lb=0.0, ub=risk_top[j])
            expression = eta * quicksum(risk_terms[j])
            if active is not None and j in end_risk:
                expression = expression - risk_top[j] * (1 - active)
            model.addCons(weight >= expression, name=f"risk[{t},{j}]")
            h.weight[t, j] = weight
            discount: Any = 1.0
            chain: list[tuple[int, Any]] = []
            for k, i in enumerate(in_zone[j]):
                e, q = h.guard[t, i, j]
                alpha = 1.0 - beta * e + (beta / vmax) * q
                if k == 0:
                    discount = alpha
                    continue
                product = model.addVar(f"P[{t},{j},{k}]", lb=(1 - beta) ** (k + 1), ub=1.0)
                model.addCons(product >= discount * alpha, name=f"stack[{t},{j},{k}]")
                chain.append((i, product))
                discount = product
            h.chain[t, j] = chain
            paid = model.addVar(f"C[{t},{j}]", lb=0.0, ub=risk_top[j])
            model.addCons(paid >= discount * weight, name=f"discounted[{t},{j}]")
            h.risk[t, j] = paid
            h.objective.append((paid, dt))
    model.setObjective(quicksum(c * var for var, c in h.objective), "minimize")
    return model, h


# --------------------------------------------------------------------------- a plan as a point of the model


def _true_segment(h: Handles, t: int, i: int, s: float) -> int:
    """The segment that holds ``s`` with the zones ``s`` is in (a single-point segment first)."""
    truth = h.members(s)
    holding = [
        k for k in range(len(h.segments))
        if (t, i, k) in h.segment and h.segments[k].a - 1e-9 <= s <= h.segments[k].b + 1e-9
    ]  # fmt: skip
    for k in sorted(holding, key=lambda k: h.segments[k].b - h.segments[k].a):
        if h.segments[k].members == truth:
            return k
    raise CovermoveError(f"position {s:g} of robot {i} after step {t} lies outside the model's reach")


def solution_values(
    scenario: Scenario, adversary_positions: Sequence[float], h: Handles, speeds: np.ndarray, guards: np.ndarray
) -> dict[str, float]:
    """Every variable's value (by name) for a crossing of at most ``T`` steps: its speeds and guards.

    Robots move by ``speeds`` clipped at ``L``, and the model's speed is the distance moved (0 once at ``L``: the
    model's finished robot stands still); a guard counts only inside its target's zone. Steps after the plan
    keep every robot at ``L``.
    """
    scenario.check_adversary_positions(adversary_positions)
    n, length = scenario.n_robots, scenario.route_length
    vmax, beta, eta = scenario.max_speed, scenario.guard_strength, scenario.risk_scale
    speeds = cost.clip_speeds(scenario, np.asarray(speeds, dtype=np.float64).reshape(-1, n))
    guards = cost.check_guards(scenario, np.asarray(guards).reshape(-1, n))
    steps = len(speeds)
    if steps > h.horizon:
        raise CovermoveError(f"the plan has {steps} steps, more than the horizon T = {h.horizon}")
    positions = np.full((h.horizon + 1, n), float(length))
    positions[0] = scenario.start_positions
    moved = np.zeros((h.horizon, n))
    used = np.full((h.horizon, n), cost.NO_GUARD)
    for t in range(steps):
        positions[t + 1] = cost.move(scenario, positions[t : t + 1], speeds[t : t + 1])[0]
        moved[t] = (positions[t + 1] - positions[t]) / scenario.dt
        used[t] = guards[t]
    if not np.all(positions[steps] >= length):
        raise CovermoveError("the plan is not a crossing: some robot is short of L (docs/model.md §2.7)")
    values: dict[str, float] = {}
    for t in range(1, h.horizon + 1):
        ongoing = bool(np.any(positions[t - 1] < length))
        risk = np.zeros(scenario.n_adversaries)
        factor: dict[tuple[int, int], float] = {}
        for i in range(n):
            s, v = float(positions[t, i]), float(moved[t - 1, i])
            values[h.speed[t, i].name] = v
            values[h.position[t, i].name] = s
            values[h.unfinished[t, i].name] = float(s < length)
            chosen = _true_segment(h, t, i, s)
            seg = h.segments[chosen]
            for k in range(len(h.segments)):
                if (t, i, k) in h.segment:
                    w, x = h.segment[t, i, k]
                    values[w.name], values[x.name] = float(k == chosen), s if k == chosen else 0.0
                    for j in h.segments[k].members:
                        if (t, i, k, j) in h.distance:
                            term = h.segments[k].terms[j]
                            values[h.distance[t, i, k, j].name] = term[4] * (s - term[2]) if k == chosen else 0.0
            for j in seg.members:
                risk[j] += seg.value(j, s)
            for j in range(scenario.n_adversaries):
                if (t, i, j) in h.guard:
                    e, q = h.guard[t, i, j]
                    on = float(used[t - 1, i] == j and j in seg.members)
                    values[e.name], values[q.name] = on, on * v
                    factor[i, j] = 1.0 - beta * on * (1.0 - v / vmax)
        if t in h.active:
            values[h.active[t].name] = float(ongoing)
        for j in range(scenario.n_adversaries):
            if (t, j) not in h.weight:
                continue
            weight = eta * risk[j] if (ongoing or t not in h.active) else 0.0
            values[h.weight[t, j].name] = weight
            robots = [i for i in range(n) if (t, i, j) in h.guard]
            discount = factor[robots[0], j] if robots else 1.0
            for i, product in h.chain[t, j]:
                discount *= factor[i, j]
                values[product.name] = discount
            values[h.risk[t, j].name] = discount * weight
    return values


def objective_value(h: Handles, values: dict[str, float]) -> float:
    """The model's objective at a point given by variable names."""
    return float(sum(c * values[var.name] for var, c in h.objective))


def optimize(model: pyscipopt.Model) -> None:
    """``model.optimize()`` with :data:`IPOPT_OPTIONS` in force (an options file that lives for the solve)."""
    with tempfile.TemporaryDirectory(prefix="covermove-scip-") as folder:
        path = Path(folder) / "ipopt.opt"
        path.write_text(IPOPT_OPTIONS)
        model.setParam("nlpi/ipopt/optfile", str(path))
        try:
            model.optimize()
        finally:
            model.setParam("nlpi/ipopt/optfile", "")


def _set_solution(model: pyscipopt.Model, values: dict[str, float]) -> Any:
    sol = model.createSol()
    for var in model.getVars():
        model.setSolVal(sol, var, values[var.name])
    return sol


# --------------------------------------------------------------------------- reading SCIP's solution


def _read_positions(
    model: pyscipopt.Model, sol: Any, scenario: Scenario, h: Handles, decimals: int | None, nudge: bool
) -> np.ndarray:
    """SCIP's positions ``(T+1, n)`` cleaned of its tolerance noise (about 1e-7): rounded to ``decimals``, put on
    a break point within :data:`SNAP_TOLERANCE`, kept in reach of the start, monotone, ``L`` at the end.

    With ``nudge``, a position on a break point moves :data:`NUDGE` into the segment SCIP chose for it where that
    segment's zones are not the point's own (within its tolerances SCIP may take either closed end).
    """
    n, length, horizon = scenario.n_robots, scenario.route_length, h.horizon
    reach = scenario.max_speed * scenario.dt
    points = np.unique([x for seg in h.segments for x in (seg.a, seg.b)])
    out = np.empty((horizon + 1, n))
    out[0] = scenario.start_positions
    for t in range(1, horizon + 1):
        for i in range(n):
            s = float(model.getSolVal(sol, h.position[t, i]))
            if decimals is not None:
                s = round(s, decimals)
            near = float(points[np.argmin(np.abs(points - s))])
            s = near if abs(near - s) <= SNAP_TOLERANCE else s
            out[t, i] = min(max(s, out[t - 1, i]), length, out[0, i] + t * reach)
    out[horizon] = length
    if nudge:
        for (t, i, k), (w, _) in h.segment.items():
            seg, s = h.segments[k], out[t, i]
            if t == horizon or seg.a == seg.b or s not in (seg.a, seg.b) or model.getSolVal(sol, w) < 0.5:
                continue
            if seg.members != h.members(s):
                out[t, i] = s + NUDGE if s == seg.a else s - NUDGE
    return out


def _speeds_from(scenario: Scenario, positions: np.ndarray, backward: bool) -> np.ndarray:
    """Speeds in ``[0, vmax]`` that follow ``positions`` (monotone, in reach of the start). Where a step would
    need more than ``vmax``, ``backward`` raises the positions before it (the arrival stays), else the positions
    after it are lowered (a nudge off a break point stays; the robot may then fall short of ``L``)."""
    reach = scenario.max_speed * scenario.dt
    path = positions.copy()
    if backward:
        for t in range(len(path) - 1, 1, -1):
            path[t - 1] = np.clip(path[t - 1], path[t] - reach, path[t])
    else:
        for t in range(1, len(path)):
            path[t] = np.clip(path[t], path[t - 1], path[t - 1] + reach)
    return np.clip(np.diff(path, axis=0) / scenario.dt, 0.0, scenario.max_speed)


def _read_guards(model: pyscipopt.Model, sol: Any, h: Handles, scenario: Scenario, steps: int) -> np.ndarray:
    """SCIP's guards ``(steps, n)``: the target of each robot's guard binary that is on, else -1."""
    guards = np.full((steps, scenario.n_robots), cost.NO_GUARD)
    for (t, i, j), (e, _) in h.guard.items():
        if t <= steps and model.getSolVal(sol, e) > 0.5:
            guards[t - 1, i] = j
    return guards


def _trim(scenario: Scenario, speeds: np.ndarray) -> np.ndarray:
    """The speeds up to the step on which the last robot arrives (docs/model.md §2.5)."""
    here = scenario.start_positions[None, :]
    for t in range(len(speeds)):
        if np.all(here >= scenario.route_length):
            return speeds[:t]
        here = cost.move(scenario, here, speeds[t : t + 1])
    return speeds


# --------------------------------------------------------------------------- the method


def default_horizon(scenario: Scenario, warm_steps: int | None) -> int:
    """``n ×`` the fastest crossing, at least the warm start's length, at most ``max_steps``.

    That is long enough for the robots to cross one after another at full speed, the schedule of a bounding
    overwatch in which one robot moves while the others guard (docs/model.md §2.9). The lattice optima of the
    presets fit: M1, M2, M3 with 3 robots take 28, 43 and 42 steps, and the horizons are 51, 72 and 51.
    """
    steps = scenario.n_robots * int(crossing_steps(scenario))
    return int(min(scenario.max_steps, max(warm_steps or 0, steps)))


def _warm_plan(scenario: Scenario, z: Sequence[float], method: str) -> tuple[np.ndarray, np.ndarray, float]:
    """The warm-start method's crossing (speeds, the guards that count, cost), its arriving steps slowed to land
    on ``L`` and its finished robots standing still where that is not worse."""
    from covermove.solvers import solve

    first = solve(scenario, method, adversary_positions=z).trajectory
    moved = np.diff(first.robot_positions, axis=0) / scenario.dt
    again = replay(scenario, z, moved)
    best = again if again.cost <= first.cost else first
    return np.asarray(best.speeds), np.asarray(best.guards), float(best.cost)


def plan(
    scenario: Scenario,
    adversary_positions: Sequence[float],
    time_limit: float = 600.0,
    warm_start: str = "baseline",
    horizon: int | None = None,
) -> Plan:
    """SCIP's best crossing of at most ``horizon`` steps within ``time_limit`` seconds (the whole call: the warm
    start and the model build count; SCIP gets what is left, at least a twentieth of the limit).

    ``warm_start`` (``none``, ``baseline``, ``exact``) gives SCIP that method's plan as a first solution. The
    lower bound bounds every crossing within ``max_steps`` (:func:`crossing_bound`): SCIP's dual bound, which holds
    for the crossings of at most ``horizon`` steps, or the least time penalty of a longer crossing where that is
    lower; ``details["bound_over"]`` says which.
    """
    from covermove.methods import TIME_LIMIT, WARM_START

    began = time.perf_counter()
    time_limit = TIME_LIMIT.check(time_limit)
    warm_start = WARM_START.check(warm_start)
    if scenario.allow_reverse:
        raise CovermoveError("the MINLP plans forward speeds only: set allow_reverse = false (docs/model.md §1.4)")
    z = scenario.check_adversary_positions(adversary_positions)
    n = scenario.n_robots
    if np.all(scenario.start_positions >= scenario.route_length):
        return Plan(speeds=np.zeros((0, n)), lower_bound=0.0, details={"status": "every robot starts at L"})
    warm = None if warm_start == "none" else _warm_plan(scenario, z, warm_start)
    warm_steps = None if warm is None else len(warm[0])
    steps = default_horizon(scenario, warm_steps) if horizon is None else _check_horizon(scenario, horizon)
    model, h = build_model(scenario, z, steps)
    details: dict[str, Any] = {
        "solver": f"SCIP {model.version()} via PySCIPOpt {pyscipopt.__version__}",
        "horizon": steps,
        "horizon_rule": "given" if horizon is not None else "n × fastest crossing, at least the warm start",
        "variables": model.getNVars(),
        "binaries": model.getNBinVars(),
        "constraints": model.getNConss(),
        **h.counts(),
        "warm_start": warm_start,
    }
    if warm is not None:
        details["warm_start_cost"] = warm[2]
        details["warm_start_steps"] = warm_steps
        if warm_steps is not None and warm_steps <= steps:
            values = solution_values(scenario, z, h, warm[0], warm[1])
            details["warm_start_objective"] = objective_value(h, values)
            sol = _set_solution(model, values)
            details["warm_start_feasible"] = bool(model.checkSol(sol, printreason=False, original=True))
            model.addSol(sol)
        else:
            details["warm_start_feasible"] = False
            details["warm_start_note"] = f"longer than the horizon ({warm_steps} > {steps} steps): not given to SCIP"
    scip_limit = max(time_limit - (time.perf_counter() - began), time_limit / 20)
    model.setParam("limits/time", scip_limit)
    optimize(model)
    status = model.getStatus()
    details.update(
        status=status,
        nodes=model.getNNodes(),
        scip_seconds=round(model.getSolvingTime(), 3),
        scip_time_limit=round(scip_limit, 3),
        solutions=model.getNSols(),
    )
    dual = model.getDualbound()
    dual = float(dual) if math.isfinite(dual) else None
    candidates: list[tuple[float, np.ndarray, str]] = []
    if model.getNSols() > 0:
        sol = model.getBestSol()
        details["scip_objective"] = float(model.getSolObjVal(sol))
        for decimals, nudge, backward in itertools.product((6, None), (False, True), (True, False)):
            positions = _read_positions(model, sol, scenario, h, decimals, nudge)
            speeds = _trim(scenario, _speeds_from(scenario, positions, backward))
            result = replay(scenario, z, speeds)
            if not result.finished:
                continue
            if "scip_plan_with_its_guards" not in details:  # the model's own guards: the check on its objective
                own = replay(scenario, z, speeds, _read_guards(model, sol, h, scenario, len(speeds)))
                details["scip_plan_with_its_guards"] = own.cost
            candidates.append((result.cost, speeds, "scip" + (", nudged off break points" if nudge else "")))
    details["scip_found_crossing"] = bool(candidates)
    if warm is not None and len(warm[0]) <= steps:  # the search space is the crossings within the horizon
        candidates.append((warm[2], warm[0], f"warm start ({warm_start})"))
    if not candidates:
        fallback = np.full((int(crossing_steps(scenario)), n), scenario.max_speed)
        candidates.append((replay(scenario, z, fallback).cost, fallback, "full speed"))
    best_cost, best_speeds, source = min(candidates, key=lambda c: c[0])
    details["plan_from"] = source
    lower_bound = None
    if dual is not None:
        details["scip_dual_bound"] = dual
        lower_bound, details["bound_over"] = crossing_bound(scenario, steps, dual, best_cost)
    else:
        details["bound_over"] = "none: SCIP has no finite dual bound (stopped before its root relaxation was solved)"
    return Plan(speeds=best_speeds, guards=None, lower_bound=lower_bound, details=details)


def longer_crossing_bound(scenario: Scenario, horizon: int) -> float:
    """The least cost of a crossing longer than ``horizon`` steps (``inf`` where none fits in ``max_steps``): its last
    robot pays ``dt·p`` on at least ``horizon`` steps, every other robot on each step before it can arrive."""
    if horizon >= scenario.max_steps:
        return math.inf
    reach = scenario.max_speed * scenario.dt
    waits = [max(0, math.ceil((scenario.route_length - s0) / reach - 1e-9) - 1) for s0 in scenario.start]
    return scenario.dt * scenario.time_penalty * (horizon + sum(waits) - max(waits))


def crossing_bound(scenario: Scenario, horizon: int, dual: float, plan_cost: float) -> tuple[float, str]:
    """A lower bound on every crossing within ``max_steps`` (docs/model.md §6.5), and what it rests on.

    SCIP's ``dual`` bounds only the crossings of at most ``horizon`` steps; a longer crossing costs at least
    :func:`longer_crossing_bound`. The smaller of the two bounds them all; ``plan_cost``, a crossing's cost, caps
    it (SCIP's bound lies above its own plan only by its tolerances)."""
    longer = longer_crossing_bound(scenario, horizon)
    bound = min(dual, plan_cost, longer)
    scip = f"SCIP's bound {dual:.6g} over the crossings of at most {horizon} steps"
    if horizon >= scenario.max_steps:
        return bound, f"every crossing: {scip}, and max_steps = {scenario.max_steps}"
    if bound < min(dual, plan_cost):
        return bound, (
            f"every crossing, by the time penalty of those longer than the horizon ({longer:.6g}): {scip} does not "
            "bound the longer ones (a longer --horizon gives a tighter bound)"
        )
    return bound, f"every crossing: {scip}, and a longer crossing costs at least {longer:.6g}"
