"""The compiled exact solver on graphs with risky edges (covermove.graph.exact) and the published baselines
(covermove.graph.baselines): the optimum against a brute-force search over every joint step, the kernel's step cost
against the cost model, the refusal, and the baselines against the optimum and hand-computed costs."""

from __future__ import annotations

import dataclasses
import itertools
import math
import tomllib

import numpy as np
import pytest
from conftest import CORRIDOR

from covermove.errors import CovermoveError, ProblemTooLarge
from covermove.graph import baselines, cost, exact
from covermove.graph.generate import generate_graph
from covermove.graph.problem import Edge, GraphProblem, from_dict, loads


def rule(data: dict, here: tuple[int, ...], there: tuple[int, ...]) -> float:
    """docs/model.md §11.1 in plain loops, read from the file's dictionary (``there`` one joint step away)."""
    edges = {}
    for raw in data["edges"]:
        u, v = raw["between"]
        risky = bool(raw.get("support"))
        supported = raw.get("supported_cost", raw["cost"] * data.get("support_factor", 0.5)) if risky else raw["cost"]
        edges[(u, v)] = edges[(v, u)] = (raw["cost"], supported, set(raw.get("support", [])))
    total, supporters = 0.0, set()
    for i, (a, b) in enumerate(zip(here, there, strict=True)):
        if a == b:
            continue
        full, supported, nodes = edges[(a, b)]
        helpers = [j for j in range(len(here)) if j != i and here[j] == there[j] and here[j] in nodes]
        if helpers and supported < full:
            total += supported
            supporters.update(helpers)
        else:
            total += full
    return total + data.get("supporter_cost", 0.0) * len(supporters)


def brute_force(data: dict) -> float:
    """The optimum by relaxing every joint step of every joint state until nothing changes (Bellman-Ford)."""
    V, n = data["nodes"], len(data["starts"])
    near = {u: [u] for u in range(V)}
    for raw in data["edges"]:
        u, v = raw["between"]
        near[u].append(v)
        near[v].append(u)
    steps = [(s, t, rule(data, s, t)) for s in itertools.product(range(V), repeat=n)
             for t in itertools.product(*(near[u] for u in s)) if t != s]  # fmt: skip
    best = dict.fromkeys(itertools.product(range(V), repeat=n), np.inf)
    best[tuple(data["starts"])] = 0.0
    changed = True
    while changed:
        changed = False
        for s, t, c in steps:
            if best[s] + c < best[t] - 1e-12:
                best[t], changed = best[s] + c, True
    return best[tuple(data["goals"])]


def random_graph(seed: int) -> dict:
    """A small random graph: 3–5 nodes on a path plus random chords, half its edges risky (a supported cost of 0
    now and then), 2–4 robots whose goals repeat or not, a supporter's cost of 0, 0.5 or 3."""
    rng = np.random.default_rng([31, seed])
    n = (2, 2, 3, 3, 4)[seed % 5]
    V = int(rng.integers(3, 6 if n < 4 else 5))
    pairs = [(u, u + 1) for u in range(V - 1)]
    pairs += [p for p in itertools.combinations(range(V), 2) if p not in pairs and rng.random() < 0.4]
    edges = []
    for u, v in pairs:
        raw = {"between": [u, v], "cost": int(rng.integers(1, 11))}
        if rng.random() < 0.5:
            raw["support"] = sorted({int(x) for x in rng.choice(V, size=int(rng.integers(1, 3)))})
            if rng.random() < 0.2:
                raw["supported_cost"] = 0.0
        edges.append(raw)
    goals = [int(x) for x in rng.integers(0, V, n)] if seed % 2 else [V - 1] * n
    return {"nodes": V, "starts": [int(x) for x in rng.integers(0, V, n)], "goals": goals,
            "supporter_cost": (0.0, 0.5, 3.0)[seed % 3], "edges": edges}  # fmt: skip


@pytest.mark.parametrize("seed", range(24))
def test_the_compiled_optimum_equals_a_brute_force_search_and_its_plan_replays(seed):
    data = random_graph(seed)
    problem = from_dict(data)
    plan = exact.solve(problem)
    assert plan.cost == pytest.approx(brute_force(data))
    assert tuple(plan.path[0]) == problem.starts and tuple(plan.path[-1]) == problem.goals
    assert plan.cost == cost.replay(problem, plan.path)


