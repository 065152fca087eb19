"""One policy for any route: the route set, the observation that reads the route, training over many routes and
zero-shot use on routes never trained on (docs/learning.md, "One policy for any route")."""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest

from covermove.errors import CovermoveError
from covermove.route.generate import generate_scenarios, is_route_set, route_set
from covermove.route.scenario import load_scenario, loads, save_scenario

torch = pytest.importorskip("torch")

ROUTE = """
name = "{name}"
route_length = {length}
n_robots = 2
max_speed = 2.0
time_penalty = 1.0
guard_strength = {strength}
max_steps = 30

[[adversaries]]
name = "red"
positions = [{z}, {z1}]
reference = {z}
left = 4
right = {right}
peak = {peak}
"""


def small_route(k: int) -> str:
    length = 12 + k % 4
    return ROUTE.format(name=f"r{k}", length=length, strength=0.4 + 0.05 * (k % 5), z=6 + k % 2, z1=7 + k % 2,
                        right=3 + k % 2, peak=6 + k % 5)  # fmt: skip


@pytest.fixture
def routes(tmp_path):
    folder = tmp_path / "routes"
    folder.mkdir()
    for k in range(6):
        (folder / f"r{k}.toml").write_text(small_route(k))
    return folder


@pytest.fixture
def cache(tmp_path, monkeypatch):
    monkeypatch.setenv("COVERMOVE_CACHE", str(tmp_path / "cache"))


def route_config(routes, **extra):
    from covermove.learning.config import TrainConfig

    settings = dict(scenario=str(routes), policy="shared", algo="dppo", n_robots=(2, 3), eval_routes=2,
                    route_batch=2, route_every=1, num_envs=16, rollout_steps=16, total_steps=16 * 16 * 4,
                    torch_threads=1, eval_every=2, checkpoint_seconds=1e9, seed=5)  # fmt: skip
    return TrainConfig(**{**settings, **extra})


def test_a_route_set_is_a_generated_seed_or_a_folder(routes):
    assert is_route_set("generated:3:5") and is_route_set(str(routes)) and not is_route_set("M1")
    generated = route_set("generated:3:5", n_robots=4)
    assert [r.name for r in generated] == [r.name for r in generate_scenarios(5, 3)]
    assert {r.n_robots for r in generated} == {4}
    assert [r.name for r in route_set(str(routes))] == [f"r{k}" for k in range(6)]
    for bad, words in (("generated:3", "generated:SEED:COUNT"), ("generated:a:2", "integers"),
                       ("generated:1:0", "COUNT in 1..")):  # fmt: skip
        with pytest.raises(CovermoveError, match=words):
            route_set(bad)


