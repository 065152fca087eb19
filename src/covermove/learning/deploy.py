"""Running an exported team policy (``covermove export RUN -o team.onnx``) with onnxruntime alone — no torch.

``OnnxPolicy(path)(robots (B, n), adversaries (B, m))`` gives each robot's speed and guard, for any batch and team
size; :meth:`OnnxPolicy.closed_loop` binds it to a scenario as a closed-loop policy for :func:`covermove.simulate`,
applying the environments' rule for finished robots (docs/model.md §2.4) as a trained team does.

Everything that crosses the boundary is checked, in one line each (:class:`~covermove.errors.CovermoveError`): on
load, that the file has exactly an export's inputs and outputs (names, element types, ranks, a fixed adversary
count, dynamic batch and team sizes) and the speed bound the export records; on every call, the positions (finite,
non-empty, shaped ``(n,)``/``(B, n)`` and ``(m,)``/``(B, m)`` for the model's ``m``) and what the model returns
(speeds finite within ``[0, max_speed]``, guards integers in ``-1..m-1``).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from covermove.errors import CovermoveError
from covermove.route import cost
from covermove.route.scenario import Scenario

INPUTS, OUTPUTS = ("robots", "adversaries"), ("speeds", "guards")
TYPES = dict(robots="tensor(double)", adversaries="tensor(double)", speeds="tensor(double)", guards="tensor(int64)")
MAX_SPEED_KEY = "covermove.max_speed"
"""The metadata entry in which ``covermove export`` records the scenario's ``max_speed``."""
SPEED_TOLERANCE = 1e-9
"""Speeds above ``max_speed`` by at most this fraction of it are rounding, and are accepted."""


