"""Figures in the style of the paper: trajectories over time (Fig. 4) and risk profiles over the route (Fig. 3).

Matplotlib is imported on first use and only through :class:`matplotlib.figure.Figure`, so no display or
pyplot state is needed; pass ``ax=`` to draw into an existing axes instead.
"""

from __future__ import annotations

import io
import math
import os
import warnings
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from covermove.drawing.style import (
    POSITION_COLOUR,
    ROBOT_GREYS,
    ROBOT_LINESTYLES,
    ROBOT_MARKERS,
    STYLE,
    adversary_colours,
    matplotlib,
    new_axes,
    peak_risk,
    route_grid,
    text_label,
    zone_image,
)
from covermove.errors import CovermoveError
from covermove.files import write_bytes_atomic
from covermove.route import cost
from covermove.route.scenario import Adversary, Scenario, load_scenario
from covermove.route.trajectory import Trajectory

if TYPE_CHECKING:
    from matplotlib.axes import Axes
    from matplotlib.figure import Figure

TRAJECTORY_SIZE = (7.0, 4.0)
ENVIRONMENT_SIZE = (5.0, 3.0)
SAVE_FORMATS = (".png", ".pdf", ".svg")


# --------------------------------------------------------------------------- trajectory (paper Fig. 4)


def plot_trajectory(
    scenario: Scenario,
    trajectory: Trajectory,
    title: str | None = None,
    ax: Axes | None = None,
    method: str | None = None,
    *,
    show_adversary_positions: bool | None = None,
    show_zone_edges: bool = False,
    show_profiles: bool = False,
    legend: bool = True,
    resolution: int = 400,
) -> Figure:
    """Positions over time, one line per robot, over the adversaries' zones (the paper's Fig. 4).

    x is the time step ``0..T``, y the position on the route ``0..L``; the slope of a line is the robot's speed.
    Each adversary's zone is a band in its colour whose opacity follows its risk ``η·f_j`` on one scale for all
    adversaries (darker where the risk is higher); column ``[t, t+1]`` uses the placement of step ``t``, so a band
    shifts when its adversary moves.
    The marker at ``t+1`` (the end of step ``t``, where its cost is counted) is filled with the colour of the
    adversary the robot guards in that step when the guard has an effect (inside the zone, below full speed) and
    hollow otherwise. ``show_adversary_positions`` draws each adversary's position as a purple dashed line
    (``None``: only for adversaries that move); ``show_zone_edges`` outlines the zones with thin dashes;
    ``show_profiles`` adds a narrow side panel with each risk profile ``η·f_j`` over the route at the last
    placement, which keeps overlapping zones readable.
    """
    mpl = matplotlib()
    positions = np.asarray(trajectory.robot_positions, dtype=np.float64)
    speeds = np.asarray(trajectory.speeds, dtype=np.float64)
    guards = np.asarray(trajectory.guards, dtype=np.int64)
    steps, n = speeds.shape
    m = scenario.n_adversaries
    placement = np.asarray(trajectory.adversary_positions, dtype=np.float64).reshape(steps, -1 if steps else m)
    if placement.shape[1] != m or positions.shape != (steps + 1, n) or guards.shape != (steps, n):
        raise CovermoveError(
            f"trajectory does not fit scenario {scenario.name}: positions {positions.shape}, speeds {speeds.shape}, "
            f"guards {guards.shape}, adversary positions {placement.shape} for {m} adversaries"
        )
    length = scenario.route_length
    colours = adversary_colours(scenario)
    fig, ax = new_axes(ax, TRAJECTORY_SIZE)
    time = np.arange(steps + 1)

    with mpl.rc_context(STYLE):
        if steps:
            ax.imshow(
                zone_image(scenario, placement, colours, resolution),
                extent=(0, steps, 0, length),
                origin="lower",
                aspect="auto",
                interpolation="nearest",
                zorder=0.5,
            )
        edge_time = time.astype(np.float64)
        handles_extra = []
        for j, adversary in enumerate(scenario.adversaries if steps else ()):
            z = np.append(placement[:, j], placement[-1, j])
            if show_zone_edges:
                lo, hi = adversary.profile.zone_offsets
                for offset in (lo, hi):
                    ax.plot(
                        edge_time,
                        np.clip(z + offset, 0, length),
                        drawstyle="steps-post",
                        color=colours[j],
                        lw=0.8,
                        ls=(0, (4, 3)),
                        alpha=0.8,
                        zorder=1,
                    )
            moves = not np.all(z == z[0])
            if show_adversary_positions or (show_adversary_positions is None and moves):
                (line,) = ax.plot(
                    edge_time,
                    z,
                    drawstyle="steps-post",
                    color=POSITION_COLOUR,
                    lw=1.4,
                    ls=(0, (5, 3)),
                    zorder=1.5,
                    label=f"{text_label(adversary.name)} position",
                )
                handles_extra.append(line)

        # Robots: a neutral line each, markers coloured by the adversary guarded (effective guards only).
        alpha = cost.guard_alpha(scenario, speeds)
        _, in_zone = cost.risk_and_zones(scenario, positions[1:], placement)
        guarded = np.take_along_axis(in_zone, np.clip(guards, 0, None)[..., None], axis=-1)[..., 0]
        effective = (guards >= 0) & guarded & (alpha < 1.0)
        robot_handles = []
        marker_size = 30 if steps <= 40 else 18
        for i in range(n):
            grey = ROBOT_GREYS[i % len(ROBOT_GREYS)]
            style = ROBOT_LINESTYLES[i % len(ROBOT_LINESTYLES)]
            marker = ROBOT_MARKERS[i % len(ROBOT_MARKERS)]
            (line,) = ax.plot(
                time,
                positions[:, i],
                color=grey,
                ls=style,
                lw=1.5,
                zorder=2,
                clip_on=False,
                label=f"robot {i + 1}",
                gid="robot",
            )
            faces = [colours[g] if e else "white" for g, e in zip(guards[:, i], effective[:, i], strict=True)]
            edges = ["0.15" if e else "0.45" for e in effective[:, i]]
            ax.scatter(
                time[1:],
                positions[1:, i],
                s=marker_size,
                marker=marker,
                c=faces,
                edgecolors=edges,
                linewidths=0.7,
                zorder=3,
                clip_on=False,
            )
            robot_handles.append(
                mpl.lines.Line2D(
                    [],
                    [],
                    color=grey,
                    ls=style,
                    lw=1.5,
                    marker=marker,
                    markersize=5,
                    markerfacecolor="white",
                    markeredgecolor="0.3",
                    label=f"robot {i + 1}",
                )
            )

        ax.set_xlim(0, max(steps, 1))
        ax.set_ylim(0, length)
        ax.set_xlabel("time step")
        ax.set_ylabel("position on route")
        ax.xaxis.set_major_locator(mpl.ticker.MaxNLocator(integer=True))
        ax.grid(True, which="major", zorder=0)
        ax.set_axisbelow(True)
        ax.set_title(title if title is not None else _trajectory_title(scenario, trajectory, method, n), loc="left")
        if show_profiles and steps:
            _profile_panel(ax, scenario, placement[-1], colours)
        if legend:
            guard_handles = [
                (
                    mpl.patches.Patch(facecolor=colours[j], alpha=0.35, edgecolor="none"),
                    mpl.lines.Line2D(
                        [],
                        [],
                        ls="",
                        marker="o",
                        markersize=5,
                        markerfacecolor=colours[j],
                        markeredgecolor="0.15",
                        markeredgewidth=0.7,
                    ),
                )
                for j in range(m)
            ]
            no_guard = mpl.lines.Line2D(
                [],
                [],
                ls="",
                marker="o",
                markersize=5,
                markerfacecolor="white",
                markeredgecolor="0.45",
                markeredgewidth=0.7,
            )
            handles = [*robot_handles, *guard_handles, no_guard, *handles_extra]
            labels = [h.get_label() for h in robot_handles]
            labels += [f"{text_label(a.name)}: zone, guarded" for a in scenario.adversaries]
            labels += ["no guard", *(h.get_label() for h in handles_extra)]
            ax.legend(
                handles,
                labels,
                loc="upper left",
                bbox_to_anchor=(1.17 if show_profiles and steps else 1.01, 1.0),
                borderaxespad=0.0,
                handlelength=2.4,
                handler_map={tuple: mpl.legend_handler.HandlerTuple(ndivide=1)},
            )
    return fig


