"""The PettingZoo parallel environment: API and seed tests, team reward, finished robots, truncation."""

from __future__ import annotations

import warnings

import numpy as np
import pytest
from gymnasium import spaces
from pettingzoo.test import parallel_api_test, parallel_seed_test

import covermove
from covermove.envs.parallel import RouteParallelEnv, parallel_env
from covermove.envs.route import RouteEnv


@pytest.mark.parametrize("scenario", ["M1", "M2", "M3"])
@pytest.mark.parametrize("action_mode", ["hybrid", "discrete"])
def test_parallel_api_and_seed(scenario, action_mode):
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        parallel_api_test(parallel_env(scenario=scenario, action_mode=action_mode), num_cycles=1000)
        parallel_seed_test(lambda: parallel_env(scenario=scenario, action_mode=action_mode))
    assert [str(w.message) for w in caught] == []


def test_lazy_top_level_export_and_metadata():
    assert covermove.parallel_env is parallel_env
    env = covermove.parallel_env(scenario="M2")
    assert isinstance(env, RouteParallelEnv)
    assert env.metadata["name"] == "covermove_route_v0"
    assert env.metadata["is_parallelizable"] is True
    assert env.metadata["render_modes"] == ["rgb_array"]


def test_spaces():
    env = parallel_env(scenario="M2", action_mode="hybrid")
    assert env.possible_agents == ["robot_0", "robot_1", "robot_2"]
    space = env.action_space("robot_1")
    assert space["speed"] == spaces.Box(0.0, 3.0, (1,), np.float32) and space["guard"] == spaces.Discrete(2)
    assert env.observation_space("robot_0").shape == (5 * 71 + 3,)  # the team's codes, then the robot index
    assert env.state_space.shape == (5 * 71,)
    env = parallel_env(scenario="M3", n_robots=4, action_mode="discrete", encoding="scalar")
    assert env.action_space("robot_3") == spaces.MultiDiscrete([4, 3])
    assert env.observation_space("robot_3") == spaces.Box(0.0, 1.0, (7 + 4,), np.float32)
    assert parallel_env(scenario="M2", robot_index=False).observation_space("robot_0").shape == (5 * 71,)
    with pytest.raises(ValueError, match="unknown action_mode"):
        parallel_env(action_mode="joint")
    with pytest.raises(ValueError, match="unknown agent_view 'mine'"):
        parallel_env(agent_view="mine")
    with pytest.raises(ValueError, match="robot_index must be True or False"):
        parallel_env(robot_index="yes")


def assert_agent_views(observations, team, n, m):
    """Robot i observes its own code, its teammates' in index order, the adversaries', then the one-hot e_i."""
    blocks = team.reshape(n + m, -1)
    for i in range(n):
        order = [i, *(k for k in range(n) if k != i), *range(n, n + m)]
        np.testing.assert_array_equal(observations[f"robot_{i}"], np.concatenate([*blocks[order], np.eye(n)[i]]))


def test_each_agent_knows_which_robot_it_is():
    """At the start every robot stands at 0: only the robot index tells the agents apart. The "team" view without
    the index is the centralised observation for every agent (the old, lockstep-prone view)."""
    env = parallel_env(scenario="M3", n_robots=3, action_mode="discrete", encoding="scalar")
    observations, _ = env.reset(seed=0)
    rows = np.array([observations[a] for a in env.possible_agents])
    assert len({row.tobytes() for row in rows}) == 3
    np.testing.assert_array_equal(rows[:, -3:], np.eye(3))
    observations, *_ = env.step({"robot_0": np.array([3, 0]), "robot_1": np.array([1, 1]), "robot_2": [0, 2]})
    s = env.state()[:3]  # positions over L: 3/50, 1/50, 0
    assert observations["robot_1"][:3].tolist() == [s[1], s[0], s[2]]
    assert observations["robot_2"][:3].tolist() == [s[2], s[0], s[1]]
    team = parallel_env(scenario="M3", n_robots=3, encoding="scalar", agent_view="team", robot_index=False)
    observations, _ = team.reset(seed=0)
    for agent in team.possible_agents:
        np.testing.assert_array_equal(observations[agent], team.state())
    indexed = parallel_env(scenario="M3", n_robots=3, encoding="scalar", agent_view="team")
    observations, _ = indexed.reset(seed=0)
    np.testing.assert_array_equal(observations["robot_2"], np.concatenate([indexed.state(), [0, 0, 1]]))


