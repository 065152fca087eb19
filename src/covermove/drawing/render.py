"""``rgb_array`` rendering of a route with matplotlib (Agg canvas, no pyplot; imported on first use).

The route is the horizontal axis ``0..L``; each adversary's zone is shaded in its own colour with an opacity that
follows its risk profile (evaluated by :func:`covermove.route.cost.risk_and_zones`); robots are discs at their
positions, stacked when they coincide, filled with the colour of the adversary they guarded at the last step
(white when they guarded nothing).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from covermove.route import cost
from covermove.route.scenario import Scenario

_GRID = 600  # samples of the route for the zone shading
_MAX_ALPHA = 0.8


def _matplotlib() -> tuple[Any, Any, Any]:
    try:
        from matplotlib import colors
        from matplotlib.backends.backend_agg import FigureCanvasAgg
        from matplotlib.figure import Figure
    except ImportError:
        from gymnasium.error import DependencyNotInstalled

        raise DependencyNotInstalled(
            "render_mode='rgb_array' needs matplotlib: install matplotlib (pip install matplotlib)."
        ) from None
    return colors, Figure, FigureCanvasAgg


class RouteRenderer:
    """Draws one route state into a reused figure and returns it as a ``uint8`` array ``(H, W, 3)``."""

    def __init__(self, scenario: Scenario, width: int = 720, height: int = 240, dpi: int = 80) -> None:
        colors, figure_cls, canvas_cls = _matplotlib()
        self.scenario = scenario
        n, m, length = scenario.n_robots, scenario.n_adversaries, scenario.route_length
        from covermove.drawing.plots import adversary_colours

        self.colours = [colors.to_rgb(c) for c in adversary_colours(scenario)]  # the same colours as the figures
        self._grid = np.linspace(0.0, length, _GRID)
        peaks = [a.profile.max_value() * scenario.risk_scale for a in scenario.adversaries]
        self._peak = max(max(peaks), 1e-12)

        self._robot_top = n + 0.2
        self._bands = [(self._robot_top + 0.25 + 0.75 * j, self._robot_top + 0.25 + 0.75 * j + 0.6) for j in range(m)]
        self._top = self._robot_top + 0.25 + 0.75 * m

        self.figure = figure_cls(figsize=(width / dpi, height / dpi), dpi=dpi)
        self.canvas = canvas_cls(self.figure)
        ax = self.figure.add_axes((0.03, 0.2, 0.94, 0.68))
        self.ax = ax
        ax.set_xlim(-0.01 * length, 1.01 * length)
        ax.set_ylim(0.0, self._top)
        ax.set_yticks([])
        ax.set_xlabel("route position")
        ax.axhline(self._robot_top, color="0.7", lw=0.8)
        ax.axvline(0.0, color="0.3", lw=1)
        ax.axvline(length, color="0.3", lw=1, ls="--")
        # One band per adversary above the robots: its colour, opacity ∝ risk; dotted edges across the robots.
        self._zones = [
            ax.imshow(np.zeros((1, _GRID, 4)), extent=(0.0, length, lo, hi), aspect="auto", zorder=1)
            for lo, hi in self._bands
        ]
        self._edges = [
            ax.vlines([0.0, 0.0], 0.0, self._robot_top, colors=[c], linestyles=":", lw=1.2, zorder=2)
            for c in self.colours
        ]
        self._markers = [
            ax.plot([], [], marker="v", ms=10, color=c, mec="k", ls="none", zorder=3)[0] for c in self.colours
        ]
        self._labels = [
            ax.text(0.0, 0.0, f" {adv.name}", ha="left", va="center", fontsize=9, color="k", zorder=3)
            for adv in scenario.adversaries
        ]
        self._robots = ax.scatter(
            np.zeros(n), np.zeros(n), s=260, c=[(1, 1, 1)] * n, edgecolors="k", linewidths=1.5, zorder=4
        )
        self._names = [ax.text(0.0, 0.0, str(i), ha="center", va="center", fontsize=9, zorder=5) for i in range(n)]
        self._title = self.figure.text(0.5, 0.97, "", ha="center", va="top", fontsize=11)
        self._shown: tuple[float, ...] | None = None

    def _shade(self, adversary_positions: np.ndarray) -> None:
        """Recompute the zone bands (only when the adversaries moved)."""
        key = tuple(float(z) for z in adversary_positions)
        if key == self._shown:
            return
        self._shown = key
        raw, in_zone = cost.risk_and_zones(self.scenario, self._grid[None], np.asarray(key)[None])  # (1, G, m)
        for j, adversary in enumerate(self.scenario.adversaries):
            rgba = np.empty((1, _GRID, 4))
            rgba[..., :3] = self.colours[j]
            rgba[0, :, 3] = np.where(in_zone[0, :, j], 0.08 + _MAX_ALPHA * raw[0, :, j] / self._peak, 0.0)
            self._zones[j].set_data(rgba)
            lo, hi = adversary.zone(key[j])
            self._edges[j].set_segments([[(lo, 0.0), (lo, self._robot_top)], [(hi, 0.0), (hi, self._robot_top)]])
            middle = sum(self._bands[j]) / 2
            self._markers[j].set_data([key[j]], [middle])
            self._labels[j].set_position((key[j] + 0.01 * self.scenario.route_length, middle))

    def draw(
        self,
        robot_positions: np.ndarray,
        adversary_positions: np.ndarray,
        guards: np.ndarray,
        step: int,
        total_cost: float,
    ) -> np.ndarray:
        """Render one state; ``guards`` are the guards of the last step (-1: none)."""
        self._shade(np.asarray(adversary_positions, dtype=np.float64))
        s = np.asarray(robot_positions, dtype=np.float64)
        tolerance = self.scenario.route_length / 80
        levels = np.array([np.sum(np.abs(s[:i] - s[i]) < tolerance) for i in range(len(s))])
        y = 0.6 + levels
        self._robots.set_offsets(np.column_stack([s, y]))
        guards = np.asarray(guards, dtype=np.int64)
        faces = [self.colours[g] if g >= 0 else (1.0, 1.0, 1.0) for g in guards]
        self._robots.set_facecolors(faces)
        for i, text in enumerate(self._names):
            text.set_position((s[i], y[i]))
            text.set_color("w" if guards[i] >= 0 else "k")
        self._title.set_text(f"{self.scenario.name}   step {int(step)}   cost {float(total_cost):.2f}")
        self.canvas.draw()
        return np.asarray(self.canvas.buffer_rgba())[..., :3].copy()

    def close(self) -> None:
        self.figure.clear()
