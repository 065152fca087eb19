"""Which observation a shared-parameter MAPPO actor learns from: TorchRL's MAPPO recipe on ``RouteTorchEnv``.

For each agent view (``agent_view`` × ``robot_index``, docs/environments.md) and seed: a shared-parameter actor
(``MultiAgentMLP(share_params=True)``, :class:`IndependentCategoricals` heads), a centralised critic, TorchRL's
collector, GAE and ``ClipPPOLoss``, trained on M2 with 3 robots on the paper's reshaped reward (``RouteShaping``,
docs/model.md §6.2; on the plain reward the robots learn to halt, §2.7). Evaluation: the true team cost of the first
episode of 64 seeded worlds under the stochastic and the deterministic actor, beside the exact optimum and the
naive baseline of the same placements. Writes ``benchmarks/results/torchrl_mappo.md`` and prints it.

    .venv/bin/python benchmarks/torchrl_mappo.py [--frames 480000] [--seeds 0 1] [--jobs 2]
"""

from __future__ import annotations

import argparse
import datetime as dt
import multiprocessing
import os
import time
import warnings
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np

RESULTS = Path(__file__).resolve().parent / "results" / "torchrl_mappo.md"
VIEWS = (("team", False), ("team", True), ("own_first", False), ("own_first", True))
WORLDS, EVAL_WORLDS, EVAL_SEED = 32, 64, 123


def make_actor(n_obs: int, n: int, nvec: list[int]):
    import torch
    from tensordict.nn import TensorDictModule
    from torchrl.modules import MultiAgentMLP, ProbabilisticActor

    from covermove.envs.torchrl import IndependentCategoricals

    net = MultiAgentMLP(n_obs, sum(nvec), n, centralised=False, share_params=True, depth=2, num_cells=64,
                        activation_class=torch.nn.Tanh)  # fmt: skip
    logits = TensorDictModule(net, in_keys=[("robot", "observation")], out_keys=[("robot", "logits")])
    return ProbabilisticActor(logits, in_keys=[("robot", "logits")], out_keys=[("robot", "action")],
                              distribution_class=IndependentCategoricals, distribution_kwargs={"nvec": nvec},
                              return_log_prob=True)  # fmt: skip


def evaluate(actor, agent_view: str, robot_index: bool, deterministic: bool) -> tuple[float, float]:
    """Mean true team cost of each world's first episode and the share of them that finished."""
    import torch
    from torchrl.envs.utils import ExplorationType, set_exploration_type

    from covermove.envs.torchrl import RouteTorchEnv

    env = RouteTorchEnv("M2", EVAL_WORLDS, agent_view=agent_view, robot_index=robot_index)
    env.set_seed(EVAL_SEED)
    kind = ExplorationType.DETERMINISTIC if deterministic else ExplorationType.RANDOM
    torch.manual_seed(EVAL_SEED)
    with set_exploration_type(kind), torch.no_grad():
        rollout = env.rollout(env.scenario.max_steps, actor, break_when_any_done=False)
    done = rollout["next", "done"][..., 0]
    first = (done.cumsum(-1) - done.long()) == 0
    cost = -(rollout["next", "robot", "reward"][..., 0, 0] * first).sum(-1)
    finished = rollout["next", "terminated"][..., 0][first & done]
    return float(cost.mean()), float(finished.float().sum() / EVAL_WORLDS)