def test_team_reward_and_observation_match_the_gym_env():
    env = parallel_env(scenario="M2", action_mode="discrete")
    single = RouteEnv(scenario="M2", action_mode="discrete")
    observations, infos = env.reset(seed=11)
    z = infos["robot_0"]["adversary_positions"]
    single_obs, _ = single.reset(options={"adversary_positions": z})
    np.testing.assert_array_equal(env.state(), single_obs)
    assert_agent_views(observations, single_obs, n=3, m=2)
    rng = np.random.default_rng(11)
    for _ in range(10):
        joint = np.concatenate([rng.integers(0, 4, 3), rng.integers(0, 2, 3)])
        actions = {f"robot_{i}": np.array([joint[i], joint[3 + i]]) for i in range(3)}
        observations, rewards, *_ = env.step(actions)
        single_obs, single_reward, *_ = single.step(joint)
        assert set(rewards) == set(observations) == set(env.possible_agents)
        assert all(r == single_reward for r in rewards.values())
        np.testing.assert_array_equal(env.state(), single_obs)
        assert_agent_views(observations, single_obs, n=3, m=2)


def test_finished_robot_leaves_and_still_guards_at_the_end():
    """M3, 2 robots. Robot 0 runs to L = 50 (terminated on step 17, then removed); robot 1 waits at 12.

    At step 18 robot 1 at s = 12, speed 0, guards red: f_red(12) = 12·(1 − 10/12) = 2, f_green(12) = 8·(1 − 28/30)
    = 8/15, outside blue. The finished robot sits at 50, inside the closed zones of blue [26, 50] and green
    [10, 50]; at speed 0 it guards green best (α = 0.4). Risk = 0.4·2 + 0.4·8/15; time penalty 1.
    """
    env = parallel_env(scenario="M3", n_robots=2, action_mode="discrete")
    env.reset(seed=0)
    for step in range(1, 18):
        speed = 3 if step <= 4 else 0
        _, rewards, terminations, truncations, infos = env.step(
            {"robot_0": np.array([3, 0]), "robot_1": np.array([speed, 0])}
        )
        assert terminations == {"robot_0": step == 17, "robot_1": False}
        assert not any(truncations.values())
    assert env.agents == ["robot_1"]
    np.testing.assert_array_equal(infos["robot_1"]["robot_positions"], [50.0, 12.0])
    _, rewards, _, _, infos = env.step({"robot_1": np.array([0, 0])})
    assert set(rewards) == {"robot_1"}
    assert rewards["robot_1"] == pytest.approx(-(1 + 0.4 * 2 + 0.4 * 8 / 15))
    np.testing.assert_array_equal(infos["robot_1"]["guards"], [2, 0])


def test_finished_robot_outside_every_zone_guards_nothing():
    env = parallel_env(scenario="M1", n_robots=2, action_mode="discrete", adversary_positions=[25])
    env.reset(seed=0)
    for _ in range(17):
        env.step({agent: np.array([3 if agent == "robot_0" else 1, 0]) for agent in env.agents})
    assert env.agents == ["robot_1"]  # robot 1 is at 17, in the zone: f(17) = 4
    _, rewards, _, _, infos = env.step({"robot_1": np.array([0, 0])})
    assert rewards["robot_1"] == pytest.approx(-(1 + 0.4 * 4))
    np.testing.assert_array_equal(infos["robot_1"]["guards"], [-1, 0])


