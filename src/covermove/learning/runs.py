"""A run folder: what a training run writes, how it is resumed, and how a trained team is loaded back (never by
unpickling objects).

::

    RUN_DIR/config.json       the TrainConfig
    RUN_DIR/scenario.toml     the scenario trained on (a set of routes: its first training route)
    RUN_DIR/routes/           a set of routes: a copy of every route of the set, in its order
    RUN_DIR/references.json   the evaluation placements, the scenario's digest, and per team size the reference at
                              each placement (covermove.ruler: the certified optimum where it can be computed);
                              a set of routes: each held-out route and size's reference at its reference placement
    RUN_DIR/metrics.csv       one row per update: steps, wall time, losses, episode costs, evaluation gaps
    RUN_DIR/evaluation.json   the latest evaluation, per team size and placement
    RUN_DIR/checkpoint.pt     model, optimiser, random states and the worlds' state (written atomically)
    RUN_DIR/model.pt          the latest model weights alone (a state dict)
    RUN_DIR/policy.pt         (instead of model.pt) the actor's weights alone: what acting needs (a shipped run)
    RUN_DIR/tb/               TensorBoard logs
    RUN_DIR/.covermove.lock   held by the process that trains into the folder

Everything in a run folder is input when it is read back: each file is validated on load, and a file that breaks
a rule is refused in one line naming the file, the key and the rule. The module imports torch only where a file
of tensors is read or written, so the figures read run folders without it.
"""

from __future__ import annotations

import csv
import hashlib
import io
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from covermove import checks
from covermove.errors import CovermoveError
from covermove.files import read_json, read_text, regular_file, write_bytes_atomic, write_json, write_text_atomic
from covermove.learning.config import TrainConfig
from covermove.locks import LOCK_NAME
from covermove.route.scenario import Scenario, load_scenario
from covermove.ruler import Reference

if TYPE_CHECKING:
    import torch

    from covermove.learning.agent import TeamAgent

CONFIG, SCENARIO, REFERENCES = "config.json", "scenario.toml", "references.json"
METRICS, EVALUATION, CHECKPOINT, MODEL = "metrics.csv", "evaluation.json", "checkpoint.pt", "model.pt"
POLICY = "policy.pt"
RUN_FILES = (CONFIG, SCENARIO, REFERENCES, METRICS, EVALUATION, CHECKPOINT, MODEL, POLICY)
MEMORY_LIMIT_BYTES = 8 * 2**30
"""Training is refused at once when its estimated memory (network, optimiser, roll-out, one minibatch) exceeds this."""
MAX_FILE_BYTES = 2 * 2**30
"""A checkpoint or model file larger than this is not read."""

METRIC_FIELDS = (
    "update", "env_steps", "wall_seconds", "steps_per_second", "learning_rate", "entropy_coef",
    "episodes", "episode_cost", "episodes_finished", "policy_loss", "value_loss", "entropy", "approx_kl",
    "clip_fraction", "kl_speed", "kl_guard", "eval_mean_gap", "eval_worst_gap", "eval_finished",
    "imitation_loss", "teacher_agreement",
)  # fmt: skip
"""The columns of ``metrics.csv``, one row per update (a run folder written before the last two were added keeps
its own header, and its rows are written to it)."""


# --------------------------------------------------------------------------- the folder


def check_new_folder(folder: Path) -> None:
    """A new run needs a missing or empty folder: a run is resumed, another folder is never written into."""
    if folder.exists() and not folder.is_dir():
        raise CovermoveError(f"{folder}: exists and is not a folder; use another --out")
    if not folder.exists():
        return
    present = [p.name for p in folder.iterdir() if p.name != LOCK_NAME]
    if any(name in RUN_FILES for name in present):
        raise CovermoveError(f"{folder}: already holds a run; continue it with --resume or use another --out")
    if present:
        raise CovermoveError(f"{folder}: not empty and not a run folder; use another --out")


