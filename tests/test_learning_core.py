"""The learner's pieces against independent expectations: GAE by hand, the action distributions against
torch.distributions and numerical integration, the speed heads' atoms, the reshaped reward's potential property,
the slot mapping, and the sparse first layer against nn.Linear."""

from __future__ import annotations

import math

import numpy as np
import pytest

torch = pytest.importorskip("torch")

from torch.distributions import AffineTransform, Beta, Categorical, TransformedDistribution  # noqa: E402

from covermove.learning import networks  # noqa: E402
from covermove.learning.advantages import compute_gae  # noqa: E402
from covermove.learning.agent import zone_edge_speeds  # noqa: E402
from covermove.learning.central import CentralAgent  # noqa: E402
from covermove.learning.distributions import (  # noqa: E402
    BETA,
    BETA_EPS,
    EDGE,
    STOP,
    Action,
    ActionDistribution,
    BetaSpeeds,
    LevelSpeeds,
)
from covermove.learning.networks import SparseLinear, SparseObs  # noqa: E402
from covermove.learning.team import TeamInterface  # noqa: E402
from covermove.route import cost  # noqa: E402
from covermove.route.scenario import load_scenario  # noqa: E402
from covermove.route.shaping import shaped_reward  # noqa: E402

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


def _params(batch: int, n: int, m: int, p: int, seed: int = 1) -> tuple[torch.Tensor, torch.Tensor]:
    gen = torch.Generator().manual_seed(seed)
    return torch.randn(batch, n, p, generator=gen) * 2, torch.randn(batch, n, m, generator=gen)


def test_beta_log_prob_is_the_scaled_beta_plus_the_categorical_per_robot():
    """Without atoms: log p(v, g) = log p_{lo + (hi − lo)·Beta}(v) + log p_cat(g) per robot, checked with
    TransformedDistribution; each row and robot is its own."""
    head = BetaSpeeds(3.0, margin=0.3, atoms=False)
    speed, guard = _params(5, 3, 2, head.params)
    dist = ActionDistribution(head, speed, guard)
    torch.manual_seed(0)
    action = dist.sample()
    a, b = 1 + torch.nn.functional.softplus(speed[..., 0]), 1 + torch.nn.functional.softplus(speed[..., 1])
    span = head.high - head.low
    scaled = TransformedDistribution(Beta(a, b), [AffineTransform(head.low, span)])
    expected = scaled.log_prob(head.low + span * action.speed) + Categorical(logits=guard).log_prob(action.guard)
    torch.testing.assert_close(dist.log_prob(action), expected)
    assert dist.log_prob(action).shape == (5, 3)
    single = ActionDistribution(head, speed[2:3, 1:2], guard[2:3, 1:2])
    row = Action(action.speed[2:3, 1:2], action.guard[2:3, 1:2])
    torch.testing.assert_close(single.log_prob(row), dist.log_prob(action)[2:3, 1:2])


def test_beta_density_integrates_to_one_and_entropy_matches_numerical_integration():
    """∫ p(v) dv = 1 over the span and −∫ p log p = the reported speed entropy (+ the categorical's)."""
    head = BetaSpeeds(3.0, margin=0.1, atoms=False)
    speed, guard = _params(1, 1, 3, head.params, seed=4)
    dist = ActionDistribution(head, speed, guard)
    a, b = dist.speed.alpha.double().item(), dist.speed.beta.double().item()
    beta = Beta(torch.tensor(a, dtype=torch.float64), torch.tensor(b, dtype=torch.float64))
    span = head.high - head.low
    v = torch.linspace(head.low + 1e-6, head.high - 1e-6, 200_001, dtype=torch.float64)
    log_p = beta.log_prob((v - head.low) / span) - math.log(span)
    p = log_p.exp()
    assert torch.trapezoid(p, v).item() == pytest.approx(1.0, abs=1e-4)
    speed_entropy = -torch.trapezoid(p * log_p, v).item()
    guard_probs = torch.softmax(guard[0, 0].double(), -1)
    guard_entropy = -(guard_probs * guard_probs.log()).sum().item()
    assert dist.entropy().item() == pytest.approx(speed_entropy + guard_entropy, abs=1e-3)


