"""What every covermove learner is: an actor-critic that reads robot and adversary positions and acts per robot.

Two kinds implement :class:`TeamAgent`:

* :class:`covermove.learning.central.CentralAgent` — the paper's centralised actor-critic, one network for a team
  of fixed size (D-PPO and H-PPO of Table I);
* :class:`covermove.learning.shared.SharedAgent` — one per-robot actor shared by every robot, for any team size,
  each robot acting on its own observation (decentralised execution), with a centralised or per-robot critic.

The trainer, the evaluation, the closed-loop policy and the export only use the interface below, so a new kind of
learner is one module. An agent observes raw positions (``observe``), gives the per-robot action distribution and
the value (``forward``), and maps its actions to the speeds and guards the environment applies (``robot_actions``).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
import torch
from torch import nn

from covermove.learning.distributions import Action, ActionDistribution, SpeedHead
from covermove.route.scenario import Scenario


@dataclass
class Context:
    """What an observation's action needs to become speeds: each robot's speed to the next zone edge ahead (for an
    edge atom)."""

    edge_speed: torch.Tensor | None = None


class TeamAgent(nn.Module):
    """The interface of a learner (see the module docstring). Subclasses set the attributes and implement
    :meth:`observe` and :meth:`forward`.

    ``joint_ratio``: the PPO ratio is that of the team's joint action (the centralised learners) rather than of
    each robot's own (the shared policy). ``value_per_robot``: the critic gives one value per robot (IPPO-style)
    rather than one per team.
    """

    head: SpeedHead
    joint_ratio: bool = True
    value_per_robot: bool = False
    keep_moving: bool = False
    """The deterministic team never stands still as a whole (docs/model.md §6.3, "Moving on"); set from the run's
    config (runs from before the rule act without it)."""
    ACTOR: tuple[str, ...] = ()
    """The submodules of the actor alone: what acting needs (``policy.pt`` of a shipped run holds just these)."""

    def __init__(self, scenario: Scenario, head: SpeedHead) -> None:
        super().__init__()
        self.scenario, self.head = scenario, head
        zones = [a.profile.zone_offsets for a in scenario.adversaries]
        self.register_buffer("zone_offsets", torch.tensor(zones, dtype=torch.float64), persistent=False)

    @property
    def device(self) -> torch.device:
        return next(self.parameters()).device

    def actor_state_dict(self) -> dict[str, torch.Tensor]:
        """The actor's weights alone (the critic only trains)."""
        return {k: v for k, v in self.state_dict().items() if k.split(".")[0] in self.ACTOR}

    def observe(
        self,
        robots: np.ndarray,
        adversaries: np.ndarray,
        radius: np.ndarray | None = None,
        scenario: Scenario | None = None,
    ) -> tuple[Any, Context]:
        """The network's input for robot positions ``(B, n)`` and adversary positions ``(B, m)``, on the agent's
        device, and the :class:`Context` that :meth:`robot_actions` needs. ``radius`` ``(B,)`` gives each state its
        own observation radius (``inf``: every teammate; a shared policy trained on a mixture of radii); ``None``:
        the agent's own. ``scenario``: the route the states are on (default the agent's; another one only where
        :meth:`accepts` it — a policy that reads the route acts on any)."""
        raise NotImplementedError

    def forward(self, obs: Any, critic: bool = True) -> tuple[ActionDistribution, torch.Tensor | None]:
        """The per-robot action distribution and the value ``(B,)`` (or ``(B, n)`` per robot; ``None`` without
        ``critic``)."""
        raise NotImplementedError

    # ------------------------------------------------------------------ shared by every agent

    reads_route: bool = False
    """The agent observes the route itself (docs/model.md §6.10), not positions on one route: it acts on any."""

    def accepts(self, scenario: Scenario) -> str | None:
        """Why the agent cannot act on ``scenario`` (``None`` if it can): the route, the adversaries and the speeds
        must be those it was trained on (for an agent that reads the route, the speeds and the time penalty)."""
        mine = self.scenario
        if self.reads_route:
            if (scenario.max_speed, scenario.dt) != (mine.max_speed, mine.dt) or scenario.allow_reverse:
                return f"another max_speed or dt (trained with max_speed {mine.max_speed:g}, dt {mine.dt:g})"
            if scenario.time_penalty != mine.time_penalty:
                return f"time_penalty {scenario.time_penalty:g} (trained with {mine.time_penalty:g})"
            return None
        if scenario.route_length != mine.route_length:
            return f"route length {scenario.route_length:g} (trained on {mine.route_length:g})"
        if [a.profile for a in scenario.adversaries] != [a.profile for a in mine.adversaries]:
            return "other adversaries (their number or risk profiles differ)"
        if (scenario.max_speed, scenario.dt, scenario.guard_strength) != (mine.max_speed, mine.dt, mine.guard_strength):
            return "another max_speed, dt or guard_strength"
        return None

    def edge_speeds(
        self, robots: np.ndarray, adversaries: np.ndarray, scenario: Scenario | None = None
    ) -> torch.Tensor:
        """Each robot's speed to the next zone edge (or ``L``) strictly ahead, at most ``vmax`` (float64 ``(B, n)``,
        on the CPU): the speed of an H-PPO edge atom, which then lands exactly on the edge."""
        sc = self.scenario if scenario is None else scenario
        zones = (
            self.zone_offsets.cpu()
            if scenario is None
            else torch.tensor([a.profile.zone_offsets for a in sc.adversaries], dtype=torch.float64)
        )
        return zone_edge_speeds(
            torch.from_numpy(np.asarray(robots, dtype=np.float64)),
            torch.from_numpy(np.asarray(adversaries, dtype=np.float64)),
            zones,
            sc.route_length,
            sc.max_speed,
            sc.dt,
        )

    def value(self, obs: Any) -> torch.Tensor:
        """The critic alone: ``(B,)`` (or ``(B, n)`` per robot)."""
        raise NotImplementedError

    @torch.no_grad()
    def sample(self, obs: Any) -> tuple[Action, torch.Tensor, torch.Tensor]:
        """A roll-out step: ``(action, speed log-prob (B, n), guard log-prob (B, n))`` (the values of a roll-out's
        states are computed afterwards, all at once)."""
        dist, _ = self(obs, critic=False)
        action = dist.sample()
        speed, guard = dist.head_log_probs(action)
        return action, speed, guard

    def evaluate_actions(self, obs: Any, action: Action) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """``(log_prob (B, n), entropy (B, n), value)`` of given actions: the PPO update's forward pass."""
        dist, value = self(obs)
        log_prob, entropy = dist.score(action)
        assert value is not None
        return log_prob, entropy, value

    def robot_actions(self, action: Action, context: Context) -> tuple[np.ndarray, np.ndarray]:
        """Speeds (float64) and guards ``(B, n)`` per robot of sampled actions, for the environment."""
        action = Action(*(None if x is None else x.detach().cpu() for x in (action.speed, action.guard, action.mode)))
        speeds = self.head.speeds(action, context.edge_speed)
        return speeds.numpy(), action.guard.numpy().astype(np.int64)

    # ------------------------------------------------------------------ the deterministic policy

    def deterministic(
        self, obs: Any, edge_speed: torch.Tensor | None, unfinished: torch.Tensor
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """The deterministic action of every robot — each head's most likely choice — as speeds (float64, 0 for a
        finished robot) and guards ``(B, n)``: the one path of evaluation, the closed-loop policy and the ONNX
        export (:meth:`decide` from positions; :mod:`covermove.learning.export` in torch)."""
        dist, _ = self(obs, critic=False)
        action = dist.deterministic()
        edge = None if edge_speed is None else edge_speed.to(action.speed.device)
        speeds = self.head.speeds(action, edge)
        unfinished = unfinished.to(speeds.device)
        speeds = torch.where(unfinished, speeds, torch.zeros_like(speeds))
        moving = dist.speed.moving() if self.keep_moving else None
        if moving is not None:  # a team that would stand still sends on its robot likeliest to move
            speed, mode, chance = moving
            still = ((speeds <= 0) | ~unfinished).all(dim=-1, keepdim=True) & unfinished.any(dim=-1, keepdim=True)
            chance = torch.where(unfinished, chance, torch.full_like(chance, -1.0))
            index = torch.cumsum(torch.ones_like(chance), dim=-1) - 1  # 0..n−1, built from the input (ONNX: any n)
            first = index == chance.argmax(dim=-1, keepdim=True).to(index.dtype)
            go = self.head.speeds(Action(speed, action.guard, mode), edge)
            speeds = torch.where(first & still, go, speeds)
        return speeds, action.guard

    @torch.no_grad()
    def decide_sampled(
        self, robots: np.ndarray, adversaries: np.ndarray, scenario: Scenario | None = None
    ) -> tuple[np.ndarray, np.ndarray]:
        """Like :meth:`decide`, but each robot's action drawn from the policy (torch's global generator): speeds
        (float64, 0 for a finished robot) and guards."""
        obs, context = self.observe(robots, adversaries, scenario=scenario)
        length = (self.scenario if scenario is None else scenario).route_length
        action, _, _ = self.sample(obs)
        speeds, guards = self.robot_actions(action, context)
        return np.where(np.asarray(robots) < length, speeds, 0.0), guards

    @torch.no_grad()
    def decide(
        self, robots: np.ndarray, adversaries: np.ndarray, scenario: Scenario | None = None
    ) -> tuple[np.ndarray, np.ndarray]:
        """:meth:`deterministic` from robot positions ``(B, n)`` and adversary positions ``(B, m)`` on ``scenario``
        (default the agent's): speeds (float64) and guards (int64), on the CPU."""
        obs, context = self.observe(robots, adversaries, scenario=scenario)
        length = (self.scenario if scenario is None else scenario).route_length
        unfinished = torch.from_numpy(np.asarray(robots, dtype=np.float64) < length)
        speeds, guards = self.deterministic(obs, context.edge_speed, unfinished)
        return speeds.cpu().numpy(), guards.cpu().numpy().astype(np.int64)


def zone_edge_speeds(
    robots: torch.Tensor,
    adversaries: torch.Tensor,
    zone_offsets: torch.Tensor,
    route_length: float,
    max_speed: float,
    dt: float,
) -> torch.Tensor:
    """``min(vmax, (e − s)/dt)`` for the next zone edge ``e`` strictly ahead of each robot (``L`` counts as an edge),
    0 for a finished robot: positions ``(..., n)``, adversaries ``(..., m)``, ``zone_offsets (m, 2)`` (float64)."""
    edges = (adversaries.unsqueeze(-1) + zone_offsets).flatten(-2).clamp(0.0, route_length)
    end = torch.full_like(edges[..., :1], route_length)
    edges = torch.cat([edges, end], dim=-1).unsqueeze(-2)  # (..., 1, 2m + 1)
    ahead = edges > robots.unsqueeze(-1) + 1e-9
    nearest = torch.where(ahead, edges, torch.full_like(edges, float("inf"))).amin(dim=-1)
    speed = ((nearest - robots) / dt).clamp(max=max_speed)
    return torch.where(robots < route_length, speed, torch.zeros_like(speed))
