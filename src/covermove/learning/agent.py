"""The centralised actor-critic: one network for the whole team, as in the paper (Fig. 2).

The actor reads the team observation and outputs, per robot, a speed head and a guard head
(:class:`~covermove.learning.distributions.TeamDistribution`); the critic outputs one value. One
:meth:`Agent.get_action_and_value` serves both the roll-outs and the update, in the style of CleanRL.

Actor and critic are two MLPs whose first layers read the same observation; those two layers are stored side by
side as one matrix, :attr:`Agent.input` ``(obs_dim + 1, 2·hidden)``: a row per input cell, then the biases
(``actor.0`` and ``critic.0`` are placeholders). A dense observation is multiplied by it. A weighted-hot observation
arrives as a :class:`~covermove.learning.team.SparseObs` (a few cells and weights per row), and the first layer is
then a weighted gather-sum of the rows it names, bias row included
(``embedding_bag(mode="sum", per_sample_weights=…)``): the dense layer ``x·W + b`` — the same function and the
same gradients, up to float rounding — without multiplying by the zeros.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import torch
from torch import nn
from torch.distributions import Beta, Categorical
from torch.nn import functional as F

from covermove.learning.distributions import TeamAction, TeamDistribution
from covermove.learning.team import Observation, SparseObs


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
        self.obs_dim, self.hidden = obs_dim, hidden
        outputs = n_robots * (self.speed_outputs + n_adversaries)
        # Built as two plain MLPs (the same initial weights and random stream as ever), then their first layers
        # move into one matrix.
        actor = _mlp(obs_dim, hidden, layers, outputs, out_gain=0.01)
        critic = _mlp(obs_dim, hidden, layers, 1, out_gain=1.0)
        first = (actor[0].weight, actor[0].bias, critic[0].weight, critic[0].bias)
        self.input = nn.Parameter(stack_first_layers(*(p.detach() for p in first)))
        actor[0], critic[0] = nn.Identity(), nn.Identity()  # the first layers live in ``input``
        self.actor, self.critic = actor, critic

    # ------------------------------------------------------------------ the two networks

    def first_layer(self, obs: Observation) -> torch.Tensor:
        """Both first layers before their ``tanh``, ``(B, 2·hidden)`` (actor, then critic)."""
        if not isinstance(obs, SparseObs):
            return torch.addmm(self.input[-1], obs, self.input[:-1])
        index, weight = obs.index, obs.weight
        # Zero weights (a block's second cell at an integer position) add nothing: drop them, and add the bias row
        # to every bag.
        rows = index.shape[0]
        bias = torch.full((rows, 1), self.obs_dim, dtype=index.dtype, device=index.device)
        index = torch.cat([index, bias], dim=1)
        weight = torch.cat([weight, torch.ones((rows, 1), dtype=weight.dtype, device=weight.device)], dim=1)
        keep = weight != 0
        offsets = torch.zeros(rows + 1, dtype=index.dtype, device=index.device)
        torch.cumsum(keep.sum(dim=1), dim=0, out=offsets[1:])
        return F.embedding_bag(
            index[keep], self.input, offsets, mode="sum", per_sample_weights=weight[keep], include_last_offset=True
        )

    def forward(self, obs: Observation, actor: bool = True, critic: bool = True) -> tuple[Any, Any]:
        """The actor's raw outputs ``(B, n·(speed outputs + m))`` and the critic's values ``(B,)`` (``None`` for a
        network not asked for)."""
        hidden = torch.tanh(self.first_layer(obs))
        actor_hidden, critic_hidden = torch.split(hidden, self.hidden, dim=1)
        out = self.actor[2:](actor_hidden) if actor else None
        value = self.critic[2:](critic_hidden).squeeze(-1) if critic else None
        return out, value

    def load_state_dict(self, state_dict: Any, strict: bool = True, assign: bool = False) -> Any:
        """Also reads the earlier layout, in which ``actor.0`` and ``critic.0`` were separate layers."""
        return super().load_state_dict(upgrade_state_dict(state_dict), strict=strict, assign=assign)

    # ------------------------------------------------------------------ policy and value

    def distribution(self, obs: Observation) -> TeamDistribution:
        return self._distribution(self(obs, critic=False)[0])

    def _distribution(self, out: torch.Tensor) -> TeamDistribution:
        split = self.n * self.speed_outputs
        speed = out[:, :split].reshape(-1, self.n, self.speed_outputs)
        guard = Categorical(logits=out[:, split:].reshape(-1, self.n, self.m))
        if self.continuous:
            concentration = 1.0 + nn.functional.softplus(speed)  # α, β > 1: a unimodal Beta
            head: Beta | Categorical = Beta(concentration[..., 0], concentration[..., 1])
        else:
            head = Categorical(logits=speed)
        return TeamDistribution(head, guard, self.speed_span)

    def get_value(self, obs: Observation) -> torch.Tensor:
        return self(obs, actor=False)[1]

    def get_action_and_value(
        self, obs: Observation, action: TeamAction | None = None
    ) -> tuple[TeamAction, torch.Tensor, torch.Tensor, torch.Tensor, TeamDistribution]:
        """Sample an action (or score the given one): ``(action, log_prob, entropy, value, distribution)``."""
        out, value = self(obs)
        dist = self._distribution(out)
        if action is None:
            action = dist.sample()
        return action, dist.log_prob(action), dist.entropy(), value, dist

    @torch.no_grad()
    def sample(self, obs: Observation) -> tuple[TeamAction, torch.Tensor, torch.Tensor, torch.Tensor]:
        """A roll-out step: ``(action, speed log-prob, guard log-prob, value)``; the joint log-probability is the
        sum of the two, and the entropy is not computed."""
        out, value = self(obs)
        dist = self._distribution(out)
        action = dist.sample()
        speed, guard = dist.head_log_probs(action)
        return action, speed, guard, value

    @torch.no_grad()
    def act(self, obs: Observation, deterministic: bool = True) -> TeamAction:
        dist = self.distribution(obs)
        return dist.mode() if deterministic else dist.sample()


def stack_first_layers(
    actor_weight: torch.Tensor, actor_bias: torch.Tensor, critic_weight: torch.Tensor, critic_bias: torch.Tensor
) -> torch.Tensor:
    """Two ``nn.Linear`` first layers (weights ``(hidden, obs_dim)``) as :attr:`Agent.input`'s layout,
    ``(obs_dim + 1, 2·hidden)``. Adam's moments stack the same way (they are elementwise)."""
    return torch.cat([torch.cat([actor_weight, critic_weight]).t(), torch.cat([actor_bias, critic_bias])[None]])


