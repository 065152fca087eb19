"""A batched TorchRL environment of the route: many worlds per call, one agent group ``"robot"`` (BenchMARL-ready).

:class:`RouteTorchEnv` steps ``num_envs`` worlds at once through the native
:class:`~covermove.envs.route.RouteVectorEnv` (one batched cost-model call, docs/model.md §1), with the key layout of
TorchRL's batched multi-agent environments (``VmasEnv``) and the per-agent done keys and ``mask`` of its
``PettingZooWrapper``. :class:`IndependentCategoricals` is the per-robot distribution of ``action_mode="discrete"``.

TorchRL is optional (``pip install 'covermove[torchrl]'``); ``import covermove`` does not import this module.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

try:
    import torch
    from tensordict import TensorDict, TensorDictBase
    from torch import distributions as D
    from torchrl.data import Bounded, Categorical, Composite, MultiCategorical, Unbounded
    from torchrl.envs import EnvBase, Transform
except ImportError as error:  # pragma: no cover - exercised only without TorchRL
    raise ImportError("covermove.envs.torchrl needs TorchRL: pip install 'covermove[torchrl]'") from error

import numpy as np

from covermove.envs.parallel import AgentView
from covermove.envs.route import RouteVectorEnv, ScenarioLike
from covermove.errors import CovermoveError
from covermove.route import cost
from covermove.route.shaping import shaped_reward

GROUP = "robot"


class RouteTorchEnv(EnvBase):
    """``num_envs`` worlds of the route as one TorchRL environment with batch size ``(num_envs,)``.

    ## Observation

    - ``("robot", "observation")`` ``(B, n, size)``: what each robot observes, the view of
      :class:`~covermove.envs.parallel.RouteParallelEnv` (by default its own code, its teammates', the adversaries',
      then its one-hot robot index; see :class:`~covermove.envs.parallel.AgentView`).
    - ``("robot", "mask")`` ``(B, n)`` bool: the robots that have not reached ``L``, whose actions count on the next
      step. A finished robot's action is ignored (not even checked); it follows the finished-robot rule of
      docs/model.md §2.
    - ``("robot", "position")`` ``(B, n, 1)``: each robot's position on ``[0, L]`` (what :class:`RouteShaping`
      reads; not meant as a policy input).
    - ``"state"`` ``(B, (n+m)·c)``: the centralised observation of ``RouteEnv``, for centralised critics.

    ## Action

    ``("robot", "action")``: ``action_mode="discrete"`` a ``MultiCategorical`` ``(B, n, 2)``, a speed index
    ``0..vmax`` and a guard target ``0..m−1`` per robot (the ``MultiDiscrete([vmax+1, m])`` of PettingZoo; sample it
    with :class:`IndependentCategoricals`); ``"hybrid"`` a ``Composite`` of ``"speed"`` ``(B, n, 1)`` in
    ``[0, vmax]`` and ``"guard"`` ``(B, n)``. Guard ``-1`` (none) is accepted too; anything else outside the spec,
    in a live robot's action, is a :class:`~covermove.errors.CovermoveError`.

    ## Reward

    ``("robot", "reward")`` ``(B, n, 1)``: the team reward ``−cost`` of the step (docs/model.md §1), the same for
    every robot.

    ## Episode end

    A world's episode ends when every robot is at ``L`` (terminated) or after ``max_steps`` steps (truncated): the
    root ``"done"``, ``"terminated"`` and ``"truncated"`` ``(B, 1)``. ``("robot", "done" | "terminated" |
    "truncated")`` ``(B, n, 1)`` repeat the world's for every robot: a robot's actions matter to the team until
    the world's episode ends (its arrival changes the guards and the time penalty of the rest), so its return runs
    to the world's end; ``mask`` says which robots still act. Ended worlds are reset through ``_reset`` with a
    ``"_reset"`` mask ``(B, 1)``, as TorchRL's collectors and ``rollout`` do; stepping an ended world is an error.

    ## Arguments

    ```python
    RouteTorchEnv(scenario="M2", num_envs=64, n_robots=None, action_mode="discrete", encoding="weighted_hot",
                  adversary_positions=None, agent_view="own_first", robot_index=True, max_episode_steps=None,
                  device="cpu")
    ```

    - ``scenario``, ``n_robots``, ``action_mode``, ``encoding``, ``adversary_positions``: as in
      :class:`~covermove.envs.route.RouteEnv`; ``agent_view``, ``robot_index``: as in
      :class:`~covermove.envs.parallel.RouteParallelEnv`.
    - ``num_envs``: the number of worlds ``B``; ``max_episode_steps``: a shorter horizon than the scenario's.
    - ``device``: where the tensors live (the worlds are stepped on the CPU, in NumPy).

    Adversary positions are drawn per world at every reset, from the seed of :meth:`set_seed` (0 until it is
    called).
    """

    batch_locked = True

    def __init__(
        self,
        scenario: ScenarioLike = "M2",
        num_envs: int = 64,
        n_robots: int | None = None,
        action_mode: str = "discrete",
        encoding: str = "weighted_hot",
        adversary_positions: Sequence[float] | None = None,
        agent_view: str = "own_first",
        robot_index: bool = True,
        max_episode_steps: int | None = None,
        device: str | torch.device = "cpu",
    ) -> None:
        extra = {} if max_episode_steps is None else {"max_episode_steps": max_episode_steps}
        self.worlds = RouteVectorEnv(num_envs, scenario, n_robots, action_mode, encoding, adversary_positions, **extra)
        self.core, self.scenario = self.worlds.core, self.worlds.scenario
        self.view = AgentView(self.core, agent_view, robot_index)
        try:
            device = torch.device(device)
        except (TypeError, RuntimeError):
            raise CovermoveError(f"unknown device {device!r}") from None
        super().__init__(device=device, batch_size=torch.Size([self.worlds.num_envs]))
        self.n_agents = self.core.n
        self.group_map = {GROUP: [f"robot_{i}" for i in range(self.n_agents)]}
        self._make_specs()
        self.worlds.reset(seed=0)

    # ------------------------------------------------------------------ specs

    def _make_specs(self) -> None:
        b, n, m, core = self.batch_size[0], self.core.n, self.core.m, self.core
        group, device = (b, n), self.device
        if core.action_mode == "discrete":
            speeds = int(self.scenario.max_speed) - core.speed_offset + 1
            action: Any = MultiCategorical(nvec=[speeds, m], shape=(*group, 2), dtype=torch.int64, device=device)
        else:
            speed = Bounded(self.scenario.min_speed, self.scenario.max_speed, shape=(*group, 1), dtype=torch.float32)
            guard = Categorical(m, shape=group, dtype=torch.int64)
            action = Composite(speed=speed, guard=guard, shape=group, device=device)
        self.action_spec = Composite({GROUP: Composite(action=action, shape=group)}, shape=(b,), device=device)
        observation = Bounded(0.0, 1.0, shape=(*group, self.view.size), dtype=torch.float32, device=device)
        mask = Categorical(2, shape=group, dtype=torch.bool, device=device)
        position = Bounded(0.0, self.core.length, shape=(*group, 1), dtype=torch.float32, device=device)
        state = Bounded(0.0, 1.0, shape=(b, self.view.team_size), dtype=torch.float32, device=device)
        self.observation_spec = Composite(
            {GROUP: Composite(observation=observation, mask=mask, position=position, shape=group), "state": state},
            shape=(b,),
            device=device,
        )
        reward = Unbounded(shape=(*group, 1), dtype=torch.float32, device=device)
        self.reward_spec = Composite({GROUP: Composite(reward=reward, shape=group)}, shape=(b,), device=device)
        flags = ("done", "terminated", "truncated")
        world = {key: Categorical(2, shape=(b, 1), dtype=torch.bool, device=device) for key in flags}
        robots = Composite({key: Categorical(2, shape=(*group, 1), dtype=torch.bool) for key in flags}, shape=group)
        self.done_spec = Composite({**world, GROUP: robots}, shape=(b,), device=device)

    # ------------------------------------------------------------------ EnvBase

    def _set_seed(self, seed: int | None) -> None:
        self.worlds.np_random = np.random.default_rng(seed)

    def _reset(self, tensordict: TensorDictBase | None = None, **kwargs: Any) -> TensorDictBase:
        reset = None if tensordict is None else tensordict.get("_reset", None)
        if reset is None:
            team, _ = self.worlds.reset()
        else:
            rows = reset.reshape(self.batch_size[0], -1).any(-1).cpu().numpy()
            if rows.any():
                self.worlds.reset(options={"reset_mask": rows})
            team = self.core.encode(self.worlds.robot_positions, self.worlds.adversary_positions)
        no = np.zeros(self.batch_size[0], dtype=bool)
        return self._output(team, None, no, no)

    def _step(self, tensordict: TensorDictBase) -> TensorDictBase:
        ended = self.worlds.autoreset_mask
        if ended.any():
            rows = ", ".join(str(i) for i in np.flatnonzero(ended)[:5])
            raise CovermoveError(f"world(s) {rows} ended: reset them before stepping (TorchRL's collectors do)")
        team, reward, terminated, truncated, _ = self.worlds.step(self._team_action(tensordict))
        return self._output(team, reward, terminated, truncated)

    # ------------------------------------------------------------------ helpers

    def _team_action(self, tensordict: TensorDictBase) -> Any:
        """The robots' actions as the team action of ``RouteVectorEnv``; finished robots' entries are ignored."""
        b, n, m = self.batch_size[0], self.core.n, self.core.m
        live = self.worlds.robot_positions < self.core.length
        action = tensordict.get((GROUP, "action"), None)
        if action is None:
            raise CovermoveError("no ('robot', 'action') in the input")
        if self.core.action_mode == "discrete":
            pair = _array(action, (b, n, 2), "('robot', 'action')")
            if not np.all(pair == np.round(pair)):
                raise CovermoveError("('robot', 'action') must be integers: a speed index and a guard per robot")
            pair = np.where(live[..., None], pair, 0).astype(np.int64)
            speeds = int(self.scenario.max_speed) - self.core.speed_offset + 1
            if np.any(pair[..., 0] < 0) or np.any(pair[..., 0] >= speeds):
                raise CovermoveError(f"a speed index must lie in 0..{speeds - 1}")
            _check_guards(pair[..., 1], m)
            return np.concatenate([pair[..., 0], pair[..., 1]], axis=-1)
        if not isinstance(action, TensorDictBase):
            raise CovermoveError("a hybrid ('robot', 'action') holds 'speed' and 'guard'")
        speed = _array(action.get("speed", None), (b, n, 1), "('robot', 'action', 'speed')")[..., 0]
        guard = _array(action.get("guard", None), (b, n), "('robot', 'action', 'guard')")
        speed, guard = np.where(live, speed, 0.0), np.where(live, guard, cost.NO_GUARD)
        if not np.all(np.isfinite(speed)):
            raise CovermoveError("speeds must be finite")
        if not np.all(guard == np.round(guard)):
            raise CovermoveError("guards must be integers")
        guard = guard.astype(np.int64)
        _check_guards(guard, m)
        return {"speed": speed, "guard": guard}

    def _output(
        self, team: np.ndarray, reward: np.ndarray | None, terminated: np.ndarray, truncated: np.ndarray
    ) -> TensorDictBase:
        b, n = self.batch_size[0], self.core.n
        world = {
            "done": torch.from_numpy((terminated | truncated)[:, None]),
            "terminated": torch.from_numpy(terminated[:, None].copy()),
            "truncated": torch.from_numpy(truncated[:, None].copy()),
        }
        positions = self.worlds.robot_positions
        robots: dict[str, torch.Tensor] = {
            "observation": torch.from_numpy(self.view(team)),
            "mask": torch.from_numpy(positions < self.core.length),
            "position": torch.from_numpy(positions.astype(np.float32)[..., None]),
        }
        robots.update({key: value[:, None].expand(b, n, 1).contiguous() for key, value in world.items()})
        if reward is not None:
            robots["reward"] = torch.from_numpy(reward.astype(np.float32))[:, None, None].expand(b, n, 1).contiguous()
        out = TensorDict(
            {GROUP: TensorDict(robots, batch_size=(b, n)), "state": torch.from_numpy(team), **world},
            batch_size=(b,),
        )
        return out if self.device.type == "cpu" else out.to(self.device)

    @property
    def robot_positions(self) -> np.ndarray:
        """The robots' positions ``(B, n)`` (a copy)."""
        return self.worlds.robot_positions

    @property
    def adversary_positions(self) -> np.ndarray:
        """The adversaries' positions ``(B, m)`` (a copy)."""
        return self.worlds.adversary_positions


