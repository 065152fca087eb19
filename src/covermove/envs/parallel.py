"""PettingZoo parallel environment of the route: one agent per robot, a shared team reward."""

from __future__ import annotations

import copy
from collections.abc import Sequence
from typing import Any, ClassVar

import numpy as np
from gymnasium import spaces
from gymnasium.utils import seeding
from pettingzoo import ParallelEnv

from covermove.envs.route import RENDER_FPS, RENDER_MODES, RouteCore, ScenarioLike, check_options
from covermove.errors import CovermoveError
from covermove.route import cost

AGENT_VIEWS = ("own_first", "team")


class AgentView:
    """Each robot's observation, built from the team's (centralised) observation: ``(..., n+m)`` codes ``c``
    values wide -> ``(..., n, size)``, one row per robot (see :class:`RouteParallelEnv`, Observation).

    ``"own_first"``: robot ``i``'s row holds its own code, its teammates' in index order, then the adversaries';
    ``"team"``: every row holds the team's observation as it is. ``robot_index`` appends the one-hot index
    ``e_i``. The multi-agent environments (PettingZoo, TorchRL's batched ``RouteTorchEnv``) share it.
    """

    def __init__(self, core: RouteCore, agent_view: str = "own_first", robot_index: bool = True) -> None:
        if agent_view not in AGENT_VIEWS:
            raise CovermoveError(f"unknown agent_view {agent_view!r}: expected one of {', '.join(AGENT_VIEWS)}")
        if not isinstance(robot_index, bool | np.bool_):
            raise CovermoveError(f"robot_index must be True or False, got {robot_index!r}")
        n = core.n
        self.agent_view, self.robot_index, self.n = agent_view, bool(robot_index), n
        self.team_size = core.observation_space.shape[0]
        self.size = self.team_size + (n if robot_index else 0)
        self.space = spaces.Box(0.0, 1.0, (self.size,), dtype=np.float32)
        # Row i copies runs of the team's observation: (row, start in the row, start in the team's, length) — the
        # team's observation with the robots in the row's order (robot i first, then its teammates) wherever it has
        # a block per robot (the codes of the positions; the relative code's offsets), merged where contiguous.
        self._runs: list[tuple[int, int, int, int]] = []
        for i in range(n):
            order = [i, *(k for k in range(n) if k != i)] if agent_view == "own_first" else list(range(n))
            column = 0
            for start, width, per_robot in _sections(core):
                pieces = [(start + k * width, width) for k in order] if per_robot else [(start, width)]
                for source, length in pieces:
                    last = self._runs[-1] if self._runs else None
                    if last and last[0] == i and last[2] + last[3] == source and last[1] + last[3] == column:
                        self._runs[-1] = (i, last[1], last[2], last[3] + length)
                    else:
                        self._runs.append((i, column, source, length))
                    column += length
        self._eye = np.eye(n, dtype=np.float32)

    def __call__(self, team: np.ndarray) -> np.ndarray:
        """``(..., team_size)`` -> ``(..., n, size)`` float32."""
        out = np.empty((*team.shape[:-1], self.n, self.size), dtype=np.float32)
        for i, start, source, length in self._runs:
            out[..., i, start : start + length] = team[..., source : source + length]
        if self.robot_index:
            out[..., self.team_size :] = self._eye
        return out


def _sections(core: RouteCore) -> list[tuple[int, int, bool]]:
    """The team observation's layout (docs/model.md §6.1) as ``(start, width, per_robot)``: a block of ``width``
    values per robot from ``start`` (``per_robot``), or one shared block (the adversaries' codes)."""
    n, m = core.n, core.m
    cell = 1 if core.encoding == "scalar" else int(np.ceil(core.length)) + 1
    sections = [(0, cell, True), (n * cell, m * cell, False)]
    if core.encoding == "relative":  # then each robot's m offsets from the adversaries, robot-major
        sections.append(((n + m) * cell, m * (2 * cell - 1), True))
    return sections


