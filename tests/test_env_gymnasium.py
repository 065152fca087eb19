"""The Gymnasium environments: API conformance, spaces, hand-computed rewards, seeding, vector env, rendering."""

from __future__ import annotations

import sys
import warnings

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env
from gymnasium.vector import AutoresetMode

import covermove  # registers covermove/Route-v0
from covermove.envs.route import RouteEnv, RouteVectorEnv
from covermove.errors import CovermoveError, PlanError, ScenarioError
from covermove.route.scenario import load_scenario

ENV_ID = "covermove/Route-v0"
# Gymnasium recommends a [0, 1] or [-1, 1] Box; the speed Box is [0, vmax] by design (the model's units).
BOX_ADVICE = "recommend using a symmetric and normalized space"


def make(**kwargs) -> RouteEnv:
    return gym.make(ENV_ID, **kwargs).unwrapped


def hybrid(speeds, guards) -> dict:
    return {"speed": np.asarray(speeds, dtype=np.float32), "guard": np.asarray(guards, dtype=np.int64)}


def messages(caught) -> list[str]:
    return [str(w.message) for w in caught]


# --------------------------------------------------------------------------- API conformance and spaces


@pytest.mark.parametrize("action_mode", ["hybrid", "discrete"])
@pytest.mark.parametrize("encoding", ["weighted_hot", "scalar"])
def test_check_env(action_mode, encoding):
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        env = gym.make(ENV_ID, scenario="M2", action_mode=action_mode, encoding=encoding)
        check_env(env.unwrapped)
        check_env(env)
    expected = [BOX_ADVICE] if action_mode == "hybrid" else []
    expected.append("is different from the unwrapped version")  # check_env on the wrapped env says so
    unexpected = [m for m in messages(caught) if not any(e in m for e in expected)]
    assert unexpected == []
    env.close()


def test_spaces_m2():
    env = make(scenario="M2", action_mode="hybrid")
    assert env.observation_space.shape == ((3 + 2) * 71,)
    assert env.observation_space.dtype == np.float32
    assert env.action_space["speed"] == gym.spaces.Box(0.0, 3.0, (3,), np.float32)
    assert env.action_space["guard"] == gym.spaces.MultiDiscrete([2, 2, 2])
    env = make(scenario="M2", action_mode="discrete", encoding="scalar", n_robots=4)
    assert env.action_space == gym.spaces.MultiDiscrete([4, 4, 4, 4, 2, 2, 2, 2])
    assert env.observation_space == gym.spaces.Box(0.0, 1.0, (6,), np.float32)


def test_reverse_speeds_widen_the_spaces():
    scenario = load_scenario("M1").with_overrides(allow_reverse=True)
    env = make(scenario=scenario, n_robots=2, action_mode="hybrid")
    assert env.action_space["speed"] == gym.spaces.Box(-3.0, 3.0, (2,), np.float32)
    env = make(scenario=scenario, n_robots=2, action_mode="discrete", adversary_positions=[25])
    assert env.action_space == gym.spaces.MultiDiscrete([7, 7, 1, 1])
    env.reset(seed=0)
    _, _, _, _, info = env.step([6, 0, 0, 0])  # index 6 = speed +3, index 0 = speed −3 (clipped at 0)
    np.testing.assert_array_equal(info["robot_positions"], [3.0, 0.0])


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"action_mode": "continuous"}, "unknown action_mode 'continuous'"),
        ({"encoding": "onehot"}, "unknown encoding 'onehot'"),
        ({"render_mode": "human"}, "unknown render_mode 'human'"),
    ],
)
def test_bad_arguments(kwargs, message):
    with pytest.raises(ValueError, match=message):
        RouteEnv(scenario="M1", **kwargs)


