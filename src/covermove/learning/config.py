"""Every setting of a training run, in one dataclass saved with the run (``config.json``).

Each field declares its default, its help text and — for the settings ``covermove train`` exposes — its command-line
flag (:func:`setting`); the CLI builds ``train``'s flags from these declarations, so defaults, choices and help are
written once.
"""

from __future__ import annotations

import dataclasses
import json
import math
import numbers
import re
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from covermove.errors import CovermoveError

ALGOS = ("hppo", "dppo")
POLICIES = ("central", "shared")
CRITICS = ("central", "robot")
CRITIC_ENCODERS = ("own", "actor")
TEAMMATE_POOLS = ("mean", "mean+sum")
ENCODINGS = ("relative", "weighted_hot", "scalar")
DEVICES = ("cpu", "cuda")
MAX_SEED = 2**32 - 1
MAX_TEAM = 64


def setting(default: Any, help: str, flag: str | None = None, choices: tuple[str, ...] | None = None,
            metavar: str | None = None, parse: Callable[[str], Any] | None = None) -> Any:  # fmt: skip
    """A :class:`TrainConfig` field: its default, a help sentence and, for ``covermove train``, its flag (a flag
    ``--no-…`` on a boolean switches it off), choices, metavar and the parser of its command-line text."""
    metadata = {"help": help, "flag": flag, "choices": choices, "metavar": metavar, "parse": parse}
    return dataclasses.field(default=default, metadata=metadata)


def _number(text: str, flag: str, low: float, high: float, closed: bool, kind: str) -> float:
    try:
        value = float(text) if text.isascii() else math.nan
    except ValueError:
        value = math.nan
    ok = (low <= value if closed else low < value) and value <= high
    if not ok:
        raise CovermoveError(f"{flag}: expected {kind}, got {text!r}")
    return value


def _integer(text: str, flag: str, low: int) -> int:
    stripped = text.strip().replace("_", "")
    if not (stripped.isascii() and stripped.isdigit()) or int(stripped) < low:
        kind = "a positive integer" if low == 1 else "a non-negative integer"
        raise CovermoveError(f"{flag}: expected {kind}, got {text!r}")
    return int(stripped)


def flag_parser(f: dataclasses.Field) -> Callable[[str], Any]:
    """How ``covermove train`` reads the text of a field's flag (its own ``parse``, or by its type: integers at
    least 1, numbers above 0, fractions in [0, 1]); the value is then checked again by :class:`TrainConfig`."""
    flag, custom = f.metadata["flag"], f.metadata.get("parse")
    if custom is not None:
        return custom
    kind = str(f.type)
    if kind.startswith("int"):
        low = 0 if f.name == "seed" else 1
        return lambda text: _integer(text, flag, low)
    if f.name == "random_starts":
        return lambda text: _number(text, flag, 0.0, 1.0, True, "a number in [0, 1]")
    if f.name == "entropy_coef":
        return lambda text: _number(text, flag, 0.0, 1e300, True, "a non-negative number")
    if kind.startswith("float"):
        return lambda text: _number(text, flag, 0.0, 1e300, False, "a positive number")
    return str


def parse_team_sizes(text: str) -> int | tuple[int, ...]:
    """``"3"`` → 3; ``"2,3,4"`` or ``"2-4"`` → ``(2, 3, 4)`` (several sizes: the shared policy's mixture)."""
    sizes: list[int] = []
    for part in text.replace(" ", "").split(","):
        match = re.fullmatch(r"(\d+)(?:-(\d+))?", part)
        if not part.isascii() or match is None:
            raise CovermoveError(f"--robots: expected N, N,M,… or N-M with team sizes 1..{MAX_TEAM}, got {text!r}")
        low, high = int(match.group(1)), int(match.group(2) or match.group(1))
        if not 1 <= low <= high <= MAX_TEAM:
            raise CovermoveError(f"--robots: team sizes must lie in 1..{MAX_TEAM} (and N ≤ M in N-M), got {text!r}")
        sizes.extend(range(low, high + 1))
    if len(set(sizes)) != len(sizes):
        raise CovermoveError(f"--robots: a team size is listed twice in {text!r}")
    return sizes[0] if len(sizes) == 1 else tuple(sizes)