class OnnxPolicy:
    """An exported team policy run by onnxruntime. ``max_speed`` bounds the speeds it may return: by default the one
    the export records (a file written without it needs ``max_speed``)."""

    def __init__(self, path: str | Path, max_speed: float | None = None) -> None:
        try:
            import onnxruntime
        except ImportError:
            raise CovermoveError(
                "running an exported policy needs onnxruntime: pip install 'covermove[onnx]'"
            ) from None
        self.path = Path(path)
        if not self.path.is_file():
            raise CovermoveError(f"{path}: no such file")
        options = onnxruntime.SessionOptions()
        options.log_severity_level = 4  # fatal only: its errors come back as exceptions, reported in one line
        try:
            self.session = onnxruntime.InferenceSession(str(path), options, providers=["CPUExecutionProvider"])
        except Exception as exc:  # onnxruntime's own errors: a file that is not a covermove export
            raise CovermoveError(f"{path}: not an ONNX team policy ({type(exc).__name__})") from None
        self.n_adversaries = self._check_signature()
        self.max_speed = self._max_speed(max_speed)

    def _check_signature(self) -> int:
        """The model's adversary count, once its inputs and outputs are exactly an export's."""
        args = {"inputs": self.session.get_inputs(), "outputs": self.session.get_outputs()}
        for kind, expected in (("inputs", INPUTS), ("outputs", OUTPUTS)):
            names = [a.name for a in args[kind]]
            if names != list(expected):
                raise CovermoveError(f"{self.path}: expected the {kind} {', '.join(expected)}, got {', '.join(names)}")
        for arg in (*args["inputs"], *args["outputs"]):
            if arg.type != TYPES[arg.name] or len(arg.shape) != 2:
                raise CovermoveError(
                    f"{self.path}: {arg.name} must be a {TYPES[arg.name]} of rank 2 (batch, …), got {arg.type} of "
                    f"shape {arg.shape}: not a covermove export"
                )
        shapes = {a.name: a.shape for a in (*args["inputs"], *args["outputs"])}
        m = shapes["adversaries"][1]
        if not isinstance(m, int) or m < 1:
            raise CovermoveError(f"{self.path}: adversaries must have a fixed count, got shape {shapes['adversaries']}")
        fixed = [name for name, shape in shapes.items() if isinstance(shape[0], int)]
        fixed += [name for name in ("robots", *OUTPUTS) if isinstance(shapes[name][1], int)]
        if fixed:
            raise CovermoveError(
                f"{self.path}: an export takes any batch and team size, but {fixed[0]} has the fixed shape "
                f"{shapes[fixed[0]]}"
            )
        return m

    def _max_speed(self, given: float | None) -> float:
        recorded = self.session.get_modelmeta().custom_metadata_map.get(MAX_SPEED_KEY)
        if given is None and recorded is None:
            raise CovermoveError(
                f"{self.path}: the file records no {MAX_SPEED_KEY} (not written by covermove export, or by an "
                "older one): give OnnxPolicy(path, max_speed=…)"
            )
        try:
            value = float(given if given is not None else recorded)
        except (TypeError, ValueError):
            value = float("nan")
        if not (0 < value < float("inf")):
            where = "max_speed" if given is not None else f"{self.path}: {MAX_SPEED_KEY}"
            raise CovermoveError(
                f"{where}: expected a positive number, got {given if given is not None else recorded!r}"
            )
        return value

    def __call__(self, robots: Any, adversaries: Any) -> tuple[np.ndarray, np.ndarray]:
        """Speeds (float64) and guards (int64), ``(B, n)`` each, for positions ``(B, n)`` and ``(B, m)`` (or one
        state, ``(n,)`` and ``(m,)``)."""
        r = _positions(robots, "robots")
        z = _positions(adversaries, "adversaries")
        if z.shape[1] != self.n_adversaries:
            raise CovermoveError(
                f"adversaries: the policy was exported for {self.n_adversaries} adversaries, got {z.shape[1]} "
                f"position(s) per state"
            )
        if len(r) != len(z):
            raise CovermoveError(f"robots and adversaries: {len(r)} state(s) of robots, {len(z)} of adversaries")
        try:
            speeds, guards = self.session.run(list(OUTPUTS), {"robots": r, "adversaries": z})
        except Exception as exc:  # onnxruntime's errors: a model that is not an export after all
            first = " ".join(str(exc).split())[:160]
            raise CovermoveError(f"{self.path}: onnxruntime failed ({type(exc).__name__}: {first})") from None
        return self._check_outputs(np.asarray(speeds), np.asarray(guards), r.shape)

    def _check_outputs(self, speeds: np.ndarray, guards: np.ndarray, shape: tuple[int, ...]) -> tuple[Any, Any]:
        if speeds.shape != shape or guards.shape != shape:
            raise CovermoveError(
                f"{self.path}: returned speeds {speeds.shape} and guards {guards.shape} for robots {shape}"
            )
        if speeds.dtype != np.float64 or not np.issubdtype(guards.dtype, np.integer):
            raise CovermoveError(f"{self.path}: returned speeds of {speeds.dtype} and guards of {guards.dtype}")
        top = self.max_speed * (1 + SPEED_TOLERANCE)
        bad = ~(np.isfinite(speeds) & (speeds >= 0) & (speeds <= top))
        if bad.any():
            raise CovermoveError(
                f"{self.path}: returned the speed {float(speeds[bad][0])!r}, outside [0, max_speed = "
                f"{self.max_speed:g}] (docs/model.md §1.4)"
            )
        wrong = (guards < -1) | (guards >= self.n_adversaries)
        if wrong.any():
            raise CovermoveError(
                f"{self.path}: returned the guard {int(guards[wrong][0])}, outside -1..{self.n_adversaries - 1} "
                "(docs/model.md §1.4)"
            )
        return speeds, guards.astype(np.int64, copy=False)

    def closed_loop(self, scenario: Scenario) -> Any:
        """A :data:`covermove.route.trajectory.Policy` on ``scenario``: its speeds, and the guards that
        :func:`covermove.route.cost.transition` applies (a finished robot's action is ignored). The scenario must
        have the model's adversary count and speed bound."""
        if scenario.n_adversaries != self.n_adversaries or scenario.max_speed != self.max_speed:
            raise CovermoveError(
                f"{self.path}: exported for {self.n_adversaries} adversaries and max_speed {self.max_speed:g}; "
                f"{scenario.name} has {scenario.n_adversaries} and {scenario.max_speed:g}"
            )

        def act(robot_positions: np.ndarray, adversary_positions: np.ndarray, t: int) -> tuple[np.ndarray, np.ndarray]:
            robots, adversaries = robot_positions[None], adversary_positions[None]
            speeds, guards = self(robots, adversaries)
            out = cost.transition(scenario, robots, speeds, adversaries, guards)
            return np.where(robots >= scenario.route_length, 0.0, speeds)[0], out.guards[0]

        return act


def _positions(values: Any, name: str) -> np.ndarray:
    """Finite positions as float64 ``(B, k)``, from ``(k,)`` (one state) or ``(B, k)``, neither empty."""
    try:
        array = np.asarray(values, dtype=np.float64)
    except (TypeError, ValueError):
        raise CovermoveError(f"{name}: expected numbers, got {type(values).__name__}") from None
    if array.ndim not in (1, 2):
        raise CovermoveError(f"{name}: expected positions (k,) or (B, k), got shape {array.shape}")
    if array.size == 0:
        raise CovermoveError(f"{name}: no positions (shape {array.shape})")
    if not np.isfinite(array).all():
        raise CovermoveError(f"{name}: positions must be finite, got {float(array[~np.isfinite(array)][0])!r}")
    return np.ascontiguousarray(np.atleast_2d(array))
