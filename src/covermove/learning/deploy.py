"""Running an exported team policy (``covermove export RUN -o team.onnx``) with onnxruntime alone — no torch.

``OnnxPolicy(path)(robots (B, n), adversaries (B, m))`` gives each robot's speed and guard, for any batch and team
size; :meth:`OnnxPolicy.closed_loop` binds it to a scenario as a closed-loop policy for :func:`covermove.simulate`,
applying the environments' rule for finished robots (docs/model.md §2.4) as a trained team does.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from covermove.errors import CovermoveError
from covermove.route import cost
from covermove.route.scenario import Scenario

INPUTS, OUTPUTS = ("robots", "adversaries"), ("speeds", "guards")


class OnnxPolicy:
    """An exported team policy run by onnxruntime."""

    def __init__(self, path: str | Path) -> None:
        try:
            import onnxruntime
        except ImportError:
            raise CovermoveError(
                "running an exported policy needs onnxruntime: pip install 'covermove[onnx]'"
            ) from None
        if not Path(path).is_file():
            raise CovermoveError(f"{path}: no such file")
        options = onnxruntime.SessionOptions()
        options.log_severity_level = 3
        try:
            self.session = onnxruntime.InferenceSession(str(path), options, providers=["CPUExecutionProvider"])
        except Exception as exc:  # onnxruntime's own errors: a file that is not a covermove export
            raise CovermoveError(f"{path}: not an ONNX team policy ({type(exc).__name__})") from None
        names = [i.name for i in self.session.get_inputs()]
        if names != list(INPUTS):
            raise CovermoveError(f"{path}: expected the inputs {', '.join(INPUTS)}, got {', '.join(names)}")

    def __call__(self, robots: Any, adversaries: Any) -> tuple[np.ndarray, np.ndarray]:
        """Speeds (float64) and guards (int64), ``(B, n)`` each, for positions ``(B, n)`` and ``(B, m)``."""
        feed = {
            "robots": np.atleast_2d(np.asarray(robots, dtype=np.float64)),
            "adversaries": np.atleast_2d(np.asarray(adversaries, dtype=np.float64)),
        }
        speeds, guards = self.session.run(list(OUTPUTS), feed)
        return speeds, guards

    def closed_loop(self, scenario: Scenario) -> Any:
        """A :data:`covermove.route.trajectory.Policy` on ``scenario``: its speeds, and the guards that
        :func:`covermove.route.cost.transition` applies (a finished robot's action is ignored)."""

        def act(robot_positions: np.ndarray, adversary_positions: np.ndarray, t: int) -> tuple[np.ndarray, np.ndarray]:
            robots, adversaries = robot_positions[None], adversary_positions[None]
            speeds, guards = self(robots, adversaries)
            out = cost.transition(scenario, robots, speeds, adversaries, guards)
            return np.where(robots >= scenario.route_length, 0.0, speeds)[0], out.guards[0]

        return act
