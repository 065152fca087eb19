"""Training: set a run up, then roll out, update, evaluate, log and checkpoint until the budget is spent.

The loop reads like CleanRL's: :func:`covermove.learning.rollout.collect` (roll-outs, rewards, GAE),
:func:`covermove.learning.ppo.update` (PPO), :func:`covermove.learning.evaluation.evaluate` (the deterministic
policy against the references of :mod:`covermove.ruler`); the run folder — its files, metrics and checkpoints — is
:mod:`covermove.learning.runs`'s.

A run owns its folder (:class:`~covermove.locks.FolderLock`) and checks everything — settings, scenario, memory,
device, the folder itself — before it writes anything. Every ``checkpoint_seconds``, and when it is interrupted
(SIGINT or SIGTERM: it finishes the update in progress, then writes), the whole state (model, optimiser, random
states, the worlds) is written atomically, so a run stopped at any moment resumes from its last checkpoint and,
seeded on CPU, continues exactly as it would have.
"""

from __future__ import annotations

import signal
import sys
import threading
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import numpy as np
import torch

from covermove import ruler
from covermove.errors import CovermoveError, TrainingInterrupted
from covermove.files import write_json
from covermove.learning import evaluation, runs
from covermove.learning.agent import TeamAgent
from covermove.learning.config import TrainConfig
from covermove.learning.devices import check_device
from covermove.learning.imitation import Aggregate, labelled
from covermove.learning.imitation import batch as imitation_batch
from covermove.learning.ppo import update
from covermove.learning.rollout import collect, split_worlds
from covermove.learning.route_set import RouteSet
from covermove.learning.runs import METRIC_FIELDS, MetricsLog, Progress
from covermove.learning.teacher import Teacher, teacher_method
from covermove.learning.value_norm import ValueNorm
from covermove.locks import FolderLock
from covermove.route.scenario import load_scenario, save_scenario
from covermove.route.shaping import plain_reward, shaped_reward

