"""The trivial reference: every robot at ``vmax`` until it arrives; guards chosen best per step."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from covermove.scenario import Scenario
from covermove.solvers import Plan


def plan(scenario: Scenario, positions: Sequence[float]) -> Plan:
    """Full speed for every robot until all are at ``L``."""
    reach = scenario.max_speed * scenario.dt
    remaining = scenario.route_length - scenario.start_positions
    steps = int(np.ceil(remaining.max() / reach - 1e-12)) if remaining.max() > 0 else 0
    return Plan(speeds=np.full((steps, scenario.n_robots), scenario.max_speed))
