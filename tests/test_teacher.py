"""The teacher (covermove.learning.teacher) against the solvers it is made of, its cache, and imitation.

Independent expectations: ExactPolicy's action at every state (the exact solver's closed-loop optimum), the group
planner's plan cost, the worked optimum of docs/model.md §1 (M1 with 2 robots: J = 86.0).
"""

from __future__ import annotations

import json

import numpy as np
import pytest

from covermove.errors import CovermoveError
from covermove.learning import teacher as teacher_module
from covermove.learning.teacher import Teacher, teacher_method
from covermove.route import cost
from covermove.route.scenario import load_scenario
from covermove.route.trajectory import simulate
from covermove.solvers import solve
from covermove.solvers.exact import ExactPolicy

M1_PLACEMENTS = np.array([[float(z)] for z in range(20, 31)])


@pytest.fixture
def cache(tmp_path, monkeypatch):
    monkeypatch.setenv("COVERMOVE_CACHE", str(tmp_path / "cache"))
    return tmp_path / "cache" / "teachers"


def minus_cost(c, before, after, done):
    return -c


def test_the_exact_teacher_acts_as_the_exact_policy_at_every_state(cache):
    scenario = load_scenario("M1", n_robots=3)
    teacher = Teacher.build(scenario, M1_PLACEMENTS, "exact")
    policy = ExactPolicy(scenario)
    # the optimum's own path at z = 25, and random states on the lattice at every placement
    path = simulate(scenario, policy, adversary_positions=[25.0]).robot_positions[:-1]
    rng = np.random.default_rng(0)
    robots = np.concatenate([path, rng.integers(0, 51, (300, 3)).astype(float)])
    adversaries = np.concatenate([np.full((len(path), 1), 25.0), rng.choice(M1_PLACEMENTS[:, 0], (300, 1))])
    labels = teacher.label(robots, adversaries)
    assert labels.covered.all()
    for k in range(len(robots)):
        expected = policy(robots[k], adversaries[k], 0)[0]
        np.testing.assert_allclose(labels.speeds[k], np.where(robots[k] >= 50, 0.0, expected))
        assert labels.value[k] == pytest.approx(policy.solution(adversaries[k]).cost_to_go(robots[k]))
    np.testing.assert_array_equal(labels.levels * 1.0, labels.speeds)  # vmax = 3, K = 3: a level is a speed
    best = cost.step(scenario, robots, labels.speeds, adversaries, None).guards
    np.testing.assert_array_equal(labels.guards, best)  # the exact best guards of each step


def test_the_teachers_own_crossing_is_the_optimum_and_its_return_the_cost_to_go(cache):
    scenario = load_scenario("M1", n_robots=2)
    teacher = Teacher.build(scenario, np.array([[25.0]]), "exact")
    returns, whole = teacher.returns(np.zeros((1, 2)), np.array([[25.0]]), minus_cost, 1.0)
    assert whole.all() and returns[0] == pytest.approx(-86.0)  # docs/model.md §1: J = 86.0
    # Off the lattice (H-PPO's continuous speeds), a state is labelled at the nearest lattice point, and each
    # robot's speed is the one that takes it to where the teacher goes from there: back onto the lattice.
    on = teacher.label(np.array([[13.0, 37.0]]), np.array([[25.0]]))
    assert on.speeds.tolist() == [[3.0, 0.0]]  # the optimum at (13, 37): the first robot goes, the second guards
    near = teacher.label(np.array([[13.2, 36.9]]), np.array([[25.0]]))
    np.testing.assert_allclose(near.speeds, [[16.0 - 13.2, 37.0 - 36.9]], atol=1e-12)
    assert near.value[0] == on.value[0]
    # Robots that snap onto one cell take its slots in the order they stand in, not in index order: renumbering
    # the robots renumbers their labels (as it does the shared policy's actions, docs/model.md §6.7).
    rng = np.random.default_rng(4)
    states = rng.uniform(0.0, 50.0, (300, 2))
    states[:100, 1] = states[:100, 0] + rng.uniform(-0.5, 0.5, 100)  # a third of them two robots near one cell
    z = np.full((300, 1), 25.0)
    forward, backward = teacher.label(states, z), teacher.label(states[:, ::-1], z)
    np.testing.assert_allclose(forward.speeds, backward.speeds[:, ::-1], atol=1e-12)
    # A placement the teacher was not built for is not covered.
    assert not teacher.label(np.zeros((1, 2)), np.array([[22.0]])).covered.any()


