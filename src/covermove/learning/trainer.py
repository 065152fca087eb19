"""Training: roll-outs on the native vector environment, GAE, PPO updates, evaluation, logs and checkpoints.

One update = ``rollout_steps`` steps of ``num_envs`` worlds (no Python loop per world; one vector environment per
team size when the shared policy trains on several), then :func:`covermove.learning.ppo.update`. The step after
an episode ends only resets that world; it is dropped from the batch. Truncation at ``max_steps`` bootstraps the
value of the state reached. With ``random_starts`` some episodes begin away from the start (exploring starts,
docs/model.md §6.3). With ``value_norm`` the critic learns the returns scaled by their running statistics
(:mod:`covermove.learning.value_norm`).

A run owns its folder (:class:`~covermove.locks.FolderLock`) and checks everything — settings, scenario, memory,
device, the folder itself — before it writes anything. Every ``checkpoint_seconds``, and when it is interrupted
(SIGINT or SIGTERM: it finishes the update in progress, then writes), the whole state (model, optimiser, random
states, the worlds) is written atomically, so a run stopped at any moment resumes from its last checkpoint and,
seeded on CPU, continues exactly as it would have.
"""

from __future__ import annotations

import csv
import math
import signal
import sys
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch

from covermove import ruler as references
from covermove.envs.route import RouteVectorEnv
from covermove.errors import CovermoveError, TrainingInterrupted
from covermove.files import read_json, write_json
from covermove.learning import evaluation, runs
from covermove.learning.advantages import compute_gae
from covermove.learning.agent import TeamAgent
from covermove.learning.config import TrainConfig
from covermove.learning.distributions import Action
from covermove.learning.ppo import GroupBatch, update
from covermove.learning.shaping import plain_reward, shaped_reward
from covermove.learning.value_norm import ValueNorm
from covermove.locks import LOCK_NAME, FolderLock
from covermove.route.scenario import Scenario, load_scenario, save_scenario

METRIC_FIELDS = (
    "update", "env_steps", "wall_seconds", "steps_per_second", "learning_rate", "entropy_coef",
    "episodes", "episode_cost", "episodes_finished", "policy_loss", "value_loss", "entropy", "approx_kl",
    "clip_fraction", "kl_speed", "kl_guard", "eval_mean_gap", "eval_worst_gap", "eval_finished",
)  # fmt: skip
STEPS_PER_SECOND_GUESS = 15_000
"""For a step budget, the reference work is weighed against the budget's time at about this rate."""


@dataclass
class Progress:
    """Counters that a checkpoint carries."""

    update: int = 0
    env_steps: int = 0
    wall_seconds: float = 0.0
    last_eval: dict[str, Any] = field(default_factory=dict)


class WorldGroup:
    """The training worlds of one team size: a native vector environment and what the learner tracks about them."""

    def __init__(self, scenario: Scenario, worlds: int, seed: int, radii: tuple[float | None, ...] = (None,)) -> None:
        self.scenario, self.size = scenario, scenario.n_robots
        self.envs = RouteVectorEnv(worlds, scenario, action_mode="hybrid", encoding="scalar")
        self.envs.reset(seed=seed)
        self.episode_cost = np.zeros(worlds)
        self.random_start = np.zeros(worlds, dtype=bool)  # the world's episode began away from the start
        # A mixture of observation radii: the worlds split evenly over them, each keeping its radius (inf: all).
        self.radius: np.ndarray | None = None
        if len(radii) > 1:
            split = np.array_split(np.arange(worlds), len(radii))
            self.radius = np.concatenate(
                [np.full(len(rows), np.inf if r is None else r) for rows, r in zip(split, radii, strict=True)]
            )

    @property
    def worlds(self) -> int:
        return self.envs.num_envs

    def get_state(self) -> dict[str, Any]:
        envs = {k: torch.from_numpy(v) if isinstance(v, np.ndarray) else v for k, v in self.envs.get_state().items()}
        return {"size": self.size, "envs": envs, "episode_cost": torch.from_numpy(self.episode_cost.copy()),
                "random_start": torch.from_numpy(self.random_start.copy())}  # fmt: skip

    def set_state(self, state: Any) -> None:
        if not isinstance(state, dict) or state.get("size") != self.size:
            raise CovermoveError(f"worlds of {self.size} robots: missing or of another team size")
        envs = state.get("envs")
        if not isinstance(envs, dict):
            raise CovermoveError("envs: missing")
        self.envs.set_state({k: v.numpy() if isinstance(v, torch.Tensor) else v for k, v in envs.items()})
        for key, target in (("episode_cost", self.episode_cost), ("random_start", self.random_start)):
            value = state.get(key)
            if not isinstance(value, torch.Tensor) or tuple(value.shape) != target.shape:
                raise CovermoveError(f"{key}: expected {target.shape[0]} values")
            array = value.numpy()
            if array.dtype.kind == "f" and not np.isfinite(array).all():
                raise CovermoveError(f"{key}: values must be finite")
            target[:] = array


