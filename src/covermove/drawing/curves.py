"""Figures of training runs: evaluation gap and episode cost over training, and the ablation figure (paper Fig. 6).

Each curve is one *group* of run folders (the same settings, several seeds): the runs are interpolated onto a
common x grid (the union of their x values where all of them have data) and drawn as their mean with a band
(min–max or ±std). Only ``metrics.csv`` is read for the curves, so these figures need neither torch nor a
finished run: a row still being written at the end of the file is ignored.

A gap exists only for an evaluation in which every episode finished; an evaluation where some did not is drawn
as a hollow marker at the top of the gap panel, and the group's mean gap is undefined there (a break in the line).
"""

from __future__ import annotations

import json
import os
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from covermove import checks
from covermove.drawing.style import STYLE, matplotlib, text_label
from covermove.errors import CovermoveError
from covermove.files import read_json
from covermove.learning import runs as run_folders
from covermove.learning.config import TrainConfig

if TYPE_CHECKING:
    from matplotlib.axes import Axes
    from matplotlib.figure import Figure

RunDir = str | os.PathLike[str]

REQUIRED_COLUMNS = (
    "update", "env_steps", "wall_seconds", "episodes", "episode_cost", "episodes_finished",
    "eval_mean_gap", "eval_finished",
)  # fmt: skip
"""The columns these figures read; a ``metrics.csv`` must have them (any other columns are read as well)."""
X_AXES = {"env_steps": ("environment steps", 1.0), "wall_seconds": ("wall-clock minutes", 1.0 / 60.0)}
BANDS = ("minmax", "std")
ALGO_NAMES = {"hppo": "H-PPO", "dppo": "D-PPO"}
CURVES_SIZE = (9.0, 3.5)
GROUP_COLOURS = ("tab:blue", "tab:orange", "tab:green", "tab:red", "tab:purple", "tab:brown", "tab:pink",
                 "tab:olive", "tab:cyan", "tab:gray")  # fmt: skip
GROUP_LINESTYLES = ("-", (0, (5, 2)), (0, (4, 1.5, 1, 1.5)), (0, (1.5, 1.5)))  # tell overlapping curves apart
UNFINISHED_LABEL = "unfinished evaluation (no gap)"
MAX_GRID = 2000  # at most this many grid points per curve (a linear grid beyond)
_STRIP = 0.05  # height of one row of unfinished markers, as a fraction of the gap panel


# --------------------------------------------------------------------------- reading run folders


def read_metrics(run_dir: RunDir) -> dict[str, np.ndarray]:
    """The columns of ``run_dir/metrics.csv`` (:func:`covermove.learning.runs.read_metrics`) with the ones these
    figures read."""
    return run_folders.read_metrics(run_dir, REQUIRED_COLUMNS)


def run_label(run_dir: RunDir) -> str:
    """A name for a run from its config: ``H-PPO`` or ``D-PPO``, plus ``taught`` or ``imitation only`` (a teacher,
    docs/model.md §6.9), ``no shaping`` and the encoding where it is not the default (``scalar encoding``,
    ``weighted-hot encoding``)."""
    config = run_folders.read_config(run_dir)
    parts = [("shared " if config.policy == "shared" else "") + ALGO_NAMES.get(config.algo, config.algo)]
    if config.policy == "shared" and isinstance(config.n_robots, tuple):
        parts.append(f"{'/'.join(map(str, config.n_robots))} robots")
    if config.teacher != "none":
        how = "imitation only" if config.imitation_phase >= 1.0 else "taught"
        parts.append(how if config.teacher == "auto" else f"{how} ({config.teacher})")
    if not config.shaping:
        parts.append("no shaping")
    if config.policy == "central" and config.encoding != TrainConfig.encoding:  # an encoding other than the default
        parts.append(f"{config.encoding} encoding")
    return ", ".join(parts)


PER_RUN_SETTINGS = ("seed", "scenario", "n_robots", "device", "torch_threads", "checkpoint_seconds", "eval_every")
"""Config settings that do not make two runs different settings: the seed, where and how often it was saved or
evaluated, and the scenario's name (the scenario itself, team size included, is compared instead)."""


@dataclass(frozen=True)
class _Setting:
    """What makes runs seeds of one curve: everything but :data:`PER_RUN_SETTINGS`, and the same scenario."""

    label: str  # run_label
    scenario: str  # "M1, 3 robots" (or "M1" where the team size is the scenario's and unknown here)
    scenario_key: str  # the scenario trained on (its saved TOML), or its name and team size
    settings: dict[str, str]  # the other settings, as JSON text
    seed: object

    @property
    def key(self) -> tuple:
        return (self.scenario_key, tuple(sorted(self.settings.items())))