def test_the_group_teacher_is_the_group_planner_and_the_optimum_for_small_teams(cache):
    big = load_scenario("M1", n_robots=7)
    groups = Teacher.build(big, np.array([[25.0]]), "groups")
    start = np.zeros((1, 7))
    planner = solve(big, "groups", adversary_positions=[25.0]).cost
    assert groups.label(start, np.array([[25.0]])).value[0] == pytest.approx(planner)
    returns, whole = groups.returns(start, np.array([[25.0]]), minus_cost, 1.0)
    assert whole.all() and returns[0] == pytest.approx(-planner)  # following its labels is the planner's plan
    # With no more robots than groups, the group teacher is the exact one at every state.
    small = load_scenario("M1", n_robots=3)
    exact = Teacher.build(small, np.array([[24.0]]), "exact")
    grouped = Teacher.build(small, np.array([[24.0]]), "groups")
    robots = np.random.default_rng(1).integers(0, 51, (200, 3)).astype(float)
    z = np.full((200, 1), 24.0)
    a, b = exact.label(robots, z), grouped.label(robots, z)
    np.testing.assert_allclose(a.value, b.value)
    assert (np.abs(a.speeds - b.speeds).sum(axis=1) > 0).mean() < 0.05  # ties may break otherwise, values not
    # A state on more than K cells is labelled at the nearest state on K cells (its runs at their median cells).
    # Cut at the two widest gaps (the first two of the equal ones): runs {0}, {10}, {20, 30, 40, 41, 42}; the last
    # run stands at its median, 40, and every robot of it heads for where that group goes from there.
    spread = np.array([[0.0, 10.0, 20.0, 30.0, 40.0, 41.0, 42.0]])
    label = groups.label(spread, np.array([[25.0]]))
    assert label.covered.all() and np.isfinite(label.value).all()
    goes = label.speeds[0, 4]  # the robot on the median cell moves with its group
    np.testing.assert_allclose(label.speeds[0, 2:], np.clip(40.0 + goes - spread[0, 2:], 0.0, 3.0), atol=1e-12)


def test_auto_takes_the_exact_optimum_where_it_fits_else_the_group_planner(cache):
    placements = M1_PLACEMENTS
    method, note = teacher_method(load_scenario("M1", n_robots=3), placements, "auto", 600.0)
    assert method == "exact" and note.startswith("the exact optimum at 11 placement(s), about")
    method, note = teacher_method(load_scenario("M1", n_robots=6), placements, "auto", 600.0)
    assert method == "groups" and "(the exact optimum would take about 1" in note and "h, more than 2 min)" in note
    method, _ = teacher_method(load_scenario("M1", n_robots=6), placements, "groups", 600.0)
    assert method == "groups"
    with pytest.raises(CovermoveError, match=r"--teacher exact: .*refused"):
        teacher_method(load_scenario("M1", n_robots=8), placements, "exact", 600.0)
    method, note = teacher_method(load_scenario("M1", n_robots=8), placements, "auto", 600.0)
    assert method == "groups" and "exact" not in note  # it refuses 8 robots: nothing to weigh


def test_the_cache_is_reused_and_refuses_a_stale_or_tampered_table(cache, monkeypatch):
    scenario = load_scenario("M1", n_robots=2)
    calls = []
    solve_tables = teacher_module._solve

    def counted(*args):
        calls.append(args)
        return solve_tables(*args)

    monkeypatch.setattr(teacher_module, "_solve", counted)
    first = Teacher.build(scenario, np.array([[25.0]]), "exact")
    Teacher.build(scenario, np.array([[25.0]]), "exact")
    assert len(calls) == 1  # the second came from the cache
    assert ", 1 cached, about 0 s" in teacher_method(scenario, np.array([[25.0], [26.0]]), "exact", None)[1]
    (entry,) = cache.glob("*.npz")
    data = dict(np.load(entry))
    data["best0"] = np.zeros_like(data["best0"])  # every state told to stand still
    np.savez_compressed(entry, **data)
    again = Teacher.build(scenario, np.array([[25.0]]), "exact")
    assert len(calls) == 2  # the digest did not match: computed again
    start = np.zeros((1, 2))
    np.testing.assert_array_equal(again.label(start, [[25.0]]).speeds, first.label(start, [[25.0]]).speeds)
    meta = json.loads(str(np.load(cache / entry.name)["meta"]))
    assert meta["key"]["covermove"]  # keyed by the version
    monkeypatch.setattr("covermove.__version__", "0.0.1")
    Teacher.build(scenario, np.array([[25.0]]), "exact")
    assert len(calls) == 3  # another release never reuses a table
    Teacher.build(scenario.with_overrides(time_penalty=2.0), np.array([[25.0]]), "exact")
    assert len(calls) == 4  # nor does an edited scenario