def parse_value_norm(text: str) -> bool:
    """``--value-norm``: ``on`` or ``off``."""
    if text not in ("on", "off"):
        raise CovermoveError(f"--value-norm: expected on or off, got {text!r}")
    return text == "on"


def parse_radius(text: str) -> float | None:
    """A positive distance, or ``inf`` (every teammate visible): ``None``."""
    try:
        value = float(text) if text.isascii() else math.nan
    except ValueError:
        value = math.nan
    if value == math.inf:
        return None
    if not (value > 0):
        raise CovermoveError(f"--observe-radius: expected a positive distance or inf, got {text!r}")
    return value


def parse_radii(text: str) -> float | tuple[float | None, ...] | None:
    """``"10"`` → 10.0, ``"inf"`` → ``None``; ``"20,10,inf"`` → ``(20.0, 10.0, None)`` (several radii: the shared
    policy trains on a mixture, each world with one of them)."""
    radii = [parse_radius(part.strip()) for part in text.split(",")]
    if len(set(radii)) != len(radii):
        raise CovermoveError(f"--observe-radius: a radius is listed twice in {text!r}")
    return radii[0] if len(radii) == 1 else tuple(radii)


@dataclass(frozen=True)
class TrainConfig:
    """A D-PPO or H-PPO run: the problem, the learner, the budget, PPO's settings and the paper's two techniques."""

    scenario: str = setting("M1", "a preset name or the path of a TOML file (the run keeps a copy of the scenario)")
    algo: str = setting("hppo", "hppo: continuous speeds (a Beta per robot); dppo: integer speeds (categorical)",
                        "--algo", ALGOS)  # fmt: skip
    policy: str = setting(
        "central",
        "central: the paper's centralised actor-critic for one team size; shared: one per-robot policy for any team "
        "size, each robot acting on its own observation",
        "--policy",
        POLICIES,
    )
    n_robots: int | tuple[int, ...] | None = setting(
        None, "team size (default: the scenario's); the shared policy trains on a mixture, e.g. 2,3,4 or 2-4",
        "--robots", metavar="N|N,M,…", parse=parse_team_sizes,
    )  # fmt: skip
    critic: str = setting(
        "central", "shared policy: a centralised critic over the pooled team (MAPPO), or robot: one per robot (IPPO)",
        "--critic", CRITICS,
    )  # fmt: skip
    critic_encoder: str | None = setting(
        None, "shared policy: actor (its default): the critic reads the actor's encoder (one encoder, trained by both "
        "losses: less work per update); own: the critic has an encoder of its own", "--critic-encoder",
        CRITIC_ENCODERS,
    )  # fmt: skip
    teammates: str | None = setting(
        None, "shared policy: how a robot reads its teammates — mean+sum (the default on a mixture of team sizes): "
        "their offsets averaged and summed, which carries over to sizes never trained on; mean (the default for one "
        "team size): averaged only, which learned teams of 3 and 5 trained alone better (not 8)", "--teammates",
        TEAMMATE_POOLS,
    )  # fmt: skip
    observe_radius: float | tuple[float | None, ...] | None = setting(
        None, "shared policy: each robot sees only the teammates within this distance (default inf: all); several, "
        "e.g. 20,10,5,inf, train on a mixture (the worlds split evenly over them; the run evaluates and exports at "
        "the first)", "--observe-radius", metavar="R|R,R2,…", parse=parse_radii,
    )  # fmt: skip
    seed: int = setting(0, "seeds torch, the placements, the exploring starts and the action samples", "--seed")
    total_steps: int = setting(3_000_000, "budget in environment steps (one step of one world)", "--steps")
    minutes: float | None = setting(None, "budget in wall-clock minutes of training (evaluation included)", "--minutes")
    num_envs: int = setting(256, "worlds stepped together (split evenly over the team sizes)", "--envs")
    rollout_steps: int = setting(64, "steps per world between two updates", "--rollout-steps")
    epochs: int = setting(4, "passes over each batch")
    minibatches: int = setting(4, "minibatches per pass")
    learning_rate: float = setting(3e-4, "Adam's step size at the start", "--lr")
    anneal_lr: bool = setting(True, "anneal the step size linearly to 0 over the budget")
    gamma: float = setting(0.995, "discount (the paper's)")
    gae_lambda: float = setting(0.95, "λ of generalised advantage estimation")
    clip_coef: float = setting(0.2, "PPO's ratio clip")
    clip_value: bool = setting(True, "clip the value update around the old value, as PPO does")
    value_coef: float = setting(0.5, "weight of the value loss")
    entropy_coef: float = setting(0.01, "weight of the entropy bonus at the start", "--entropy-coef")
    entropy_coef_final: float = setting(0.0, "weight of the entropy bonus at the end of the budget (linear schedule)")
    max_grad_norm: float = setting(0.5, "global gradient-norm clip")
    normalize_advantages: bool = setting(True, "normalise advantages per minibatch")
    value_norm: bool = setting(
        False, "on: the critic learns its targets normalised by their running mean and deviation (MAPPO's value "
        "normalisation)", "--value-norm", metavar="on|off", parse=parse_value_norm,
    )  # fmt: skip
    hidden: int | None = setting(None, "width of the hidden layers (default 256 central, 64 shared)", "--hidden")
    layers: int = setting(2, "hidden layers of the centralised actor and critic", "--layers")
    encoding: str = setting(
        "relative",
        "central policy's observation: relative (the paper's multi-weighted-hot code plus each robot's offset from "
        "each adversary), weighted_hot (the paper's) or scalar (the paper's ablation: positions / L)",
        "--encoding",
        ENCODINGS,
    )
    shaping: bool = setting(True, "the paper's reshaped reward; off trains on the plain reward −cost (the ablation)",
                            "--no-shaping")  # fmt: skip
    terminal_reward: float = setting(10.0, "q: paid once when every robot has reached L")
    progress_coef: float = setting(0.2, "c of the progress term F = c·Σ_i(γ·s'_i − s_i)")
    reward_scale: float = setting(0.05, "every training reward is multiplied by this (the paper's 1/20)")
    speed_margin: float = setting(
        0.3, "H-PPO: the Beta spans speeds up to (1 + margin)·vmax (and down to −margin·vmax without atoms), clipped "
        "to [0, vmax], so that the clipped ends are reached exactly",
    )  # fmt: skip
    speed_atoms: bool = setting(
        True, "H-PPO: beside the Beta, a stop atom (speed 0) and an edge atom (land exactly on the next zone edge)",
        "--no-speed-atoms",
    )  # fmt: skip
    sort_robots: bool = setting(False, "central policy: present the robots sorted by position (actions mapped back)")
    random_starts: float = setting(
        0.5, "exploring starts: the fraction of training episodes begun with robots at random positions, falling "
        "linearly to 0 over the budget", "--random-starts", metavar="P",
    )  # fmt: skip
    eval_every: int = setting(10, "evaluate the deterministic policy every this many updates")
    eval_placements: int = setting(64, "at most this many placements are evaluated (a seeded sample where D is larger)")
    checkpoint_seconds: float = setting(60.0, "write a checkpoint at least this often (and at the end)",
                                        "--checkpoint-seconds", metavar="S")  # fmt: skip
    device: str = setting("cpu", "torch device", "--device", DEVICES)
    torch_threads: int | None = setting(None, "CPU threads of torch (default: torch's choice)", "--threads")

    def __post_init__(self) -> None:
        for name in ("n_robots", "observe_radius"):
            if isinstance(getattr(self, name), list):
                object.__setattr__(self, name, tuple(getattr(self, name)))
        if self.critic_encoder is None and self.policy == "shared":  # the shared policy's default, written down
            object.__setattr__(self, "critic_encoder", "actor")
        if self.teammates is None and self.policy == "shared":  # written down too
            several = len(self.team_sizes or ()) > 1
            object.__setattr__(self, "teammates", "mean+sum" if several else "mean")
        problems = _problems(self)
        if problems:
            raise CovermoveError(f"training config: {problems[0]}")

    @property
    def team_sizes(self) -> tuple[int, ...] | None:
        """The team sizes trained on (``None``: the scenario's own)."""
        if self.n_robots is None:
            return None
        return (self.n_robots,) if isinstance(self.n_robots, int) else tuple(self.n_robots)

    @property
    def radii(self) -> tuple[float | None, ...]:
        """The observation radii trained with (``None``: every teammate); the first is the run's own, at which it is
        evaluated and exported."""
        return self.observe_radius if isinstance(self.observe_radius, tuple) else (self.observe_radius,)

    @property
    def width(self) -> int:
        """The hidden width: ``hidden``, or the policy's default."""
        return self.hidden if self.hidden is not None else (256 if self.policy == "central" else 64)

    @property
    def batch_size(self) -> int:
        return self.num_envs * self.rollout_steps

    def to_json(self) -> dict[str, Any]:
        data = dataclasses.asdict(self)
        for name in ("n_robots", "observe_radius"):
            if isinstance(data[name], tuple):
                data[name] = list(data[name])
        return data

    @classmethod
    def from_json(cls, data: Any, source: str = "config.json") -> TrainConfig:
        if not isinstance(data, dict):
            raise CovermoveError(f"{source}: expected a JSON object of training settings")
        known = {f.name for f in dataclasses.fields(cls)}
        unknown = sorted(set(data) - known)
        if unknown:
            raise CovermoveError(f"{source}: {unknown[0]}: unknown setting")
        try:
            return cls(**data)
        except CovermoveError as exc:
            raise CovermoveError(f"{source}: {str(exc).removeprefix('training config: ')}") from None

    def save(self, path: Path) -> None:
        from covermove.files import write_text_atomic

        write_text_atomic(path, json.dumps(self.to_json(), indent=1) + "\n")

    @classmethod
    def load(cls, path: Path) -> TrainConfig:
        from covermove.learning.runs import read_json

        data = read_json(Path(path))
        if isinstance(data, dict) and data.get("policy") == "shared" and "teammates" not in data:
            data = {**data, "teammates": "mean+sum"}  # a run from before the setting: built with both
        return cls.from_json(data, str(path))