def _setting(run_dir: Path) -> _Setting:
    config = run_folders.read_config(run_dir)
    data = config.to_json()
    saved = run_dir / run_folders.SCENARIO
    if saved.is_file():
        from covermove.route.scenario import loads

        try:
            text = saved.read_text(encoding="utf-8")
        except (OSError, UnicodeDecodeError) as exc:
            raise CovermoveError(f"{saved}: unreadable ({type(exc).__name__})") from None
        scenario = loads(text, str(saved))
        name, robots, key = scenario.name, scenario.n_robots, text
    else:  # a run folder without its scenario: compare the config's scenario and team size
        name, robots = Path(config.scenario).stem, config.n_robots
        key = json.dumps([config.scenario, config.n_robots])
    where = name if robots is None else f"{name}, {robots} robot{'s' if robots != 1 else ''}"
    mixture = isinstance(data.get("n_robots"), list)  # a shared policy's team sizes are a setting of their own
    settings = {
        k: json.dumps(v, sort_keys=True)
        for k, v in data.items()
        if k not in PER_RUN_SETTINGS or (k == "n_robots" and mixture)
    }
    return _Setting(run_label(run_dir), where, key, settings, config.seed)


def group_runs(run_dirs: Iterable[RunDir]) -> dict[str, list[Path]]:
    """Run folders grouped into the seeds of one setting, in order of first appearance.

    Runs are seeds of one curve only where they trained on the same scenario (team size included) with the same
    settings (all but :data:`PER_RUN_SETTINGS`). A group is named by :func:`run_label`, with the scenario where
    the runs span several, and with the settings that tell two groups apart where that is not enough. A folder
    given twice counts once; two folders of one setting and one seed are refused (a copy of one run would count
    it twice).
    """
    seen: set[Path] = set()
    members: dict[tuple, list[tuple[Path, _Setting]]] = {}
    for run_dir in run_dirs:
        path = Path(run_dir)
        real = path.resolve()
        if real in seen:
            continue
        seen.add(real)
        setting = _setting(path)
        group = members.setdefault(setting.key, [])
        twin = next((other for other, s in group if s.seed == setting.seed), None)
        if twin is not None:
            raise CovermoveError(
                f"{twin} and {path}: the same setting and the same seed ({setting.seed}); a curve's runs are "
                "different seeds (give each run once)"
            )
        group.append((path, setting))
    groups = list(members.values())
    return {label: [path for path, _ in group] for label, group in zip(_labels(groups), groups, strict=True)}


def _labels(groups: Sequence[list[tuple[Path, _Setting]]]) -> list[str]:
    """One distinct name per group: the run label, the scenario where there are several, then what differs."""
    firsts = [group[0][1] for group in groups]
    several = len({s.scenario_key for s in firsts}) > 1
    labels = [s.label + (f" on {s.scenario}" if several else "") for s in firsts]
    for label in set(labels):
        same = [k for k, other in enumerate(labels) if other == label]
        if len(same) < 2:
            continue
        names = sorted({name for k in same for name in firsts[k].settings})
        differ = [n for n in names if len({firsts[k].settings.get(n) for k in same}) > 1]
        for k in same:
            # no setting differs: scenarios of one name and team size that differ; name the group by its first run
            shown = ", ".join(f"{n} {firsts[k].settings.get(n, '–')}" for n in differ) or f"as {groups[k][0][0]}"
            labels[k] = f"{label} ({shown})"
    return labels


def reference_cost(run_dir: RunDir) -> float:
    """The mean reference cost over the run's evaluation placements and team sizes (``references.json``: the
    certified optimum, or the reference that stood in for it, docs/model.md §6.8) — a level for the ``optimum``
    line of the cost panel."""
    path = Path(run_dir) / run_folders.REFERENCES
    data = read_json(path)
    try:
        rows = [row for entries in data["references"].values() for row in entries]
        costs = np.array([float(row["cost"]) for row in rows], dtype=np.float64)
    except (AttributeError, KeyError, TypeError, ValueError):
        raise CovermoveError(
            f"{path}: expected 'references': for each team size a list of objects with a numeric 'cost'"
        ) from None
    if not len(costs) or not np.all(np.isfinite(costs)):
        raise CovermoveError(f"{path}: 'references' must hold a non-empty list of finite costs")
    return float(costs.mean())


