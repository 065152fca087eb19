"""TorchRL as a client of the environments: ``PettingZooWrapper`` (the path BenchMARL takes for PettingZoo tasks)
on ``covermove.parallel_env``, ``GymWrapper`` on ``RouteEnv`` and covermove's own batched ``RouteTorchEnv``.

Each passes ``check_env_specs`` (its specs match what ``reset`` and ``step`` return), and a whole episode rolled
out through it by a fixed plan costs what the cost model says that plan costs. TorchRL's MAPPO recipe (a
shared-parameter actor, a centralised critic, a collector, GAE, ``ClipPPOLoss``) runs on both multi-agent paths.
"""

from __future__ import annotations

import re
import subprocess
import sys
import warnings
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("torchrl", reason="TorchRL is not installed (pip install 'covermove[test]')")

import torch
from tensordict import TensorDict
from tensordict.nn import TensorDictModule
from torchrl.envs import TransformedEnv
from torchrl.envs.libs.gym import GymWrapper
from torchrl.envs.libs.pettingzoo import PettingZooWrapper
from torchrl.envs.utils import ExplorationType, check_env_specs, set_exploration_type
from torchrl.modules import MultiAgentMLP, ProbabilisticActor
from torchrl.objectives import ClipPPOLoss, ValueEstimators

from covermove.envs.parallel import parallel_env
from covermove.envs.route import RouteEnv
from covermove.envs.torchrl import IndependentCategoricals, RouteShaping, RouteTorchEnv, torchrl_env
from covermove.errors import CovermoveError
from covermove.route.scenario import load_scenario
from covermove.route.trajectory import replay

try:
    from torchrl.collectors import Collector
except ImportError:  # TorchRL before 0.11 calls it SyncDataCollector
    from torchrl.collectors import SyncDataCollector as Collector

Z = [22.0, 47.0]  # M2's adversaries, fixed so that the episode is known in advance
SPEEDS = [3, 2, 1]  # robot i drives at SPEEDS[i]: the robots arrive at steps 24, 35 and 70 of M2 (L = 70)
GUARDS = [0, 1, 0]  # and guards this adversary (counts only inside its zone)
INFO_KEYS = {"robot_positions", "adversary_positions", "risk", "time_penalty", "guards"}


def plan_cost() -> tuple[float, int]:
    """The team cost J and length of the fixed plan, replayed through the cost model (docs/model.md §1)."""
    m2 = load_scenario("M2")
    steps = int(np.ceil(m2.route_length / min(SPEEDS)))
    trajectory = replay(m2, Z, [SPEEDS] * steps, [GUARDS] * steps)
    assert trajectory.finished
    return trajectory.cost, steps


@pytest.fixture(autouse=True)
def quiet():
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # TorchRL warns that it was tested with another PettingZoo version
        yield


@pytest.mark.parametrize("action_mode", ["hybrid", "discrete"])
def test_pettingzoo_wrapper_checks_specs_and_rolls_out_a_whole_episode(action_mode):
    # The team's episode ends when every robot has arrived: done_on_any=False (TorchRL's default for a parallel
    # env ends it at the first robot's arrival), and use_mask=True since arrived robots leave the agents.
    pz = parallel_env("M2", action_mode=action_mode, adversary_positions=Z)
    env = PettingZooWrapper(pz, use_mask=True, done_on_any=False)
    assert env.group_map == {"robot": ["robot_0", "robot_1", "robot_2"]}
    check_env_specs(env, seed=0)
    assert set(env.observation_spec["robot", "info"].keys()) == INFO_KEYS

    def fixed_plan(td):
        action = env.full_action_spec.zero()
        if action_mode == "hybrid":
            action["robot", "action", "speed"] = torch.tensor(SPEEDS, dtype=torch.float32)[:, None]
            action["robot", "action", "guard"] = torch.tensor(GUARDS)
        else:  # [speed index, guard] per robot
            action["robot", "action"] = torch.tensor([SPEEDS, GUARDS]).T
        return td.update(action)

    rollout = env.rollout(1000, policy=fixed_plan)  # stops when the episode ends
    cost, steps = plan_cost()
    assert rollout.batch_size == (steps,)
    assert bool(rollout["next", "done"][-1]) and not rollout["next", "done"][:-1].any()
    assert rollout["next", "robot", "done"][-1].all()
    last = rollout["next", "robot", "reward"][:, 2, 0]  # robot 2 arrives last: it is live on every step
    assert float(-last.sum()) == pytest.approx(cost, rel=1e-5)
    info = rollout["next", "robot", "info"]
    assert float((info["risk"][:, 2] + info["time_penalty"][:, 2]).sum()) == pytest.approx(cost, rel=1e-5)
    alive = rollout["robot", "mask"]  # the agents that acted on each step: robot i until it arrives
    assert alive.sum(0).tolist() == [24, 35, 70]
    reset = env.reset()
    assert float(reset["robot", "info", "risk"].abs().sum()) == 0.0
    assert (reset["robot", "info", "guards"] == -1).all()


