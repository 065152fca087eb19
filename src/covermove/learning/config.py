"""Every hyper-parameter of a training run, in one dataclass saved with the run (``config.json``)."""

from __future__ import annotations

import dataclasses
import json
import math
import numbers
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from covermove.errors import CovermoveError

ALGOS = ("hppo", "dppo")
ENCODINGS = ("weighted-hot", "scalar", "relative")


@dataclass(frozen=True)
class TrainConfig:
    """A D-PPO or H-PPO run: the problem, the budget, PPO's settings and the paper's two techniques."""

    scenario: str = "M1"
    """A preset name or the path of a TOML file (the run folder keeps a copy of the scenario)."""
    algo: str = "hppo"
    """``hppo``: a Beta speed in [0, vmax] and a categorical guard per robot; ``dppo``: categorical speed and guard."""
    n_robots: int | None = None
    """Team size (default: the scenario's)."""
    seed: int = 0
    """Seeds torch, the environments' placements and the action samples."""
    total_steps: int = 3_000_000
    """Budget in environment steps (one step of one world); training stops at this or at ``minutes``."""
    minutes: float | None = None
    """Budget in wall-clock minutes of training (evaluation included), if given."""
    num_envs: int = 256
    """Worlds stepped together in the native vector environment."""
    rollout_steps: int = 64
    """Steps per world between two updates (batch = num_envs × rollout_steps)."""
    epochs: int = 4
    """Passes over each batch."""
    minibatches: int = 4
    """Minibatches per pass."""
    learning_rate: float = 3e-4
    """Adam's step size at the start."""
    anneal_lr: bool = True
    """Anneal the step size linearly to 0 over the budget."""
    gamma: float = 0.995
    """Discount (the paper's)."""
    gae_lambda: float = 0.95
    """λ of generalised advantage estimation."""
    clip_coef: float = 0.2
    """PPO's ratio clip."""
    clip_value: bool = True
    """Clip the value update around the old value, as PPO does."""
    value_coef: float = 0.5
    """Weight of the value loss."""
    entropy_coef: float = 0.01
    """Weight of the entropy bonus at the start."""
    entropy_coef_final: float = 0.0
    """Weight of the entropy bonus at the end of the budget (linear schedule)."""
    max_grad_norm: float = 0.5
    """Global gradient-norm clip."""
    normalize_advantages: bool = True
    """Normalise advantages per minibatch."""
    hidden: int = 256
    """Width of the hidden layers of the actor and of the critic."""
    layers: int = 2
    """Hidden layers of the actor and of the critic."""
    encoding: str = "relative"
    """``relative`` (the paper's multi-weighted-hot plus each robot's offset from each adversary, weighted-hot: on
    M1, D-PPO reached +0.3 % over D where the paper's code alone reached +16 % in the same 4 M steps),
    ``weighted-hot`` (the paper's) or ``scalar`` (the paper's ablation: positions / L)."""
    shaping: bool = True
    """The paper's reshaped reward R̃ = −cost + Q + F; ``False`` trains on the plain reward −cost (the ablation)."""
    terminal_reward: float = 10.0
    """q: paid once when every robot has reached L."""
    progress_coef: float = 0.2
    """c of the progress term F = c·Σ_i(γ·s'_i − s_i)."""
    reward_scale: float = 0.05
    """Every training reward is multiplied by this (the paper's 1/20)."""
    speed_margin: float = 0.3
    """H-PPO: the Beta spans speeds ``[−margin·vmax, (1 + margin)·vmax]`` and the environment gets them clipped to
    ``[0, vmax]``, so that standing still and full speed are reachable exactly (a unimodal Beta never puts its mode
    on an end of its interval). The log-probability is that of the stored, unclipped sample. Measured (seed 0,
    exploring starts, 8–10 min): M3 stayed at +12.6 % with 0.1 and crossed one robot at a time with 0.3 (+5.1 %)
    and 0.5 (+3.0 %); M1's intermediate speeds get less precise as the margin grows (mean over D +2.5 % with 0.1,
    +3.5 % with 0.5)."""
    sort_robots: bool = False
    """Present the robots to the network sorted by position (they are interchangeable), actions mapped back.
    Measured on M1 (D-PPO, 4 M steps): sorting converged to a leapfrog at +32 % where robot order reached +16 %,
    so it is off by default."""
    random_starts: float = 0.5
    """Exploring starts: the fraction of training episodes that begin away from the scenario's start (each robot,
    with probability 1/2, at a random integer position in ``[0, L)``); it falls linearly to 0 over the budget.
    Evaluation always starts at the scenario's start. From such starts the team sees, and values, states such as
    "a teammate already guards from L", which a greedy policy never reaches. Measured on M3 (seed 0): D-PPO
    reached +0.6 % with them and stayed at +11.1 % without; H-PPO also needs ``speed_margin`` ≥ 0.3."""
    eval_every: int = 10
    """Evaluate the deterministic policy at every placement every this many updates."""
    eval_placements: int = 64
    """At most this many placements are evaluated (a seeded sample where D is larger)."""
    checkpoint_seconds: float = 60.0
    """Write a checkpoint at least this often (and at the end)."""
    device: str = "cpu"
    """``cpu`` or ``cuda``."""
    torch_threads: int | None = None
    """CPU threads of torch (default: torch's choice)."""

    def __post_init__(self) -> None:
        problems = _problems(self)
        if problems:
            raise CovermoveError(f"training config: {problems[0]}")

    @property
    def batch_size(self) -> int:
        return self.num_envs * self.rollout_steps

    @property
    def minibatch_size(self) -> int:
        return self.batch_size // self.minibatches

    def to_json(self) -> dict[str, Any]:
        return dataclasses.asdict(self)

    @classmethod
    def from_json(cls, data: Any, source: str = "config.json") -> TrainConfig:
        if not isinstance(data, dict):
            raise CovermoveError(f"{source}: expected a JSON object of training settings")
        known = {f.name for f in dataclasses.fields(cls)}
        unknown = sorted(set(data) - known)
        if unknown:
            raise CovermoveError(f"{source}: {unknown[0]}: unknown setting")
        # Runs saved before exploring starts existed trained without them.
        return cls(**{"random_starts": 0.0, **data})

    def save(self, path: Path) -> None:
        from covermove.io import write_text_atomic

        write_text_atomic(path, json.dumps(self.to_json(), indent=1) + "\n")

    @classmethod
    def load(cls, path: Path) -> TrainConfig:
        try:
            data = json.loads(Path(path).read_text())
        except (OSError, ValueError, RecursionError) as exc:
            raise CovermoveError(f"{path}: cannot read the training config ({type(exc).__name__})") from None
        return cls.from_json(data, str(path))