STEPS_PER_SECOND_GUESS = 15_000
"""For a step budget, the reference work is weighed against the budget's time at about this rate."""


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
        self.route_set: RouteSet | None = None
        if resume:
            stored = runs.stored_config(self.run_dir)
            # A resumed run keeps its settings; only the budget may be extended.
            config = TrainConfig(**{**stored.to_json(), "total_steps": config.total_steps, "minutes": config.minutes})
            scenario = runs.run_scenario(self.run_dir)
        else:
            runs.check_new_folder(self.run_dir)
            first = config.team_sizes[0] if config.team_sizes else None
            scenario = None if config.route_set else load_scenario(config.scenario, n_robots=first)
        if config.route_set:  # many routes: the agent is built on the first training route
            sizes = config.team_sizes or (3,)
            self.route_set = RouteSet.load(config, sizes, self.run_dir if resume else None)
            scenario = scenario or self.route_set.train[0].with_overrides(n_robots=sizes[0])
        assert scenario is not None
        sizes = config.team_sizes or (scenario.n_robots,)
        self.config, self.scenario, self.sizes = config, scenario, sizes
        self.scenarios = [scenario if k == scenario.n_robots else scenario.with_overrides(n_robots=k) for k in sizes]
        from covermove.solvers import check_crossable

        every = self.scenarios
        if self.route_set is not None:
            every = [t for r in self.route_set.train for t in (r.with_overrides(n_robots=k) for k in sizes)]
            every += self.route_set.cases()
        for each in every:
            check_crossable(each)
        # The worlds' tasks: (key, scenario) per group of worlds — each team size, or each active route and size.
        self.tasks = [(str(each.n_robots), each) for each in self.scenarios]
        self._block: int | None = None
        check_device(config.device)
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
        self.start_rng = np.random.default_rng([config.seed, 1])  # exploring starts' own random stream
        self.progress = Progress()
        self.groups = self._worlds(0)
        self.placements = evaluation.placements(scenario, config.eval_placements, config.seed)
        self.references: dict[int, list[ruler.Reference]] | None = None
        self.route_references: list[ruler.Reference] | None = None  # per held-out case (route and size)
        self.teachers: dict[str, Teacher | None] = {}
        self.aggregates = {key: Aggregate(self._buffer) for key, _ in self.tasks}
        self.teach_rng = np.random.default_rng([config.seed, 2])  # which states are labelled, which are taught
        self.teacher_start: float | None = None  # the budget's fraction spent when the teachers were first ready
        budget = 60 * config.minutes if config.minutes else config.total_steps / STEPS_PER_SECOND_GUESS
        self._budget_seconds = budget
        if config.teacher != "none" and self.route_set is None:  # each size's teacher, chosen before anything is
            # written (a set of routes chooses each route's when the route comes up)
            self._teacher_plan = [
                teacher_method(each, self.placements, config.teacher, budget, _lattice(each)) for each in self.scenarios
            ]
        self.metrics = MetricsLog(self.run_dir)
        self.lock = FolderLock(self.run_dir, "training run").acquire()
        try:
            if resume:
                if self.route_set is not None:
                    self.route_references = runs.read_route_references(self.run_dir, self.route_set.cases())
                    self.references = {}
                else:
                    self.placements, self.references = runs.read_references(self.run_dir, scenario, sizes)
                self._restore(*runs.load_checkpoint(self.run_dir))
                self.metrics.trim(self.progress.update)
            else:
                runs.check_new_folder(self.run_dir)  # again, now that the folder is ours
                cases = self.scenarios if self.route_set is None else self.route_set.cases()
                rows = self.placements if self.route_set is None else None
                self._reference_plan = [
                    ruler.choose(each, rows if rows is not None else _reference_row(each), budget) for each in cases
                ]
        except BaseException:
            self.lock.release()
            raise
        self._stop: int | None = None
        self._phase = "setup"

    # ------------------------------------------------------------------ the loop

    def train(self, progress_bar: bool = True) -> dict[str, Any]:
        """Train until the step or time budget is spent; returns the final evaluation summary.

        Raises :class:`TrainingInterrupted` after writing a checkpoint when SIGINT or SIGTERM arrives."""
        bar = None
        try:
            with self._stop_on_signals():
                if self.references is None:
                    self._start_run(progress_bar)
                if self.config.teacher != "none":
                    self._build_teachers()
                if self.config.torch_threads:  # numba's OpenMP solvers reset OpenMP's thread count, torch's too
                    torch.set_num_threads(self.config.torch_threads)
                self._phase = "training"
                config = self.config
                bar = _progress_bar(progress_bar, config, self.progress)
                last_checkpoint = time.perf_counter()
                session_start = time.perf_counter() - self.progress.wall_seconds
                while not self._budget_spent(time.perf_counter() - session_start) and self._stop is None:
                    started = time.perf_counter()
                    fraction = self._fraction(time.perf_counter() - session_start)
                    lr = config.learning_rate * (1.0 - fraction) if config.anneal_lr else config.learning_rate
                    for group in self.optimizer.param_groups:
                        group["lr"] = max(lr, 1e-3 * config.learning_rate)
                    entropy_coef = config.entropy_coef + fraction * (config.entropy_coef_final - config.entropy_coef)
                    random_starts = config.random_starts * (1.0 - fraction)
                    self._rotate()
                    batches, episodes = self.collect(random_starts)
                    teaching = self._teaching(batches, fraction)
                    stats = update(
                        self.agent, self.optimizer, batches, config, entropy_coef, self.generator, **teaching
                    )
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
                        "imitation_loss": stats.get("imitation_loss", ""),
                        "teacher_agreement": stats.get("teacher_agreement", ""),
                    }
                    spent = self._budget_spent(time.perf_counter() - session_start)
                    if self.progress.update % config.eval_every == 0 or spent:
                        summary = self.evaluate()
                        row.update(
                            eval_mean_gap=_blank(summary["mean_gap"]),
                            eval_worst_gap=_blank(summary["worst_gap"]),
                            eval_finished=summary["finished"] / summary["placements"],
                        )
                    self.metrics.append(row)
                    if bar is not None:
                        done = config.batch_size if bar.unit == "step" else round(self.progress.wall_seconds) - bar.n
                        bar.update(done)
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
            self.metrics.close()
            self.lock.release()

    @property
    def _buffer(self) -> int:
        """Each task's share of the labelled states kept (a set of routes shares them among its active tasks)."""
        if self.route_set is None:
            return self.config.imitation_buffer
        return max(1024, self.config.imitation_buffer // len(self.tasks))

    def _worlds(self, update: int) -> list[Any]:
        """The worlds of update ``update``: one group per team size, or (a set of routes) per active route and size,
        rebuilt where the routes change."""
        if self.route_set is None:
            return split_worlds(self.config, self.scenarios)
        self._block = self.route_set.block(update)
        self.tasks = self.route_set.tasks(update)
        seed = self.config.seed + 104_729 * self._block
        return split_worlds(self.config, [each for _, each in self.tasks], seed=seed)

    def _rotate(self) -> None:
        """A set of routes: at the first update of a block, the next routes take the place of the last (their
        worlds start afresh; the teachers of routes no longer trained on are let go, their labelled states kept
        for the imitation's replay, unless ``imitation_replay`` is 0)."""
        if self.route_set is None or self.route_set.block(self.progress.update) == self._block:
            return
        self.groups = self._worlds(self.progress.update)
        keys = {key for key, _ in self.tasks}
        self.teachers = {k: v for k, v in self.teachers.items() if k in keys}
        if not self.config.imitation_replay:  # nothing replays them: let the others go
            self.aggregates = {k: v for k, v in self.aggregates.items() if k in keys}
        for key in keys:
            self.aggregates.setdefault(key, Aggregate(self._buffer))
        if self.config.teacher != "none":
            self._build_teachers()

    def collect(self, random_starts: float = 0.0) -> tuple[list[Any], list[tuple[float, bool]]]:
        """One roll-out of every world (:func:`covermove.learning.rollout.collect`): the batches for the update and
        the episodes that ended."""
        return collect(self.agent, self.groups, self.config, random_starts, self.start_rng, self.value_norm)

    def close(self) -> None:
        """Give the run folder back without training (a trainer that is not trained)."""
        self.lock.release()

    def budget_spent(self) -> bool:
        """Whether the run has spent its budget (steps, or minutes of training)."""
        return self._budget_spent(self.progress.wall_seconds)

    def _fraction(self, elapsed: float) -> float:
        """How much of the budget is spent after ``elapsed`` seconds of training: of the steps, or of the minutes
        where those run out first."""
        config = self.config
        fraction = min(1.0, self.progress.env_steps / config.total_steps)
        if config.minutes:
            fraction = max(fraction, min(1.0, elapsed / (60 * config.minutes)))
        return fraction

    def _budget_spent(self, elapsed: float) -> bool:
        if self.progress.env_steps >= self.config.total_steps:
            return True
        return self.config.minutes is not None and elapsed >= 60 * self.config.minutes

    def _start_run(self, progress_bar: bool) -> None:
        """A new run: the references (with progress), then the folder's files and a first checkpoint."""
        table: dict[int, list[ruler.Reference]] = {}
        if self.route_set is not None:  # every held-out route at its reference placement, at every team size
            cases = self.route_set.cases()
            methods = ", ".join(dict.fromkeys(ruler.describe(method) for method, _ in self._reference_plan))
            self.log(f"references for {len(cases)} held-out routes and sizes, each at its reference placement: "
                     f"{methods}")  # fmt: skip
            found = [
                ruler.references(each, _reference_row(each), method, progress=False, log=self.log)[0]
                for each, (method, _) in zip(cases, self._reference_plan, strict=True)
            ]
        else:
            for each, (method, note) in zip(self.scenarios, self._reference_plan, strict=True):
                self.log(f"references for {each.n_robots} robots: {note}")
                table[each.n_robots] = ruler.references(each, self.placements, method, progress=progress_bar,
                                                        log=self.log)  # fmt: skip
        self.config.save(self.run_dir / runs.CONFIG)
        save_scenario(self.scenario, self.run_dir / runs.SCENARIO)
        if self.route_set is not None:
            self.route_set.save(self.run_dir)
            runs.write_route_references(self.run_dir, self.route_set.cases(), found)
            self.route_references = found
        else:
            runs.write_references(self.run_dir, self.placements, table)
        self.references = table
        self.metrics.start()
        self.save_checkpoint()

    # ------------------------------------------------------------------ the teacher

    def _build_teachers(self) -> None:
        """Each team size's teacher (from the cache where it is there); its time counts as training time."""
        started = time.perf_counter()
        if self.route_set is not None:  # the active routes' teachers, each at its route's one placement
            for key, each in self.tasks:
                if key not in self.teachers:
                    row = _reference_row(each)
                    method, _ = teacher_method(each, row, self.config.teacher, self._budget_seconds, _lattice(each))
                    self.teachers[key] = None if method is None else Teacher.build(each, row, method, _lattice(each))
            if self.teacher_start is None:
                self.teacher_start = self._fraction(self.progress.wall_seconds)
            return  # built inside the training loop: their time is training time
        for each, (method, note) in zip(self.scenarios, self._teacher_plan, strict=True):
            self.log(f"teacher for {each.n_robots} robots: {note}")
            self.teachers[str(each.n_robots)] = (
                None if method is None else Teacher.build(each, self.placements, method, _lattice(each))
            )
        spent = time.perf_counter() - started
        self.progress.wall_seconds += spent
        self.log(f"teachers ready in {spent:.1f} s (counted as training time)")
        if self.teacher_start is None:  # the schedule of §6.9 runs over what is left of the budget
            self.teacher_start = self._fraction(self.progress.wall_seconds)

    def _teaching(self, batches: list[Any], fraction: float) -> dict[str, Any]:
        """Label a sample of the roll-out's states, aggregate them, and the imitation batches and weights of this
        update: imitation alone for the first ``imitation_phase`` of the budget, then PPO with the imitation term
        falling linearly from ``imitation_coef`` to ``imitation_coef_final``."""
        config = self.config
        if config.teacher == "none":
            return {}
        start = self.teacher_start or 0.0
        taught = (fraction - start) / max(1e-9, 1.0 - start)  # of the budget left once the teachers were ready
        alone = taught < config.imitation_phase
        later = (taught - config.imitation_phase) / max(1e-9, 1.0 - config.imitation_phase)
        weight = 1.0 if alone else config.imitation_coef + later * (config.imitation_coef_final - config.imitation_coef)
        data = []
        replayed = self._replayed() if weight > 0 else []
        share = len(self.tasks)
        rounds = config.imitation_epochs if alone else 1
        samples = -(-config.imitation_samples // share)
        lessons = -(-config.imitation_batch * rounds // (share + len(replayed)))
        for (key, each), batch in zip(self.tasks, batches, strict=True):
            teacher = self.teachers.get(key)
            if teacher is None or batch.robots is None:
                continue
            pick = self.teach_rng.choice(len(batch.robots), size=min(samples, len(batch.robots)),
                                         replace=False)  # fmt: skip
            robots, adversaries = batch.robots[pick], batch.adversaries[pick]
            labels = teacher.label(robots, adversaries)
            target = np.full(len(robots), np.nan)
            if alone and teacher.method == "exact":  # the critic starts from the teacher's returns
                returns, whole = teacher.returns(robots, adversaries, self._reward, config.gamma)
                target = np.where(whole, returns, np.nan)
            aggregate = self.aggregates[key]
            aggregate.add(labelled(robots, adversaries, labels, target))
            sample = aggregate.sample(lessons, self.teach_rng)
            if sample is not None and weight > 0:
                data.append(imitation_batch(self.agent, sample, each))
        for key in replayed:
            sample = self.aggregates[key].sample(lessons, self.teach_rng)
            if sample is not None:
                data.append(imitation_batch(self.agent, sample, self.route_set.task(key)))
        normalize = None if self.value_norm is None else self.value_norm.normalize
        return {
            "imitation": data,
            "imitation_coef": weight,
            "ppo_coef": 0.0 if alone else 1.0,
            "normalize": normalize,
            "epochs": config.epochs * rounds,
            "rollout_epochs": config.epochs if alone and config.imitation_lean else None,
        }

    def _replayed(self) -> list[str]:
        """A set of routes: the earlier (route, size) pairs whose labelled states join this update's imitation, up
        to ``imitation_replay`` of those not trained on now, drawn without replacement."""
        if self.route_set is None or not self.config.imitation_replay:
            return []
        active = {key for key, _ in self.tasks}
        earlier = sorted(key for key, a in self.aggregates.items() if key not in active and len(a))
        if not earlier:
            return []
        count = min(self.config.imitation_replay, len(earlier))
        return [earlier[k] for k in sorted(self.teach_rng.choice(len(earlier), size=count, replace=False))]

    def _reward(self, cost: np.ndarray, before: np.ndarray, after: np.ndarray, done: np.ndarray) -> np.ndarray:
        """The learner's training reward of a step (the teacher's returns are measured in it)."""
        c = self.config
        if c.shaping:
            return shaped_reward(cost, before, after, done, c.gamma, c.terminal_reward, c.progress_coef, c.reward_scale)
        return plain_reward(cost, c.reward_scale)

    @contextmanager
    def _stop_on_signals(self) -> Iterator[None]:
        """SIGINT and SIGTERM: during training, finish the update, write a checkpoint and stop (a second signal
        stops at once); during set-up, stop at once (nothing is written yet). Only in the main thread."""
        if threading.current_thread() is not threading.main_thread():
            yield
            return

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
        try:
            yield
        finally:
            for s, old in previous.items():
                signal.signal(s, old)

    # ------------------------------------------------------------------ evaluation

    def evaluate(self) -> dict[str, Any]:
        """The deterministic policy at every evaluation placement, for every team size; written to
        ``evaluation.json``."""
        assert self.references is not None
        self.agent.eval()
        if self.route_set is not None:
            assert self.route_references is not None
            summary = evaluation.evaluate_routes(self.agent, self.route_set.cases(), self.route_references)
        else:
            summary = evaluation.evaluate(self.agent, self.scenarios, self.placements, self.references)
        self.agent.train()
        summary.update(update=self.progress.update, env_steps=self.progress.env_steps,
                       wall_seconds=round(self.progress.wall_seconds, 3))  # fmt: skip
        write_json(self.run_dir / runs.EVALUATION, summary)
        self.progress.last_eval = {k: v for k, v in summary.items() if k != "rows"}
        return summary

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
            "progress": self.progress.to_json(),
        }
        if self.config.teacher != "none":  # the labelled states and the teacher's random stream
            state["teacher"] = {"rng": self.teach_rng.bit_generator.state, "start": self.teacher_start,
                                "aggregates": {str(k): a.state_dict() for k, a in self.aggregates.items()}}  # fmt: skip
        runs.save_checkpoint(self.run_dir, state, self.agent.state_dict())

    def _restore(self, state: dict[str, Any], progress: Progress) -> None:
        """This trainer's objects from a checkpoint's state; every part that does not fit names the file and the
        key."""
        path = self.run_dir / runs.CHECKPOINT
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
        if self.route_set is not None:  # the worlds of the routes that the checkpoint's last update trained on
            self.groups = self._worlds(max(0, progress.update - 1))
            self.aggregates = {key: Aggregate(self._buffer) for key, _ in self.tasks}
        groups = state.get("groups")
        if not isinstance(groups, list) or len(groups) != len(self.groups):
            raise CovermoveError(f"{path}: groups: expected the worlds of {len(self.groups)} team size(s)")
        for k, (group, saved) in enumerate(zip(self.groups, groups, strict=True)):
            try:
                group.set_state(saved)
            except CovermoveError as exc:
                raise CovermoveError(f"{path}: groups[{k}]: {exc}") from None
        if self.config.teacher != "none":
            taught = state.get("teacher")
            try:
                if not isinstance(taught, dict) or not isinstance(taught.get("aggregates"), dict):
                    raise CovermoveError("expected the teacher's random state and labelled states")
                self.teach_rng.bit_generator.state = taught["rng"]
                start = taught.get("start")
                if start is not None and not (isinstance(start, float) and 0.0 <= start <= 1.0):
                    raise CovermoveError(f"start must be a fraction of the budget, got {start!r}")
                self.teacher_start = start
                if self.route_set is not None:  # every route's labelled states, kept for the replay
                    for k in taught["aggregates"]:
                        self.route_set.task(k)
                        self.aggregates.setdefault(k, Aggregate(self._buffer))
                for k, aggregate in self.aggregates.items():
                    aggregate.load_state_dict(taught["aggregates"].get(str(k)))
            except (CovermoveError, KeyError, TypeError, ValueError) as exc:
                raise CovermoveError(f"{path}: teacher: {runs.error_detail(exc)}") from None
        self.progress = progress


def _reference_row(scenario: Any) -> np.ndarray:
    """A scenario's reference placement as the one row ``(1, m)`` of placements."""
    return np.array([scenario.reference_positions], dtype=np.float64)


def _lattice(scenario: Any) -> int | None:
    """The teacher's speed lattice: the integer speeds (D-PPO's classes), or the ruler's for a fractional vmax."""
    return None if float(scenario.max_speed).is_integer() else ruler.lattice_levels(scenario)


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
