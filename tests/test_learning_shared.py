"""The shared per-robot policy: permutation equivariance, size-independent parameters, the observation radius,
decentralised execution, ONNX parity, running without torch, and a mixed-size run that learns."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest

torch = pytest.importorskip("torch")

from conftest import TINY  # noqa: E402

from covermove.learning.config import TrainConfig  # noqa: E402
from covermove.learning.distributions import speed_head  # noqa: E402
from covermove.learning.shared import SharedAgent  # noqa: E402
from covermove.learning.trainer import Trainer  # noqa: E402
from covermove.route.scenario import load_scenario  # noqa: E402
from covermove.solvers import solve  # noqa: E402


def agent_for(scenario, algo: str = "hppo", critic: str = "central", radius: float | None = None, seed: int = 0,
              sharp: bool = True, critic_encoder: str = "own", teammates: str = "mean+sum",
              cap: int | None = None) -> SharedAgent:  # fmt: skip
    """A randomly initialised shared agent; ``sharp`` scales its output layers so that argmax ties are rare."""
    torch.manual_seed(seed)
    head = speed_head(algo, scenario.max_speed, 0.3, True)
    agent = SharedAgent(scenario, head, 16, critic, radius, critic_encoder, teammates, teammates_cap=cap).eval()
    if sharp:
        with torch.no_grad():
            for layer in (agent.speed_out, agent.guard_query):
                layer.weight.mul_(300.0)
    return agent


def states(scenario, rows: int, seed: int, distinct: bool = True) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    n, length = scenario.n_robots, scenario.route_length
    if distinct:
        robots = np.stack([rng.choice(np.arange(0.0, length + 0.5, 0.5), n, replace=False) for _ in range(rows)])
    else:
        robots = rng.choice(np.arange(0.0, length + 1.0, 1.0), (rows, n))
    adversaries = np.stack([rng.choice(s, rows) for s in scenario.position_sets()], axis=-1).astype(np.float64)
    return robots, adversaries


def outputs(agent: SharedAgent, robots: np.ndarray, adversaries: np.ndarray):
    obs, _ = agent.observe(robots, adversaries)
    with torch.no_grad():
        _, value = agent(obs)
        speed, guard = agent.policy(obs.actor)
    speeds, guards = agent.decide(robots, adversaries)
    return speed, guard, speeds, guards, value


@pytest.mark.parametrize(("algo", "critic", "encoder", "teammates"), [
    ("hppo", "central", "own", "mean+sum"), ("dppo", "robot", "own", "mean+sum"),
    ("hppo", "central", "actor", "mean+sum"), ("dppo", "central", "actor", "mean"),
])  # fmt: skip
def test_permuting_the_robots_permutes_the_actions(algo, critic, encoder, teammates):
    """At robot positions that are all distinct, permuting the robots permutes every per-robot output (heads,
    deterministic speeds and guards, per-robot values) and leaves a team value unchanged."""
    scenario = load_scenario("M3", n_robots=5)
    agent = agent_for(scenario, algo, critic, critic_encoder=encoder, teammates=teammates)
    robots, adversaries = states(scenario, 64, seed=1)
    perm = np.random.default_rng(2).permutation(5)
    a = outputs(agent, robots, adversaries)
    b = outputs(agent, robots[:, perm], adversaries)
    for x, y in zip(a[:2], b[:2], strict=True):
        torch.testing.assert_close(x[:, perm], y, atol=1e-5, rtol=1e-5)
    np.testing.assert_allclose(a[2][:, perm], b[2], atol=1e-5)
    np.testing.assert_array_equal(a[3][:, perm], b[3])
    if critic == "robot":
        torch.testing.assert_close(a[4][:, perm], b[4], atol=1e-5, rtol=1e-5)
    else:
        torch.testing.assert_close(a[4], b[4], atol=1e-5, rtol=1e-5)


@pytest.mark.parametrize("policy", ["shared", "central"])
def test_the_entropy_bonus_is_the_teams_for_both_learners(policy):
    """The entropy PPO maximises is the team's — the sum over its robots still on the route — averaged over the
    worlds, for the shared policy (per-robot ratios) as for the centralised learner (the joint ratio)."""
    from covermove.learning import runs
    from covermove.learning.ppo import GroupBatch, update

    scenario = load_scenario("M1", n_robots=3)
    config = TrainConfig(scenario="M1", policy=policy, epochs=1, minibatches=1, learning_rate=1e-12)
    agent = runs.build(config, scenario)
    robots, adversaries = states(scenario, 64, seed=4, distinct=False)
    obs, _ = agent.observe(robots, adversaries)
    action, speed_lp, guard_lp = agent.sample(obs)
    acting = torch.from_numpy(robots < scenario.route_length)
    assert 0 < int(acting.sum()) < acting.numel()  # some robots have finished
    with torch.no_grad():
        value = agent.value(obs)
    zeros = torch.zeros_like(value)
    batch = GroupBatch(obs, action, speed_lp, guard_lp, acting, value, zeros, zeros)
    optimizer = torch.optim.SGD(agent.parameters(), lr=0.0)
    stats = update(agent, optimizer, [batch], config, 0.01, torch.Generator().manual_seed(0))
    with torch.no_grad():
        dist, _ = agent(obs, critic=False)
        per_robot = dist.entropy()  # (B, n): speed and guard heads of each robot
    expected = float((per_robot * acting).sum(-1).mean())
    assert stats["entropy"] == pytest.approx(expected, rel=1e-5)


@pytest.mark.parametrize("radius", [None, 4.0])
def test_a_critic_on_the_actors_encoder(radius):
    """``critic_encoder="actor"``: no encoder of the critic's own (the parameters are the actor's and the value
    head's); the value of the training pass (one encoding for both heads) equals the critic's own evaluation, and
    with a radius the critic still sees the whole team; the value loss trains the actor's encoder."""
    scenario = load_scenario("M3", n_robots=4)
    own = agent_for(scenario, radius=radius, sharp=False)
    one = agent_for(scenario, radius=radius, sharp=False, critic_encoder="actor")
    names = {k.split(".")[0] for k, _ in one.named_parameters()}
    assert names == {"actor_encoder", "speed_out", "guard_query", "value_out"}
    assert sum(p.numel() for p in one.parameters()) == sum(
        p.numel() for k, p in own.named_parameters() if not k.startswith("critic_encoder")
    )
    robots, adversaries = states(scenario, 32, seed=6, distinct=False)
    obs, _ = one.observe(robots, adversaries)
    _, value = one(obs)
    torch.testing.assert_close(value, one.value(obs), atol=0, rtol=0)
    if radius is not None:  # the centralised critic reads the whole team's view, not the actor's within R
        assert obs.critic is not obs.actor
        assert (obs.critic.dense[..., 1] >= obs.actor.dense[..., 1]).all()  # log(1 + teammates seen)
        assert (obs.critic.dense[..., 1] > obs.actor.dense[..., 1]).any()
    one.zero_grad()
    value.sum().backward()
    assert all(p.grad is not None and p.grad.abs().sum() > 0 for p in one.actor_encoder.parameters())
    assert one.speed_out.weight.grad is None