def test_the_cases_cover_three_and_four_robots_distinct_goals_and_a_supporters_cost():
    cases = [random_graph(seed) for seed in range(24)]
    assert {len(d["starts"]) for d in cases} == {2, 3, 4}
    assert any(d["supporter_cost"] > 0 and len(d["starts"]) >= 3 for d in cases)
    assert any(len(set(d["goals"])) > 1 for d in cases) and any(len(set(d["goals"])) == 1 for d in cases)


@pytest.mark.parametrize("seed", range(6))
def test_the_kernels_step_cost_is_the_cost_models(seed):
    data = random_graph(seed)
    data["starts"] = data["goals"] = [0] * (2 + seed)  # 2 … 7 robots, crowding the few nodes
    data["supporter_cost"] = (0.0, 0.5, 3.0)[seed % 3]
    problem = from_dict(data)
    tables = problem.tables()
    rng = np.random.default_rng(seed)
    here = rng.integers(0, problem.n_nodes, (400, problem.n_robots))
    there = np.array([[rng.choice(np.concatenate([[u], tables.neighbours[u]])) for u in row] for row in here])
    want = cost.step(problem, tables, here, there).cost
    np.testing.assert_allclose(exact.step_costs(problem, here, there), want, rtol=1e-12, atol=1e-12)
    assert np.isnan(exact.step_costs(problem, np.array([[0] * problem.n_robots]), np.array([[9] * problem.n_robots])))


def test_the_corridor_and_its_baselines_cost_what_is_worked_out_by_hand():
    """The optimum 30 (docs/model.md §11.2); no coordination moves both robots together, 10 + 10 twice: 40; the
    critical joint state graph finds the optimum: one crosses supported from node 0 (5), goes on (10), the other
    crosses supported from node 2 (5), goes on (10)."""
    problem = loads(CORRIDOR)
    assert exact.solve(problem).cost == 30.0
    alone = baselines.independent(problem)
    assert alone.cost == 40.0 and alone.path.tolist() == [[0, 0], [1, 1], [2, 2]]
    assert baselines.critical(problem).cost == 30.0
    assert set(baselines.METHODS) == {"independent", "critical"}


def test_an_uncoordinated_plan_pays_for_the_support_it_gets_by_chance():
    """Robot 1 starts on its goal, node 2, a support node of the risky edge 0 – 1: robot 0 crosses it supported (5)
    while robot 1 waits there and pays c′ = 0.5, then crosses 1 – 2 (10): 15.5."""
    data = {"nodes": 3, "starts": [0, 2], "goals": [2, 2], "supporter_cost": 0.5,
            "edges": [{"between": [0, 1], "cost": 10, "support": [0, 2]}, {"between": [1, 2], "cost": 10}]}  # fmt: skip
    problem = from_dict(data)
    plan = baselines.independent(problem)
    assert plan.path.tolist() == [[0, 2], [1, 2], [2, 2]] and plan.cost == 15.5
    assert exact.solve(problem).cost == 15.5


@pytest.mark.parametrize("seed", range(12))
def test_the_baselines_cost_at_least_the_optimum_and_replay_to_what_they_report(seed):
    problem = from_dict(random_graph(seed))
    optimum = exact.solve(problem).cost
    methods = baselines.METHODS if problem.n_robots == 2 else {"independent": baselines.independent}
    for name, method in methods.items():
        plan = method(problem)
        assert plan.cost >= optimum - 1e-9, name
        assert plan.cost == cost.replay(problem, plan.path), name
        assert tuple(plan.path[0]) == problem.starts and tuple(plan.path[-1]) == problem.goals, name


def test_the_critical_joint_state_graph_is_for_two_robots():
    problem = from_dict({**random_graph(2), "starts": [0, 0, 0], "goals": [1, 1, 1]})
    with pytest.raises(CovermoveError, match="built for two robots"):
        baselines.critical(problem)