class Trainer:
    """One training run in a run folder (see :mod:`covermove.learning.runs`)."""

    def __init__(
        self,
        config: TrainConfig | dict[str, Any],
        run_dir: str | Path,
        resume: bool = False,
        log: Callable[[str], None] | None = None,
    ) -> None:
        if isinstance(config, dict):
            config = TrainConfig.from_json(config, "training config")
        elif not isinstance(config, TrainConfig):
            raise CovermoveError(
                f"training config must be a TrainConfig or a dict of its settings, got {type(config).__name__}"
            )
        if not str(run_dir).strip():
            raise CovermoveError("run folder: empty name (give --out DIR)")
        self.run_dir = Path(run_dir)
        self.log = log if log is not None else (lambda line: print(line, file=sys.stderr))
        self.resumed = resume
        if resume:
            stored = self.stored_config(self.run_dir)
            # A resumed run keeps its settings; only the budget may be extended.
            config = TrainConfig(**{**stored.to_json(), "total_steps": config.total_steps, "minutes": config.minutes})
            scenario = runs.run_scenario(self.run_dir)
        else:
            self._check_new_folder()
            first = config.team_sizes[0] if config.team_sizes else None
            scenario = load_scenario(config.scenario, n_robots=first)
        sizes = config.team_sizes or (scenario.n_robots,)
        self.config, self.scenario, self.sizes = config, scenario, sizes
        self.scenarios = [scenario if k == scenario.n_robots else scenario.with_overrides(n_robots=k) for k in sizes]
        from covermove.solvers import check_crossable

        for each in self.scenarios:
            check_crossable(each)
        runs.check_device(config.device)
        runs.check_size(config, scenario, sizes)
        if config.torch_threads:
            torch.set_num_threads(config.torch_threads)
        self.device = torch.device(config.device)
        torch.manual_seed(config.seed)
        self.agent: TeamAgent = runs.build(config, scenario).to(self.device)
        # Adam's update in one pass over each parameter (fused; the same formula, rounded differently).
        self.optimizer = torch.optim.Adam(self.agent.parameters(), lr=config.learning_rate, eps=1e-5, fused=True)
        self.generator = torch.Generator().manual_seed(config.seed)
        self.value_norm = ValueNorm() if config.value_norm else None
        shares = np.array_split(np.arange(config.num_envs), len(sizes))
        fewest = min(len(share) for share in shares)
        if fewest == 0:
            raise CovermoveError(f"--envs {config.num_envs}: fewer worlds than team sizes ({len(sizes)})")
        if fewest < len(config.radii):
            raise CovermoveError(
                f"--envs {config.num_envs}: fewer worlds per team size than observation radii ({len(config.radii)})"
            )
        self.groups = [
            WorldGroup(each, len(share), config.seed + 7919 * k, config.radii)
            for k, (each, share) in enumerate(zip(self.scenarios, shares, strict=True))
        ]
        self.start_rng = np.random.default_rng([config.seed, 1])  # exploring starts' own random stream
        self.progress = Progress()
        rows = evaluation.placements(scenario, config.eval_placements, config.seed)
        self.placements = rows
        self.lock = FolderLock(self.run_dir, "training run").acquire()
        try:
            if resume:
                self.references = self._stored_references()
                self._load_checkpoint()
            else:
                self._check_new_folder()  # again, now that the folder is ours
                budget = 60 * config.minutes if config.minutes else config.total_steps / STEPS_PER_SECOND_GUESS
                self.reference_plan = [references.choose_method(each, rows, budget) for each in self.scenarios]
                self.references = None
        except BaseException:
            self.lock.release()
            raise
        self._writer: Any = None
        self._stop: int | None = None
        self._phase = "setup"

    # ------------------------------------------------------------------ the run folder

    @staticmethod
    def stored_config(run_dir: Path) -> TrainConfig:
        """The config of the run in ``run_dir`` (validated), or a one-line error saying why it cannot resume."""
        if not (run_dir / runs.CHECKPOINT).is_file():
            raise CovermoveError(f"{run_dir}: nothing to resume (no {runs.CHECKPOINT})")
        return TrainConfig.load(run_dir / runs.CONFIG)

    def _check_new_folder(self) -> None:
        """A new run needs a missing or empty folder: a run is resumed, another folder is never written into."""
        folder = self.run_dir
        if folder.exists() and not folder.is_dir():
            raise CovermoveError(f"{folder}: exists and is not a folder; use another --out")
        if not folder.exists():
            return
        present = [p.name for p in folder.iterdir() if p.name != LOCK_NAME]
        if any(name in runs.RUN_FILES for name in present):
            raise CovermoveError(f"{folder}: already holds a run; continue it with --resume or use another --out")
        if present:
            raise CovermoveError(f"{folder}: not empty and not a run folder; use another --out")

    def _stored_references(self) -> dict[str, Any]:
        path = self.run_dir / runs.REFERENCES
        data = read_json(path)
        sizes = [str(k) for k in self.sizes]
        ok = (
            isinstance(data, dict)
            and isinstance(data.get("placements"), list)
            and isinstance(data.get("references"), dict)
        )
        if ok:
            placements = data["placements"]
            m = self.scenario.n_adversaries
            ok = all(isinstance(r, list) and len(r) == m and all(_finite(v) for v in r) for r in placements)
            for size in sizes if ok else ():
                entries = data["references"].get(size)
                ok = (
                    ok
                    and isinstance(entries, list)
                    and len(entries) == len(placements)
                    and all(
                        isinstance(e, dict) and e.get("method") in references.PREFERENCE and _finite(e.get("cost"))
                        for e in entries
                    )
                )
        if not ok:
            raise CovermoveError(
                f"{path}: expected {{placements: [[z, …], …], references: {{team size: [{{method, cost}}, …]}}}} "
                f"with one reference per placement for the team sizes {', '.join(sizes)}"
            )
        self.placements = np.array(data["placements"], dtype=np.float64).reshape(-1, self.scenario.n_adversaries)
        for row in self.placements:
            self.scenario.check_adversary_positions(row, source=str(path))
        return data

    def _start_run(self, progress_bar: bool) -> None:
        """A new run: the references (with progress), then the folder's files and a first checkpoint."""
        rows = self.placements
        table: dict[str, list[dict[str, Any]]] = {}
        for each, (method, note) in zip(self.scenarios, self.reference_plan, strict=True):
            self.log(f"references for {each.n_robots} robots: {note}")
            table[str(each.n_robots)] = references.compute(each, rows, method, progress=progress_bar, log=self.log)
        self.config.save(self.run_dir / runs.CONFIG)
        save_scenario(self.scenario, self.run_dir / runs.SCENARIO)
        self.references = {
            "scenario_sha256": runs.scenario_digest(self.run_dir / runs.SCENARIO),
            "placements": rows.tolist(),
            "references": table,
        }
        write_json(self.run_dir / runs.REFERENCES, self.references)
        from covermove.files import write_text_atomic

        write_text_atomic(self.run_dir / runs.METRICS, ",".join(METRIC_FIELDS) + "\n")
        self.save_checkpoint()

    # ------------------------------------------------------------------ the loop

    def train(self, progress_bar: bool = True) -> dict[str, Any]:
        """Train until the step or time budget is spent; returns the final evaluation summary.

        Raises :class:`TrainingInterrupted` after writing a checkpoint when SIGINT or SIGTERM arrives."""
        restore = self._install_signal_handlers()
        bar = None
        try:
            if self.references is None:
                self._start_run(progress_bar)
            self._phase = "training"
            config = self.config
            bar = _progress_bar(progress_bar, config, self.progress)
            last_checkpoint = time.perf_counter()
            session_start = time.perf_counter() - self.progress.wall_seconds
            while not self._budget_spent(time.perf_counter() - session_start) and self._stop is None:
                started = time.perf_counter()
                fraction = min(1.0, self.progress.env_steps / config.total_steps)
                if config.minutes:
                    fraction = max(fraction, min(1.0, (time.perf_counter() - session_start) / (60 * config.minutes)))
                lr = config.learning_rate * (1.0 - fraction) if config.anneal_lr else config.learning_rate
                for group in self.optimizer.param_groups:
                    group["lr"] = max(lr, 1e-3 * config.learning_rate)
                entropy_coef = config.entropy_coef + fraction * (config.entropy_coef_final - config.entropy_coef)
                batches, episodes = self._collect(config.random_starts * (1.0 - fraction))
                stats = update(self.agent, self.optimizer, batches, config, entropy_coef, self.generator)
                self.progress.update += 1
                self.progress.env_steps += config.batch_size
                self.progress.wall_seconds = time.perf_counter() - session_start
                row = {
                    "update": self.progress.update,
                    "env_steps": self.progress.env_steps,
                    "wall_seconds": round(self.progress.wall_seconds, 3),
                    "steps_per_second": round(config.batch_size / (time.perf_counter() - started)),
                    "learning_rate": lr,
                    "entropy_coef": entropy_coef,
                    "episodes": len(episodes),
                    "episode_cost": _mean([c for c, done in episodes if done]),  # crossings only
                    "episodes_finished": float(np.mean([f for _, f in episodes])) if episodes else "",
                    "policy_loss": stats["policy"],
                    "value_loss": stats["value"],
                    "entropy": stats["entropy"],
                    "approx_kl": stats["kl"],
                    "clip_fraction": stats["clip"],
                    "kl_speed": stats["kl_speed"],
                    "kl_guard": stats["kl_guard"],
                }
                if self.progress.update % config.eval_every == 0 or self._budget_spent(
                    time.perf_counter() - session_start
                ):
                    summary = self.evaluate()
                    row.update(
                        eval_mean_gap=_blank(summary["mean_gap"]),
                        eval_worst_gap=_blank(summary["worst_gap"]),
                        eval_finished=summary["finished"] / summary["placements"],
                    )
                self._log(row)
                if bar is not None:
                    bar.update(config.batch_size if bar.unit == "step" else round(self.progress.wall_seconds) - bar.n)
                    bar.set_postfix_str(_postfix(row, self.progress.last_eval))
                if time.perf_counter() - last_checkpoint >= config.checkpoint_seconds:
                    self.save_checkpoint()
                    last_checkpoint = time.perf_counter()
            if self._stop is not None:
                self.save_checkpoint()
                raise TrainingInterrupted(self._stop, self.progress.update, self.run_dir)
            if self.progress.last_eval.get("update") != self.progress.update:
                self.evaluate()
            self.save_checkpoint()
            return self.progress.last_eval
        finally:
            if bar is not None:
                bar.close()
            restore()
            if self._writer:
                self._writer.close()
                self._writer = None
            self.lock.release()

    def close(self) -> None:
        """Give the run folder back without training (a trainer that is not trained)."""
        self.lock.release()

    def _install_signal_handlers(self) -> Callable[[], None]:
        """SIGINT and SIGTERM: during training, finish the update, write a checkpoint and stop (a second signal
        stops at once); during set-up, stop at once (nothing is written yet). Only in the main thread."""
        if threading.current_thread() is not threading.main_thread():
            return lambda: None

        def handler(signum: int, frame: Any) -> None:
            if self._phase != "training" or self._stop is not None:
                interrupt = KeyboardInterrupt()
                interrupt.signum = signum  # the CLI names the signal and exits with 128 + signum
                raise interrupt
            self._stop = signum
            self.log(
                f"{signal.Signals(signum).name}: stopping after this update (a checkpoint follows); again to abort"
            )

        previous = {s: signal.signal(s, handler) for s in (signal.SIGINT, signal.SIGTERM)}

        def restore() -> None:
            for s, old in previous.items():
                signal.signal(s, old)

        return restore

    def _budget_spent(self, elapsed: float) -> bool:
        if self.progress.env_steps >= self.config.total_steps:
            return True
        return self.config.minutes is not None and elapsed >= 60 * self.config.minutes

    def _collect(self, random_starts: float = 0.0) -> tuple[list[GroupBatch], list[tuple[float, bool]]]:
        """One roll-out of ``rollout_steps`` steps in every world; a world that resets starts its next episode from
        random robot positions with probability ``random_starts``. The episodes it returns (cost, finished) are those
        that began at the scenario's start."""
        config, agent = self.config, self.agent
        steps = config.rollout_steps
        episodes: list[tuple[float, bool]] = []
        stores = [_Rollout(steps, group, agent) for group in self.groups]
        for t in range(steps):
            for group, store in zip(self.groups, stores, strict=True):
                envs = group.envs
                robots, adversaries = envs.robot_positions, envs.adversary_positions
                store.robots[t], store.adversaries[t] = robots, adversaries
                store.valid[t] = ~envs.autoreset_mask
                obs, context = agent.observe(robots, adversaries, group.radius)
                action, speed_lp, guard_lp = agent.sample(obs)
                store.keep(t, action, speed_lp, guard_lp, robots < group.scenario.route_length)
                speeds, guards = agent.robot_actions(action, context)
                _, reward, term, trunc, info = envs.step({"speed": speeds, "guard": guards})
                cost = -reward
                if config.shaping:
                    store.rewards[t] = shaped_reward(
                        cost, robots, info["robot_positions"], term, config.gamma, config.terminal_reward,
                        config.progress_coef, config.reward_scale,
                    )  # fmt: skip
                else:
                    store.rewards[t] = plain_reward(cost, config.reward_scale)
                store.terminated[t], store.ended[t] = term, term | trunc
                group.episode_cost += np.where(store.valid[t], cost, 0.0)
                for k in np.flatnonzero(term | trunc):
                    if not group.random_start[k]:
                        episodes.append((float(group.episode_cost[k]), bool(term[k])))
                    group.episode_cost[k] = 0.0
                if random_starts > 0:
                    self._explore_starts(group, info["reset_only"], random_starts)
        batches = []
        for group, store in zip(self.groups, stores, strict=True):
            with torch.no_grad():
                obs, _ = agent.observe(group.envs.robot_positions, group.envs.adversary_positions, group.radius)
                next_value = agent.value(obs).cpu()
            batches.append(store.batch(next_value, config, self.value_norm))
        if self.value_norm is not None:  # the critic learns the returns normalised by the statistics up to now
            self.value_norm.update(torch.cat([b.ret.reshape(-1) for b in batches]))
            for b in batches:
                b.ret = self.value_norm.normalize(b.ret)
        return batches, episodes

    def _explore_starts(self, group: WorldGroup, reset: np.ndarray, probability: float) -> None:
        """Of the worlds that have just reset, each with ``probability`` starts away from the start: each of its
        robots, independently with probability 1/2, moves to a random integer position in ``[0, L)`` (the others
        stay at their start, so that a team often sees teammates ahead of it)."""
        rows = np.flatnonzero(reset)
        if not rows.size:
            return
        chosen = self.start_rng.random(rows.size) < probability
        group.random_start[rows] = chosen
        mask = np.zeros(group.worlds, dtype=bool)
        mask[rows[chosen]] = True
        if mask.any():
            shape = (group.worlds, group.size)
            anywhere = np.floor(self.start_rng.uniform(0, group.scenario.route_length, shape))
            moves = self.start_rng.random(shape) < 0.5
            group.envs.place_robots(np.where(moves, anywhere, group.scenario.start_positions), mask)

    # ------------------------------------------------------------------ evaluation and logs

    def evaluate(self) -> dict[str, Any]:
        """The deterministic policy at every evaluation placement, for every team size; written to
        ``evaluation.json``."""
        assert self.references is not None
        self.agent.eval()
        rows = np.array(self.references["placements"], dtype=np.float64).reshape(-1, self.scenario.n_adversaries)
        summaries = []
        for each in self.scenarios:
            result = evaluation.roll_out(self.agent, each, rows)
            summaries.append(
                evaluation.summarise(result, self.references["references"][str(each.n_robots)], each.n_robots)
            )
        self.agent.train()
        summary = evaluation.combine(summaries)
        summary.update(update=self.progress.update, env_steps=self.progress.env_steps,
                       wall_seconds=round(self.progress.wall_seconds, 3))  # fmt: skip
        write_json(self.run_dir / runs.EVALUATION, summary)
        self.progress.last_eval = {k: v for k, v in summary.items() if k != "rows"}
        return summary

    def _log(self, row: dict[str, Any]) -> None:
        with (self.run_dir / runs.METRICS).open("a", newline="") as handle:
            csv.writer(handle).writerow([row.get(k, "") for k in METRIC_FIELDS])
        writer = self._tensorboard()
        if writer is not None:
            step = row["env_steps"]
            for key in ("episode_cost", "episodes_finished", "steps_per_second"):
                if row.get(key) not in ("", None):
                    writer.add_scalar(f"charts/{key}", row[key], step)
            for key in ("policy_loss", "value_loss", "entropy", "approx_kl", "clip_fraction", "kl_speed", "kl_guard"):
                writer.add_scalar(f"losses/{key}", row[key], step)
            for key in ("eval_mean_gap", "eval_worst_gap", "eval_finished"):
                if row.get(key) not in ("", None):
                    writer.add_scalar(f"eval/{key[5:]}", row[key], step)

    def _tensorboard(self) -> Any:
        if self._writer is None:
            try:
                from torch.utils.tensorboard import SummaryWriter
            except ImportError:  # TensorBoard is optional: the CSV log is always written
                self._writer = False
                return None
            self._writer = SummaryWriter(str(self.run_dir / "tb"), purge_step=self.progress.env_steps or None)
        return self._writer or None

    # ------------------------------------------------------------------ checkpoints

    def save_checkpoint(self) -> None:
        state = {
            "model": self.agent.state_dict(),
            "optimizer": self.optimizer.state_dict(),
            "torch_rng": torch.get_rng_state(),
            "generator": self.generator.get_state(),
            "start_rng": self.start_rng.bit_generator.state,
            "value_norm": None if self.value_norm is None else self.value_norm.state_dict(),
            "groups": [group.get_state() for group in self.groups],
            "progress": {
                "update": self.progress.update,
                "env_steps": self.progress.env_steps,
                "wall_seconds": self.progress.wall_seconds,
                "last_eval": self.progress.last_eval,
            },
        }
        runs.save_torch(self.run_dir / runs.CHECKPOINT, state)
        runs.save_torch(self.run_dir / runs.MODEL, self.agent.state_dict())

    def _load_checkpoint(self) -> None:
        path = self.run_dir / runs.CHECKPOINT
        state = runs.load_torch(path)
        if not isinstance(state, dict):
            raise CovermoveError(f"{path}: not a covermove checkpoint")
        runs.load_weights(self.agent, path, state.get("model"))
        key = "optimizer"
        try:
            self.optimizer.load_state_dict(state[key])
            key = "torch_rng"
            torch.set_rng_state(state[key])
            key = "generator"
            self.generator.set_state(state[key])
            key = "start_rng"
            self.start_rng.bit_generator.state = state[key]
        except (KeyError, RuntimeError, ValueError, TypeError) as exc:
            raise CovermoveError(f"{path}: {key}: does not fit this run ({runs.error_detail(exc)})") from None
        if self.value_norm is not None:
            try:
                self.value_norm.load_state_dict(state.get("value_norm"))
            except CovermoveError as exc:
                raise CovermoveError(f"{path}: value_norm: {exc}") from None
        groups = state.get("groups")
        if not isinstance(groups, list) or len(groups) != len(self.groups):
            raise CovermoveError(f"{path}: groups: expected the worlds of {len(self.groups)} team size(s)")
        for k, (group, saved) in enumerate(zip(self.groups, groups, strict=True)):
            try:
                group.set_state(saved)
            except CovermoveError as exc:
                raise CovermoveError(f"{path}: groups[{k}]: {exc}") from None
        p = state.get("progress")
        counters = ("update", "env_steps", "wall_seconds")
        if not isinstance(p, dict) or not all(_finite(p.get(c)) and p[c] >= 0 for c in counters):
            raise CovermoveError(f"{path}: progress: update, env_steps and wall_seconds must be non-negative numbers")
        if not isinstance(p.get("update"), int) or not isinstance(p.get("env_steps"), int):
            raise CovermoveError(f"{path}: progress: update and env_steps must be integers")
        self.progress = Progress(p["update"], p["env_steps"], float(p["wall_seconds"]), dict(p.get("last_eval") or {}))
        _trim_metrics(self.run_dir / runs.METRICS, self.progress.update)


