"""Every setting of a training run, in one dataclass saved with the run (``config.json``).

Each field declares its default, its help text, its check (:mod:`covermove.checks`) and — for the settings
``covermove train`` exposes — its command-line flag (:func:`setting`). The CLI builds ``train``'s flags from these
declarations and reads their text with the same checks, and a config built in Python or read from ``config.json``
is checked by them too: defaults, rules and help are written once.
"""

from __future__ import annotations

import dataclasses
import re
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from covermove import checks
from covermove.checks import Check, Rejected
from covermove.errors import CovermoveError
from covermove.learning.devices import DEVICES
from covermove.route.encoding import ENCODINGS

ALGOS = ("hppo", "dppo")
POLICIES = ("central", "shared")
CRITICS = ("central", "robot")
CRITIC_ENCODERS = ("actor", "own")
TEAMMATE_POOLS = ("mean", "mean+sum")
ADVERSARY_POOLS = ("mean", "mean+max")
OBSERVATIONS = ("positions", "route")
"""What a shared policy observes: positions on the route it was trained on, or the route itself (any route,
docs/model.md §6.10)."""
TEACHERS = ("none", "auto", "exact", "groups")
"""``--teacher``: none (PPO from reward alone), auto (the exact optimum where it fits, else the group planner),
exact, groups (docs/model.md §6.9)."""
MAX_TEAM = 64
"""The largest team size a shared policy trains on (a larger team is evaluated zero-shot)."""


def setting(default: Any, help: str, check: Check, flag: str | None = None, metavar: str | None = None) -> Any:
    """A :class:`TrainConfig` field: its default, a help sentence, its check and, for ``covermove train``, its flag
    (a flag ``--no-…`` on a boolean switches it off) and metavar."""
    return dataclasses.field(default=default, metadata={"help": help, "check": check, "flag": flag, "metavar": metavar})


def _team_sizes() -> Check:
    """A team size in 1..MAX_TEAM, or several (distinct); text ``3``, ``2,3,4`` or ``2-4``."""
    size = checks.integer(1, MAX_TEAM)
    several = checks.several(size)

    def accept(value: Any) -> int | tuple[int, ...]:
        try:
            return several.accept(value) if isinstance(value, list | tuple) else size.accept(value)
        except Rejected as why:
            raise Rejected(str(why).replace("a value", "a team size")) from None

    def read(text: str) -> int | list[int]:
        sizes: list[int] = []
        for part in text.replace(" ", "").split(","):
            match = re.fullmatch(r"(\d{1,6})(?:-(\d{1,6}))?", part) if part.isascii() else None
            if match is None:
                raise Rejected
            low, high = int(match.group(1)), int(match.group(2) or match.group(1))
            if high < low:
                raise Rejected("N ≤ M in N-M")
            sizes.extend(range(low, min(high, 10**6) + 1))
        return sizes[0] if len(sizes) == 1 else sizes

    return Check(f"a team size in 1..{MAX_TEAM} or several, distinct (N, N,M,… or N-M)", accept, read)


TEAM_SIZES = _team_sizes()


def parse_team_sizes(text: str) -> int | tuple[int, ...]:
    """Team sizes as ``covermove train --robots`` reads them (``3``, ``2,3,4``, ``2-4``); a bad one is a
    :class:`~covermove.errors.CovermoveError` naming the rule."""
    return TEAM_SIZES.text(text, "team sizes")


def _radii() -> Check:
    """An observation radius (a positive distance; ``None``: every teammate), or several (distinct); text ``10``,
    ``inf`` or ``20,10,inf``."""
    one = checks.optional(checks.POSITIVE, "null (every teammate)")

    def accept(value: Any) -> float | tuple[float | None, ...] | None:
        try:
            return checks.several(one).accept(value) if isinstance(value, list | tuple) else one.accept(value)
        except Rejected as why:
            raise Rejected(str(why).replace("a value", "a radius")) from None

    def read_one(text: str) -> float | None:
        value = checks.number(0, open_low=True, infinite=True).text(text)
        return None if value == float("inf") else value

    def read(text: str) -> float | list[float | None] | None:
        try:
            radii = [read_one(part.strip()) for part in text.split(",")]
        except CovermoveError:
            raise Rejected from None
        return radii[0] if len(radii) == 1 else radii

    return Check("a positive distance or inf (every teammate), or several, distinct", accept, read)