def stored_config(run_dir: Path) -> TrainConfig:
    """The config of the run in ``run_dir`` (validated), or a one-line error saying why it cannot resume."""
    if not (Path(run_dir) / CHECKPOINT).is_file():
        raise CovermoveError(f"{run_dir}: nothing to resume (no {CHECKPOINT})")
    return TrainConfig.load(Path(run_dir) / CONFIG)


def read_config(run_dir: str | Path) -> TrainConfig:
    """The :class:`TrainConfig` of ``run_dir/config.json`` (every error names the file)."""
    path = Path(run_dir) / CONFIG
    try:
        return TrainConfig.load(path)
    except CovermoveError as exc:
        message = " ".join(str(exc).split())
        raise CovermoveError(message if str(path) in message else f"{path}: {message}") from None


# --------------------------------------------------------------------------- the network


def build(config: TrainConfig, scenario: Scenario) -> TeamAgent:
    """The network of a config for a scenario (after :func:`check_size`)."""
    from covermove.learning.central import CentralAgent
    from covermove.learning.distributions import speed_head
    from covermove.learning.shared import SharedAgent

    if config.algo == "dppo" and not float(scenario.max_speed).is_integer():
        raise CovermoveError(
            f"dppo needs an integer max_speed (integer speeds), got {scenario.max_speed:g}; use --algo hppo"
        )
    if scenario.allow_reverse:
        raise CovermoveError("training plans forward speeds only: set allow_reverse = false")
    head = speed_head(config.algo, scenario.max_speed, config.speed_margin, config.speed_atoms)
    if config.policy == "central":
        agent: TeamAgent = CentralAgent(scenario, head, config.encoding, config.width, config.layers)
    else:
        agent = SharedAgent(
            scenario,
            head,
            config.width,
            config.critic,
            config.radii[0],
            config.critic_encoder,
            config.teammates,
            config.observation or "positions",
            config.teammates_cap,
            config.zone_ends,
            config.adversary_pool or "mean",
        )
    agent.keep_moving = config.keep_moving
    return agent


def check_size(config: TrainConfig, scenario: Scenario, sizes: tuple[int, ...], source: Path | None = None) -> None:
    """Refuse at once, with the estimate, a run whose network or roll-out would not fit in memory."""
    n_max, m, width = max(sizes), scenario.n_adversaries, config.width
    cells = math.ceil(scenario.route_length) + 1
    if config.observation == "route":
        from covermove.learning.shared import ROUTE_SPAN

        cells, m = ROUTE_SPAN + 1, max(m, 3)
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
    import torch

    buffer = io.BytesIO()
    torch.save(data, buffer)
    write_bytes_atomic(path, buffer.getvalue())


def load_torch(path: Path) -> Any:
    """Tensors and plain containers only (``weights_only=True``): a run folder cannot run code when loaded. Only a
    regular file is opened (a FIFO would block forever)."""
    import torch

    regular_file(path, MAX_FILE_BYTES)
    try:
        return torch.load(path, map_location="cpu", weights_only=True)
    except Exception as exc:  # a truncated or foreign file: say which, in one line
        raise CovermoveError(f"{path}: not a covermove checkpoint ({type(exc).__name__})") from None


def check_state_dict(path: Path, state: Any) -> dict[str, torch.Tensor]:
    """A state dict: names to finite tensors."""
    import torch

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
    """The scenario a run was trained on; a ``scenario.toml`` edited after training is refused, and so is a run
    without the ``references.json`` that records its digest."""
    path = Path(run_dir) / SCENARIO
    scenario = load_scenario(path)
    recorded = read_json(Path(run_dir) / REFERENCES)
    digest = recorded.get("scenario_sha256") if isinstance(recorded, dict) else None
    if not isinstance(digest, str):
        raise CovermoveError(f"{Path(run_dir) / REFERENCES}: scenario_sha256: missing (the digest of {SCENARIO})")
    if digest != scenario_digest(path):
        raise CovermoveError(
            f"{path}: changed after training (its SHA-256 is not the one in {REFERENCES}); the run's references "
            "no longer measure it: restore the file, or train a new run on the new scenario"
        )
    return scenario


