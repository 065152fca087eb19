"""Stable-Baselines3 smoke test: PPO trains on the discrete-action environment and predicts valid actions."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import covermove  # noqa: F401  (registers covermove/Route-v0)

stable_baselines3 = pytest.importorskip("stable_baselines3")


def test_ppo_learns_a_few_steps_and_predicts_valid_actions():
    env = gym.make("covermove/Route-v0", scenario="M1", action_mode="discrete")
    model = stable_baselines3.PPO("MlpPolicy", env, n_steps=64, batch_size=64, seed=0, device="cpu")
    model.learn(128)
    obs, _ = env.reset(seed=0)
    for _ in range(3):
        action, _ = model.predict(obs, deterministic=True)
        assert env.action_space.contains(np.asarray(action, dtype=np.int64))
        obs, reward, *_ = env.step(action)
        assert np.isfinite(reward)
    env.close()
