"""The certified optimum of a team on a graph with risky edges (docs/model.md §11.3): A* over the joint state graph,
compiled with numba (``cache=True``: the first call on a machine compiles, later processes load the cache).

* **States.** A joint state is every robot's node, numbered ``Σ node_i · V^i``. Robots that head to one goal are
  interchangeable (neither the cost model nor the goal test tells them apart), so a state keeps each such group's
  nodes sorted: one state per placement of the group, ``C(V + k − 1, k)`` for ``k`` robots.
* **Steps.** With ``supporter_cost = 0`` one robot moves at a time: a joint step split into its moves, one robot
  after another, costs no more (every robot that stayed still stays, and a robot that has already moved stands
  still beside the next mover too), so an optimum of single moves is an optimum. Otherwise every combination of
  each robot staying or moving along an edge is a successor, enumerated depth first over the robots with each
  robot's options ordered by a lower bound on what they add to ``f``, and a state is expanded in parts (partial
  expansion A*: only the successors with ``f`` up to the state's key, the state queued again under the least ``f``
  it left out). Two interchangeable robots on one node take options in non-decreasing order. A step's cost is the
  rule of docs/model.md §11.1 written out again in the kernel; :func:`step_costs` exposes it, and the tests hold it
  to :func:`covermove.graph.cost.step`.
* **Heuristic.** The sum over the robots of the shortest-path distance to its goal with each risky edge at
  ``min(c_e, c̃_e + c′/(n − 1))``: a supported crossing costs the team ``c̃_e`` and a supporter's ``c′``, which one
  supporter shares among at most ``n − 1`` crossings of the step, so a step costs at least the sum of its moves at
  these weights; with the triangle inequality per robot the heuristic is consistent, and A* returns an optimum.
* **Bound.** The plan of every robot along its own full-cost shortest path (:func:`independent_path`) costs an
  upper bound ``U``; no state with ``f > U`` is stored.
* **Memory.** The states reached live in an open-addressing hash table (number, cost so far, parent, key,
  expanded-up-to) that doubles as it fills, the open list in a binary heap of arrays (ties: the larger cost so far
  first); only states reached take memory. A problem whose states within the bound (:func:`bounded_states`), with
  the cost model's tables, could not fit :data:`MEMORY_BUDGET` is refused at once (:func:`check_size`).
* **Cores.** Up to :data:`BATCH` states queued under the least key are expanded side by side (``prange``): their
  successors generated, costed and looked up in the table, which they only read; the successors not already held
  as cheaply are then stored and queued one after another, in order. No state of a batch can be reached more
  cheaply by another (a successor's ``f`` is at least its parent's key), so a batch expands what one state at a time
  would, and the plan does not depend on the threads.
* **The plan.** The chain of states is turned back into each robot's nodes, consecutive steps are joined where no
  robot moves twice and the joined step costs the same, and the plan is replayed through the cost model: the
  replayed cost is the one reported.
"""

from __future__ import annotations

import heapq
import itertools
import math
import time
from dataclasses import dataclass

import numpy as np
from numba import njit, prange

from covermove.errors import CovermoveError, ProblemTooLarge
from covermove.graph import cost
from covermove.graph.problem import GraphProblem, GraphTables

MEMORY_BUDGET = 6 * 2**30
"""The bytes the solver may hold at worst (a 8 GiB machine, with a margin)."""
BYTES_PER_STATE = 320
"""A stored joint state at worst: its hash slot (40 bytes) in a table filled to 0.7 while a table twice its size
is being filled (171 bytes), and up to four heap entries (24 bytes each) in a heap being doubled (144 bytes)."""
MAX_STATES = MEMORY_BUDGET // BYTES_PER_STATE
"""The joint states (placements of interchangeable robots counted once) the solver takes: 20,132,659."""
BATCH = 64
"""The most states under the least key that the search pops at once and expands side by side, on every core
(numba's threads: ``NUMBA_NUM_THREADS``, or ``numba.set_num_threads``). Fixed, not the core count, so the plan and
the states expanded are the same on every machine."""
RAMP = 256
"""The batch grows by one state for every ``RAMP`` states expanded: one state at a time, A* takes the goal's
plateau (the states of its ``f``) depth first, where a batch would expand much of it; in a large search the few
states more do not count."""
ROOM = 256
"""The successors each state of a batch has room for at first (doubled for all when one needs more)."""
_MIX = -7046029254386353131  # 0x9E3779B97F4A7C15 as a signed 64-bit integer (Fibonacci hashing)
_TIE = 1e-9


@dataclass
class GraphPlan:
    """A crossing: the robots' nodes at every step ``(T + 1, n)``, its replayed cost, and the search's work (the
    joint states expanded; a baseline says what it counts)."""

    path: np.ndarray
    cost: float
    expanded: int
    solve_seconds: float
    stored: int = 0  # the joint states the search stored (the optimum's; 0 for the other planners)

    @property
    def steps(self) -> int:
        return len(self.path) - 1


def shortest_distances(
    problem: GraphProblem, tables: GraphTables, goal: int, weights: np.ndarray | None = None
) -> np.ndarray:
    """Every node's distance to ``goal`` with each edge at ``weights`` (default: each risky edge at its supported
    cost), by Dijkstra."""
    weights = tables.supported if weights is None else weights
    dist = np.full(problem.n_nodes, np.inf)
    dist[goal] = 0.0
    heap = [(0.0, goal)]
    while heap:
        d, u = heapq.heappop(heap)
        if d > dist[u]:
            continue
        for v in tables.neighbours[u]:
            nd = d + weights[tables.edge[u, v]]
            if nd < dist[v]:
                dist[v] = nd
                heapq.heappush(heap, (nd, int(v)))
    return dist


def joint_states(problem: GraphProblem) -> int:
    """The joint states of ``problem``: for each group of robots with one goal, its placements on the nodes (a
    multiset: ``C(V + k − 1, k)`` for ``k`` robots), multiplied."""
    V = problem.n_nodes
    sizes: dict[int, int] = {}
    for g in problem.goals:
        sizes[g] = sizes.get(g, 0) + 1
    return math.prod(math.comb(V + k - 1, k) for k in sizes.values())