def test_the_shared_policy_reads_the_actors_encoder_by_default():
    """A shared run left to its default has its critic on the actor's encoder, written into config.json as such
    (so a later change of default cannot change what a run folder builds); ``own`` stays a choice; the central
    policy has no such setting, and naming ``actor`` for it is refused."""
    from covermove.errors import CovermoveError
    from covermove.learning.runs import build

    shared = TrainConfig(scenario="M1", policy="shared", n_robots=(2, 3))
    assert shared.critic_encoder == "actor" and shared.to_json()["critic_encoder"] == "actor"
    agent = build(shared, load_scenario("M1"))
    assert agent.critic_encoder is None  # None: the actor's
    own = build(TrainConfig(scenario="M1", policy="shared", n_robots=(2, 3), critic_encoder="own"), load_scenario("M1"))
    assert isinstance(own.critic_encoder, torch.nn.Module)
    assert TrainConfig(scenario="M1").critic_encoder is None
    with pytest.raises(CovermoveError, match="critic_encoder belongs to the shared policy"):
        TrainConfig(scenario="M1", critic_encoder="own")
    with pytest.raises(CovermoveError, match="critic_encoder belongs to the shared policy"):
        TrainConfig(scenario="M1", critic_encoder="actor")
    with pytest.raises(CovermoveError, match="critic_encoder must be one of actor, own"):
        TrainConfig(scenario="M1", policy="shared", critic_encoder="both")
    # Weights with a critic encoder of their own, loaded into the default: the error says what to write.
    from covermove.learning.runs import load_weights

    with pytest.raises(CovermoveError, match=r'set "critic_encoder": "own" in config\.json'):
        load_weights(agent, Path("model.pt"), own.state_dict())
    with pytest.raises(CovermoveError, match=r"does not fit the run's config \(Missing key"):
        load_weights(own, Path("model.pt"), agent.state_dict())


def test_the_teammates_are_summed_on_a_mixture_of_sizes_and_averaged_at_one(tmp_path):
    """A shared run on several team sizes reads its teammates averaged and summed, one of one size averaged only,
    either choosable and written into config.json; a run folder's config.json from before the setting existed reads
    as ``mean+sum`` (what those runs were built with); the central policy has no such setting; weights of the other
    kind are a one-line error."""
    from covermove.errors import CovermoveError
    from covermove.learning.runs import build, load_weights

    both = TrainConfig(scenario="M1", policy="shared", n_robots=(2, 3))
    assert both.teammates == "mean+sum" and both.to_json()["teammates"] == "mean+sum"
    for one in (TrainConfig(scenario="M1", policy="shared", n_robots=5), TrainConfig(scenario="M1", policy="shared")):
        assert one.teammates == "mean" and one.to_json()["teammates"] == "mean"
        older = {k: v for k, v in one.to_json().items() if k != "teammates"}
        (tmp_path / "config.json").write_text(json.dumps(older))
        assert TrainConfig.load(tmp_path / "config.json").teammates == "mean+sum"
        assert TrainConfig.from_json(older).teammates == "mean"  # a new run's settings, not a run folder's
    assert TrainConfig(scenario="M1", policy="shared", n_robots=3, teammates="mean+sum").teammates == "mean+sum"
    mean = TrainConfig(scenario="M1", policy="shared", n_robots=(2, 3), teammates="mean")
    assert TrainConfig.from_json(mean.to_json()) == mean
    agents = [build(c, load_scenario("M1")) for c in (both, mean)]
    assert [a.actor_encoder.summed for a in agents] == [True, False]
    assert TrainConfig(scenario="M1").teammates is None
    with pytest.raises(CovermoveError, match="teammates belongs to the shared policy"):
        TrainConfig(scenario="M1", teammates="mean")
    with pytest.raises(CovermoveError, match="teammates must be one of mean, mean\\+sum or null, got 'max'"):
        TrainConfig.from_json({**mean.to_json(), "teammates": "max"})
    with pytest.raises(CovermoveError, match="does not fit the run's config"):
        load_weights(agents[1], Path("model.pt"), agents[0].state_dict())


