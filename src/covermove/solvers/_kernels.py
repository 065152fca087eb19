"""Compiled (numba) kernels of the lattice solvers: the backward sweep over joint states with the best-guard search
inside it (docs/model.md §3.1–§3.3).

A joint state is, for each *class* of equally sized slots, a multiset of grid cells (a slot is one robot for the
exact solver, one group of robots for the group planner). A state's rank is the mixed-radix combination of each
class's colex rank (the combinatorial number system), class 0 least significant. Every move that is not standing
still advances some slot to a larger cell, so the sum of cells grows: the sweep visits states in stages of equal
cell sum, from the goal backwards, and the states of one stage are independent (``prange`` over them).

For each state the kernel enumerates joint speeds depth first, slot ``S−1`` first and slot 0 innermost:

* co-located slots of one class are interchangeable: they take non-decreasing speed levels (multisets, §3.2);
* a slot whose higher levels all land on ``L`` takes only the lowest of them, and a slot at ``L`` only level 0
  (§3.2: the same next state with a guard factor at least as strong);
* the cost model's ingredients are tables built once by the caller from :mod:`covermove.route.cost`: the unguarded
  risk per cell (``raw_t``) and the guard factor per (cell, level) (``factor_t``, here as target lists);
* the guard search keeps, per depth, the set of guard-product vectors ``G`` that the chosen slots' assignments can
  produce (duplicates removed); a slot with one target is folded into a product; slot 0, innermost, is solved
  exactly by the greedy rule for interchangeable robots (its ``w`` robots share position and speed, and the risk
  is separable and convex in how many of them guard each adversary, §3.3).

Ties between joint speeds go to the lexicographically smallest speed vector over the slots in sorted order
(within the relative tolerance ``tie``, so that floating-point noise does not decide them). Nothing here reads
a global of another module, so numba's cache (keyed on this file) stays sound.
"""

from __future__ import annotations

import numpy as np
from numba import njit, prange


@njit(cache=True)
def _colex_unrank(rank, k, comb, top, out, offset):
    """Write the sorted k-multiset of colex rank ``rank`` into ``out[offset:offset+k]`` (cells ≤ ``top − k``)."""
    r = rank
    hi = top
    for i in range(k - 1, -1, -1):
        # largest x in [i, hi] with C(x, i+1) <= r
        lo = i
        h = hi
        while lo < h:
            mid = (lo + h + 1) >> 1
            if comb[mid, i + 1] <= r:
                lo = mid
            else:
                h = mid - 1
        out[offset + i] = lo - i
        r -= comb[lo, i + 1]
        hi = lo - 1