# --------------------------------------------------------------------------- curves over seeds


@dataclass(frozen=True)
class _Run:
    path: Path
    metrics: dict[str, np.ndarray]
    x: np.ndarray  # the chosen x column, in its file units


@dataclass(frozen=True)
class _Curve:
    grid: np.ndarray
    mean: np.ndarray
    low: np.ndarray
    high: np.ndarray


def _load_groups(groups: Mapping[str, Sequence[RunDir]], x: str) -> list[tuple[str, list[_Run]]]:
    """Every group's runs, read and checked once."""
    checks.choice(*X_AXES)(x, "x")
    if not isinstance(groups, Mapping) or not groups:
        raise CovermoveError("no groups to plot: give a mapping of group names to run folders")
    loaded = []
    for name, run_dirs in groups.items():
        if isinstance(run_dirs, str | os.PathLike):
            run_dirs = [run_dirs]  # one run folder, not a sequence of characters
        run_dirs = list(run_dirs)
        if not run_dirs:
            raise CovermoveError(f"group {text_label(name)!r}: no run folders")
        runs = []
        for run_dir in run_dirs:
            path = Path(run_dir)
            metrics = read_metrics(path)
            runs.append(_Run(path, metrics, _x_column(path, metrics, x)))
        loaded.append((str(name), runs))
    return loaded


def _x_column(path: Path, metrics: dict[str, np.ndarray], x: str) -> np.ndarray:
    """The x column of a run's metrics: rows, every value given and none below the one before it."""
    column = metrics[x]
    if not len(column):
        raise CovermoveError(f"{path / run_folders.METRICS}: no rows yet")
    if not np.all(np.isfinite(column)):
        line = int(np.flatnonzero(~np.isfinite(column))[0]) + 2
        raise CovermoveError(f"{path / run_folders.METRICS}: line {line}: {x} is empty or not finite")
    if np.any(np.diff(column) < 0):
        line = int(np.flatnonzero(np.diff(column) < 0)[0]) + 3
        raise CovermoveError(f"{path / run_folders.METRICS}: line {line}: {x} decreases")
    return column


def check_run(run_dir: RunDir) -> None:
    """Raise the one-line error the figures would raise on this run folder (its config, its metrics on either x
    axis, its references); return quietly where every figure can draw it."""
    path = Path(run_dir)
    run_folders.read_config(path)
    metrics = read_metrics(path)
    for x in X_AXES:
        _x_column(path, metrics, x)
    reference_cost(path)


def _interp(grid: np.ndarray, xp: np.ndarray, fp: np.ndarray) -> np.ndarray:
    """Linear interpolation that keeps NaN: NaN outside ``[xp[0], xp[-1]]`` and next to an undefined point."""
    out = np.full(len(grid), np.nan)
    if not len(xp):
        return out
    index = np.searchsorted(xp, grid, side="right") - 1  # xp[index] <= grid < xp[index + 1]
    safe = np.clip(index, 0, len(xp) - 1)
    exact = (index >= 0) & (xp[safe] == grid)
    out[exact] = fp[safe[exact]]
    between = (index >= 0) & (index < len(xp) - 1) & ~exact
    i = index[between]
    weight = (grid[between] - xp[i]) / (xp[i + 1] - xp[i])
    out[between] = fp[i] + weight * (fp[i + 1] - fp[i])
    return out


def _aggregate(series: list[tuple[np.ndarray, np.ndarray]], band: str) -> _Curve | None:
    """Mean and band of the runs' series on their common grid, or None when the runs share no x range."""
    if any(not len(xs) for xs, _ in series):
        return None
    start, end = max(xs[0] for xs, _ in series), min(xs[-1] for xs, _ in series)
    if start > end:
        return None
    grid = np.unique(np.concatenate([xs for xs, _ in series]))
    grid = grid[(grid >= start) & (grid <= end)]
    if len(grid) > MAX_GRID:
        grid = np.linspace(start, end, MAX_GRID)
    values = np.stack([_interp(grid, xs, ys) for xs, ys in series])
    mean = values.mean(axis=0)  # NaN wherever one run is undefined
    if band == "minmax":
        low, high = values.min(axis=0), values.max(axis=0)
    else:
        spread = values.std(axis=0)
        low, high = mean - spread, mean + spread
    return _Curve(grid, mean, low, high)


def _evaluations(run: _Run) -> np.ndarray:
    return np.isfinite(run.metrics["eval_finished"])