SIZE = checks.POSITIVE_INTEGER
NUMBER, POSITIVE, NON_NEGATIVE, FRACTION = checks.NUMBER, checks.POSITIVE, checks.NON_NEGATIVE, checks.FRACTION
DISCOUNT = checks.number(0, 1, open_low=True)
SWITCH = checks.switch()


@dataclass(frozen=True)
class TrainConfig:
    """A D-PPO or H-PPO run: the problem, the learner, the budget, PPO's settings and the paper's two techniques."""

    scenario: str = setting(
        "M1", "a preset name or the path of a TOML file (the run keeps a copy of the scenario); or a set of routes: "
        "generated:SEED:COUNT or a folder of TOML files (a shared policy that reads the route)", checks.text(),
    )  # fmt: skip
    algo: str = setting("hppo", "hppo: continuous speeds (a Beta per robot); dppo: integer speeds (categorical)",
                        checks.choice(*ALGOS), "--algo")  # fmt: skip
    policy: str = setting(
        "central", "central: the paper's centralised actor-critic for one team size; shared: one per-robot policy for "
        "any team size, each robot acting on its own observation", checks.choice(*POLICIES), "--policy",
    )  # fmt: skip
    n_robots: int | tuple[int, ...] | None = setting(
        None, "team size (default: the scenario's); the shared policy trains on a mixture, e.g. 2,3,4 or 2-4",
        checks.optional(TEAM_SIZES, "null (the scenario's)"), "--robots", "N|N,M,…",
    )  # fmt: skip
    critic: str = setting(
        "central", "shared policy: a centralised critic over the pooled team (MAPPO), or robot: one per robot (IPPO)",
        checks.choice(*CRITICS), "--critic",
    )  # fmt: skip
    critic_encoder: str | None = setting(
        None, "shared policy: actor (its default): the critic reads the actor's encoder (one encoder trained by both "
        "losses, 1.4-1.5x the env-steps per second); own: an encoder of its own, which learned better with "
        "--observe-radius (docs/learning.md)", checks.optional(checks.choice(*CRITIC_ENCODERS)), "--critic-encoder",
    )  # fmt: skip
    teammates: str | None = setting(
        None, "shared policy: how a robot reads its teammates — mean+sum (the default on a mixture of team sizes): "
        "their offsets averaged and summed, which carries over to sizes never trained on; mean (the default for one "
        "team size): averaged only, which learned teams of 3 and 5 trained alone better (docs/learning.md)",
        checks.optional(checks.choice(*TEAMMATE_POOLS)), "--teammates",
    )  # fmt: skip
    teammates_cap: int | None = setting(
        None, "shared policy, teammates mean+sum: the sum reads at most this many teammates — a larger team's "
        "summed offsets are scaled down to it, so the team reads as one of cap + 1 robots in the same proportions "
        "(default: no cap; docs/learning.md)", checks.optional(SIZE, "null (no cap)"), "--teammates-cap",
    )  # fmt: skip
    observation: str | None = setting(
        None, "shared policy: positions (on the one route trained on; the default for one scenario) or route (the "
        "route itself: zones, risks, distances; acts on any route; the default for a set of routes)",
        checks.optional(checks.choice(*OBSERVATIONS)), "--observation",
    )  # fmt: skip
    zone_ends: bool = setting(
        True, "observation route: each robot also reads its own and its teammates' offsets to each zone's two ends "
        "(weighted-hot, as the offsets to the adversary; docs/model.md §6.10)", SWITCH, "--no-zone-ends",
    )  # fmt: skip
    adversary_pool: str | None = setting(
        None, "shared policy: how a robot's views of the adversaries are pooled — mean+max (the default with "
        "observation route): their mean and their maximum, which far adversaries do not dilute; mean (the default "
        "with observation positions)",
        checks.optional(checks.choice(*ADVERSARY_POOLS)), "--adversary-pool",
    )  # fmt: skip
    route_batch: int = setting(4, "a set of routes: routes trained on at once (each with every team size)", SIZE,
                               "--route-batch")  # fmt: skip
    route_every: int = setting(4, "a set of routes: updates before the next routes of the set take their place", SIZE,
                               "--route-every")  # fmt: skip
    eval_routes: int = setting(
        8, "a set of routes: its last this many routes are held out, never trained on, and evaluated at their "
        "reference placement", SIZE, "--eval-routes",
    )  # fmt: skip
    observe_radius: float | tuple[float | None, ...] | None = setting(
        None, "shared policy: each robot sees only the teammates within this distance (default inf: all); several, "
        "e.g. 20,10,5,inf, train on a mixture (the worlds split evenly over them; the run evaluates and exports at "
        "the first)", _radii(), "--observe-radius", "R|R,R2,…",
    )  # fmt: skip
    seed: int = setting(0, "seeds torch, the placements, the exploring starts and the action samples", checks.SEED,
                        "--seed")  # fmt: skip
    total_steps: int = setting(3_000_000, "budget in environment steps (one step of one world)", SIZE, "--steps")
    minutes: float | None = setting(None, "budget in wall-clock minutes of training (evaluation included)",
                                    checks.optional(POSITIVE, "null (steps only)"), "--minutes")  # fmt: skip
    num_envs: int = setting(256, "worlds stepped together (split evenly over the team sizes)", SIZE, "--envs")
    rollout_steps: int = setting(64, "steps per world between two updates", SIZE, "--rollout-steps")
    epochs: int = setting(4, "passes over each batch", SIZE)
    minibatches: int = setting(4, "minibatches per pass", SIZE)
    learning_rate: float = setting(3e-4, "Adam's step size at the start", POSITIVE, "--lr")
    anneal_lr: bool = setting(True, "anneal the step size linearly to 0 over the budget", SWITCH)
    gamma: float = setting(0.995, "discount (the paper's)", DISCOUNT)
    gae_lambda: float = setting(0.95, "λ of generalised advantage estimation", DISCOUNT)
    clip_coef: float = setting(0.2, "PPO's ratio clip", POSITIVE)
    clip_value: bool = setting(True, "clip the value update around the old value, as PPO does", SWITCH)
    value_coef: float = setting(0.5, "weight of the value loss", NON_NEGATIVE)
    entropy_coef: float = setting(0.01, "weight of the entropy bonus at the start", NON_NEGATIVE, "--entropy-coef")
    entropy_coef_final: float = setting(0.0, "weight of the entropy bonus at the end of the budget (linear schedule)",
                                        NON_NEGATIVE)  # fmt: skip
    max_grad_norm: float = setting(0.5, "global gradient-norm clip", POSITIVE)
    normalize_advantages: bool = setting(True, "normalise advantages per minibatch", SWITCH)
    value_norm: bool = setting(
        False, "on: the critic learns its targets normalised by their running mean and deviation (MAPPO's value "
        "normalisation)", SWITCH, "--value-norm", "on|off",
    )  # fmt: skip
    hidden: int | None = setting(None, "width of the hidden layers (default 256 central, 64 shared)",
                                 checks.optional(SIZE, "null (the policy's default)"), "--hidden")  # fmt: skip
    layers: int = setting(2, "hidden layers of the centralised actor and critic", SIZE, "--layers")
    encoding: str = setting(
        "relative", "central policy's observation: relative (the paper's multi-weighted-hot code plus each robot's "
        "offset from each adversary), weighted_hot (the paper's) or scalar (the paper's ablation: positions / L)",
        checks.choice(*ENCODINGS), "--encoding",
    )  # fmt: skip
    shaping: bool = setting(True, "the paper's reshaped reward; off trains on the plain reward −cost (the ablation)",
                            SWITCH, "--no-shaping")  # fmt: skip
    terminal_reward: float = setting(10.0, "q: paid once when every robot has reached L", NON_NEGATIVE)
    progress_coef: float = setting(0.2, "c of the progress term F = c·Σ_i(γ·s'_i − s_i)", NON_NEGATIVE)
    reward_scale: float = setting(0.05, "every training reward is multiplied by this (the paper's 1/20)", POSITIVE)
    speed_margin: float = setting(
        0.3, "H-PPO: the Beta spans speeds up to (1 + margin)·vmax (and down to −margin·vmax without atoms), clipped "
        "to [0, vmax], so that the clipped ends are reached exactly", NON_NEGATIVE,
    )  # fmt: skip
    speed_atoms: bool = setting(
        True, "H-PPO: beside the Beta, a stop atom (speed 0) and an edge atom (land exactly on the next zone edge)",
        SWITCH, "--no-speed-atoms",
    )  # fmt: skip
    keep_moving: bool = setting(
        True, "the deterministic team never stands still as a whole: where every robot would wait, the one likeliest "
        "to move goes at its likeliest moving speed (D-PPO, and H-PPO with atoms; docs/model.md §6.3)", SWITCH,
        "--no-keep-moving",
    )  # fmt: skip
    random_starts: float = setting(
        0.5, "exploring starts: the fraction of training episodes begun with robots at random positions, falling "
        "linearly to 0 over the budget", FRACTION, "--random-starts", "P",
    )  # fmt: skip
    teacher: str = setting(
        "none", "learn from a teacher first (docs/model.md §6.9): auto (the exact optimum where it is quick, else the "
        "group planner), exact, groups; none: PPO from reward alone (the paper's learners)", checks.choice(*TEACHERS),
        "--teacher",
    )  # fmt: skip
    imitation_phase: float = setting(
        0.25, "with a teacher: the share of the budget spent imitating it alone (dataset aggregation, no PPO "
        "surrogate) before PPO starts", FRACTION, "--imitation-phase", "F",
    )  # fmt: skip
    imitation_coef: float = setting(
        1.0, "with a teacher: the imitation term's weight when PPO starts, falling linearly to imitation_coef_final "
        "at the end of the budget", NON_NEGATIVE, "--imitation-coef",
    )  # fmt: skip
    imitation_coef_final: float = setting(0.0, "with a teacher: the imitation term's weight at the end", NON_NEGATIVE)
    imitation_samples: int = setting(
        4096, "with a teacher: states of each roll-out labelled (shared evenly among the team sizes, or among the "
        "active routes and sizes of a set of routes)", SIZE, "--imitation-samples",
    )  # fmt: skip
    imitation_batch: int = setting(
        8192, "with a teacher: labelled states in each update's imitation loss (shared evenly among the team sizes)",
        SIZE,
    )  # fmt: skip
    imitation_buffer: int = setting(65536, "with a teacher: the newest labelled states kept per team size", SIZE)
    imitation_epochs: int = setting(
        1, "with a teacher: while imitating alone, each update makes this many times the gradient steps (epochs) "
        "over this many times the labelled states (more supervised fitting per roll-out, no more env-steps)", SIZE,
        "--imitation-epochs",
    )  # fmt: skip
    imitation_lean: bool = setting(
        False, "with a teacher, while imitating alone: the roll-out's value loss joins only the first `epochs` of the "
        "imitation_epochs × epochs passes, the others fit the labelled states alone (fewer gradient computations per "
        "roll-out: more roll-outs, hence more states and routes, in the same time)", SWITCH, "--imitation-lean",
        "on|off",
    )  # fmt: skip
    imitation_replay: int = setting(
        0, "with a teacher, a set of routes: earlier (route, team size) pairs whose labelled states join each "
        "update's imitation beside the active routes' (every route's labels are then kept: dataset aggregation over "
        "the whole set); 0: the active routes' only", checks.integer(0, 4096), "--imitation-replay",
    )  # fmt: skip
    eval_every: int = setting(10, "evaluate the deterministic policy every this many updates", SIZE, "--eval-every")
    eval_placements: int = setting(64, "at most this many placements are evaluated (a seeded sample where D is larger)",
                                   SIZE)  # fmt: skip
    checkpoint_seconds: float = setting(60.0, "write a checkpoint at least this often (and at the end)", POSITIVE,
                                        "--checkpoint-seconds", "S")  # fmt: skip
    device: str = setting("cpu", "torch device", checks.choice(*DEVICES), "--device")
    torch_threads: int | None = setting(None, "CPU threads of torch (default: torch's choice)",
                                        checks.optional(SIZE, "null (torch's choice)"), "--threads")  # fmt: skip

    def __post_init__(self) -> None:
        for f in dataclasses.fields(self):  # every field's own check; lists become tuples
            object.__setattr__(self, f.name, f.metadata["check"](getattr(self, f.name), f"training config: {f.name}"))
        if self.critic_encoder is None and self.policy == "shared":  # the shared policy's default, written down
            object.__setattr__(self, "critic_encoder", "actor")
        if self.observation is None and self.policy == "shared":
            object.__setattr__(self, "observation", "route" if self.route_set else "positions")
        if self.adversary_pool is None and self.policy == "shared":
            object.__setattr__(self, "adversary_pool", "mean+max" if self.observation == "route" else "mean")
        if self.teammates is None and self.policy == "shared":  # written down too
            several = len(self.team_sizes or ()) > 1
            object.__setattr__(self, "teammates", "mean+sum" if several else "mean")
        problem = _combination_problem(self)
        if problem:
            raise CovermoveError(f"training config: {problem}")

    @property
    def route_set(self) -> bool:
        """The run trains on a set of routes (``generated:SEED:COUNT`` or a folder), not one scenario."""
        from covermove.route.generate import is_route_set

        return is_route_set(self.scenario)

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
        data = dict(data)
        for name, value in REMOVED_SETTINGS.items():  # a run from an earlier release, written with the only value
            if name in data and data[name] == value:
                del data[name]
        known = {f.name for f in dataclasses.fields(cls)}
        unknown = sorted(set(data) - known)
        if unknown:
            raise CovermoveError(f"{source}: {unknown[0]}: unknown setting")
        try:
            return cls(**data)
        except CovermoveError as exc:
            raise CovermoveError(f"{source}: {str(exc).removeprefix('training config: ')}") from None

    def save(self, path: Path) -> None:
        from covermove.files import write_json

        write_json(path, self.to_json())

    @classmethod
    def load(cls, path: Path) -> TrainConfig:
        from covermove.files import read_json

        data = read_json(Path(path))
        if isinstance(data, dict) and data.get("policy") == "shared" and "teammates" not in data:
            data = {**data, "teammates": "mean+sum"}  # a run from before the setting: built with both
        if isinstance(data, dict) and "keep_moving" not in data:
            data = {**data, "keep_moving": False}  # a run from before the rule acts as it was measured
        if isinstance(data, dict) and "zone_ends" not in data:
            data = {**data, "zone_ends": False}  # a run from before the zone ends were observed reads without them
        if isinstance(data, dict) and data.get("policy") == "shared" and "adversary_pool" not in data:
            data = {**data, "adversary_pool": "mean"}  # a run from before the setting pooled by the mean
        return cls.from_json(data, str(path))


