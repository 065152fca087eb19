"""Learning coordinated maneuver: D-PPO and H-PPO in PyTorch (the only part of covermove that imports torch).

Imported lazily: ``covermove --help`` and the solvers never load torch. Without torch installed, every entry
point fails with one sentence saying how to install it.
"""

from __future__ import annotations

import importlib
from typing import Any

from covermove.errors import CovermoveError

INSTALL = "learning needs PyTorch and TensorBoard: pip install torch==2.13.0 'covermove[rl]'"

_LAZY = {
    "TrainConfig": "covermove.learning.config",
    "train": "covermove.learning.trainer",
    "Trainer": "covermove.learning.trainer",
    "load_agent": "covermove.learning.runs",
    "LearnedPolicy": "covermove.learning.policy",
}

__all__ = sorted(_LAZY)


def require_torch() -> None:
    """Raise one clear sentence when torch is missing."""
    try:
        importlib.import_module("torch")
    except ImportError:
        raise CovermoveError(INSTALL) from None


def __getattr__(name: str) -> Any:
    if name in _LAZY:
        if name != "TrainConfig":
            require_torch()
        return getattr(importlib.import_module(_LAZY[name]), name)
    raise AttributeError(f"module 'covermove.learning' has no attribute {name!r}")
