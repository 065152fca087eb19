"""Throughput of the multi-agent paths into TorchRL (env-steps/s: one step of one world, the whole team).

On M2 with 3 robots, discrete actions, weighted-hot observations and random actions: (a) the raw PettingZoo
``RouteParallelEnv``, (b) TorchRL's ``PettingZooWrapper`` around it (``use_mask=True, done_on_any=False``)
and (c) covermove's batched ``RouteTorchEnv``, both stepped by ``step_and_maybe_reset`` (a collector's inner loop,
without a policy) on actions drawn from the action spec beforehand, and,
for reference, (d) the native ``RouteVectorEnv`` under it. Each is timed in several rounds; the median is
reported (robust on a shared machine). Writes ``benchmarks/results/torchrl_env.md`` (atomically) and prints it.

    .venv/bin/python benchmarks/torchrl_env.py [--num-envs 256] [--seconds 2]
"""

from __future__ import annotations

import argparse
import datetime as dt
import os
import platform
import statistics
import time
import warnings
from collections.abc import Callable
from pathlib import Path

import numpy as np

RESULTS = Path(__file__).resolve().parent / "results" / "torchrl_env.md"
SCENARIO = "M2"


def timed(step: Callable[[], int], seconds: float, rounds: int = 5) -> float:
    """Median env-steps/s of ``step`` (which returns the env-steps it took) over ``rounds`` rounds."""
    start, done = time.perf_counter(), 0
    while time.perf_counter() - start < 0.2 or done < 3:  # warm-up, and a rate estimate for sizing the rounds
        done += step()
    per_call = (time.perf_counter() - start) / done
    rates = []
    for _ in range(rounds):
        target = max(1, int(seconds / rounds / per_call))
        start, steps = time.perf_counter(), 0
        while steps < target:
            steps += step()
        rates.append(steps / (time.perf_counter() - start))
    return statistics.median(rates)


def bench_parallel(seconds: float) -> float:
    from covermove.envs.parallel import parallel_env

    env = parallel_env(SCENARIO, action_mode="discrete")
    env.reset(seed=0)
    rng = np.random.default_rng(0)
    pool = [[np.array([rng.integers(0, 4), rng.integers(0, 2)]) for _ in range(3)] for _ in range(64)]
    k = 0

    def step() -> int:
        nonlocal k
        if not env.agents:
            env.reset()
        actions = pool[k % 64]
        env.step({agent: actions[env._index[agent]] for agent in env.agents})
        k += 1
        return 1

    return timed(step, seconds)


def torchrl_loop(env, env_steps: int, seconds: float) -> float:
    """``step_and_maybe_reset`` with random actions drawn from the action spec beforehand (a collector's inner loop
    without the policy)."""
    import torch

    torch.manual_seed(0)
    actions = [env.full_action_spec.rand() for _ in range(64)]
    td = env.reset()
    k = 0

    def step() -> int:
        nonlocal td, k
        td.update(actions[k % 64])
        _, td = env.step_and_maybe_reset(td)
        k += 1
        return env_steps

    return timed(step, seconds)


def bench_wrapper(seconds: float) -> float:
    from torchrl.envs.libs.pettingzoo import PettingZooWrapper

    from covermove.envs.parallel import parallel_env

    env = PettingZooWrapper(parallel_env(SCENARIO, action_mode="discrete"), use_mask=True, done_on_any=False)
    env.set_seed(0)
    return torchrl_loop(env, 1, seconds)


def bench_batched(num_envs: int, seconds: float) -> float:
    from covermove.envs.torchrl import RouteTorchEnv

    env = RouteTorchEnv(SCENARIO, num_envs)
    env.set_seed(0)
    return torchrl_loop(env, num_envs, seconds)


def bench_vector(num_envs: int, seconds: float) -> float:
    from covermove.envs.route import RouteVectorEnv

    envs = RouteVectorEnv(num_envs, SCENARIO, action_mode="discrete")
    envs.reset(seed=0)
    envs.action_space.seed(0)
    actions = [envs.action_space.sample() for _ in range(64)]
    k = 0

    def step() -> int:
        nonlocal k
        envs.step(actions[k % 64])
        k += 1
        return num_envs

    return timed(step, seconds)


def cpu_model() -> str:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or "unknown"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--num-envs", type=int, default=256)
    parser.add_argument("--seconds", type=float, default=2.0, help="timed stepping per environment")
    parser.add_argument("--output", type=Path, default=RESULTS)
    args = parser.parse_args()
    warnings.simplefilter("ignore")  # TorchRL warns that it was tested with another PettingZoo version
    import tensordict
    import torch
    import torchrl

    torch.set_num_threads(1)
    load = os.getloadavg()[0]
    b = args.num_envs
    rows = [
        ("(a) `RouteParallelEnv` (PettingZoo, raw)", bench_parallel(args.seconds)),
        ("(b) `PettingZooWrapper(RouteParallelEnv)`", bench_wrapper(args.seconds)),
        (f"(c) `RouteTorchEnv`, {b} worlds", bench_batched(b, args.seconds)),
        (f"(d) `RouteVectorEnv`, {b} worlds (under (c))", bench_vector(b, args.seconds)),
    ]
    load_after = os.getloadavg()[0]
    now = dt.datetime.now(dt.UTC).strftime("%Y-%m-%d %H:%M UTC")
    lines = [
        "## Multi-agent paths into TorchRL: throughput",
        "",
        f"{now}; {cpu_model()}, nproc {os.cpu_count()}, one torch thread; load average {load:.2f} at start, "
        f"{load_after:.2f} at the end (other jobs share this machine). Python {platform.python_version()}, "
        f"torch {torch.__version__}, torchrl {torchrl.__version__}, tensordict {tensordict.__version__}.",
        f'{SCENARIO}, 3 robots, `action_mode="discrete"`, weighted-hot observations, random actions; median of 5 '
        f"rounds over about {args.seconds:g} s. An env-step is one step of one world (the whole team).",
        "",
        "| environment | env-steps/s |",
        "|---|---:|",
        *(f"| {name} | {rate:,.0f} |" for name, rate in rows),
        "",
        f"`RouteTorchEnv` is {rows[2][1] / rows[1][1]:,.0f}× the `PettingZooWrapper` path.",
        "",
    ]
    text = "\n".join(lines)
    from covermove.files import write_text_atomic

    write_text_atomic(args.output, text)
    print(text)


if __name__ == "__main__":
    main()
