"""The PPO update, readable top to bottom (CleanRL's shape): minibatch epochs over one roll-out.

A roll-out is a list of :class:`GroupBatch` — one per team size, since the shared policy trains on several at once.
Each minibatch takes the same share of every group. The ratio is that of the team's joint action (the centralised
learners: one unit per world) or of each robot's own action (the shared policy: one unit per robot, MAPPO's form);
either way only the robots that were still on the route count, since a finished robot's action is ignored by the
environment (docs/model.md §2.4).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np
import torch
from torch import nn

from covermove.learning.agent import TeamAgent
from covermove.learning.config import TrainConfig
from covermove.learning.distributions import Action

if TYPE_CHECKING:
    from covermove.learning.imitation import ImitationBatch


@dataclass
class GroupBatch:
    """One roll-out of the worlds of one team size, flattened to the steps that count (reset-only steps dropped)."""

    obs: Any  # N rows of the network's input (the agent's observation of the positions at the step)
    action: Action  # (N, n) the stored samples, in the network's slot order
    speed_log_prob: torch.Tensor  # (N, n) under the policy that acted
    guard_log_prob: torch.Tensor  # (N, n)
    acting: torch.Tensor  # (N, n) bool: the robot was still on the route (its action counted)
    value: torch.Tensor  # (N,) or (N, n)
    advantage: torch.Tensor  # like value
    ret: torch.Tensor  # like value
    robots: np.ndarray | None = None  # (N, n) the states' positions, for a teacher to label
    adversaries: np.ndarray | None = None  # (N, m)

    def __len__(self) -> int:
        return len(self.value)

    def rows(self, index: torch.Tensor) -> GroupBatch:
        return GroupBatch(
            self.obs[index], self.action[index], self.speed_log_prob[index], self.guard_log_prob[index],
            self.acting[index], self.value[index], self.advantage[index], self.ret[index],
        )  # fmt: skip


def update(
    agent: TeamAgent,
    optimizer: torch.optim.Optimizer,
    groups: list[GroupBatch],
    config: TrainConfig,
    entropy_coef: float,
    generator: torch.Generator,
    imitation: list[ImitationBatch] | None = None,
    imitation_coef: float = 0.0,
    ppo_coef: float = 1.0,
    normalize: Any = None,
    epochs: int | None = None,
    rollout_epochs: int | None = None,
) -> dict[str, float]:
    """PPO's clipped surrogate, clipped value loss and entropy bonus over ``config.epochs`` passes; with a teacher
    (``imitation``: one labelled batch per team size, :mod:`covermove.learning.imitation`), each minibatch adds
    ``imitation_coef`` times the imitation loss of its share of them and the critic's error to the teacher's
    returns, and the surrogate and the entropy bonus are weighed by ``ppo_coef`` (0: imitation alone). ``epochs``:
    the passes, if not ``config.epochs``; ``rollout_epochs``: the roll-out's terms join only the first this many of
    them, the others fit the labelled batches alone (``None``: every pass).

    Returns the mean losses, the approximate KL and clip fraction, and the KL of each head (speed, guard) between
    the policy before and after the update, so that a head that misbehaves shows.
    """
    stats: dict[str, list[float]] = {k: [] for k in ("policy", "value", "entropy", "kl", "clip")}
    taught: dict[str, list[float]] = {"imitation_loss": [], "teacher_agreement": []}
    imitation = [b for b in imitation or () if len(b)]
    for epoch in range(config.epochs if epochs is None else epochs):
        rollout = rollout_epochs is None or epoch < rollout_epochs
        if not rollout and not imitation:
            break
        orders = [torch.randperm(len(g), generator=generator) for g in groups] if rollout else []
        lessons = [torch.randperm(len(b), generator=generator) for b in imitation]
        for k in range(config.minibatches):
            if not rollout:  # the labelled batches alone
                loss = _imitation_terms(agent, imitation, lessons, k, config, imitation_coef, normalize, taught)
                if loss is not None:
                    _descend(agent, optimizer, loss, config.max_grad_norm)
                continue
            parts = []
            for group, order in zip(groups, orders, strict=True):
                size = len(group)
                index = order[k * size // config.minibatches : (k + 1) * size // config.minibatches]
                if index.numel():
                    parts.append(_terms(agent, group.rows(index), config.clip_coef if config.clip_value else None))
            if not parts:
                continue
            ratio, log_ratio, advantage, weight, entropy, value_loss = (torch.cat(x) for x in zip(*parts, strict=True))
            total = weight.sum()
            if config.normalize_advantages and total > 1:
                mean = (advantage * weight).sum() / total
                std = (((advantage - mean) ** 2 * weight).sum() / (total - 1)).sqrt()
                advantage = (advantage - mean) / (std + 1e-8)
            surrogate = torch.max(
                -advantage * ratio, -advantage * ratio.clamp(1 - config.clip_coef, 1 + config.clip_coef)
            )
            policy_loss = (surrogate * weight).sum() / total
            entropy_mean = entropy.mean()  # per team: the sum over its robots still on the route
            value_mean = value_loss.mean()
            if ppo_coef == 1.0:  # PPO alone, or with a teacher's term after it (the terms in the order they had)
                loss = policy_loss + config.value_coef * value_mean - entropy_coef * entropy_mean
            else:
                loss = ppo_coef * (policy_loss - entropy_coef * entropy_mean) + config.value_coef * value_mean
            loss = _imitation_terms(agent, imitation, lessons, k, config, imitation_coef, normalize, taught, loss)
            _descend(agent, optimizer, loss, config.max_grad_norm)

            with torch.no_grad():
                stats["policy"].append(policy_loss.item())
                stats["value"].append(value_mean.item())
                stats["entropy"].append(entropy_mean.item())
                stats["kl"].append((((ratio - 1) - log_ratio) * weight).sum().item() / total.item())
                stats["clip"].append(
                    (((ratio - 1).abs() > config.clip_coef).float() * weight).sum().item() / total.item()
                )
    result = {k: float(np.mean(v)) if v else 0.0 for k, v in stats.items()}
    result["kl_speed"], result["kl_guard"] = _head_kl(agent, groups)
    result.update({k: float(np.mean(v)) for k, v in taught.items() if v})
    return result


def _descend(agent: TeamAgent, optimizer: torch.optim.Optimizer, loss: torch.Tensor, max_grad_norm: float) -> None:
    """One gradient step on ``loss``, the gradient's norm clipped to ``max_grad_norm``."""
    optimizer.zero_grad()
    loss.backward()
    nn.utils.clip_grad_norm_(agent.parameters(), max_grad_norm)
    optimizer.step()