def test_discrete_needs_integer_max_speed():
    scenario = load_scenario("M1").with_overrides(max_speed=2.5)
    with pytest.raises(ValueError, match="integer max_speed"):
        RouteEnv(scenario=scenario, action_mode="discrete")
    RouteEnv(scenario=scenario, action_mode="hybrid")  # fine with continuous speeds


def test_scenario_from_toml_path(tmp_path):
    from covermove.route.scenario import save_scenario

    path = tmp_path / "mine.toml"
    save_scenario(load_scenario("M1").with_overrides(route_length=60), path)
    env = make(scenario=str(path), n_robots=2)
    assert env.observation_space.shape == (3 * 61,)


# --------------------------------------------------------------------------- observations


def test_weighted_hot_observation_decodes_to_positions():
    env = make(scenario="M2", action_mode="hybrid", adversary_positions=[23, 47])
    env.reset(seed=0)
    obs, *_ = env.step(hybrid([1.5, 3.0, 0.25], [0, 1, 0]))
    blocks = obs.reshape(5, 71)
    cells = np.arange(71)
    np.testing.assert_allclose(blocks.sum(axis=1), 1.0, rtol=1e-6)
    np.testing.assert_allclose(blocks @ cells, [1.5, 3.0, 0.25, 23.0, 47.0], rtol=1e-6)
    np.testing.assert_array_equal(blocks.argmax(axis=1), [1, 3, 0, 23, 47])  # 1.5 ties 1 and 2: first wins
    assert blocks[0, 1] == pytest.approx(0.5) and blocks[0, 2] == pytest.approx(0.5)
    assert blocks[2, 0] == pytest.approx(0.75) and blocks[2, 1] == pytest.approx(0.25)


def test_scalar_observation():
    env = make(scenario="M1", n_robots=2, action_mode="discrete", encoding="scalar", adversary_positions=[25])
    obs, _ = env.reset(seed=0)
    np.testing.assert_allclose(obs, [0.0, 0.0, 0.5])
    obs, *_ = env.step([3, 1, 0, 0])
    np.testing.assert_allclose(obs, [3 / 50, 1 / 50, 25 / 50], rtol=1e-6)


# --------------------------------------------------------------------------- rewards


def test_hand_computed_rewards_m1():
    """M1, 2 robots, adversary at 25 (zone [13, 37], f(s) = 12 − |s − 25|), β = 0.6, vmax = 3."""
    env = make(scenario="M1", n_robots=2, action_mode="hybrid", adversary_positions=[25])
    env.reset(seed=0)
    for _ in range(4):  # 3, 6, 9, 12: outside the zone, only the time penalty of two robots
        _, reward, terminated, truncated, info = env.step(hybrid([3, 3], [0, 0]))
        assert reward == -2.0 and info["risk"] == 0.0 and info["time_penalty"] == 2.0
        np.testing.assert_array_equal(info["guards"], [-1, -1])  # out of the zone: no guard counts
        assert not terminated and not truncated
    # -> 15 and 13. f(15) = 2, f(13) = 0 (closed zone edge). Robot 1 guards at speed 1: α = 1 − 0.6·2/3 = 0.6;
    # robot 0 guards at full speed: α = 1. Risk = 0.6·(2 + 0) = 1.2.
    _, reward, _, _, info = env.step(hybrid([3, 1], [0, 0]))
    np.testing.assert_array_equal(info["robot_positions"], [15.0, 13.0])
    np.testing.assert_array_equal(info["guards"], [0, 0])
    assert info["risk"] == pytest.approx(1.2)
    assert reward == pytest.approx(-3.2)
    # -> 18 and 13. f(18) = 5; robot 1 waits (α = 0.4): risk 0.4·5 = 2.
    _, reward, _, _, info = env.step(hybrid([3, 0], [0, 0]))
    assert info["risk"] == pytest.approx(2.0)
    assert reward == pytest.approx(-4.0)