@pytest.mark.parametrize("action_mode", ["hybrid", "discrete"])
def test_gym_wrapper_checks_specs_and_rolls_out_a_whole_episode(action_mode):
    # Integer actions as integers (categorical_action_encoding), not one-hot. The hybrid Dict action becomes two
    # action keys at the root, "speed" and "guard".
    route = RouteEnv("M2", action_mode=action_mode, adversary_positions=Z, encoding="scalar")
    env = GymWrapper(route, categorical_action_encoding=True)
    check_env_specs(env, seed=0)
    random = env.rollout(1000)  # random actions until the episode ends (by reaching L or max_steps)
    assert bool(random["next", "done"][-1]) and len(random) <= 100

    def fixed_plan(td):
        action = env.full_action_spec.zero()
        if action_mode == "hybrid":
            action["speed"] = torch.tensor(SPEEDS, dtype=torch.float32)
            action["guard"] = torch.tensor(GUARDS)
        else:  # n speed indices, then n guards
            action["action"] = torch.tensor(SPEEDS + GUARDS)
        return td.update(action)

    rollout = env.rollout(1000, policy=fixed_plan)
    cost, steps = plan_cost()
    assert rollout.batch_size == (steps,)
    assert float(-rollout["next", "reward"].sum()) == pytest.approx(cost, rel=1e-5)


# ---------------------------------------------------------------------- the batched RouteTorchEnv


@pytest.mark.parametrize("action_mode", ["discrete", "hybrid"])
def test_batched_env_checks_specs(action_mode):
    env = torchrl_env("M2", num_envs=4, action_mode=action_mode)
    check_env_specs(env, seed=0)
    assert env.batch_size == (4,) and env.group_map == {"robot": ["robot_0", "robot_1", "robot_2"]}
    assert env.observation_spec["robot", "observation"].shape == (4, 3, 5 * 71 + 3)
    assert env.observation_spec["robot", "mask"].shape == (4, 3)
    assert env.observation_spec["state"].shape == (4, 5 * 71)
    assert env.reward_spec["robot", "reward"].shape == (4, 3, 1)
    assert set(env.done_keys) == {
        "done",
        "terminated",
        "truncated",
        *(("robot", k) for k in ("done", "terminated", "truncated")),
    }
    assert "_reset" in env.reset_keys
    action = env.full_action_spec["robot", "action"]
    assert action.shape == ((4, 3, 2) if action_mode == "discrete" else (4, 3))


def fixed_plan_policy(env, action_mode):
    """The fixed plan of robot i (SPEEDS[i], GUARDS[i]) in every world; finished robots send nonsense, which the
    environment ignores."""

    def policy(td):
        live = td["robot", "mask"]
        speeds = torch.tensor(SPEEDS).expand(live.shape)
        guards = torch.tensor(GUARDS).expand(live.shape)
        if action_mode == "discrete":
            action = torch.stack([speeds, guards], -1).where(live[..., None], torch.tensor(99))
            return td.set(("robot", "action"), action)
        speed = speeds.float().where(live, torch.tensor(float("nan")))[..., None]
        return td.set(("robot", "action"), TensorDict(speed=speed, guard=guards.where(live, 99), batch_size=live.shape))

    return policy


@pytest.mark.parametrize("action_mode", ["discrete", "hybrid"])
def test_batched_env_rolls_out_a_fixed_plan_at_its_replayed_cost(action_mode):
    env = RouteTorchEnv("M2", num_envs=3, action_mode=action_mode, adversary_positions=Z)
    rollout = env.rollout(1000, policy=fixed_plan_policy(env, action_mode))  # stops when the worlds end
    cost, steps = plan_cost()
    assert rollout.batch_size == (3, steps)
    np.testing.assert_allclose(-rollout["next", "robot", "reward"].sum(1)[..., 0].numpy(), cost, rtol=1e-5)
    assert (rollout["next", "robot", "reward"] == rollout["next", "robot", "reward"][:, :, :1]).all()  # team reward
    done = rollout["next", "done"][..., 0]
    assert done[:, -1].all() and not done[:, :-1].any() and rollout["next", "terminated"][:, -1].all()
    assert (rollout["next", "robot", "done"] == rollout["next", "done"][:, :, None]).all()  # the world's, per robot
    assert rollout["robot", "mask"].sum(1).tolist() == [[24, 35, 70]] * 3  # each robot acts until it arrives
    assert not rollout["next", "robot", "mask"][:, -1].any()


