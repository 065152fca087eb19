"""Figures of training runs, from small hand-written run folders: reading, grouping, curves over seeds, errors."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from matplotlib.colors import to_rgba
from matplotlib.figure import Figure

from covermove.drawing import curves as figures
from covermove.drawing.plots import save_figure
from covermove.errors import CovermoveError
from covermove.files import write_json
from covermove.learning import runs
from covermove.learning.config import TrainConfig
from covermove.learning.runs import METRIC_FIELDS

NAN = float("nan")


def write_run(
    path: Path,
    gaps: list[float | None],
    costs: list[float | None],
    *,
    batch: int = 1000,
    every: int = 2,
    finished: list[float] | None = None,
    **config: object,
) -> Path:
    """A run folder: ``len(costs)`` updates of ``batch`` steps, an evaluation every ``every`` updates.

    ``gaps[k]`` is the k-th evaluation's mean gap (a fraction); ``None`` means an unfinished evaluation
    (``finished[k]`` or 0.5 of the placements). A ``None`` cost is an update in which no crossing ended.
    """
    path.mkdir(parents=True)
    TrainConfig(**config).save(path / runs.CONFIG)
    lines = [",".join(METRIC_FIELDS)]
    for u in range(1, len(costs) + 1):
        row: dict[str, object] = {"update": u, "env_steps": u * batch, "wall_seconds": 30.0 * u, "episodes": 4}
        if costs[u - 1] is not None:
            row.update(episode_cost=costs[u - 1], episodes_finished=1.0)
        if u % every == 0:
            k = u // every - 1
            done = finished[k] if finished else (1.0 if gaps[k] is not None else 0.5)
            row.update(eval_finished=done)
            if gaps[k] is not None:
                row.update(eval_mean_gap=gaps[k], eval_worst_gap=1.5 * gaps[k])
        lines.append(",".join(str(row.get(name, "")) for name in METRIC_FIELDS))
    (path / runs.METRICS).write_text("\n".join(lines) + "\n")
    return path


@pytest.fixture
def groups(tmp_path):
    """H-PPO: two seeds (the second has one unfinished evaluation); D-PPO: one seed."""
    a0 = write_run(tmp_path / "a0", [0.5, 0.3, 0.1], [100, 90, None, 80, 75, 70], seed=0)
    a1 = write_run(tmp_path / "a1", [0.7, None, 0.2], [110, 100, 95, 85, None, 72], seed=1)
    b0 = write_run(tmp_path / "b0", [0.9, 0.6, 0.4], [120, 110, 100, 95, 90, 85], algo="dppo")
    return {"H-PPO": [a0, a1], "D-PPO": [b0]}


def mean_line(ax, name):
    (line,) = [line for line in ax.get_lines() if line.get_gid() == "mean" and line.get_label() == name]
    return line


def legend_texts(fig):
    return [text.get_text() for legend in fig.legends for text in legend.get_texts()]


# --------------------------------------------------------------------------- reading


def test_the_figures_read_columns_the_trainer_writes():
    assert set(figures.REQUIRED_COLUMNS) <= set(METRIC_FIELDS)


def test_read_metrics_columns_are_float_arrays_with_nan_for_empty_cells(groups):
    metrics = figures.read_metrics(groups["H-PPO"][1])
    assert list(metrics) == list(METRIC_FIELDS)
    assert all(v.dtype == np.float64 and v.shape == (6,) for v in metrics.values())
    np.testing.assert_array_equal(metrics["env_steps"], [1000, 2000, 3000, 4000, 5000, 6000])
    np.testing.assert_array_equal(metrics["episode_cost"], [110, 100, 95, 85, NAN, 72])
    np.testing.assert_array_equal(metrics["eval_mean_gap"], [NAN, 0.7, NAN, NAN, NAN, 0.2])
    np.testing.assert_array_equal(metrics["eval_finished"], [NAN, 1.0, NAN, 0.5, NAN, 1.0])


def test_read_metrics_ignores_a_row_being_written(groups):
    path = groups["D-PPO"][0] / runs.METRICS
    path.write_text(path.read_text() + "7,7000,210.0,")  # no newline, too few cells: the trainer is appending
    assert len(figures.read_metrics(path.parent)["update"]) == 6


def test_run_label_and_group_runs(tmp_path, groups):
    ablations = write_run(tmp_path / "c", [0.1], [1, 2], algo="dppo", shaping=False, encoding="scalar")
    no_shaping = write_run(tmp_path / "d", [0.1], [1, 2], shaping=False)
    assert figures.run_label(groups["H-PPO"][0]) == "H-PPO"
    assert figures.run_label(ablations) == "D-PPO, no shaping, scalar encoding"
    assert figures.run_label(no_shaping) == "H-PPO, no shaping"
    grouped = figures.group_runs([*groups["H-PPO"], no_shaping, *groups["D-PPO"]])
    assert grouped == {"H-PPO": groups["H-PPO"], "H-PPO, no shaping": [no_shaping], "D-PPO": groups["D-PPO"]}


def test_runs_of_different_scenarios_team_sizes_or_settings_are_different_curves(tmp_path, groups):
    from covermove.route.scenario import load_scenario, save_scenario

    m2 = write_run(tmp_path / "m2", [0.1], [1, 2], scenario="M2")
    four = write_run(tmp_path / "four", [0.1], [1, 2], n_robots=4)
    slow = write_run(tmp_path / "slow", [0.1], [1, 2], learning_rate=1e-4, seed=1)
    # An M1 and an M2 run are never two seeds of one curve, nor 3 and 4 robots; the label names the scenario.
    grouped = figures.group_runs([groups["H-PPO"][0], m2, four, groups["H-PPO"][1]])
    assert grouped == {"H-PPO on M1": groups["H-PPO"], "H-PPO on M2": [m2], "H-PPO on M1, 4 robots": [four]}
    assert "H-PPO on M2 (1 seed)" in legend_texts(figures.plot_training_curves(grouped))
    # Another learning rate is another setting: the labels say what differs.
    grouped = figures.group_runs([*groups["H-PPO"], slow])
    assert grouped == {"H-PPO (learning_rate 0.0003)": groups["H-PPO"], "H-PPO (learning_rate 0.0001)": [slow]}
    # The saved scenario is what is compared: the same name with another team size is another scenario.
    a, b = write_run(tmp_path / "a", [0.1], [1, 2], seed=0), write_run(tmp_path / "b", [0.1], [1, 2], seed=1)
    save_scenario(load_scenario("M1"), a / "scenario.toml")
    save_scenario(load_scenario("M1", n_robots=2), b / "scenario.toml")
    assert figures.group_runs([a, b]) == {"H-PPO on M1, 3 robots": [a], "H-PPO on M1, 2 robots": [b]}
    save_scenario(load_scenario("M1"), b / "scenario.toml")
    assert figures.group_runs([a, b]) == {"H-PPO": [a, b]}


def test_a_run_given_twice_counts_once_and_a_copy_is_refused(tmp_path, groups):
    a0, a1 = groups["H-PPO"]
    grouped = figures.group_runs([a0, a1, a0, Path(str(a0) + "/"), a0 / ".." / a0.name])
    assert grouped == {"H-PPO": [a0, a1]}
    assert "H-PPO (2 seeds)" in legend_texts(figures.plot_training_curves(grouped))
    copy = tmp_path / "copy"
    copy.mkdir()
    for name in (runs.CONFIG, runs.METRICS):
        (copy / name).write_bytes((a0 / name).read_bytes())
    with pytest.raises(CovermoveError, match="the same setting and the same seed"):
        figures.group_runs([a0, copy])


def test_reference_cost_is_the_mean_optimum(tmp_path):
    run = write_run(tmp_path / "r", [0.1], [1, 2])
    write_json(
        run / runs.REFERENCES,
        {
            "placements": [[20], [25]],
            "references": {"3": [{"method": "exact", "cost": 64}, {"method": "exact", "cost": 70}]},
        },
    )
    assert figures.reference_cost(run) == 67.0


# --------------------------------------------------------------------------- training curves


def test_training_curves_mean_of_seeds_on_the_grid(groups):
    fig = figures.plot_training_curves(groups, targets=[5.0], optimum=60.0)
    assert isinstance(fig, Figure)
    gap_ax, cost_ax = fig.axes
    assert len(fig.axes) == 2
    # Gap (%) at the evaluations 2000, 4000, 6000; seed 1 did not finish at 4000, so the mean has no value there.
    line = mean_line(gap_ax, "H-PPO")
    np.testing.assert_allclose(line.get_xdata(), [2000, 4000, 6000])
    np.testing.assert_allclose(line.get_ydata(), [60.0, NAN, 15.0])
    np.testing.assert_allclose(mean_line(gap_ax, "D-PPO").get_ydata(), [90.0, 60.0, 40.0])
    # Cost: each seed interpolated over the updates with a crossing (seed 0 at 3000, seed 1 at 5000).
    line = mean_line(cost_ax, "H-PPO")
    np.testing.assert_allclose(line.get_xdata(), [1000, 2000, 3000, 4000, 5000, 6000])
    hand = [(100 + 110) / 2, (90 + 100) / 2, (85 + 95) / 2, (80 + 85) / 2, (75 + 78.5) / 2, (70 + 72) / 2]
    np.testing.assert_allclose(line.get_ydata(), hand)
    np.testing.assert_allclose(mean_line(cost_ax, "D-PPO").get_ydata(), [120, 110, 100, 95, 90, 85])
    # Reference lines, labels and the legend with the number of seeds.
    assert [line.get_ydata()[0] for line in gap_ax.get_lines() if line.get_gid() == "target"] == [5.0]
    assert [line.get_ydata()[0] for line in cost_ax.get_lines() if line.get_gid() == "optimum"] == [60.0]
    assert cost_ax.get_ylim()[0] < 60.0
    assert gap_ax.get_xlabel() == cost_ax.get_xlabel() == "environment steps"
    texts = legend_texts(fig)
    assert "H-PPO (2 seeds)" in texts and "D-PPO (1 seed)" in texts
    assert figures.UNFINISHED_LABEL in texts and "optimum J = 60" in texts


def test_unfinished_evaluations_are_hollow_markers_at_the_top(groups):
    fig = figures.plot_training_curves(groups)
    gap_ax = fig.axes[0]
    (markers,) = [line for line in gap_ax.get_lines() if line.get_gid() == "unfinished"]
    np.testing.assert_array_equal(markers.get_xdata(), [4000])
    assert markers.get_linestyle() == "None" and markers.get_marker() == "o"
    assert to_rgba(markers.get_markerfacecolor()) == to_rgba("white")
    assert to_rgba(markers.get_markeredgecolor()) == to_rgba(mean_line(gap_ax, "H-PPO").get_color())
    assert markers.get_transform() == gap_ax.get_xaxis_transform()  # y in axes units: above every curve
    assert 0.9 < markers.get_ydata()[0] < 1.0
    assert max(gap_ax.get_ylim()) > 90.0  # headroom above the highest gap (90 %) for the marker row
    # Without unfinished evaluations: no markers and no legend entry.
    clean = figures.plot_training_curves({"D-PPO": groups["D-PPO"]})
    assert not [line for line in clean.axes[0].get_lines() if line.get_gid() == "unfinished"]
    assert figures.UNFINISHED_LABEL not in legend_texts(clean)


def test_runs_with_different_x_are_interpolated_onto_their_common_range(tmp_path):
    c0 = write_run(tmp_path / "c0", [0.6, 0.4, 0.2], [1] * 6)  # evaluations at 2000, 4000, 6000
    c1 = write_run(tmp_path / "c1", [0.5, 0.3, 0.1], [1] * 6, batch=1500)  # at 3000, 6000, 9000
    fig = figures.plot_training_curves({"H-PPO": [c0, c1]})
    line = mean_line(fig.axes[0], "H-PPO")
    np.testing.assert_allclose(line.get_xdata(), [3000, 4000, 6000])
    c1_at_4000 = 50 + (4000 - 3000) / (6000 - 3000) * (30 - 50)
    np.testing.assert_allclose(line.get_ydata(), [(50 + 50) / 2, (40 + c1_at_4000) / 2, (20 + 30) / 2])


def test_bands_min_max_and_std(groups):
    three = [*groups["H-PPO"], *groups["D-PPO"]]
    values = np.array([[100, 90, 85, 80, 75, 70], [110, 100, 95, 85, 78.5, 72], [120, 110, 100, 95, 90, 85]])
    for band, low, high in [
        ("minmax", values.min(axis=0), values.max(axis=0)),
        ("std", values.mean(axis=0) - values.std(axis=0), values.mean(axis=0) + values.std(axis=0)),
    ]:
        fig = figures.plot_training_curves({"all": three}, band=band)
        (collection,) = fig.axes[1].collections
        xy = collection.get_paths()[0].vertices
        for x, lo, hi in zip([1000, 2000, 3000, 4000, 5000, 6000], low, high, strict=True):
            at_x = xy[np.isclose(xy[:, 0], x), 1]
            assert np.isclose(at_x, lo).any() and np.isclose(at_x, hi).any(), (band, x)
    single = figures.plot_training_curves({"D-PPO": groups["D-PPO"]})
    assert not single.axes[1].collections  # one seed: no band


def test_wall_clock_minutes_and_smoothing(groups):
    fig = figures.plot_training_curves(groups, x="wall_seconds", smooth=2)
    gap_ax, cost_ax = fig.axes
    np.testing.assert_allclose(mean_line(gap_ax, "D-PPO").get_xdata(), [1.0, 2.0, 3.0])  # 60 s per evaluation
    assert cost_ax.get_xlabel() == "wall-clock minutes"
    # Crossing-weighted mean over the last two updates (4 crossings each).
    np.testing.assert_allclose(mean_line(cost_ax, "D-PPO").get_ydata(), [120, 115, 105, 97.5, 92.5, 87.5])


# --------------------------------------------------------------------------- ablation


def test_ablation_gap_and_finished_fraction(tmp_path, groups):
    halting = write_run(
        tmp_path / "n0", [None, None, 0.3], [None, 150, None, None, 120, 110], finished=[0.25, 0.5, 1.0], shaping=False
    )
    fig = figures.plot_ablation({"H-PPO": groups["H-PPO"], "no shaping": [halting]})
    assert len(fig.axes) == 2
    gap_ax, done_ax = fig.axes
    np.testing.assert_allclose(mean_line(gap_ax, "no shaping").get_ydata(), [NAN, NAN, 30.0])
    np.testing.assert_allclose(mean_line(done_ax, "no shaping").get_ydata(), [25.0, 50.0, 100.0])
    np.testing.assert_allclose(mean_line(done_ax, "H-PPO").get_ydata(), [100.0, 75.0, 100.0])
    markers = {
        line.get_label(): list(line.get_xdata()) for line in gap_ax.get_lines() if line.get_gid() == "unfinished"
    }
    assert markers == {"H-PPO: unfinished": [4000], "no shaping: unfinished": [2000, 4000]}
    assert done_ax.get_ylim() == (-3, 105)
    texts = legend_texts(fig)
    assert "H-PPO (2 seeds)" in texts and "no shaping (1 seed)" in texts and figures.UNFINISHED_LABEL in texts


# --------------------------------------------------------------------------- saving


def test_save_figure_writes_a_complete_png(tmp_path, groups):
    path = save_figure(figures.plot_ablation(groups), tmp_path / "figs" / "ablation.png")
    data = path.read_bytes()
    assert data[:8] == b"\x89PNG\r\n\x1a\n"
    assert data[-12:] == b"\x00\x00\x00\x00IEND\xaeB`\x82"
    assert not [p for p in path.parent.iterdir() if p != path]  # no temporary file left behind


def test_figures_module_needs_no_torch():
    code = "import sys, covermove.drawing.curves; print('torch' in sys.modules, 'matplotlib' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.split() == ["False", "False"]


# --------------------------------------------------------------------------- bad input


def break_run(run: Path, how: str) -> tuple[object, str]:
    """Damage ``run`` one way; returns the call to make and a text its error must contain."""
    metrics = run / runs.METRICS
    if how == "missing metrics":
        metrics.unlink()
        return lambda: figures.read_metrics(run), f"{metrics}: missing"
    if how == "wrong header":
        metrics.write_text("step,reward\n1,2\n")
        return lambda: figures.plot_training_curves({"H-PPO": [run]}), f"{metrics}: not a covermove metrics file"
    if how == "header lacks a column":
        fields = [f for f in METRIC_FIELDS if f != "eval_finished"]
        metrics.write_text(",".join(fields) + "\n")
        return lambda: figures.read_metrics(run), "'eval_finished'"
    if how == "empty file":
        metrics.write_text("")
        return lambda: figures.read_metrics(run), f"{metrics}: empty"
    if how == "header only":
        metrics.write_text(",".join(METRIC_FIELDS) + "\n")
        return lambda: figures.plot_ablation({"H-PPO": [run]}), f"{metrics}: no rows yet"
    if how == "not a number":
        metrics.write_text(metrics.read_text().replace("100,", "lots,", 1))
        return lambda: figures.read_metrics(run), f"{metrics}: line 2: episode_cost: not a number"
    if how == "ragged row":
        lines = metrics.read_text().splitlines()
        metrics.write_text("\n".join([*lines[:3], lines[3] + ",1", *lines[4:]]) + "\n")
        return lambda: figures.read_metrics(run), f"{metrics}: line 4: {len(METRIC_FIELDS) + 1} cells"
    if how == "steps decrease":
        lines = metrics.read_text().splitlines()
        metrics.write_text("\n".join([lines[0], lines[2], lines[1], *lines[3:]]) + "\n")
        return lambda: figures.plot_training_curves({"H-PPO": [run]}), f"{metrics}: line 3: env_steps decreases"
    if how == "missing config":
        (run / runs.CONFIG).unlink()
        return lambda: figures.run_label(run), f"{run / runs.CONFIG}: missing"
    if how == "bad config":
        (run / runs.CONFIG).write_text('{"algo": "xppo"}')
        return lambda: figures.run_label(run), f"{run / runs.CONFIG}: algo must be one of"
    if how == "binary metrics":
        metrics.write_bytes(bytes(range(256)) * 8)
        return lambda: figures.read_metrics(run), f"{metrics}: not UTF-8 text"
    if how == "garbage metrics":
        metrics.write_bytes(b'\x00update,"env_steps\n\x00\x00,,\r\r\n' * 50)
        return lambda: figures.read_metrics(run), f"{metrics}: "
    if how == "metrics is a FIFO":  # reading it would wait for a writer for ever
        metrics.unlink()
        os.mkfifo(metrics)
        return lambda: figures.read_metrics(run), f"{metrics}: not a regular file"
    if how == "config of the wrong shape":
        (run / runs.CONFIG).write_text('[{"algo": "hppo"}]')
        return lambda: figures.run_label(run), f"{run / runs.CONFIG}: expected a JSON object"
    if how == "config with a setting of the wrong type":
        (run / runs.CONFIG).write_text('{"hidden": [256], "shaping": "yes"}')
        return lambda: figures.group_runs([run]), f"{run / runs.CONFIG}: hidden must be"
    if how == "bad references":
        (run / runs.REFERENCES).write_text('{"references": {"3": [{"method": "exact"}]}}')
        return lambda: figures.reference_cost(run), f"{run / runs.REFERENCES}: expected 'references'"
    raise AssertionError(how)


@pytest.mark.parametrize(
    "how",
    [
        "missing metrics", "wrong header", "header lacks a column", "empty file", "header only", "not a number",
        "ragged row", "steps decrease", "missing config", "bad config", "bad references", "binary metrics",
        "garbage metrics", "metrics is a FIFO", "config of the wrong shape", "config with a setting of the wrong type",
    ],
)  # fmt: skip
def test_bad_run_folders_raise_one_line_naming_the_file(tmp_path, how):
    run = write_run(tmp_path / "run", [0.5, 0.3, 0.1], [100, 90, 85, 80, 75, 70])
    call, expected = break_run(run, how)
    with pytest.raises(CovermoveError) as info:
        call()
    message = str(info.value)
    assert expected in message and "\n" not in message


@pytest.mark.parametrize(
    ("call", "expected"),
    [
        (lambda g: figures.plot_training_curves({"H-PPO": [], "D-PPO": g["D-PPO"]}), "group 'H-PPO': no run folders"),
        (lambda g: figures.plot_ablation({}), "no groups to plot"),
        (lambda g: figures.plot_training_curves(g, x="updates"), "x must be one of env_steps, wall_seconds"),
        (lambda g: figures.plot_ablation(g, band="iqr"), "band must be one of minmax, std"),
        (lambda g: figures.plot_training_curves(g, smooth=0), "smooth must be a positive integer"),
        (lambda g: figures.plot_training_curves(g, optimum=float("nan")), "optimum must be a finite number or null"),
        (lambda g: figures.plot_training_curves(g, targets=[float("inf")]), "targets must be a finite number"),
    ],
)
def test_bad_arguments_raise_one_line(groups, call, expected):
    with pytest.raises(CovermoveError) as info:
        call(groups)
    assert expected in str(info.value) and "\n" not in str(info.value)


def test_a_single_run_folder_may_stand_for_its_group(groups):
    fig = figures.plot_training_curves({"D-PPO": groups["D-PPO"][0]})
    assert "D-PPO (1 seed)" in legend_texts(fig)


@pytest.mark.parametrize("how", ["binary metrics", "metrics is a FIFO", "config of the wrong shape"])
def test_cli_curves_refuses_a_bad_run_folder_in_one_line(tmp_path, how):
    run = write_run(tmp_path / "run", [0.5, 0.3, 0.1], [100, 90, 85, 80, 75, 70])
    _, expected = break_run(run, how)
    proc = subprocess.run(
        [sys.executable, "-m", "covermove.cli", "curves", str(run), "-o", str(tmp_path / "c.png")],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert proc.returncode == 2 and proc.stderr.startswith("covermove: error: ") and expected in proc.stderr
    assert proc.stderr.count("\n") == 1 and "Traceback" not in proc.stderr
    assert not (tmp_path / "c.png").exists()


def test_cli_curves_names_its_own_flag_for_a_bad_figure_name(tmp_path, groups):
    proc = subprocess.run(
        [sys.executable, "-m", "covermove.cli", "curves", str(groups["D-PPO"][0]), "-o", str(tmp_path / "x.txt")],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert proc.returncode == 2 and proc.stderr.count("\n") == 1
    assert "--out/-o: " in proc.stderr and "--plot" not in proc.stderr and "unsupported figure format" in proc.stderr