# --------------------------------------------------------------------------- references


def write_references(
    run_dir: Path, placements: np.ndarray, references: Mapping[int, Sequence[Reference]]
) -> dict[str, Any]:
    """``references.json``: the scenario's digest, the evaluation placements and each team size's references."""
    data = {
        "scenario_sha256": scenario_digest(Path(run_dir) / SCENARIO),
        "placements": np.asarray(placements, dtype=np.float64).tolist(),
        "references": {str(n): [r.to_json() for r in refs] for n, refs in references.items()},
    }
    write_json(Path(run_dir) / REFERENCES, data)
    return data


def read_references(
    run_dir: Path, scenario: Scenario, sizes: Sequence[int]
) -> tuple[np.ndarray, dict[int, list[Reference]]]:
    """The evaluation placements ``(P, m)`` and each team size's references of a run, validated."""
    path = Path(run_dir) / REFERENCES
    data = read_json(path)
    shape = (
        f"{{placements: [[z, …], …], references: {{team size: [{{method, cost}}, …]}}}} with one reference per "
        f"placement for the team sizes {', '.join(map(str, sizes))}"
    )
    if not isinstance(data, dict) or not isinstance(data.get("placements"), list):
        raise CovermoveError(f"{path}: expected {shape}")
    m = scenario.n_adversaries
    rows = data["placements"]
    if not all(isinstance(r, list) and len(r) == m and all(checks.finite(v) for v in r) for r in rows):
        raise CovermoveError(f"{path}: expected {shape}")
    placements = np.array(rows, dtype=np.float64).reshape(-1, m)
    for row in placements:
        scenario.check_adversary_positions(row, source=str(path))
    table = data.get("references")
    out: dict[int, list[Reference]] = {}
    for n in sizes:
        entries = table.get(str(n)) if isinstance(table, dict) else None
        if not isinstance(entries, list) or len(entries) != len(placements):
            raise CovermoveError(f"{path}: expected {shape}")
        try:
            out[n] = [Reference.from_json(e) for e in entries]
        except CovermoveError as exc:
            raise CovermoveError(f"{path}: references: {exc}") from None
    return placements, out


def write_route_references(run_dir: Path, cases: Sequence[Scenario], references: Sequence[Reference]) -> None:
    """``references.json`` of a run on a set of routes: per held-out case (route and team size) its reference at its
    reference placement."""
    rows = [{"route": c.name, "n_robots": c.n_robots, "placement": list(c.reference_positions), "reference":
             r.to_json()} for c, r in zip(cases, references, strict=True)]  # fmt: skip
    digest = scenario_digest(Path(run_dir) / SCENARIO)
    write_json(Path(run_dir) / REFERENCES, {"scenario_sha256": digest, "routes": rows})


def read_route_references(run_dir: Path, cases: Sequence[Scenario]) -> list[Reference]:
    """The held-out cases' references of a run on a set of routes, validated against its routes."""
    path = Path(run_dir) / REFERENCES
    data = read_json(path)
    rows = data.get("routes") if isinstance(data, dict) else None
    shape = f"{{routes: [{{route, n_robots, placement, reference}}, …]}}, one per held-out case ({len(cases)})"
    if not isinstance(rows, list) or len(rows) != len(cases):
        raise CovermoveError(f"{path}: expected {shape}")
    out = []
    for k, (row, case) in enumerate(zip(rows, cases, strict=True)):
        if not isinstance(row, dict):
            raise CovermoveError(f"{path}: routes[{k}]: expected {{route, n_robots, placement, reference}}")
        mine = (row.get("route"), row.get("n_robots"), row.get("placement"))
        if mine != (case.name, case.n_robots, list(case.reference_positions)):
            raise CovermoveError(f"{path}: routes[{k}]: not the run's held-out route {case.name} with "
                                 f"{case.n_robots} robots at its reference placement")  # fmt: skip
        try:
            out.append(Reference.from_json(row.get("reference")))
        except CovermoveError as exc:
            raise CovermoveError(f"{path}: routes[{k}]: reference: {exc}") from None
    return out


