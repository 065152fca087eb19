"""Between the environment and the network: observations built from positions, actions mapped back to robots.

Robots are interchangeable, so with ``sort_robots`` the network sees them sorted by position and its slot ``k``
acts for the robot at rank ``k``: one policy then serves every ordering of the team. Observations use the
project's encodings (:mod:`covermove.encoding`), the same the environments use.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import torch

from covermove import encoding
from covermove.learning.distributions import TeamAction
from covermove.scenario import Scenario


class TeamInterface:
    """Encodes team states for the network and decodes its actions for the vector environment."""

    def __init__(
        self, scenario: Scenario, continuous: bool, encoding_name: str, sort_robots: bool, speed_margin: float = 0.0
    ) -> None:
        self.scenario = scenario
        self.continuous = continuous
        self.encoding = encoding_name
        self.sort_robots = sort_robots
        self.n, self.m = scenario.n_robots, scenario.n_adversaries
        self.max_speed = scenario.max_speed
        self.speed_margin = speed_margin if continuous else 0.0
        length = int(np.ceil(scenario.route_length)) + 1
        dims = {
            "weighted-hot": (self.n + self.m) * length,
            "scalar": self.n + self.m,
            "relative": (self.n + self.m) * length + self.n * self.m * (2 * length - 1),
        }
        self.obs_dim = dims[encoding_name]

    @property
    def speed_span(self) -> float:
        """The width of H-PPO's Beta in speed units, ``(1 + 2·margin)·vmax`` (its log-density's Jacobian)."""
        return (1.0 + 2.0 * self.speed_margin) * self.max_speed

    @property
    def speed_levels(self) -> int:
        """Categories of D-PPO's speed head: the integer speeds ``0..vmax``."""
        return int(self.max_speed) + 1

    def order(self, robots: np.ndarray) -> np.ndarray:
        """``(B, n)``: the robot in each slot (sorted by position when ``sort_robots``)."""
        if not self.sort_robots:
            return np.broadcast_to(np.arange(self.n), robots.shape).copy()
        return np.argsort(robots, axis=-1, kind="stable")

    def observe(self, robots: np.ndarray, adversaries: np.ndarray, order: np.ndarray) -> np.ndarray:
        """The network's input ``(B, obs_dim)`` float32 for robot positions ``(B, n)`` seen in ``order``."""
        seen = np.take_along_axis(robots, order, axis=-1)
        length = self.scenario.route_length
        if self.encoding == "scalar":
            return encoding.scalar(seen, adversaries, length)
        absolute = encoding.multi_weighted_hot(seen, adversaries, length)
        if self.encoding == "weighted-hot":
            return absolute
        # Each robot's offset from each adversary, s_i − z_j + L ∈ [0, 2L], weighted-hot: the zone is then in the
        # same cells at every placement, so what is learnt at one placement carries over to the others.
        offsets = (seen[..., :, None] - adversaries[..., None, :] + np.ceil(length)).reshape(*seen.shape[:-1], -1)
        relative = encoding.weighted_hot(offsets, 2 * np.ceil(length)).reshape(*seen.shape[:-1], -1)
        return np.concatenate([absolute, relative], axis=-1)

    def state(
        self, robots: np.ndarray, adversaries: np.ndarray, device: torch.device
    ) -> tuple[torch.Tensor, np.ndarray]:
        """The network's input as a tensor on ``device`` and the slot order it was built in."""
        order = self.order(robots)
        return self.tensor(self.observe(robots, adversaries, order), device), order

    def env_action(self, action: TeamAction, order: np.ndarray) -> Any:
        """The vector environment's action for the network's ``action`` (slots mapped back to robots)."""
        speed = action.speed.detach().cpu().numpy()
        guard = action.guard.detach().cpu().numpy()
        robot_speed, robot_guard = np.empty_like(speed), np.empty_like(guard)
        np.put_along_axis(robot_speed, order, speed, axis=-1)
        np.put_along_axis(robot_guard, order, guard, axis=-1)
        if self.continuous:
            span = (1.0 + 2.0 * self.speed_margin) * robot_speed.astype(np.float64) - self.speed_margin
            return {"speed": np.clip(span, 0.0, 1.0) * self.max_speed, "guard": robot_guard}
        return np.concatenate([robot_speed, robot_guard], axis=-1).astype(np.int64)

    def speeds_and_guards(self, action: TeamAction, order: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Per-robot speeds and guards ``(B, n)`` of the network's ``action``."""
        env = self.env_action(action, order)
        if self.continuous:
            return env["speed"], env["guard"]
        return env[:, : self.n].astype(np.float64), env[:, self.n :]

    @staticmethod
    def tensor(array: np.ndarray, device: torch.device) -> torch.Tensor:
        return torch.from_numpy(np.ascontiguousarray(array, dtype=np.float32)).to(device)
