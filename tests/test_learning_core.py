"""The learner's pieces against independent expectations: GAE by hand, the hybrid distribution against
torch.distributions and numerical integration, the reshaped reward's potential property, the slot mapping."""

from __future__ import annotations

import math

import numpy as np
import pytest

torch = pytest.importorskip("torch")

from torch.distributions import AffineTransform, Beta, Categorical, TransformedDistribution  # noqa: E402

from covermove.learning.advantages import compute_gae  # noqa: E402
from covermove.learning.agent import Agent  # noqa: E402
from covermove.learning.distributions import BETA_EPS, TeamAction, TeamDistribution  # noqa: E402
from covermove.learning.shaping import shaped_reward  # noqa: E402
from covermove.learning.team import TeamInterface  # noqa: E402
from covermove.scenario import load_scenario  # noqa: E402

# --------------------------------------------------------------------------- GAE


def test_gae_matches_a_hand_computation_with_termination_and_truncation():
    """Three steps in two worlds: world 0 terminates at step 1; world 1 is truncated at step 1 (bootstraps)."""
    gamma, lam = 0.9, 0.5
    rewards = torch.tensor([[1.0, 2.0], [3.0, 4.0], [5.0, 6.0]])
    values = torch.tensor([[0.5, 1.0], [1.5, 2.0], [2.5, 3.0]])
    terminated = torch.tensor([[0.0, 0.0], [1.0, 0.0], [0.0, 0.0]])
    ended = torch.tensor([[0.0, 0.0], [1.0, 1.0], [0.0, 0.0]])
    next_value = torch.tensor([7.0, 8.0])
    adv, ret = compute_gae(rewards, values, terminated, ended, next_value, gamma, lam)
    # World 0. Step 2 (a new episode): δ = 5 + 0.9·7 − 2.5 = 8.8. Step 1 terminal: δ = 3 − 1.5 = 1.5, no flow.
    # Step 0: δ = 1 + 0.9·1.5 − 0.5 = 1.85; A = 1.85 + 0.45·1.5 = 2.525.
    # World 1. Step 2: δ = 6 + 0.9·8 − 3 = 10.2. Step 1 truncated: δ = 4 + 0.9·3.0 − 2 = 4.7 (bootstraps from the
    # state it reached, valued 3.0), no flow back. Step 0: δ = 2 + 0.9·2 − 1 = 2.8; A = 2.8 + 0.45·4.7 = 4.915.
    expected = torch.tensor([[2.525, 4.915], [1.5, 4.7], [8.8, 10.2]])
    torch.testing.assert_close(adv, expected)
    torch.testing.assert_close(ret, expected + values)


def test_gae_with_lambda_one_is_the_discounted_return_minus_the_value():
    """λ = 1, no episode end: A_t = Σ_k γ^k r_{t+k} + γ^{T−t} V_T − V_t."""
    gen = torch.Generator().manual_seed(0)
    rewards, values = torch.randn(6, 3, generator=gen), torch.randn(6, 3, generator=gen)
    next_value, zeros = torch.randn(3, generator=gen), torch.zeros(6, 3)
    adv, _ = compute_gae(rewards, values, zeros, zeros, next_value, 0.97, 1.0)
    for t in range(6):
        target = sum(0.97**k * rewards[t + k] for k in range(6 - t)) + 0.97 ** (6 - t) * next_value - values[t]
        torch.testing.assert_close(adv[t], target, atol=1e-5, rtol=1e-5)


# --------------------------------------------------------------------------- distributions


def _hybrid(batch: int = 5, n: int = 3, m: int = 2, vmax: float = 3.0) -> TeamDistribution:
    gen = torch.Generator().manual_seed(1)
    a = 1 + torch.rand(batch, n, generator=gen) * 4
    b = 1 + torch.rand(batch, n, generator=gen) * 4
    logits = torch.randn(batch, n, m, generator=gen)
    return TeamDistribution(Beta(a, b), Categorical(logits=logits), vmax)