def cli_settings() -> list[dataclasses.Field]:
    """The fields that ``covermove train`` has a flag for, in declaration order."""
    return [f for f in dataclasses.fields(TrainConfig) if f.metadata.get("flag")]


def _problems(c: TrainConfig) -> list[str]:
    """What is wrong with a config, one sentence each."""

    def integer(value: Any, low: int = 1, high: int | None = None) -> bool:
        ok = isinstance(value, numbers.Integral) and not isinstance(value, bool) and value >= low
        return ok and (high is None or value <= high)

    def number(value: Any) -> bool:
        return isinstance(value, numbers.Real) and not isinstance(value, bool) and math.isfinite(value)

    out = []
    if not isinstance(c.scenario, str) or not c.scenario:
        out.append("scenario must be a preset name or a file")
    for name, choices in (("algo", ALGOS), ("policy", POLICIES), ("critic", CRITICS), ("encoding", ENCODINGS),
                          ("device", DEVICES)):  # fmt: skip
        if getattr(c, name) not in choices:
            out.append(f"{name} must be one of {', '.join(choices)}, got {getattr(c, name)!r}")
    for name in ("total_steps", "num_envs", "rollout_steps", "epochs", "minibatches", "layers", "eval_every",
                 "eval_placements"):  # fmt: skip
        if not integer(getattr(c, name)):
            out.append(f"{name} must be a positive integer, got {getattr(c, name)!r}")
    for name in ("hidden", "torch_threads"):
        if getattr(c, name) is not None and not integer(getattr(c, name)):
            out.append(f"{name} must be a positive integer, got {getattr(c, name)!r}")
    sizes = c.n_robots
    if sizes is not None:
        many = isinstance(sizes, tuple)
        members = sizes if many else (sizes,)
        if not all(integer(k, 1, MAX_TEAM) for k in members) or (many and not sizes):
            out.append(f"n_robots must be a team size in 1..{MAX_TEAM} or a list of them, got {sizes!r}")
        elif many and len(set(members)) != len(members):
            out.append(f"n_robots lists a team size twice: {list(sizes)}")
        elif many and len(members) > 1 and c.policy == "central":
            out.append("several team sizes need the shared policy (policy = shared, --policy shared): a centralised "
                       "policy is built for one team size")  # fmt: skip
    if not integer(c.seed, 0, MAX_SEED):
        out.append(f"seed must be an integer in 0..{MAX_SEED}, got {c.seed!r}")
    if c.minutes is not None and not (number(c.minutes) and c.minutes > 0):
        out.append(f"minutes must be a positive number, got {c.minutes!r}")
    radii = c.radii
    if not radii or not all(r is None or (number(r) and r > 0) for r in radii):
        shown = list(radii) if isinstance(c.observe_radius, tuple) else c.observe_radius
        out.append(f"observe_radius must be a positive number (or null: all teammates) or a list of them, got {shown}")
    elif len(set(radii)) != len(radii):
        out.append(f"observe_radius lists a radius twice: {list(radii)}")
    if c.critic_encoder is not None and c.critic_encoder not in CRITIC_ENCODERS:
        out.append(f"critic_encoder must be one of {', '.join(CRITIC_ENCODERS)}, got {c.critic_encoder!r}")
    if c.teammates is not None and c.teammates not in TEAMMATE_POOLS:
        out.append(f"teammates must be one of {', '.join(TEAMMATE_POOLS)}, got {c.teammates!r}")
    central = c.policy == "central"
    if central and (c.observe_radius is not None or c.critic != "central" or c.critic_encoder == "actor"):
        out.append("observe_radius, critic = robot and critic_encoder = actor belong to the shared policy "
                   "(--policy shared)")  # fmt: skip
    elif central and c.teammates is not None:
        out.append("teammates belongs to the shared policy (--policy shared)")
    for name in ("learning_rate", "clip_coef", "max_grad_norm", "reward_scale", "checkpoint_seconds"):
        if not (number(getattr(c, name)) and getattr(c, name) > 0):
            out.append(f"{name} must be a positive number, got {getattr(c, name)!r}")
    for name in ("gamma", "gae_lambda"):
        if not (number(getattr(c, name)) and 0 < getattr(c, name) <= 1):
            out.append(f"{name} must lie in (0, 1], got {getattr(c, name)!r}")
    if not (number(c.random_starts) and 0 <= c.random_starts <= 1):
        out.append(f"random_starts must lie in [0, 1], got {c.random_starts!r}")
    for name in ("value_coef", "entropy_coef", "entropy_coef_final", "terminal_reward", "progress_coef",
                 "speed_margin"):  # fmt: skip
        if not (number(getattr(c, name)) and getattr(c, name) >= 0):
            out.append(f"{name} must be a non-negative number, got {getattr(c, name)!r}")
    for name in ("anneal_lr", "clip_value", "normalize_advantages", "shaping", "sort_robots", "speed_atoms",
                 "value_norm"):  # fmt: skip
        if not isinstance(getattr(c, name), bool):
            out.append(f"{name} must be true or false, got {getattr(c, name)!r}")
    return out
