"""The adaptation experiment: adversaries that move mid-episode."""

from __future__ import annotations

import numpy as np
import pytest

from covermove import load_scenario, replay
from covermove.adaptation import run, schedule
from covermove.errors import CovermoveError
from covermove.solvers.exact import solve_lattice


@pytest.fixture(scope="module")
def m1_two():
    return load_scenario("M1", n_robots=2)


def test_schedule_switches_at_the_step(m1_two):
    z = schedule(m1_two, [(10, [22]), (4, [27])])
    assert z.shape == (100, 1)
    assert z[:4, 0].tolist() == [25] * 4
    assert z[4:10, 0].tolist() == [27] * 6
    assert set(z[10:, 0]) == {22}


def test_schedule_rejects_bad_moves(m1_two):
    with pytest.raises(CovermoveError, match="outside"):
        schedule(m1_two, [(100, [22])])
    with pytest.raises(CovermoveError, match="outside the route"):
        schedule(m1_two, [(3, [5])])
    with pytest.raises(CovermoveError, match=r"step 5 is given twice \(22 and 28\)"):  # not "the last wins"
        schedule(m1_two, [(5, [22]), (9, [27]), (5, [28])])


def test_closed_loop_exact_replans_optimally_after_the_move(m1_two):
    move_at = 8
    result = run(m1_two, "exact", [(move_at, [29])])
    traj = result.trajectory
    assert traj.finished
    assert traj.adversary_positions[move_at - 1, 0] == 25 and traj.adversary_positions[move_at, 0] == 29
    # The trajectory replays to its own cost under the same schedule.
    again = replay(m1_two, traj.adversary_positions, traj.speeds, traj.guards)
    assert again.cost == pytest.approx(traj.cost, abs=1e-9)
    # After the move, the cost still to pay is the new placement's optimal cost-to-go from where the team stands.
    after = float(traj.step_cost[move_at:].sum())
    to_go = solve_lattice(m1_two, [29]).cost_to_go(traj.robot_positions[move_at])
    assert after == pytest.approx(to_go, abs=1e-9)


def test_open_loop_methods_keep_their_plan(m1_two):
    result = run(m1_two, "baseline", [(5, [22])])
    planned = run(m1_two, "baseline", []).trajectory
    np.testing.assert_array_equal(result.trajectory.speeds, planned.speeds)
    assert result.cost != pytest.approx(planned.cost)