class _Rollout:
    """The storage of one roll-out of one :class:`WorldGroup`."""

    def __init__(self, steps: int, group: WorldGroup, agent: TeamAgent) -> None:
        worlds, n, m = group.worlds, group.size, group.scenario.n_adversaries
        self.steps, self.worlds, self.agent = steps, worlds, agent
        self.robots = np.zeros((steps, worlds, n))
        self.adversaries = np.zeros((steps, worlds, m))
        self.valid = np.zeros((steps, worlds), dtype=bool)
        self.rewards, self.terminated, self.ended = (np.zeros((steps, worlds)) for _ in range(3))
        self.actions: list[Action] = []
        self.speed_lp: list[torch.Tensor] = []
        self.guard_lp: list[torch.Tensor] = []
        self.acting = np.zeros((steps, worlds, n), dtype=bool)
        self.radius = None if group.radius is None else np.tile(group.radius, steps)  # every state's, step-major

    def keep(self, t: int, action: Action, speed_lp: torch.Tensor, guard_lp: torch.Tensor, acting: np.ndarray) -> None:
        self.actions.append(action)
        self.speed_lp.append(speed_lp.cpu())
        self.guard_lp.append(guard_lp.cpu())
        self.acting[t] = acting

    def batch(self, next_value: torch.Tensor, config: TrainConfig, value_norm: ValueNorm | None) -> GroupBatch:
        """The roll-out as a batch: GAE over the critic's values (denormalised by ``value_norm`` if given; the
        batch keeps the critic's own outputs, and the returns in the values' scale)."""
        n, m = self.robots.shape[-1], self.adversaries.shape[-1]
        obs, _ = self.agent.observe(self.robots.reshape(-1, n), self.adversaries.reshape(-1, m), self.radius)
        with torch.no_grad():  # the critic over the whole roll-out at once
            outputs = self.agent.value(obs).cpu()
        outputs = outputs.reshape(self.steps, self.worlds, *outputs.shape[1:])  # (T, B) or (T, B, n)
        values = outputs if value_norm is None else value_norm.denormalize(outputs)
        if value_norm is not None:
            next_value = value_norm.denormalize(next_value)
        extra = (slice(None), slice(None)) + ((None,) if values.dim() == 3 else ())

        def per_unit(array: np.ndarray) -> torch.Tensor:
            return torch.as_tensor(array, dtype=torch.float32)[extra].expand_as(values)

        advantages, returns = compute_gae(
            per_unit(self.rewards), values, per_unit(self.terminated), per_unit(self.ended), next_value,
            config.gamma, config.gae_lambda,
        )  # fmt: skip
        keep = self.valid.reshape(-1)
        index = torch.from_numpy(np.flatnonzero(keep))
        device = self.agent.device

        def flat(tensors: list[torch.Tensor] | torch.Tensor) -> torch.Tensor:
            stacked = torch.stack(tensors) if isinstance(tensors, list) else tensors
            return stacked.reshape(self.steps * self.worlds, *stacked.shape[2:])[index].to(device)

        modes = [a.mode for a in self.actions]
        action = Action(
            flat([a.speed for a in self.actions]),
            flat([a.guard for a in self.actions]),
            None if modes[0] is None else flat(modes),  # type: ignore[arg-type]
        )
        return GroupBatch(
            obs=obs[index.to(device)],
            action=action,
            speed_log_prob=flat(self.speed_lp),
            guard_log_prob=flat(self.guard_lp),
            acting=torch.from_numpy(self.acting.reshape(-1, n)[keep]).to(device),
            value=flat(outputs),
            advantage=flat(advantages),
            ret=flat(returns),
        )


