"""One transition rule in all three environments: whole episodes, finished robots included (docs/model.md §2.4)."""

from __future__ import annotations

import itertools

import gymnasium as gym
import numpy as np
import pytest

import covermove
from covermove.envs.route import RouteEnv, RouteVectorEnv
from covermove.route import cost
from covermove.route.scenario import load_scenario


def _random_actions(rng: np.random.Generator, n: int, m: int, steps: int, mode: str) -> list:
    """Random team actions; biased towards moving so that robots finish at different steps."""
    actions = []
    for _ in range(steps):
        if mode == "hybrid":
            speed = rng.choice([0.0, 1.0, 2.0, 3.0], size=n, p=[0.1, 0.2, 0.3, 0.4]) * rng.uniform(0.5, 1.0, size=n)
            actions.append({"speed": speed.astype(np.float32), "guard": rng.integers(0, m, size=n)})
        else:
            speed = rng.choice(4, size=n, p=[0.1, 0.2, 0.3, 0.4])
            actions.append(np.concatenate([speed, rng.integers(0, m, size=n)]))
    return actions


def _robot_action(action, i: int, mode: str):
    if mode == "hybrid":
        return {"speed": action["speed"][i : i + 1], "guard": int(action["guard"][i])}
    n = len(action) // 2
    return np.array([action[i], action[n + i]])


def _expected_step(scenario, positions, speeds, guards, z):
    """An independent statement of the rule: finished robots stand at L at speed 0 with the joint best guards
    given the others' guards, found by brute force over every guard assignment of the finished robots."""
    length = scenario.route_length
    finished = [k for k in range(len(positions)) if positions[k] >= length]
    speeds = np.where(positions >= length, 0.0, speeds)
    best = None
    for choice in itertools.product(range(-1, scenario.n_adversaries), repeat=len(finished)):
        g = np.array(guards, dtype=np.int64)
        g[finished] = choice
        out = cost.step(scenario, positions[None], speeds[None], np.asarray(z)[None], g[None])
        if best is None or out.cost[0] < best.cost[0] - 1e-12:
            best = out
    return best


@pytest.mark.parametrize("mode", ["discrete", "hybrid"])
@pytest.mark.parametrize(("preset", "robots"), [("M1", 3), ("M2", 3), ("M3", 2), ("M3", 3)])
def test_single_vector_and_pettingzoo_agree_over_whole_episodes(preset, robots, mode):
    """The same actions give the same rewards, positions and episode ends in all three environments."""
    scenario = load_scenario(preset, n_robots=robots)
    rng = np.random.default_rng(7)
    batch = 3
    single = RouteEnv(scenario, action_mode=mode)
    vector = RouteVectorEnv(batch, scenario, action_mode=mode)
    parallel = covermove.parallel_env(scenario, action_mode=mode)
    n, m = scenario.n_robots, scenario.n_adversaries
    placements = [[float(rng.choice(a.positions)) for a in scenario.adversaries] for _ in range(batch)]
    episodes = [_random_actions(rng, n, m, scenario.max_steps, mode) for _ in range(batch)]
    vector.reset(seed=0, options={"adversary_positions": np.array(placements)})
    expected_rewards: list[list[float]] = []
    finished_seen = 0
    for b in range(batch):
        single.reset(options={"adversary_positions": placements[b]})
        parallel.reset(options={"adversary_positions": placements[b]})
        rewards_single = []
        for t, action in enumerate(episodes[b]):
            before = single.unwrapped.robot_positions
            done = before >= scenario.route_length
            finished_seen += int(done.any() and not done.all())
            _, reward, terminated, truncated, info = single.step(action)
            speeds, guards = single.unwrapped.core.decode(action)
            expected = _expected_step(scenario, before, speeds, guards, placements[b])
            assert reward == pytest.approx(-expected.cost[0], abs=1e-12), (b, t)
            np.testing.assert_array_equal(info["robot_positions"], expected.next_positions[0])
            live = list(parallel.agents)
            _, rewards, *_ = parallel.step(
                {agent: _robot_action(action, int(agent.split("_")[1]), mode) for agent in live}
            )
            assert all(r == reward for r in rewards.values()), (b, t, rewards, reward)
            np.testing.assert_array_equal(parallel.unwrapped._positions, info["robot_positions"])
            rewards_single.append(reward)
            if terminated or truncated:
                assert not parallel.agents
                break
        expected_rewards.append(rewards_single)
    assert finished_seen > 0, "no step had a finished robot beside a live one"
    # The vector env: the same episodes side by side; after its episode a row's steps are not compared.
    vector_done = np.zeros(batch, dtype=bool)
    steps = max(len(r) for r in expected_rewards)
    got: list[list[float]] = [[] for _ in range(batch)]
    for t in range(steps):
        rows = [episodes[b][min(t, len(episodes[b]) - 1)] for b in range(batch)]
        if mode == "hybrid":
            action = {"speed": np.stack([r["speed"] for r in rows]), "guard": np.stack([r["guard"] for r in rows])}
        else:
            action = np.stack(rows)
        reset_only = vector.autoreset_mask
        _, rewards, terminated, truncated, info = vector.step(action)
        np.testing.assert_array_equal(info["reset_only"], reset_only)
        for b in range(batch):
            if not vector_done[b] and not reset_only[b]:
                got[b].append(float(rewards[b]))
        vector_done |= terminated | truncated
    for b in range(batch):
        assert got[b] == pytest.approx(expected_rewards[b], abs=1e-12), b


def test_finished_robot_action_is_ignored_in_the_gymnasium_env():
    """A finished robot's speed and guard change nothing: it guards at L with α = 1 − β (M3: L in two zones)."""
    env = gym.make("covermove/Route-v0", scenario="M3", n_robots=2, action_mode="hybrid")
    env.reset(seed=0)
    core = env.unwrapped
    core._positions = np.array([50.0, 40.0])  # robot 0 finished, robot 1 inside every zone
    rewards = set()
    for speed, guard in itertools.product([0.0, 1.5, 3.0], [0, 1, 2]):
        core._positions = np.array([50.0, 40.0])
        core._steps = 10
        _, reward, *_ = env.step({"speed": np.array([speed, 0.0], np.float32), "guard": np.array([guard, 2])})
        rewards.add(round(reward, 12))
    assert len(rewards) == 1
    # The finished robot takes the best of its end-zone targets given robot 1 guards green (index 2).
    expected = _expected_step(core.scenario, np.array([50.0, 40.0]), np.array([0.0, 0.0]), [0, 2], [22, 38, 40])
    assert rewards.pop() == pytest.approx(-expected.cost[0], abs=1e-12)


def test_autoreset_mask_marks_the_step_that_only_resets():
    """After an episode ends, ``autoreset_mask`` is set; that step's reward is 0 and ``info["reset_only"]`` says so."""
    envs = RouteVectorEnv(2, "M1", n_robots=1, action_mode="discrete", max_episode_steps=3)
    envs.reset(seed=0)
    assert not envs.autoreset_mask.any()
    for _ in range(3):
        _, _, terminated, truncated, _ = envs.step(np.array([[1, 0], [1, 0]]))
    assert truncated.all() and not terminated.any()
    assert envs.autoreset_mask.all()
    _, rewards, terminated, truncated, info = envs.step(np.array([[3, 0], [3, 0]]))
    assert info["reset_only"].all() and (rewards == 0).all()
    assert not envs.autoreset_mask.any()
    np.testing.assert_array_equal(info["robot_positions"], np.zeros((2, 1)))