def test_reward_is_minus_the_spec_cost(spec):
    """A random rollout against the docs/model.md §1 oracle of the test suite (independent of covermove.route.cost)."""
    params = {
        "route_length": 70,
        "max_speed": 3.0,
        "time_penalty": 1.0,
        "guard_strength": 0.6,
        "adversaries": [{"left": 15, "right": 15, "peak": 15}, {"left": 15, "right": 15, "peak": 15}],
    }
    env = make(scenario="M2", n_robots=3, action_mode="hybrid")
    _, info = env.reset(seed=3)
    z = list(info["adversary_positions"])
    rng = np.random.default_rng(3)
    s = [0.0, 0.0, 0.0]
    for _ in range(30):
        speeds = rng.uniform(0, 3, 3).astype(np.float32)
        guards = rng.integers(0, 2, 3)
        _, reward, terminated, _, info = env.step(hybrid(speeds, guards))
        s, risk, time_penalty = spec.step(params, s, [float(v) for v in speeds], z, list(guards))
        # covermove.route.cost rounds positions to 9 decimals after each move (floating-point noise only).
        np.testing.assert_allclose(info["robot_positions"], s, rtol=0, atol=1e-9)
        s = [round(x, 9) for x in s]
        assert reward == pytest.approx(-(risk + time_penalty), rel=1e-9, abs=1e-9)
        if terminated:
            break


def test_termination_and_truncation():
    env = make(scenario="M1", n_robots=2, action_mode="discrete", adversary_positions=[25])
    env.reset(seed=0)
    for step in range(1, 18):  # 17 full-speed steps reach 51 -> clipped to 50
        _, _, terminated, truncated, info = env.step([3, 3, 0, 0])
        assert terminated == (step == 17) and not truncated
    np.testing.assert_array_equal(info["robot_positions"], [50.0, 50.0])
    assert info["time_penalty"] == 0.0

    env.reset(seed=0)
    for step in range(1, 101):
        _, reward, terminated, truncated, _ = env.step([0, 0, 0, 0])
        assert reward == -2.0 and not terminated and truncated == (step == 100)


def test_one_robot_finished_pays_no_time_penalty():
    env = make(scenario="M1", n_robots=2, action_mode="discrete", adversary_positions=[25])
    env.reset(seed=0)
    for _ in range(17):
        _, reward, terminated, _, info = env.step([3, 0, 0, 0])
    assert not terminated
    np.testing.assert_array_equal(info["robot_positions"], [50.0, 0.0])
    assert reward == -1.0 and info["time_penalty"] == 1.0


# --------------------------------------------------------------------------- speeds


def test_out_of_range_speeds_are_clipped():
    env = make(scenario="M1", n_robots=3, action_mode="hybrid", adversary_positions=[25])
    env.reset(seed=0)
    _, reward, _, _, info = env.step(hybrid([7.0, -2.0, 1.0], [0, 0, 0]))
    np.testing.assert_array_equal(info["robot_positions"], [3.0, 0.0, 1.0])
    assert reward == -3.0
    env = make(scenario="M1", n_robots=2, action_mode="discrete", adversary_positions=[25])
    env.reset(seed=0)
    _, _, _, _, info = env.step([9, 2, 0, 0])  # speed index 9 > vmax: clipped to 3
    np.testing.assert_array_equal(info["robot_positions"], [3.0, 2.0])


def test_nan_speed_raises():
    env = make(scenario="M1", n_robots=2, action_mode="hybrid")
    env.reset(seed=0)
    with pytest.raises(ValueError, match="NaN"):
        env.step(hybrid([np.nan, 1.0], [0, 0]))


def test_malformed_actions_raise():
    env = make(scenario="M1", n_robots=2, action_mode="discrete")
    env.reset(seed=0)
    with pytest.raises(ValueError, match="shape"):
        env.step([1, 2, 3])
    with pytest.raises(PlanError, match="guards"):
        env.step([1, 1, 0, 5])  # guard 5 of one adversary
    env = make(scenario="M1", n_robots=2, action_mode="hybrid")
    env.reset(seed=0)
    with pytest.raises(ValueError, match="'speed' and 'guard'"):
        env.step([1.0, 1.0])