REMOVED_SETTINGS = {"sort_robots": False}
"""Settings of earlier releases that a ``config.json`` may still hold at the one value they kept."""


def cli_settings() -> list[dataclasses.Field]:
    """The fields that ``covermove train`` has a flag for, in declaration order."""
    return [f for f in dataclasses.fields(TrainConfig) if f.metadata.get("flag")]


def _combination_problem(c: TrainConfig) -> str | None:
    """What is wrong with a combination of settings that each pass their own check (one sentence), or ``None``."""
    if len(c.team_sizes or ()) > 1 and c.policy == "central":
        return ("several team sizes need the shared policy (policy = shared, --policy shared): a centralised policy "
                "is built for one team size")  # fmt: skip
    if c.route_set and c.policy == "central":
        return f"a set of routes ({c.scenario}) needs the shared policy that reads the route (--policy shared)"
    if c.route_set and c.observation != "route":
        return f"a set of routes ({c.scenario}) needs --observation route: a policy of positions knows one route"
    if c.teammates_cap is not None and c.policy == "shared" and c.teammates != "mean+sum":
        return f"--teammates-cap caps the teammates' sum: it needs --teammates mean+sum, not {c.teammates}"
    if c.policy == "central":
        shared_only = [name for name, value in (("observe_radius", c.observe_radius), ("critic_encoder",
                       c.critic_encoder), ("teammates", c.teammates), ("teammates_cap", c.teammates_cap),
                       ("observation", c.observation), ("adversary_pool", c.adversary_pool))
                       if value is not None]  # fmt: skip
        if c.critic != "central":
            shared_only.insert(0, "critic = robot")
        if shared_only:
            verb = "belongs" if len(shared_only) == 1 else "belong"
            return f"{', '.join(shared_only)} {verb} to the shared policy (--policy shared)"
    return None