def test_a_joint_state_graph_beyond_the_memory_budget_is_refused_in_one_line_before_any_search():
    edges = loads(CORRIDOR).edges
    ok = GraphProblem("ok", 50, edges, (0,) * 4, (2, 2, 1, 1))
    assert exact.check_size(ok) == (50 * 51 // 2) ** 2  # two groups of two interchangeable robots
    # a star: the one way to the goal is a risky edge at 1000 unsupported, 1 supported; its support node is a leaf
    star = (Edge(0, 1, 1000.0, (2,), 1.0), *(Edge(0, k, 1.0) for k in range(2, 300)))
    big = GraphProblem("big", 300, star, (0,) * 4, (1,) * 4)  # C(303, 4) placements, nearly all within the bound
    with pytest.raises(ProblemTooLarge) as info:
        exact.solve(big)
    text = str(info.value)
    assert "344,291,325 states" in text and "docs/model.md §11.3" in text and "\n" not in text
    # the corridor on 300 nodes has as many placements, but only its 3 nodes lie within the bound: solved
    wide_but_near = GraphProblem("near", 300, edges, (0,) * 4, (2,) * 4)
    assert exact.bounded_states(wide_but_near) <= math.comb(3 + 3, 4) < exact.joint_states(wide_but_near)
    assert exact.solve(wide_but_near).cost == pytest.approx(4 * (5 + 10))  # each crosses 0 – 1 supported from 0 or 2
    wide = GraphProblem("wide", 3, edges, (0,) * 40, (2,) * 39 + (1,))
    with pytest.raises(ProblemTooLarge, match="does not fit 62 bits"):
        exact.check_size(wide)


def test_a_horizon_the_optimum_fits_is_kept_and_one_it_does_not_is_said():
    data = {**tomllib.loads(CORRIDOR), "max_steps": 4}
    assert exact.solve(from_dict(data)).steps == 4
    with pytest.raises(CovermoveError, match="max_steps = 3"):
        exact.solve(from_dict({**data, "max_steps": 3}))


@pytest.mark.parametrize("family", ["grid", "voronoi", "random-connection"])
@pytest.mark.parametrize("supporter_cost", [0.0, 2.0])
def test_the_search_never_stores_more_states_than_its_bound(family, supporter_cost):
    """``bounded_states`` counts the placements whose summed excess fits the slack: the search stores no more (on
    generated graphs of 12–20 nodes with 3 robots), and the bound is below the joint state count."""
    for k in range(3):
        problem = generate_graph(family, 12 + 4 * k, 5, k, 3)
        problem = dataclasses.replace(problem, supporter_cost=supporter_cost)
        plan = exact.solve(problem)
        assert 1 <= plan.stored <= exact.bounded_states(problem) < exact.joint_states(problem)


@pytest.mark.parametrize("seed", range(24))
def test_states_expanded_side_by_side_from_the_first_find_the_brute_force_optimum(seed, monkeypatch):
    """The search pops a batch of states of one key at once, growing from one; here from its first expansion on."""
    monkeypatch.setattr(exact, "RAMP", 1)
    monkeypatch.setattr(exact, "ROOM", 1)  # and room for one successor at first: the room grows as it is needed
    data = random_graph(seed)
    plan = exact.solve(from_dict(data))
    assert plan.cost == pytest.approx(brute_force(data))
    assert plan.cost == cost.replay(from_dict(data), plan.path)


@pytest.mark.parametrize("supporter_cost", [0.0, 1.0])
def test_a_batched_search_costs_what_one_state_at_a_time_does_and_is_the_same_on_one_thread_or_two(
    supporter_cost, monkeypatch
):
    """On generated grids (single moves, or joint steps with a supporter's cost; thousands of states expanded, so
    batches of up to 64): the optimum equals the unbatched search's, and the plan and the states expanded do not
    depend on the threads."""
    import numba

    threads = numba.get_num_threads()
    problems = [dataclasses.replace(generate_graph("grid", 60, 7, k, 3), supporter_cost=supporter_cost)
                for k in range(3)]  # fmt: skip
    try:
        numba.set_num_threads(min(2, numba.config.NUMBA_NUM_THREADS))
        batched = [exact.solve(p) for p in problems]
        numba.set_num_threads(1)
        alone = [exact.solve(p) for p in problems]
    finally:
        numba.set_num_threads(threads)
    monkeypatch.setattr(exact, "BATCH", 1)
    serial = [exact.solve(p) for p in problems]
    assert max(plan.expanded for plan in batched) > 10 * exact.RAMP
    for a, b, c in zip(batched, alone, serial, strict=True):
        assert np.array_equal(a.path, b.path) and a.expanded == b.expanded
        assert a.cost == pytest.approx(c.cost)