def test_hybrid_log_prob_is_the_sum_of_the_scaled_beta_and_the_categoricals():
    """log p(v, g) = Σ_i [log p_{vmax·Beta}(v_i) + log p_cat(g_i)], checked with TransformedDistribution."""
    dist = _hybrid()
    torch.manual_seed(0)
    action = dist.sample()
    scaled = TransformedDistribution(dist.speed, [AffineTransform(0.0, dist.speed_span)])
    expected = scaled.log_prob(action.speed * dist.speed_span).sum(-1) + dist.guard.log_prob(action.guard).sum(-1)
    torch.testing.assert_close(dist.log_prob(action), expected)
    assert dist.log_prob(action).shape == (5,)
    # Each row's joint log-probability is its own: evaluating one row alone gives the same number.
    single = TeamDistribution(
        Beta(dist.speed.concentration1[2:3], dist.speed.concentration0[2:3]),
        Categorical(logits=dist.guard.logits[2:3]),
        dist.speed_span,
    )
    row = TeamAction(action.speed[2:3], action.guard[2:3])
    torch.testing.assert_close(single.log_prob(row), dist.log_prob(action)[2:3])


def test_hybrid_density_integrates_to_one_and_entropy_matches_numerical_integration():
    """∫ p(v) dv = 1 over [0, vmax] and −∫ p log p = the reported speed entropy (+ the categorical's)."""
    dist = _hybrid(batch=1, n=1, m=3, vmax=3.0)
    v = torch.linspace(1e-6, 3.0 - 1e-6, 200_001, dtype=torch.float64)
    a = dist.speed.concentration1.double().item()
    b = dist.speed.concentration0.double().item()
    beta = Beta(torch.tensor(a, dtype=torch.float64), torch.tensor(b, dtype=torch.float64))
    log_p = beta.log_prob(v / 3) - math.log(3)
    p = log_p.exp()
    assert torch.trapezoid(p, v).item() == pytest.approx(1.0, abs=1e-4)
    speed_entropy = -torch.trapezoid(p * log_p, v).item()
    guard_probs = dist.guard.probs[0, 0].double()
    guard_entropy = -(guard_probs * guard_probs.log()).sum().item()
    assert dist.entropy().item() == pytest.approx(speed_entropy + guard_entropy, abs=1e-3)
    speed_h, guard_h = dist.head_entropies()
    assert speed_h.item() == pytest.approx(speed_entropy, abs=1e-3)
    assert guard_h.item() == pytest.approx(guard_entropy, abs=1e-5)


def test_samples_stay_inside_the_open_interval_and_mode_is_the_beta_mode():
    """Stored samples are finite under log_prob; the deterministic action is (α−1)/(α+β−2) and the argmax guard."""
    a, b = torch.tensor([[1e-3 + 1, 30.0]]), torch.tensor([[40.0, 1.0 + 1e-3]])
    dist = TeamDistribution(Beta(a, b), Categorical(logits=torch.tensor([[[0.0, 2.0], [3.0, 0.0]]])), 3.0)
    for _ in range(20):
        sample = dist.sample()
        assert torch.all(sample.speed >= BETA_EPS) and torch.all(sample.speed <= 1 - BETA_EPS)
        assert torch.isfinite(dist.log_prob(sample)).all()
    mode = dist.mode()
    torch.testing.assert_close(mode.speed, ((a - 1) / (a + b - 2)).clamp(BETA_EPS, 1 - BETA_EPS))
    assert mode.guard.tolist() == [[1, 0]]


def test_discrete_heads_sum_log_probs_and_entropies():
    """D-PPO: categorical speeds and guards; the joint log-probability and entropy are sums over robots and heads."""
    agent = Agent(obs_dim=8, n_robots=2, n_adversaries=3, continuous=False, speed_levels=4, speed_span=3.0)
    obs = torch.rand(4, 8)
    action, log_prob, entropy, value, dist = agent.get_action_and_value(obs)
    assert action.speed.shape == (4, 2) and action.guard.shape == (4, 2) and value.shape == (4,)
    expected = dist.speed.log_prob(action.speed).sum(-1) + dist.guard.log_prob(action.guard).sum(-1)
    torch.testing.assert_close(log_prob, expected)
    torch.testing.assert_close(entropy, dist.speed.entropy().sum(-1) + dist.guard.entropy().sum(-1))
    _, again, _, _, _ = agent.get_action_and_value(obs, action)  # scoring the stored action gives the same number
    torch.testing.assert_close(again, log_prob)