def _trim_metrics(path: Path, update: int) -> None:
    """Keep the metric rows up to the checkpoint's update (the later ones will be written again). A partial last
    row (a run killed while appending) is dropped; any other malformed row is refused."""
    from covermove.files import write_text_atomic

    if not path.exists():
        raise CovermoveError(f"{path}: missing")
    try:
        text = path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise CovermoveError(f"{path}: unreadable ({type(exc).__name__})") from None
    lines = text.split("\n")
    if lines[0].split(",") != list(METRIC_FIELDS):
        raise CovermoveError(f"{path}: line 1: expected the header {','.join(METRIC_FIELDS)}")
    kept, last = [lines[0]], len(lines) - 1
    for number, line in enumerate(lines[1:], start=2):
        if not line:
            continue
        cells = next(csv.reader([line]))
        good = len(cells) == len(METRIC_FIELDS) and cells[0].isdigit() and number <= last
        if not good:
            if number >= last:  # the final line, unterminated or cut short: written by a run that was killed
                continue
            raise CovermoveError(f"{path}: line {number}: not a row of {len(METRIC_FIELDS)} metrics")
        if int(cells[0]) <= update:
            kept.append(line)
    write_text_atomic(path, "\n".join(kept) + "\n")


def _finite(value: Any) -> bool:
    return isinstance(value, int | float) and not isinstance(value, bool) and math.isfinite(value)


