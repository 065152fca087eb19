"""TorchRL as a client of the environments: ``PettingZooWrapper`` (the path BenchMARL takes for PettingZoo tasks)
on ``covermove.parallel_env`` and ``GymWrapper`` on ``RouteEnv``, in both action modes.

Each wrapper passes ``check_env_specs`` (its specs, built from ``reset``, match what ``step`` returns), and a whole
episode rolled out through it by a fixed plan costs what the cost model says that plan costs.
"""

from __future__ import annotations

import warnings

import numpy as np
import pytest

pytest.importorskip("torchrl", reason="TorchRL is not installed (pip install 'covermove[test]')")

import torch
from torchrl.envs.libs.gym import GymWrapper
from torchrl.envs.libs.pettingzoo import PettingZooWrapper
from torchrl.envs.utils import check_env_specs

from covermove.envs.parallel import parallel_env
from covermove.envs.route import RouteEnv
from covermove.route.scenario import load_scenario
from covermove.route.trajectory import replay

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