OLD_FIRST_LAYERS = ("actor.0.weight", "actor.0.bias", "critic.0.weight", "critic.0.bias")


def upgrade_state_dict(state: Any) -> Any:
    """A state dict of the earlier layout (separate first layers ``actor.0`` and ``critic.0``) in today's."""
    if not isinstance(state, dict) or "input" in state or not all(k in state for k in OLD_FIRST_LAYERS):
        return state
    state = dict(state)
    state["input"] = stack_first_layers(*(state.pop(k) for k in OLD_FIRST_LAYERS))
    return state


def upgrade_optimizer_state(state: Any, layers: int) -> Any:
    """Adam's state dict for the parameters of the earlier layout (``actor.0`` then the rest of the actor, then
    ``critic.0`` then the rest of the critic) in today's order (``input``, the rest of the actor, the rest of the
    critic), with the first layers' moments stacked as :func:`stack_first_layers` stacks the weights."""
    per_net = 2 * (layers + 1)  # weights and biases of one MLP
    old = state["state"]
    if not isinstance(old, dict) or not old or max(old) != 2 * per_net - 1:
        return state
    first = (0, 1, per_net, per_net + 1)
    new: dict[int, Any] = {}
    if all(k in old for k in first):
        entry = dict(old[0])
        for moment in ("exp_avg", "exp_avg_sq"):
            entry[moment] = stack_first_layers(*(old[k][moment] for k in first))
        new[0] = entry
    rest = [k for k in range(2 * per_net) if k not in first]
    new.update({i + 1: old[k] for i, k in enumerate(rest) if k in old})
    groups = [dict(group, params=list(range(1 + len(rest)))) for group in state["param_groups"]]
    return {"state": new, "param_groups": groups}