EXCESS_BINS = 1000
"""The resolution of :func:`bounded_states`' count: the slack is cut into this many bins."""


def bounded_states(problem: GraphProblem) -> int:
    """An upper bound on the joint states the search can store: those with ``f ≤ U``, ``U`` the uncoordinated
    plan's cost (the search's bound; docs/model.md §11.3).

    A state's cost so far is at least the sum of its robots' distances from their starts at the heuristic's weights
    (every step costs at least its moves at those weights), so a stored state has ``Σ_i excess_i ≤ U − h(start)``,
    where a robot's excess at ``u`` is ``d(start, u) + d(u, goal) − d(start, goal)`` (the least over its group's
    starts: interchangeable robots swap). The placements of each group are counted by their summed excess, floored
    to :data:`EXCESS_BINS` bins of the slack (so counting more, never fewer), and the groups convolved."""
    t = problem.tables()
    weights = heuristic_weights(problem)
    groups: dict[int, list[int]] = {}
    for start, goal in zip(problem.starts, problem.goals, strict=True):
        groups.setdefault(goal, []).append(start)
    to = {g: shortest_distances(problem, t, g, weights) for g in groups}
    frm = {u: shortest_distances(problem, t, u, weights) for u in set(problem.starts)}
    bound = uncoordinated_cost(problem)
    slack = bound * (1 + 1e-8) + 1e-8 - sum(to[g][u] for g, starts in groups.items() for u in starts)
    width = slack / EXCESS_BINS
    total = np.zeros(EXCESS_BINS + 1)
    total[0] = 1.0
    for goal, starts in groups.items():
        excess = np.min([frm[u] + to[goal] - to[goal][u] for u in starts], axis=0)
        bins = np.floor(np.maximum(excess[excess <= slack], 0.0) / width).astype(np.int64)
        k = len(starts)
        count = np.zeros((k + 1, EXCESS_BINS + 1))  # count[j, b]: placements of j robots with excess bin b
        count[0, 0] = 1.0
        for b in bins.tolist():  # any number of robots on a node: ascending j counts multisets
            for j in range(1, k + 1):
                count[j, b:] += count[j - 1, : EXCESS_BINS + 1 - b]
        total = np.convolve(total, count[k])[: EXCESS_BINS + 1]
    return min(joint_states(problem), math.ceil(float(total.sum())))


def memory_estimate(problem: GraphProblem, states: int | None = None) -> int:
    """The bytes a solve may hold at worst: every state it can store (``states``: every joint state where not
    given; :data:`BYTES_PER_STATE` each), and the cost model's dense tables that the replay builds (``edge[u, v]``
    and ``supports[e, w]``)."""
    V = problem.n_nodes
    states = joint_states(problem) if states is None else states
    return states * BYTES_PER_STATE + 8 * V * V + len(problem.edges) * V


def check_size(problem: GraphProblem) -> int:
    """The joint state count, or a one-line :class:`~covermove.errors.ProblemTooLarge` with it, the states the search
    can store (:func:`bounded_states`) and the memory they could take, where that is beyond :data:`MEMORY_BUDGET`
    (before anything is allocated)."""
    states = joint_states(problem)
    n, V = problem.n_robots, problem.n_nodes
    where = f"{problem.name}: the joint state graph of {n} robots on {V} nodes"
    if n * math.log2(V) >= 62:
        raise ProblemTooLarge(f"{where}: a joint state's number, {V}^{n}, does not fit 62 bits: use fewer robots")
    if memory_estimate(problem, states) <= MEMORY_BUDGET:
        return states
    bounded = bounded_states(problem)
    need = memory_estimate(problem, bounded)
    if need > MEMORY_BUDGET:
        raise ProblemTooLarge(
            f"{where} has {states:,} states (robots heading to one goal counted once per placement), {bounded:,} "
            f"of them within the uncoordinated plan's cost: about {need / 2**30:,.1f} GiB at worst, more than this "
            f"solver's {MEMORY_BUDGET // 2**30} GiB (at most {MAX_STATES:,} states; docs/model.md §11.3): use fewer "
            "robots or nodes"
        )
    return states


@dataclass(frozen=True)
class _Arrays:
    """A problem as the kernels read it: each node's options (``opt_ptr[u]`` … : a stay, then its neighbours in
    increasing order, with their edges), each edge's costs, and each risky edge's support nodes."""

    opt_ptr: np.ndarray
    opt_node: np.ndarray
    opt_edge: np.ndarray
    full: np.ndarray
    supported: np.ndarray
    sup_ptr: np.ndarray
    sup_node: np.ndarray

    @classmethod
    def build(cls, problem: GraphProblem) -> _Arrays:
        V, E = problem.n_nodes, len(problem.edges)
        u = np.array([e.u for e in problem.edges], dtype=np.int64)
        v = np.array([e.v for e in problem.edges], dtype=np.int64)
        full = np.array([e.cost for e in problem.edges], dtype=np.float64)
        supported = np.array([e.cost if e.supported_cost is None else e.supported_cost for e in problem.edges])
        src, dst = np.concatenate([u, v]), np.concatenate([v, u])
        eid = np.concatenate([np.arange(E), np.arange(E)])
        order = np.lexsort((dst, src))
        src, dst, eid = src[order], dst[order], eid[order]
        opt_ptr = np.zeros(V + 1, dtype=np.int64)
        opt_ptr[1:] = np.cumsum(np.bincount(src, minlength=V) + 1)
        opt_node = np.empty(V + 2 * E, dtype=np.int64)
        opt_edge = np.full(V + 2 * E, -1, dtype=np.int64)
        opt_node[opt_ptr[:-1]] = np.arange(V)
        rank = np.arange(2 * E) - np.searchsorted(src, src)
        slots = opt_ptr[src] + 1 + rank
        opt_node[slots], opt_edge[slots] = dst, eid
        risky = [e.support if s < e.cost else () for e, s in zip(problem.edges, supported, strict=True)]
        sup_ptr = np.zeros(E + 1, dtype=np.int64)
        sup_ptr[1:] = np.cumsum([len(s) for s in risky])
        sup_node = np.array([w for s in risky for w in s], dtype=np.int64)
        return cls(opt_ptr, opt_node, opt_edge, full, supported, sup_ptr, sup_node)