def test_the_training_order_visits_every_route_once_a_pass_and_never_a_held_out_one(routes):
    from covermove.learning.route_set import RouteSet

    config = route_config(routes, route_batch=3, route_every=2)
    each = RouteSet.load(config, (2, 3))
    assert [r.name for r in each.held_out] == ["r4", "r5"]
    assert all(len(set(r.position_sets()[0])) == 1 for r in each.train)  # one placement: the reference
    seen = [each.active(u) for u in range(0, 16, 2)]
    assert all(len(block) == 3 for block in seen)
    flat = [r for block in seen for r in block]
    for lap in range(len(flat) // 4):  # four training routes: each pass of four picks is a permutation
        assert sorted(flat[4 * lap : 4 * lap + 4]) == [0, 1, 2, 3]
    assert each.active(0) == each.active(1) and each.tasks(2) == RouteSet.load(config, (2, 3)).tasks(2)
    assert {key for key, _ in each.tasks(0)} == {f"{r}:{n}" for r in each.active(0) for n in (2, 3)}


def shifted(text: str, by: int) -> str:
    """The same route with a stretch of ``by`` added before the start: the route's length and every adversary
    position grow by ``by`` and the robots start at ``by``."""
    scenario = loads(text)
    data = {
        "route_length": scenario.route_length + by,
        "start": [float(by)] * scenario.n_robots,
        "adversary_positions": [z + by for z in scenario.reference_positions],
    }
    shifted_route = scenario.with_overrides(route_length=data["route_length"], start=data["start"])
    return shifted_route.with_overrides(adversary_positions=data["adversary_positions"])


@pytest.mark.parametrize("zone_ends", [False, True])
def test_the_route_observation_reads_the_route_not_its_coordinates(zone_ends):
    """A policy that reads the route acts the same at the same distances on a route moved along by 9 (a longer
    route, its adversary and robots 9 farther on): nothing it sees fixes L or an absolute position."""
    from covermove.learning.distributions import speed_head
    from covermove.learning.shared import SharedAgent

    torch.manual_seed(0)
    base = loads(small_route(1)).with_overrides(adversary_positions=[7.0])
    moved = shifted(small_route(1), 9)
    agent = SharedAgent(base, speed_head("dppo", 2.0, 0.3, True), 32, observation="route", zone_ends=zone_ends)
    with torch.no_grad():  # a policy with all its weights random but far from uniform, so that ties are rare
        for p in agent.parameters():
            p.normal_(0, 0.5)
    rng = np.random.default_rng(0)
    robots = rng.uniform(0, base.route_length, (40, 3)).round()
    z = np.full((40, 1), 7.0)
    a = agent.decide(robots, z, base)
    b = agent.decide(robots + 9, z + 9, moved)
    np.testing.assert_array_equal(a[0], b[0])
    np.testing.assert_array_equal(a[1], b[1])
    positions = SharedAgent(base, speed_head("dppo", 2.0, 0.3, True), 32)  # positions: the same seed, other acts
    assert positions.accepts(moved) is not None and agent.accepts(moved) is None
    assert "max_speed" in agent.accepts(base.with_overrides(max_speed=3.0))


def test_the_zone_ends_are_read_as_each_robot_s_and_its_teammates_offsets_to_both_ends_of_every_zone():
    """Robots at 3 and 9, the adversary at 7 with its zone [3, 11] (left 4, right 4): each pair's table holds, block
    by block of 2·160 + 1 cells, the robot's own offset to the adversary, its teammate's, then both from the
    zone's left end, then both from its right end (offset d in cell d + 160)."""
    from covermove.learning.distributions import speed_head
    from covermove.learning.shared import SharedAgent

    route = loads(small_route(1)).with_overrides(adversary_positions=[7.0])
    lo, hi = route.adversaries[0].profile.zone_offsets
    assert (lo, hi) == (-4.0, 4.0)
    agent = SharedAgent(route, speed_head("dppo", 2.0, 0.3, True), 16, observation="route", zone_ends=True)
    obs = agent.views(torch.tensor([[3.0, 9.0]]), torch.tensor([[7.0]]))
    block = 2 * 160 + 1
    expected = {  # robot: {cell: weight}, the offsets hand-computed
        0: {-4 + 160: 1.0, 2 + 160 + block: 1.0, 0 + 160 + 2 * block: 1.0, 6 + 160 + 3 * block: 1.0,
            -8 + 160 + 4 * block: 1.0, -2 + 160 + 5 * block: 1.0},
        1: {2 + 160: 1.0, -4 + 160 + block: 1.0, 6 + 160 + 2 * block: 1.0, 0 + 160 + 3 * block: 1.0,
            -2 + 160 + 4 * block: 1.0, -8 + 160 + 5 * block: 1.0},
    }  # fmt: skip
    for robot, cells in expected.items():
        index = obs.actor.pair_index[0, robot, 0].tolist()
        weight = obs.actor.pair_weight[0, robot, 0].tolist()
        seen = {}
        for i, w in zip(index, weight, strict=True):
            seen[i] = seen.get(i, 0.0) + w
        assert {i: w for i, w in seen.items() if w > 0} == cells
    plain = SharedAgent(route, speed_head("dppo", 2.0, 0.3, True), 16, observation="route")
    first = plain.views(torch.tensor([[3.0, 9.0]]), torch.tensor([[7.0]])).actor
    assert first.pair_index.shape[-1] * 3 == obs.actor.pair_index.shape[-1]  # without the ends: the first block
    torch.testing.assert_close(first.pair_index, obs.actor.pair_index[..., : first.pair_index.shape[-1]])


def test_a_run_from_before_the_zone_ends_loads_without_them(tmp_path):
    from covermove.learning.config import TrainConfig

    config = TrainConfig(scenario="generated:1:4", policy="shared", observation="route")
    assert config.zone_ends
    data = config.to_json()
    del data["zone_ends"]
    (tmp_path / "config.json").write_text(json.dumps(data))
    assert not TrainConfig.load(tmp_path / "config.json").zone_ends


def test_the_adversaries_pooled_by_mean_and_maximum_are_a_set():
    """Listing a route's adversaries in another order changes no speed, and each robot's guard names the same
    adversary in the new order; a route observation pools them by mean and maximum unless told otherwise."""
    from covermove.learning.config import TrainConfig
    from covermove.learning.distributions import speed_head
    from covermove.learning.shared import SharedAgent

    assert TrainConfig(scenario="generated:1:4", policy="shared").adversary_pool == "mean+max"
    assert TrainConfig(scenario="M1", policy="shared").adversary_pool == "mean"
    route = next(r for r in generate_scenarios(20, seed=4, n_robots=3) if r.n_adversaries == 3)
    order = [2, 0, 1]
    reordered = dataclasses.replace(route, adversaries=tuple(route.adversaries[j] for j in order))
    torch.manual_seed(1)
    agent = SharedAgent(route, speed_head("dppo", 3.0, 0.3, True), 32, observation="route", zone_ends=True,
                        adversary_pool="mean+max")  # fmt: skip
    with torch.no_grad():
        for p in agent.parameters():
            p.normal_(0, 0.5)
    rng = np.random.default_rng(2)
    robots = rng.integers(0, int(route.route_length) + 1, (30, 3)).astype(float)
    z = np.array([route.reference_positions] * 30)
    speeds, guards = agent.decide(robots, z, route)
    speeds2, guards2 = agent.decide(robots, z[:, order], reordered)
    np.testing.assert_array_equal(speeds, speeds2)
    mapped = np.where(guards2 >= 0, np.array(order)[np.maximum(guards2, 0)], -1)
    np.testing.assert_array_equal(guards, mapped)


def test_a_policy_that_reads_the_route_sees_every_adversary_of_any_route():
    from covermove.learning.distributions import speed_head
    from covermove.learning.shared import SharedAgent, route_features

    m1 = load_scenario("M1", n_robots=3)
    agent = SharedAgent(m1, speed_head("dppo", 3.0, 0.3, True), 32, observation="route")
    other = generate_scenarios(3, seed=11)[2]
    assert agent.accepts(other) is None
    speeds, guards = agent.decide(np.zeros((2, 3)), np.array([other.reference_positions] * 2), other)
    assert speeds.shape == (2, 3) and guards.min() >= -1 and guards.max() < other.n_adversaries
    features = route_features(m1, np.array([[20.0]]), np.array([[25.0]]))  # M1: peak 10 at z, half-width 10
    risk = features[0, 0, 0, 3:]
    expected = np.array([m1.adversaries[0].profile(np.array([20.0 + d - 25.0]))[0] for d in
                         (-6, -3, 0, 1, 2, 3, 6, 9, 12)]) / 16  # fmt: skip
    np.testing.assert_allclose(risk, expected, rtol=1e-6)


def test_a_run_on_a_route_set_trains_evaluates_held_out_routes_and_resumes_exactly(routes, cache, tmp_path):
    """Four updates with the routes changing at each, taught: stopped after two and resumed, the weights are those
    of four updates straight (which routes an update trains on depends on its number alone)."""
    from covermove.learning.trainer import Trainer

    class StopsEarly(Trainer):
        def _budget_spent(self, elapsed: float) -> bool:
            return self.progress.update >= 2 or super()._budget_spent(elapsed)

    config = route_config(routes, teacher="auto", imitation_phase=0.5, imitation_samples=64, imitation_batch=128)
    quiet = {"log": lambda line: None}
    summary = Trainer(config, tmp_path / "straight", **quiet).train(progress_bar=False)
    assert summary["placements"] == 4 and set(summary["sizes"]) == {"2", "3"}  # 2 held-out routes × 2 sizes
    rows = json.loads((tmp_path / "straight" / "evaluation.json").read_text())["rows"]
    assert {row["scenario"] for row in rows} == {"r4", "r5"}
    assert all(row["reference"] == "exact" for row in rows)
    StopsEarly(config, tmp_path / "split", **quiet).train(progress_bar=False)
    Trainer(config, tmp_path / "split", resume=True, **quiet).train(progress_bar=False)
    a = torch.load(tmp_path / "straight" / "model.pt", weights_only=True)
    b = torch.load(tmp_path / "split" / "model.pt", weights_only=True)
    assert a.keys() == b.keys() and all(torch.equal(a[k], b[k]) for k in a)
    assert sorted(p.name for p in (tmp_path / "split" / "routes").iterdir()) == [f"{k:05d}.toml" for k in range(6)]


def test_every_route_s_labelled_states_are_kept_and_replayed_beside_the_active_routes(routes, cache, tmp_path):
    """Dataset aggregation over the set: the labelled states of routes no longer trained on stay in the buffer and
    join later updates' imitation (``imitation_replay``); with 0 only the active routes' are kept."""
    from covermove.learning.runs import load_checkpoint
    from covermove.learning.trainer import Trainer

    taught = dict(teacher="auto", imitation_phase=1.0, imitation_samples=64, imitation_batch=128)
    kept = {}
    for replay in (0, 16):
        run = tmp_path / f"replay{replay}"
        config = route_config(routes, imitation_replay=replay, **taught)
        trainer = Trainer(config, run, log=lambda line: None)
        trainer.train(progress_bar=False)
        state, _ = load_checkpoint(run)
        kept[replay] = {k for k, v in state["teacher"]["aggregates"].items() if v}
        active = {key for key, _ in trainer.tasks}
        if replay:  # the last update's batch: its 4 active tasks and the earlier ones (4 routes × 2 sizes in all)
            assert len(trainer._replayed()) == len(kept[replay] - active) > 0
        else:
            assert trainer._replayed() == []
    trained = {f"{r}:{n}" for update in range(4) for r in _active(routes, update) for n in (2, 3)}
    assert kept[16] == trained and kept[0] < trained  # 0: the active routes' labels only
    a = torch.load(tmp_path / "replay0" / "model.pt", weights_only=True)
    b = torch.load(tmp_path / "replay16" / "model.pt", weights_only=True)
    assert any(not torch.equal(a[k], b[k]) for k in a)  # the replayed labels changed what was learned


def _active(routes, update):
    from covermove.learning.route_set import RouteSet

    config = route_config(routes)
    return RouteSet.load(config, (2, 3)).active(update)


def test_zero_shot_rows_replay_through_the_cost_model_and_policy_run_solves_an_unseen_route(routes, cache, tmp_path,
                                                                                          capsys):  # fmt: skip
    from covermove.cli import main
    from covermove.learning.runs import load_agent
    from covermove.learning.trainer import Trainer
    from covermove.route.trajectory import simulate
    from covermove.solvers import solve

    Trainer(route_config(routes, total_steps=16 * 16 * 2), tmp_path / "run", log=lambda line: None).train(False)
    unseen = tmp_path / "unseen"
    unseen.mkdir()
    for k in (40, 41):
        (unseen / f"u{k}.toml").write_text(small_route(k).replace(f'"r{k}"', f'"u{k}"'))
    assert main(["evaluate", str(tmp_path / "run"), "--scenarios", str(unseen), "--robots", "3", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert [r["route"] for r in out["rows"]] == ["u40", "u41"] and out["summary"]["routes"] == 2
    from covermove.learning.policy import LearnedPolicy

    for row in out["rows"]:
        route = load_scenario(unseen / f"{row['route']}.toml", n_robots=3)
        replay = simulate(route, LearnedPolicy(tmp_path / "run", route))
        assert row["finished"] == replay.finished
        if row["finished"]:
            assert row["cost"] == pytest.approx(replay.cost)
        assert row["reference_cost"] == pytest.approx(solve(route, "exact").cost)
        assert row["policy_seconds"] > 0 and row["reference_seconds"] > 0
    u40 = load_scenario(unseen / "u40.toml", n_robots=3)
    result = solve(u40, f"policy:{tmp_path / 'run'}")
    assert result.cost == pytest.approx(simulate(u40, LearnedPolicy(tmp_path / "run", u40)).cost)
    agent, _ = load_agent(tmp_path / "run")
    assert agent.reads_route
    assert main(["evaluate", str(tmp_path / "run")]) == 2
    assert "--scenario FILE or --scenarios SET" in capsys.readouterr().err
    assert main(["evaluate", str(tmp_path / "run"), "--scenario", "M1"]) == 2  # vmax 3: not the trained speeds
    assert "cannot act on M1 with 2 robots: another max_speed" in capsys.readouterr().err
    args = ["evaluate", str(tmp_path / "run"), "--scenario", str(unseen / "u41.toml"), "--robots", "2,4"]
    assert main([*args, "--all-positions", "--json"]) == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["placements"] == 4 and set(summary["sizes"]) == {"2", "4"}  # D = {7, 8} at 2 and 4 robots


def test_the_shipped_any_route_policy_plans_an_unseen_route_from_the_command_line(tmp_path, capsys):
    """``covermove solve my-route.toml --robots 8 --method policy:any-route`` from a fresh install: the shipped
    policy crosses a generated route of a seed it never trained on, and its plan replays to the cost it reports."""
    from covermove.cli import main
    from covermove.route.trajectory import replay

    route = generate_scenarios(4, seed=2)[3]
    save_scenario(route, tmp_path / "my-route.toml")
    assert main(["solve", str(tmp_path / "my-route.toml"), "--robots", "8", "--method", "policy:any-route",
                 "--json"]) == 0  # fmt: skip
    out = json.loads(capsys.readouterr().out)
    assert out["n_robots"] == 8 and isinstance(out["finished"], bool)
    eight = route.with_overrides(n_robots=8)
    plan = out["trajectory"]
    again = replay(eight, route.reference_positions, plan["speeds"], plan["guards"])
    assert again.finished == out["finished"]
    assert again.cost == pytest.approx(out["cost"] if out["finished"] else out["accumulated_cost"])
    assert main(["evaluate", "any-route", "--scenarios", "generated:2:2", "--robots", "3"]) == 0
    assert "2 route(s): " in capsys.readouterr().out
    assert main(["export", "any-route", "-o", str(tmp_path / "a.onnx")]) == 2  # its input is more than positions
    assert "reads the route" in capsys.readouterr().err


def test_unstick_finishes_a_crossing_the_deterministic_policy_waits_out():
    """Without the moving rule the shipped any-route policy deadlocks on one of these routes (every robot waits at
    one state to max_steps); unstuck, it finishes it, the same way each time, and where it already finished nothing
    changes."""
    from covermove.learning.evaluation import roll_out
    from covermove.learning.runs import load_agent

    agent, _ = load_agent("any-route")
    agent.keep_moving = False  # the policy as it acts without the moving rule
    stuck = 0
    for route in route_set("generated:2:24", n_robots=3)[:10]:
        rows = np.array([route.reference_positions])
        plain, unstuck = roll_out(agent, route, rows), roll_out(agent, route, rows, unstick=True)
        assert unstuck.finished[0]
        if plain.finished[0]:
            assert unstuck.cost[0] == plain.cost[0] and unstuck.steps[0] == plain.steps[0]
        else:
            stuck += 1
            assert plain.steps[0] == route.max_steps and unstuck.steps[0] < route.max_steps
            assert roll_out(agent, route, rows, unstick=True).cost[0] == unstuck.cost[0]
    assert stuck == 1


def test_the_moving_rule_finishes_those_crossings_and_leaves_the_others_alone():
    """The same routes with ``keep_moving`` (docs/model.md §6.3): the deadlocked crossing finishes, with no step
    at which the whole team stands still, and the finished ones are unchanged, cost and steps."""
    from covermove.learning.evaluation import roll_out
    from covermove.learning.policy import LearnedPolicy
    from covermove.learning.runs import load_agent
    from covermove.route.trajectory import simulate

    agent, _ = load_agent("any-route")
    rescued = 0
    for route in route_set("generated:2:24", n_robots=3)[:10]:
        rows = np.array([route.reference_positions])
        agent.keep_moving = False
        plain = roll_out(agent, route, rows)
        agent.keep_moving = True
        moving = roll_out(agent, route, rows)
        assert moving.finished[0]
        if plain.finished[0]:
            assert moving.cost[0] == plain.cost[0] and moving.steps[0] == plain.steps[0]
        else:
            rescued += 1
        policy = LearnedPolicy("any-route", route)
        policy.agent.keep_moving = True
        crossing = simulate(route, policy)
        assert crossing.finished and crossing.cost == pytest.approx(moving.cost[0])
        assert (np.diff(crossing.robot_positions, axis=0) > 0).any(axis=1).all()  # someone moves at every step
    assert rescued == 1