def test_imitation_alone_reaches_the_optimum_of_a_tiny_scenario_in_seconds(cache, tiny, tmp_path):
    pytest.importorskip("torch")
    from covermove.learning.config import TrainConfig
    from covermove.learning.trainer import Trainer

    config = TrainConfig(scenario=str(tiny), n_robots=2, algo="dppo", teacher="exact", imitation_phase=1.0,
                         total_steps=32 * 16 * 40, num_envs=32, rollout_steps=16, eval_every=10, torch_threads=1,
                         imitation_samples=512, imitation_batch=1024, seed=0)  # fmt: skip
    summary = Trainer(config, tmp_path / "run", log=lambda line: None).train(progress_bar=False)
    assert summary["finished"] == summary["placements"]
    assert summary["mean_gap"] == pytest.approx(0.0, abs=1e-9)  # the certified optimum at every placement


def test_more_imitation_epochs_fit_the_teacher_in_fewer_roll_outs(cache, tiny, tmp_path):
    """``imitation_epochs``: the same roll-outs (env-steps), more supervised passes over more labelled states; after
    a few updates the policy agrees with the teacher more, and its crossing is the optimum sooner."""
    pytest.importorskip("torch")
    from covermove.learning.config import TrainConfig
    from covermove.learning.runs import read_metrics
    from covermove.learning.trainer import Trainer

    seen = {}
    for epochs in (1, 4):
        config = TrainConfig(scenario=str(tiny), n_robots=2, algo="dppo", teacher="exact", imitation_phase=1.0,
                             total_steps=32 * 16 * 6, num_envs=32, rollout_steps=16, eval_every=6, torch_threads=1,
                             imitation_samples=512, imitation_batch=1024, imitation_epochs=epochs,
                             seed=0)  # fmt: skip
        summary = Trainer(config, tmp_path / f"e{epochs}", log=lambda line: None).train(progress_bar=False)
        metrics = read_metrics(tmp_path / f"e{epochs}")
        seen[epochs] = (summary["mean_gap"], metrics["imitation_loss"][-1], metrics["env_steps"][-1])
    assert seen[1][2] == seen[4][2]  # the same env-steps
    assert seen[4][1] < 0.5 * seen[1][1]  # the imitation loss (measured 0.13 against 0.72)
    assert seen[4][0] < 0.01 < 0.1 < seen[1][0]  # the mean gap over D (measured +0.8 % against +30 %)


def test_lean_imitation_fits_the_labels_without_the_roll_outs_extra_passes(cache, tiny, tmp_path, monkeypatch):
    """``imitation_lean``: while imitating alone with ``imitation_epochs`` 4, the roll-out's terms are computed in the
    first ``epochs`` passes only (counted), every pass still takes its gradient steps on the labels, and the policy
    fits the teacher as the full passes do."""
    pytest.importorskip("torch")
    from covermove.learning import ppo
    from covermove.learning.config import TrainConfig
    from covermove.learning.runs import read_metrics
    from covermove.learning.trainer import Trainer

    seen = {}
    for lean in (False, True):
        calls = {"terms": 0, "imitation": 0}

        def counted(name, real, calls=calls):
            def call(*args, **kwargs):
                calls[name] += 1
                return real(*args, **kwargs)

            return call

        monkeypatch.setattr(ppo, "_terms", counted("terms", ppo._terms))
        monkeypatch.setattr(ppo, "_imitation_terms", counted("imitation", ppo._imitation_terms))
        config = TrainConfig(scenario=str(tiny), n_robots=2, algo="dppo", teacher="exact", imitation_phase=1.0,
                             total_steps=32 * 16 * 6, num_envs=32, rollout_steps=16, eval_every=6, torch_threads=1,
                             imitation_samples=512, imitation_batch=1024, imitation_epochs=4, imitation_lean=lean,
                             seed=0)  # fmt: skip
        summary = Trainer(config, tmp_path / f"lean{lean}", log=lambda line: None).train(progress_bar=False)
        monkeypatch.undo()
        metrics = read_metrics(tmp_path / f"lean{lean}")
        seen[lean] = (dict(calls), summary["mean_gap"], metrics["imitation_loss"][-1], metrics["env_steps"][-1])
    updates, passes, minibatches = 6, 4 * 4, 4  # 6 roll-outs; epochs 4 x imitation_epochs 4; 4 minibatches
    assert seen[False][0] == {"terms": updates * passes * minibatches, "imitation": updates * passes * minibatches}
    assert seen[True][0] == {"terms": updates * 4 * minibatches, "imitation": updates * passes * minibatches}
    assert seen[True][3] == seen[False][3]  # the same env-steps
    assert seen[True][2] < 1.1 * seen[False][2] < 0.3  # the imitation loss (measured 0.132 against 0.134)
    assert seen[True][1] < 0.03  # the mean gap over D (measured +1.6 % against +0.8 %)