def _profile_panel(ax: Axes, scenario: Scenario, z: np.ndarray, colours: Sequence[str]) -> None:
    """A narrow panel right of ``ax`` with each adversary's risk over the route (position up, risk across)."""
    side = ax.inset_axes((1.03, 0.0, 0.11, 1.0), sharey=ax)
    grid = route_grid(scenario, z[None])
    raw, in_zone = cost.risk_and_zones(scenario, grid[None], z[None])
    for j in range(scenario.n_adversaries):
        inside = in_zone[0, :, j]
        curve = np.where(inside, raw[0, :, j], np.nan)
        side.fill_betweenx(grid, curve, where=inside, color=colours[j], alpha=0.25, lw=0)
        side.plot(curve, grid, color=colours[j], lw=1.1)
    top = max((peak_risk(scenario, j) for j in range(scenario.n_adversaries)), default=1.0) or 1.0
    side.set_xlim(0, 1.05 * top)
    side.set_xticks([0, top])
    side.set_xlabel("risk", labelpad=1)
    side.tick_params(axis="y", left=False, labelleft=False)
    side.tick_params(axis="x", labelsize=8)
    side.spines[["top", "right", "left"]].set_visible(False)
    side.grid(False)


def _trajectory_title(scenario: Scenario, trajectory: Trajectory, method: str | None, n: int) -> str:
    head = f"{text_label(scenario.name)}" + (f" — {text_label(method)}" if method else "")
    head += f", {n} robot{'s' if n != 1 else ''}"
    status = "" if trajectory.finished else ", unfinished"
    return (
        f"{head}, {trajectory.steps} steps{status}\n"
        f"team cost J = {trajectory.cost:.2f}  (risk {trajectory.total_risk:.2f} + "
        f"time {trajectory.total_time_penalty:.2f})"
    )


