"""The PPO update, readable top to bottom (CleanRL's shape): minibatch epochs over one roll-out."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch
from torch import nn

from covermove.learning.agent import Agent
from covermove.learning.config import TrainConfig
from covermove.learning.distributions import TeamAction
from covermove.learning.team import Observation


@dataclass
class Batch:
    """One roll-out flattened to the steps that count (reset-only steps dropped)."""

    obs: Observation  # (N, obs_dim) dense, or N rows of a SparseObs
    speed: torch.Tensor  # (N, n) the stored samples
    guard: torch.Tensor  # (N, n)
    log_prob: torch.Tensor  # (N,) under the policy that acted
    value: torch.Tensor  # (N,)
    advantage: torch.Tensor  # (N,)
    ret: torch.Tensor  # (N,)
    head_log_probs: tuple[torch.Tensor, torch.Tensor] | None = None
    """(speed, guard) log-probabilities ``(N,)`` each under the policy that acted (their sum is ``log_prob``);
    ``None``: recomputed by :func:`update` for its per-head KL."""

    def __len__(self) -> int:
        return len(self.obs)


def update(
    agent: Agent,
    optimizer: torch.optim.Optimizer,
    batch: Batch,
    config: TrainConfig,
    entropy_coef: float,
    generator: torch.Generator,
) -> dict[str, float]:
    """PPO's clipped surrogate, clipped value loss and entropy bonus over ``config.epochs`` passes.

    Returns the mean losses, the approximate KL and clip fraction, and the KL of each head (speed, guard)
    between the policy before and after the update, so that a head that misbehaves shows.
    """
    size = len(batch)
    minibatch = max(1, size // config.minibatches)
    stats: dict[str, list[float]] = {k: [] for k in ("policy", "value", "entropy", "kl", "clip")}
    before = batch.head_log_probs if batch.head_log_probs is not None else _head_log_probs(agent, batch)
    for _ in range(config.epochs):
        order = torch.randperm(size, generator=generator)
        for start in range(0, size - minibatch + 1, minibatch):
            idx = order[start : start + minibatch]
            action = TeamAction(batch.speed[idx], batch.guard[idx])
            log_prob, entropy, value = agent.evaluate_actions(batch.obs[idx], action)
            log_ratio = log_prob - batch.log_prob[idx]
            ratio = log_ratio.exp()
            advantage = batch.advantage[idx]
            if config.normalize_advantages and len(idx) > 1:
                advantage = (advantage - advantage.mean()) / (advantage.std() + 1e-8)

            policy_loss = torch.max(
                -advantage * ratio, -advantage * ratio.clamp(1 - config.clip_coef, 1 + config.clip_coef)
            ).mean()
            if config.clip_value:
                old = batch.value[idx]
                clipped = old + (value - old).clamp(-config.clip_coef, config.clip_coef)
                value_loss = 0.5 * torch.max((value - batch.ret[idx]) ** 2, (clipped - batch.ret[idx]) ** 2).mean()
            else:
                value_loss = 0.5 * ((value - batch.ret[idx]) ** 2).mean()
            entropy_mean = entropy.mean()
            loss = policy_loss + config.value_coef * value_loss - entropy_coef * entropy_mean

            optimizer.zero_grad()
            loss.backward()
            nn.utils.clip_grad_norm_(agent.parameters(), config.max_grad_norm)
            optimizer.step()

            with torch.no_grad():
                stats["policy"].append(policy_loss.item())
                stats["value"].append(value_loss.item())
                stats["entropy"].append(entropy_mean.item())
                stats["kl"].append(((ratio - 1) - log_ratio).mean().item())
                stats["clip"].append(((ratio - 1).abs() > config.clip_coef).float().mean().item())
    after = _head_log_probs(agent, batch)
    result = {k: float(np.mean(v)) for k, v in stats.items()}
    result["kl_speed"] = float((before[0] - after[0]).mean())  # E_old[log π_old − log π_new], per head
    result["kl_guard"] = float((before[1] - after[1]).mean())
    return result


@torch.no_grad()
def _head_log_probs(agent: Agent, batch: Batch) -> tuple[torch.Tensor, torch.Tensor]:
    return agent.distribution(batch.obs).head_log_probs(TeamAction(batch.speed, batch.guard))
