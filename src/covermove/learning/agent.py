"""The centralised actor-critic: one network for the whole team, as in the paper (Fig. 2).

The actor reads the team observation and outputs, per robot, a speed head and a guard head
(:class:`~covermove.learning.distributions.TeamDistribution`); the critic outputs one value. One
:meth:`Agent.get_action_and_value` serves both the roll-outs and the update, in the style of CleanRL.

Actor and critic are two MLPs whose first layers read the same observation; those two layers are stored together
as :attr:`Agent.input` ``(2, obs_dim + 1, hidden)``: for the actor, then the critic, a row per input cell and a last
row of biases (``actor.0`` and ``critic.0`` are placeholders). A dense observation is multiplied by it. A weighted-hot
observation arrives as a :class:`~covermove.learning.team.SparseObs` (a few cells and weights per row), and each first
layer is then a weighted gather-sum of the rows it names, bias row included (:class:`WeightedGather`, i.e.
``embedding_bag(mode="sum", per_sample_weights=…)``): the dense layer ``x·W + b`` — the same function and the same
gradients, up to float rounding — without multiplying by the zeros. (One table per network: each fits in a core's
cache where the two side by side would not.)
"""

from __future__ import annotations

from typing import Any

import numpy as np
import torch
from torch import nn
from torch.distributions import Beta, Categorical
from torch.nn import functional as F