def test_partial_reset_restarts_only_the_ended_worlds():
    """World 0 drives at speed 3 and arrives after 24 steps; world 1 drives at speed 1. World 0 starts again
    while world 1 goes on."""
    env = RouteTorchEnv("M2", num_envs=2, action_mode="discrete", adversary_positions=Z)
    speed = torch.tensor([3, 1])[:, None].expand(2, 3)
    td = env.reset()
    for _ in range(24):
        td.set(("robot", "action"), torch.stack([speed, torch.zeros_like(speed)], -1))
        data, td = env.step_and_maybe_reset(td)
    assert data["next", "done"][:, 0].tolist() == [True, False]
    np.testing.assert_array_equal(env.robot_positions, [[0, 0, 0], [24, 24, 24]])
    assert td["done"].sum() == 0 and td["robot", "mask"].all()
    np.testing.assert_array_equal(td["robot", "position"][..., 0].numpy(), [[0, 0, 0], [24, 24, 24]])
    td.set(("robot", "action"), torch.stack([speed, torch.zeros_like(speed)], -1))
    out = env.step(td)
    np.testing.assert_array_equal(env.robot_positions, [[3, 3, 3], [25, 25, 25]])
    assert float(out["next", "robot", "reward"][0, 0, 0]) == pytest.approx(-3.0)  # three robots short of L, no zone
    # A "_reset" that selects no world changes nothing; a world that ended must be reset before it is stepped.
    env.reset(TensorDict({"_reset": torch.zeros(2, 1, dtype=torch.bool)}, batch_size=(2,)))
    np.testing.assert_array_equal(env.robot_positions, [[3, 3, 3], [25, 25, 25]])
    ended = RouteTorchEnv("M1", num_envs=2, n_robots=1, action_mode="discrete", max_episode_steps=1)
    td = ended.reset()
    td = ended.step(td.set(("robot", "action"), torch.zeros(2, 1, 2, dtype=torch.long)))
    assert td["next", "truncated"].all()
    with pytest.raises(CovermoveError, match="reset them before stepping"):
        ended.step(td["next"].set(("robot", "action"), torch.zeros(2, 1, 2, dtype=torch.long)))


def test_seeds_draw_the_same_adversaries_and_worlds_draw_their_own():
    env = RouteTorchEnv("M2", num_envs=16)
    env.set_seed(5)
    first = env.reset()["state"]
    env.set_seed(5)
    assert torch.equal(env.reset()["state"], first)
    assert len({tuple(z) for z in env.adversary_positions}) > 1


def shared_actor(n_obs, n_agents, nvec, seed=0):
    """TorchRL's MAPPO actor: one MLP for every robot (share_params=True) on its own observation."""
    torch.manual_seed(seed)
    net = MultiAgentMLP(n_obs, sum(nvec), n_agents, centralised=False, share_params=True, depth=2, num_cells=64)
    logits = TensorDictModule(net, in_keys=[("robot", "observation")], out_keys=[("robot", "logits")])
    return ProbabilisticActor(
        logits,
        in_keys=[("robot", "logits")],
        out_keys=[("robot", "action")],
        distribution_class=IndependentCategoricals,
        distribution_kwargs={"nvec": nvec},
        return_log_prob=True,
    )


def test_each_robot_observes_which_robot_it_is():
    """At the start every robot stands at 0: the shared actor tells them apart only by the robot index. On the
    "team" view without the index every robot gets the same observation, the same logits, and (deterministic) the
    same action on every step: the team moves in lockstep."""
    env = RouteTorchEnv("M2", num_envs=2, encoding="scalar")
    td = env.reset()
    obs = td["robot", "observation"]
    assert all(len({tuple(row.tolist()) for row in world}) == 3 for world in obs)
    team = td["state"].reshape(2, 5)
    for i, order in enumerate([[0, 1, 2], [1, 0, 2], [2, 0, 1]]):
        expected = torch.cat([team[:, order + [3, 4]], torch.eye(3)[i].expand(2, 3)], -1)
        assert torch.equal(obs[:, i], expected)
    actor = shared_actor(obs.shape[-1], 3, [4, 2])
    logits = actor(td)["robot", "logits"]
    assert not torch.allclose(logits[:, 0], logits[:, 1]) and not torch.allclose(logits[:, 1], logits[:, 2])

    lockstep = RouteTorchEnv("M2", num_envs=2, encoding="scalar", agent_view="team", robot_index=False)
    actor = shared_actor(5, 3, [4, 2])
    with set_exploration_type(ExplorationType.DETERMINISTIC):
        rollout = lockstep.rollout(30, actor)
    action = rollout["robot", "action"]
    assert (action == action[:, :, :1]).all()