# --------------------------------------------------------------------------- environment (paper Fig. 3)


def plot_environment(
    scenario: Scenario,
    adversary_positions: Sequence[float] | None = None,
    ax: Axes | None = None,
    *,
    show_candidates: bool = True,
    title: str | None = None,
    legend: bool = True,
) -> Figure:
    """Each adversary's risk ``η·f_j`` over the route for one placement (the paper's Fig. 3).

    ``adversary_positions`` defaults to the reference placement. With ``show_candidates`` the profiles at the other
    positions of each set ``D_j`` are drawn as light lines (the envelope of possible zones), and ``D_j`` is
    marked on the route axis.
    """
    mpl = matplotlib()
    placement = scenario.reference_positions if adversary_positions is None else adversary_positions
    z = np.array(scenario.check_adversary_positions(placement))
    colours = adversary_colours(scenario)
    m = scenario.n_adversaries
    candidates = [np.array(sorted(set(a.positions)), dtype=np.float64) for a in scenario.adversaries]
    rows = [z[None]]
    for j in range(m):
        others = np.repeat(z[None], len(candidates[j]), axis=0)
        others[:, j] = candidates[j]
        rows.append(others)
    grid = route_grid(scenario, np.concatenate(rows))
    fig, ax = new_axes(ax, ENVIRONMENT_SIZE)
    length = scenario.route_length
    top = max((peak_risk(scenario, j) for j in range(m)), default=1.0) or 1.0

    with mpl.rc_context(STYLE):
        raw, in_zone = cost.risk_and_zones(scenario, grid[None], z[None])
        for j, adversary in enumerate(scenario.adversaries):
            if show_candidates and len(candidates[j]) > 1:
                others = candidates[j][candidates[j] != z[j]]
                placement = np.repeat(z[None], len(others), axis=0)
                placement[:, j] = others
                other_raw, other_in = cost.risk_and_zones(
                    scenario, np.broadcast_to(grid, (len(others), len(grid))), placement
                )
                for row, inside in zip(other_raw[..., j], other_in[..., j], strict=True):
                    ax.plot(grid, np.where(inside, row, np.nan), color=colours[j], lw=0.6, alpha=0.35, zorder=1)
                ax.plot(
                    candidates[j],
                    np.zeros(len(candidates[j])),
                    ls="",
                    marker="|",
                    markersize=6,
                    color=colours[j],
                    alpha=0.8,
                    clip_on=False,
                    zorder=4,
                )
            inside = in_zone[0, :, j]
            curve = np.where(inside, raw[0, :, j], np.nan)  # drawn on the zone only, not along the route axis
            ax.fill_between(grid, curve, where=inside, color=colours[j], alpha=0.25, lw=0, zorder=2)
            ax.plot(grid, curve, color=colours[j], lw=1.6, zorder=3, label=_adversary_label(adversary, z[j]))
        ax.set_xlim(0, length)
        ax.set_ylim(0, top * (1.08 + (0.11 * m + 0.04 if legend else 0.0)))  # headroom for the legend
        ax.set_xlabel("position on route")
        ax.set_ylabel("risk  η·f(s)")
        ax.yaxis.set_major_locator(mpl.ticker.MaxNLocator(nbins=6, steps=[1, 2, 2.5, 5, 10], integer=top >= 5))
        ax.grid(True, zorder=0)
        ax.set_axisbelow(True)
        placement_text = ", ".join(f"{v:g}" for v in z)
        ax.set_title(
            title if title is not None else f"{text_label(scenario.name)}: risk profiles at z = ({placement_text})",
            loc="left",
        )
        if legend and m:
            ax.legend(loc="upper left", handlelength=1.6, borderaxespad=0.3)
    return fig