# --------------------------------------------------------------------------- metrics


class MetricsLog:
    """``metrics.csv`` (and, where TensorBoard is installed, ``tb/``): one row per update, appended."""

    def __init__(self, run_dir: Path) -> None:
        self.path, self.run_dir = Path(run_dir) / METRICS, Path(run_dir)
        self.fields: tuple[str, ...] = METRIC_FIELDS  # the file's own header (an older run's is shorter)
        self._writer: Any = None

    def start(self) -> None:
        """A new run's file: the header alone."""
        write_text_atomic(self.path, ",".join(METRIC_FIELDS) + "\n")

    def append(self, row: dict[str, Any]) -> None:
        with self.path.open("a", newline="") as handle:
            csv.writer(handle).writerow([row.get(k, "") for k in self.fields])
        writer = self._tensorboard(row["env_steps"])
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

    def trim(self, update: int) -> None:
        """Keep the rows up to a checkpoint's update (the later ones will be written again). A partial last row (a
        run killed while appending) is dropped; any other malformed row is refused."""
        text = read_text(self.path)
        lines = text.split("\n")
        header = tuple(lines[0].split(","))
        if header not in (METRIC_FIELDS, METRIC_FIELDS[:-2]):
            raise CovermoveError(f"{self.path}: line 1: expected the header {','.join(METRIC_FIELDS)}")
        self.fields = header
        kept, last = [lines[0]], len(lines) - 1
        for number, line in enumerate(lines[1:], start=2):
            if not line:
                continue
            cells = next(csv.reader([line]))
            good = len(cells) == len(header) and cells[0].isdigit() and number <= last
            if not good:
                if number >= last:  # the final line, unterminated or cut short: written by a run that was killed
                    continue
                raise CovermoveError(f"{self.path}: line {number}: not a row of {len(header)} metrics")
            if int(cells[0]) <= update:
                kept.append(line)
        write_text_atomic(self.path, "\n".join(kept) + "\n")

    def close(self) -> None:
        if self._writer:
            self._writer.close()
        self._writer = None

    def _tensorboard(self, env_steps: int) -> Any:
        if self._writer is None:
            try:
                from torch.utils.tensorboard import SummaryWriter
            except ImportError:  # TensorBoard is optional: the CSV log is always written
                self._writer = False
                return None
            self._writer = SummaryWriter(str(self.run_dir / "tb"), purge_step=env_steps or None)
        return self._writer or None


def read_metrics(run_dir: str | Path, required: Sequence[str] = ()) -> dict[str, np.ndarray]:
    """The columns of ``run_dir/metrics.csv`` as float arrays (one entry per update, NaN for an empty cell); the
    header must hold the ``required`` columns. A last line without its newline and with too few cells (a row being
    written) is ignored."""
    path = Path(run_dir) / METRICS
    text = read_text(path)
    try:
        rows = list(csv.reader(text.splitlines()))
    except csv.Error as exc:
        raise CovermoveError(f"{path}: not a CSV file ({' '.join(str(exc).split())})") from None
    if not rows or not any(cell.strip() for cell in rows[0]):
        raise CovermoveError(f"{path}: empty (no header line)")
    header = [cell.strip() for cell in rows[0]]
    duplicates = sorted({name for name in header if header.count(name) > 1})
    if duplicates:
        raise CovermoveError(f"{path}: column {duplicates[0]!r} appears twice in the header")
    missing = [name for name in required if name not in header]
    if missing:
        raise CovermoveError(f"{path}: not a covermove metrics file (the header has no column {missing[0]!r})")
    body = rows[1:]
    if body and not text.endswith("\n") and len(body[-1]) < len(header):
        body = body[:-1]  # the trainer is appending this row right now
    values = []
    for line, row in enumerate(body, start=2):
        if not row:
            continue  # a blank line
        if len(row) != len(header):
            raise CovermoveError(f"{path}: line {line}: {len(row)} cells where the header has {len(header)}")
        parsed = []
        for name, cell in zip(header, row, strict=True):
            cell = cell.strip()
            try:
                parsed.append(float(cell) if cell else np.nan)
            except ValueError:
                shown = " ".join(cell.split())[:30]
                raise CovermoveError(f"{path}: line {line}: {name}: not a number: {shown!r}") from None
        values.append(parsed)
    table = np.array(values, dtype=np.float64).reshape(len(values), len(header))
    return {name: table[:, k].copy() for k, name in enumerate(header)}