def _gap_series(run: _Run) -> tuple[np.ndarray, np.ndarray]:
    rows = _evaluations(run)
    return run.x[rows], 100.0 * run.metrics["eval_mean_gap"][rows]


def _finished_series(run: _Run) -> tuple[np.ndarray, np.ndarray]:
    rows = _evaluations(run)
    return run.x[rows], 100.0 * run.metrics["eval_finished"][rows]


def _unfinished_x(run: _Run) -> np.ndarray:
    finished = run.metrics["eval_finished"]
    return run.x[np.isfinite(finished) & (finished < 1.0)]


def _cost_series(smooth: int) -> Callable[[_Run], tuple[np.ndarray, np.ndarray]]:
    """Episode cost per update, or its mean over the crossings of the last ``smooth`` updates."""

    def series(run: _Run) -> tuple[np.ndarray, np.ndarray]:
        cost = run.metrics["episode_cost"]
        has = np.isfinite(cost)
        if smooth <= 1:
            return run.x[has], cost[has]
        crossings = run.metrics["episodes"] * run.metrics["episodes_finished"]
        weight = np.where(has, np.where(np.isfinite(crossings) & (crossings > 0), crossings, 1.0), 0.0)
        total = np.concatenate([[0.0], np.cumsum(np.where(has, cost, 0.0) * weight)])
        count = np.concatenate([[0.0], np.cumsum(weight)])
        upper = np.arange(1, len(cost) + 1)
        lower = np.maximum(upper - smooth, 0)
        window = count[upper] - count[lower]
        mean = np.divide(total[upper] - total[lower], window, out=np.full(len(cost), np.nan), where=window > 0)
        keep = np.isfinite(mean)
        return run.x[keep], mean[keep]

    return series