def _problems(c: TrainConfig) -> list[str]:
    """What is wrong with a config, one sentence each."""

    def positive_int(value: Any) -> bool:
        return isinstance(value, numbers.Integral) and not isinstance(value, bool) and value >= 1

    def number(value: Any) -> bool:
        return isinstance(value, numbers.Real) and not isinstance(value, bool) and math.isfinite(value)

    out = []
    if not isinstance(c.scenario, str) or not c.scenario:
        out.append("scenario must be a preset name or a file")
    if c.algo not in ALGOS:
        out.append(f"algo must be one of {', '.join(ALGOS)}, got {c.algo!r}")
    if c.encoding not in ENCODINGS:
        out.append(f"encoding must be one of {', '.join(ENCODINGS)}, got {c.encoding!r}")
    if c.device not in ("cpu", "cuda"):
        out.append(f"device must be cpu or cuda, got {c.device!r}")
    for name in ("total_steps", "num_envs", "rollout_steps", "epochs", "minibatches", "hidden", "layers",
                 "eval_every", "eval_placements"):
        if not positive_int(getattr(c, name)):
            out.append(f"{name} must be a positive integer, got {getattr(c, name)!r}")
    if c.n_robots is not None and not positive_int(c.n_robots):
        out.append(f"n_robots must be a positive integer, got {c.n_robots!r}")
    if c.torch_threads is not None and not positive_int(c.torch_threads):
        out.append(f"torch_threads must be a positive integer, got {c.torch_threads!r}")
    if not isinstance(c.seed, numbers.Integral) or isinstance(c.seed, bool) or c.seed < 0:
        out.append(f"seed must be a non-negative integer, got {c.seed!r}")
    if c.minutes is not None and not (number(c.minutes) and c.minutes > 0):
        out.append(f"minutes must be a positive number, got {c.minutes!r}")
    for name in ("learning_rate", "clip_coef", "max_grad_norm", "reward_scale", "checkpoint_seconds"):
        if not (number(getattr(c, name)) and getattr(c, name) > 0):
            out.append(f"{name} must be a positive number, got {getattr(c, name)!r}")
    for name in ("gamma", "gae_lambda"):
        if not (number(getattr(c, name)) and 0 < getattr(c, name) <= 1):
            out.append(f"{name} must lie in (0, 1], got {getattr(c, name)!r}")
    if not (number(c.random_starts) and 0 <= c.random_starts <= 1):
        out.append(f"random_starts must lie in [0, 1], got {c.random_starts!r}")
    for name in ("value_coef", "entropy_coef", "entropy_coef_final", "terminal_reward", "progress_coef",
                 "speed_margin"):
        if not (number(getattr(c, name)) and getattr(c, name) >= 0):
            out.append(f"{name} must be a non-negative number, got {getattr(c, name)!r}")
    for name in ("anneal_lr", "clip_value", "normalize_advantages", "shaping", "sort_robots"):
        if not isinstance(getattr(c, name), bool):
            out.append(f"{name} must be true or false, got {getattr(c, name)!r}")
    if not out and (c.num_envs * c.rollout_steps) % c.minibatches:
        out.append("num_envs × rollout_steps must be divisible by minibatches")
    return out