class RouteParallelEnv(ParallelEnv[str, np.ndarray, Any]):
    """The route of :class:`covermove.envs.route.RouteEnv` with one PettingZoo agent per robot.

    ## Observation

    Each agent ``robot_i`` sees the whole team and the adversaries, and which robot it is (:class:`AgentView`):
    with the defaults (``agent_view="own_first"``, ``robot_index=True``) a ``Box(0, 1, ((n+m)·c + n,), float32)``
    of

    1. robot ``i``'s own code, then its teammates' codes in index order (``0 … n−1`` without ``i``), then the
       adversaries' codes: each code ``c`` values wide (``encoding="weighted_hot"``: the weighted-hot vector of the
       position over ``L+1`` cells, docs/model.md §6.1; ``"scalar"``: the position over ``L``, ``c = 1``);
    2. the one-hot robot index ``e_i`` (``n`` values).

    The own code in a fixed place lets an agent read its own position without decoding its index; the index
    tells apart robots that stand together (all of them at the start), so that a shared-parameter actor (the
    default of TorchRL's and BenchMARL's MAPPO) can give them different roles. ``agent_view="team"`` keeps the
    robots in index order for every agent (the centralised observation); ``robot_index=False`` drops the index:
    ``agent_view="team", robot_index=False`` gives every agent the same observation, from which a shared actor
    moves the team in lockstep. ``state()`` is always the centralised observation, the observation of
    ``RouteEnv`` (``(n+m)·c`` values), for centralised critics.

    ## Action

    One robot's action: ``action_mode="hybrid"`` ``Dict(speed=Box(0, vmax, (1,)), guard=Discrete(m))``;
    ``"discrete"`` ``MultiDiscrete([vmax+1, m])`` (a speed index and a guard target). Actions of agents that are
    no longer live are ignored; a live agent without an action is an error.

    ## Reward

    The team reward: every agent acting in a step gets ``−cost`` of the step (docs/model.md §1, no shaping).

    ## Episode end

    A robot that reaches ``L`` is terminated on that step and leaves ``agents`` afterwards. It still sits at ``L``
    and may still guard (if ``L`` lies in a zone): as in every environment (docs/model.md §2), a finished robot
    stands at speed 0 (the strongest guard) with the guard that minimises the step cost given the live robots'
    guards — the rule of :func:`covermove.route.cost.transition`, which the Gymnasium environments share. Every live
    agent is truncated when ``max_steps`` steps have been taken. TorchRL's ``PettingZooWrapper`` therefore needs
    ``use_mask=True`` (agents leave) and ``done_on_any=False`` (the team's episode ends when every robot has
    arrived, not at the first arrival).

    ## Arguments

    - ``scenario``, ``n_robots``, ``action_mode``, ``encoding``, ``adversary_positions``, ``render_mode``: as in
      :class:`~covermove.envs.route.RouteEnv`.
    - ``agent_view``: ``"own_first"`` (default) or ``"team"``, the order of the robots' codes (see Observation).
    - ``robot_index``: append the one-hot robot index (default ``True``).

    ``infos[agent]`` holds the same keys at reset and step: ``robot_positions``, ``adversary_positions``,
    ``risk`` and ``time_penalty`` (0 at reset) and ``guards`` (-1 where no guard counted; all -1 at reset).
    ``reset(options={"adversary_positions": [...]})`` fixes the adversaries for the episode;
    :meth:`move_adversaries` moves them mid-episode (effective from the next step).
    """

    metadata: ClassVar[dict[str, Any]] = {
        "name": "covermove_route_v0",
        "render_modes": list(RENDER_MODES),
        "render_fps": RENDER_FPS,
        "is_parallelizable": True,
    }

    def __init__(
        self,
        scenario: ScenarioLike = "M2",
        n_robots: int | None = None,
        action_mode: str = "hybrid",
        encoding: str = "weighted_hot",
        adversary_positions: Sequence[float] | None = None,
        render_mode: str | None = None,
        agent_view: str = "own_first",
        robot_index: bool = True,
    ) -> None:
        self.core = RouteCore(scenario, n_robots, action_mode, encoding, adversary_positions, render_mode)
        self.view = AgentView(self.core, agent_view, robot_index)
        self.scenario = self.core.scenario
        self.render_mode = render_mode
        self.possible_agents = [f"robot_{i}" for i in range(self.core.n)]
        self.agents: list[str] = []
        self._index = {agent: i for i, agent in enumerate(self.possible_agents)}
        self.observation_spaces = {agent: copy.deepcopy(self.view.space) for agent in self.possible_agents}
        robot_space = self.core.robot_action_space()
        self.action_spaces = {agent: copy.deepcopy(robot_space) for agent in self.possible_agents}
        self.state_space = copy.deepcopy(self.core.observation_space)
        self._np_random: np.random.Generator | None = None
        self._positions = self.core.start.copy()
        self._adversaries = self.core.draw_positions(np.random.default_rng(0), 1)[0]
        self._guards = np.full(self.core.n, cost.NO_GUARD, dtype=np.int64)
        self._steps = 0
        self._episode_cost = 0.0
        self._renderer: Any = None

    def observation_space(self, agent: str) -> spaces.Space:
        return self.observation_spaces[agent]

    def action_space(self, agent: str) -> spaces.Space:
        return self.action_spaces[agent]

    @property
    def np_random(self) -> np.random.Generator:
        if self._np_random is None:
            self._np_random, _ = seeding.np_random()
        return self._np_random

    def reset(
        self, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[dict[str, np.ndarray], dict[str, dict]]:
        if seed is not None:
            self._np_random, _ = seeding.np_random(seed)
        options = check_options(options, ("adversary_positions",))
        if options.get("adversary_positions") is not None:
            self._adversaries = self.core.check_positions(options["adversary_positions"])
        else:
            self._adversaries = self.core.draw_positions(self.np_random, 1)[0]
        self._positions = self.core.start.copy()
        self._guards = np.full(self.core.n, cost.NO_GUARD, dtype=np.int64)
        self._steps = 0
        self._episode_cost = 0.0
        self.agents = list(self.possible_agents)
        views = self.view(self.state())
        return {a: views[self._index[a]] for a in self.agents}, {a: self._info() for a in self.agents}

    def step(
        self, actions: dict[str, Any]
    ) -> tuple[dict[str, np.ndarray], dict[str, float], dict[str, bool], dict[str, bool], dict[str, dict]]:
        if not self.agents:
            return {}, {}, {}, {}, {}
        n = self.core.n
        speeds = np.zeros(n)
        guards = np.full(n, cost.NO_GUARD, dtype=np.int64)
        for agent in self.agents:
            if agent not in actions:
                raise CovermoveError(f"no action for live agent {agent!r}")
            i = self._index[agent]
            speed, guard = self._decode(actions[agent])
            speeds[i], guards[i] = speed, guard
        unknown = set(actions) - set(self._index)
        if unknown:
            raise CovermoveError(f"actions for unknown agent(s): {', '.join(sorted(unknown))}")

        out = self.core.transition(self._positions[None], speeds[None], guards[None], self._adversaries[None])
        self._positions = out.next_positions[0].copy()
        self._guards = out.guards[0].copy()
        self._steps += 1
        risk, time_penalty = float(out.risk[0]), float(out.time_penalty[0])
        self._episode_cost += risk + time_penalty

        views = self.view(self.state())
        acting = self.agents
        done = self._positions >= self.core.length
        truncate = self._steps >= self.scenario.max_steps
        terminations = {a: bool(done[self._index[a]]) for a in acting}
        truncations = {a: truncate and not terminations[a] for a in acting}
        rewards = {a: -(risk + time_penalty) for a in acting}
        infos = {a: self._info(risk, time_penalty) for a in acting}
        observations = {a: views[self._index[a]] for a in acting}
        self.agents = [a for a in acting if not (terminations[a] or truncations[a])]
        return observations, rewards, terminations, truncations, infos

    def state(self) -> np.ndarray:
        """The centralised observation, the observation of ``RouteEnv``: every robot's code in index order, then
        the adversaries' (for centralised critics; each agent observes its own :class:`AgentView` of it)."""
        return self.core.encode(self._positions, self._adversaries)

    def move_adversaries(self, positions: Sequence[float]) -> None:
        """Move the adversaries to ``positions`` (validated); the next step's cost and observation use them."""
        self._adversaries = self.core.check_positions(positions)

    def render(self) -> np.ndarray | None:
        if self.render_mode is None:
            return None
        if self._renderer is None:
            self._renderer = self.core.make_renderer()
        return self._renderer.draw(self._positions, self._adversaries, self._guards, self._steps, self._episode_cost)

    def close(self) -> None:
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None

    # ------------------------------------------------------------------ helpers

    def _decode(self, action: Any) -> tuple[float, int]:
        if self.core.action_mode == "hybrid":
            if not isinstance(action, dict) or "speed" not in action or "guard" not in action:
                raise CovermoveError("a hybrid robot action is a dict with keys 'speed' and 'guard'")
            try:
                speed = np.asarray(action["speed"], dtype=np.float64).reshape(-1)
                guard = np.asarray(action["guard"], dtype=np.float64).reshape(-1)
            except (TypeError, ValueError):
                raise CovermoveError("a hybrid robot action has a numeric 'speed' and an integer 'guard'") from None
        else:
            try:
                pair = np.asarray(action, dtype=np.float64).reshape(-1)
            except (TypeError, ValueError):
                raise CovermoveError("a discrete robot action is [speed index, guard]") from None
            if pair.size != 2:
                raise CovermoveError("a discrete robot action is [speed index, guard]")
            speed, guard = pair[:1] + self.core.speed_offset, pair[1:]
        if speed.size != 1 or guard.size != 1:
            raise CovermoveError("a robot action has one speed and one guard")
        speed_value = float(speed[0])
        if not np.isfinite(speed_value):
            raise CovermoveError(f"speed must be finite, got {speed_value}")
        guard_value = float(guard[0])
        if not guard_value.is_integer() or not -1 <= guard_value < self.core.m:
            raise CovermoveError(f"guard must be an integer in -1..{self.core.m - 1}, got {guard_value:g}")
        if self.core.action_mode == "discrete" and not float(speed[0]).is_integer():
            raise CovermoveError(f"a discrete speed is an integer index, got {speed_value:g}")
        return speed_value, int(guard_value)

    def _info(self, risk: float = 0.0, time_penalty: float = 0.0) -> dict[str, Any]:
        """The same keys at reset and step (TorchRL's ``PettingZooWrapper``, which BenchMARL uses, builds its info
        spec from ``reset``'s infos): at reset no cost yet and no guards."""
        return {
            "robot_positions": self._positions.copy(),
            "adversary_positions": self._adversaries.copy(),
            "risk": risk,
            "time_penalty": time_penalty,
            "guards": self._guards.copy(),
        }


def parallel_env(
    scenario: ScenarioLike = "M2",
    n_robots: int | None = None,
    action_mode: str = "hybrid",
    encoding: str = "weighted_hot",
    adversary_positions: Sequence[float] | None = None,
    render_mode: str | None = None,
    agent_view: str = "own_first",
    robot_index: bool = True,
) -> RouteParallelEnv:
    """The PettingZoo parallel environment ``covermove_route_v0`` (see :class:`RouteParallelEnv`)."""
    return RouteParallelEnv(
        scenario, n_robots, action_mode, encoding, adversary_positions, render_mode, agent_view, robot_index
    )