# --- the kernels ------------------------------------------------------------------------------------------------


@njit(cache=True)
def _prepare(pos, opt_ptr, opt_edge, full, supported, sup_ptr, sup_node, nopt, mv_full, mv_sup, mv_mask):
    """For the robots at ``pos``: each one's option count, and per option its full and supported cost and the
    robots whose node supports its edge (a bit mask; empty for a stay or a normal edge)."""
    n = pos.size
    for i in range(n):
        base = opt_ptr[pos[i]]
        nopt[i] = opt_ptr[pos[i] + 1] - base
        mv_full[i, 0] = 0.0
        mv_sup[i, 0] = 0.0
        mv_mask[i, 0] = 0
        for k in range(1, nopt[i]):
            e = opt_edge[base + k]
            mv_full[i, k] = full[e]
            mv_sup[i, k] = supported[e]
            m = 0
            for p in range(sup_ptr[e], sup_ptr[e + 1]):
                w = sup_node[p]
                for j in range(n):
                    if j != i and pos[j] == w:
                        m |= np.int64(1) << np.int64(j)
            mv_mask[i, k] = m


@njit(cache=True)
def _combo_cost(choice, mv_full, mv_sup, mv_mask, supporter_cost):
    """The team's cost of one step (docs/model.md §11.1): ``choice[i]`` robot ``i``'s option (0: stay). A mover
    on a risky edge pays its supported cost where a robot that stays stands on a support node; every robot that
    so supports pays ``supporter_cost`` once."""
    n = choice.size
    stay = 0
    for i in range(n):
        if choice[i] == 0:
            stay |= np.int64(1) << np.int64(i)
    total = 0.0
    helping = 0
    for i in range(n):
        k = choice[i]
        if k > 0:
            m = mv_mask[i, k] & stay
            if m != 0:
                total += mv_sup[i, k]
                helping |= m
            else:
                total += mv_full[i, k]
    if helping != 0 and supporter_cost != 0.0:
        count = 0
        while helping != 0:
            helping &= helping - 1
            count += 1
        total += supporter_cost * count
    return total


@njit(cache=True)
def _order(values, count, out):
    """``out[:count]``: the indices of ``values[:count]`` by increasing value, ties by index (stable)."""
    if count > 32:
        out[:count] = np.argsort(values[:count], kind="mergesort")
        return
    for i in range(count):
        out[i] = i
    for i in range(1, count):
        x = out[i]
        j = i - 1
        while j >= 0 and values[out[j]] > values[x]:
            out[j + 1] = out[j]
            j -= 1
        out[j + 1] = x


@njit(cache=True)
def _canonical(nodes, group_ptr):
    """Sort each group's nodes in place (insertion sort: teams are small)."""
    for g in range(group_ptr.size - 1):
        for i in range(group_ptr[g] + 1, group_ptr[g + 1]):
            x = nodes[i]
            j = i - 1
            while j >= group_ptr[g] and nodes[j] > x:
                nodes[j + 1] = nodes[j]
                j -= 1
            nodes[j + 1] = x


@njit(cache=True)
def _find(keys, key):
    """The slot of ``key`` in the table, or the empty slot where it goes (linear probing)."""
    x = key * _MIX
    return _probe(keys, key, (x ^ (x >> 29)) & (keys.size - 1))


@njit(cache=True)
def _probe(keys, key, i):
    """The slot of ``key``, or the empty slot where it goes, probing from slot ``i`` of its chain."""
    mask = keys.size - 1
    while keys[i] != key and keys[i] != -1:
        i = (i + 1) & mask
    return i


@njit(cache=True)
def _grow(keys, gval, parent, queued, done):
    """The table at twice its size, every stored state moved over."""
    size = keys.size * 2
    nk = np.full(size, -1, dtype=np.int64)
    ng, nq, nd = np.empty(size), np.empty(size), np.empty(size)
    npar = np.empty(size, dtype=np.int64)
    for i in range(keys.size):
        if keys[i] != -1:
            j = _find(nk, keys[i])
            nk[j], ng[j], npar[j], nq[j], nd[j] = keys[i], gval[i], parent[i], queued[i], done[i]
    return nk, ng, npar, nq, nd


@njit(cache=True)
def _first(f1, g1, f2, g2):
    return f1 < f2 or (f1 == f2 and g1 > g2)


@njit(cache=True)
def _sift_up(hf, hg, hs, i, f, g, s):
    while i > 0:
        p = (i - 1) >> 1
        if not _first(f, g, hf[p], hg[p]):
            break
        hf[i], hg[i], hs[i] = hf[p], hg[p], hs[p]
        i = p
    hf[i], hg[i], hs[i] = f, g, s


@njit(cache=True)
def _sift_down(hf, hg, hs, n, i, f, g, s):
    while True:
        c = 2 * i + 1
        if c >= n:
            break
        if c + 1 < n and _first(hf[c + 1], hg[c + 1], hf[c], hg[c]):
            c += 1
        if not _first(hf[c], hg[c], f, g):
            break
        hf[i], hg[i], hs[i] = hf[c], hg[c], hs[c]
        i = c
    hf[i], hg[i], hs[i] = f, g, s