def test_the_teammates_cap_is_a_setting_of_the_summed_shared_policy():
    """``teammates_cap`` reaches the encoder, survives config.json, and is refused in one sentence with the
    averaged teammates or the central policy; a cap at or above every teammate count changes nothing."""
    from covermove.errors import CovermoveError
    from covermove.learning.runs import build

    capped = TrainConfig(scenario="M1", policy="shared", n_robots=(2, 3), teammates_cap=7)
    assert TrainConfig.from_json(capped.to_json()) == capped
    assert build(capped, load_scenario("M1")).actor_encoder.cap == 7
    with pytest.raises(CovermoveError, match="--teammates-cap caps the teammates' sum: it needs --teammates mean"):
        TrainConfig(scenario="M1", policy="shared", n_robots=(2, 3), teammates="mean", teammates_cap=7)
    with pytest.raises(CovermoveError, match="teammates_cap belongs to the shared policy"):
        TrainConfig(scenario="M1", teammates_cap=7)
    scenario = load_scenario("M3", n_robots=5)
    robots, adversaries = states(scenario, 16, seed=3)
    wide, plain = agent_for(scenario, cap=4), agent_for(scenario)
    torch.testing.assert_close(outputs(wide, robots, adversaries)[0], outputs(plain, robots, adversaries)[0])


def test_co_located_robots_act_as_a_set():
    """Robots at one position are told apart only by their index order: permuting the robots gives, at every
    position, the same multiset of actions (which robot does which may change)."""
    scenario = load_scenario("M1", n_robots=4)
    agent = agent_for(scenario)
    robots, adversaries = states(scenario, 128, seed=3, distinct=False)
    robots[:16] = 0.0  # everyone at the start
    perm = np.array([2, 0, 3, 1])
    params, _, speeds_a, guards_a, _ = outputs(agent, robots, adversaries)
    _, _, speeds_b, guards_b, _ = outputs(agent, robots[:, perm], adversaries)
    for row in range(len(robots)):
        for s in np.unique(robots[row]):
            # The multisets of (guard, speed), speeds to float tolerance (rounding them could split a tie).
            mask_b = robots[row, perm] == s
            here_a = sorted(zip(guards_a[row][robots[row] == s], speeds_a[row][robots[row] == s], strict=True))
            here_b = sorted(zip(guards_b[row][mask_b], speeds_b[row][mask_b], strict=True))
            assert [g for g, _ in here_a] == [g for g, _ in here_b]
            np.testing.assert_allclose([v for _, v in here_a], [v for _, v in here_b], rtol=0, atol=1e-5)
    # And co-located robots are told apart (the symmetry is broken by their index order): their heads differ.
    for r in range(16):
        assert all(not torch.allclose(params[r, i], params[r, k]) for i in range(4) for k in range(i))


def test_parameters_do_not_depend_on_the_team_size_or_the_adversaries():
    """The same parameter shapes for 2 or 16 robots and for one or three adversaries (same route length), with the
    teammates averaged and summed or averaged only; the summed block is one table row per offset cell more."""
    for teammates in ("mean+sum", "mean"):
        shapes = []
        for name, n in (("M1", 2), ("M1", 16), ("M3", 3)):
            agent = agent_for(load_scenario(name, n_robots=n), teammates=teammates)
            shapes.append({k: tuple(v.shape) for k, v in agent.state_dict().items()})
        assert shapes[0] == shapes[1] == shapes[2]
    one, both = (agent_for(load_scenario("M1"), teammates=t).actor_encoder for t in ("mean", "mean+sum"))
    assert both.robot_in.weight.shape[1] - one.robot_in.weight.shape[1] == one.offsets + 1
    big = load_scenario("M1", n_robots=16)
    agent = agent_for(load_scenario("M1", n_robots=2))
    assert agent.accepts(big) is None  # a shared policy acts for any team size
    assert agent.accepts(load_scenario("M2")) is not None  # but not on another route


def test_the_observation_radius_hides_exactly_the_far_teammates():
    """With R = 5 a robot's outputs do not change when a teammate beyond 5 moves (and stays beyond), and do change
    when a visible teammate moves or a hidden one comes into view; without a radius every teammate counts."""
    scenario = load_scenario("M1", n_robots=3)
    near = agent_for(scenario, radius=5.0)
    everyone = agent_for(scenario, radius=None)
    z = np.array([[25.0]])

    def robot0(agent, positions):
        speed, guard, *_ = outputs(agent, np.array([positions]), z)
        return torch.cat([speed[0, 0], guard[0, 0]])

    base = robot0(near, [10.0, 14.0, 30.0])
    torch.testing.assert_close(robot0(near, [10.0, 14.0, 41.0]), base, atol=0, rtol=0)  # hidden, stays hidden
    assert not torch.allclose(robot0(near, [10.0, 14.0, 13.0]), base)  # comes into view
    assert not torch.allclose(robot0(near, [10.0, 16.0, 30.0]), base)  # leaves the view
    assert not torch.allclose(robot0(everyone, [10.0, 14.0, 41.0]), robot0(everyone, [10.0, 14.0, 30.0]))


def test_each_robot_acts_on_its_own_observation():
    """Decentralised execution: a robot's outputs in the whole team equal its outputs in the team of itself and the
    teammates it sees (the hidden ones removed; the index order kept)."""
    scenario = load_scenario("M1", n_robots=6)
    agent = agent_for(scenario, radius=8.0)
    robots, adversaries = states(scenario, 20, seed=5, distinct=False)
    speed, guard, *_ = outputs(agent, robots, adversaries)
    for row in range(len(robots)):
        for i in range(6):
            seen = [k for k in range(6) if k == i or abs(robots[row, k] - robots[row, i]) <= 8.0]
            sub = robots[row : row + 1, seen]
            sub_speed, sub_guard, *_ = outputs(agent, sub, adversaries[row : row + 1])
            me = seen.index(i)
            torch.testing.assert_close(sub_speed[0, me], speed[row, i], atol=1e-5, rtol=1e-5)
            torch.testing.assert_close(sub_guard[0, me], guard[row, i], atol=1e-5, rtol=1e-5)


