"""The learner's pieces against independent expectations: GAE by hand, the hybrid distribution against
torch.distributions and numerical integration, the reshaped reward's potential property, the slot mapping."""

from __future__ import annotations

import copy
import math

import numpy as np
import pytest

torch = pytest.importorskip("torch")

from torch.distributions import AffineTransform, Beta, Categorical, TransformedDistribution  # noqa: E402

from covermove.learning import agent as agent_module  # noqa: E402
from covermove.learning.advantages import compute_gae  # noqa: E402
from covermove.learning.agent import (  # noqa: E402
    Agent,
    WeightedGather,
    stack_first_layers,
    upgrade_optimizer_state,
    upgrade_state_dict,
)
from covermove.learning.distributions import BETA_EPS, TeamAction, TeamDistribution  # noqa: E402
from covermove.learning.shaping import shaped_reward  # noqa: E402
from covermove.learning.team import SparseObs, TeamInterface  # noqa: E402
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


# --------------------------------------------------------------------------- the compact weighted-hot input


def _positions(rows: int, scenario, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """Robot positions with integers, fractions, 0 and L; adversaries from their position sets."""
    rng = np.random.default_rng(seed)
    length = scenario.route_length
    robots = rng.uniform(0, length, (rows, scenario.n_robots))
    robots[::3] = np.round(robots[::3])
    robots[1::5, 0], robots[2::5, -1] = 0.0, length
    adversaries = np.stack([rng.choice(s, rows) for s in scenario.position_sets()], axis=-1).astype(np.float64)
    return robots, adversaries


@pytest.mark.parametrize(("encoding", "sort_robots"), [("relative", False), ("weighted-hot", True)])
def test_the_compact_observation_scatters_into_the_dense_one(encoding, sort_robots):
    """SparseObs: two cells per block whose scatter is exactly TeamInterface.observe (same cells, same float32)."""
    scenario = load_scenario("M2")
    team = TeamInterface(scenario, continuous=True, encoding_name=encoding, sort_robots=sort_robots)
    robots, adversaries = _positions(40, scenario)
    order = team.order(robots)
    dense = team.observe(robots, adversaries, order)
    index, weight = team.observe_sparse(robots, adversaries, order)
    assert index.shape == weight.shape == (40, team.sparse_width) and weight.dtype == np.float32
    obs, _ = team.state(robots, adversaries, torch.device("cpu"))
    assert isinstance(obs, SparseObs)
    np.testing.assert_array_equal(SparseObs(torch.from_numpy(index), torch.from_numpy(weight)).dense(team.obs_dim),
                                  dense)  # fmt: skip
    np.testing.assert_array_equal(obs.dense(team.obs_dim).numpy(), dense)
    assert ((dense != 0).sum(axis=1) <= team.sparse_width).all()


@pytest.mark.parametrize("algo", ["hppo", "dppo"])
def test_the_sparse_first_layer_is_the_dense_layer_and_so_is_its_gradient(algo):
    """The gather-sum over the SparseObs equals x·W + b on the dense weighted-hot vector (to 1e-5), and so do the
    gradients of the weights (the whole loss through actor and critic), against plain nn.Linear layers too."""
    scenario = load_scenario("M2")
    team = TeamInterface(scenario, continuous=algo == "hppo", encoding_name="relative", sort_robots=False)
    torch.manual_seed(0)
    agent = Agent(team.obs_dim, 3, 2, algo == "hppo", team.speed_levels, team.speed_span)
    robots, adversaries = _positions(64, scenario, seed=1)
    if algo == "dppo":
        robots = np.round(robots)
    sparse, _ = team.state(robots, adversaries, torch.device("cpu"))
    dense = torch.from_numpy(team.observe(robots, adversaries, None))
    for got, expected in zip(agent.first_layer(sparse), agent.first_layer(dense), strict=True):
        torch.testing.assert_close(got, expected, atol=1e-5, rtol=1e-5)
    # Against two independent nn.Linear layers holding the same numbers.
    for k, net in enumerate(("actor", "critic")):
        linear = torch.nn.Linear(team.obs_dim, agent.hidden)
        with torch.no_grad():
            linear.weight.copy_(agent.input[k, :-1].t())
            linear.bias.copy_(agent.input[k, -1])
            expected = linear(dense)
        torch.testing.assert_close(agent.first_layer(sparse)[k], expected, atol=1e-5, rtol=1e-5, msg=net)
    torch.testing.assert_close(agent.first_layer(sparse, slice(0, 1))[0], agent.first_layer(sparse)[0])
    torch.testing.assert_close(agent.first_layer(sparse, slice(1, 2))[0], agent.first_layer(sparse)[1])
    with torch.no_grad():
        out, value = agent(sparse)
        torch.testing.assert_close(agent(sparse, critic=False)[0], out)
        torch.testing.assert_close(agent.get_value(sparse), value)
    grads = []
    for obs in (sparse, dense):
        agent.zero_grad()
        _, log_prob, entropy, value, _ = agent.get_action_and_value(obs, TeamAction(*_fixed_action(algo)))
        (log_prob.sum() + entropy.sum() + value.square().sum()).backward()
        grads.append({name: p.grad.clone() for name, p in agent.named_parameters()})
    for name in grads[0]:
        torch.testing.assert_close(grads[0][name], grads[1][name], atol=1e-5, rtol=1e-5, msg=name)
    assert grads[0]["input"][:, -1].abs().sum() > 0  # the bias rows get their gradient from the gather too


def _fixed_action(algo: str) -> tuple[torch.Tensor, torch.Tensor]:
    gen = torch.Generator().manual_seed(5)
    guard = torch.randint(0, 2, (64, 3), generator=gen)
    if algo == "hppo":
        return torch.rand(64, 3, generator=gen).clamp(0.01, 0.99), guard
    return torch.randint(0, 4, (64, 3), generator=gen).float(), guard


def _old_layout_agent(obs_dim: int, outputs: int) -> tuple[dict, torch.nn.Module, torch.nn.Module]:
    """The earlier network: actor and critic as plain MLPs of nn.Linear layers (their first layers separate)."""
    torch.manual_seed(2)

    def mlp(out: int) -> torch.nn.Sequential:
        return torch.nn.Sequential(torch.nn.Linear(obs_dim, 256), torch.nn.Tanh(), torch.nn.Linear(256, 256),
                                   torch.nn.Tanh(), torch.nn.Linear(256, out))  # fmt: skip

    actor, critic = mlp(outputs), mlp(1)
    state = {f"actor.{k}": v for k, v in actor.state_dict().items()}
    state.update({f"critic.{k}": v for k, v in critic.state_dict().items()})
    return state, actor, critic


def test_an_old_layout_state_dict_loads_and_acts_the_same():
    """A model.pt of the earlier layout (actor.0, critic.0 separate) loads into the stacked layer: same outputs."""
    scenario = load_scenario("M2")
    team = TeamInterface(scenario, continuous=True, encoding_name="relative", sort_robots=False, speed_margin=0.1)
    state, actor, critic = _old_layout_agent(team.obs_dim, outputs=3 * (2 + 2))
    agent = Agent(team.obs_dim, 3, 2, True, team.speed_levels, team.speed_span)
    agent.load_state_dict(state)
    robots, adversaries = _positions(32, scenario, seed=4)
    sparse, _ = team.state(robots, adversaries, torch.device("cpu"))
    dense = torch.from_numpy(team.observe(robots, adversaries, None))
    with torch.no_grad():
        out, value = agent(sparse)
        torch.testing.assert_close(out, actor(dense), atol=1e-5, rtol=1e-5)
        torch.testing.assert_close(value, critic(dense).squeeze(-1), atol=1e-5, rtol=1e-5)
    assert set(agent.state_dict()) == {"input"} | {k for k in state if not k.split(".")[1] == "0"}


def test_an_old_layout_optimizer_state_continues_as_it_would_have():
    """Adam's state of the earlier layout, upgraded, takes the same step on the stacked layer as it would have
    taken on the separate layers."""
    scenario = load_scenario("M1")
    team = TeamInterface(scenario, continuous=False, encoding_name="relative", sort_robots=False)
    _, actor, critic = _old_layout_agent(team.obs_dim, outputs=3 * (4 + 1))
    old_params = list(actor.parameters()) + list(critic.parameters())
    old_adam = torch.optim.Adam(old_params, lr=1e-2, eps=1e-5)
    gen = torch.Generator().manual_seed(0)
    for _ in range(3):
        for p in old_params:
            p.grad = torch.randn(p.shape, generator=gen)
        old_adam.step()
    agent = Agent(team.obs_dim, 3, 1, False, team.speed_levels, team.speed_span)
    agent.load_state_dict({f"actor.{k}": v for k, v in actor.state_dict().items()}
                          | {f"critic.{k}": v for k, v in critic.state_dict().items()})  # fmt: skip
    new_adam = torch.optim.Adam(agent.parameters(), lr=1e-2, eps=1e-5, foreach=True)
    new_adam.load_state_dict(upgrade_optimizer_state(copy.deepcopy(old_adam.state_dict()), layers=2))
    grads = [torch.randn(p.shape, generator=gen) for p in old_params]
    for p, g in zip(old_params, grads, strict=True):
        p.grad = g
    old_adam.step()
    first = [grads[0], grads[1], grads[6], grads[7]]
    agent.input.grad = stack_first_layers(*first)
    rest = [p for name, p in agent.named_parameters() if name != "input"]
    for p, g in zip(rest, grads[2:6] + grads[8:], strict=True):
        p.grad = g
    new_adam.step()
    upgraded = upgrade_state_dict({f"actor.{k}": v for k, v in actor.state_dict().items()}
                                  | {f"critic.{k}": v for k, v in critic.state_dict().items()})  # fmt: skip
    for name, p in agent.named_parameters():
        torch.testing.assert_close(p.detach(), upgraded[name], atol=1e-7, rtol=1e-6, msg=name)


def test_the_weighted_gather_and_its_gradient_match_embedding_bag_with_or_without_zero_weights(monkeypatch):
    """WeightedGather's forward and backward are embedding_bag's (the backward re-ordered as a gather); leaving the
    zero weights out changes nothing, bit for bit."""
    gen = torch.Generator().manual_seed(7)
    table = torch.randn(2, 30, 8, generator=gen, requires_grad=True)
    index = torch.randint(0, 30, (50, 6), generator=gen)
    weight = torch.rand(50, 6, generator=gen)
    weight[:, 1::2] *= torch.rand(50, 3, generator=gen) < 0.5  # a few exact zeros
    grad = torch.randn(2, 50, 8, generator=gen)
    offsets = torch.arange(0, 50 * 6 + 1, 6)
    out = torch.stack(WeightedGather.apply(table, index.reshape(-1), offsets, weight.reshape(-1)))
    (got,) = torch.autograd.grad(out, table, grad)
    expected_out, expected_grad = [], []
    for k in range(2):
        leaf = table.detach()[k].clone().requires_grad_()
        y = torch.nn.functional.embedding_bag(index, leaf, mode="sum", per_sample_weights=weight)
        expected_out.append(y)
        expected_grad.append(torch.autograd.grad(y, leaf, grad[k])[0])
    torch.testing.assert_close(out, torch.stack(expected_out), atol=1e-6, rtol=1e-6)
    torch.testing.assert_close(got, torch.stack(expected_grad), atol=1e-6, rtol=1e-6)
    # The agent's two paths (zero weights kept or dropped) give the same numbers exactly.
    scenario = load_scenario("M1")
    team = TeamInterface(scenario, continuous=False, encoding_name="relative", sort_robots=False)
    agent = Agent(team.obs_dim, 3, 1, False, team.speed_levels, team.speed_span, hidden=16)
    robots, adversaries = _positions(20, scenario, seed=2)
    obs, _ = team.state(np.round(robots), adversaries, torch.device("cpu"))
    results = []
    for threshold in (0.0, 1.0):  # never drop, always drop
        monkeypatch.setattr(agent_module, "ZERO_DROP", threshold)
        first = torch.stack(agent.first_layer(obs))
        (g,) = torch.autograd.grad(first, agent.input, torch.ones_like(first))
        results.append((first.detach(), g))
    assert torch.equal(results[0][0], results[1][0]) and torch.equal(results[0][1], results[1][1])


@pytest.mark.parametrize("algo", ["hppo", "dppo"])
def test_the_update_scores_actions_as_the_distributions_do(algo):
    """Agent.evaluate_actions (the update's one-pass log-probability and entropy) gives exactly the numbers of
    TeamDistribution, and the same gradients up to rounding."""
    scenario = load_scenario("M2")
    team = TeamInterface(scenario, continuous=algo == "hppo", encoding_name="relative", sort_robots=False,
                         speed_margin=0.1)  # fmt: skip
    torch.manual_seed(3)
    agent = Agent(team.obs_dim, 3, 2, algo == "hppo", team.speed_levels, team.speed_span, hidden=32)
    robots, adversaries = _positions(64, scenario, seed=6)
    obs, _ = team.state(robots, adversaries, torch.device("cpu"))
    action = TeamAction(*_fixed_action(algo))
    results = []
    for fused in (True, False):
        agent.zero_grad()
        if fused:
            log_prob, entropy, value = agent.evaluate_actions(obs, action)
        else:
            _, log_prob, entropy, value, _ = agent.get_action_and_value(obs, action)
        (log_prob.sum() - 0.3 * entropy.sum() + value.sum()).backward()
        results.append((log_prob.detach(), entropy.detach(), {n: p.grad.clone() for n, p in agent.named_parameters()}))
    assert torch.equal(results[0][0], results[1][0]) and torch.equal(results[0][1], results[1][1])
    for name, grad in results[0][2].items():
        torch.testing.assert_close(grad, results[1][2][name], atol=1e-6, rtol=1e-5, msg=name)