def test_atoms_mixture_log_prob_and_entropy():
    """With atoms: log p = log π_mode + [mode = Beta]·log p_Beta(v); the entropy is H(π) + π_Beta·H(Beta) + H(guard),
    each part computed here with torch.distributions."""
    head = BetaSpeeds(3.0, margin=0.3, atoms=True)
    speed, guard = _params(6, 2, 3, head.params, seed=2)
    dist = ActionDistribution(head, speed, guard)
    action = Action(torch.full((6, 2), 0.3), torch.zeros((6, 2), dtype=torch.long),
                    torch.tensor([[BETA, STOP], [EDGE, BETA]] * 3))  # fmt: skip
    a, b = 1 + torch.nn.functional.softplus(speed[..., 0]), 1 + torch.nn.functional.softplus(speed[..., 1])
    modes = Categorical(logits=speed[..., 2:])
    span = head.high - head.low
    beta_lp = Beta(a, b).log_prob(torch.tensor(0.3)) - math.log(span)
    expected = modes.log_prob(action.mode) + torch.where(action.mode == BETA, beta_lp, 0.0)
    expected = expected + Categorical(logits=guard).log_prob(action.guard)
    torch.testing.assert_close(dist.log_prob(action), expected)
    beta_h = Beta(a, b).entropy() + math.log(span)
    entropy = modes.entropy() + modes.probs[..., BETA] * beta_h + Categorical(logits=guard).entropy()
    torch.testing.assert_close(dist.entropy(), entropy)
    log_prob, fused_entropy = dist.score(action)
    torch.testing.assert_close(log_prob, dist.log_prob(action))
    torch.testing.assert_close(fused_entropy, entropy)


def test_samples_stay_inside_the_open_interval_and_the_deterministic_action_is_the_mode():
    """Stored samples are finite under log_prob; the deterministic action is (α−1)/(α+β−2), the likeliest mode and
    the argmax guard."""
    head = BetaSpeeds(3.0, margin=0.3, atoms=True)
    speed = torch.tensor([[[-9.0, 4.0, 0.0, 3.0, 0.0], [4.0, -9.0, 5.0, 0.0, 0.0]]])
    dist = ActionDistribution(head, speed, torch.tensor([[[0.0, 2.0], [3.0, 0.0]]]))
    for _ in range(20):
        sample = dist.sample()
        assert torch.all(sample.speed >= BETA_EPS) and torch.all(sample.speed <= 1 - BETA_EPS)
        assert torch.isfinite(dist.log_prob(sample)).all()
    mode = dist.deterministic()
    a, b = dist.speed.alpha, dist.speed.beta
    torch.testing.assert_close(mode.speed, ((a - 1) / (a + b - 2)).clamp(BETA_EPS, 1 - BETA_EPS))
    assert mode.guard.tolist() == [[1, 0]] and mode.mode.tolist() == [[STOP, BETA]]


def test_discrete_heads_give_per_robot_log_probs_and_entropies():
    """D-PPO: categorical speeds and guards, per robot."""
    head = LevelSpeeds(3.0, 4)
    speed, guard = _params(4, 2, 3, head.params, seed=3)
    dist = ActionDistribution(head, speed, guard)
    action = dist.sample()
    expected = Categorical(logits=speed).log_prob(action.speed) + Categorical(logits=guard).log_prob(action.guard)
    torch.testing.assert_close(dist.log_prob(action), expected)
    torch.testing.assert_close(
        dist.entropy(), Categorical(logits=speed).entropy() + Categorical(logits=guard).entropy()
    )
    speed_lp, guard_lp = dist.head_log_probs(action)
    torch.testing.assert_close(speed_lp + guard_lp, expected)
    assert head.speeds(Action(torch.tensor([[0, 3]]), torch.zeros((1, 2), dtype=torch.long))).tolist() == [[0.0, 3.0]]


def test_the_speed_margin_reaches_standing_still_and_full_speed():
    """Without atoms the span [−0.1·vmax, 1.1·vmax] is clipped: 0 and vmax are reached exactly."""
    head = BetaSpeeds(3.0, margin=0.1, atoms=False)
    assert (head.low, head.high) == pytest.approx((-0.3, 3.3))
    speeds = head.speeds(Action(torch.tensor([[0.05, 0.5, 0.95]]), torch.zeros((1, 3), dtype=torch.long)))
    assert speeds.tolist()[0] == pytest.approx([0.0, 1.5, 3.0])