def train(agent_view: str, robot_index: bool, seed: int, frames: int, lr: float) -> dict:
    warnings.simplefilter("ignore")
    import torch
    from tensordict.nn import TensorDictModule
    from torchrl.envs import TransformedEnv
    from torchrl.modules import MultiAgentMLP
    from torchrl.objectives import ClipPPOLoss, ValueEstimators

    from covermove.envs.torchrl import RouteShaping, RouteTorchEnv

    try:
        from torchrl.collectors import Collector
    except ImportError:  # TorchRL before 0.11
        from torchrl.collectors import SyncDataCollector as Collector

    torch.set_num_threads(1)
    torch.manual_seed(seed)
    base = RouteTorchEnv("M2", WORLDS, agent_view=agent_view, robot_index=robot_index)
    base.set_seed(seed)
    env = TransformedEnv(base, RouteShaping())
    n, n_obs = base.n_agents, base.observation_spec["robot", "observation"].shape[-1]
    actor = make_actor(n_obs, n, [int(base.scenario.max_speed) + 1, base.core.m])
    critic_net = MultiAgentMLP(n_obs, 1, n, centralised=True, share_params=True, depth=2, num_cells=64,
                               activation_class=torch.nn.Tanh)  # fmt: skip
    critic = TensorDictModule(critic_net, in_keys=[("robot", "observation")], out_keys=[("robot", "state_value")])
    loss = ClipPPOLoss(actor, critic, clip_epsilon=0.2, entropy_coeff=0.01, normalize_advantage=False)
    loss.set_keys(reward=("robot", "reward"), action=("robot", "action"), value=("robot", "state_value"),
                  sample_log_prob=("robot", "action_log_prob"), done=("robot", "done"),
                  terminated=("robot", "terminated"))  # fmt: skip
    loss.make_value_estimator(ValueEstimators.GAE, gamma=0.995, lmbda=0.95)
    optimiser = torch.optim.Adam(loss.parameters(), lr)
    start = time.perf_counter()
    collector = Collector(env, actor, frames_per_batch=WORLDS * 50, total_frames=frames)
    for data in collector:
        with torch.no_grad():
            loss.value_estimator(data, params=loss.critic_network_params,
                                 target_params=loss.target_critic_network_params)  # fmt: skip
        flat = data.reshape(-1)
        for _ in range(4):
            for rows in torch.randperm(flat.numel()).split(400):
                terms = loss(flat[rows])
                total = terms["loss_objective"] + terms["loss_critic"] + terms["loss_entropy"]
                optimiser.zero_grad()
                total.backward()
                torch.nn.utils.clip_grad_norm_(loss.parameters(), 1.0)
                optimiser.step()
        collector.update_policy_weights_()
    seconds = time.perf_counter() - start
    stochastic = evaluate(actor, agent_view, robot_index, deterministic=False)
    deterministic = evaluate(actor, agent_view, robot_index, deterministic=True)
    return {"view": agent_view, "index": robot_index, "seed": seed, "seconds": seconds,
            "stochastic": stochastic, "deterministic": deterministic}  # fmt: skip


def references() -> tuple[float, float]:
    """The mean exact optimum and naive baseline over the evaluation worlds' placements."""
    import covermove
    from covermove.envs.torchrl import RouteTorchEnv

    env = RouteTorchEnv("M2", EVAL_WORLDS)
    env.set_seed(EVAL_SEED)
    env.reset()
    placements = [tuple(z) for z in env.adversary_positions]
    costs = {}
    for method in ("exact", "baseline"):
        memo = {z: covermove.solve(covermove.load_scenario("M2", adversary_positions=list(z)), method=method).cost
                for z in set(placements)}  # fmt: skip
        costs[method] = float(np.mean([memo[z] for z in placements]))
    return costs["exact"], costs["baseline"]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=480_000)
    parser.add_argument("--seeds", type=int, nargs="+", default=[0, 1])
    parser.add_argument("--lr", type=float, default=1e-3)
    parser.add_argument("--jobs", type=int, default=2)
    parser.add_argument("--output", type=Path, default=RESULTS)
    args = parser.parse_args()
    load = os.getloadavg()[0]
    runs = [(view, index, seed, args.frames, args.lr) for view, index in VIEWS for seed in args.seeds]
    with ProcessPoolExecutor(args.jobs, mp_context=multiprocessing.get_context("spawn")) as pool:
        futures = [pool.submit(train, *run) for run in runs]
        exact, baseline = references()
        results = [future.result() for future in futures]

    def pct(cost: float) -> str:
        return f"{100 * (cost / exact - 1):+.0f} %"

    now = dt.datetime.now(dt.UTC).strftime("%Y-%m-%d %H:%M UTC")
    lines = [
        "## TorchRL MAPPO on `RouteTorchEnv`: which observation a shared actor learns from",
        "",
        f"{now}; `python benchmarks/torchrl_mappo.py --frames {args.frames} --seeds {' '.join(map(str, args.seeds))}`"
        f" on {os.cpu_count()} cores ({args.jobs} runs at a time, one thread each), load average {load:.2f} at start.",
        f"M2, 3 robots, {args.frames:,} frames per run on the reshaped reward; evaluated on {EVAL_WORLDS} seeded "
        f"worlds (true team cost of each world's first episode). Same placements: exact optimum {exact:.1f}, "
        f"naive baseline {baseline:.1f} ({pct(baseline)}).",
        "",
        "| agent_view | robot_index | seed | stochastic actor: cost (vs exact), finished | deterministic actor |"
        " minutes |",
        "|---|---|---|---|---|---|",
    ]
    for r in results:
        (sc, sf), (dc, df) = r["stochastic"], r["deterministic"]
        lines.append(
            f"| {r['view']} | {r['index']} | {r['seed']} | {sc:.1f} ({pct(sc)}), {sf:.0%} | "
            f"{dc:.1f} ({pct(dc)}), {df:.0%} | {r['seconds'] / 60:.1f} |"
        )
    lines += [
        "",
        "An unfinished episode's cost is not comparable to a crossing's (docs/model.md §2.7): read the cost beside the "
        "share of worlds that finished.",
        "",
    ]
    text = "\n".join(lines)
    from covermove.files import write_text_atomic

    write_text_atomic(args.output, text)
    print(text)


if __name__ == "__main__":
    main()
