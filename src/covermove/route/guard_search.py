"""Exact best-guard search for one step, batched over rows (docs/model.md §1.5).

Per row it solves ``min over g ∈ {0..m−1}^n of Σ_j total_j·Π_{k: g_k = j} factor_kj`` without enumerating the
``m^n`` assignments. A guard on ``j`` is *useful* for robot ``k`` where ``factor_kj < 1`` and ``total_j > 0``.
Robots with no useful target have no effect; a robot with one useful target always takes it (a useful guard only
lowers the risk), so it is folded into ``total`` first; only the *contested* robots, those with two or more useful
targets, are searched:

* rows with ``c`` contested robots and ``m^c ≤`` :data:`VECTOR_LIMIT` are enumerated together, vectorised over
  rows, with products over subsets of the contested robots built once per adversary;
* the other rows are solved one at a time: contested robots with the same useful factors are interchangeable, so
  only how many of each such group guard each adversary (a composition) is enumerated;
* a row that would still need more than ``max_assignments`` candidates raises :class:`ProblemTooLarge` before any
  search starts.

Ties go to the lexicographically smallest assignment over the robots in robot order (lowest adversary first).
"""

from __future__ import annotations

import math
from functools import lru_cache

import numpy as np

from covermove.errors import ProblemTooLarge

NO_GUARD = -1
MAX_ASSIGNMENTS = 2**22
"""Default limit on the candidates one row may need (after grouping identical robots)."""
VECTOR_LIMIT = 4096
"""Rows whose ``m^c`` assignments of their ``c`` contested robots fit this are enumerated vectorised."""
_CHUNK_FLOATS = 1 << 21
"""Floats per working array (16 MB); a few such arrays are alive at once."""