# --------------------------------------------------------------------------- seeding and adversary positions


def test_same_seed_same_episode():
    a, b = make(scenario="M2", action_mode="discrete"), make(scenario="M2", action_mode="discrete")
    for seed in range(5):
        obs_a, info_a = a.reset(seed=seed)
        obs_b, info_b = b.reset(seed=seed)
        np.testing.assert_array_equal(obs_a, obs_b)
        np.testing.assert_array_equal(info_a["adversary_positions"], info_b["adversary_positions"])
        action = a.action_space.sample()
        step_a, step_b = a.step(action), b.step(action)
        np.testing.assert_array_equal(step_a[0], step_b[0])
        assert step_a[1] == step_b[1]


def test_positions_are_drawn_uniformly_from_each_set():
    env = make(scenario="M2", action_mode="discrete")
    env.reset(seed=123)
    drawn = np.array([env.reset()[1]["adversary_positions"] for _ in range(600)])
    assert set(drawn[:, 0]) == set(range(20, 26)) and set(drawn[:, 1]) == set(range(45, 51))
    counts = np.unique(drawn[:, 0], return_counts=True)[1]
    assert counts.min() > 600 / 6 * 0.6  # every position shows up at a roughly uniform rate
    assert not np.array_equal(drawn[:, 0], drawn[:, 1] - 25)  # the two adversaries are drawn independently


def test_fixed_positions_and_reset_options():
    env = make(scenario="M2", action_mode="discrete", adversary_positions=[22, 48])
    for seed in range(4):
        np.testing.assert_array_equal(env.reset(seed=seed)[1]["adversary_positions"], [22, 48])
    _, info = env.reset(options={"adversary_positions": [21, 50]})
    np.testing.assert_array_equal(info["adversary_positions"], [21, 50])
    np.testing.assert_array_equal(env.reset()[1]["adversary_positions"], [22, 48])  # only for that episode
    with pytest.raises(ScenarioError, match="outside the route"):
        env.reset(options={"adversary_positions": [5, 48]})  # zone [-10, 20]
    with pytest.raises(ScenarioError, match="expected 2"):
        env.reset(options={"adversary_positions": [22]})
    with pytest.raises(ScenarioError):
        RouteEnv(scenario="M2", adversary_positions=[22, 60])


def test_move_adversaries_takes_effect_on_the_next_step():
    env = make(scenario="M1", n_robots=2, action_mode="discrete", adversary_positions=[25])
    env.reset(seed=0)
    for _ in range(4):
        env.step([3, 3, 0, 0])  # at 12, 12
    env.move_adversaries([20])  # zone [8, 32]: f(15) = 12 − 5 = 7 for both; full speed guards nothing (α = 1)
    obs, reward, _, _, info = env.step([3, 3, 0, 0])
    assert reward == pytest.approx(-(2 + 14))
    np.testing.assert_array_equal(info["adversary_positions"], [20])
    assert obs.reshape(3, 51)[2].argmax() == 20
    with pytest.raises(ScenarioError):
        env.move_adversaries([45])  # zone [33, 57] leaves the route


# --------------------------------------------------------------------------- vector environment