def test_zone_edge_speeds_by_hand():
    """M1 at 25 (zone [13, 37], L = 50): the speed to the next edge ahead, at most vmax; 0 once finished."""
    robots = torch.tensor([[0.0, 12.0, 13.0, 36.0, 37.0, 49.0, 50.0, 12.5]], dtype=torch.float64)
    z = torch.tensor([[25.0]], dtype=torch.float64)
    offsets = torch.tensor([[-12.0, 12.0]], dtype=torch.float64)
    speeds = zone_edge_speeds(robots, z, offsets, 50.0, 3.0, 1.0)
    assert speeds.tolist() == [[3.0, 1.0, 3.0, 1.0, 3.0, 1.0, 0.0, 0.5]]


def test_an_edge_atom_lands_exactly_on_the_zone_edge_and_guards_there():
    """From 12.3 the edge atom's speed takes the robot to exactly 13 in the cost model (the zone's closed edge): it
    is inside the zone, so its guard counts, and its own risk is 0."""
    scenario = load_scenario("M1", n_robots=1)
    head = BetaSpeeds(3.0, margin=0.3, atoms=True)
    robots, z = np.array([[12.3]]), np.array([[25.0]])
    edge = zone_edge_speeds(torch.from_numpy(robots), torch.from_numpy(z), torch.tensor([[-12.0, 12.0]],
                            dtype=torch.float64), 50.0, 3.0, 1.0)  # fmt: skip
    action = Action(torch.tensor([[0.5]]), torch.zeros((1, 1), dtype=torch.long), torch.tensor([[EDGE]]))
    speed = head.speeds(action, edge).numpy()
    out = cost.step(scenario, robots, speed, z, np.zeros((1, 1), dtype=np.int64))
    assert out.next_positions[0, 0] == 13.0 and out.guards[0, 0] == 0 and out.risk[0] == 0.0
    stop = Action(torch.tensor([[0.5]]), torch.zeros((1, 1), dtype=torch.long), torch.tensor([[STOP]]))
    assert head.speeds(stop, edge).tolist() == [[0.0]]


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


# --------------------------------------------------------------------------- the relative code


def test_the_relative_code_adds_each_robots_offset_from_each_adversary():
    """relative = the paper's code, then weighted-hot of s_i − z_j + ⌈L⌉ in blocks of 2⌈L⌉ + 1 cells (robot-major)."""
    scenario = load_scenario("M1")
    team = TeamInterface(scenario, "relative")
    robots, adversaries = np.array([[30.0, 3.0, 12.5]]), np.array([[25.0]])
    obs = team.observe(robots, adversaries)
    assert obs.shape == (1, 4 * 51 + 3 * 101) == (1, team.obs_dim)
    absolute, offsets = obs[0, : 4 * 51].reshape(4, 51), obs[0, 4 * 51 :].reshape(3, 101)
    assert absolute[0, 30] == 1 and absolute[1, 3] == 1 and absolute[2, 12] == absolute[2, 13] == 0.5
    assert absolute[3, 25] == 1 and absolute.sum() == 4
    # offsets 30 − 25 + 50 = 55, 3 − 25 + 50 = 28, 12.5 − 25 + 50 = 37.5
    assert offsets[0, 55] == 1 and offsets[1, 28] == 1 and offsets[2, 37] == offsets[2, 38] == 0.5
    assert offsets.sum() == 3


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


@pytest.mark.parametrize("encoding", ["relative", "weighted_hot"])
def test_the_compact_observation_scatters_into_the_dense_one(encoding):
    """SparseObs: two cells per block whose scatter is exactly TeamInterface.observe (same cells, same float32)."""
    scenario = load_scenario("M2")
    team = TeamInterface(scenario, encoding)
    robots, adversaries = _positions(40, scenario)
    dense = team.observe(robots, adversaries)
    index, weight = team.observe_sparse(robots, adversaries)
    assert index.shape == weight.shape == (40, team.sparse_width) and weight.dtype == np.float32
    obs = team.state(robots, adversaries, torch.device("cpu"))
    assert isinstance(obs, SparseObs)
    np.testing.assert_array_equal(SparseObs(torch.from_numpy(index), torch.from_numpy(weight)).dense(team.obs_dim),
                                  dense)  # fmt: skip
    np.testing.assert_array_equal(obs.dense(team.obs_dim).numpy(), dense)
    assert ((dense != 0).sum(axis=1) <= team.sparse_width).all()


