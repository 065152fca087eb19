"""The house style of every covermove figure: colours, line styles, matplotlib's settings and the zone shading.

The trajectory and environment figures (:mod:`covermove.drawing.plots`), the animated crossing
(:mod:`covermove.drawing.animation`), the environments' renderer and the learning curves all draw with these, so a
crossing looks the same wherever it is shown. Matplotlib is imported on first use (:func:`matplotlib`).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import TYPE_CHECKING, Any

import numpy as np

from covermove.errors import CovermoveError
from covermove.route import cost
from covermove.route.scenario import Scenario

if TYPE_CHECKING:
    from matplotlib.axes import Axes
    from matplotlib.figure import Figure

POSITION_COLOUR = "tab:purple"  # the paper's purple dash for an adversary that moves
ZONE_ALPHA = 0.55  # opacity of a zone band where its risk peaks
TAB_NAMES = ("red", "blue", "green", "orange", "brown", "pink", "olive", "cyan", "gray", "grey")
PALETTE = ("tab:red", "tab:blue", "tab:green", "tab:orange", "tab:brown", "tab:pink", "tab:olive", "tab:cyan")
ROBOT_LINESTYLES = ("-", "--", "-.", ":")
ROBOT_MARKERS = ("o", "s", "^", "D", "v", "P", "X", "h")
ROBOT_GREYS = ("0.10", "0.40", "0.25", "0.55")
STYLE = {
    "font.size": 10,
    "axes.titlesize": 10.5,
    "axes.labelsize": 10,
    "legend.fontsize": 9,
    "xtick.labelsize": 9,
    "ytick.labelsize": 9,
    "axes.spines.top": False,
    "axes.spines.right": False,
    "axes.linewidth": 0.8,
    "grid.color": "0.85",
    "grid.linewidth": 0.5,
    "legend.frameon": False,
}


def matplotlib() -> Any:
    """The matplotlib module, or one clear error when it is not installed."""
    try:
        # matplotlib and the submodules used below as its attributes
        import matplotlib
        import matplotlib.figure
        import matplotlib.legend_handler
        import matplotlib.lines
        import matplotlib.patches
        import matplotlib.ticker
    except ImportError:
        raise CovermoveError("plotting needs matplotlib: pip install matplotlib") from None
    return matplotlib


def text_label(name: str, limit: int = 40) -> str:
    """A name for a figure: one line, at most ``limit`` characters, no mathtext (``$`` is drawn as is)."""
    text = " ".join(str(name).split()).replace("$", r"\$")
    return text if len(text) <= limit else text[: limit - 1] + "…"


def new_axes(ax: Axes | None, figsize: tuple[float, float]) -> tuple[Figure, Axes]:
    """The figure and axes to draw on: ``ax`` itself, or a fresh constrained-layout figure."""
    mpl = matplotlib()
    if ax is not None:
        return ax.figure, ax
    with mpl.rc_context(STYLE):
        fig = mpl.figure.Figure(figsize=figsize, layout="constrained")
        return fig, fig.add_subplot()


def adversary_colours(scenario: Scenario) -> list[str]:
    """One colour per adversary: its name when that is a colour (``red`` → ``tab:red``), else a free palette entry."""
    from matplotlib.colors import is_color_like

    colours: list[str | None] = []
    for adversary in scenario.adversaries:
        name = adversary.name.lower()
        if name in TAB_NAMES:
            colours.append("tab:gray" if name == "grey" else f"tab:{name}")
        elif is_color_like(name) and name != POSITION_COLOUR:
            colours.append(name)
        else:
            colours.append(None)
    free = [c for c in PALETTE if c not in colours]
    spare = iter(free * (len(colours) // max(len(free), 1) + 1))
    return [c if c is not None else next(spare) for c in colours]


def peak_risk(scenario: Scenario, j: int) -> float:
    return scenario.risk_scale * scenario.adversaries[j].profile.max_value()


def rgba(colour: str) -> np.ndarray:
    from matplotlib.colors import to_rgba

    return np.array(to_rgba(colour))


def zone_image(scenario: Scenario, placement: np.ndarray, colours: Sequence[str], resolution: int) -> np.ndarray:
    """RGBA image ``(resolution, T, 4)`` of all zones: row = height on the route, column = time step.

    Each adversary's opacity is ``ZONE_ALPHA·f_j / max_k f_k`` (one scale for all, so darker means riskier);
    overlapping zones combine order-independently: opacity ``1 − Π(1 − a_j)``, colour the ``a``-weighted mean.
    """
    steps = len(placement)
    heights = (np.arange(resolution) + 0.5) * scenario.route_length / resolution
    raw, _ = cost.risk_and_zones(scenario, np.broadcast_to(heights, (steps, resolution)), placement)
    top = max((peak_risk(scenario, j) for j in range(scenario.n_adversaries)), default=0.0)
    image = np.zeros((resolution, steps, 4))
    if top <= 0:
        return image
    opacity = ZONE_ALPHA * np.clip(raw.transpose(1, 0, 2) / top, 0.0, 1.0)  # (H, T, m)
    rgb = np.array([rgba(c)[:3] for c in colours])  # (m, 3)
    weight = opacity.sum(axis=-1, keepdims=True)
    image[..., :3] = np.divide(opacity @ rgb, weight, out=np.ones((resolution, steps, 3)), where=weight > 0)
    image[..., 3] = 1.0 - np.prod(1.0 - opacity, axis=-1)
    return image


def route_grid(scenario: Scenario, placements: np.ndarray) -> np.ndarray:
    """Route points for drawing profiles: a fine grid plus every zone edge and peak (with points just outside)."""
    length = scenario.route_length
    points = [np.linspace(0.0, length, 1001)]
    eps = 1e-6 * max(length, 1.0)
    for j, adversary in enumerate(scenario.adversaries):
        lo, hi = adversary.profile.zone_offsets
        inner = [p[0] for p in adversary.profile.points] if adversary.profile.kind == "table" else [0.0]
        for z in np.unique(placements[:, j]):
            for offset in (lo, hi, *inner):
                points.append(np.array([z + offset]))
            points.append(np.array([z + lo - eps, z + hi + eps]))
    grid = np.unique(np.concatenate(points))
    return grid[(grid >= 0) & (grid <= length)]