def test_make_vec_builds_the_native_vector_env():
    envs = gym.make_vec(ENV_ID, num_envs=16, vectorization_mode="vector_entry_point", scenario="M2")
    assert isinstance(envs.unwrapped, RouteVectorEnv)
    assert envs.metadata["autoreset_mode"] == AutoresetMode.NEXT_STEP
    single = make(scenario="M2")
    assert envs.single_observation_space == single.observation_space
    assert envs.single_action_space == single.action_space
    assert envs.observation_space.shape == (16, 5 * 71)
    assert envs.action_space["speed"].shape == (16, 3)
    obs, info = envs.reset(seed=0)
    assert obs.shape == (16, 355) and obs.dtype == np.float32 and obs in envs.observation_space
    assert info["robot_positions"].shape == (16, 3) and info["adversary_positions"].shape == (16, 2)
    obs, rewards, terminated, truncated, info = envs.step(envs.action_space.sample())
    assert rewards.shape == terminated.shape == truncated.shape == (16,)
    assert info["risk"].shape == info["time_penalty"].shape == (16,)
    np.testing.assert_allclose(rewards, -(info["risk"] + info["time_penalty"]))
    envs.close()


@pytest.mark.parametrize(("scenario", "action_mode"), [("M1", "discrete"), ("M2", "hybrid"), ("M3", "discrete")])
def test_vector_env_equals_single_envs_with_autoreset(scenario, action_mode):
    """Same adversary positions and actions: the same observations, rewards and episode ends, across resets."""
    b = 6
    envs = RouteVectorEnv(b, scenario=scenario, n_robots=2, action_mode=action_mode)
    singles = [RouteEnv(scenario=scenario, n_robots=2, action_mode=action_mode) for _ in range(b)]
    obs, info = envs.reset(seed=7)
    for i, env in enumerate(singles):
        single_obs, _ = env.reset(options={"adversary_positions": info["adversary_positions"][i]})
        np.testing.assert_array_equal(obs[i], single_obs)
    envs.action_space.seed(7)
    rng = np.random.default_rng(7)
    ended = np.zeros(b, dtype=bool)
    resets = 0
    for _ in range(150):
        actions = envs.action_space.sample()
        if action_mode == "discrete":  # mostly fast, so that episodes end and autoreset is exercised
            actions[:, :2] = np.where(rng.random((b, 2)) < 0.8, 3, actions[:, :2])
        obs, rewards, terminated, truncated, info = envs.step(actions)
        for i, env in enumerate(singles):
            if ended[i]:
                resets += 1
                single_obs, _ = env.reset(options={"adversary_positions": info["adversary_positions"][i]})
                single = (single_obs, 0.0, False, False)
            else:
                action = actions[i] if action_mode == "discrete" else {k: v[i] for k, v in actions.items()}
                single = env.step(action)[:4]
            np.testing.assert_array_equal(obs[i], single[0])
            assert rewards[i] == single[1]
            assert (terminated[i], truncated[i]) == single[2:4]
            np.testing.assert_array_equal(info["robot_positions"][i], env.robot_positions)
        ended = terminated | truncated
    assert resets >= b  # every sub-environment went through at least one autoreset


def test_vector_env_reset_options_and_move_adversaries():
    envs = RouteVectorEnv(4, scenario="M2", action_mode="discrete")
    _, info = envs.reset(seed=0, options={"adversary_positions": [21, 49]})
    np.testing.assert_array_equal(info["adversary_positions"], [[21, 49]] * 4)
    per_env = [[20, 45], [21, 46], [22, 47], [23, 48]]
    _, info = envs.reset(options={"adversary_positions": per_env})
    np.testing.assert_array_equal(info["adversary_positions"], per_env)
    envs.step(np.array([[3, 3, 3, 0, 0, 0]] * 4))
    _, info = envs.reset(options={"reset_mask": np.array([True, False, True, False]), "adversary_positions": [25, 50]})
    np.testing.assert_array_equal(info["adversary_positions"], [[25, 50], [21, 46], [25, 50], [23, 48]])
    np.testing.assert_array_equal(info["robot_positions"][:, 0], [0, 3, 0, 3])
    envs.move_adversaries([24, 45], mask=np.array([False, True, False, False]))
    assert envs.adversary_positions[1].tolist() == [24, 45]
    with pytest.raises(ScenarioError):
        envs.move_adversaries([[24, 45]] * 3 + [[0, 45]])
    with pytest.raises(ValueError, match="NaN"):
        RouteVectorEnv(2, scenario="M1").step({"speed": np.full((2, 3), np.nan), "guard": np.zeros((2, 3), int)})


