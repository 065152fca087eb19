"""A trained team as a closed-loop policy and as the registry's method ``policy:RUN_DIR``.

The policy acts deterministically (Beta mode, categorical argmax). It follows the environments' rule for
finished robots (docs/model.md §2.4) — its speeds and guards are those :func:`covermove.cost.transition` applies
— so a replay of its plan costs exactly what the environment charged.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np
import torch

from covermove import cost
from covermove.errors import CovermoveError
from covermove.learning.runs import load_agent
from covermove.scenario import Scenario
from covermove.trajectory import simulate


class LearnedPolicy:
    """``policy(robot_positions (n,), adversary_positions (m,), t) -> (speeds, guards)`` of a run folder's team."""

    def __init__(self, run_dir: str | Path, device: str = "cpu") -> None:
        self.run_dir = Path(run_dir)
        self.agent, self.team, self.config = load_agent(run_dir, device)
        self.device = torch.device(device)
        self.scenario = self.team.scenario

    def check_scenario(self, scenario: Scenario) -> None:
        """The policy acts only on the problem it was trained for (same route, team and adversaries)."""
        mine = self.scenario
        same = (
            scenario.n_robots == mine.n_robots
            and scenario.route_length == mine.route_length
            and [a.profile for a in scenario.adversaries] == [a.profile for a in mine.adversaries]
            and (scenario.max_speed, scenario.dt, scenario.guard_strength)
            == (mine.max_speed, mine.dt, mine.guard_strength)
        )
        if not same:
            raise CovermoveError(
                f"{self.run_dir}: trained on {mine.name} with {mine.n_robots} robots; it cannot act on "
                f"{scenario.name} with {scenario.n_robots} robots (use {self.run_dir}/scenario.toml)"
            )

    def __call__(
        self, robot_positions: np.ndarray, adversary_positions: np.ndarray, t: int
    ) -> tuple[np.ndarray, np.ndarray]:
        robots = np.asarray(robot_positions, dtype=np.float64)[None]
        adversaries = np.asarray(adversary_positions, dtype=np.float64)[None]
        obs, order = self.team.state(robots, adversaries, self.device)
        action = self.agent.act(obs)
        speeds, guards = self.team.speeds_and_guards(action, order)
        out = cost.transition(self.scenario, robots, speeds, adversaries, guards)
        finished = robots >= self.scenario.route_length
        return np.where(finished, 0.0, speeds)[0], out.guards[0]


def plan(scenario: Scenario, adversary_positions: Sequence[float], run_dir: str) -> object:
    """The registry's ``policy:RUN_DIR``: the learned team's episode at this placement, as a plan."""
    from covermove.solvers import Plan

    policy = LearnedPolicy(run_dir)
    policy.check_scenario(scenario)
    trajectory = simulate(scenario, policy, adversary_positions=adversary_positions)
    details = {"run_dir": str(run_dir), "algo": policy.config.algo, "deterministic": True}
    return Plan(speeds=trajectory.speeds, guards=trajectory.guards, objective=trajectory.cost, details=details)


def policy(scenario: Scenario, run_dir: str) -> LearnedPolicy:
    """The registry's closed-loop policy of ``policy:RUN_DIR``."""
    learned = LearnedPolicy(run_dir)
    learned.check_scenario(scenario)
    return learned
