"""The exact best-guard search against brute force over all m^n assignments and over compositions."""

from __future__ import annotations

import itertools
import math
import time

import numpy as np
import pytest

from covermove.errors import ProblemTooLarge
from covermove.route import guard_search

DYADIC_FACTORS = np.array([0.25, 0.5, 0.75, 1.0])  # products and sums of these stay exact in floating point


def brute_force(raw: np.ndarray, factor: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """All m^n assignments in lexicographic order ``(A, n)`` and the team risk of each, ``(A, R)``."""
    n, m, rows = factor.shape
    total = raw.sum(axis=0)
    table = np.array(list(itertools.product(range(m), repeat=n)), dtype=np.int64).reshape(-1, n)
    values = np.zeros((len(table), rows))
    for j in range(m):
        product = np.broadcast_to(total[j], (len(table), rows)).copy()
        for k in range(n):
            product *= np.where((table[:, k] == j)[:, None], factor[k, j][None, :], 1.0)
        values += product
    return table, values


def team_risk(raw: np.ndarray, factor: np.ndarray, guards: np.ndarray) -> np.ndarray:
    """The team risk of given guards ``(n, R)`` (``-1``: no guard)."""
    total = raw.sum(axis=0)
    risk = np.zeros(raw.shape[2])
    for j in range(raw.shape[1]):
        risk += total[j] * np.prod(np.where(guards == j, factor[:, j], 1.0), axis=0)
    return risk


def useful_mask(raw: np.ndarray, factor: np.ndarray) -> np.ndarray:
    return (factor < 1.0) & (raw.sum(axis=0) > 0)


def random_instance(rng: np.random.Generator, n: int, m: int, rows: int, dyadic: bool) -> tuple[np.ndarray, ...]:
    """Random ``raw, factor (n, m, R)`` with zeros in total, factors equal to 1 and some identical robots."""
    if dyadic:
        raw = rng.integers(0, 4, size=(n, m, rows)).astype(np.float64)
        factor = rng.choice(DYADIC_FACTORS, size=(n, m, rows))
    else:
        raw = rng.random((n, m, rows)) * (rng.random((n, m, rows)) < 0.6)
        factor = np.where(rng.random((n, m, rows)) < 0.35, 1.0, 0.3 + 0.7 * rng.random((n, m, rows)))
    raw[:, rng.integers(0, m), rng.random(rows) < 0.2] = 0.0  # an adversary with no risk on the team
    if n >= 2:
        twins = rng.random(rows) < 0.4  # robot 1 (and maybe 2) identical to robot 0: same position and speed
        factor[1][:, twins] = factor[0][:, twins]
        if n >= 3:
            triplets = twins & (rng.random(rows) < 0.5)
            factor[2][:, triplets] = factor[0][:, triplets]
    return raw, factor


def expected_guards(raw: np.ndarray, factor: np.ndarray, table: np.ndarray, values: np.ndarray) -> np.ndarray:
    """Lexicographically smallest optimum (exact arithmetic), ``-1`` for robots without a useful target."""
    has_target = useful_mask(raw, factor).any(axis=1)  # (n, R)
    out = np.empty((factor.shape[0], factor.shape[2]), dtype=np.int64)
    for r in range(factor.shape[2]):
        optimal = table[values[:, r] == values[:, r].min()]
        labelled = np.where(has_target[:, r], optimal, -1)
        out[:, r] = min(map(tuple, labelled))
    return out


def check_against_brute_force(raw: np.ndarray, factor: np.ndarray, exact: bool) -> np.ndarray:
    table, values = brute_force(raw, factor)
    minimum = values.min(axis=0)
    risk, guards = guard_search.best_guard_risk_rm(raw, factor)
    only_risk, none = guard_search.best_guard_risk_rm(raw, factor, want_guards=False)
    assert none is None and guards.dtype == np.int64 and guards.shape == factor.shape[::2]
    np.testing.assert_allclose(risk, minimum, rtol=1e-12, atol=0)
    np.testing.assert_allclose(only_risk, minimum, rtol=1e-12, atol=0)
    np.testing.assert_allclose(team_risk(raw, factor, guards), minimum, rtol=1e-12, atol=0)
    useful = useful_mask(raw, factor)
    has_target = useful.any(axis=1)
    assert np.array_equal(guards >= 0, has_target)  # -1 exactly where a robot has no useful target
    picked = np.take_along_axis(useful, np.maximum(guards, 0)[:, None, :], axis=1)[:, 0]
    assert np.all(picked | ~has_target)  # every guard is a useful one
    if exact:
        assert np.array_equal(risk, minimum)
        assert np.array_equal(guards, expected_guards(raw, factor, table, values))
    return guards


SHAPES = [(n, m) for n in range(1, 6) for m in range(1, 5)]


@pytest.mark.parametrize("dyadic", [True, False], ids=["dyadic", "random"])
@pytest.mark.parametrize(("n", "m"), SHAPES, ids=[f"n{n}m{m}" for n, m in SHAPES])
def test_matches_brute_force(n: int, m: int, dyadic: bool) -> None:
    rng = np.random.default_rng(1000 * n + 10 * m + dyadic)
    check_against_brute_force(*random_instance(rng, n, m, 150, dyadic), exact=dyadic)


@pytest.mark.parametrize(("n", "m"), [(3, 3), (4, 2), (5, 3), (4, 4)])
def test_per_row_search_matches_brute_force(monkeypatch: pytest.MonkeyPatch, n: int, m: int) -> None:
    """The composition search that large rows use, forced onto small rows, agrees with brute force too."""
    rng = np.random.default_rng(7 * n + m)
    raw, factor = random_instance(rng, n, m, 60, dyadic=True)
    vectorised = guard_search.best_guard_risk_rm(raw, factor)
    monkeypatch.setattr(guard_search, "VECTOR_LIMIT", 1)
    guards = check_against_brute_force(raw, factor, exact=True)
    assert np.array_equal(guards, vectorised[1])


def test_many_robots_few_contested() -> None:
    """Ten robots, most with one useful target: rows with many distinct sets of contested robots."""
    rng = np.random.default_rng(3)
    n, m, rows = 10, 3, 40
    raw = rng.integers(0, 4, size=(n, m, rows)).astype(np.float64)
    factor = np.ones((n, m, rows))
    for r in range(rows):
        for k in range(n):
            targets = rng.choice(m, size=rng.choice([0, 1, 1, 1, 2, 3]), replace=False)
            factor[k, targets, r] = rng.choice(DYADIC_FACTORS[:3], size=len(targets))
    check_against_brute_force(raw, factor, exact=True)


def test_grouping_by_count(monkeypatch: pytest.MonkeyPatch) -> None:
    """With more distinct sets of contested robots than the mask grouping takes, rows are grouped by count."""
    monkeypatch.setattr(guard_search, "_MAX_MASK_GROUPS", 2)
    rng = np.random.default_rng(4)
    check_against_brute_force(*random_instance(rng, 5, 3, 200, dyadic=True), exact=True)


# --------------------------------------------------------------------------- interchangeable robots


def composition_oracle(total: np.ndarray, kinds: list[tuple[int, np.ndarray]]) -> tuple[float, tuple]:
    """Least risk over how many robots of each kind ``(size, factor (m,))`` guard each adversary, and its counts."""
    m = len(total)
    per_kind = [[c for c in itertools.product(range(size + 1), repeat=m) if sum(c) == size] for size, _ in kinds]
    best, best_counts = math.inf, None
    for counts in itertools.product(*per_kind):
        value = sum(
            float(total[j]) * math.prod(float(f[j]) ** c[j] for (_, f), c in zip(kinds, counts, strict=True))
            for j in range(m)
        )
        if value < best:
            best, best_counts = value, counts
    return best, best_counts


@pytest.mark.parametrize("n_robots", [18, 40])
def test_identical_robots_in_three_overlapping_zones(n_robots: int) -> None:
    """All robots at one point of a 3-way overlap: exact, fast, and lexicographically smallest guards."""
    rng = np.random.default_rng(n_robots)
    rows, m = 6, 3
    raw = np.broadcast_to(rng.uniform(1.0, 10.0, size=(1, m, rows)) / n_robots, (n_robots, m, rows)).copy()
    alpha = np.array([0.4, 0.55, 0.7, 0.85, 0.4, 0.9])  # one speed per row, the same for every robot
    factor = np.broadcast_to(alpha, (n_robots, m, rows)).copy()
    start = time.perf_counter()
    risk, guards = guard_search.best_guard_risk_rm(raw, factor)
    assert time.perf_counter() - start < 5.0
    total = raw.sum(axis=0)
    for r in range(rows):
        best, (counts,) = composition_oracle(total[:, r], [(n_robots, factor[0, :, r])])
        assert risk[r] == pytest.approx(best, rel=1e-12)
        assert team_risk(raw[:, :, r : r + 1], factor[:, :, r : r + 1], guards[:, r : r + 1])[0] == pytest.approx(
            best, rel=1e-12
        )
        assert np.all(np.diff(guards[:, r]) >= 0)  # interchangeable robots: the smallest vector is sorted
        assert tuple(np.bincount(guards[:, r], minlength=m)) == counts


def test_two_kinds_of_robots_and_bystanders() -> None:
    """Two speeds among 18 robots in a 3-way overlap, plus robots with one or no useful target."""
    rng = np.random.default_rng(5)
    m, rows = 3, 4
    kind_of = np.array([0, 1, 2, 0, 1, 3, 0, 1] + [0, 1] * 5)  # 0, 1: contested kinds; 2: one target; 3: none
    n = len(kind_of)
    raw = rng.uniform(0.0, 1.0, size=(n, m, rows))
    factor = np.ones((n, m, rows))
    for r in range(rows):
        a, b = rng.uniform(0.3, 0.95, size=2)
        factor[kind_of == 0, :, r] = a
        factor[kind_of == 1, :, r] = b
        factor[kind_of == 2, 1, r] = 0.5
    risk, guards = guard_search.best_guard_risk_rm(raw, factor)
    total = raw.sum(axis=0)
    for r in range(rows):
        folded = total[:, r] * np.array([1.0, 0.5, 1.0])  # the one-target robot always guards adversary 1
        kinds = [(int(np.sum(kind_of == q)), factor[kind_of == q, :, r][0]) for q in (0, 1)]
        best, counts = composition_oracle(folded, kinds)
        assert risk[r] == pytest.approx(best, rel=1e-12)
        for q, want in zip((0, 1), counts, strict=True):
            mine = guards[kind_of == q, r]
            assert np.all(np.diff(mine) >= 0)
            assert tuple(np.bincount(mine, minlength=m)) == want
        assert np.all(guards[kind_of == 2, r] == 1) and np.all(guards[kind_of == 3, r] == -1)
        assert team_risk(raw[:, :, r : r + 1], factor[:, :, r : r + 1], guards[:, r : r + 1])[0] == pytest.approx(
            best, rel=1e-12
        )


# --------------------------------------------------------------------------- refusals and limits


def test_refuses_forty_different_robots_quickly() -> None:
    n, m, rows = 40, 3, 1000
    raw = np.ones((n, m, rows))
    factor = np.broadcast_to(np.linspace(0.3, 0.9, n)[:, None, None], (n, m, rows)).copy()
    factor[:, :, :-1] = 1.0  # only the last row is contested: the refusal comes before any search
    factor[: n // 2, 0, :-1] = 0.5
    start = time.perf_counter()
    with pytest.raises(ProblemTooLarge) as info:
        guard_search.best_guard_risk_rm(raw, factor)
    assert time.perf_counter() - start < 5.0
    message = str(info.value)
    assert "\n" not in message and "40 robots" in message and "3 adversaries" in message
    assert isinstance(info.value, ValueError)


@pytest.mark.parametrize(("limit", "refused"), [(26, True), (27, False)])
def test_max_assignments(limit: int, refused: bool) -> None:
    """Three different robots with three useful targets each need 27 candidates."""
    raw = np.ones((3, 3, 1))
    factor = np.broadcast_to(np.array([0.4, 0.5, 0.6])[:, None, None], (3, 3, 1)).copy()
    if refused:
        with pytest.raises(ProblemTooLarge, match="27"):
            guard_search.best_guard_risk_rm(raw, factor, max_assignments=limit)
    else:
        risk, _ = guard_search.best_guard_risk_rm(raw, factor, max_assignments=limit)
        assert risk[0] == pytest.approx(brute_force(raw, factor)[1].min(), rel=1e-12)


def test_identical_robots_under_a_small_limit() -> None:
    """Twelve identical robots on three targets: 91 compositions, fine under a limit far below 3^12."""
    raw = np.ones((12, 3, 1)) * np.array([1.0, 2.0, 3.0])[None, :, None]
    factor = np.full((12, 3, 1), 0.6)
    risk, guards = guard_search.best_guard_risk_rm(raw, factor, max_assignments=100)
    best, (counts,) = composition_oracle(raw.sum(axis=0)[:, 0], [(12, factor[0, :, 0])])
    assert risk[0] == pytest.approx(best, rel=1e-12)
    assert tuple(np.bincount(guards[:, 0], minlength=3)) == counts


def test_edge_shapes() -> None:
    risk, guards = guard_search.best_guard_risk_rm(np.zeros((3, 2, 0)), np.ones((3, 2, 0)))
    assert risk.shape == (0,) and guards.shape == (3, 0)
    risk, guards = guard_search.best_guard_risk_rm(np.full((2, 1, 1), 2.0), np.full((2, 1, 1), 0.5))
    assert risk[0] == 1.0 and guards[:, 0].tolist() == [0, 0]
    risk, guards = guard_search.best_guard_risk_rm(np.zeros((2, 2, 1)), np.full((2, 2, 1), 0.5))
    assert risk[0] == 0.0 and guards[:, 0].tolist() == [-1, -1]