def test_vector_env_place_robots_moves_only_the_masked_worlds():
    envs = RouteVectorEnv(3, scenario="M1", action_mode="discrete", adversary_positions=[25])  # zone [13, 37]
    envs.reset(seed=0)
    envs.place_robots([11, 0, 0], mask=np.array([False, True, False]))
    np.testing.assert_array_equal(envs.robot_positions, [[0, 0, 0], [11, 0, 0], [0, 0, 0]])
    # Robot 1 of world 1 moves to 14 at full speed (no guard): f(14) = 12 − 11 = 1, plus 3 robots' time.
    _, reward, _, _, info = envs.step(np.array([[3, 0, 0, 0, 0, 0]] * 3))
    np.testing.assert_allclose(reward, [-3, -4, -3])
    np.testing.assert_array_equal(info["robot_positions"][:, 0], [3, 14, 3])
    envs.place_robots([[1, 2, 3], [4, 5, 6], [7, 8, 50]])
    np.testing.assert_array_equal(envs.robot_positions[2], [7, 8, 50])
    for bad in ([0, 0, 51], [0, 0, -1], [0, np.nan, 0], [0, 0], "x"):
        with pytest.raises(CovermoveError, match="robot positions"):
            envs.place_robots(bad)
    with pytest.raises(CovermoveError, match="mask"):
        envs.place_robots([0, 0, 0], mask=[True, False])


def test_vector_env_seeding_and_unknown_kwargs():
    a, b = RouteVectorEnv(32, scenario="M2"), RouteVectorEnv(32, scenario="M2")
    np.testing.assert_array_equal(a.reset(seed=5)[0], b.reset(seed=5)[0])
    positions = a.reset(seed=5)[1]["adversary_positions"]
    assert len({tuple(row) for row in positions}) > 1  # drawn per sub-environment
    with pytest.raises(TypeError, match="unexpected keyword"):
        RouteVectorEnv(2, scenario="M2", colour="red")


def test_vector_env_max_episode_steps_shortens_the_horizon():
    envs = gym.make_vec(ENV_ID, num_envs=2, scenario="M1", action_mode="discrete", max_episode_steps=3)
    envs.reset(seed=0)
    idle = np.zeros((2, 6), dtype=np.int64)
    assert [bool(envs.step(idle)[3].all()) for _ in range(4)] == [False, False, True, False]  # 4th: autoreset


# --------------------------------------------------------------------------- rendering


def test_render_rgb_array():
    pytest.importorskip("matplotlib")
    env = make(scenario="M3", n_robots=3, action_mode="discrete", render_mode="rgb_array")
    env.reset(seed=0)
    first = env.render()
    for _ in range(5):
        env.step([3, 2, 0, 0, 1, 2])
    frame = env.render()
    assert frame.dtype == np.uint8 and frame.ndim == 3 and frame.shape[2] == 3
    assert frame.shape == first.shape and frame.shape[0] > 100 and frame.shape[1] > 300
    background = np.all(frame == 255, axis=-1)
    assert 0.05 < 1 - background.mean() < 0.9  # something drawn, not a solid fill
    assert not np.array_equal(first, frame)  # robots moved, title changed
    env.close()


def test_render_without_matplotlib_says_install_it(monkeypatch):
    env = make(scenario="M1", render_mode="rgb_array")
    env.reset(seed=0)
    monkeypatch.setitem(sys.modules, "matplotlib", None)
    with pytest.raises(gym.error.DependencyNotInstalled, match="install matplotlib"):
        env.render()


def test_render_without_mode_returns_none():
    env = make(scenario="M1")
    env.reset(seed=0)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        assert env.render() is None