def _adversary_label(adversary: Adversary, z: float) -> str:
    values = sorted(set(adversary.positions))
    if len(values) == 1:
        return f"{text_label(adversary.name)}, z = {z:g}"
    spread = f"{values[0]:g},…,{values[-1]:g}" if len(values) > 3 else ",".join(f"{v:g}" for v in values)
    return f"{text_label(adversary.name)}, z = {z:g} ∈ {{{spread}}}"


def plot_environments(
    scenarios: Sequence[Scenario | str],
    adversary_positions: Sequence[Sequence[float] | None] | None = None,
    *,
    ncols: int | None = None,
    show_candidates: bool = True,
) -> Figure:
    """A grid of :func:`plot_environment` panels, one per scenario (presets may be given by name)."""
    mpl = matplotlib()
    loaded = [load_scenario(s) for s in scenarios]
    if not loaded:
        raise CovermoveError("plot_environments needs at least one scenario")
    if adversary_positions is not None and len(adversary_positions) != len(loaded):
        raise CovermoveError(f"got {len(adversary_positions)} placements for {len(loaded)} scenarios")
    ncols = ncols or min(3, len(loaded))
    nrows = math.ceil(len(loaded) / ncols)
    with mpl.rc_context(STYLE):
        fig = mpl.figure.Figure(figsize=(3.4 * ncols, 2.8 * nrows), layout="constrained")
        axes = fig.subplots(nrows, ncols, squeeze=False).ravel()
        for k, (scenario, ax) in enumerate(zip(loaded, axes, strict=False)):
            placement = None if adversary_positions is None else adversary_positions[k]
            plot_environment(
                scenario, placement, ax=ax, show_candidates=show_candidates, title=text_label(scenario.name)
            )
            ax.legend(loc="upper left", fontsize=8, handlelength=1.2, borderaxespad=0.3)
            if k % ncols:
                ax.set_ylabel("")
        for ax in axes[len(loaded) :]:
            ax.set_visible(False)
    return fig


# --------------------------------------------------------------------------- saving


def save_figure(fig: Figure, path: str | os.PathLike[str]) -> Path:
    """Write ``fig`` as PNG, PDF or SVG (by suffix) at 150 dpi with a tight box, atomically (temp file + rename)."""
    matplotlib()
    path = Path(path)
    suffix = path.suffix.lower()
    if suffix not in SAVE_FORMATS:
        raise CovermoveError(f"{path}: unsupported figure format {path.suffix!r} (use {', '.join(SAVE_FORMATS)})")
    buffer = io.BytesIO()
    with warnings.catch_warnings():  # missing glyphs or a tight layout that cannot fit odd names: draw anyway
        warnings.simplefilter("ignore", UserWarning)
        fig.savefig(buffer, format=suffix[1:], dpi=150, bbox_inches="tight")
    write_bytes_atomic(path, buffer.getvalue())
    return path
