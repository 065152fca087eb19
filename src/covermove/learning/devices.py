"""The torch devices a run may use: one list for the settings and the command line, one check against this machine."""

from __future__ import annotations

from covermove import checks
from covermove.errors import CovermoveError

DEVICES = ("cpu", "cuda")
DEVICE = checks.choice(*DEVICES)


def check_device(device: str, what: str = "--device") -> str:
    """``device`` itself if it is one of :data:`DEVICES` and exists here; ``cuda`` without a GPU is a one-line
    error."""
    DEVICE(device, what)
    if device == "cuda":
        import torch

        if not torch.cuda.is_available():
            raise CovermoveError(f"{what} cuda: torch sees no CUDA device here (use --device cpu)")
    return device