from covermove.learning.distributions import TeamAction, TeamDistribution, score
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

    def first_layer(self, obs: Observation, nets: slice = slice(None)) -> tuple[torch.Tensor, ...]:
        """The first layers before their ``tanh``, ``(B, hidden)`` each: the actor's, then the critic's (those of
        ``input[nets]``)."""
        table = self.input[nets]
        if not isinstance(obs, SparseObs):
            return tuple(torch.addmm(t[-1], obs, t[:-1]) for t in table)
        index, weight = obs.index, obs.weight
        rows = index.shape[0]
        # Every bag also takes the bias row, with weight 1.
        index = torch.cat([index, index.new_full((rows, 1), self.obs_dim)], dim=1)
        weight = torch.cat([weight, weight.new_ones((rows, 1))], dim=1)
        keep = weight != 0 if torch.is_grad_enabled() else None
        if keep is not None and int(keep.sum()) <= ZERO_DROP * keep.numel():
            # Many zero weights (a block's second cell at an integer position; all of them with integer speeds):
            # they add nothing to the sum, so leave them out of the sort and the gathers of the backward pass. The
            # sum of the others is the same, bit for bit. (Without gradients the selection costs more than it saves.)
            offsets = index.new_zeros(rows + 1)
            torch.cumsum(keep.sum(dim=1), dim=0, out=offsets[1:])
            return WeightedGather.apply(table, index[keep], offsets, weight[keep])
        width = index.shape[1]
        offsets = torch.arange(0, rows * width + 1, width, dtype=index.dtype, device=index.device)
        return WeightedGather.apply(table, index.reshape(-1), offsets, weight.reshape(-1))

    def forward(self, obs: Observation, actor: bool = True, critic: bool = True) -> tuple[Any, Any]:
        """The actor's raw outputs ``(B, n·(speed outputs + m))`` and the critic's values ``(B,)`` (``None`` for a
        network not asked for)."""
        if not (actor and critic):
            (first,) = self.first_layer(obs, slice(0, 1) if actor else slice(1, 2))
            return (_rest(self.actor, first), None) if actor else (None, _rest(self.critic, first).squeeze(-1))
        actor_first, critic_first = self.first_layer(obs)
        return _rest(self.actor, actor_first), _rest(self.critic, critic_first).squeeze(-1)

    def load_state_dict(self, state_dict: Any, strict: bool = True, assign: bool = False) -> Any:
        """Also reads the earlier layout, in which ``actor.0`` and ``critic.0`` were separate layers."""
        return super().load_state_dict(upgrade_state_dict(state_dict), strict=strict, assign=assign)

    # ------------------------------------------------------------------ policy and value

    def distribution(self, obs: Observation) -> TeamDistribution:
        return self._distribution(self(obs, critic=False)[0])

    def _heads(self, out: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """The actor's outputs as the heads' parameters: the speed's (H-PPO: the Beta's α and β ``(B, n, 2)``;
        D-PPO: logits ``(B, n, levels)``) and the guard's logits ``(B, n, m)``."""
        split = self.n * self.speed_outputs
        speed = out[:, :split].reshape(-1, self.n, self.speed_outputs)
        if self.continuous:
            speed = 1.0 + nn.functional.softplus(speed)  # α, β > 1: a unimodal Beta
        return speed, out[:, split:].reshape(-1, self.n, self.m)

    def _distribution(self, out: torch.Tensor) -> TeamDistribution:
        speed, guard = self._heads(out)
        head = Beta(speed[..., 0], speed[..., 1]) if self.continuous else Categorical(logits=speed)
        return TeamDistribution(head, Categorical(logits=guard), self.speed_span)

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

    def evaluate_actions(self, obs: Observation, action: TeamAction) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """``(log_prob, entropy, value)`` of given actions, as :meth:`get_action_and_value` gives them, in fewer
        operations (:func:`~covermove.learning.distributions.score`): the PPO update's forward pass."""
        out, value = self(obs)
        log_prob, entropy = score(*self._heads(out), action, self.continuous, self.speed_span)
        return log_prob, entropy, value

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


ZERO_DROP = 0.75
"""The gather leaves zero weights out when at most this fraction of its entries is non-zero (measured on M2: D-PPO,
half of them zero, gains; H-PPO, about a tenth, loses to the cost of the selection)."""


def _rest(net: nn.Sequential, first: torch.Tensor) -> torch.Tensor:
    """``net`` after its first layer, from that layer's output ``first`` (before its tanh). The tanh are taken in
    place: every one follows a layer whose output serves nothing else (the same numbers, fewer fresh buffers)."""
    x = first.tanh_()
    for layer in net[2:]:
        x = x.tanh_() if isinstance(layer, nn.Tanh) else layer(x)
    return x


class WeightedGather(torch.autograd.Function):
    """``out_t[b] = Σ_{e ∈ bag b} weight[e]·table[t, index[e]]`` for each table ``t`` (bags delimited by ``offsets``,
    ``(B + 1,)``), one output per table: ``embedding_bag(mode="sum", per_sample_weights=…)`` of every table. The
    gradient of a table is another such gather: the entries sorted by row (stably, once for all tables), then each
    row's weighted sum of the output gradients of its bags — the same sum, in the same order, as ``embedding_bag``'s
    own backward, without its scatter into zeros."""

    @staticmethod
    def forward(  # type: ignore[override]
        ctx: Any, table: torch.Tensor, index: torch.Tensor, offsets: torch.Tensor, weight: torch.Tensor
    ) -> tuple[torch.Tensor, ...]:
        ctx.save_for_backward(index, offsets, weight)
        ctx.rows = table.shape[1]
        return tuple(_bags(index, t, offsets, weight) for t in table)

    @staticmethod
    def backward(ctx: Any, *grads: torch.Tensor) -> tuple[torch.Tensor | None, None, None, None]:  # type: ignore[override]
        if not ctx.needs_input_grad[0]:
            return None, None, None, None
        index, offsets, weight = ctx.saved_tensors
        _, order = torch.sort(index.int(), stable=True)  # 32-bit keys sort twice as fast
        bags = torch.repeat_interleave(torch.arange(len(offsets) - 1, device=index.device), offsets.diff())[order]
        per_row = index.new_zeros(ctx.rows + 1)
        torch.cumsum(torch.bincount(index, minlength=ctx.rows), dim=0, out=per_row[1:])
        weight = weight[order]
        table = [_bags(bags, g.contiguous(), per_row, weight) for g in grads]
        return torch.stack(table), None, None, None


def _bags(index: torch.Tensor, table: torch.Tensor, offsets: torch.Tensor, weight: torch.Tensor) -> torch.Tensor:
    return F.embedding_bag(index, table, offsets, mode="sum", per_sample_weights=weight, include_last_offset=True)


def stack_first_layers(
    actor_weight: torch.Tensor, actor_bias: torch.Tensor, critic_weight: torch.Tensor, critic_bias: torch.Tensor
) -> torch.Tensor:
    """Two ``nn.Linear`` first layers (weights ``(hidden, obs_dim)``) in :attr:`Agent.input`'s layout,
    ``(2, obs_dim + 1, hidden)``. Adam's moments stack the same way (they are elementwise)."""
    return torch.stack(
        [
            torch.cat([weight.t(), bias[None]])
            for weight, bias in ((actor_weight, actor_bias), (critic_weight, critic_bias))
        ]
    )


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