@njit(cache=True)
def _make_room(hf, hg, hs, hn, keys, gval, queued):
    """A full heap: drop its stale entries (a state since queued again, or done), re-heapify, and double it where
    it is still more than half full."""
    m = 0
    for i in range(hn):
        slot = _find(keys, hs[i])
        if queued[slot] == hf[i] and gval[slot] == hg[i]:
            hf[m], hg[m], hs[m] = hf[i], hg[i], hs[i]
            m += 1
    for i in range(m // 2 - 1, -1, -1):
        _sift_down(hf, hg, hs, m, i, hf[i], hg[i], hs[i])
    if 2 * m > hf.size:
        nf, ng, ns = np.empty(2 * hf.size), np.empty(2 * hf.size), np.empty(2 * hf.size, dtype=np.int64)
        nf[:m], ng[:m], ns[:m] = hf[:m], hg[:m], hs[:m]
        return nf, ng, ns, m
    return hf, hg, hs, m


@njit(cache=True)
def _distances(goal, weights, opt_ptr, opt_node, opt_edge):
    """Every node's distance to ``goal`` with each edge at ``weights`` (Dijkstra)."""
    V = opt_ptr.size - 1
    dist = np.full(V, np.inf)
    dist[goal] = 0.0
    hf, hg, hs = np.empty(opt_node.size + 1), np.zeros(opt_node.size + 1), np.empty(opt_node.size + 1, np.int64)
    hf[0], hs[0], hn = 0.0, goal, 1
    while hn > 0:
        d, u = hf[0], hs[0]
        hn -= 1
        _sift_down(hf, hg, hs, hn, 0, hf[hn], hg[hn], hs[hn])
        if d > dist[u]:
            continue
        for p in range(opt_ptr[u] + 1, opt_ptr[u + 1]):
            v = opt_node[p]
            nd = d + weights[opt_edge[p]]
            if nd < dist[v]:
                dist[v] = nd
                _sift_up(hf, hg, hs, hn, nd, 0.0, v)
                hn += 1
    return dist


@njit(cache=True)
def _expand(b, bs, bg, btop, bbefore, single, radix, V, h, weight, opt_ptr, opt_node, opt_edge, full, supported,
            sup_ptr, sup_node, supporter_cost, group_ptr, first, keys, gval, fw, iw, fn, iv, same, out_t, out_g, out_f,
            out_slot, counts, laters, overflow):  # fmt: skip
    """The successors of state ``s = bs[b]`` (cost so far ``g0 = bg[b]``) with ``f`` up to ``top = btop[b]`` and above
    ``before = bbefore[b]`` (those generated when it was last expanded) that the table does not already hold as
    cheaply: their numbers, costs so far, ``f`` and table slots in row ``b`` of ``out_*``. Sets ``counts[b]`` to their
    count, ``laters[b]`` to the least ``f`` (or a lower bound on it) of the successors left out, and
    ``overflow[b]`` where row ``b`` had no room for them all (the expansion is then to be done again with more). It
    reads the table and writes only row ``b`` of its scratch (``fw``, ``iw``, ``fn``, ``iv``, ``same``) and of its
    results, so states expand side by side.

    They are enumerated depth first over the robots, each robot's options in increasing order of
    ``weight[e] + h(next)`` (a lower bound on what the option adds to ``f``), so that a prefix whose bound already
    exceeds ``top`` is cut, with every option after it."""
    n = radix.size
    s, g0, top, before = bs[b], bg[b], btop[b], bbefore[b]
    mv_full, mv_sup, low, mv_mask, rank = fw[b, 0], fw[b, 1], fw[b, 2], iw[b, 0], iw[b, 1]
    tail, prefix, nopt, at, choice, pos, nxt = fn[b, 0], fn[b, 1], iv[b, 0], iv[b, 1], iv[b, 2], iv[b, 3], iv[b, 4]
    same = same[b]
    for i in range(n):
        pos[i] = (s // radix[i]) % V
    for i in range(1, n):
        same[i] = pos[i] == pos[i - 1] and not first[i]
    _prepare(pos, opt_ptr, opt_edge, full, supported, sup_ptr, sup_node, nopt, mv_full, mv_sup, mv_mask)
    tail[n] = 0.0
    prefix[0] = 0.0
    for i in range(n - 1, -1, -1):
        if single:
            break
        base = opt_ptr[pos[i]]
        low[i, 0] = h[i, pos[i]]
        for k in range(1, nopt[i]):
            e = opt_edge[base + k]  # unsupported for certain where no teammate stands on a support node
            low[i, k] = (weight[e] if mv_mask[i, k] != 0 else full[e]) + h[i, opt_node[base + k]]
        _order(low[i], nopt[i], rank[i])
        tail[i] = tail[i + 1] + low[i, rank[i, 0]]
    room = top + _TIE * max(1.0, abs(top)) - g0
    later = np.inf
    count = 0
    i = 0
    at[0] = 0
    mover, option = 0, 0
    choice[:] = 0
    while True:
        if single:  # one robot moves (the first of the interchangeable robots on a node)
            choice[mover] = 0
            option += 1
            while mover < n and (option >= nopt[mover] or same[mover]):
                mover += 1
                option = 1
            if mover == n:
                break
            choice[mover] = option
        else:  # the next combination, depth first, cut where its bound exceeds the key
            while i >= 0:
                if at[i] < nopt[i]:
                    f_low = prefix[i] + low[i, rank[i, at[i]]] + tail[i + 1]
                    if f_low <= room:
                        if i < n - 1:
                            prefix[i + 1] = prefix[i] + low[i, rank[i, at[i]]]
                            i += 1
                            at[i] = at[i - 1] if same[i] else 0
                            continue
                        break
                    later = min(later, g0 + f_low)  # this option, and so every later one, is left out
                    at[i] = nopt[i]
                i -= 1
                if i >= 0:
                    at[i] += 1
            if i < 0:
                break
            moving = False
            for j in range(n):
                choice[j] = rank[j, at[j]]
                moving = moving or choice[j] != 0
            at[i] += 1
            if not moving:
                continue
        step = _combo_cost(choice, mv_full, mv_sup, mv_mask, supporter_cost)
        hh = 0.0
        for j in range(n):
            nxt[j] = opt_node[opt_ptr[pos[j]] + choice[j]]
            hh += h[j, nxt[j]]
        g1 = g0 + step
        if g1 + hh - g0 > room:
            later = min(later, g1 + hh)
            continue
        if g1 + hh <= before:
            continue
        _canonical(nxt, group_ptr)
        t = 0
        for j in range(n):
            t += nxt[j] * radix[j]
        slot = _find(keys, t)
        if keys[slot] != -1 and g1 >= gval[slot]:
            continue
        if count == out_t.shape[1]:
            counts[b], laters[b], overflow[b] = count, later, True
            return
        out_t[b, count], out_g[b, count], out_f[b, count], out_slot[b, count] = t, g1, g1 + hh, slot
        count += 1
    counts[b], laters[b], overflow[b] = count, later, False


@njit(cache=True, parallel=True)
def _expand_batch(batch, bs, bg, btop, bbefore, single, radix, V, h, weight, opt_ptr, opt_node, opt_edge, full,
                  supported, sup_ptr, sup_node, supporter_cost, group_ptr, first, keys, gval, fw, iw, fn, iv, same,
                  out_t, out_g, out_f, out_slot, counts, laters, overflow):  # fmt: skip
    """:func:`_expand` for the ``batch`` states ``bs[:batch]``, one per thread at a time (``prange``)."""
    for b in prange(batch):
        _expand(b, bs, bg, btop, bbefore, single, radix, V, h, weight, opt_ptr, opt_node, opt_edge, full, supported,
                sup_ptr, sup_node, supporter_cost, group_ptr, first, keys, gval, fw, iw, fn, iv, same, out_t, out_g,
                out_f, out_slot, counts, laters, overflow)  # fmt: skip


@njit(cache=True)
def _wider(out_t, out_g, out_f, out_slot):
    """The successor buffers with twice the room for each item, what they hold kept."""
    rows, cap = out_t.shape
    t, g, f, s = np.empty((rows, 2 * cap), np.int64), np.empty((rows, 2 * cap)), np.empty((rows, 2 * cap)), np.empty(
        (rows, 2 * cap), np.int64)  # fmt: skip
    t[:, :cap], g[:, :cap], f[:, :cap], s[:, :cap] = out_t, out_g, out_f, out_slot
    return t, g, f, s


@njit(cache=True)
def _search(start, goal, h, weight, bound, single, group_ptr, V, opt_ptr, opt_node, opt_edge, full, supported, sup_ptr,
            sup_node, supporter_cost, max_states, batch_size, ramp, room):  # fmt: skip
    """Partial-expansion A* from ``start`` to ``goal`` (canonical node vectors), keeping no state whose ``f``
    exceeds ``bound`` (the cost of a known plan). Returns the status (0: found, 1: no crossing, 2: more states
    than ``max_states``), the states expanded and stored, and the chain of state numbers from the start to the goal
    with each one's cost so far.

    A state is queued under a key ``F`` (first its ``f``). Popped, it generates only its successors with
    ``f ≤ F`` and is queued again under the least ``f`` it left out, or a lower bound on it: successors whose ``f``
    exceeds the optimum are never stored. Up to ``batch_size`` states queued under the least key are popped at once
    (one more for every ``ramp`` states expanded) and expanded side by side (:func:`_expand_batch`), each with room
    for ``room`` successors at first; their successors are then stored one after another, in order. A successor's
    ``f`` is at least its parent's key, so no state of a batch is ever reached more cheaply than it was expanded at,
    and the result does not depend on the threads."""
    n = start.size
    radix = np.empty(n, dtype=np.int64)
    r = 1
    for i in range(n):
        radix[i] = r
        r *= V
    size = 1 << 12
    keys = np.full(size, -1, dtype=np.int64)
    gval, queued = np.empty(size), np.empty(size)  # cost so far; the key it is queued under (inf: done)
    parent = np.empty(size, dtype=np.int64)
    done = np.full(size, -np.inf)  # the key it was last expanded under (-inf: never)
    hf, hg, hs = np.empty(size), np.empty(size), np.empty(size, dtype=np.int64)
    width = 1
    for u in range(V):
        width = max(width, opt_ptr[u + 1] - opt_ptr[u])
    first = np.zeros(n, dtype=np.bool_)
    for g in range(group_ptr.size - 1):
        first[group_ptr[g]] = True
    B = batch_size
    # each item's scratch: per robot and option its full and supported cost, its lower bound on what it adds to f,
    # its support mask and the options by that bound; Σ of the least bounds from robot i on, the prefix's; per
    # robot its option count, option at, choice, node and next node; whether it shares its node with the robot before
    fw, iw = np.empty((B, 3, n, width)), np.empty((B, 2, n, width), dtype=np.int64)
    fn, iv = np.zeros((B, 2, n + 1)), np.zeros((B, 5, n), dtype=np.int64)
    same = np.zeros((B, n), dtype=np.bool_)
    out_t, out_g, out_f = np.empty((B, room), dtype=np.int64), np.empty((B, room)), np.empty((B, room))
    out_slot = np.empty((B, room), dtype=np.int64)
    bs, bg, btop, bbefore = np.empty(B, dtype=np.int64), np.empty(B), np.empty(B), np.empty(B)
    counts, laters, overflow = np.empty(B, dtype=np.int64), np.empty(B), np.zeros(B, dtype=np.bool_)
    s0, target, h0 = 0, 0, 0.0
    for i in range(n):
        s0 += start[i] * radix[i]
        target += goal[i] * radix[i]
        h0 += h[i, start[i]]
    limit = bound + _TIE * max(1.0, abs(bound))
    slot = _find(keys, s0)
    keys[slot], gval[slot], parent[slot], queued[slot], done[slot] = s0, 0.0, -1, h0, -np.inf
    stored, expanded, status = 1, 0, 1
    hf[0], hg[0], hs[0], hn = h0, 0.0, s0, 1
    while hn > 0:
        m = 0
        least = np.inf
        batch = min(B, 1 + expanded // ramp)  # a small search stays one state at a time
        while hn > 0 and m < batch:
            key, g0, s = hf[0], hg[0], hs[0]
            if m > 0 and (key > least or s == target):  # the batch: one key, and the goal alone
                break
            hn -= 1
            _sift_down(hf, hg, hs, hn, 0, hf[hn], hg[hn], hs[hn])
            here = _find(keys, s)
            if queued[here] != key or gval[here] != g0:
                continue
            queued[here] = np.inf
            before = done[here]  # the successors with f up to here were generated before
            if before == -np.inf:
                expanded += 1
            else:
                before += _TIE * max(1.0, abs(before))
            if s == target:
                status = 0
                break
            least = key
            top = limit if single else min(key, limit)
            done[here] = top
            bs[m], bg[m], btop[m], bbefore[m] = s, g0, top, before
            m += 1
        if status == 0:
            break
        if m == 1:
            _expand(0, bs, bg, btop, bbefore, single, radix, V, h, weight, opt_ptr, opt_node, opt_edge, full, supported,
                    sup_ptr, sup_node, supporter_cost, group_ptr, first, keys, gval, fw, iw, fn, iv, same, out_t, out_g,
                    out_f, out_slot, counts, laters, overflow)  # fmt: skip
        elif m > 1:
            _expand_batch(m, bs, bg, btop, bbefore, single, radix, V, h, weight, opt_ptr, opt_node, opt_edge, full,
                          supported, sup_ptr, sup_node, supporter_cost, group_ptr, first, keys, gval, fw, iw, fn, iv,
                          same, out_t, out_g, out_f, out_slot, counts, laters, overflow)  # fmt: skip
        for b in range(m):
            while overflow[b]:  # too many successors for the room: more room for all, and this state again
                out_t, out_g, out_f, out_slot = _wider(out_t, out_g, out_f, out_slot)
                _expand(b, bs, bg, btop, bbefore, single, radix, V, h, weight, opt_ptr, opt_node, opt_edge, full,
                        supported, sup_ptr, sup_node, supporter_cost, group_ptr, first, keys, gval, fw, iw, fn, iv,
                        same, out_t, out_g, out_f, out_slot, counts, laters, overflow)  # fmt: skip
        table = keys.size  # the slots found while expanding hold until the table grows
        for b in range(m):  # queue a state again for the successors it left out (before any is reached again)
            if laters[b] <= limit:
                here = _find(keys, bs[b])
                queued[here] = laters[b]
                if hn == hf.size:
                    hf, hg, hs, hn = _make_room(hf, hg, hs, hn, keys, gval, queued)
                _sift_up(hf, hg, hs, hn, laters[b], bg[b], bs[b])
                hn += 1
        for b in range(m):
            s = bs[b]
            for k in range(counts[b]):  # store the successor, unless the table now holds it as cheaply, and queue it
                t, g1, f1 = out_t[b, k], out_g[b, k], out_f[b, k]
                # the slot found while expanding is on its probe chain until the table grows
                slot = _probe(keys, t, out_slot[b, k]) if keys.size == table else _find(keys, t)
                if keys[slot] == -1:
                    if stored >= max_states:
                        return 2, expanded, stored, np.empty(0, np.int64), np.empty(0)
                    if 10 * (stored + 1) > 7 * keys.size:
                        keys, gval, parent, queued, done = _grow(keys, gval, parent, queued, done)
                        slot = _find(keys, t)
                    keys[slot] = t
                    stored += 1
                elif g1 >= gval[slot]:
                    continue
                gval[slot], parent[slot], queued[slot], done[slot] = g1, s, f1, -np.inf
                if hn == hf.size:
                    hf, hg, hs, hn = _make_room(hf, hg, hs, hn, keys, gval, queued)
                _sift_up(hf, hg, hs, hn, f1, g1, t)
                hn += 1
    if status != 0:
        return status, expanded, stored, np.empty(0, np.int64), np.empty(0)
    length, s = 0, target
    while s != -1:
        length += 1
        s = parent[_find(keys, s)]
    chain, costs = np.empty(length, dtype=np.int64), np.empty(length)
    s = target
    for k in range(length - 1, -1, -1):
        slot = _find(keys, s)
        chain[k], costs[k] = s, gval[slot]
        s = parent[slot]
    return 0, expanded, stored, chain, costs


@njit(cache=True)
def _realise(chain, costs, start, group_ptr, V, opt_ptr, opt_node, opt_edge, full, supported, sup_ptr, sup_node,
             supporter_cost):  # fmt: skip
    """The robots' nodes along a chain of canonical states, from the robots' own starts: at each step, the first
    way (depth first over the robots, staying first) to hand the next state's nodes out to the robots of each group,
    each robot onto one of its options, that costs what the search paid (``path[0, 0] = −1``: none did, a bug)."""
    n = start.size
    width = 1
    for u in range(V):
        width = max(width, opt_ptr[u + 1] - opt_ptr[u])
    nopt = np.empty(n, dtype=np.int64)
    mv_full, mv_sup = np.empty((n, width)), np.empty((n, width))
    mv_mask = np.empty((n, width), dtype=np.int64)
    group = np.empty(n, dtype=np.int64)
    for g in range(group_ptr.size - 1):
        group[group_ptr[g] : group_ptr[g + 1]] = g
    onto = np.empty((n, width), dtype=np.int64)  # each robot's options onto a node of the next state's group …
    slot = np.empty((n, width), dtype=np.int64)  # … and the first place of that node among the group's
    left = np.zeros(n, dtype=np.int64)  # robots still to take each node (kept at its first place)
    count, at = np.zeros(n, np.int64), np.zeros(n, np.int64)
    choice, want_nodes = np.zeros(n, np.int64), np.empty(n, np.int64)
    path = np.empty((chain.size, n), dtype=np.int64)
    path[0] = start
    for t in range(chain.size - 1):
        pos = path[t]
        want = costs[t + 1] - costs[t]
        s = chain[t + 1]
        for j in range(n):
            want_nodes[j] = s % V
            s //= V
        left[:] = 0
        head = 0
        for g in range(group_ptr.size - 1):
            for j in range(group_ptr[g], group_ptr[g + 1]):
                if j == group_ptr[g] or want_nodes[j] != want_nodes[j - 1]:
                    head = j
                left[head] += 1
        _prepare(pos, opt_ptr, opt_edge, full, supported, sup_ptr, sup_node, nopt, mv_full, mv_sup, mv_mask)
        for i in range(n):
            count[i] = 0
            for k in range(nopt[i]):
                node = opt_node[opt_ptr[pos[i]] + k]
                for j in range(group_ptr[group[i]], group_ptr[group[i] + 1]):
                    if want_nodes[j] == node:
                        onto[i, count[i]], slot[i, count[i]] = k, j
                        count[i] += 1
                        break
        found = False
        i = 0
        at[0] = 0
        while i >= 0:
            if at[i] >= count[i]:
                i -= 1
                if i >= 0:
                    left[slot[i, at[i]]] += 1
                    at[i] += 1
                continue
            d = slot[i, at[i]]
            if left[d] == 0:
                at[i] += 1
                continue
            left[d] -= 1
            choice[i] = onto[i, at[i]]
            if i < n - 1:
                i += 1
                at[i] = 0
                continue
            step = _combo_cost(choice, mv_full, mv_sup, mv_mask, supporter_cost)
            if abs(step - want) <= _TIE * max(1.0, abs(want)):
                found = True
                break
            left[d] += 1
            at[i] += 1
        if not found:
            path[0, 0] = -1
            return path
        for j in range(n):
            path[t + 1, j] = opt_node[opt_ptr[pos[j]] + choice[j]]
    return path


@njit(cache=True)
def _merge(path, opt_ptr, opt_node, opt_edge, full, supported, sup_ptr, sup_node, supporter_cost):
    """Consecutive steps joined into one where no robot moves twice and the joined step costs what they did
    together: the same crossing at the same cost, in fewer steps."""
    T, n = path.shape
    width = 1
    for u in range(opt_ptr.size - 1):
        width = max(width, opt_ptr[u + 1] - opt_ptr[u])
    nopt = np.empty(n, dtype=np.int64)
    mv_full, mv_sup = np.empty((n, width)), np.empty((n, width))
    mv_mask = np.empty((n, width), dtype=np.int64)
    choice = np.zeros(n, np.int64)
    keep = np.zeros(T, dtype=np.bool_)
    keep[0] = True
    here, spent = 0, 0.0  # the last kept row, and the cost of the steps since
    for t in range(T - 1):
        _prepare(path[t], opt_ptr, opt_edge, full, supported, sup_ptr, sup_node, nopt, mv_full, mv_sup, mv_mask)
        for i in range(n):
            for k in range(nopt[i]):
                if opt_node[opt_ptr[path[t, i]] + k] == path[t + 1, i]:
                    choice[i] = k
        step = _combo_cost(choice, mv_full, mv_sup, mv_mask, supporter_cost)
        joinable = t > here
        if joinable:
            _prepare(path[here], opt_ptr, opt_edge, full, supported, sup_ptr, sup_node, nopt, mv_full, mv_sup,
                     mv_mask)  # fmt: skip
            for i in range(n):
                moved = 0
                choice[i] = -1
                for r in range(here, t + 1):
                    moved += path[r + 1, i] != path[r, i]
                for k in range(nopt[i]):
                    if opt_node[opt_ptr[path[here, i]] + k] == path[t + 1, i]:
                        choice[i] = k
                joinable = joinable and moved <= 1 and choice[i] >= 0
            if joinable:
                joined = _combo_cost(choice, mv_full, mv_sup, mv_mask, supporter_cost)
                joinable = abs(joined - (spent + step)) <= _TIE * max(1.0, spent + step)
        if joinable:
            spent += step
        else:
            keep[t] = True
            here, spent = t, step
    keep[T - 1] = True
    return path[keep]


@njit(cache=True)
def _batch_costs(positions, moves, opt_ptr, opt_node, opt_edge, full, supported, sup_ptr, sup_node, supporter_cost):
    B, n = positions.shape
    width = 1
    for u in range(opt_ptr.size - 1):
        width = max(width, opt_ptr[u + 1] - opt_ptr[u])
    nopt = np.empty(n, dtype=np.int64)
    mv_full, mv_sup = np.empty((n, width)), np.empty((n, width))
    mv_mask = np.empty((n, width), dtype=np.int64)
    choice = np.zeros(n, np.int64)
    out = np.empty(B)
    for b in range(B):
        pos = positions[b]
        _prepare(pos, opt_ptr, opt_edge, full, supported, sup_ptr, sup_node, nopt, mv_full, mv_sup, mv_mask)
        ok = True
        for i in range(n):
            choice[i] = -1
            for k in range(nopt[i]):
                if opt_node[opt_ptr[pos[i]] + k] == moves[b, i]:
                    choice[i] = k
            ok = ok and choice[i] >= 0
        out[b] = _combo_cost(choice, mv_full, mv_sup, mv_mask, supporter_cost) if ok else np.nan
    return out


# --- the solver -------------------------------------------------------------------------------------------------


def step_costs(problem: GraphProblem, positions: np.ndarray, moves: np.ndarray) -> np.ndarray:
    """The team cost of each step ``positions → moves`` ``(B, n)`` as the compiled search computes it (NaN: a move
    along no edge); :func:`covermove.graph.cost.step` is the model it must equal (tested)."""
    a = _Arrays.build(problem)
    here = np.ascontiguousarray(positions, dtype=np.int64).reshape(-1, problem.n_robots)
    there = np.ascontiguousarray(moves, dtype=np.int64).reshape(-1, problem.n_robots)
    return _batch_costs(here, there, a.opt_ptr, a.opt_node, a.opt_edge, a.full, a.supported, a.sup_ptr, a.sup_node,
                        float(problem.supporter_cost))  # fmt: skip


def heuristic_weights(problem: GraphProblem) -> np.ndarray:
    """Each edge's weight in the heuristic: its cost, or for a risky edge ``min(c_e, c̃_e + c′/(n − 1))`` (a lone
    robot is never supported)."""
    full = np.array([e.cost for e in problem.edges], dtype=np.float64)
    supported = np.array([e.cost if e.supported_cost is None else e.supported_cost for e in problem.edges])
    if problem.n_robots < 2:
        return full
    return np.minimum(full, supported + problem.supporter_cost / (problem.n_robots - 1))


def shortest_step(u: int, neighbours: np.ndarray, edge_costs: np.ndarray, dist: np.ndarray) -> int:
    """The next node from ``u`` on a shortest walk to the goal of ``dist`` (every node's distance to it): the
    lowest-numbered of ``u``'s ``neighbours`` (sorted; ``edge_costs`` the costs of the edges to them) with
    ``c + dist[v] ≤ dist[u]`` within the solver's tie tolerance; ``u`` itself at the goal or where no neighbour
    is (an isolated node)."""
    if dist[u] > 0:
        limit = dist[u] * (1 + _TIE)
        for v, c in zip(neighbours.tolist(), edge_costs.tolist(), strict=True):  # scalars: a few neighbours each
            if c + dist[v] <= limit:
                return v
    return u


def independent_path(problem: GraphProblem) -> np.ndarray:
    """Every robot along its own shortest path with every edge at its full cost (at a tie, to the lowest node),
    all of them moving at once, each waiting at its goal once there: the robots' nodes ``(T + 1, n)``."""
    a = _Arrays.build(problem)
    walks = []
    for s, g in zip(problem.starts, problem.goals, strict=True):
        dist = _distances(g, a.full, a.opt_ptr, a.opt_node, a.opt_edge)
        walk = [s]
        while walk[-1] != g:
            options = slice(a.opt_ptr[walk[-1]] + 1, a.opt_ptr[walk[-1] + 1])  # its neighbours, past the stay
            walk.append(shortest_step(walk[-1], a.opt_node[options], a.full[a.opt_edge[options]], dist))
        walks.append(walk)
    T = max(len(w) for w in walks)
    return np.array([[w[min(t, len(w) - 1)] for w in walks] for t in range(T)], dtype=np.int64)


def uncoordinated_cost(problem: GraphProblem) -> float:
    """The cost of :func:`independent_path` by the kernel's step rule: the search's upper bound ``U``."""
    known = independent_path(problem)
    return float(step_costs(problem, known[:-1], known[1:]).sum()) if len(known) > 1 else 0.0


def _optimum(problem: GraphProblem, single: bool) -> tuple[np.ndarray, float, int, int]:
    """An optimal plan (the robots' nodes), its cost as the search added it up, and the states expanded and
    stored."""
    n, V = problem.n_robots, problem.n_nodes
    a = _Arrays.build(problem)
    order = np.array(sorted(range(n), key=lambda i: (problem.goals[i], i)), dtype=np.int64)  # groups side by side
    goals = np.array(problem.goals, dtype=np.int64)[order]
    starts = np.array(problem.starts, dtype=np.int64)[order]
    group_ptr = np.flatnonzero(np.r_[True, goals[1:] != goals[:-1], True]).astype(np.int64)
    weights = heuristic_weights(problem)
    dist = {g: _distances(g, weights, a.opt_ptr, a.opt_node, a.opt_edge) for g in set(goals.tolist())}
    h = np.stack([dist[g] for g in goals.tolist()])
    start = starts.copy()
    for lo, hi in itertools.pairwise(group_ptr):
        start[lo:hi].sort()
    bound = uncoordinated_cost(problem)  # a plan's: no state whose f exceeds it is kept
    graph = (V, a.opt_ptr, a.opt_node, a.opt_edge, a.full, a.supported, a.sup_ptr, a.sup_node)
    c = float(problem.supporter_cost)
    status, expanded, stored, chain, costs = _search(start, goals, h, weights, bound, single, group_ptr, *graph, c,
                                                MAX_STATES, BATCH, RAMP, ROOM)  # fmt: skip
    if status == 2:
        raise ProblemTooLarge(f"{problem.name}: the search stored {MAX_STATES:,} joint states (docs/model.md §11.3)")
    if status != 0:
        raise CovermoveError(f"{problem.name}: no joint crossing reaches every goal")
    inner = _realise(chain, costs, starts, group_ptr, *graph, c)
    if inner[0, 0] < 0:
        raise CovermoveError(f"{problem.name}: the compiled search's plan cannot be retraced (a bug)")
    inner = _merge(inner, *graph[1:], c)
    plan = np.empty_like(inner)
    plan[:, order] = inner
    return plan, float(costs[-1]), int(expanded), int(stored)


def solve(problem: GraphProblem) -> GraphPlan:
    """The optimal crossing of ``problem`` (every robot from its start to its goal), by A*."""
    started = time.perf_counter()
    check_size(problem)
    single = problem.supporter_cost == 0.0
    plan, total, expanded, stored = _optimum(problem, single)
    if problem.max_steps is not None and len(plan) - 1 > problem.max_steps and single:
        plan, total, more, stored = _optimum(problem, False)  # joint steps: an optimum in fewer steps, maybe
        expanded += more
    if problem.max_steps is not None and len(plan) - 1 > problem.max_steps:
        raise CovermoveError(
            f"{problem.name}: the optimum found takes {len(plan) - 1} steps, more than max_steps = "
            f"{problem.max_steps}; a horizon that binds is not solved yet (remove max_steps or raise it)"
        )
    replayed = cost.replay(problem, plan)
    if abs(replayed - total) > 1e-6 * max(1.0, abs(replayed)):
        raise CovermoveError(
            f"{problem.name}: the compiled search's cost {total:g} differs from the cost model's {replayed:g} "
            "(a bug; docs/model.md §11.3)"
        )
    return GraphPlan(plan, replayed, expanded, time.perf_counter() - started, stored)