def test_bad_input_is_a_one_line_error():
    for make, match in [
        (lambda: RouteTorchEnv("M9"), "no such preset"),
        (lambda: RouteTorchEnv("M2", num_envs=0), "num_envs"),
        (lambda: RouteTorchEnv("M2", num_envs=True), "num_envs"),
        (lambda: RouteTorchEnv("M2", action_mode="joint"), "action_mode"),
        (lambda: RouteTorchEnv("M2", agent_view="mine"), "agent_view"),
        (lambda: RouteTorchEnv("M2", device="nowhere"), "device"),
    ]:
        with pytest.raises(CovermoveError, match=match) as caught:
            make()
        assert "\n" not in str(caught.value)
    env = RouteTorchEnv("M2", num_envs=2)
    td = env.reset()
    for action, match in [
        (torch.tensor([4, 0]), "speed index must lie in 0..3"),
        (torch.tensor([1, 2]), "guard must be an integer in -1..1"),
        (torch.tensor([1.5, 0]), "integers"),
        (torch.zeros(3, dtype=torch.long), "shape"),
    ]:
        with pytest.raises(CovermoveError, match=match):
            env.step(td.clone().set(("robot", "action"), action.expand(2, 3, *action.shape[-1:]).clone()))
    hybrid = RouteTorchEnv("M2", num_envs=2, action_mode="hybrid")
    td = hybrid.reset()
    nan = TensorDict(speed=torch.full((2, 3, 1), float("nan")), guard=torch.zeros(2, 3, dtype=torch.long))
    with pytest.raises(CovermoveError, match="finite"):
        hybrid.step(td.clone().set(("robot", "action"), nan.auto_batch_size_(2)))
    with pytest.raises(CovermoveError, match="holds 'speed' and 'guard'"):
        hybrid.step(td.clone().set(("robot", "action"), torch.zeros(2, 3, 2)))
    with pytest.raises(CovermoveError, match="logits"):
        IndependentCategoricals(torch.zeros(3, 5), [4, 2])


def test_torchrl_is_optional_and_not_imported_by_covermove():
    code = (
        "import sys; import covermove, covermove.envs.parallel; "
        "assert 'covermove.envs.torchrl' not in sys.modules and 'torchrl' not in sys.modules; "
        "sys.modules['torchrl'] = None\n"
        "try:\n    import covermove.envs.torchrl\nexcept ImportError as e:\n    print(e)"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120, check=True)
    assert out.stdout.strip() == "covermove.envs.torchrl needs TorchRL: pip install 'covermove[torchrl]'"


# ---------------------------------------------------------------------- TorchRL's MAPPO recipe


def mappo_loss(actor, n_obs, n_agents):
    """A centralised critic (every robot's observation, one shared MLP) and ClipPPOLoss with GAE."""
    critic_net = MultiAgentMLP(n_obs, 1, n_agents, centralised=True, share_params=True, depth=2, num_cells=64)
    critic = TensorDictModule(critic_net, in_keys=[("robot", "observation")], out_keys=[("robot", "state_value")])
    loss = ClipPPOLoss(actor, critic, clip_epsilon=0.2, entropy_coeff=0.01, normalize_advantage=False)
    loss.set_keys(
        reward=("robot", "reward"),
        action=("robot", "action"),
        sample_log_prob=("robot", "action_log_prob"),
        value=("robot", "state_value"),
        done=("robot", "done"),
        terminated=("robot", "terminated"),
    )
    loss.make_value_estimator(ValueEstimators.GAE, gamma=0.995, lmbda=0.95)
    return loss


