"""covermove: plan and learn how a team of robots crosses a route that adversaries make dangerous.

The top level is light; solvers, environments and plots are imported on first use.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

__version__ = "0.1.0"

_LAZY = {
    "Scenario": "covermove.scenario",
    "Adversary": "covermove.scenario",
    "RiskProfile": "covermove.scenario",
    "load_scenario": "covermove.scenario",
    "save_scenario": "covermove.scenario",
    "Trajectory": "covermove.trajectory",
    "replay": "covermove.trajectory",
    "simulate": "covermove.trajectory",
    "solve": "covermove.solvers",
    "SolveResult": "covermove.solvers",
    "parallel_env": "covermove.envs.parallel",
    "CovermoveError": "covermove.errors",
    "ScenarioError": "covermove.errors",
}

__all__ = sorted(_LAZY)

if TYPE_CHECKING:
    from covermove.envs.parallel import parallel_env
    from covermove.errors import CovermoveError, ScenarioError
    from covermove.scenario import Adversary, RiskProfile, Scenario, load_scenario, save_scenario
    from covermove.solvers import SolveResult, solve
    from covermove.trajectory import Trajectory, replay, simulate


def __getattr__(name: str) -> Any:
    if name in _LAZY:
        import importlib

        return getattr(importlib.import_module(_LAZY[name]), name)
    raise AttributeError(f"module 'covermove' has no attribute {name!r}")


def _register_envs() -> None:
    """Gymnasium entry point (``gymnasium.envs`` plugin): registers ``covermove/Route-v0``."""
    from covermove.envs import register

    register()