def _colours(names: Sequence[str], colours: Mapping[str, str] | None) -> list[str]:
    given = dict(colours or {})
    free = iter([c for c in GROUP_COLOURS if c not in given.values()] * (len(names) // len(GROUP_COLOURS) + 1))
    return [given[name] if name in given else next(free) for name in names]


def _draw_curves(
    ax: Axes,
    loaded: list[tuple[str, list[_Run]]],
    series: Callable[[_Run], tuple[np.ndarray, np.ndarray]],
    colours: Sequence[str],
    scale: float,
    band: str,
) -> list[float]:
    """Each group's mean line (gid ``mean``, labelled with the group name) and band; returns the values drawn."""
    drawn: list[float] = []
    for k, ((name, runs), colour) in enumerate(zip(loaded, colours, strict=True)):
        curve = _aggregate([series(run) for run in runs], band)
        if curve is None:
            continue
        x = curve.grid * scale
        if len(runs) > 1:
            ax.fill_between(x, curve.low, curve.high, color=colour, alpha=0.2, lw=0, zorder=2)
        defined = np.concatenate([[False], np.isfinite(curve.mean), [False]])
        single = defined[1:-1] & ~defined[:-2] & ~defined[2:]  # points with no defined neighbour: a marker each
        ax.plot(
            x,
            curve.mean,
            color=colour,
            lw=1.6,
            ls=GROUP_LINESTYLES[k % len(GROUP_LINESTYLES)],
            marker="o" if np.any(single) else None,
            markevery=[int(k) for k in np.flatnonzero(single)],
            markersize=3,
            zorder=3,
            gid="mean",
            label=name,
        )
        for values in (curve.low, curve.high, curve.mean):
            drawn.extend(values[np.isfinite(values)].tolist())
    return drawn


def _draw_unfinished(ax: Axes, loaded: list[tuple[str, list[_Run]]], colours: Sequence[str], scale: float) -> int:
    """Hollow markers (gid ``unfinished``) at the top of ``ax``, one row per group that has any; returns the rows."""
    rows = 0
    for (name, runs), colour in zip(loaded, colours, strict=True):
        xs = np.unique(np.concatenate([_unfinished_x(run) for run in runs]))
        if not len(xs):
            continue
        ax.plot(
            xs * scale,
            np.full(len(xs), 1.0 - _STRIP * (rows + 0.7)),
            transform=ax.get_xaxis_transform(),
            ls="",
            marker="o",
            markersize=4.5,
            markerfacecolor="white",
            markeredgecolor=colour,
            markeredgewidth=1.1,
            clip_on=False,
            zorder=4,
            gid="unfinished",
            label=f"{name}: unfinished",
        )
        rows += 1
    return rows


def _limits(ax: Axes, values: list[float], rows: int, floor: float | None = 0.0) -> None:
    """Y limits around ``values`` (from ``floor`` when none lies below it) with room for ``rows`` marker rows."""
    low, high = (min(values), max(values)) if values else (0.0, 100.0)
    span = high - low if high > low else max(abs(high), 1.0)
    bottom = floor if floor is not None and low >= floor else low - 0.05 * span
    top = high + 0.05 * span
    strip = _STRIP * rows + (0.02 if rows else 0.0)
    ax.set_ylim(bottom, bottom + (top - bottom) / (1.0 - strip))


def _targets(ax: Axes, targets: Sequence[float]) -> list[float]:
    levels = []
    for target in targets:
        level = checks.NUMBER(target, "targets")
        ax.axhline(level, color="0.35", lw=0.9, ls=(0, (4, 3)), zorder=1.5, gid="target")
        ax.annotate(
            f"{level:g}%",
            xy=(0.0, level),
            xycoords=ax.get_yaxis_transform(),
            xytext=(3, 2),
            textcoords="offset points",
            ha="left",
            va="bottom",
            fontsize=8,
            color="0.35",
        )
        levels.append(level)
    return levels


def _x_axis(ax: Axes, x: str) -> None:
    mpl = matplotlib()
    ax.set_xlabel(X_AXES[x][0])
    ax.set_xlim(left=0)
    if x == "env_steps":
        ax.xaxis.set_major_formatter(mpl.ticker.EngFormatter(sep=""))
    ax.grid(True, zorder=0)
    ax.set_axisbelow(True)


def _legend(
    fig: Figure,
    loaded: list[tuple[str, list[_Run]]],
    colours: Sequence[str],
    extra: list[tuple[object, str]],
) -> None:
    """One legend under the panels: each group with its number of seeds, then the markers and reference lines."""
    mpl = matplotlib()
    handles: list[object] = []
    labels: list[str] = []
    for k, ((name, runs), colour) in enumerate(zip(loaded, colours, strict=True)):
        line = mpl.lines.Line2D([], [], color=colour, lw=1.6, ls=GROUP_LINESTYLES[k % len(GROUP_LINESTYLES)])
        patch = mpl.patches.Patch(facecolor=colour, alpha=0.2, edgecolor="none")
        handles.append((patch, line) if len(runs) > 1 else line)
        labels.append(f"{text_label(name)} ({len(runs)} seed{'s' if len(runs) != 1 else ''})")
    ncol = len(handles) + len(extra)
    if ncol > 4:  # groups first, row by row, then the markers and lines from a fresh row
        ncol = min(max(len(handles), 2), 4)
        blank = mpl.patches.Patch(visible=False)
        cells = [*zip(handles, labels, strict=True)]
        cells += [(blank, "")] * (-len(cells) % ncol) + extra
        cells += [(blank, "")] * (-len(cells) % ncol)
        rows = len(cells) // ncol
        cells = [cells[r * ncol + c] for c in range(ncol) for r in range(rows)]  # the legend fills by column
        handles, labels = [h for h, _ in cells], [label for _, label in cells]
    else:
        handles += [h for h, _ in extra]
        labels += [label for _, label in extra]
    fig.legend(
        handles,
        labels,
        loc="outside lower center",
        ncol=ncol,
        handlelength=2.2,
        handler_map={tuple: mpl.legend_handler.HandlerTuple(ndivide=1)},
    )


def _marker_handle() -> object:
    mpl = matplotlib()
    return mpl.lines.Line2D(
        [], [], ls="", marker="o", markersize=4.5, markerfacecolor="white", markeredgecolor="0.3", markeredgewidth=1.1
    )


def _gap_panel(
    ax: Axes,
    loaded: list[tuple[str, list[_Run]]],
    colours: Sequence[str],
    scale: float,
    band: str,
    targets: Sequence[float],
) -> bool:
    """The evaluation-gap panel; returns whether any evaluation was unfinished."""
    drawn = _draw_curves(ax, loaded, _gap_series, colours, scale, band)
    drawn += _targets(ax, targets)
    rows = _draw_unfinished(ax, loaded, colours, scale)
    _limits(ax, drawn, rows)
    ax.set_ylabel("mean gap to optimum (%)")
    ax.set_title("evaluation: gap of the deterministic policy", loc="left")
    return rows > 0


def _check_band(band: str) -> None:
    checks.choice(*BANDS)(band, "band")


def plot_training_curves(
    groups: Mapping[str, Sequence[RunDir]],
    x: str = "env_steps",
    *,
    targets: Sequence[float] = (),
    optimum: float | None = None,
    band: str = "minmax",
    smooth: int = 1,
    colours: Mapping[str, str] | None = None,
    title: str | None = None,
) -> Figure:
    """Evaluation gap (%) and training episode cost J over ``x`` (``env_steps`` or ``wall_seconds``, drawn in
    minutes): per group the mean over its runs and a ``minmax`` or ``std`` band.

    ``targets`` are gap levels in percent drawn as dashed lines; ``optimum`` is a cost level (e.g.
    :func:`reference_cost`); ``smooth`` averages the cost over the crossings of that many updates.
    """
    _check_band(band)
    checks.POSITIVE_INTEGER(smooth, "smooth")
    checks.optional(checks.NUMBER)(optimum, "optimum")
    loaded = _load_groups(groups, x)
    palette = _colours([name for name, _ in loaded], colours)
    scale = X_AXES[x][1]
    mpl = matplotlib()
    with mpl.rc_context(STYLE):
        fig = mpl.figure.Figure(figsize=CURVES_SIZE, layout="constrained")
        gap_ax, cost_ax = fig.subplots(1, 2)
        unfinished = _gap_panel(gap_ax, loaded, palette, scale, band, targets)
        drawn = _draw_curves(cost_ax, loaded, _cost_series(smooth), palette, scale, band)
        extra: list[tuple[object, str]] = []
        if optimum is not None:
            cost_ax.axhline(float(optimum), color="0.15", lw=1.0, ls=":", zorder=1.5, gid="optimum")
            drawn.append(float(optimum))
            extra.append((mpl.lines.Line2D([], [], color="0.15", lw=1.0, ls=":"), f"optimum J = {float(optimum):g}"))
        _limits(cost_ax, drawn, 0, floor=None)
        cost_ax.set_ylabel("team cost J")
        what = "training: episode cost of the crossings"
        cost_ax.set_title(what + (f" (over {smooth} updates)" if smooth > 1 else ""), loc="left")
        for ax in (gap_ax, cost_ax):
            _x_axis(ax, x)
        if unfinished:
            extra.insert(0, (_marker_handle(), UNFINISHED_LABEL))
        if targets:
            extra.append((mpl.lines.Line2D([], [], color="0.35", lw=0.9, ls=(0, (4, 3))), "target gap"))
        _legend(fig, loaded, palette, extra)
        if title:
            fig.suptitle(text_label(title, 100))
    return fig


def plot_ablation(
    groups: Mapping[str, Sequence[RunDir]],
    x: str = "env_steps",
    *,
    targets: Sequence[float] = (),
    band: str = "minmax",
    colours: Mapping[str, str] | None = None,
    title: str | None = None,
) -> Figure:
    """The ablation figure (the paper's Fig. 6): evaluation gap (%) and the percentage of evaluation episodes
    that finished, per group (e.g. ``H-PPO``, ``no shaping``, ``scalar encoding``) as mean and band over seeds.

    The second panel shows a policy that *halts* (never reaches L), which has no gap at all.
    """
    _check_band(band)
    loaded = _load_groups(groups, x)
    palette = _colours([name for name, _ in loaded], colours)
    scale = X_AXES[x][1]
    mpl = matplotlib()
    with mpl.rc_context(STYLE):
        fig = mpl.figure.Figure(figsize=CURVES_SIZE, layout="constrained")
        gap_ax, done_ax = fig.subplots(1, 2)
        unfinished = _gap_panel(gap_ax, loaded, palette, scale, band, targets)
        _draw_curves(done_ax, loaded, _finished_series, palette, scale, band)
        done_ax.set_ylim(-3, 105)
        done_ax.yaxis.set_major_locator(mpl.ticker.FixedLocator([0, 25, 50, 75, 100]))
        done_ax.set_ylabel("episodes finished (%)")
        done_ax.set_title("evaluation: placements crossed", loc="left")
        for ax in (gap_ax, done_ax):
            _x_axis(ax, x)
        extra: list[tuple[object, str]] = [(_marker_handle(), UNFINISHED_LABEL)] if unfinished else []
        if targets:
            extra.append((mpl.lines.Line2D([], [], color="0.35", lw=0.9, ls=(0, (4, 3))), "target gap"))
        _legend(fig, loaded, palette, extra)
        if title:
            fig.suptitle(text_label(title, 100))
    return fig


__all__ = [
    "check_run",
    "group_runs",
    "plot_ablation",
    "plot_training_curves",
    "read_metrics",
    "reference_cost",
    "run_label",
]