def test_a_taught_run_resumes_exactly_with_its_labelled_states(cache, tiny, tmp_path):
    """A taught run stopped after two of its four updates (imitation alone) and resumed (PPO with the imitation
    term) ends with the weights of four updates straight: the buffers and the teacher's random stream are
    checkpointed."""
    torch = pytest.importorskip("torch")
    from covermove.learning.config import TrainConfig
    from covermove.learning.trainer import Trainer

    class StopsEarly(Trainer):
        def _budget_spent(self, elapsed: float) -> bool:
            return self.progress.update >= 2 or super()._budget_spent(elapsed)

    config = TrainConfig(scenario=str(tiny), policy="shared", n_robots=(2, 3), algo="hppo", teacher="auto",
                         imitation_phase=0.5, total_steps=32 * 16 * 4, num_envs=32, rollout_steps=16,
                         torch_threads=1, imitation_samples=128, imitation_batch=256, checkpoint_seconds=1e9,
                         seed=3)  # fmt: skip
    quiet = {"log": lambda line: None}
    Trainer(config, tmp_path / "straight", **quiet).train(progress_bar=False)
    StopsEarly(config, tmp_path / "split", **quiet).train(progress_bar=False)
    state = torch.load(tmp_path / "split" / "checkpoint.pt", weights_only=False)
    assert len(state["teacher"]["aggregates"]["3"]["robots"]) == 2 * 128 // 2  # two updates' labels of 3 robots
    Trainer(config, tmp_path / "split", resume=True, **quiet).train(progress_bar=False)
    a = torch.load(tmp_path / "straight" / "model.pt", weights_only=True)
    b = torch.load(tmp_path / "split" / "model.pt", weights_only=True)
    assert a.keys() == b.keys() and all(torch.equal(a[k], b[k]) for k in a)
    taught = [line.split(",")[-2:] for line in (tmp_path / "split" / "metrics.csv").read_text().splitlines()[1:]]
    assert len(taught) == 4 and all(float(loss) > 0 and 0 <= float(agree) <= 1 for loss, agree in taught)


def test_training_runs_on_the_threads_asked_for_whatever_the_solvers_did(cache, tiny, tmp_path, monkeypatch):
    """numba's OpenMP solvers reset OpenMP's thread count, and with it torch's: a run asked for one thread that
    built its teacher with them would train on every core (measured: two runs at a time, each at a third of its
    speed). The trainer sets its threads again before it trains."""
    torch = pytest.importorskip("torch")
    from covermove.learning import trainer as trainer_module
    from covermove.learning.config import TrainConfig

    build, seen = Teacher.build, []

    def solver_like(*args, **kwargs):
        torch.set_num_threads(2)  # what a numba prange over OpenMP leaves behind on a 2-core machine
        return build(*args, **kwargs)

    def update(*args, **kwargs):
        seen.append(torch.get_num_threads())
        return original(*args, **kwargs)

    original = trainer_module.update
    monkeypatch.setattr(trainer_module.Teacher, "build", staticmethod(solver_like))
    monkeypatch.setattr(trainer_module, "update", update)
    config = TrainConfig(scenario=str(tiny), n_robots=2, algo="dppo", teacher="exact", total_steps=32 * 16 * 2,
                         num_envs=32, rollout_steps=16, torch_threads=1, imitation_samples=64, imitation_batch=128,
                         seed=0)  # fmt: skip
    before = torch.get_num_threads()
    try:
        trainer_module.Trainer(config, tmp_path / "run", log=lambda line: None).train(progress_bar=False)
    finally:
        torch.set_num_threads(before)
    assert seen == [1, 1]


def test_a_refused_teacher_is_refused_before_the_run_folder_exists(cache, tmp_path):
    pytest.importorskip("torch")
    from covermove.learning.config import TrainConfig
    from covermove.learning.trainer import Trainer

    config = TrainConfig(scenario="M1", policy="shared", n_robots=(2, 8), teacher="exact", minutes=1.0)
    with pytest.raises(CovermoveError, match=r"^--teacher exact: exact solver refused M1 with 8 robots"):
        Trainer(config, tmp_path / "run", log=lambda line: None)
    assert not (tmp_path / "run").exists()
