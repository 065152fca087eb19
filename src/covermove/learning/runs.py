"""A run folder: what a training run writes, and how a trained team is loaded back (never by unpickling objects).

::

    RUN_DIR/config.json       the TrainConfig
    RUN_DIR/scenario.toml     the scenario trained on (team size included)
    RUN_DIR/references.json   the evaluation placements and the certified optimum at each
    RUN_DIR/metrics.csv       one row per update: steps, wall time, losses, episode costs, evaluation gaps
    RUN_DIR/evaluation.json   the latest evaluation, per placement
    RUN_DIR/checkpoint.pt     model, optimiser, random states and environment state (written atomically)
    RUN_DIR/model.pt          the latest model weights alone (a state dict)
    RUN_DIR/tb/               TensorBoard logs
"""

from __future__ import annotations

import io
import json
from pathlib import Path
from typing import Any

import torch

from covermove.errors import CovermoveError
from covermove.io import write_bytes_atomic, write_text_atomic
from covermove.learning.agent import Agent
from covermove.learning.config import TrainConfig
from covermove.learning.team import TeamInterface
from covermove.scenario import Scenario, load_scenario

CONFIG, SCENARIO, REFERENCES = "config.json", "scenario.toml", "references.json"
METRICS, EVALUATION, CHECKPOINT, MODEL = "metrics.csv", "evaluation.json", "checkpoint.pt", "model.pt"


def build(config: TrainConfig, scenario: Scenario) -> tuple[Agent, TeamInterface]:
    """The network and its interface for a config and a scenario."""
    continuous = config.algo == "hppo"
    if not continuous and not float(scenario.max_speed).is_integer():
        raise CovermoveError(f"dppo needs an integer max_speed (integer speeds), got {scenario.max_speed:g}")
    if scenario.allow_reverse:
        raise CovermoveError("training plans forward speeds only: set allow_reverse = false")
    team = TeamInterface(scenario, continuous, config.encoding, config.sort_robots, config.speed_margin)
    agent = Agent(
        team.obs_dim,
        scenario.n_robots,
        scenario.n_adversaries,
        continuous,
        team.speed_levels,
        team.speed_span,
        config.hidden,
        config.layers,
    )
    return agent, team


def save_torch(path: Path, data: dict[str, Any]) -> None:
    """``torch.save`` through a temporary file and an atomic rename."""
    buffer = io.BytesIO()
    torch.save(data, buffer)
    write_bytes_atomic(path, buffer.getvalue())


def load_torch(path: Path) -> dict[str, Any]:
    """Tensors and plain containers only (``weights_only=True``): a run folder cannot run code when loaded."""
    try:
        return torch.load(path, map_location="cpu", weights_only=True)
    except FileNotFoundError:
        raise CovermoveError(f"{path}: missing") from None
    except Exception as exc:  # a truncated or foreign file: say which, in one line
        raise CovermoveError(f"{path}: not a covermove checkpoint ({type(exc).__name__})") from None


def write_json(path: Path, data: Any) -> None:
    write_text_atomic(path, json.dumps(data, indent=1) + "\n")


def read_json(path: Path) -> Any:
    try:
        return json.loads(path.read_text())
    except FileNotFoundError:
        raise CovermoveError(f"{path}: missing") from None
    except (OSError, ValueError, RecursionError) as exc:
        raise CovermoveError(f"{path}: unreadable ({type(exc).__name__})") from None


def run_scenario(run_dir: Path) -> Scenario:
    return load_scenario(run_dir / SCENARIO)


def load_agent(run_dir: str | Path, device: str = "cpu") -> tuple[Agent, TeamInterface, TrainConfig]:
    """The trained team of a run folder, ready to act."""
    run_dir = Path(run_dir)
    if not run_dir.is_dir():
        raise CovermoveError(f"{run_dir}: no such run folder")
    config = TrainConfig.load(run_dir / CONFIG)
    agent, team = build(config, run_scenario(run_dir))
    state = load_torch(run_dir / MODEL)
    try:
        agent.load_state_dict(state)
    except (RuntimeError, KeyError) as exc:
        raise CovermoveError(f"{run_dir / MODEL}: does not fit the run's config ({str(exc).splitlines()[0]})") from None
    agent.to(torch.device(device)).eval()
    return agent, team, config