def _hot(values: np.ndarray, cells: int) -> np.ndarray:
    """The weighted-hot code of every value (docs/model.md §6.1), built here from its definition."""
    x = np.clip(values, 0.0, cells - 1.0)
    low = np.minimum(np.floor(x), cells - 2).astype(int)
    code = np.zeros((*x.shape, cells))
    np.put_along_axis(code, low[..., None], (1.0 - (x - low))[..., None], axis=-1)
    np.put_along_axis(code, low[..., None] + 1, (x - low)[..., None], axis=-1)
    return code


@pytest.mark.parametrize(("radius", "teammates", "cap"), [(None, "mean+sum", None), (6.0, "mean+sum", None),
                         ("each", "mean+sum", None), (6.0, "mean", None), (None, "mean+sum", 2),
                         ("each", "mean+sum", 3)])  # fmt: skip
def test_the_encoder_is_its_dense_definition(radius, teammates, cap):
    """The encoder's robot states and robot–adversary features equal the dense layers of its docstring applied to
    weighted-hot vectors built here: own position; each visible teammate's offset (a co-located teammate with a
    lower index in a cell of its own) and position, averaged, and the offsets summed; own and visible teammates'
    offsets to each adversary (``teammates="mean"``: without the sum).
    ``each``: every state with its own radius (a mixture of radii in training), given to ``observe``. ``cap``: a
    robot with more visible teammates than the cap has each one's summed weight scaled by cap ÷ their count, and
    reads the cap as its count of teammates; one with fewer reads them as without a cap."""
    scenario = load_scenario("M3", n_robots=5)
    agent = agent_for(scenario, radius=None if radius == "each" else radius, sharp=False, teammates=teammates, cap=cap)
    encoder, span = agent.actor_encoder, agent.actor_encoder.span
    robots, adversaries = states(scenario, 40, seed=11, distinct=False)
    robots[:5, 1] = robots[:5, 3]  # co-located pairs
    robots[5:9, 2] = scenario.route_length  # finished robots
    each = np.resize([np.inf, 6.0, 2.0, 15.0], len(robots)) if radius == "each" else None
    obs, _ = agent.observe(robots, adversaries, each)
    with torch.no_grad():
        state, pair = encoder(obs.actor, agent.descriptors)
    n, m = robots.shape[1], adversaries.shape[1]
    offset = robots[:, None, :] - robots[:, :, None]  # (B, i, k): s_k − s_i
    reach = each[:, None, None] if radius == "each" else (np.inf if radius is None else radius)
    visible = ~np.eye(n, dtype=bool)[None] & (np.abs(offset) <= reach)
    share = visible / np.maximum(visible.sum(-1, keepdims=True), 1)
    colocated = (offset == 0) & (np.arange(n)[None, :] < np.arange(n)[:, None])[None]
    mates = np.concatenate([_hot(offset + span, encoder.offsets), colocated[..., None]], axis=-1)
    mates[colocated] = np.eye(encoder.offsets + 1)[-1]
    own = _hot(robots, encoder.cells)
    averaged = [np.einsum("bik,bikc->bic", share, mates), np.einsum("bik,bkc->bic", share, own)]
    seen = visible.sum(-1, keepdims=True)
    weight = visible * (np.minimum(1.0, cap / np.maximum(seen, 1)) if cap else 1.0)  # each teammate's in the sum
    assert cap is None or ((seen > cap).any() and (radius != "each" or (seen <= cap).any()))  # both kinds of row
    summed = [np.einsum("bik,bikc->bic", weight, mates)] if teammates == "mean+sum" else []  # the offsets summed
    row = np.concatenate([own, *averaged, *summed], -1)
    relative = _hot(robots[:, :, None] - adversaries[:, None, :] + span, encoder.offsets)  # (B, i, j, cells)
    pair_row = np.concatenate([relative, np.einsum("bik,bkjc->bijc", share, relative)], axis=-1)
    with torch.no_grad():
        as_t = lambda a: torch.as_tensor(a, dtype=torch.float32)  # noqa: E731
        count = torch.log1p(as_t(np.minimum(visible.sum(-1), cap or n)))
        dense = torch.stack([as_t(robots >= scenario.route_length), count], dim=-1)
        robot = torch.tanh(as_t(row) @ encoder.robot_in.weight.t() + encoder.robot_in.bias + encoder.robot_dense(dense))
        kind = encoder.adversary_kind(agent.descriptors)
        expected_pair = torch.tanh(as_t(pair_row) @ encoder.pair_in.weight.t() + encoder.pair_in.bias + kind)
        expected_state = encoder.body(torch.cat([robot, expected_pair.mean(dim=-2)], dim=-1))
    assert pair.shape == (40, n, m, 16)
    torch.testing.assert_close(pair, expected_pair, atol=1e-5, rtol=1e-5)
    torch.testing.assert_close(state, expected_state, atol=1e-5, rtol=1e-5)


@pytest.fixture(scope="module")
def exported(tmp_path_factory):
    """A short shared H-PPO run on M3 (three adversaries; the critic on the actor's encoder), exported to ONNX, with
    its output layers sharpened so that the parity check compares well-separated decisions."""
    pytest.importorskip("onnxruntime")
    from covermove.learning import runs
    from covermove.learning.export import export_onnx

    folder = tmp_path_factory.mktemp("onnx")
    config = TrainConfig(scenario="M3", policy="shared", n_robots=(2, 3), num_envs=8, rollout_steps=4, total_steps=32,
                         eval_placements=1, torch_threads=1, hidden=16, critic_encoder="actor")  # fmt: skip
    Trainer(config, folder / "run", log=lambda line: None).train(progress_bar=False)
    state = torch.load(folder / "run" / "model.pt", weights_only=True)
    for key in ("speed_out.weight", "guard_query.weight"):
        state[key] = state[key] * 300.0
    runs.save_torch(folder / "run" / "model.pt", state)
    return folder / "run", export_onnx(folder / "run", folder / "team.onnx")