def test_all_agents_truncated_at_max_steps():
    env = parallel_env(scenario="M1", n_robots=2, action_mode="hybrid")
    env.reset(seed=0)
    idle = {"speed": np.zeros(1, np.float32), "guard": 0}
    for step in range(1, 101):
        _, rewards, terminations, truncations, _ = env.step({a: idle for a in env.agents})
        assert truncations == {"robot_0": step == 100, "robot_1": step == 100}
        assert not any(terminations.values()) and rewards["robot_0"] == -2.0
    assert env.agents == []
    assert env.step({}) == ({}, {}, {}, {}, {})


def test_missing_or_unknown_actions_and_nan():
    env = parallel_env(scenario="M1", n_robots=2, action_mode="hybrid")
    env.reset(seed=0)
    act = {"speed": np.ones(1, np.float32), "guard": 0}
    with pytest.raises(ValueError, match="no action for live agent 'robot_1'"):
        env.step({"robot_0": act})
    with pytest.raises(ValueError, match="unknown agent"):
        env.step({"robot_0": act, "robot_1": act, "robot_9": act})
    with pytest.raises(ValueError, match="finite"):
        env.step({"robot_0": act, "robot_1": {"speed": np.full(1, np.nan), "guard": 0}})


def test_reset_positions_move_adversaries_and_render():
    env = parallel_env(scenario="M1", n_robots=2, action_mode="discrete", render_mode="rgb_array")
    _, infos = env.reset(seed=0, options={"adversary_positions": [22]})
    np.testing.assert_array_equal(infos["robot_0"]["adversary_positions"], [22])
    env.move_adversaries([28])
    _, _, _, _, infos = env.step({a: np.array([3, 0]) for a in env.agents})
    np.testing.assert_array_equal(infos["robot_1"]["adversary_positions"], [28])
    pytest.importorskip("matplotlib")
    frame = env.render()
    assert frame.dtype == np.uint8 and frame.ndim == 3 and frame.shape[2] == 3
    env.close()


@pytest.mark.parametrize("action_mode", ["hybrid", "discrete"])
def test_infos_have_the_same_keys_at_reset_and_step(action_mode):
    """TorchRL's PettingZooWrapper (BenchMARL's path) builds its info spec from reset's infos: every key of a
    step's infos is there at reset, with no cost yet (0) and no guard (-1)."""
    env = parallel_env(scenario="M2", action_mode=action_mode)
    _, first = env.reset(seed=0)
    actions = {a: env.action_space(a).sample() for a in env.agents}
    _, _, _, _, infos = env.step(actions)
    keys = {"robot_positions", "adversary_positions", "risk", "time_penalty", "guards"}
    for agent in env.possible_agents:
        assert set(first[agent]) == set(infos[agent]) == keys
        assert first[agent]["risk"] == 0.0 and first[agent]["time_penalty"] == 0.0
        assert first[agent]["guards"].tolist() == [-1, -1, -1]
        for key in keys:
            assert np.shape(first[agent][key]) == np.shape(infos[agent][key]), key
    assert infos["robot_0"]["time_penalty"] == 3.0  # p = 1, three robots short of L


@pytest.mark.parametrize("encoding", ["weighted_hot", "relative", "scalar"])
def test_each_agent_sees_the_teams_code_with_its_own_robot_first(encoding):
    """Robot i's observation is the team's observation (docs/model.md §6.1) of the robots in the order i, then its
    teammates, followed by its one-hot index — in every encoding, the relative one's offsets included."""
    from covermove.route.encoding import encode

    env = parallel_env("M2", action_mode="discrete", encoding=encoding, adversary_positions=[22.0, 47.0])
    env.reset(seed=0)
    speeds = {"robot_0": [1, 0], "robot_1": [2, 1], "robot_2": [3, 0]}
    observations, *_ = env.step({agent: np.array(action) for agent, action in speeds.items()})
    robots, adversaries = np.array([1.0, 2.0, 3.0]), np.array([22.0, 47.0])
    for i in range(3):
        order = [i, *(k for k in range(3) if k != i)]
        expected = np.concatenate([encode(encoding, robots[order][None], adversaries[None], 70.0)[0], np.eye(3)[i]])
        np.testing.assert_array_equal(observations[f"robot_{i}"], expected.astype(np.float32))
