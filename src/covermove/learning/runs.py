"""A run folder: what a training run writes, and how a trained team is loaded back (never by unpickling objects).

::

    RUN_DIR/config.json       the TrainConfig
    RUN_DIR/scenario.toml     the scenario trained on
    RUN_DIR/references.json   the evaluation placements, the scenario's digest, and per team size the reference cost
                              (the certified optimum where it can be computed) at each placement
    RUN_DIR/metrics.csv       one row per update: steps, wall time, losses, episode costs, evaluation gaps
    RUN_DIR/evaluation.json   the latest evaluation, per team size and placement
    RUN_DIR/checkpoint.pt     model, optimiser, random states and the worlds' state (written atomically)
    RUN_DIR/model.pt          the latest model weights alone (a state dict)
    RUN_DIR/policy.pt         (instead of model.pt) the actor's weights alone: what acting needs (a shipped run)
    RUN_DIR/tb/               TensorBoard logs
    RUN_DIR/.covermove.lock   held by the process that trains into the folder

Everything in a run folder is input when it is read back: each file is validated on load, and a file that breaks
a rule is refused in one line naming the file, the key and the rule.
"""

from __future__ import annotations

import hashlib
import io
import math
from pathlib import Path
from typing import Any

import torch

from covermove.errors import CovermoveError
from covermove.files import read_json, regular_file, write_bytes_atomic
from covermove.learning.agent import TeamAgent
from covermove.learning.config import TrainConfig
from covermove.learning.distributions import speed_head
from covermove.route.scenario import Scenario, load_scenario

CONFIG, SCENARIO, REFERENCES = "config.json", "scenario.toml", "references.json"
METRICS, EVALUATION, CHECKPOINT, MODEL = "metrics.csv", "evaluation.json", "checkpoint.pt", "model.pt"
POLICY = "policy.pt"
RUN_FILES = (CONFIG, SCENARIO, REFERENCES, METRICS, EVALUATION, CHECKPOINT, MODEL, POLICY)
MEMORY_LIMIT_BYTES = 8 * 2**30
"""Training is refused at once when its estimated memory (network, optimiser, roll-out, one minibatch) exceeds this."""
MAX_FILE_BYTES = 2 * 2**30
"""A checkpoint or model file larger than this is not read."""


def build(config: TrainConfig, scenario: Scenario) -> TeamAgent:
    """The network of a config for a scenario (after :func:`check_size`)."""
    from covermove.learning.central import CentralAgent
    from covermove.learning.shared import SharedAgent

    if config.algo == "dppo" and not float(scenario.max_speed).is_integer():
        raise CovermoveError(
            f"dppo needs an integer max_speed (integer speeds), got {scenario.max_speed:g}; use --algo hppo"
        )
    if scenario.allow_reverse:
        raise CovermoveError("training plans forward speeds only: set allow_reverse = false")
    head = speed_head(config.algo, scenario.max_speed, config.speed_margin, config.speed_atoms)
    if config.policy == "central":
        return CentralAgent(scenario, head, config.encoding, config.width, config.layers)
    return SharedAgent(
        scenario, head, config.width, config.critic, config.radii[0], config.critic_encoder, config.teammates
    )


def check_size(config: TrainConfig, scenario: Scenario, sizes: tuple[int, ...], source: Path | None = None) -> None:
    """Refuse at once, with the estimate, a run whose network or roll-out would not fit in memory."""
    n_max, m, width = max(sizes), scenario.n_adversaries, config.width
    cells = math.ceil(scenario.route_length) + 1
    if config.policy == "central":
        from covermove.learning.team import TeamInterface

        obs = TeamInterface(scenario.with_overrides(n_robots=n_max), config.encoding).obs_dim
        outputs = n_max * (5 + m)
        params = 2 * (obs + 1) * width + 2 * (config.layers - 1) * width * width + width * (outputs + 1)
        per_row = 4 * (2 * config.layers * width + outputs) * 3  # activations kept for the backward pass
        what = f"a centralised network of {params:,} parameters"
    else:
        params = 2 * width * (3 * cells + 2 * (2 * cells) + 6 * width)
        per_row = 4 * width * (n_max * n_max + 2 * n_max * m + 6 * n_max) * 6
        what = f"a shared per-robot network of {params:,} parameters"
    rollout = config.batch_size * (8 * (2 * n_max + m) + 8 * 6 * n_max + 32)
    minibatch = math.ceil(config.batch_size / config.minibatches) * per_row
    total = 4 * params * 4 + rollout + minibatch  # weights, gradients, Adam's two moments
    if total > MEMORY_LIMIT_BYTES:
        if source is not None:  # a run folder's config.json, read back
            raise CovermoveError(
                f"{source}: describes {what}, about {total / 2**30:.1f} GiB with its roll-out (limit "
                f"{MEMORY_LIMIT_BYTES / 2**30:.0f} GiB); not a config that covermove train writes"
            )
        raise CovermoveError(
            f"training refused: {what}, a roll-out of {config.batch_size:,} steps of {n_max} robots and its "
            f"minibatches need about {total / 2**30:.1f} GiB (limit {MEMORY_LIMIT_BYTES / 2**30:.0f} GiB); use a "
            "shorter route, fewer adversaries, robots or --envs, or a smaller --hidden"
        )


def save_torch(path: Path, data: dict[str, Any]) -> None:
    """``torch.save`` through a temporary file and an atomic rename."""
    buffer = io.BytesIO()
    torch.save(data, buffer)
    write_bytes_atomic(path, buffer.getvalue())