@njit(cache=True)
def _unrank(rank, cls_start, cls_end, stride, count, comb, top, out):
    for c in range(len(cls_start)):
        r = (rank // stride[c]) % count[c]
        _colex_unrank(r, cls_end[c] - cls_start[c], comb, top + cls_end[c] - cls_start[c] - 1, out, cls_start[c])


@njit(cache=True, parallel=True)
def stage_order(n_states, cls_start, cls_end, stride, count, comb, top):
    """State ranks in decreasing order of their cell sum, and the bounds of each stage in that order."""
    n_slots = cls_end[-1]
    key = np.empty(n_states, dtype=np.int64)
    n_chunks = 64
    per = (n_states + n_chunks - 1) // n_chunks
    for ch in prange(n_chunks):
        cells = np.empty(n_slots, dtype=np.int64)
        for r in range(ch * per, min(n_states, (ch + 1) * per)):
            _unrank(r, cls_start, cls_end, stride, count, comb, top, cells)
            key[r] = cells.sum()
    max_key = n_slots * top
    counts = np.zeros(max_key + 2, dtype=np.int64)
    for r in range(n_states):
        counts[max_key - key[r] + 1] += 1
    for s in range(1, max_key + 2):
        counts[s] += counts[s - 1]
    bounds = counts.copy()
    order = np.empty(n_states, dtype=np.int64)
    for r in range(n_states):
        s = max_key - key[r]
        order[counts[s]] = r
        counts[s] += 1
    return order, bounds


TABLES = (
    "cls_of",
    "cls_start",
    "cls_end",
    "stride",
    "count",
    "weight",
    "radix",
    "comb",
    "top",
    "next_idx",
    "max_lvl",
    "raw_t",
    "ntarg",
    "targ",
    "tfac",
    "finish",
    "dt",
    "penalty",
    "tie",
)
"""The model's arrays and constants that every sweep reads, in the order of the ``tables`` tuple the kernels take
(:meth:`covermove.solvers.lattice.SweepModel._args` builds it)."""
_WEIGHT, _NEXT_IDX, _RAW_T = (TABLES.index(name) for name in ("weight", "next_idx", "raw_t"))
U = np.uint64
"""Array indices are cast to unsigned in the hot loops: numba then skips its negative-index wraparound."""


@njit(cache=True, inline="always")
def _ipow(f, w):
    """``f**w`` for a small non-negative integer ``w`` by repeated products."""
    out = 1.0
    for _ in range(w):
        out *= f
    return out


@njit(cache=True)
def _evaluate(rank, value, ints, floats, cand, tables):
    """Least ``step cost + value[next]`` over the joint speeds of one state, the joint index that attains it, and
    the number of transitions tried.

    ``ints``, ``floats`` and ``cand`` are the caller's scratch (:func:`_scratch`); ``tables`` the model's arrays and
    constants (:data:`TABLES`, in that order).
    """
    (
        cls_of,
        cls_start,
        cls_end,
        stride,
        count,
        weight,
        radix,
        comb,
        top,
        next_idx,
        max_lvl,
        raw_t,
        ntarg,
        targ,
        tfac,
        finish,
        dt,
        penalty,
        tie,
    ) = tables
    n_slots = len(weight)
    m = raw_t.shape[0]
    width = next_idx.shape[1]
    cw = comb.shape[1]
    ncomb = comb.ravel()
    cap = cand.shape[0] // ((n_slots + 1) * max(m, 1))
    # int scratch layout
    cells = ints[0:n_slots]
    lvl = ints[n_slots : 2 * n_slots]
    o = 2 * n_slots
    jid = ints[o : o + n_slots + 1]
    o += n_slots + 1
    rk = ints[o : o + n_slots + 1]
    o += n_slots + 1
    ncand = ints[o : o + n_slots + 1]
    o += n_slots + 1
    cref = ints[o : o + n_slots + 1]
    o += n_slots + 1
    low = ints[o : o + n_slots + 1]
    o += n_slots + 1
    high = ints[o : o + n_slots + 1]
    o += n_slots + 1
    moved = ints[o : o + n_slots + 1]
    o += n_slots + 1
    comp = ints[o : o + m + 1]
    o += m + 1
    o_nb = ints[o : o + width]
    o += width
    o_r = ints[o : o + width]
    o += width
    o_t = ints[o : o + width]
    o += width
    o_q = ints[o : o + width]
    o += width
    srt = ints[o : o + (n_slots + 1) * n_slots]
    o += (n_slots + 1) * n_slots
    hsize = _hash_size(cap)
    hstamp = ints[o : o + hsize]
    o += hsize
    hidx = ints[o : o + hsize]
    o += hsize
    stamp = ints[o : o + 1]
    # float scratch layout
    acc = floats[0 : (n_slots + 1) * m]
    f = (n_slots + 1) * m
    fold = floats[f : f + (n_slots + 1) * m]
    f += (n_slots + 1) * m
    unf = floats[f : f + n_slots + 1]
    f += n_slots + 1
    o_u = floats[f : f + width]
    f += width
    o_f = floats[f : f + width]
    f += width
    o_raw = floats[f : f + width * m]
    f += width * m
    work = floats[f : f + m]
    f += m
    o_v = floats[f : f + width]
    f += width
    o_c = floats[f : f + width]
    f += width
    ct = floats[f : f + m * cap]
    f += m * cap
    tmp2 = floats[f : f + max(m, 1)]

    _unrank(rank, cls_start, cls_end, stride, count, comb, top, cells)
    for j in range(m):
        acc[n_slots * m + j] = 0.0
        fold[n_slots * m + j] = 1.0
        cand[(n_slots * cap) * m + j] = 1.0
    unf[n_slots] = 0.0
    moved[n_slots] = 0
    jid[n_slots] = 0
    rk[n_slots] = 0
    ncand[n_slots] = 1
    cref[n_slots] = n_slots
    # the innermost slot's options, once per state
    g0 = cells[0]
    w0 = weight[0]
    for l0 in range(max_lvl[g0] + 1):
        nb0 = next_idx[g0, l0]
        q0 = nb0 * width + l0
        o_nb[l0] = nb0
        o_q[l0] = q0
        o_u[l0] = w0 if nb0 < finish else 0.0
        for j in range(m):
            o_raw[l0 * m + j] = w0 * raw_t[j, U(nb0)]
        r0 = ntarg[U(q0)]
        o_r[l0] = r0
        o_t[l0] = targ[U(q0), 0]
        # the share of its target's risk that a single-target guard removes (0 unless exactly one target)
        o_f[l0] = 0.0 if r0 != 1 else 1.0 - (tfac[U(q0), 0] if w0 == 1 else _ipow(tfac[U(q0), 0], w0))
    best = np.inf
    best_idx = -1
    leaves = 0  # transitions evaluated
    below = np.inf  # a total below this wins outright; one up to `above` wins with a smaller joint index
    above = np.inf
    x1_r = 0
    x1_q = 0
    x1_w = 0
    k = n_slots - 1
    lvl[k] = -1
    while True:
        g = cells[k]
        hi = max_lvl[g]
        if k + 1 < n_slots and cls_of[k + 1] == cls_of[k] and cells[k + 1] == g and lvl[k + 1] < hi:
            hi = lvl[k + 1]  # co-located slots of a class: non-decreasing levels (a multiset)
        if k == 0:
            # ---- the innermost slot: every level, with the rank and the guards of the others fixed
            n_low = cls_end[0] - 1  # class-0 slots already placed (slots 1 .. cls_end[0]−1), sorted in srt row 1
            s_low = 0
            for p in range(n_low + 1):
                low[p] = s_low
                if p < n_low:
                    s_low += ncomb[U((srt[n_slots + p] + p) * cw + p + 1)]
            s_high = 0
            for p in range(n_low, -1, -1):
                if p < n_low:
                    s_high += ncomb[U((srt[n_slots + p] + p + 1) * cw + p + 2)]
                high[p] = s_high
            src = cref[1]
            base = rk[1]
            stays = moved[1] == 0
            u1 = unf[1]
            j1 = jid[1]
            rad0 = radix[0]
            n_opt = hi + 1
            # phase 1: the successors' values (their loads overlap)
            for l0 in range(n_opt):
                nb0 = o_nb[l0]
                if stays and nb0 == g:
                    o_v[l0] = np.inf  # standing still never helps
                    continue
                leaves += 1
                p = 0
                for i in range(n_low):
                    p += srt[U(n_slots + i)] < nb0
                o_v[l0] = value[U(base + low[p] + ncomb[U((nb0 + p) * cw + p + 1)] + high[p])]
            # phase 2: the step costs, guards included. The guard-product candidates of slots 1 … S−1 go
            # target-major into ct[j·N + c], with the single-target guards folded in; slot 1's own choices
            # (if it is contested) are expanded here rather than stored.
            n_src = ncand[src]
            if x1_r >= 2:
                n_cand = 0
                for ci in range(n_src):
                    row_c = (src * cap + ci) * m
                    for i in range(x1_r):
                        comp[i] = 0
                    comp[0] = x1_w
                    while True:
                        for j in range(m):
                            work[j] = fold[m + j] * cand[U(row_c + j)]
                        for i in range(x1_r):
                            if comp[i] > 0:
                                t = targ[U(x1_q), i]
                                work[t] *= tfac[U(x1_q), i] if comp[i] == 1 else _ipow(tfac[U(x1_q), i], comp[i])
                        for j in range(m):
                            ct[U(n_cand * m + j)] = work[j]
                        n_cand += 1
                        tail = comp[x1_r - 1]
                        comp[x1_r - 1] = 0
                        i = x1_r - 2
                        while i >= 0 and comp[i] == 0:
                            i -= 1
                        if i < 0:
                            break
                        comp[i] -= 1
                        comp[i + 1] = tail + 1
            else:
                n_cand = n_src
                for ci in range(n_src):
                    row_c = (src * cap + ci) * m
                    for j in range(m):
                        ct[U(ci * m + j)] = fold[m + j] * cand[U(row_c + j)]
            if n_cand == 1:
                s1 = 0.0
                for j in range(m):
                    s1 += acc[m + j] * ct[U(j)]
            for l0 in range(n_opt):
                r0 = o_r[l0]
                row = l0 * m
                if n_cand == 1 and r0 <= 1:
                    risk = s1
                    for j in range(m):
                        risk += o_raw[U(row + j)] * ct[U(j)]
                    t = o_t[l0]
                    o_c[l0] = risk - o_f[l0] * (acc[m + t] + o_raw[U(row + t)]) * ct[U(t)]
                    continue
                for j in range(m):
                    work[j] = acc[m + j] + o_raw[U(row + j)]
                work[o_t[l0]] *= 1.0 - o_f[l0]
                if r0 <= 1 or w0 == 1:
                    # one robot in slot 0 (or no contest there): it takes the target of largest gain g_j·c_j
                    for j in range(m):
                        tmp2[j] = 0.0
                    if r0 >= 2:
                        q0 = o_q[l0]
                        for i in range(r0):
                            t = targ[U(q0), i]
                            tmp2[t] = work[t] * (1.0 - tfac[U(q0), i])
                    risk = np.inf
                    if m == 2:  # the presets' sizes, written out
                        a0, a1, g0, g1 = work[0], work[1], tmp2[0], tmp2[1]
                        for ci in range(n_cand):
                            c0 = ct[U(2 * ci)]
                            c1 = ct[U(2 * ci + 1)]
                            x = g0 * c0
                            y = g1 * c1
                            total = a0 * c0 + a1 * c1 - (x if x > y else y)
                            risk = total if total < risk else risk
                    elif m == 3:
                        a0, a1, a2, g0, g1, g2 = work[0], work[1], work[2], tmp2[0], tmp2[1], tmp2[2]
                        for ci in range(n_cand):
                            c0 = ct[U(3 * ci)]
                            c1 = ct[U(3 * ci + 1)]
                            c2 = ct[U(3 * ci + 2)]
                            x = g0 * c0
                            y = g1 * c1
                            z = g2 * c2
                            x = x if x > y else y
                            total = a0 * c0 + a1 * c1 + a2 * c2 - (x if x > z else z)
                            risk = total if total < risk else risk
                    else:
                        for ci in range(n_cand):
                            row_c = ci * m
                            total = 0.0
                            gain = 0.0
                            for j in range(m):
                                c = ct[U(row_c + j)]
                                total += work[j] * c
                                v = tmp2[j] * c
                                gain = v if v > gain else gain
                            total -= gain
                            risk = total if total < risk else risk
                else:  # several interchangeable robots in slot 0: the greedy rule, per candidate
                    q0 = o_q[l0]
                    risk = np.inf
                    for ci in range(n_cand):
                        for j in range(m):
                            tmp2[j] = work[j] * ct[U(ci * m + j)]
                        for _ in range(w0):
                            pick = 0
                            gain = -1.0
                            for i in range(r0):
                                cut = tmp2[targ[U(q0), i]] * (1.0 - tfac[U(q0), i])
                                if cut > gain:
                                    gain = cut
                                    pick = i
                            tmp2[targ[U(q0), pick]] *= tfac[U(q0), pick]
                        total = 0.0
                        for j in range(m):
                            total += tmp2[j]
                        risk = total if total < risk else risk
                o_c[l0] = risk
            # phase 3: the best total (ties: the smaller joint index)
            for l0 in range(n_opt):
                later = o_v[l0]
                if later == np.inf:
                    continue
                total = dt * (o_c[l0] + penalty * (u1 + o_u[l0])) + later
                idx = j1 + l0 * rad0
                if total < below or (total <= above and idx < best_idx):
                    best = total
                    best_idx = idx
                    tol = tie * max(1.0, abs(best))
                    below = best - tol
                    above = best + tol
            if n_slots == 1:
                break
            k = 1
            continue
        lvl[k] += 1
        if lvl[k] > hi:
            if k == n_slots - 1:
                break
            k += 1
            continue
        # ---- slot k at level lvl[k]: extend the data of depth k+1 to depth k
        lk = lvl[k]
        nbk = next_idx[g, lk]
        q = nbk * width + lk
        w = weight[k]
        for j in range(m):
            acc[k * m + j] = acc[(k + 1) * m + j] + w * raw_t[j, U(nbk)]
            fold[k * m + j] = fold[(k + 1) * m + j]
        unf[k] = unf[k + 1] + (w if nbk < finish else 0.0)
        moved[k] = 1 if (moved[k + 1] == 1 or nbk != g) else 0
        jid[k] = jid[k + 1] + lk * radix[k]
        r = ntarg[U(q)]
        if k == 1:
            x1_r = r
            x1_q = q
            x1_w = w
        if r == 0:
            cref[k] = cref[k + 1]
        elif r >= 2 and k == 1:
            cref[k] = cref[k + 1]  # expanded by the innermost slot's setup
        elif r == 1:
            fold[k * m + targ[U(q), 0]] *= tfac[U(q), 0] if w == 1 else _ipow(tfac[U(q), 0], w)
            cref[k] = cref[k + 1]
        else:
            _expand(cand, ncand, cref[k + 1], k, q, w, r, targ, tfac, comp, m, cap, hstamp, hidx, stamp)
            cref[k] = k
        c = cls_of[k]
        size = cls_end[c] - k  # class-c slots placed so far, this one included
        here = k * n_slots
        if size == 1:
            srt[here] = nbk
        else:
            up = (k + 1) * n_slots
            p = 0
            while p < size - 1 and srt[up + p] < nbk:
                srt[here + p] = srt[up + p]
                p += 1
            srt[here + p] = nbk
            for i in range(p, size - 1):
                srt[here + i + 1] = srt[up + i]
        if k == cls_start[c]:  # the class is complete: add its colex rank
            r_c = 0
            for i in range(size):
                r_c += ncomb[(srt[here + i] + i) * cw + i + 1]
            rk[k] = rk[k + 1] + stride[c] * r_c
        else:
            rk[k] = rk[k + 1]
        k -= 1
        lvl[k] = -1
    return best, best_idx, leaves


@njit(cache=True)
def _hash_size(cap):
    size = 4
    while size < 2 * cap:
        size *= 2
    return size


@njit(cache=True, inline="always")
def _expand(cand, ncand, src, dst, q, w, r, targ, tfac, comp, m, cap, hstamp, hidx, stamp):
    """Depth ``dst``'s guard-product vectors: each of ``src``'s, times each way ``w`` robots of kind ``q`` can split
    over its ``r`` targets (a weak composition of ``w``); exact duplicates are dropped (a small hash table)."""
    stamp[0] += 1
    mark = stamp[0]
    mask = len(hstamp) - 1
    out = 0
    n_src = ncand[src]
    for ci in range(n_src):
        for i in range(r):
            comp[i] = 0
        comp[0] = w
        s0 = (src * cap + ci) * m
        while True:
            d = (dst * cap + out) * m
            key = 0.0
            for j in range(m):
                cand[U(d + j)] = cand[U(s0 + j)]
            for i in range(r):
                if comp[i] > 0:
                    t = targ[U(q), i]
                    cand[U(d + t)] *= tfac[U(q), i] if comp[i] == 1 else _ipow(tfac[U(q), i], comp[i])
            for j in range(m):
                key = key * 1.6180339887 + cand[U(d + j)]
            h = int(key * 1e6) & mask
            duplicate = False
            while hstamp[U(h)] == mark:
                e = (dst * cap + hidx[U(h)]) * m
                same = True
                for j in range(m):
                    if cand[U(e + j)] != cand[U(d + j)]:
                        same = False
                        break
                if same:
                    duplicate = True
                    break
                h = (h + 1) & mask
            if not duplicate:
                hstamp[U(h)] = mark
                hidx[U(h)] = out
                out += 1
            # next weak composition (reverse lexicographic): move one unit right of the last non-zero part
            tail = comp[r - 1]
            comp[r - 1] = 0
            i = r - 2
            while i >= 0 and comp[i] == 0:
                i -= 1
            if i < 0:
                break
            comp[i] -= 1
            comp[i + 1] = tail + 1
    ncand[dst] = out


@njit(cache=True)
def _scratch(tables, cap):
    """One thread's scratch: ints, floats and the guard-product vectors (see :func:`_evaluate`)."""
    n_slots, m, width = len(tables[_WEIGHT]), tables[_RAW_T].shape[0], tables[_NEXT_IDX].shape[1]
    ints = np.zeros(
        2 * n_slots + 7 * (n_slots + 1) + m + 1 + 4 * width + (n_slots + 1) * n_slots + 2 * _hash_size(cap) + 1,
        dtype=np.int64,
    )
    floats = np.zeros(2 * (n_slots + 1) * m + (n_slots + 1) + 4 * width + width * m + 3 * m + m * cap + 1)
    cand = np.zeros((n_slots + 1) * cap * max(m, 1))
    return ints, floats, cand


@njit(cache=True)
def _sweep_rows(order, lo, hi, source, target, best, goal, cap, tables):
    """Evaluate the states ``order[lo:hi]`` (one thread's share of a stage or a layer) from the values ``source``
    of their successors into ``target`` and ``best``; return the number of transitions evaluated. The backward
    sweep reads and writes one array (a stage's successors lie in later stages); a time layer reads the previous
    layer."""
    ints, floats, cand = _scratch(tables, cap)
    total = 0
    for i in range(lo, hi):
        r = order[i]
        if r == goal:
            continue
        v, b, t = _evaluate(r, source, ints, floats, cand, tables)
        target[r] = v
        best[r] = b
        total += t
    return total


@njit(cache=True, parallel=True)
def sweep(order, bounds, stage, lo, hi, value, best, goal, cap, serial_below, tables):
    """Fill ``value`` (optimal cost-to-go) and ``best`` (its joint index) for the states ``order[lo:hi]``, stage by
    stage from ``stage`` (the stage that holds position ``lo``); return the number of transitions evaluated.

    The states of a stage are independent and their successors lie in the stages before it, so the caller may cut
    the sweep into calls anywhere (:class:`covermove.solvers.lattice.SweepModel` does, so that Python can act on
    Ctrl-C between them). A stage's share of fewer than ``serial_below`` states runs on one thread.
    """
    total = 0
    st = stage
    while st < len(bounds) - 1 and bounds[st] < hi:
        a = max(lo, bounds[st])
        b = min(hi, bounds[st + 1])
        st += 1
        size = b - a
        if size <= 0:
            continue
        if size < serial_below:  # a parallel launch costs more than it saves here
            total += _sweep_rows(order, a, b, value, value, best, goal, cap, tables)
            continue
        n_chunks = min(size, 32)
        per = (size + n_chunks - 1) // n_chunks
        for ch in prange(n_chunks):
            total += _sweep_rows(order, a + ch * per, min(b, a + (ch + 1) * per), value, value, best, goal, cap, tables)
    return total


@njit(cache=True, parallel=True)
def sweep_layer(order, lo, hi, old, new, best, goal, cap, serial_below, tables):
    """One time layer over the states ``order[lo:hi]``: ``new[s]`` = least cost to finish from ``s`` within one
    step more than ``old`` allows; return the number of transitions evaluated (fewer than ``serial_below`` states
    run on one thread)."""
    size = hi - lo
    if size < serial_below:
        return _sweep_rows(order, lo, hi, old, new, best, goal, cap, tables)
    total = 0
    n_chunks = min(size, 64)
    per = (size + n_chunks - 1) // n_chunks
    for ch in prange(n_chunks):
        total += _sweep_rows(order, lo + ch * per, min(hi, lo + (ch + 1) * per), old, new, best, goal, cap, tables)
    return total