def ppo_update(loss, optimiser, data, epochs=4, minibatch=400):
    with torch.no_grad():
        loss.value_estimator(data, params=loss.critic_network_params, target_params=loss.target_critic_network_params)
    flat = data.reshape(-1)
    for _ in range(epochs):
        for rows in torch.randperm(flat.numel()).split(minibatch):
            terms = loss(flat[rows])
            total = terms["loss_objective"] + terms["loss_critic"] + terms["loss_entropy"]
            assert torch.isfinite(total)
            optimiser.zero_grad()
            total.backward()
            torch.nn.utils.clip_grad_norm_(loss.parameters(), 1.0)
            optimiser.step()


def team_costs(env, actor):
    """The true team cost of each world's first episode under the deterministic actor, and whether it finished."""
    env.set_seed(123)
    with set_exploration_type(ExplorationType.DETERMINISTIC), torch.no_grad():
        rollout = env.rollout(env.scenario.max_steps, actor, break_when_any_done=False)
    done = rollout["next", "done"][..., 0]
    first = (done.cumsum(-1) - done.long()) == 0  # the steps up to and with the first episode's end
    cost = -(rollout["next", "robot", "reward"][..., 0, 0] * first).sum(-1)
    finished = rollout["next", "terminated"][..., 0][first & done]
    return cost, finished, rollout


def test_mappo_recipe_learns_on_the_batched_env():
    """TorchRL's MAPPO on 32 worlds of M2 for 6,400 frames (the paper's reshaped reward: on the plain one the
    robots learn to halt, docs/model.md §2.7). The deterministic actor's true team cost on 64 seeded worlds falls
    by more than 5 % from the initial actor's, every world still finishes, and the robots do not act in
    lockstep."""
    torch.manual_seed(0)
    base = RouteTorchEnv("M2", num_envs=32)
    base.set_seed(0)
    n_obs = base.observation_spec["robot", "observation"].shape[-1]
    actor = shared_actor(n_obs, 3, [4, 2])
    loss = mappo_loss(actor, n_obs, 3)
    optimiser = torch.optim.Adam(loss.parameters(), 1e-3)
    evaluation = RouteTorchEnv("M2", num_envs=64)
    before, finished_before, _ = team_costs(evaluation, actor)
    collector = Collector(TransformedEnv(base, RouteShaping()), actor, frames_per_batch=1600, total_frames=6400)
    for data in collector:
        ppo_update(loss, optimiser, data)
        collector.update_policy_weights_()
    after, finished_after, rollout = team_costs(evaluation, actor)
    assert finished_before.all() and finished_after.all() and len(finished_after) == 64
    assert float(after.mean()) < 0.95 * float(before.mean())
    action, live = rollout["robot", "action"], rollout["robot", "mask"].all(-1)
    assert (action[live] != action[live][:, :1]).any()  # some step where the live robots act differently


def test_mappo_recipe_runs_on_the_pettingzoo_wrapper():
    """The same actor, critic and loss on PettingZooWrapper(parallel_env(...)): its per-agent done keys and mask
    have the same names; a few hundred frames run and the loss is finite. The robots' first logits differ."""
    pz = parallel_env("M2", action_mode="discrete")
    env = PettingZooWrapper(pz, use_mask=True, done_on_any=False)
    env.set_seed(0)
    n_obs = env.observation_spec["robot", "observation"].shape[-1]
    actor = shared_actor(n_obs, 3, [4, 2])
    logits = actor(env.reset())["robot", "logits"]
    assert not torch.allclose(logits[0], logits[1]) and not torch.allclose(logits[1], logits[2])
    loss = mappo_loss(actor, n_obs, 3)
    optimiser = torch.optim.Adam(loss.parameters(), 1e-3)
    collector = Collector(env, actor, frames_per_batch=200, total_frames=400)
    for data in collector:
        assert data["robot", "action"].shape == (200, 3, 2)
        ppo_update(loss, optimiser, data, epochs=1, minibatch=100)
        collector.update_policy_weights_()


def test_the_documented_torchrl_snippets_run():
    """The Python blocks of the TorchRL section of docs/environments.md run as written, one after another, with
    the recipe's budget cut to two batches."""
    text = (Path(__file__).resolve().parents[1] / "docs" / "environments.md").read_text(encoding="utf-8")
    blocks = re.findall(r"```python\n(.*?)```", text[text.index("## TorchRL and BenchMARL") :], re.S)
    code = "\n".join(blocks)
    assert len(blocks) == 4 and "total_frames=480_000" in code
    namespace: dict = {}
    exec(compile(code.replace("total_frames=480_000", "total_frames=3_200"), "environments.md", "exec"), namespace)
    assert namespace["env"].group_map == {"robot": ["robot_0", "robot_1", "robot_2"]}
    assert torch.isfinite(namespace["total"])
