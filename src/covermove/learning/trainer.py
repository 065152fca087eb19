"""Training: roll-outs on the native vector environment, GAE, PPO updates, evaluation, logs and checkpoints.

One update = ``rollout_steps`` steps of ``num_envs`` worlds (no Python loop per world), then
:func:`covermove.learning.ppo.update`. The step after an episode ends only resets that world; it is dropped
from the batch. Truncation at ``max_steps`` bootstraps the value of the state reached. With ``random_starts``
some episodes begin away from the start (exploring starts, docs/model.md §6.3). Every
``checkpoint_seconds`` the whole state (model, optimiser, random states, the worlds) is written atomically, so a
run killed at any moment resumes from its last checkpoint and, seeded on CPU, continues exactly as it would have.
"""

from __future__ import annotations

import csv
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch

from covermove.envs.route import RouteVectorEnv
from covermove.errors import CovermoveError
from covermove.learning import evaluation, runs
from covermove.learning.advantages import compute_gae
from covermove.learning.agent import upgrade_optimizer_state
from covermove.learning.config import TrainConfig
from covermove.learning.ppo import Batch, update
from covermove.learning.shaping import plain_reward, shaped_reward
from covermove.learning.team import SparseObs
from covermove.scenario import load_scenario, save_scenario

METRIC_FIELDS = (
    "update", "env_steps", "wall_seconds", "steps_per_second", "learning_rate", "entropy_coef",
    "episodes", "episode_cost", "episodes_finished", "policy_loss", "value_loss", "entropy", "approx_kl",
    "clip_fraction", "kl_speed", "kl_guard", "eval_mean_gap", "eval_worst_gap", "eval_finished",
)  # fmt: skip


@dataclass
class Progress:
    """Counters that a checkpoint carries."""

    update: int = 0
    env_steps: int = 0
    wall_seconds: float = 0.0
    last_eval: dict[str, Any] = field(default_factory=dict)