@pytest.mark.parametrize("n", [2, 3, 5, 16])
def test_onnxruntime_gives_the_same_guards_and_speeds_as_torch(exported, n):
    """10,000 random states per team size: onnxruntime and torch give the same guards and speeds within 1e-5."""
    from covermove.learning.deploy import OnnxPolicy
    from covermove.learning.runs import load_agent

    run, path = exported
    agent, _ = load_agent(run)
    scenario = load_scenario("M3", n_robots=n)
    rng = np.random.default_rng(n)
    robots = rng.choice(np.concatenate([np.arange(0.0, 50.0, 0.25), [50.0]]), (10_000 // n + 1, n))
    adversaries = np.broadcast_to(np.array(scenario.reference_positions), (len(robots), 3)).copy()
    speeds, guards = agent.decide(robots, adversaries)
    speeds = np.where(robots < 50.0, speeds, 0.0)
    onnx_speeds, onnx_guards = OnnxPolicy(path)(robots, adversaries)
    assert onnx_speeds.shape == robots.shape and onnx_guards.dtype == np.int64
    assert len(robots) * n >= 10_000
    np.testing.assert_array_equal(onnx_guards, guards)
    np.testing.assert_allclose(onnx_speeds, speeds, atol=1e-5, rtol=0)


def test_an_exported_policy_runs_without_torch(exported, tmp_path):
    """In a process where torch cannot be imported, covermove.learning.deploy runs the .onnx file on 8 robots and
    covermove.simulate replays its closed-loop episode."""
    _, path = exported
    code = textwrap.dedent(f"""
        import sys
        sys.modules["torch"] = None  # any import of torch fails
        import covermove
        from covermove.learning.deploy import OnnxPolicy
        scenario = covermove.load_scenario("M3", n_robots=8)
        traj = covermove.simulate(scenario, OnnxPolicy({str(path)!r}).closed_loop(scenario))
        print(traj.steps, traj.robot_positions.shape[1], "torch" in sys.modules and sys.modules["torch"] is not None)
    """)
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    steps, robots, loaded = out.stdout.split()
    assert int(steps) >= 1 and robots == "8" and loaded == "False"


def test_export_builds_in_the_radius_it_is_given(exported, tmp_path):
    """``export_onnx(..., observe_radius=3)`` writes the actor that hides teammates beyond 3: onnxruntime matches
    torch at that radius, and robot 0 with every teammate beyond 3 acts as it does alone; in the run's own file
    (full sight) it does not."""
    from covermove.learning.deploy import OnnxPolicy
    from covermove.learning.export import export_onnx
    from covermove.learning.runs import load_agent

    run, full = exported
    near = OnnxPolicy(export_onnx(run, tmp_path / "near.onnx", 3.0))
    agent, _ = load_agent(run)
    agent.observe_radius = 3.0
    scenario = load_scenario("M3", n_robots=4)
    robots, adversaries = states(scenario, 500, seed=4, distinct=False)
    speeds, guards = agent.decide(robots, adversaries)
    onnx_speeds, onnx_guards = near(robots, adversaries)
    np.testing.assert_array_equal(onnx_guards, guards)
    np.testing.assert_allclose(onnx_speeds, np.where(robots < scenario.route_length, speeds, 0.0), atol=1e-5)
    rows = (np.abs(robots[:, 1:] - robots[:, :1]) > 3.0).all(axis=1)  # robot 0's teammates all beyond 3
    assert rows.sum() >= 10
    team, alone, z = robots[rows], robots[rows, :1], adversaries[rows]
    for in_team, by_itself in zip(near(team, z), near(alone, z), strict=True):
        np.testing.assert_allclose(in_team[:, 0], by_itself[:, 0], atol=1e-6)  # at R = 3 robot 0 sees no one
    whole = OnnxPolicy(full)
    in_team, by_itself = whole(team, z), whole(alone, z)
    assert not all(np.array_equal(a[:, 0], b[:, 0]) for a, b in zip(in_team, by_itself, strict=True))


def foreign(
    path: Path,
    *,
    names=("robots", "adversaries", "speeds", "guards"),
    element=None,
    adversaries=3,
    rank=2,
    team="robots",
    speed=1.0,
    guard=0.0,
    guard_type=None,
    metadata=None,
) -> Path:
    """An ONNX model that is not an export: ``speeds = 0·robots + speed``, ``guards = 0·robots + guard``, with the
    names, element type of ``robots``, adversary dimension, rank, team dimension and metadata given."""
    from onnx import TensorProto, helper, numpy_helper

    from covermove.learning.deploy import MAX_SPEED_KEY

    element = TensorProto.DOUBLE if element is None else element
    guard_type = TensorProto.INT64 if guard_type is None else guard_type
    dims = ["batch", team][:rank]
    robots, zs, speeds, guards = names
    dtype = np.float32 if element == TensorProto.FLOAT else np.float64
    consts = [numpy_helper.from_array(np.array(v, dtype=dtype), f"c_{name}") for name, v in
              (("zero", 0.0), ("speed", speed), ("guard", guard))]  # fmt: skip
    nodes = [helper.make_node("Mul", [robots, "c_zero"], ["nothing"]),
             helper.make_node("Add", ["nothing", "c_speed"], [speeds]),
             helper.make_node("Add", ["nothing", "c_guard"], ["guard_value"]),
             helper.make_node("Cast", ["guard_value"], [guards], to=guard_type)]  # fmt: skip
    graph = helper.make_graph(
        nodes, "foreign",
        [helper.make_tensor_value_info(robots, element, dims),
         helper.make_tensor_value_info(zs, TensorProto.DOUBLE, ["batch", adversaries])],
        [helper.make_tensor_value_info(speeds, element, dims), helper.make_tensor_value_info(guards, guard_type, dims)],
        consts,
    )  # fmt: skip
    model = helper.make_model(graph, opset_imports=[helper.make_opsetid("", 17)])
    model.ir_version = 8
    helper.set_model_props(model, {MAX_SPEED_KEY: "3.0"} if metadata is None else metadata)
    path.write_bytes(model.SerializeToString())
    return path


def test_onnx_policy_refuses_a_model_that_is_not_an_export(tmp_path):
    """The inputs and outputs are exactly an export's (names, element types, ranks, a fixed adversary count, any batch
    and team size), and the speed bound is known; anything else is one line on load."""
    from onnx import TensorProto

    from covermove.errors import CovermoveError
    from covermove.learning.deploy import OnnxPolicy

    assert OnnxPolicy(foreign(tmp_path / "ok.onnx")).n_adversaries == 3  # the shape of an export is accepted
    cases = [
        (
            {"names": ("x", "adversaries", "speeds", "guards")},
            "expected the inputs robots, adversaries, got x, adversaries",
        ),
        (
            {"names": ("robots", "adversaries", "speeds", "guard")},
            "expected the outputs speeds, guards, got speeds, guard",
        ),
        (
            {"element": TensorProto.FLOAT},
            r"robots must be a tensor\(double\) of rank 2 \(batch, …\), got tensor\(float\)",
        ),
        ({"rank": 1}, "of rank 2"),
        ({"guard_type": TensorProto.INT32}, r"guards must be a tensor\(int64\)"),
        ({"adversaries": "m"}, "adversaries must have a fixed count"),
        ({"team": 4}, r"takes any batch and team size, but robots has the fixed shape \['batch', 4\]"),
        ({"metadata": {}}, "records no covermove.max_speed"),
        ({"metadata": {"covermove.max_speed": "fast"}}, "covermove.max_speed: expected a positive number, got 'fast'"),
    ]
    for k, (change, words) in enumerate(cases):
        with pytest.raises(CovermoveError, match=words):
            OnnxPolicy(foreign(tmp_path / f"{k}.onnx", **change))
    assert OnnxPolicy(foreign(tmp_path / "given.onnx", metadata={}), max_speed=2.0).max_speed == 2.0


@pytest.mark.parametrize(("change", "words"), [
    ({"speed": 1e9}, r"returned the speed 1000000000\.0, outside \[0, max_speed = 3\]"),
    ({"speed": float("nan")}, "returned the speed nan"),
    ({"speed": -0.5}, "returned the speed -0.5"),
    ({"guard": 3.0}, r"returned the guard 3, outside -1\.\.2"),
    ({"guard": -2.0}, "returned the guard -2"),
])  # fmt: skip
def test_onnx_policy_refuses_outputs_outside_the_model(tmp_path, change, words):
    """A foreign model's speed of 1e9 (or NaN, or a guard of an adversary that is not there) is an error, not an
    action; a speed of exactly max_speed and no guard (-1) are actions."""
    from covermove.errors import CovermoveError
    from covermove.learning.deploy import OnnxPolicy

    robots, adversaries = np.zeros((2, 4)), np.full((2, 3), 25.0)
    speeds, guards = OnnxPolicy(foreign(tmp_path / "edge.onnx", speed=3.0, guard=-1.0))(robots, adversaries)
    assert speeds.tolist() == [[3.0] * 4] * 2 and guards.tolist() == [[-1] * 4] * 2
    with pytest.raises(CovermoveError, match=words):
        OnnxPolicy(foreign(tmp_path / "bad.onnx", **change))(robots, adversaries)


def test_onnx_policy_checks_the_positions_it_is_given(exported):
    """NaN, infinite, empty or mis-shaped positions, and the wrong adversary count, are one-line errors (they were
    onnxruntime's own errors, or garbage out); one state may be given as (n,) and (m,)."""
    from covermove.errors import CovermoveError
    from covermove.learning.deploy import OnnxPolicy

    policy = OnnxPolicy(exported[1])
    assert policy.max_speed == load_scenario("M3").max_speed and policy.n_adversaries == 3
    z = np.array([25.0, 20.0, 30.0])
    one = policy(np.array([0.0, 5.0]), z)
    np.testing.assert_array_equal(one[1], policy(np.array([[0.0, 5.0]]), z[None])[1])
    cases = [
        (np.array([np.nan, 1.0]), z, "robots: positions must be finite, got nan"),
        (np.array([np.inf, 1.0]), z, "robots: positions must be finite, got inf"),
        (np.array([1.0, 2.0]), np.array([25.0, -np.inf, 30.0]), "adversaries: positions must be finite"),
        (np.zeros((0, 3)), np.zeros((0, 3)), r"robots: no positions \(shape \(0, 3\)\)"),
        (np.zeros((1, 0)), z[None], "robots: no positions"),
        (np.zeros((2, 3, 4)), z, r"robots: expected positions \(k,\) or \(B, k\), got shape \(2, 3, 4\)"),
        (np.zeros((1, 3)), np.zeros((1, 2)), "exported for 3 adversaries, got 2 position"),
        (np.zeros((2, 3)), np.zeros((3, 3)), "2 state.s. of robots, 3 of adversaries"),
        ("robots", z, "robots: expected numbers, got str"),
    ]
    for robots, adversaries, words in cases:
        with pytest.raises(CovermoveError, match=words):
            policy(robots, adversaries)
    with pytest.raises(CovermoveError, match="exported for 3 adversaries and max_speed 3; M1 has 1 and 3"):
        policy.closed_loop(load_scenario("M1"))


def test_a_team_too_large_for_the_shared_encoder_is_refused_at_once(exported):
    """The encoder's (B, n, n) teammate tensors grow with the square of the team: 10,000 robots would need about 30
    GiB on M3 and are refused with the estimate before any tensor is built, by the policy, by ``observe`` and on the
    command line; the sizes people use (hundreds of robots, 64 in a batch of 256 placements) pass."""
    import time

    from covermove.errors import CovermoveError
    from covermove.learning.policy import LearnedPolicy
    from covermove.learning.runs import load_agent
    from covermove.learning.shared import ACTING_MEMORY_LIMIT_BYTES, acting_bytes

    run, _ = exported
    assert acting_bytes(1, 10_000, 3) / 2**30 == pytest.approx(29.8, abs=0.05)
    assert acting_bytes(1, 500, 3) < acting_bytes(256, 64, 3) < ACTING_MEMORY_LIMIT_BYTES
    start = time.perf_counter()
    with pytest.raises(CovermoveError, match=r"acting for 10,000 robots needs about 29\.8 GiB .* the limit is 4 GiB"):
        LearnedPolicy(run, load_scenario("M3", n_robots=10_000))
    agent, _ = load_agent(run)
    with pytest.raises(CovermoveError, match=r"acting for 256 states of 300 robots needs about 6\.9 GiB"):
        agent.observe(np.zeros((256, 300)), np.tile(load_scenario("M3").reference_positions, (256, 1)))
    assert time.perf_counter() - start < 5
    LearnedPolicy(run, load_scenario("M3", n_robots=300))
    agent.check_acting_size(256, 64)
    out = subprocess.run([sys.executable, "-m", "covermove.cli", "solve", "M3", "--robots", "10000", "--method",
                          f"policy:{run}"], capture_output=True, text=True, timeout=120)  # fmt: skip
    assert out.returncode == 2 and out.stdout == "", out.stderr
    assert out.stderr.count("\n") == 1 and "needs about 29.8 GiB" in out.stderr, out.stderr
    out = subprocess.run([sys.executable, "-m", "covermove.cli", "evaluate", str(run), "--robots", "10000"],
                         capture_output=True, text=True, timeout=120)  # fmt: skip
    assert out.returncode == 2 and out.stderr.count("\n") == 1, out.stderr  # team sizes 1..64 (before any work)


def test_export_refuses_a_central_run_and_a_bad_suffix(tmp_path):
    from covermove.errors import CovermoveError
    from covermove.learning.export import export_onnx

    config = TrainConfig(scenario="M1", num_envs=8, rollout_steps=4, total_steps=32, eval_placements=1, torch_threads=1,
                         hidden=8)  # fmt: skip
    Trainer(config, tmp_path / "central", log=lambda line: None).train(progress_bar=False)
    with pytest.raises(CovermoveError, match="export needs a shared policy"):
        export_onnx(tmp_path / "central", tmp_path / "x.onnx")
    with pytest.raises(CovermoveError, match=r"suffix \.onnx"):
        export_onnx(tmp_path / "central", tmp_path / "x.txt")


@pytest.mark.slow
def test_a_mixed_size_run_beats_full_speed_at_every_size(tmp_path):
    """One shared D-PPO policy trained on teams of 2 and 3 robots at once, in about 20 s on CPU, ends below the
    full-speed plan at every placement and team size, every episode finished."""
    path = tmp_path / "tiny.toml"
    path.write_text(TINY)
    config = TrainConfig(scenario=str(path), policy="shared", algo="dppo", n_robots=(2, 3), num_envs=128,
                         rollout_steps=32,
                         total_steps=150_000, eval_every=100, learning_rate=1e-3, torch_threads=1, seed=3)  # fmt: skip
    summary = Trainer(config, tmp_path / "run", log=lambda line: None).train(progress_bar=False)
    assert summary["finished"] == summary["placements"] == 6
    rows = json.loads((tmp_path / "run" / "evaluation.json").read_text())["rows"]
    assert sorted({row["n_robots"] for row in rows}) == [2, 3]
    for row in rows:
        scenario = load_scenario(str(path), n_robots=row["n_robots"])
        full_speed = solve(scenario, "full-speed", adversary_positions=row["adversary_positions"]).cost
        assert row["cost"] < full_speed - 1.0, (row, full_speed)
        assert row["reference"] == "exact" and row["gap"] >= -1e-9  # integer speeds: never below the optimum


def test_a_mixture_of_radii_gives_each_world_its_own(tmp_path):
    """``observe_radius = (2, inf)``: in each team size half the worlds see teammates within 2, half see them all,
    in every call of the roll-out and of the batch; the run keeps the mixture in config.json and its policy acts
    with the first radius."""
    from covermove.learning.runs import load_agent

    path = tmp_path / "tiny.toml"
    path.write_text(TINY)
    config = TrainConfig(scenario=str(path), policy="shared", algo="dppo", n_robots=(2, 3), observe_radius=(2.0, None),
                         num_envs=8, rollout_steps=3, total_steps=48, eval_placements=1, torch_threads=1)  # fmt: skip
    trainer = Trainer(config, tmp_path / "run", log=lambda line: None)
    for group in trainer.groups:
        np.testing.assert_array_equal(group.radius, [2.0, 2.0, np.inf, np.inf])
    seen = []
    observe = trainer.agent.observe

    def spy(robots, adversaries, radius=None, scenario=None):
        seen.append((len(robots), None if radius is None else np.asarray(radius).copy()))
        return observe(robots, adversaries, radius, scenario)

    trainer.agent.observe = spy
    trainer.collect()
    assert len(seen) == 2 * 3 + 2 + 2  # each group: a call per step, the next value, the batch
    for rows, radius in seen:
        assert radius is not None and len(radius) == rows
        np.testing.assert_array_equal(radius, np.tile([2.0, 2.0, np.inf, np.inf], rows // 4))
    del trainer.agent.observe
    trainer.train(progress_bar=False)
    assert json.loads((tmp_path / "run" / "config.json").read_text())["observe_radius"] == [2.0, None]
    agent, loaded = load_agent(tmp_path / "run")
    assert loaded.radii == (2.0, None) and agent.observe_radius == 2.0
    from covermove.errors import CovermoveError

    refusals = (([2.0, -1.0], "a positive distance"), ([2.0, 2.0], "a radius is listed twice"), ([], r"got \[\]"))
    for bad, words in refusals:
        with pytest.raises(CovermoveError, match=words):
            TrainConfig.from_json({**loaded.to_json(), "observe_radius": bad})


@pytest.mark.slow
def test_cli_trains_evaluates_at_other_sizes_solves_and_exports(tmp_path):
    """The shared policy through the command line: train on 2,3; evaluate at 2-4 (4 held out); solve with 4 robots;
    export; a centralised run cannot act for another team size."""
    path = tmp_path / "tiny.toml"
    path.write_text(TINY)
    env = {**os.environ, "COVERMOVE_CACHE": str(tmp_path / "cache")}

    def cli(*args: str) -> subprocess.CompletedProcess[str]:
        return subprocess.run([sys.executable, "-m", "covermove.cli", *args], capture_output=True, text=True,
                              timeout=300, env=env)  # fmt: skip

    run = tmp_path / "run"
    out = cli("train", str(path), "--policy", "shared", "--robots", "2,3", "--steps", "4096", "--envs", "32",
              "--out", str(run), "--quiet")  # fmt: skip
    assert out.returncode == 0, out.stderr
    out = cli("evaluate", str(run), "--robots", "2-4", "--all-positions", "--json")
    assert out.returncode == 0, out.stderr
    summary = json.loads(out.stdout)
    assert summary["placements"] == 9 and set(summary["sizes"]) == {"2", "3", "4"}
    out = cli("solve", str(path), "--robots", "4", "--method", f"policy:{run}", "--json")
    assert out.returncode == 0, out.stderr
    assert json.loads(out.stdout)["n_robots"] == 4
    out = cli("export", str(run), "-o", str(tmp_path / "team.onnx"))
    assert out.returncode == 0 and (tmp_path / "team.onnx").stat().st_size > 1000, out.stderr
    central = tmp_path / "central"
    assert cli("train", str(path), "--steps", "2048", "--envs", "32", "--out", str(central), "--quiet").returncode == 0
    out = cli("solve", str(path), "--robots", "3", "--method", f"policy:{central}")
    assert out.returncode == 2 and out.stderr.count("\n") == 1
    assert "a centralised policy acts only for the team size it was trained on (2)" in out.stderr, out.stderr
    assert Path(run / "references.json").exists()


@pytest.mark.parametrize("algo", ["dppo", "hppo"])
def test_a_team_that_would_stand_still_sends_on_its_robot_likeliest_to_move(algo, tmp_path):
    """``keep_moving``: a policy whose every robot waits would wait forever (no clock); with the rule the first
    unfinished robot of equal chances goes at its likeliest moving speed (D-PPO: level 2 of bias 5, 0, 1, 0; H-PPO:
    the edge atom, likelier than the Beta), the others wait, and the crossing ends after 3 × 25 steps."""
    from covermove.learning.distributions import BETA, EDGE, STOP
    from covermove.learning.evaluation import roll_out

    scenario = load_scenario("M1", n_robots=3)
    agent = agent_for(scenario, algo, sharp=False)
    with torch.no_grad():
        agent.speed_out.weight.zero_()  # every robot the same chances, wherever it is
        bias = torch.zeros_like(agent.speed_out.bias)
        if algo == "dppo":
            bias[:] = torch.tensor([5.0, 0.0, 1.0, 0.0])
        else:
            bias[2 + STOP], bias[2 + EDGE], bias[2 + BETA] = 5.0, 1.0, 0.0
        agent.speed_out.bias.copy_(bias)
    robots = np.array([[0.0, 10.0, 50.0], [50.0, 10.0, 20.0]])  # robot 2, then robot 0, has finished
    adversaries = np.array([scenario.reference_positions] * 2, dtype=np.float64)
    still, before = agent.decide(robots, adversaries)
    assert (still == 0).all()
    agent.keep_moving = True
    speeds, guards = agent.decide(robots, adversaries)
    edge = agent.edge_speeds(robots, adversaries).numpy()
    go = np.full(2, 2.0) if algo == "dppo" else edge[[0, 1], [0, 1]]
    np.testing.assert_array_equal(speeds, [[go[0], 0, 0], [0, go[1], 0]])
    np.testing.assert_array_equal(guards, before)  # the rule moves a robot; it names no other guard
    crossing = roll_out(agent, scenario, np.array([scenario.reference_positions], dtype=np.float64))
    agent.keep_moving = False
    waiting = roll_out(agent, scenario, np.array([scenario.reference_positions], dtype=np.float64))
    assert crossing.finished[0] and not waiting.finished[0]
    if algo == "dppo":
        assert crossing.steps[0] == 3 * 25  # one robot at a time, at speed 2, over L = 50


def test_a_run_from_before_the_moving_rule_acts_without_it(tmp_path):
    """config.json without ``keep_moving`` (runs measured before the rule) loads with it off; new runs have it."""
    config = TrainConfig(scenario="M1", algo="dppo")
    assert config.keep_moving
    data = config.to_json()
    del data["keep_moving"]
    (tmp_path / "config.json").write_text(json.dumps(data))
    assert TrainConfig.load(tmp_path / "config.json").keep_moving is False
    config.save(tmp_path / "new.json")
    assert TrainConfig.load(tmp_path / "new.json").keep_moving is True