def test_vector_env_render():
    pytest.importorskip("matplotlib")
    envs = RouteVectorEnv(2, scenario="M1", action_mode="discrete", render_mode="rgb_array")
    envs.reset(seed=0)
    envs.step(envs.action_space.sample())
    frames = envs.render()
    assert len(frames) == 2 and frames[0].ndim == 3 and frames[0].dtype == np.uint8
    envs.close()


@pytest.mark.parametrize("action_mode", ["hybrid", "discrete"])
def test_info_has_the_same_keys_at_reset_and_step(action_mode):
    """Wrappers build their specs from reset's info (TorchRL, BenchMARL): reset's info has every key a step's has,
    with no cost yet (0) and no guard (-1)."""
    env = RouteEnv("M2", action_mode=action_mode)
    _, first = env.reset(seed=1)
    _, _, _, _, info = env.step(env.action_space.sample())
    assert set(first) == set(info) == {"robot_positions", "adversary_positions", "risk", "time_penalty", "guards"}
    assert first["risk"] == 0.0 and first["time_penalty"] == 0.0 and first["guards"].tolist() == [-1, -1, -1]
    assert info["time_penalty"] == 3.0  # M2: p = 1, three robots short of L after the first step
    for key in first:
        assert np.shape(first[key]) == np.shape(info[key]), key

    vector = RouteVectorEnv(4, "M2", action_mode=action_mode)
    _, first = vector.reset(seed=1)
    _, _, _, _, info = vector.step(vector.action_space.sample())
    assert set(first) == set(info) == {"robot_positions", "adversary_positions", "risk", "time_penalty", "reset_only"}
    assert first["risk"].tolist() == first["time_penalty"].tolist() == [0.0] * 4
    assert first["reset_only"].dtype == bool and not first["reset_only"].any()
    for key in first:
        assert np.shape(first[key]) == np.shape(info[key]) and first[key].dtype == info[key].dtype, key


def test_environment_inputs_are_clean_errors():
    """Vector sizes, horizons, masks, reset options and out-of-range PettingZoo guards."""
    for bad in ("abc", None, 1.5, True, 0, 10**30):
        with pytest.raises(CovermoveError, match="num_envs"):
            RouteVectorEnv(bad, "M1")
    for bad in (0, -5, "x"):
        with pytest.raises(CovermoveError, match="max_episode_steps"):
            RouteVectorEnv(2, "M1", max_episode_steps=bad)
    envs = RouteVectorEnv(2, "M1")
    envs.reset(seed=0)
    for mask in ([True], "abc", np.array([1, 0])):
        with pytest.raises(CovermoveError, match="mask"):
            envs.move_adversaries([25], mask=mask)
    env = RouteEnv("M1")
    with pytest.raises(CovermoveError, match="dict"):
        env.reset(options=[1, 2])
    with pytest.raises(CovermoveError, match="adversary_positions"):
        env.reset(options={"positions": [25]})
    pz = covermove.parallel_env("M1", n_robots=1)
    pz.reset(seed=0)
    with pytest.raises(CovermoveError, match="guard"):
        pz.step({"robot_0": {"speed": np.array([1.0], np.float32), "guard": 1e300}})
    discrete = RouteEnv("M1", action_mode="discrete")
    discrete.reset(seed=0)
    with pytest.raises(CovermoveError, match="integers"):
        discrete.step(np.array([1.5, 1, 1, 0, 0, 0]))


def test_reset_only_rows_ignore_their_actions_in_discrete_mode():
    """The step after an episode ends only resets: even an invalid action in that row is ignored."""
    envs = RouteVectorEnv(2, "M1", n_robots=1, action_mode="discrete", max_episode_steps=1)
    envs.reset(seed=0)
    envs.step(np.array([[1, 0], [1, 0]]))
    assert envs.autoreset_mask.all()
    _, rewards, *_ = envs.step(np.array([[1, 7], [1, 0]]))
    assert (rewards == 0).all()