@lru_cache(maxsize=64)
def _table(c: int, m: int) -> tuple[np.ndarray, np.ndarray]:
    """All ``m^c`` assignments of ``c`` robots in lexicographic order ``(m^c, c)`` and each adversary's guard masks."""
    codes = np.arange(m**c, dtype=np.int64)
    table = np.empty((m**c, c), dtype=np.int64)
    for s in range(c):
        table[:, s] = (codes // m ** (c - 1 - s)) % m
    weights = np.int64(1) << np.arange(c, dtype=np.int64)
    masks = np.stack([((table == j) * weights).sum(axis=1) for j in range(m)])  # (m, m^c)
    return table, masks


def _largest_power(m: int, limit: int) -> int:
    """The largest ``c`` with ``m^c ≤ limit`` (0 if none)."""
    c = 0
    while m ** (c + 1) <= limit:
        c += 1
    return c


def best_guard_risk_rm(
    raw: np.ndarray, factor: np.ndarray, want_guards: bool = True, max_assignments: int = MAX_ASSIGNMENTS
) -> tuple[np.ndarray, np.ndarray | None]:
    """Least team risk ``Σ_i Σ_j G_j·η·f_j(s'_i)`` over guard assignments, ``(R,)``, and its guards ``(n, R)``.

    ``raw (n, m, R)`` is each robot's unguarded risk, ``factor (n, m, R)`` (each in ``(0, 1]``) the factor robot
    ``k`` applies to ``G_j`` if it guards ``j``. Robots with no useful target get ``-1``. Raises
    :class:`ProblemTooLarge` where a row needs more than ``max_assignments`` candidates.
    """
    raw = np.asarray(raw, dtype=np.float64)
    factor = np.ascontiguousarray(factor, dtype=np.float64)
    n, m = raw.shape[:2]
    batch = raw.shape[2:]
    raw = raw.reshape(n, m, -1)
    factor = factor.reshape(n, m, -1)
    rows_total = raw.shape[2]
    large = n == 0 or n > 8  # large teams: reductions over the robot axis instead of Python loops
    total = raw.sum(axis=0) if large else raw[0].copy()  # (m, R): unguarded risk of each adversary over the team
    for i in range(1, 0 if large else n):
        total += raw[i]
    useful = (factor < 1.0) & (total > 0)  # (n, m, R)
    risk = np.zeros(rows_total)
    products = factor.prod(axis=0) if large else None
    for j in range(m):  # every robot guards its (at most one) useful target: G_j = Π_k factor_kj
        if products is not None:
            product = products[j]
        else:
            product = factor[0, j].copy()
            for k in range(1, n):
                product *= factor[k, j]
        risk += total[j] * product
    guards = None
    if want_guards:
        guards = np.full((n, rows_total), NO_GUARD, dtype=np.int64)
        for j in reversed(range(m)):
            guards[useful[:, j]] = j
    if m > 1 and n:
        _search_contested(risk, guards, total, factor, useful, max_assignments)
    return risk.reshape(batch), None if guards is None else guards.reshape((n, *batch))


_MAX_MASK_GROUPS = 64
"""Rows are grouped by their set of contested robots while there are at most this many sets, else by their count."""


def _search_contested(
    risk: np.ndarray,
    guards: np.ndarray | None,
    total: np.ndarray,
    factor: np.ndarray,
    useful: np.ndarray,
    max_assignments: int,
) -> None:
    """Overwrite ``risk`` and ``guards`` on the rows where some robot has two or more useful targets."""
    n, m, rows_total = factor.shape
    count_type = np.int8 if max(n, m) < 127 else np.int32
    contested = np.empty((n, rows_total), dtype=bool)
    for k in range(n):
        options = useful[k, 0].astype(count_type)
        for j in range(1, m):
            options += useful[k, j]
        np.greater_equal(options, 2, out=contested[k])
    n_contested = contested[0].astype(count_type)
    for k in range(1, n):
        n_contested += contested[k]
    rows = np.flatnonzero(n_contested)
    if not rows.size:
        return
    counts = n_contested[rows]
    vector_max = _largest_power(m, min(VECTOR_LIMIT, max_assignments))
    slow = counts > vector_max
    # Refuse before searching: every slow row is checked (and grouped) first.
    prepared = [_prepare_row(int(row), total, factor, useful, contested, max_assignments) for row in rows[slow]]
    if slow.any():
        rows, counts = rows[~slow], counts[~slow]
    for group, robots in _groups(rows, counts, contested):
        value, slots, chosen = _search_vectorised(group, robots, total, factor, contested, guards is not None)
        risk[group] = value
        if guards is not None:
            for s in range(len(slots)):
                guards[slots[s], group] = chosen[s]
    for row, task in prepared:
        value, robots, chosen = _search_row(*task, guards is not None)
        risk[row] = value
        if guards is not None:
            guards[robots, row] = chosen


def _groups(rows: np.ndarray, counts: np.ndarray, contested: np.ndarray):
    """Yield ``(rows, robots)``: rows sharing one set of contested robots ``robots (c,)``, or (with many distinct
    sets) sharing their number ``c`` of contested robots, with ``robots`` an int ``c`` then."""
    n = contested.shape[0]
    if not rows.size:
        return
    if n <= 31:
        key_type = np.int16 if n <= 15 else np.int32
        keys = np.zeros(rows.size, dtype=key_type)
        for k in range(n):
            keys |= contested[k, rows].astype(key_type) << k
        if keys.min() == keys.max():
            yield rows, np.flatnonzero(contested[:, rows[0]])
            return
        order = np.argsort(keys, kind="stable")
        keys = keys[order]
        cuts = np.flatnonzero(keys[1:] != keys[:-1]) + 1
        if len(cuts) < _MAX_MASK_GROUPS:
            rows = rows[order]
            for lo, hi in zip(np.concatenate([[0], cuts]), np.concatenate([cuts, [rows.size]]), strict=True):
                yield rows[lo:hi], np.flatnonzero(contested[:, rows[lo]])
            return
    for c in np.unique(counts):
        yield rows[counts == c], int(c)


def _search_vectorised(
    rows: np.ndarray,
    robots: np.ndarray | int,
    total: np.ndarray,
    factor: np.ndarray,
    contested: np.ndarray,
    want_guards: bool,
) -> tuple[np.ndarray, np.ndarray, np.ndarray | None]:
    """Exact minimum over the ``m^c`` assignments of the ``c`` contested robots of each row in ``rows``.

    ``robots`` is the rows' common set of contested robots, or their number ``c`` where the set varies. Returns
    the minimum ``(W,)``, the contested robots ``(c, W)`` in robot order and, if asked, their guards ``(c, W)``.
    A guard that is not useful gets the factor ``inf``, which rules out every assignment that uses it.
    """
    n, m, rows_total = factor.shape
    width = rows.size
    terms = np.empty((m, width))  # total_j·Π of the other robots' factors (each guards its one useful target)
    positive = np.empty((m, width), dtype=bool)
    if isinstance(robots, int):
        c = robots
        chosen = contested[:, rows]
        slots = np.nonzero(chosen.T)[1].reshape(width, c).T  # (c, W), ascending robot index
        factors = np.empty((c, m, width))
        flat = factor.reshape(-1)
        for s in range(c):
            base = slots[s] * (m * rows_total) + rows
            for j in range(m):
                np.take(flat[j * rows_total :], base, out=factors[s, j])
        for j in range(m):
            np.take(total[j], rows, out=terms[j])
            np.greater(terms[j], 0.0, out=positive[j])
            for k in range(n):
                terms[j] *= np.where(chosen[k], 1.0, np.take(factor[k, j], rows))
    else:
        c = len(robots)
        slots = np.broadcast_to(robots[:, None], (c, width))
        factors = np.empty((c, m, width))
        for s, k in enumerate(robots):
            for j in range(m):
                np.take(factor[k, j], rows, out=factors[s, j])
        others = [k for k in range(n) if k not in set(robots.tolist())]
        for j in range(m):
            np.take(total[j], rows, out=terms[j])
            np.greater(terms[j], 0.0, out=positive[j])
            for k in others:
                terms[j] *= np.take(factor[k, j], rows)
    np.copyto(factors, np.inf, where=(factors >= 1.0) | ~positive[None])
    table, masks = _table(c, m)
    n_assign, n_subsets = len(table), 1 << c
    best_value = np.empty(width)
    best = np.empty((c, width), dtype=np.int64) if want_guards else None
    chunk = max(1, _CHUNK_FLOATS // (n_assign + m * n_subsets))
    subset = np.empty((m, n_subsets, min(chunk, width)))
    value = np.empty((n_assign, min(chunk, width)))
    scratch = np.empty_like(value)
    for lo in range(0, width, chunk):
        hi = min(width, lo + chunk)
        w = hi - lo
        sub, val, tmp = subset[:, :, :w], value[:, :w], scratch[:, :w]
        for j in range(m):
            term = terms[j, lo:hi]
            zero = term == 0.0
            any_zero = bool(zero.any())
            sub[j, 0] = np.where(zero, 1.0, term) if any_zero else term  # base 1 where 0, so that 0·inf is not NaN
            for mask in range(1, n_subsets):
                low = (mask & -mask).bit_length() - 1
                np.multiply(sub[j, mask & (mask - 1)], factors[low, j, lo:hi], out=sub[j, mask])
            if any_zero:
                sub[j, 0] = term
                lost = zero & positive[j, lo:hi]  # useful, but the folded term underflowed to 0
                if lost.any():
                    sub[j, 1:, lost] = np.where(np.isinf(sub[j, 1:, lost]), np.inf, 0.0)
        np.take(sub[0], masks[0], axis=0, out=val)
        for j in range(1, m):
            np.take(sub[j], masks[j], axis=0, out=tmp)
            val += tmp
        if want_guards:
            choice = val.argmin(axis=0)
            best_value[lo:hi] = val[choice, np.arange(w)]
            best[:, lo:hi] = table[choice].T
        else:
            val.min(axis=0, out=best_value[lo:hi])
    return best_value, slots, best


# --------------------------------------------------------------------------- rows solved one at a time


@lru_cache(maxsize=256)
def _compositions(total: int, parts: int) -> np.ndarray:
    """All ways to write ``total`` as an ordered sum of ``parts`` non-negative integers, ``(K, parts)``."""
    if parts == 1:
        return np.array([[total]], dtype=np.int64)
    pieces = []
    for first in range(total + 1):
        rest = _compositions(total - first, parts - 1)
        pieces.append(np.column_stack([np.full(len(rest), first, dtype=np.int64), rest]))
    return np.concatenate(pieces)


def _count(number: int) -> str:
    """An integer for a message, in scientific notation once it is long."""
    digits = str(number)
    return digits if len(digits) <= 12 else f"{digits[0]}.{digits[1:3]}e{len(digits) - 1}"


def _prepare_row(
    row: int, total: np.ndarray, factor: np.ndarray, useful: np.ndarray, contested: np.ndarray, max_assignments: int
) -> tuple[int, tuple]:
    """Group one row's contested robots by their useful factors; refuse the row if it needs too many candidates."""
    robots = np.flatnonzero(contested[:, row])
    terms = total[:, row].copy()
    for k in np.flatnonzero(~contested[:, row]):
        terms *= factor[k, :, row]
    use = useful[robots, :, row]
    values = np.where(use, factor[robots, :, row], 1.0)
    groups: dict[bytes, list[int]] = {}
    for slot in range(len(robots)):
        groups.setdefault(values[slot].tobytes(), []).append(slot)
    members, targets, powers, comps = [], [], [], []
    candidates = 1
    for slots in groups.values():
        size = len(slots)
        adversaries = np.flatnonzero(use[slots[0]])
        candidates *= math.comb(size + len(adversaries) - 1, len(adversaries) - 1)
        members.append(np.array(slots))
        targets.append(adversaries)
        powers.append(values[slots[0], adversaries])
    if candidates > max_assignments:
        adversaries = int(use.any(axis=0).sum())
        raise ProblemTooLarge(
            f"exact guard search: {len(robots)} robots ({len(groups)} kinds) compete for the guards of {adversaries} "
            f"adversaries in batch row {row}, which needs {_count(candidates)} candidate assignments; "
            f"the limit is max_assignments = {max_assignments}"
        )
    for slots, adversaries in zip(members, targets, strict=True):
        comps.append(_compositions(len(slots), len(adversaries)))
    return row, (terms, robots, members, targets, powers, comps)


def _search_row(
    terms: np.ndarray,
    robots: np.ndarray,
    members: list[np.ndarray],
    targets: list[np.ndarray],
    powers: list[np.ndarray],
    comps: list[np.ndarray],
    want_guards: bool,
) -> tuple[float, np.ndarray, np.ndarray | None]:
    """Exact minimum of one row over the compositions of its groups of interchangeable contested robots.

    Returns the minimum, the contested robots and, if asked, their guards (the lexicographically smallest optimum).
    """
    m = len(terms)
    sizes = [len(comp) for comp in comps]
    n_candidates = math.prod(sizes)
    # tables[g][j]: factor of group g on adversary j for each of its compositions (repeated products, no pow).
    tables: list[dict[int, np.ndarray]] = []
    for slots, adversaries, values, comp in zip(members, targets, powers, comps, strict=True):
        per_adversary = {}
        for col, (j, f) in enumerate(zip(adversaries, values, strict=True)):
            ladder = np.cumprod(np.concatenate([[1.0], np.full(len(slots), f)]))
            per_adversary[int(j)] = ladder[comp[:, col]]
        tables.append(per_adversary)
    live = sorted({j for table in tables for j in table})
    chunk = max(1, _CHUNK_FLOATS // (2 * len(live) + len(tables)))
    best_value, best = np.inf, None
    for lo in range(0, n_candidates, chunk):
        index = np.arange(lo, min(n_candidates, lo + chunk), dtype=np.int64)
        picks = []
        for size in reversed(sizes):  # mixed radix, group 0 most significant
            picks.append(index % size)
            index = index // size
        picks.reverse()
        value = np.zeros(len(picks[0]))
        for j in range(m):
            if j not in live:
                value += terms[j]
                continue
            product = np.full(len(value), terms[j])
            for table, pick in zip(tables, picks, strict=True):
                if j in table:
                    product *= table[j][pick]
            value += product
        low = value.min()
        if low > best_value:
            continue
        if want_guards:
            tied = np.flatnonzero(value == low)
            incumbent = best if low == best_value else None
            best = _lexicographic_min([pick[tied] for pick in picks], members, targets, comps, len(robots), incumbent)
        best_value = min(best_value, low)
    return best_value, robots, best


def _lexicographic_min(
    picks: list[np.ndarray],
    members: list[np.ndarray],
    targets: list[np.ndarray],
    comps: list[np.ndarray],
    c: int,
    incumbent: np.ndarray | None,
) -> np.ndarray:
    """The lexicographically smallest guard vector ``(c,)`` among the chosen compositions (and ``incumbent``).

    Within a composition the smallest vector gives each group's robots, in robot order, non-decreasing targets.
    """
    vectors = np.empty((len(picks[0]), c), dtype=np.int64)
    for pick, slots, adversaries, comp in zip(picks, members, targets, comps, strict=True):
        ends = np.cumsum(comp[pick], axis=1)  # (T, p)
        order = np.arange(len(slots))
        which = (ends[:, None, :] <= order[None, :, None]).sum(axis=2)  # (T, size): the part each robot falls in
        vectors[:, slots] = adversaries[which]
    if incumbent is not None:
        vectors = np.vstack([incumbent[None], vectors])
    keep = np.arange(len(vectors))
    for col in range(c):
        column = vectors[keep, col]
        keep = keep[column == column.min()]
        if len(keep) == 1:
            break
    return vectors[keep[0]]