class Trainer:
    """One training run in a run folder (see :mod:`covermove.learning.runs`)."""

    def __init__(self, config: TrainConfig, run_dir: str | Path, resume: bool = False) -> None:
        self.run_dir = Path(run_dir)
        if resume:
            if not (self.run_dir / runs.CHECKPOINT).is_file():
                raise CovermoveError(f"{self.run_dir}: nothing to resume (no {runs.CHECKPOINT})")
            stored = TrainConfig.load(self.run_dir / runs.CONFIG)
            # A resumed run keeps its settings; only the budget may be extended.
            config = TrainConfig(**{**stored.to_json(), "total_steps": config.total_steps, "minutes": config.minutes})
            scenario = runs.run_scenario(self.run_dir)
        else:
            if (self.run_dir / runs.CHECKPOINT).exists():
                raise CovermoveError(f"{self.run_dir}: already holds a run; use --resume or another --out")
            scenario = load_scenario(config.scenario, n_robots=config.n_robots)
        self.config, self.scenario = config, scenario
        self.device = torch.device(config.device)
        if config.device == "cuda" and not torch.cuda.is_available():
            raise CovermoveError("--device cuda: no CUDA device is available to torch")
        if config.torch_threads:
            torch.set_num_threads(config.torch_threads)
        torch.manual_seed(config.seed)
        self.agent, self.team = runs.build(config, scenario)
        self.agent.to(self.device)
        # Adam's update in one pass over each parameter (fused; the same formula, rounded differently).
        self.optimizer = torch.optim.Adam(self.agent.parameters(), lr=config.learning_rate, eps=1e-5, fused=True)
        self.generator = torch.Generator().manual_seed(config.seed)
        mode = "hybrid" if self.team.continuous else "discrete"
        self.envs = RouteVectorEnv(config.num_envs, scenario, action_mode=mode, encoding="scalar")
        self.envs.reset(seed=config.seed)
        self.episode_cost = np.zeros(config.num_envs)
        # Exploring starts: their own random stream, and which worlds' episodes began away from the start.
        self.start_rng = np.random.default_rng([config.seed, 1])
        self.random_start = np.zeros(config.num_envs, dtype=bool)
        self.progress = Progress()
        if resume:
            self._load_checkpoint()
            self.references = runs.read_json(self.run_dir / runs.REFERENCES)
        else:
            self.run_dir.mkdir(parents=True, exist_ok=True)
            config.save(self.run_dir / runs.CONFIG)
            save_scenario(scenario, self.run_dir / runs.SCENARIO)
            rows = evaluation.placements(scenario, config.eval_placements, config.seed)
            self.references = {
                "placements": rows.tolist(),
                "optima": evaluation.reference_costs(scenario, rows),
            }
            runs.write_json(self.run_dir / runs.REFERENCES, self.references)
            with (self.run_dir / runs.METRICS).open("w", newline="") as handle:
                csv.writer(handle).writerow(METRIC_FIELDS)
        self._writer: Any = None
        self._rollout_buffers: dict[str, Any] | None = None

    # ------------------------------------------------------------------ the loop

    def train(self, progress_bar: bool = True) -> dict[str, Any]:
        """Train until the step or time budget is spent; returns the final evaluation summary."""
        config = self.config
        bar = _progress_bar(progress_bar, config.total_steps, self.progress.env_steps)
        last_checkpoint = time.perf_counter()
        session_start = time.perf_counter() - self.progress.wall_seconds
        try:
            while not self._budget_spent(time.perf_counter() - session_start):
                started = time.perf_counter()
                fraction = min(1.0, self.progress.env_steps / config.total_steps)
                if config.minutes:
                    fraction = max(fraction, min(1.0, (time.perf_counter() - session_start) / (60 * config.minutes)))
                lr = config.learning_rate * (1.0 - fraction) if config.anneal_lr else config.learning_rate
                for group in self.optimizer.param_groups:
                    group["lr"] = max(lr, 1e-3 * config.learning_rate)
                entropy_coef = config.entropy_coef + fraction * (config.entropy_coef_final - config.entropy_coef)
                batch, episodes = self._collect(config.random_starts * (1.0 - fraction))
                stats = update(self.agent, self.optimizer, batch, config, entropy_coef, self.generator)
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
                    bar.update(config.batch_size)
                    bar.set_postfix_str(_postfix(row, self.progress.last_eval))
                if time.perf_counter() - last_checkpoint >= config.checkpoint_seconds:
                    self.save_checkpoint()
                    last_checkpoint = time.perf_counter()
        finally:
            if bar is not None:
                bar.close()
        if self.progress.last_eval.get("update") != self.progress.update:
            self.evaluate()
        self.save_checkpoint()
        if self._writer:
            self._writer.close()
        return self.progress.last_eval

    def _budget_spent(self, elapsed: float) -> bool:
        if self.progress.env_steps >= self.config.total_steps:
            return True
        return self.config.minutes is not None and elapsed >= 60 * self.config.minutes

    def _collect(self, random_starts: float = 0.0) -> tuple[Batch, list[tuple[float, bool]]]:
        """One roll-out of ``rollout_steps`` steps in every world; a world that resets starts its next episode
        from random robot positions with probability ``random_starts``. The episodes it returns (cost, finished)
        are those that began at the scenario's start."""
        config, envs, team, agent = self.config, self.envs, self.team, self.agent
        steps, worlds = config.rollout_steps, config.num_envs
        buffers = self._buffers()
        obs, speed, guard = buffers["obs"], buffers["speed"], buffers["guard"]
        log_prob, value = buffers["log_prob"], buffers["value"]
        speed_log_prob, guard_log_prob = buffers["speed_log_prob"], buffers["guard_log_prob"]
        rewards, terminated, ended = np.zeros((steps, worlds)), np.zeros((steps, worlds)), np.zeros((steps, worlds))
        valid = np.zeros((steps, worlds), dtype=bool)
        episodes: list[tuple[float, bool]] = []
        for t in range(steps):
            robots = envs.robot_positions
            obs_t, order = self._observe(robots, obs, t)
            valid[t] = ~envs.autoreset_mask
            action, speed_log_prob[t], guard_log_prob[t], value[t] = agent.sample(obs_t)
            torch.add(speed_log_prob[t], guard_log_prob[t], out=log_prob[t])
            speed[t], guard[t] = action.speed, action.guard
            _, reward, term, trunc, info = envs.step(team.env_action(action, order))
            cost = -reward
            if config.shaping:
                rewards[t] = shaped_reward(
                    cost, robots, info["robot_positions"], term, config.gamma, config.terminal_reward,
                    config.progress_coef, config.reward_scale,
                )  # fmt: skip
            else:
                rewards[t] = plain_reward(cost, config.reward_scale)
            terminated[t], ended[t] = term, term | trunc
            self.episode_cost += np.where(valid[t], cost, 0.0)
            for k in np.flatnonzero(term | trunc):
                if not self.random_start[k]:
                    episodes.append((float(self.episode_cost[k]), bool(term[k])))
                self.episode_cost[k] = 0.0
            if random_starts > 0:
                self._explore_starts(info["reset_only"], random_starts)
        with torch.no_grad():
            next_obs, _ = team.state(envs.robot_positions, envs.adversary_positions, self.device)
            next_value = agent.get_value(next_obs).cpu()
        advantages, returns = compute_gae(
            torch.as_tensor(rewards, dtype=torch.float32),
            value,
            torch.as_tensor(terminated, dtype=torch.float32),
            torch.as_tensor(ended, dtype=torch.float32),
            next_value,
            config.gamma,
            config.gae_lambda,
        )
        keep = torch.as_tensor(valid.reshape(-1))
        device = self.device

        def kept(tensor: torch.Tensor) -> torch.Tensor:
            return tensor.reshape(steps * worlds, *tensor.shape[2:])[keep].to(device)

        flat_obs = SparseObs(kept(obs.index), kept(obs.weight)) if isinstance(obs, SparseObs) else kept(obs)
        batch = Batch(
            obs=flat_obs,
            speed=kept(speed),
            guard=kept(guard),
            log_prob=kept(log_prob),
            value=kept(value),
            advantage=kept(advantages),
            ret=kept(returns),
            head_log_probs=(kept(speed_log_prob), kept(guard_log_prob)),
        )
        return batch, episodes

    def _explore_starts(self, reset: np.ndarray, probability: float) -> None:
        """Of the worlds that have just reset, each with ``probability`` starts away from the start: each of its
        robots, independently with probability 1/2, moves to a random integer position in ``[0, L)`` (the others
        stay at their start, so that a team often sees teammates ahead of it)."""
        rows = np.flatnonzero(reset)
        if not rows.size:
            return
        chosen = self.start_rng.random(rows.size) < probability
        self.random_start[rows] = chosen
        mask = np.zeros(self.config.num_envs, dtype=bool)
        mask[rows[chosen]] = True
        if mask.any():
            shape = (self.config.num_envs, self.team.n)
            anywhere = np.floor(self.start_rng.uniform(0, self.scenario.route_length, shape))
            moves = self.start_rng.random(shape) < 0.5
            self.envs.place_robots(np.where(moves, anywhere, self.scenario.start_positions), mask)

    def _buffers(self) -> dict[str, Any]:
        """The roll-out's storage on the CPU, allocated once and refilled by every roll-out (the batch it gives
        to the update is a copy)."""
        if self._rollout_buffers is None:
            config, team = self.config, self.team
            shape = (config.rollout_steps, config.num_envs)
            if team.sparse:
                width = team.sparse_width
                obs: Any = SparseObs(torch.zeros(shape + (width,), dtype=torch.long), torch.zeros(shape + (width,)))
            else:
                obs = torch.zeros(shape + (team.obs_dim,))
            self._rollout_buffers = {
                "obs": obs,
                "speed": torch.zeros(shape + (team.n,)),
                "guard": torch.zeros(shape + (team.n,), dtype=torch.long),
                **{name: torch.zeros(shape) for name in ("log_prob", "value", "speed_log_prob", "guard_log_prob")},
            }
        return self._rollout_buffers

    def _observe(self, robots: np.ndarray, obs: Any, t: int) -> tuple[Any, np.ndarray | None]:
        """Step ``t``'s observation, written into the roll-out's storage; returns it on the device, and the order."""
        team = self.team
        order = team.order(robots) if team.sort_robots else None
        adversaries = self.envs.adversary_positions
        if isinstance(obs, SparseObs):
            team.observe_sparse(robots, adversaries, order, out=(obs.index[t].numpy(), obs.weight[t].numpy()))
            return obs[t].to(self.device), order
        obs[t] = torch.from_numpy(team.observe(robots, adversaries, order))
        return obs[t].to(self.device), order

    # ------------------------------------------------------------------ evaluation and logs

    def evaluate(self) -> dict[str, Any]:
        """The deterministic policy at every evaluation placement; written to ``evaluation.json``."""
        self.agent.eval()
        rows = np.array(self.references["placements"], dtype=np.float64)
        result = evaluation.roll_out(self.agent, self.team, rows, self.device)
        self.agent.train()
        summary = evaluation.summarise(result, self.references["optima"])
        summary.update(update=self.progress.update, env_steps=self.progress.env_steps,
                       wall_seconds=round(self.progress.wall_seconds, 3))  # fmt: skip
        runs.write_json(self.run_dir / runs.EVALUATION, summary)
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
        envs = self.envs
        state = {
            "model": self.agent.state_dict(),
            "optimizer": self.optimizer.state_dict(),
            "torch_rng": torch.get_rng_state(),
            "generator": self.generator.get_state(),
            "env_rng": envs.np_random.bit_generator.state,
            "start_rng": self.start_rng.bit_generator.state,
            "worlds": {
                "positions": torch.from_numpy(envs._positions.copy()),
                "adversaries": torch.from_numpy(envs._adversaries.copy()),
                "steps": torch.from_numpy(envs._steps.copy()),
                "autoreset": torch.from_numpy(envs._autoreset.copy()),
                "episode_cost": torch.from_numpy(envs._episode_cost.copy()),
                "learner_episode_cost": torch.from_numpy(self.episode_cost.copy()),
                "random_start": torch.from_numpy(self.random_start.copy()),
            },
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
        state = runs.load_torch(self.run_dir / runs.CHECKPOINT)
        try:
            optimizer = state["optimizer"]
            if "input" not in state["model"]:  # the earlier layout: separate first layers for actor and critic
                optimizer = upgrade_optimizer_state(optimizer, self.config.layers)
            self.agent.load_state_dict(state["model"])
            self.optimizer.load_state_dict(optimizer)
            torch.set_rng_state(state["torch_rng"])
            self.generator.set_state(state["generator"])
            self.envs.np_random.bit_generator.state = state["env_rng"]
            worlds = state["worlds"]
            envs = self.envs
            envs._positions[:] = worlds["positions"].numpy()
            envs._adversaries[:] = worlds["adversaries"].numpy()
            envs._steps[:] = worlds["steps"].numpy()
            envs._autoreset[:] = worlds["autoreset"].numpy()
            envs._episode_cost[:] = worlds["episode_cost"].numpy()
            self.episode_cost[:] = worlds["learner_episode_cost"].numpy()
            if "start_rng" in state:  # absent from checkpoints written before exploring starts
                self.start_rng.bit_generator.state = state["start_rng"]
                self.random_start[:] = worlds["random_start"].numpy()
            p = state["progress"]
            self.progress = Progress(p["update"], p["env_steps"], p["wall_seconds"], dict(p["last_eval"]))
        except (KeyError, RuntimeError, ValueError, TypeError) as exc:
            raise CovermoveError(f"{self.run_dir / runs.CHECKPOINT}: does not fit this run ({exc})") from None
        _trim_metrics(self.run_dir / runs.METRICS, self.progress.update)


def _trim_metrics(path: Path, update: int) -> None:
    """Drop the metric rows written after the checkpoint (they will be written again)."""
    from covermove.io import write_text_atomic

    if not path.exists():
        return
    lines = path.read_text().splitlines()
    kept = [lines[0]] + [line for line in lines[1:] if line and int(line.split(",", 1)[0]) <= update]
    write_text_atomic(path, "\n".join(kept) + "\n")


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
        parts.append(f"gap {100 * gap:.1f}%")
    elif last_eval:
        parts.append(f"finished {last_eval.get('finished')}/{last_eval.get('placements')}")
    return ", ".join(parts)


def _progress_bar(enabled: bool, total: int, done: int) -> Any:
    if not enabled:
        return None
    try:
        from tqdm import tqdm
    except ImportError:
        return None
    return tqdm(total=total, initial=done, unit="step", unit_scale=True, dynamic_ncols=True, leave=True)


def train(config: TrainConfig, run_dir: str | Path, resume: bool = False, progress_bar: bool = True) -> dict:
    """Train a D-PPO or H-PPO team (see :class:`Trainer`); returns the final evaluation summary."""
    return Trainer(config, run_dir, resume).train(progress_bar)


__all__ = ["METRIC_FIELDS", "Trainer", "train"]
