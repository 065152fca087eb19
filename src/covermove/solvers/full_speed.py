"""The trivial reference: every robot at ``vmax`` until it arrives; guards chosen best per step."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from covermove.route.scenario import Scenario
from covermove.solvers import crossing_steps
from covermove.solvers.result import Plan


def plan(scenario: Scenario, adversary_positions: Sequence[float]) -> Plan:
    """Full speed for every robot until all are at ``L`` (:func:`covermove.solvers.solve` checks that this fits
    within ``max_steps``)."""
    steps = int(crossing_steps(scenario))
    return Plan(speeds=np.full((steps, scenario.n_robots), scenario.max_speed))