def _array(value: Any, shape: tuple[int, ...], what: str) -> np.ndarray:
    if value is None:
        raise CovermoveError(f"no {what} in the input")
    array = value.detach().cpu().numpy() if isinstance(value, torch.Tensor) else np.asarray(value)
    if array.shape != shape or array.dtype.kind not in "biuf":
        raise CovermoveError(f"{what} must be numbers of shape {shape}, got shape {array.shape}")
    return array


def _check_guards(guard: np.ndarray, m: int) -> None:
    if np.any(guard < cost.NO_GUARD) or np.any(guard >= m):
        raise CovermoveError(f"a guard must be an integer in -1..{m - 1}")


class IndependentCategoricals(D.Distribution):
    """Independent categorical heads, one per entry of an integer action: logits ``(..., sum(nvec))`` -> samples
    ``(..., len(nvec))``; the log-probability and entropy are the heads' summed.

    The distribution of a robot's ``MultiDiscrete([vmax+1, m])`` action (speed index, guard) for
    ``ProbabilisticActor(..., distribution_class=IndependentCategoricals, distribution_kwargs={"nvec": [vmax+1, m]})``,
    on :class:`RouteTorchEnv` as on ``PettingZooWrapper(covermove.parallel_env(..., action_mode="discrete"))``.
    """

    arg_constraints: dict[str, Any] = {}  # noqa: RUF012 - torch's attribute, read only

    def __init__(self, logits: torch.Tensor, nvec: Sequence[int]) -> None:
        self.nvec = [int(k) for k in nvec]
        if logits.shape[-1] != sum(self.nvec):
            raise CovermoveError(f"logits: expected {sum(self.nvec)} values in the last axis, got {logits.shape[-1]}")
        self.heads = [D.Categorical(logits=part) for part in logits.split(self.nvec, dim=-1)]
        super().__init__(logits.shape[:-1], torch.Size([len(self.nvec)]), validate_args=False)

    def sample(self, sample_shape: torch.Size | Sequence[int] = ()) -> torch.Tensor:
        return torch.stack([head.sample(torch.Size(sample_shape)) for head in self.heads], dim=-1)

    def log_prob(self, value: torch.Tensor) -> torch.Tensor:
        return sum(head.log_prob(value[..., k]) for k, head in enumerate(self.heads))  # type: ignore[return-value]

    def entropy(self) -> torch.Tensor:
        return sum(head.entropy() for head in self.heads)  # type: ignore[return-value]

    @property
    def mode(self) -> torch.Tensor:
        return torch.stack([head.logits.argmax(-1) for head in self.heads], dim=-1)

    @property
    def deterministic_sample(self) -> torch.Tensor:
        return self.mode


