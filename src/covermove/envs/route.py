"""Gymnasium environments of the route: ``RouteEnv`` (one team) and ``RouteVectorEnv`` (many teams, batched).

Both step through :func:`covermove.route.cost.transition`, the one cost model (docs/model.md §1) with the rule for
finished robots (§2) that the PettingZoo environment shares; the reward is ``−cost``.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any, ClassVar

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from gymnasium.vector import AutoresetMode
from gymnasium.vector.utils import batch_space

from covermove import checks
from covermove.errors import CovermoveError
from covermove.route import cost
from covermove.route.encoding import ENCODINGS, encode
from covermove.route.encoding import size as code_size
from covermove.route.scenario import Scenario, is_schedule, load_scenario

ACTION_MODES = ("hybrid", "discrete")
RENDER_MODES = ("rgb_array",)
RENDER_FPS = 4

ScenarioLike = str | Path | Scenario
MAX_ENVS = 10_000_000
MAX_OBSERVATION = 10_000_000
"""Observations longer than this (a weighted-hot code of a very long route) are refused: use ``encoding="scalar"``."""


def check_options(options: Any, known: tuple[str, ...]) -> dict[str, Any]:
    """``reset``'s options: a mapping. Other keys are ignored, as Gymnasium's and PettingZoo's API checkers expect,
    except ``positions``, the old name of ``adversary_positions``, which would otherwise be dropped silently."""
    if options is None:
        return {}
    if not isinstance(options, Mapping):
        raise CovermoveError(f"reset options must be a dict, got {type(options).__name__}")
    if "positions" in options and "positions" not in known:
        raise CovermoveError("reset option 'positions' is called 'adversary_positions'")
    return dict(options)


class RouteCore:
    """What the single, vector and PettingZoo environments share: scenario, spaces, action decoding, encoding.

    Not an environment itself; every method works on arrays with any number of leading batch axes.
    """

    def __init__(
        self,
        scenario: ScenarioLike,
        n_robots: int | None,
        action_mode: str,
        encoding: str,
        adversary_positions: Sequence[float] | None,
        render_mode: str | None,
    ) -> None:
        if action_mode not in ACTION_MODES:
            raise CovermoveError(f"unknown action_mode {action_mode!r}: expected one of {', '.join(ACTION_MODES)}")
        if encoding not in ENCODINGS:
            raise CovermoveError(f"unknown encoding {encoding!r}: expected one of {', '.join(ENCODINGS)}")
        if render_mode is not None and render_mode not in RENDER_MODES:
            modes = ", ".join(RENDER_MODES)
            raise CovermoveError(f"unknown render_mode {render_mode!r}: expected None or one of {modes}")
        self.scenario = load_scenario(scenario, n_robots=n_robots)
        sc = self.scenario
        self.action_mode, self.encoding, self.render_mode = action_mode, encoding, render_mode
        self.n, self.m, self.length = sc.n_robots, sc.n_adversaries, sc.route_length
        vmax = sc.max_speed
        if action_mode == "discrete" and not float(vmax).is_integer():
            raise CovermoveError(f"action_mode='discrete' needs an integer max_speed, got {vmax:g}")
        # Discrete speed index k means speed k + speed_offset (offset −vmax when reversing is allowed).
        self.speed_offset = int(sc.min_speed) if action_mode == "discrete" else 0
        self.start = sc.start_positions
        # The sets D_j as one table padded on the right, so that one draw serves every adversary.
        sets = sc.position_sets()
        self._set_sizes = np.array([len(d) for d in sets])
        self._set_table = np.array([list(d) + [d[-1]] * (max(self._set_sizes) - len(d)) for d in sets])
        self._set_rows = np.arange(self.m)
        self.fixed_positions = None if adversary_positions is None else self.check_positions(adversary_positions)

        size = code_size(self.encoding, self.n, self.m, self.length)
        if size > MAX_OBSERVATION:
            raise CovermoveError(
                f"the {self.encoding} observation of {sc.name} would have {size:,} values (route length "
                f"{self.length:g}); use encoding='scalar'"
            )
        self.observation_space = spaces.Box(0.0, 1.0, (size,), dtype=np.float32)

    # ------------------------------------------------------------------ spaces

    def team_action_space(self) -> spaces.Space:
        """The action space of the whole team (docs/model.md §1): a speed and a guard target per robot."""
        n, m, sc = self.n, self.m, self.scenario
        if self.action_mode == "hybrid":
            speed = spaces.Box(sc.min_speed, sc.max_speed, (n,), dtype=np.float32)
            return spaces.Dict({"speed": speed, "guard": spaces.MultiDiscrete([m] * n)})
        speeds = int(sc.max_speed) - self.speed_offset + 1
        return spaces.MultiDiscrete([speeds] * n + [m] * n)

    def robot_action_space(self) -> spaces.Space:
        """The action space of one robot (PettingZoo agent)."""
        sc, m = self.scenario, self.m
        if self.action_mode == "hybrid":
            speed = spaces.Box(sc.min_speed, sc.max_speed, (1,), dtype=np.float32)
            return spaces.Dict({"speed": speed, "guard": spaces.Discrete(m)})
        return spaces.MultiDiscrete([int(sc.max_speed) - self.speed_offset + 1, m])

    # ------------------------------------------------------------------ actions and observations

    def decode(self, action: Any, batch: tuple[int, ...] = ()) -> tuple[np.ndarray, np.ndarray]:
        """Team action(s) -> ``(speeds, guards)``, each of shape ``batch + (n,)``; speeds not yet clipped."""
        n = self.n
        shape = (*batch, n)
        if self.action_mode == "hybrid":
            if not isinstance(action, Mapping) or "speed" not in action or "guard" not in action:
                raise CovermoveError("a hybrid action is a dict with keys 'speed' and 'guard'")
            try:
                speeds = np.asarray(action["speed"], dtype=np.float64)
                guards = np.asarray(action["guard"])
            except (TypeError, ValueError):
                raise CovermoveError("action['speed'] must be numbers and action['guard'] integers") from None
            if speeds.size != np.prod(shape) or guards.size != np.prod(shape):
                raise CovermoveError(f"action['speed'] and action['guard'] must each have shape {shape}")
            return speeds.reshape(shape), guards.reshape(shape)
        try:
            action = np.asarray(action)
        except (TypeError, ValueError):
            raise CovermoveError(f"a discrete action is {2 * n} integers") from None
        if action.dtype.kind not in "iuf" or (action.dtype.kind == "f" and not np.all(action == np.round(action))):
            raise CovermoveError(f"a discrete action is {2 * n} integers (speed indices, then guards)")
        if action.shape[-1:] != (2 * n,) or action.size != 2 * np.prod(shape):
            raise CovermoveError(f"a discrete action has shape {(*batch, 2 * n)}: {n} speed indices, then {n} guards")
        action = action.reshape((*batch, 2 * n))
        speeds = action[..., :n]
        if self.speed_offset:
            speeds = speeds + self.speed_offset
        return speeds, action[..., n:]

    def encode(self, robots: np.ndarray, adversaries: np.ndarray) -> np.ndarray:
        """The observation (float32) of robot and adversary positions, with any leading batch axes."""
        return encode(self.encoding, robots, adversaries, self.length)

    # ------------------------------------------------------------------ adversaries

    def check_positions(self, positions: Any) -> np.ndarray:
        """One adversary placement ``(m,)`` validated by :meth:`Scenario.check_adversary_positions`."""
        return np.array(self.scenario.check_adversary_positions(positions))

    def check_batch_positions(self, positions: Any, rows: int) -> np.ndarray:
        """A placement ``(m,)`` for every row or one per row ``(rows, m)``, validated; returns ``(rows, m)``."""
        if is_schedule(positions):
            if len(positions) != rows:
                raise CovermoveError(
                    f"adversary_positions: expected one placement ({self.m} values) or {rows} rows of them, "
                    f"got {len(positions)} rows"
                )
            return self.scenario.adversary_schedule(positions, rows)
        return np.broadcast_to(self.check_positions(positions), (rows, self.m)).copy()

    def transition(
        self, positions: np.ndarray, speeds: np.ndarray, guards: np.ndarray, adversaries: np.ndarray
    ) -> cost.StepResult:
        """One batched step of every environment (:func:`covermove.route.cost.transition`: finished robots' actions
        are ignored)."""
        return cost.transition(self.scenario, positions, speeds, adversaries, guards)

    def draw_positions(self, rng: np.random.Generator, rows: int) -> np.ndarray:
        """``(rows, m)`` adversary positions: the fixed ones, or each drawn uniformly from its set ``D_j``."""
        if self.fixed_positions is not None:
            return np.broadcast_to(self.fixed_positions, (rows, self.m)).copy()
        return self._set_table[self._set_rows, rng.integers(0, self._set_sizes, size=(rows, self.m))]

    def make_renderer(self) -> Any:
        from covermove.drawing.render import RouteRenderer

        return RouteRenderer(self.scenario)


class RouteEnv(gym.Env[np.ndarray, Any]):
    """A team of robots crossing a route that adversaries make risky (docs/model.md §1: "cover and move").

    ## Description

    The route is ``[0, L]``. Every step each robot chooses a speed and an adversary to guard. Robots move to
    ``clip(s + v·dt, 0, L)``; a robot inside an adversary's impact zone that guards it multiplies that
    adversary's risk to every robot by ``α = 1 − β·(vmax − |v|)/vmax`` (guards stack multiplicatively). The team
    pays a time penalty per unfinished robot and the guarded risk of every robot; the step cost is computed by
    :func:`covermove.route.cost.step`, the project's one cost model, after the move.

    ## Action Space

    ``action_mode="hybrid"`` (H-PPO): ``Dict(speed=Box(0, vmax, (n,), float32), guard=MultiDiscrete([m]*n))``
    (``Box(−vmax, vmax)`` when the scenario allows reversing).

    ``action_mode="discrete"`` (D-PPO, Stable-Baselines3-compatible): ``MultiDiscrete([vmax+1]*n + [m]*n)``: ``n``
    integer speeds ``0..vmax`` (with reversing ``2·vmax+1`` speeds, index ``k`` meaning speed ``k − vmax``),
    then ``n`` guard targets. Needs an integer ``vmax``.

    A guard only counts while the robot is inside its target's zone. Speeds outside ``[0, vmax]`` are clipped
    (by the cost model); a NaN speed raises ``ValueError``.

    ## Observation Space

    ``encoding="weighted_hot"`` (the paper's): a ``Box(0, 1, ((n+m)(L+1),), float32)``, the weighted-hot vectors
    ``h(x)[⌊x⌋] = 1 − frac(x)``, ``h(x)[⌊x⌋+1] = frac(x)`` of each position, in blocks of ``L+1``:

    | Num                      | Observation                              | Min | Max |
    |--------------------------|------------------------------------------|-----|-----|
    | ``i(L+1) … i(L+1)+L``    | weighted-hot of robot ``i``'s position   | 0   | 1   |
    | ``(n+j)(L+1) … +L``      | weighted-hot of adversary ``j``'s position | 0 | 1   |

    ``encoding="relative"`` (covermove's learners' default): the weighted-hot vector above, then the weighted-hot
    code of each robot's offset from each adversary ``s_i − z_j + ⌈L⌉`` in blocks of ``2⌈L⌉+1`` (robot-major), so
    that a zone sits in the same cells at every placement (docs/model.md §6.1).

    ``encoding="scalar"`` (ablation): ``Box(0, 1, (n+m,), float32)``: robot positions, then adversary positions,
    divided by ``L``.

    ## Rewards

    ``−cost`` of the step (docs/model.md §1), no shaping: ``−dt·Σ_i [p·1(s'_i < L) + Σ_j G_j·η·f_j(s'_i)]``.
    The episode's return is minus the team cost ``J``.

    ## Starting State

    Robots at the scenario's ``start`` (all 0 by default). Each adversary's position is drawn uniformly from its
    set ``D_j`` with ``self.np_random`` at every reset, unless fixed by ``adversary_positions=`` (all episodes)
    or ``reset(options={"adversary_positions": [z1, …]})`` (that episode). A position need not be in ``D_j``;
    it must be finite and its zone must lie inside the route.

    ## Episode End

    1. Termination: every robot is at ``L``.
    2. Truncation: the scenario's ``max_steps`` steps have been taken (and not terminated).

    ## Arguments

    ```python
    gymnasium.make("covermove/Route-v0", scenario="M2", n_robots=3, action_mode="hybrid",
                   encoding="weighted_hot", adversary_positions=None, render_mode=None)
    ```

    - ``scenario``: a preset name (``"M1"``, ``"M2"``, ``"M3"``), a TOML file or a ``Scenario``.
    - ``n_robots``: team size (default: the scenario's).
    - ``action_mode``: ``"hybrid"`` or ``"discrete"``; ``encoding``: ``"weighted_hot"``, ``"relative"`` or ``"scalar"``.
    - ``adversary_positions``: fix the adversary positions for every episode.
    - ``render_mode``: ``None`` or ``"rgb_array"`` (the route, shaded zones and robots, coloured by guard).

    ``info`` holds the same keys at reset and step: ``robot_positions`` ``(n,)``, ``adversary_positions``
    ``(m,)``, ``risk`` and ``time_penalty`` (the step cost's parts; 0 at reset) and ``guards`` (the guard each
    robot applied, -1 where none counted; all -1 at reset). ``env.unwrapped.move_adversaries([z1, …])`` moves
    the adversaries mid-episode (the paper's adaptation experiment): the next step's cost and observation use the
    new positions.

    ## Version History

    - v0: initial version.
    """

    metadata: ClassVar[dict[str, Any]] = {"render_modes": list(RENDER_MODES), "render_fps": RENDER_FPS}

    def __init__(
        self,
        scenario: ScenarioLike = "M2",
        n_robots: int | None = None,
        action_mode: str = "hybrid",
        encoding: str = "weighted_hot",
        adversary_positions: Sequence[float] | None = None,
        render_mode: str | None = None,
    ) -> None:
        self.core = RouteCore(scenario, n_robots, action_mode, encoding, adversary_positions, render_mode)
        self.scenario = self.core.scenario
        self.render_mode = render_mode
        self.observation_space = self.core.observation_space
        self.action_space = self.core.team_action_space()
        self._positions = self.core.start.copy()
        self._adversaries = self.core.draw_positions(np.random.default_rng(0), 1)[0]
        self._guards = np.full(self.core.n, cost.NO_GUARD, dtype=np.int64)
        self._steps = 0
        self._episode_cost = 0.0
        self._renderer: Any = None

    # ------------------------------------------------------------------ API

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None) -> tuple[np.ndarray, dict]:
        """Start an episode; ``options={"adversary_positions": [z1, …]}`` fixes the adversaries for this episode."""
        super().reset(seed=seed)
        options = check_options(options, ("adversary_positions",))
        if options.get("adversary_positions") is not None:
            self._adversaries = self.core.check_positions(options["adversary_positions"])
        else:
            self._adversaries = self.core.draw_positions(self.np_random, 1)[0]
        self._positions = self.core.start.copy()
        self._guards = np.full(self.core.n, cost.NO_GUARD, dtype=np.int64)
        self._steps = 0
        self._episode_cost = 0.0
        return self._observation(), self._info()

    def step(self, action: Any) -> tuple[np.ndarray, float, bool, bool, dict]:
        speeds, guards = self.core.decode(action)
        z = self._adversaries[None]
        out = self.core.transition(self._positions[None], speeds[None], guards[None], z)
        self._positions = out.next_positions[0]
        self._guards = out.guards[0]  # the guards that counted, -1 elsewhere
        self._steps += 1
        risk, time_penalty = float(out.risk[0]), float(out.time_penalty[0])
        self._episode_cost += risk + time_penalty
        terminated = bool(np.all(self._positions >= self.core.length))
        truncated = not terminated and self._steps >= self.scenario.max_steps
        info = self._info(risk, time_penalty)
        return self._observation(), -(risk + time_penalty), terminated, truncated, info

    def move_adversaries(self, positions: Sequence[float]) -> None:
        """Move the adversaries to ``positions`` (validated); the next step's cost and observation use them."""
        self._adversaries = self.core.check_positions(positions)

    def render(self) -> np.ndarray | None:
        """An RGB image ``(H, W, 3)`` of the route in ``render_mode="rgb_array"``, else ``None``."""
        if self.render_mode is None:
            gym.logger.warn("render() called without a render_mode; pass render_mode='rgb_array' to make().")
            return None
        if self._renderer is None:
            self._renderer = self.core.make_renderer()
        return self._renderer.draw(self._positions, self._adversaries, self._guards, self._steps, self._episode_cost)

    def close(self) -> None:
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None

    # ------------------------------------------------------------------ helpers

    @property
    def adversary_positions(self) -> np.ndarray:
        """The current adversary positions ``(m,)`` (a copy)."""
        return self._adversaries.copy()

    @property
    def robot_positions(self) -> np.ndarray:
        """The current robot positions ``(n,)`` (a copy)."""
        return self._positions.copy()

    def _observation(self) -> np.ndarray:
        return self.core.encode(self._positions, self._adversaries)

    def _info(self, risk: float = 0.0, time_penalty: float = 0.0) -> dict[str, Any]:
        """The same keys at reset and step (at reset: no cost yet, no guards), as wrappers that build their specs
        from ``reset``'s info expect (TorchRL's, BenchMARL's)."""
        return {
            "robot_positions": self._positions.copy(),
            "adversary_positions": self._adversaries.copy(),
            "risk": risk,
            "time_penalty": time_penalty,
            "guards": self._guards.copy(),
        }


class RouteVectorEnv(gym.vector.VectorEnv):
    """``num_envs`` independent copies of :class:`RouteEnv`, stepped together by one batched cost-model call.

    Same arguments, spaces (batched with :func:`gymnasium.vector.utils.batch_space`), rewards and episode ends
    as :class:`RouteEnv`; there is no Python loop over sub-environments. Autoreset follows Gymnasium's
    ``AutoresetMode.NEXT_STEP``: a sub-environment that ended on the previous step is reset on this step (its
    action is ignored, its reward is 0 and it is neither terminated nor truncated). Adversary positions are drawn
    per sub-environment from ``self.np_random`` at every reset and autoreset (unless fixed by
    ``adversary_positions=``). A finished robot's action is ignored, as in every environment (docs/model.md §2).

    ``info`` is a dict of arrays with the same keys at reset and step: ``robot_positions`` ``(B, n)``,
    ``adversary_positions`` ``(B, m)``, ``risk`` and ``time_penalty`` ``(B,)`` (zeros at reset) and
    ``reset_only`` ``(B,)`` (the rows that step only reset, all false at reset; :attr:`autoreset_mask` tells the
    same before the step). ``reset(options=...)`` accepts
    ``adversary_positions`` (``(m,)`` or
    ``(B, m)``) and Gymnasium's ``reset_mask`` ``(B,)``; :meth:`move_adversaries` moves adversaries mid-episode.
    ``max_episode_steps`` (passed by ``make_vec`` when the spec has one) shortens the horizon.
    """

    metadata: ClassVar[dict[str, Any]] = {
        "render_modes": list(RENDER_MODES),
        "render_fps": RENDER_FPS,
        "autoreset_mode": AutoresetMode.NEXT_STEP,
    }

    def __init__(
        self,
        num_envs: int,
        scenario: ScenarioLike = "M2",
        n_robots: int | None = None,
        action_mode: str = "hybrid",
        encoding: str = "weighted_hot",
        adversary_positions: Sequence[float] | None = None,
        render_mode: str | None = None,
        **kwargs: Any,
    ) -> None:
        max_episode_steps = kwargs.pop("max_episode_steps", None)
        if kwargs:
            raise TypeError(f"RouteVectorEnv got unexpected keyword argument(s): {', '.join(sorted(kwargs))}")
        self.num_envs = checks.integer(1, MAX_ENVS)(num_envs, "num_envs")
        self.core = RouteCore(scenario, n_robots, action_mode, encoding, adversary_positions, render_mode)
        self.scenario = self.core.scenario
        self.render_mode = render_mode
        self.max_steps = self.scenario.max_steps
        if max_episode_steps is not None:
            self.max_steps = min(self.max_steps, checks.POSITIVE_INTEGER(max_episode_steps, "max_episode_steps"))
        self.single_observation_space = self.core.observation_space
        self.single_action_space = self.core.team_action_space()
        self.observation_space = batch_space(self.single_observation_space, self.num_envs)
        self.action_space = batch_space(self.single_action_space, self.num_envs)

        b, n = self.num_envs, self.core.n
        self._batch = (b,)
        self._positions = np.broadcast_to(self.core.start, (b, n)).copy()
        self._adversaries = self.core.draw_positions(np.random.default_rng(0), b)
        self._steps = np.zeros(b, dtype=np.int64)
        self._autoreset = np.zeros(b, dtype=bool)
        self._episode_cost = np.zeros(b)
        self._guards = np.full((b, n), cost.NO_GUARD, dtype=np.int64)
        self._renderer: Any = None

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        """Reset every sub-environment (or those in ``options["reset_mask"]``)."""
        super().reset(seed=seed)
        options = check_options(options, ("adversary_positions", "reset_mask"))
        mask = options.get("reset_mask")
        rows = np.arange(self.num_envs) if mask is None else np.flatnonzero(self._mask(mask, "reset_mask"))
        if options.get("adversary_positions") is not None:
            z = self.core.check_batch_positions(options["adversary_positions"], self.num_envs)[rows]
        else:
            z = self.core.draw_positions(self.np_random, len(rows))
        self._reset_rows(rows, z)
        return self.core.encode(self._positions, self._adversaries), self._info()

    def step(self, actions: Any) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, dict[str, Any]]:
        speeds, guards = self.core.decode(actions, self._batch)
        reset_only = self._autoreset.copy()
        reset_rows = np.flatnonzero(reset_only)
        if reset_rows.size:  # rows that only reset: their actions are ignored, so make them harmless
            speeds = speeds.astype(np.float64)
            guards = guards.copy()
            speeds[reset_rows] = 0.0
            guards[reset_rows] = cost.NO_GUARD
        out = self.core.transition(self._positions, speeds, guards, self._adversaries)
        np.copyto(self._positions, out.next_positions)
        risk, time_penalty = out.risk, out.time_penalty
        rewards = -(risk + time_penalty)
        self._steps += 1
        if reset_rows.size:
            self._reset_rows(reset_rows, self.core.draw_positions(self.np_random, reset_rows.size))
            risk, time_penalty = risk.copy(), time_penalty.copy()
            rewards[reset_rows] = risk[reset_rows] = time_penalty[reset_rows] = 0.0
        self._episode_cost -= rewards
        terminated = self._all_finished()
        truncated = (self._steps >= self.max_steps) & ~terminated
        self._autoreset = terminated | truncated
        if self.render_mode is not None:
            self._guards = out.guards.copy()
            self._guards[reset_rows] = cost.NO_GUARD
        info = self._info(risk, time_penalty, reset_only)
        return self.core.encode(self._positions, self._adversaries), rewards, terminated, truncated, info

    @property
    def autoreset_mask(self) -> np.ndarray:
        """``(B,)``: the sub-environments whose next :meth:`step` only resets them (a copy).

        Their episode ended on the last step; on the next step their action is ignored and their reward is 0. A
        learner drops those transitions (read this before the step, or ``info["reset_only"]`` after it).
        """
        return self._autoreset.copy()

    def move_adversaries(self, positions: Any, mask: Any = None) -> None:
        """Move adversaries to ``positions`` (``(m,)`` or ``(B, m)``, validated) in every sub-environment or in
        those selected by the boolean ``mask`` ``(B,)``; the next step uses them."""
        z = self.core.check_batch_positions(positions, self.num_envs)
        rows = slice(None) if mask is None else self._mask(mask, "mask")
        self._adversaries[rows] = z[rows]

    def place_robots(self, positions: Any, mask: Any = None) -> None:
        """Put the robots at ``positions`` (``(n,)`` or ``(B, n)``, each in ``[0, L]``) in every sub-environment or
        in those selected by the boolean ``mask`` ``(B,)``, for example to start episodes away from the start
        (a learner's exploring starts). The episode's step count and cost are kept."""
        n, length = self.core.n, self.core.length
        try:
            p = np.broadcast_to(np.asarray(positions, dtype=np.float64), (self.num_envs, n))
        except (TypeError, ValueError):
            raise CovermoveError(
                f"robot positions: expected {n} values (one per robot) or {self.num_envs} rows of them"
            ) from None
        if not np.all(np.isfinite(p)) or np.any(p < 0) or np.any(p > length):
            raise CovermoveError(f"robot positions must lie in [0, {length:g}]")
        rows = slice(None) if mask is None else self._mask(mask, "mask")
        self._positions[rows] = cost.snap(p[rows])

    STATE_KEYS = ("positions", "adversaries", "steps", "autoreset", "episode_cost")

    def get_state(self) -> dict[str, Any]:
        """Everything that determines the worlds' future, as plain arrays and the random state: what a learner's
        checkpoint saves. :meth:`set_state` restores it exactly."""
        arrays = (self._positions, self._adversaries, self._steps, self._autoreset, self._episode_cost)
        state: dict[str, Any] = {key: value.copy() for key, value in zip(self.STATE_KEYS, arrays, strict=True)}
        state["rng"] = self.np_random.bit_generator.state
        return state

    def set_state(self, state: Mapping[str, Any]) -> None:
        """Restore :meth:`get_state`'s output; a state that does not fit these worlds is a :class:`CovermoveError`
        naming the key (wrong shape, positions outside ``[0, L]`` or not finite, negative step counts, …)."""
        b, n, m = self.num_envs, self.core.n, self.core.m
        shapes = {"positions": (b, n), "adversaries": (b, m), "steps": (b,), "autoreset": (b,), "episode_cost": (b,)}
        values: dict[str, np.ndarray] = {}
        for key, shape in shapes.items():
            if key not in state:
                raise CovermoveError(f"environment state: {key}: missing")
            try:
                value = np.asarray(state[key])
            except (TypeError, ValueError):
                raise CovermoveError(f"environment state: {key}: not an array") from None
            if value.shape != shape or value.dtype.kind not in ("b" if key == "autoreset" else "iuf"):
                raise CovermoveError(f"environment state: {key}: expected shape {shape}, got {value.shape}")
            if value.dtype.kind == "f" and not np.isfinite(value).all():
                raise CovermoveError(f"environment state: {key}: values must be finite")
            values[key] = value
        if np.any(values["positions"] < 0) or np.any(values["positions"] > self.core.length):
            raise CovermoveError(f"environment state: positions: must lie in [0, {self.core.length:g}]")
        if np.any(values["steps"] < 0) or np.any(values["steps"] > self.max_steps):
            raise CovermoveError(f"environment state: steps: must lie in 0..{self.max_steps}")
        for row in np.unique(values["adversaries"], axis=0):
            self.core.check_positions(row)
        try:
            rng = np.random.default_rng()
            rng.bit_generator.state = state["rng"]
        except (KeyError, TypeError, ValueError):
            raise CovermoveError("environment state: rng: not a random generator state") from None
        self._positions[:] = values["positions"]
        self._adversaries[:] = values["adversaries"]
        self._steps[:] = values["steps"]
        self._autoreset[:] = values["autoreset"]
        self._episode_cost[:] = values["episode_cost"]
        self.np_random.bit_generator.state = state["rng"]

    def render(self) -> tuple[np.ndarray, ...] | None:
        """One RGB image per sub-environment in ``render_mode="rgb_array"`` (slow for many environments)."""
        if self.render_mode is None:
            gym.logger.warn("render() called without a render_mode; pass render_mode='rgb_array'.")
            return None
        if self._renderer is None:
            self._renderer = self.core.make_renderer()
        draw = self._renderer.draw
        return tuple(
            draw(self._positions[i], self._adversaries[i], self._guards[i], self._steps[i], self._episode_cost[i])
            for i in range(self.num_envs)
        )

    def close_extras(self, **kwargs: Any) -> None:
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None

    @property
    def adversary_positions(self) -> np.ndarray:
        """The current adversary positions ``(B, m)`` (a copy)."""
        return self._adversaries.copy()

    @property
    def robot_positions(self) -> np.ndarray:
        """The current robot positions ``(B, n)`` (a copy)."""
        return self._positions.copy()

    def _mask(self, mask: Any, what: str) -> np.ndarray:
        """A boolean row mask ``(B,)``; anything else is an error."""
        array = np.asarray(mask) if isinstance(mask, np.ndarray | list | tuple) else None
        if array is None or array.dtype != bool or array.shape != self._batch:
            raise CovermoveError(f"{what} must be a boolean array of shape ({self.num_envs},)")
        return array

    def _reset_rows(self, rows: np.ndarray, adversaries: np.ndarray) -> None:
        self._positions[rows] = self.core.start
        self._adversaries[rows] = adversaries
        self._steps[rows] = 0
        self._autoreset[rows] = False
        self._episode_cost[rows] = 0.0
        self._guards[rows] = cost.NO_GUARD

    def _all_finished(self) -> np.ndarray:
        """Whether every robot is at ``L``, ``(B,)`` (a loop over the few robots beats a small-axis reduction)."""
        length = self.core.length
        done = self._positions[:, 0] >= length
        for k in range(1, self.core.n):
            done &= self._positions[:, k] >= length
        return done

    def _info(
        self,
        risk: np.ndarray | None = None,
        time_penalty: np.ndarray | None = None,
        reset_only: np.ndarray | None = None,
    ) -> dict[str, Any]:
        """The same keys at reset and step: at reset no cost yet (zeros) and no row that only reset."""
        zeros = np.zeros(self.num_envs)
        return {
            "robot_positions": self._positions.copy(),
            "adversary_positions": self._adversaries.copy(),
            "risk": zeros if risk is None else risk,
            "time_penalty": zeros.copy() if time_penalty is None else time_penalty,
            "reset_only": np.zeros(self.num_envs, dtype=bool) if reset_only is None else reset_only,
        }