def _imitation_terms(
    agent: TeamAgent,
    imitation: list[ImitationBatch],
    lessons: list[torch.Tensor],
    k: int,
    config: TrainConfig,
    imitation_coef: float,
    normalize: Any,
    taught: dict[str, list[float]],
    loss: torch.Tensor | None = None,
) -> torch.Tensor | None:
    """``loss`` plus minibatch ``k``'s share of every labelled batch: ``imitation_coef`` times its imitation loss and
    the critic's error to the teacher's returns (``None`` if ``loss`` is and no batch has rows in it); the batches'
    facts are appended to ``taught``."""
    from covermove.learning.imitation import loss as imitation_loss

    for data, order in zip(imitation, lessons, strict=True):
        size = len(data)
        index = order[k * size // config.minibatches : (k + 1) * size // config.minibatches]
        if not index.numel():
            continue
        copied, critic, facts = imitation_loss(agent, data.rows(index), normalize)
        loss = imitation_coef * copied if loss is None else loss + imitation_coef * copied
        if critic is not None:
            loss = loss + config.value_coef * critic
        for key, value in facts.items():
            taught[key].append(value)
    return loss


def _terms(agent: TeamAgent, batch: GroupBatch, value_clip: float | None) -> tuple[torch.Tensor, ...]:
    """Per unit (a world, or a robot): the ratio, its log, the advantage and the unit's weight (1, or 0 for a robot
    that had finished); per world the team's entropy; and the value loss per value unit (clipped around the old
    value by ``value_clip``, as PPO does, unless it is ``None``)."""
    log_prob, entropy, value = agent.evaluate_actions(batch.obs, batch.action)
    acting = batch.acting.to(log_prob.dtype)
    old = batch.speed_log_prob + batch.guard_log_prob
    # The entropy bonus is the team's, the sum over its robots still on the route, whatever the ratio's unit: the
    # shared policy is then regularised as much as the centralised learners are.
    entropy = (entropy * acting).sum(-1)
    if agent.joint_ratio:  # the team's joint action: one unit per world
        log_ratio = ((log_prob - old) * acting).sum(-1)
        advantage = batch.advantage
        weight = torch.ones_like(log_ratio)
    else:  # each robot's own action, weighted out once it has finished
        log_ratio = (log_prob - old) * acting
        advantage = batch.advantage if agent.value_per_robot else batch.advantage.unsqueeze(-1).expand_as(log_ratio)
        weight = acting
    ret, old_value = batch.ret, batch.value
    value_loss = 0.5 * (value - ret) ** 2
    if value_clip is not None:
        clipped = old_value + (value - old_value).clamp(-value_clip, value_clip)
        value_loss = torch.max(value_loss, 0.5 * (clipped - ret) ** 2)
    return log_ratio.exp().reshape(-1), log_ratio.reshape(-1), advantage.reshape(-1), weight.reshape(-1), \
        entropy.reshape(-1), value_loss.reshape(-1)  # fmt: skip


@torch.no_grad()
def _head_kl(agent: TeamAgent, groups: list[GroupBatch]) -> tuple[float, float]:
    """``E_old[log π_old − log π_new]`` of each head over the robots that acted."""
    totals, count = np.zeros(2), 0.0
    for group in groups:
        dist, _ = agent(group.obs, critic=False)
        speed, guard = dist.head_log_probs(group.action)
        acting = group.acting.float()
        totals += [
            ((group.speed_log_prob - speed) * acting).sum().item(),
            ((group.guard_log_prob - guard) * acting).sum().item(),
        ]
        count += acting.sum().item()
    return tuple(float(t / max(count, 1.0)) for t in totals)  # type: ignore[return-value]