class RouteShaping(Transform):
    """The paper's reshaped training reward (docs/model.md §6.2) as a TorchRL transform of :class:`RouteTorchEnv`.

    ``("robot", "reward")`` becomes ``scale·(−cost + q·1(every robot at L) + c·Σ_i(γ·s'_i − s_i))``
    (:func:`covermove.route.shaping.shaped_reward`). On the plain reward a learner may learn to halt: standing
    still at 0 for ``max_steps`` costs less than the best crossing of M2 and M3 (docs/model.md §2.7). The
    shaping is potential-based, so it leaves the optimal policy unchanged. Train on
    ``TransformedEnv(env, RouteShaping())`` and evaluate on the plain environment: reported costs are the true
    team cost.
    """

    def __init__(
        self, gamma: float = 0.995, terminal_reward: float = 10.0, progress_coef: float = 0.2, scale: float = 0.05
    ) -> None:
        super().__init__(in_keys=[], out_keys=[])
        self.gamma, self.terminal_reward, self.progress_coef, self.scale = gamma, terminal_reward, progress_coef, scale

    def _step(self, tensordict: TensorDictBase, next_tensordict: TensorDictBase) -> TensorDictBase:
        reward = next_tensordict.get((GROUP, "reward"))
        before = tensordict.get((GROUP, "position"))[..., 0].cpu().numpy()
        after = next_tensordict.get((GROUP, "position"))[..., 0].cpu().numpy()
        terminated = next_tensordict.get("terminated")[..., 0].cpu().numpy()
        team_cost = -reward[..., 0, 0].cpu().numpy()
        shaped = shaped_reward(
            team_cost, before, after, terminated, self.gamma, self.terminal_reward, self.progress_coef, self.scale
        )
        shaped = torch.as_tensor(shaped, dtype=reward.dtype, device=reward.device)
        next_tensordict.set((GROUP, "reward"), shaped[..., None, None].expand_as(reward).contiguous())
        return next_tensordict


def torchrl_env(scenario: ScenarioLike = "M2", num_envs: int = 64, **kwargs: Any) -> RouteTorchEnv:
    """The batched TorchRL environment of the route (see :class:`RouteTorchEnv` for the keyword arguments)."""
    return RouteTorchEnv(scenario, num_envs, **kwargs)
