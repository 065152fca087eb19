"""covermove: plan and learn how a team of robots crosses a route that adversaries make dangerous.

The top level is light; solvers, environments and plots are imported on first use.
"""

from __future__ import annotations

from typing import Any

__version__ = "0.1.0"

_LAZY = {
    "Scenario": "covermove.route.scenario",
    "Adversary": "covermove.route.scenario",
    "RiskProfile": "covermove.route.scenario",
    "load_scenario": "covermove.route.scenario",
    "save_scenario": "covermove.route.scenario",
    "generate_scenarios": "covermove.route.generate",
    "Trajectory": "covermove.route.trajectory",
    "replay": "covermove.route.trajectory",
    "simulate": "covermove.route.trajectory",
    "solve": "covermove.solvers",
    "SolveResult": "covermove.solvers",
    "parallel_env": "covermove.envs.parallel",
    "CovermoveError": "covermove.errors",
    "ScenarioError": "covermove.errors",
}

__all__ = sorted(_LAZY)


def __getattr__(name: str) -> Any:
    if name in _LAZY:
        import importlib

        return getattr(importlib.import_module(_LAZY[name]), name)
    raise AttributeError(f"module 'covermove' has no attribute {name!r}")


# ``import covermove`` registers ``covermove/Route-v0`` with Gymnasium, as ``import ale_py`` does for Atari.
from covermove.envs.registration import register as _register  # noqa: E402

_register()