def _mean(values: list[float]) -> Any:
    return float(np.mean(values)) if values else ""


def _blank(value: float | None) -> Any:
    return "" if value is None else value


def _postfix(row: dict[str, Any], last_eval: dict[str, Any]) -> str:
    parts = [f"{row['steps_per_second']:,} steps/s"]
    if row.get("episode_cost") not in ("", None):
        parts.append(f"J {row['episode_cost']:.1f}")
    gap = last_eval.get("mean_gap")
    if gap is not None:
        against = "" if last_eval.get("reference") == "exact" else f" vs {last_eval.get('reference')}"
        parts.append(f"gap {100 * gap:.1f}%{against}")
    elif last_eval:
        parts.append(f"finished {last_eval.get('finished')}/{last_eval.get('placements')}")
    return ", ".join(parts)


def _progress_bar(enabled: bool, config: TrainConfig, progress: Progress) -> Any:
    if not enabled:
        return None
    try:
        from tqdm import tqdm
    except ImportError:
        return None
    if config.minutes is not None and config.total_steps >= 10**12:  # a time budget: the bar counts seconds
        total = round(60 * config.minutes)
        return tqdm(total=total, initial=min(total, round(progress.wall_seconds)), unit="s", dynamic_ncols=True,
                    file=sys.stderr)  # fmt: skip
    return tqdm(total=config.total_steps, initial=progress.env_steps, unit="step", unit_scale=True, dynamic_ncols=True,
                file=sys.stderr)  # fmt: skip


def train(
    config: TrainConfig | dict[str, Any], run_dir: str | Path, resume: bool = False, progress_bar: bool = True
) -> dict[str, Any]:
    """Train a team (see :class:`Trainer`); returns the final evaluation summary."""
    return Trainer(config, run_dir, resume).train(progress_bar)


__all__ = ["METRIC_FIELDS", "Trainer", "TrainingInterrupted", "train"]
