"""Throughput of the native ``RouteVectorEnv`` against ``SyncVectorEnv`` of single ``RouteEnv`` (env-steps/s).

Discrete actions, weighted-hot observations, presets M1–M3, 1024 environments by default; random actions are
sampled before the timed loops and cycled. The native env is timed in several rounds (the median is reported,
which is robust on a shared machine); ``SyncVectorEnv`` is slow at this width and is timed over a few steps.
Writes a markdown section to ``benchmarks/results/vector_env.md`` (atomically) and prints it.

    .venv/bin/python benchmarks/vector_env.py [--num-envs 1024] [--native-seconds 1.5] [--sync-steps 20]
"""

from __future__ import annotations

import argparse
import datetime as dt
import os
import platform
import statistics
import time
from pathlib import Path

import gymnasium as gym
import numpy as np

from covermove.envs.route import RouteEnv, RouteVectorEnv
from covermove.files import write_text_atomic
from covermove.route import cost
from covermove.route.scenario import load_scenario

SCENARIOS = ("M1", "M2", "M3")
RESULTS = Path(__file__).resolve().parent / "results" / "vector_env.md"
ACTION_BATCHES = 64


def sample_actions(envs: gym.vector.VectorEnv, seed: int) -> list[np.ndarray]:
    envs.action_space.seed(seed)
    return [envs.action_space.sample() for _ in range(ACTION_BATCHES)]


def bench_native(scenario: str, num_envs: int, seconds: float, rounds: int = 5) -> float:
    """Median env-steps/s over ``rounds`` rounds of about ``seconds / rounds`` each."""
    envs = RouteVectorEnv(num_envs, scenario=scenario, action_mode="discrete", encoding="weighted_hot")
    envs.reset(seed=0)
    actions = sample_actions(envs, 0)
    start = time.perf_counter()
    for i in range(20):  # warm-up, and a step-time estimate for sizing the rounds
        envs.step(actions[i % ACTION_BATCHES])
    per_step = (time.perf_counter() - start) / 20
    steps = max(10, int(seconds / rounds / per_step))
    rates = []
    for _ in range(rounds):
        start = time.perf_counter()
        for i in range(steps):
            envs.step(actions[i % ACTION_BATCHES])
        rates.append(steps * num_envs / (time.perf_counter() - start))
    envs.close()
    return statistics.median(rates)


def breakdown(scenario: str, num_envs: int, steps: int = 300) -> tuple[float, float, float]:
    """Microseconds per native step: the whole ``step``, its ``cost.transition`` call and its observation encoding,
    timed on the same states and actions (best of 3 rounds)."""
    envs = RouteVectorEnv(num_envs, scenario=scenario, action_mode="discrete", encoding="weighted_hot")
    envs.reset(seed=0)
    actions = sample_actions(envs, 0)
    states = []
    for i in range(steps):
        states.append((envs.robot_positions, envs.adversary_positions, actions[i % ACTION_BATCHES]))
        envs.step(actions[i % ACTION_BATCHES])
    n, sc, core = envs.core.n, envs.scenario, envs.core

    def timed(fn) -> float:
        best = float("inf")
        for _ in range(3):
            start = time.perf_counter()
            for state in states:
                fn(*state)
            best = min(best, (time.perf_counter() - start) / steps * 1e6)
        return best

    envs.reset(seed=0)
    whole = timed(lambda s, z, a: envs.step(a))
    model = timed(lambda s, z, a: cost.transition(sc, s, a[:, :n], z, a[:, n:]))
    encode = timed(lambda s, z, a: core.encode(s, z))
    return whole, model, encode


def bench_sync(scenario: str, num_envs: int, steps: int) -> float:
    """Env-steps/s of ``SyncVectorEnv`` of ``num_envs`` single environments over ``steps`` steps."""
    loaded = load_scenario(scenario)

    def make_one() -> RouteEnv:
        return RouteEnv(scenario=loaded, action_mode="discrete", encoding="weighted_hot")

    envs = gym.vector.SyncVectorEnv([make_one] * num_envs)
    envs.reset(seed=0)
    actions = sample_actions(envs, 0)
    for i in range(2):  # warm-up
        envs.step(actions[i])
    start = time.perf_counter()
    for i in range(steps):
        envs.step(actions[i % ACTION_BATCHES])
    rate = steps * num_envs / (time.perf_counter() - start)
    envs.close()
    return rate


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
    parser.add_argument("--num-envs", type=int, default=1024)
    parser.add_argument("--native-seconds", type=float, default=1.5, help="timed stepping per scenario (native)")
    parser.add_argument("--sync-steps", type=int, default=20, help="timed steps per scenario (SyncVectorEnv)")
    parser.add_argument("--output", type=Path, default=RESULTS)
    args = parser.parse_args()

    load = os.getloadavg()[0]
    rows = []
    for scenario in SCENARIOS:
        native = bench_native(scenario, args.num_envs, args.native_seconds)
        sync = bench_sync(scenario, args.num_envs, args.sync_steps)
        split = breakdown(scenario, args.num_envs)
        rows.append((scenario, native, sync, split))
        print(f"{scenario}: native {native:,.0f}  sync {sync:,.0f}  ratio {native / sync:,.0f}x", flush=True)

    now = dt.datetime.now(dt.UTC).strftime("%Y-%m-%d %H:%M UTC")
    lines = [
        "## Vector environment throughput",
        "",
        f"{now}; {cpu_model()}, nproc {os.cpu_count()}, load average {load:.2f} at start; "
        f"Python {platform.python_version()}, numpy {np.__version__}, gymnasium {gym.__version__}.",
        "",
        f"`covermove/Route-v0`, discrete actions, weighted-hot observations, {args.num_envs} environments, random "
        f"actions sampled before timing. Native: median of 5 rounds, {args.native_seconds:g} s of stepping in all; "
        f"`SyncVectorEnv` of single `RouteEnv`: {args.sync_steps} steps.",
        "",
        "| scenario | native `RouteVectorEnv` (env-steps/s) | `SyncVectorEnv` (env-steps/s) | ratio |",
        "|---|---:|---:|---:|",
    ]
    lines += [f"| {s} | {native:,.0f} | {sync:,.0f} | {native / sync:,.0f}× |" for s, native, sync, _ in rows]
    lines += [
        "",
        "Where a native step's time goes (µs per step of all the environments; best of 3 rounds over the same states;"
        " the parts are timed alone, so they need not add up exactly):",
        "",
        "| scenario | `RouteVectorEnv.step` | `cost.transition` | `encoding.multi_weighted_hot` | the rest |",
        "|---|---:|---:|---:|---:|",
    ]
    lines += [
        f"| {s} | {whole:.0f} | {model:.0f} ({model / whole:.0%}) | {encode:.0f} ({encode / whole:.0%}) "
        f"| {whole - model - encode:.0f} |"
        for s, _, _, (whole, model, encode) in rows
    ]
    text = "\n".join(lines) + "\n"
    write_text_atomic(args.output, text)
    print()
    print(text, end="")


if __name__ == "__main__":
    main()