def test_sparse_linear_is_nn_linear_and_so_is_its_gradient(monkeypatch):
    """SparseLinear on a SparseObs equals nn.Linear on the dense row (to 1e-5), with the same weight and bias
    gradients; leaving the zero weights out of the gather changes nothing, bit for bit."""
    gen = torch.Generator().manual_seed(7)
    layer = SparseLinear(30, 8)
    reference = torch.nn.Linear(30, 8)
    with torch.no_grad():
        reference.weight.copy_(layer.weight)
        reference.bias.copy_(layer.bias)
    index = torch.randint(0, 30, (50, 6), generator=gen)
    weight = torch.rand(50, 6, generator=gen)
    weight[:, 1::2] *= torch.rand(50, 3, generator=gen) < 0.5  # a few exact zeros
    sparse = SparseObs(index, weight)
    dense = sparse.dense(30)
    grad = torch.randn(50, 8, generator=gen)
    out = layer(sparse)
    torch.testing.assert_close(out, reference(dense), atol=1e-5, rtol=1e-5)
    torch.testing.assert_close(layer(dense), reference(dense), atol=1e-5, rtol=1e-5)
    (got,) = torch.autograd.grad(out, layer.table, grad)
    w_grad, b_grad = torch.autograd.grad(reference(dense), (reference.weight, reference.bias), grad)
    torch.testing.assert_close(got[:-1], w_grad.t(), atol=1e-5, rtol=1e-5)
    torch.testing.assert_close(got[-1], b_grad, atol=1e-5, rtol=1e-5)
    results = []
    for threshold in (0.0, 1.0):  # never drop, always drop
        monkeypatch.setattr(networks, "ZERO_DROP", threshold)
        first = layer(sparse)
        (g,) = torch.autograd.grad(first, layer.table, torch.ones_like(first))
        results.append((first.detach(), g))
    assert torch.equal(results[0][0], results[1][0]) and torch.equal(results[0][1], results[1][1])


@pytest.mark.parametrize("algo", ["hppo", "dppo"])
def test_the_central_agent_reads_the_sparse_observation_as_the_dense_one(algo):
    """The central agent's outputs and gradients are the same whether its first layers read the SparseObs or the
    dense weighted-hot vector."""
    scenario = load_scenario("M2")
    head = BetaSpeeds(3.0, 0.3, True) if algo == "hppo" else LevelSpeeds(3.0, 4)
    torch.manual_seed(0)
    agent = CentralAgent(scenario, head, "relative", hidden=32, layers=2)
    robots, adversaries = _positions(64, scenario, seed=1)
    if algo == "dppo":
        robots = np.round(robots)
    sparse, _ = agent.observe(robots, adversaries)
    dense = torch.from_numpy(agent.team.observe(robots, adversaries))
    action = _fixed_action(algo, head)
    grads = []
    for obs in (sparse, dense):
        agent.zero_grad()
        log_prob, entropy, value = agent.evaluate_actions(obs, action)
        (log_prob.sum() + entropy.sum() + value.square().sum()).backward()
        grads.append({name: p.grad.clone() for name, p in agent.named_parameters()})
    for name in grads[0]:
        torch.testing.assert_close(grads[0][name], grads[1][name], atol=1e-5, rtol=1e-5, msg=name)


def _fixed_action(algo: str, head) -> Action:
    gen = torch.Generator().manual_seed(5)
    guard = torch.randint(0, 2, (64, 3), generator=gen)
    if algo == "hppo":
        return Action(
            torch.rand(64, 3, generator=gen).clamp(0.01, 0.99), guard, torch.randint(0, 3, (64, 3), generator=gen)
        )
    return Action(torch.randint(0, 4, (64, 3), generator=gen), guard)


@pytest.mark.parametrize("algo", ["hppo", "dppo"])
def test_the_fused_score_is_the_distributions_log_prob_and_entropy(algo):
    """ActionDistribution.score (the update's one pass) gives exactly log_prob and entropy."""
    head = BetaSpeeds(3.0, 0.3, True) if algo == "hppo" else LevelSpeeds(3.0, 4)
    speed, guard = _params(64, 3, 2, head.params, seed=6)
    dist = ActionDistribution(head, speed, guard)
    action = _fixed_action(algo, head)
    log_prob, entropy = dist.score(action)
    torch.testing.assert_close(log_prob, dist.log_prob(action), atol=1e-6, rtol=1e-6)
    torch.testing.assert_close(entropy, dist.entropy(), atol=1e-6, rtol=1e-6)