# --------------------------------------------------------------------------- shaping


def test_shaping_is_potential_based():
    """Σ γ^t R̃_t − Σ γ^t R_t = scale·(γ^T·Φ(s_T) − Φ(s_0) + γ^(T−1)·q) with Φ(s) = c·Σ_i s_i: it depends only on
    the first and the last state (and the episode's length), so the optimal policy is unchanged."""
    rng = np.random.default_rng(3)
    gamma, q, c, scale = 0.995, 10.0, 0.2, 0.05
    for _ in range(20):
        steps, n = int(rng.integers(2, 30)), 3
        path = np.cumsum(np.vstack([np.zeros((1, n)), rng.uniform(0, 3, (steps, n))]), axis=0).clip(0, 50)
        costs = rng.uniform(0, 10, steps)
        terminated = np.zeros(steps)
        terminated[-1] = float(rng.integers(0, 2))
        shaped = shaped_reward(costs, path[:-1], path[1:], terminated, gamma, q, c, scale)
        discount = gamma ** np.arange(steps)
        difference = (discount * shaped).sum() - (discount * (-scale * costs)).sum()
        potential = c * path.sum(axis=1)
        expected = scale * (gamma**steps * potential[-1] - potential[0] + gamma ** (steps - 1) * q * terminated[-1])
        assert difference == pytest.approx(expected, rel=1e-10, abs=1e-10)


# --------------------------------------------------------------------------- the slot mapping


def test_sorted_slots_map_back_to_their_robots():
    """With sort_robots the network's slot k acts for the robot at rank k; the environment gets robot order."""
    scenario = load_scenario("M1")
    team = TeamInterface(scenario, continuous=False, encoding_name="weighted-hot", sort_robots=True)
    robots = np.array([[30.0, 3.0, 12.5], [0.0, 0.0, 7.0]])
    order = team.order(robots)
    assert order.tolist() == [[1, 2, 0], [0, 1, 2]]
    obs = team.observe(robots, np.array([[25.0], [25.0]]), order)
    blocks = obs.reshape(2, 4, 51)
    assert blocks[0, 0, 3] == 1 and blocks[0, 1, 12] == pytest.approx(0.5) and blocks[0, 2, 30] == 1
    action = TeamAction(torch.tensor([[1, 2, 3], [0, 1, 2]]), torch.tensor([[0, 0, 0], [0, 0, 0]]))
    env_action = team.env_action(action, order)
    # Row 0: slot 0 (robot 1) speed 1, slot 1 (robot 2) speed 2, slot 2 (robot 0) speed 3.
    assert env_action[0].tolist() == [3, 1, 2, 0, 0, 0]
    assert env_action[1].tolist() == [0, 1, 2, 0, 0, 0]
    assert team.obs_dim == 4 * 51


def test_hppo_speed_margin_reaches_standing_still_and_full_speed():
    """With a margin the Beta's span is wider than [0, vmax] and the clipped ends are reachable exactly."""
    scenario = load_scenario("M1")
    team = TeamInterface(scenario, continuous=True, encoding_name="weighted-hot", sort_robots=False, speed_margin=0.1)
    assert team.speed_span == pytest.approx(3.6)
    order = team.order(np.zeros((1, 3)))
    action = TeamAction(torch.tensor([[0.05, 0.5, 0.95]]), torch.zeros((1, 3), dtype=torch.long))
    speeds = team.env_action(action, order)["speed"][0]
    assert speeds.tolist() == pytest.approx([0.0, 1.5, 3.0])