def load_torch(path: Path) -> Any:
    """Tensors and plain containers only (``weights_only=True``): a run folder cannot run code when loaded. Only a
    regular file is opened (a FIFO would block forever)."""
    regular_file(path, MAX_FILE_BYTES)
    try:
        return torch.load(path, map_location="cpu", weights_only=True)
    except Exception as exc:  # a truncated or foreign file: say which, in one line
        raise CovermoveError(f"{path}: not a covermove checkpoint ({type(exc).__name__})") from None


def check_state_dict(path: Path, state: Any) -> dict[str, torch.Tensor]:
    """A state dict: names to finite tensors."""
    if not isinstance(state, dict) or not all(
        isinstance(k, str) and isinstance(v, torch.Tensor) for k, v in state.items()
    ):
        raise CovermoveError(f"{path}: not a model's weights (expected a state dict of tensors)")
    for key, value in state.items():
        if value.is_floating_point() and not torch.isfinite(value).all():
            raise CovermoveError(f"{path}: {key}: weights are not finite (NaN or infinity)")
    return state


def load_weights(agent: TeamAgent, path: Path, state: Any, actor_only: bool = False) -> None:
    """Load validated weights into ``agent`` (``actor_only``: the actor's alone, the critic left as built); weights
    of another network are a one-line error."""
    state = check_state_dict(path, state)
    extra = sorted(set(state) - set(agent.state_dict()))
    if extra and extra[0].startswith("critic_encoder."):  # a shared run from before the default became "actor"
        raise CovermoveError(f"{path}: does not fit the run's config: the weights have a critic encoder of their "
                             f'own ({extra[0]}): set "critic_encoder": "own" in config.json')  # fmt: skip
    try:
        missing, unexpected = agent.load_state_dict(state, strict=not actor_only)
    except (RuntimeError, KeyError) as exc:
        raise CovermoveError(f"{path}: does not fit the run's config ({error_detail(exc, True)})") from None
    stray = unexpected or [k for k in missing if k.split(".")[0] in agent.ACTOR]
    if stray:
        raise CovermoveError(f"{path}: does not fit the run's config ({stray[0]} is missing or unexpected)")


def error_detail(exc: BaseException, skip_header: bool = False) -> str:
    """The line of an exception's text to show in a one-line error, at most 200 characters (cut with "…");
    ``skip_header``: the second line where there is one (torch's state-dict errors name only the module on their
    first)."""
    lines = [line.strip() for line in str(exc).splitlines() if line.strip()]
    if skip_header and len(lines) > 1:
        lines = lines[1:]
    if not lines:
        return type(exc).__name__
    return lines[0] if len(lines[0]) <= 200 else lines[0][:199] + "…"


def scenario_digest(path: Path) -> str:
    """The SHA-256 of a run's ``scenario.toml`` (its references were computed for exactly this file)."""
    try:
        return hashlib.sha256(Path(path).read_bytes()).hexdigest()
    except OSError as exc:
        raise CovermoveError(f"{path}: cannot read ({exc.strerror or exc})") from None


def run_scenario(run_dir: Path) -> Scenario:
    """The scenario a run was trained on; a ``scenario.toml`` edited after training is refused."""
    path = Path(run_dir) / SCENARIO
    scenario = load_scenario(path)
    references = Path(run_dir) / REFERENCES
    if references.exists():
        recorded = read_json(references)
        digest = recorded.get("scenario_sha256") if isinstance(recorded, dict) else None
        if digest is not None and digest != scenario_digest(path):
            raise CovermoveError(
                f"{path}: changed after training (its SHA-256 is not the one in {REFERENCES}); the run's references "
                "no longer measure it: restore the file, or train a new run on the new scenario"
            )
    return scenario


def load_agent(run_dir: str | Path, device: str = "cpu") -> tuple[TeamAgent, TrainConfig]:
    """The trained team of a run folder, ready to act."""
    run_dir = Path(run_dir)
    if not run_dir.is_dir():
        raise CovermoveError(f"{run_dir}: no such run folder")
    config = TrainConfig.load(run_dir / CONFIG)
    scenario = run_scenario(run_dir)
    sizes = config.team_sizes or (scenario.n_robots,)
    check_size(config, scenario, sizes, source=run_dir / CONFIG)
    agent = build(config, scenario)
    if (run_dir / MODEL).exists() or not (run_dir / POLICY).exists():
        load_weights(agent, run_dir / MODEL, load_torch(run_dir / MODEL))
    else:
        load_weights(agent, run_dir / POLICY, load_torch(run_dir / POLICY), actor_only=True)
    check_device(device)
    agent.to(torch.device(device)).eval()
    return agent, config


def save_policy(agent: TeamAgent, path: Path) -> None:
    """The actor's weights alone, in half precision (``policy.pt``): a small file that acts as the run does, up to
    the rounding of its weights."""
    save_torch(path, {k: v.half() if v.is_floating_point() else v for k, v in agent.actor_state_dict().items()})


def check_device(device: str) -> None:
    """A torch device that exists here; ``cuda`` without a GPU is a one-line error."""
    if device not in ("cpu", "cuda"):
        raise CovermoveError(f"--device must be cpu or cuda, got {device!r}")
    if device == "cuda" and not torch.cuda.is_available():
        raise CovermoveError("--device cuda: torch sees no CUDA device here (use --device cpu)")
