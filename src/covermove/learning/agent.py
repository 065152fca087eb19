"""The centralised actor-critic: one network for the whole team, as in the paper (Fig. 2).

The actor reads the team observation and outputs, per robot, a speed head and a guard head
(:class:`~covermove.learning.distributions.TeamDistribution`); the critic outputs one value. One
:meth:`Agent.get_action_and_value` serves both the roll-outs and the update, in the style of CleanRL.
"""

from __future__ import annotations

import numpy as np
import torch
from torch import nn
from torch.distributions import Beta, Categorical

from covermove.learning.distributions import TeamAction, TeamDistribution


def _layer(inputs: int, outputs: int, gain: float = float(np.sqrt(2))) -> nn.Linear:
    layer = nn.Linear(inputs, outputs)
    nn.init.orthogonal_(layer.weight, gain)
    nn.init.zeros_(layer.bias)
    return layer


def _mlp(inputs: int, hidden: int, layers: int, outputs: int, out_gain: float) -> nn.Sequential:
    parts: list[nn.Module] = []
    width = inputs
    for _ in range(layers):
        parts += [_layer(width, hidden), nn.Tanh()]
        width = hidden
    parts.append(_layer(width, outputs, out_gain))
    return nn.Sequential(*parts)


class Agent(nn.Module):
    """Actor and critic MLPs over the team observation.

    ``continuous``: H-PPO (Beta speed per robot, spanning ``speed_span`` speed units) or D-PPO (``speed_levels``
    categories per robot).
    """

    def __init__(
        self,
        obs_dim: int,
        n_robots: int,
        n_adversaries: int,
        continuous: bool,
        speed_levels: int,
        speed_span: float,
        hidden: int = 256,
        layers: int = 2,
    ) -> None:
        super().__init__()
        self.n, self.m, self.continuous = n_robots, n_adversaries, continuous
        self.speed_outputs = 2 if continuous else speed_levels
        self.speed_span = float(speed_span)
        outputs = n_robots * (self.speed_outputs + n_adversaries)
        self.actor = _mlp(obs_dim, hidden, layers, outputs, out_gain=0.01)
        self.critic = _mlp(obs_dim, hidden, layers, 1, out_gain=1.0)

    def distribution(self, obs: torch.Tensor) -> TeamDistribution:
        out = self.actor(obs)
        split = self.n * self.speed_outputs
        speed = out[:, :split].reshape(-1, self.n, self.speed_outputs)
        guard = Categorical(logits=out[:, split:].reshape(-1, self.n, self.m))
        if self.continuous:
            concentration = 1.0 + nn.functional.softplus(speed)  # α, β > 1: a unimodal Beta
            head: Beta | Categorical = Beta(concentration[..., 0], concentration[..., 1])
        else:
            head = Categorical(logits=speed)
        return TeamDistribution(head, guard, self.speed_span)

    def get_value(self, obs: torch.Tensor) -> torch.Tensor:
        return self.critic(obs).squeeze(-1)

    def get_action_and_value(
        self, obs: torch.Tensor, action: TeamAction | None = None
    ) -> tuple[TeamAction, torch.Tensor, torch.Tensor, torch.Tensor, TeamDistribution]:
        """Sample an action (or score the given one): ``(action, log_prob, entropy, value, distribution)``."""
        dist = self.distribution(obs)
        if action is None:
            action = dist.sample()
        return action, dist.log_prob(action), dist.entropy(), self.get_value(obs), dist

    @torch.no_grad()
    def act(self, obs: torch.Tensor, deterministic: bool = True) -> TeamAction:
        dist = self.distribution(obs)
        return dist.mode() if deterministic else dist.sample()
