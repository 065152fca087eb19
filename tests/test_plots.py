"""Figures: trajectories over time (paper Fig. 4), risk profiles over the route (Fig. 3) and atomic saving."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest
from matplotlib.colors import to_rgba
from matplotlib.figure import Figure

from covermove.drawing import plots
from covermove.errors import CovermoveError
from covermove.route.scenario import load_scenario
from covermove.route.trajectory import replay

# Bounding overwatch on M1 (zone [13, 37]): both to the near edge, robot 1 crosses while robot 2 guards,
# then robot 2 crosses while robot 1 guards from the far edge, then both finish.
M1_PLAN = [[3, 3]] * 4 + [[1, 1]] + [[3, 0]] * 8 + [[0, 3]] * 8 + [[3, 3]] * 4 + [[1, 1]]
WAIT_STEPS = range(5, 13)  # steps during which robot 2 stands at s = 13 and guards red


@pytest.fixture(scope="module")
def m1():
    scenario = load_scenario("M1", n_robots=2)
    return scenario, replay(scenario, [25], M1_PLAN)


@pytest.fixture(scope="module")
def m2_moving():
    """M2, 3 robots moving together; red moves from 25 to 20 after step 10, blue stays at 45."""
    scenario = load_scenario("M2", n_robots=3)
    speeds = [[3, 3, 3]] * 23 + [[1, 1, 1]]
    schedule = np.array([[25.0, 45.0]] * 10 + [[20.0, 45.0]] * 14)
    return scenario, replay(scenario, schedule, speeds)


def robot_lines(ax):
    return [line for line in ax.get_lines() if line.get_gid() == "robot"]


def test_m1_plan_is_the_hand_made_bounding_overwatch(m1):
    _, trajectory = m1
    assert trajectory.finished and trajectory.steps == len(M1_PLAN)
    assert trajectory.robot_positions[5].tolist() == [13, 13]
    assert trajectory.robot_positions[13].tolist() == [37, 13]


def test_trajectory_figure_axes_title_and_lines(m1):
    scenario, trajectory = m1
    fig = plots.plot_trajectory(scenario, trajectory, method="hand plan")
    assert isinstance(fig, Figure)
    ax = fig.axes[0]
    assert ax.get_xlim() == (0, trajectory.steps)
    assert ax.get_ylim() == (0, scenario.route_length)
    assert ax.get_xlabel() == "time step"
    assert ax.get_ylabel() == "position on route"
    lines = robot_lines(ax)
    assert len(lines) == scenario.n_robots
    np.testing.assert_array_equal(lines[1].get_ydata(), trajectory.robot_positions[:, 1])
    title = ax.get_title(loc="left")
    assert "M1" in title and "hand plan" in title and "2 robots" in title
    assert f"{trajectory.cost:.2f}" in title
    assert f"{trajectory.total_risk:.2f}" in title and f"{trajectory.total_time_penalty:.2f}" in title
    legend = [t.get_text() for t in ax.get_legend().get_texts()]
    assert legend[:2] == ["robot 1", "robot 2"] and "red: zone, guarded" in legend and "no guard" in legend
    # A constant adversary gets no position line unless asked for.
    assert not [line for line in ax.get_lines() if line.get_label() == "red position"]


def test_guard_markers_take_the_adversary_colour(m1):
    scenario, trajectory = m1
    ax = plots.plot_trajectory(scenario, trajectory).axes[0]
    markers = ax.collections  # one scatter per robot, markers at t = 1..T
    assert len(markers) == scenario.n_robots
    faces = markers[1].get_facecolors()
    red = np.array(to_rgba("tab:red"))
    white = np.array(to_rgba("white"))
    for t in WAIT_STEPS:  # waiting at the zone's edge: guard in effect
        np.testing.assert_allclose(faces[t], red)
    for t in range(4):  # before the zone: no guard
        np.testing.assert_allclose(faces[t], white)
    # Robot 1 crosses at full speed during steps 5..12: a guard without effect is drawn hollow.
    np.testing.assert_allclose(markers[0].get_facecolors()[7], white)


def test_moving_adversary_shifts_the_band_and_draws_its_position(m2_moving):
    scenario, trajectory = m2_moving
    fig = plots.plot_trajectory(scenario, trajectory, title="custom")
    ax = fig.axes[0]
    assert ax.get_title(loc="left") == "custom"
    assert len(robot_lines(ax)) == 3
    assert ax.get_xlim() == (0, 24) and ax.get_ylim() == (0, 70)
    (red_line,) = [line for line in ax.get_lines() if line.get_label() == "red position"]
    assert red_line.get_linestyle() == "--"
    assert set(np.asarray(red_line.get_ydata()).tolist()) == {25.0, 20.0}
    assert not [line for line in ax.get_lines() if line.get_label() == "blue position"]
    image = np.asarray(ax.images[0].get_array())
    rows = image.shape[0]
    row_at = lambda s: int(s / scenario.route_length * rows)  # noqa: E731
    alpha = image[..., 3]
    assert alpha.shape[1] == trajectory.steps
    assert alpha[row_at(25), 0] > alpha[row_at(25), 15]  # red's peak moved away from 25 ...
    assert alpha[row_at(20), 15] > alpha[row_at(20), 0]  # ... to 20
    assert alpha[row_at(5), 0] == 0 and alpha[row_at(66), 0] == 0  # outside every zone


def test_trajectory_options_and_given_axes(m1):
    scenario, trajectory = m1
    fig = Figure()
    ax = fig.add_subplot()
    out = plots.plot_trajectory(
        scenario, trajectory, ax=ax, show_adversary_positions=True, show_zone_edges=True, show_profiles=True
    )
    assert out is fig
    assert [line.get_label() for line in ax.get_lines()].count("red position") == 1
    assert len(ax.child_axes) == 1  # the profile side panel


def test_trajectory_that_does_not_fit_the_scenario(m1):
    _, trajectory = m1
    with pytest.raises(CovermoveError, match="does not fit"):
        plots.plot_trajectory(load_scenario("M2", n_robots=2), trajectory)


def test_adversary_colours_follow_names_then_a_palette():
    assert plots.adversary_colours(load_scenario("M3")) == ["tab:red", "tab:blue", "tab:green"]
    scenario = load_scenario("M2")
    renamed = type(scenario)(
        **{
            **scenario.__dict__,
            "adversaries": tuple(
                type(a)(name=f"a{j}", positions=a.positions, reference=a.reference, profile=a.profile)
                for j, a in enumerate(scenario.adversaries)
            ),
        }
    )
    colours = plots.adversary_colours(renamed)
    assert len(set(colours)) == 2 and plots.POSITION_COLOUR not in colours


def test_environment_figure():
    scenario = load_scenario("M3")
    fig = plots.plot_environment(scenario)
    ax = fig.axes[0]
    assert ax.get_xlim() == (0, 50)
    assert ax.get_ylim()[0] == 0 and ax.get_ylim()[1] > 12
    assert ax.get_xlabel() == "position on route"
    assert "M3" in ax.get_title(loc="left")
    labels = [t.get_text() for t in ax.get_legend().get_texts()]
    assert [label.split(",")[0] for label in labels] == ["red", "blue", "green"]
    peaks = [np.nanmax(line.get_ydata()) for line in ax.get_lines() if not line.get_label().startswith("_")]
    assert peaks == pytest.approx([12, 12, 8])


def test_environment_candidates_and_placement():
    scenario = load_scenario("M1")
    ax = plots.plot_environment(scenario, adversary_positions=[21]).axes[0]
    curves = [line for line in ax.get_lines() if line.get_label().startswith("red")]
    assert len(curves) == 1 and "z = 21" in curves[0].get_label()
    xs, ys = np.asarray(curves[0].get_xdata()), np.asarray(curves[0].get_ydata())
    assert ys[np.argmin(np.abs(xs - 21))] == pytest.approx(12)
    light = [line for line in ax.get_lines() if line.get_label().startswith("_") and line.get_alpha() == 0.35]
    assert len(light) == len(scenario.adversaries[0].positions) - 1
    plain = plots.plot_environment(scenario, show_candidates=False).axes[0]
    assert len(plain.get_lines()) == 1


def test_environment_grid():
    fig = plots.plot_environments(["M1", "M2", load_scenario("M3")])
    visible = [ax for ax in fig.axes if ax.get_visible()]
    assert [ax.get_title(loc="left") for ax in visible] == ["M1", "M2", "M3"]
    assert [ax.get_xlim()[1] for ax in visible] == [50, 70, 50]
    two_rows = plots.plot_environments(["M1", "M2", "M3"], ncols=2)
    assert sum(ax.get_visible() for ax in two_rows.axes) == 3 and len(two_rows.axes) == 4
    with pytest.raises(CovermoveError):
        plots.plot_environments([])


def test_save_figure_png_pdf_svg_atomically(m1, tmp_path):
    scenario, trajectory = m1
    fig = plots.plot_trajectory(scenario, trajectory)
    png = plots.save_figure(fig, tmp_path / "traj.png")
    pdf = plots.save_figure(plots.plot_environment(scenario), tmp_path / "env.pdf")
    svg = plots.save_figure(plots.plot_environment(scenario), tmp_path / "sub" / "env.svg")
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and png.stat().st_size > 10_000
    assert pdf.read_bytes()[:5] == b"%PDF-"
    assert b"<svg" in svg.read_bytes()[:2000]
    plots.save_figure(fig, png)  # overwriting works too
    assert sorted(p.name for p in tmp_path.rglob("*")) == ["env.pdf", "env.svg", "sub", "traj.png"]


def test_save_figure_rejects_unknown_suffix_and_leaves_nothing(m1, tmp_path):
    scenario, trajectory = m1
    with pytest.raises(CovermoveError, match="unsupported figure format"):
        plots.save_figure(plots.plot_trajectory(scenario, trajectory), tmp_path / "traj.gif")
    assert list(tmp_path.iterdir()) == []


def test_missing_matplotlib_is_one_clear_error(m1, monkeypatch):
    scenario, trajectory = m1
    monkeypatch.setitem(sys.modules, "matplotlib", None)
    with pytest.raises(CovermoveError, match="pip install matplotlib"):
        plots.plot_trajectory(scenario, trajectory)


def test_no_pyplot_needed():
    code = (
        "import sys; from covermove.drawing import plots; from covermove.route.scenario import load_scenario; "
        "plots.plot_environment(load_scenario('M1')); assert 'matplotlib.pyplot' not in sys.modules"
    )
    subprocess.run([sys.executable, "-c", code], check=True, timeout=60)