# --------------------------------------------------------------------------- checkpoints


@dataclass
class Progress:
    """The counters a checkpoint carries."""

    update: int = 0
    env_steps: int = 0
    wall_seconds: float = 0.0
    last_eval: dict[str, Any] = field(default_factory=dict)

    def to_json(self) -> dict[str, Any]:
        return {"update": self.update, "env_steps": self.env_steps, "wall_seconds": self.wall_seconds,
                "last_eval": self.last_eval}  # fmt: skip


def save_checkpoint(run_dir: Path, state: dict[str, Any], model: dict[str, Any]) -> None:
    """``checkpoint.pt`` (the whole state of a run: ``state`` holds ``model`` and ``progress`` among the rest) and
    ``model.pt`` (the weights alone), each written atomically."""
    save_torch(Path(run_dir) / CHECKPOINT, state)
    save_torch(Path(run_dir) / MODEL, model)


def load_checkpoint(run_dir: Path) -> tuple[dict[str, Any], Progress]:
    """A run's checkpoint, read as tensors and plain containers, and its progress counters (validated); the
    caller restores the rest, each key naming the file in its errors."""
    path = Path(run_dir) / CHECKPOINT
    state = load_torch(path)
    if not isinstance(state, dict):
        raise CovermoveError(f"{path}: not a covermove checkpoint")
    p = state.get("progress")
    counters = ("update", "env_steps", "wall_seconds")
    if not isinstance(p, dict) or not all(checks.NON_NEGATIVE.problem(p.get(c)) is None for c in counters):
        raise CovermoveError(f"{path}: progress: update, env_steps and wall_seconds must be non-negative numbers")
    if not isinstance(p.get("update"), int) or not isinstance(p.get("env_steps"), int):
        raise CovermoveError(f"{path}: progress: update and env_steps must be integers")
    progress = Progress(p["update"], p["env_steps"], float(p["wall_seconds"]), dict(p.get("last_eval") or {}))
    return state, progress


# --------------------------------------------------------------------------- a trained team


SHIPPED = {"any-route": "the shared D-PPO that reads the route, trained on generated routes (docs/learning.md)"}
"""The policies shipped with covermove, by name: ``policy:any-route`` and ``covermove evaluate any-route`` use them
(a folder of that name in the working directory comes first)."""


def resolve_run(run_dir: str | Path) -> Path:
    """A run folder, or the folder of a shipped policy named :data:`SHIPPED` (where no such folder exists here)."""
    path = Path(run_dir)
    if not path.exists() and str(run_dir) in SHIPPED:
        return Path(__file__).resolve().parent / "shipped" / str(run_dir)
    return path


def load_agent(run_dir: str | Path, device: str = "cpu") -> tuple[TeamAgent, TrainConfig]:
    """The trained team of a run folder (or a shipped policy, :data:`SHIPPED`), ready to act."""
    import torch

    from covermove.learning.devices import check_device

    run_dir = resolve_run(run_dir)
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
