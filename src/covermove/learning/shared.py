"""One policy for every robot and any team size: a shared, permutation-equivariant per-robot actor.

Robot ``i`` sees (:class:`RobotEncoder`):

* its own position (weighted-hot over ``[0, L]``) and whether it has finished;
* its teammates as a set: each visible teammate ``k`` by its offset ``s_k − s_i`` (weighted-hot over ``[−L, L]``)
  and its position, averaged over the visible teammates (the share of the team at each offset), and with
  ``teammates="mean+sum"`` (a run on several team sizes, by default) the offsets summed as well (how many teammates
  are at each offset), with the count of visible teammates. Teammates farther than ``observe_radius`` are absent
  from both. A teammate at the same position with a lower robot index has a cell of its own: co-located robots are
  otherwise indistinguishable, and a deterministic shared policy could never send one ahead while another waits and
  guards;
* the adversaries as a set: for each adversary ``j`` its offset ``s_i − z_j`` (weighted-hot, the relative code) and
  its zone and peak (which tell heterogeneous adversaries apart), embedded and pooled by their mean.

It outputs its own speed (the speed head of :mod:`~covermove.learning.distributions`) and its guard as a pointer over
the adversaries: one score per adversary, the dot product of a query from the robot's state with its view of that
adversary. Neither ``n`` nor
``m`` is built into the network: its parameters do not depend on them, and permuting the robots permutes the actions
(robots at one position act as a set). Each robot's action depends on its own observation only (decentralised
execution).

With ``observation="route"`` (a policy for any route, docs/model.md §6.10) a position is coded as the distance left
to ``L``, every code spans a fixed ``ROUTE_SPAN`` instead of ``L``, each robot–adversary pair carries the zone and the
risk profile sampled around the robot (:func:`route_features`) and, with ``zone_ends``, the robot's and its teammates'
offsets to the zone's two ends (weighted-hot, as the offsets to the adversary), and the route's guard strength is a
dense input: nothing fixes one route, and the agent acts on any route with its speeds.

The critic is centralised by default (MAPPO-style): each robot's encoding without a radius, pooled over the team,
gives the team's value. ``critic="robot"`` gives each robot a value from its own observation (IPPO-style). The team
reward is the environment's. By default (``critic_encoder="actor"``) the critic reads the actor's encoder: one
encoder, trained by both losses, and each pass of the update encodes the robots once; ``"own"`` gives the critic an
encoder of its own.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Any

import numpy as np
import torch
from torch import nn

from covermove.errors import CovermoveError
from covermove.learning.agent import Context, TeamAgent
from covermove.learning.config import ADVERSARY_POOLS, CRITIC_ENCODERS, CRITICS, OBSERVATIONS, TEAMMATE_POOLS
from covermove.learning.distributions import ActionDistribution, SpeedHead
from covermove.learning.networks import Activation, SparseLinear, SparseObs, activate, linear, pool, weighted_hot_cells
from covermove.route.scenario import Scenario

ACTING_MEMORY_LIMIT_BYTES = 4 * 2**30
"""A shared policy refuses at once to act for teams whose encoder would need more memory than this."""


def acting_bytes(batch: int, n_robots: int, n_adversaries: int, views: int = 1, anchors: int = 1) -> int:
    """The estimated peak memory of one act of the shared policy on ``batch`` states of ``n_robots`` robots.

    Its encoder builds ``(B, n, n)`` teammate tensors (offsets, weights, their cells) and ``(B, n, m, 2n)`` pair
    entries: about ``140 + 60·m`` bytes per state, robot and teammate for each view it builds (the actor's, and the
    critic's where a central critic sees more). Measured peaks (``ru_maxrss``, B = 1–64, n = 200–2,000): one view
    195–203 bytes at m = 1 (estimate 200) and 307–319 at m = 3 (320); two views 292–323 (400) and 476–499 (640).
    ``anchors``: the pair entries are built from this many points of each adversary (3 with the zone ends), the
    pair part of the estimate scaled by it (not measured)."""
    return views * batch * n_robots * n_robots * (140 + 60 * n_adversaries * anchors)


ROUTE_SPAN = 160
"""A route observation codes distances up to this (positions as the distance left to ``L``, offsets to teammates
and adversaries); farther ones are clipped to it."""
PROFILE_OFFSETS = (-6.0, -3.0, 0.0, 1.0, 2.0, 3.0, 6.0, 9.0, 12.0)
"""Where a route observation samples each adversary's risk profile: at these offsets from the robot."""
ZONE_SCALE, RISK_SCALE = 20.0, 16.0
"""A route observation's zone offsets are divided by ``ZONE_SCALE`` and its risks by ``RISK_SCALE``."""
ROUTE_FEATURES = 3 + len(PROFILE_OFFSETS)


def route_features(scenario: Scenario, robots: np.ndarray, adversaries: np.ndarray) -> np.ndarray:
    """A route observation's view of each adversary from each robot, ``(B, n, m, F)`` float32: the adversary's zone
    offsets (left end, right end) over ``ZONE_SCALE``, its peak risk and its risk at each of ``PROFILE_OFFSETS``
    from the robot over ``RISK_SCALE`` (docs/model.md §6.10)."""
    robots = np.asarray(robots, dtype=np.float64)
    adversaries = np.asarray(adversaries, dtype=np.float64)
    ahead = robots[..., None] + np.asarray(PROFILE_OFFSETS)  # (B, n, K)
    parts = []
    for j, a in enumerate(scenario.adversaries):
        lo, hi = a.profile.zone_offsets
        risk = scenario.risk_scale * a.profile(ahead - adversaries[..., j, None, None]) / RISK_SCALE
        fixed = np.array([lo / ZONE_SCALE, hi / ZONE_SCALE, scenario.risk_scale * a.profile.max_value() / RISK_SCALE])
        parts.append(np.concatenate([np.broadcast_to(fixed, risk.shape[:-1] + (3,)), risk], axis=-1))
    return np.stack(parts, axis=-2).astype(np.float32)


def adversary_descriptors(scenario: Scenario) -> torch.Tensor:
    """``(m, 3)``: each adversary's zone offsets (left end, right end) over ``L`` and its peak risk over the largest
    peak — what tells adversaries apart when they are seen as a set."""
    peaks = [scenario.risk_scale * a.profile.max_value() for a in scenario.adversaries]
    scale = max(max(peaks), 1e-12)
    rows = [
        [
            a.profile.zone_offsets[0] / scenario.route_length,
            a.profile.zone_offsets[1] / scenario.route_length,
            p / scale,
        ]
        for a, p in zip(scenario.adversaries, peaks, strict=True)
    ]
    return torch.tensor(rows, dtype=torch.float32)


class RobotEncoder(nn.Module):
    """Each robot's view of the team and the adversaries: ``(B, n, H)``, and its view of each adversary
    ``(B, n, m, H)`` (for the guard pointer).

    The weighted-hot codes are read by :class:`~covermove.learning.networks.SparseLinear` layers: a robot's own
    position and its teammates' codes form one sparse row, a robot–adversary pair another. The teammates' offsets
    and positions enter the row weighted by ``1/count`` (their mean, a Deep Sets sum over a one-hot histogram), and
    with ``summed`` their offsets once more weighted by 1 (their sum). Shares alone make a robot of 5 that waits
    beside 2 teammates while 2 cross see nearly what a robot of 3 sees beside 1 waiting and 1 crossing; the sum tells
    the two apart, and the policy then carries over to larger teams much better. At one team size the sum says
    nothing the mean does not, and a run of one size leaves it out by default (docs/learning.md, "The teammates
    summed").
    """

    def __init__(
        self,
        route_length: float,
        hidden: int,
        descriptor_size: int = 3,
        summed: bool = True,
        route: bool = False,
        cap: int | None = None,
        zone_ends: bool = False,
        adversary_pool: str = "mean",
    ) -> None:
        super().__init__()
        self.summed, self.route, self.cap, self.zone_ends = summed, route, cap, zone_ends
        self.anchors = 3 if zone_ends else 1  # the points of each adversary a pair is measured from
        self.pool_max = adversary_pool == "mean+max"
        self.route_length = float(route_length)
        # Positions live in [0, span] (a route observation: the distance left to L, clipped); offsets in [−span, span].
        self.span = ROUTE_SPAN if route else math.ceil(route_length)
        self.cells, self.offsets = self.span + 1, 2 * self.span + 1
        # One table for a robot's row: its own position, its teammates' offsets (and one cell for a co-located
        # teammate with a lower index) and positions, averaged, and their offsets (and that cell) summed.
        self.own_start, self.offset_start = 0, self.cells
        self.colocated = self.cells + self.offsets
        self.position_start = self.colocated + 1
        self.sum_start = self.position_start + self.cells  # the teammates' offsets again, summed (co-located cell too)
        self.robot_in = SparseLinear(self.sum_start + (self.offsets + 1 if summed else 0), hidden)
        self.robot_dense = linear(3 if route else 2, hidden)  # finished, log(1 + visible teammates)[, guard strength]
        # A robot–adversary pair's table: the robot's own offset s_i − z_j, then its visible teammates' s_k − z_j;
        # with zone_ends, the same two again from each end of the zone (its left end, then its right end).
        self.pair_in = SparseLinear(2 * self.anchors * self.offsets, hidden)
        self.adversary_kind = linear(descriptor_size, hidden, bias=False)
        pooled = (2 if self.pool_max else 1) * hidden  # the adversaries' mean (and maximum)
        self.body = nn.Sequential(linear(hidden + pooled, hidden), Activation(), linear(hidden, hidden), Activation())

    def view(
        self,
        robots: torch.Tensor,
        adversaries: torch.Tensor,
        radius: float | torch.Tensor | None,
        route_length: float | None = None,
        zones: torch.Tensor | None = None,
    ) -> RobotView:
        """What each robot sees, from the positions alone (no parameters): computed once per batch, read by every
        pass of the network. ``radius``: one for every state, or each state's own ``(B,)`` (``inf``: all).
        ``route_length``: a route observation's ``L`` (default the encoder's). ``zones``: each adversary's zone ends
        relative to it, ``(m, 2)`` (an encoder with ``zone_ends`` needs them)."""
        length = self.route_length if route_length is None else float(route_length)
        s = robots.float()
        finished = (robots >= length).float()
        # What a position is coded as: the position itself, or (a route observation) the distance left to L.
        place = (length - s).clamp(0.0, float(self.span)) if self.route else s
        # Teammates: offset s_k − s_i of teammate k in row i, the co-located lower-index ones in their own cell.
        offset = s.unsqueeze(-2) - s.unsqueeze(-1)  # (B, i, k)
        index = torch.cumsum(torch.ones_like(s), dim=-1)  # robot indices 1..n, built from the input (ONNX: any n)
        lower = index.unsqueeze(-2) < index.unsqueeze(-1)  # (B, i, k): k < i
        colocated = (robots.unsqueeze(-2) == robots.unsqueeze(-1)) & lower
        visible = index.unsqueeze(-2) != index.unsqueeze(-1)
        if isinstance(radius, torch.Tensor):
            radius = radius.to(offset.dtype).reshape(-1, 1, 1)
        if radius is not None:
            visible = visible & (offset.abs() <= radius)
        seen = visible.float()  # (B, i, k): each visible teammate's weight in the sum
        count = seen.sum(-1, keepdim=True)  # (B, n, 1)
        present = count.clamp_min(1.0)  # the count, at least one: what the weights are divided by
        share = (seen / present).unsqueeze(-1)  # each visible teammate's weight in the mean
        if self.cap is not None:  # more teammates than the cap: the sum reads cap teammates in the same proportions
            seen = seen * (self.cap / present).clamp(max=1.0)
            count = count.clamp(max=float(self.cap))
        own_index, own_weight = _cells(place, self.cells, self.own_start)  # (B, n, 2)
        off_index, off_weight = _cells(offset + self.span, self.offsets, self.offset_start)  # (B, n, n, 2)
        off_index = torch.where(colocated.unsqueeze(-1), torch.full_like(off_index, self.colocated), off_index)
        one_hot = torch.stack([torch.ones_like(offset), torch.zeros_like(offset)], -1)
        off_weight = torch.where(colocated.unsqueeze(-1), one_hot, off_weight)
        pos_index, pos_weight = _cells(place, self.cells, self.position_start)  # (B, n, 2): teammate k's position
        pos_index = pos_index.unsqueeze(-3).expand(off_index.shape)
        pos_weight = pos_weight.unsqueeze(-3).expand(off_weight.shape)
        indices = [own_index, off_index.flatten(-2), pos_index.flatten(-2)]
        weights = [own_weight, (off_weight * share).flatten(-2), (pos_weight * share).flatten(-2)]
        if self.summed:  # the same offset cells again, in the summed block, each visible teammate weighted by 1
            indices.append((off_index + (self.sum_start - self.offset_start)).flatten(-2))
            weights.append((off_weight * seen.unsqueeze(-1)).flatten(-2))
        row_index, row_weight = torch.cat(indices, dim=-1), torch.cat(weights, dim=-1)
        dense = torch.stack([finished, torch.log1p(count.squeeze(-1))], dim=-1)
        centre = adversaries.float()  # (B, m)
        anchors = [centre]  # what the pair's blocks measure from: the adversary, and with zone_ends its zone's ends
        if self.zone_ends:
            if zones is None:
                raise ValueError("an encoder with zone_ends needs the zones")
            ends = centre.unsqueeze(-1) + zones.to(centre)  # (B, m, 2)
            anchors += [ends[..., 0], ends[..., 1]]
        pair_index, pair_weight = [], []
        for block, anchor in enumerate(anchors):
            relative = s.unsqueeze(-1) - anchor.unsqueeze(-2) + self.span  # s_i − anchor_j, the relative code
            own_index, own_weight = _cells(relative, self.offsets, 2 * block * self.offsets)  # (B, n, m, 2)
            # Where the robot's visible teammates stand relative to it: teammate k's s_k − anchor_j in row i.
            mate_index, mate_weight = _cells(relative, self.offsets, (2 * block + 1) * self.offsets)  # (B, k, m, 2)
            mate_index = mate_index.transpose(-2, -3).unsqueeze(-4)  # (B, 1, m, k, 2)
            mate_weight = mate_weight.transpose(-2, -3).unsqueeze(-4) * share.unsqueeze(-3)  # (B, i, m, k, 2)
            mate_index = mate_index.expand(mate_weight.shape).flatten(-2)  # (B, i, m, 2k)
            pair_index += [own_index, mate_index]
            pair_weight += [own_weight, mate_weight.flatten(-2)]
        return RobotView(row_index, row_weight, dense, torch.cat(pair_index, dim=-1), torch.cat(pair_weight, dim=-1))

    def forward(self, view: RobotView, descriptors: torch.Tensor | None) -> tuple[torch.Tensor, torch.Tensor]:
        """Each robot's state ``(B, n, H)`` and its view of each adversary ``(B, n, m, H)``; ``descriptors``: the
        adversaries' ``(m, F)`` (a fixed route), or ``None`` where the view carries each pair's (a route
        observation)."""
        batch, n, width = view.row_index.shape
        m = view.pair_index.shape[-2]
        rows = self.robot_in(SparseObs(view.row_index.reshape(-1, width), view.row_weight.reshape(-1, width)))
        own = activate(rows.reshape(batch, n, -1) + self.robot_dense(view.dense))
        entries = view.pair_index.shape[-1]
        pairs = self.pair_in(SparseObs(view.pair_index.reshape(-1, entries), view.pair_weight.reshape(-1, entries)))
        kind = view.pair_dense if descriptors is None else descriptors
        pair = activate(pairs.reshape(batch, n, m, -1) + self.adversary_kind(kind))
        adversaries = pool(pair, None, dim=-2) if self.pool_max else pair.mean(dim=-2)  # the adversaries pooled
        state = self.body(torch.cat([own, adversaries], dim=-1))
        return state, pair


@dataclass
class RobotView:
    """Each robot's observation in the encoder's compact form, ``(B, n, …)``: its row of weighted-hot entries (its
    position, its visible teammates' offsets and positions), its dense features (finished, teammates seen) and its
    robot–adversary pairs."""

    row_index: torch.Tensor  # (B, n, K) long
    row_weight: torch.Tensor  # (B, n, K)
    dense: torch.Tensor  # (B, n, 2)
    pair_index: torch.Tensor  # (B, n, m, 2) long
    pair_weight: torch.Tensor  # (B, n, m, 2)
    pair_dense: torch.Tensor | None = None  # (B, n, m, F): a route observation's view of each adversary

    def __getitem__(self, rows: Any) -> RobotView:
        parts = (getattr(self, f.name) for f in dataclasses.fields(self))
        return RobotView(*(None if x is None else x[rows] for x in parts))


@dataclass
class SharedObs:
    """A batch of team states as the shared agent reads them: the actor's view (within the observation radius),
    the critic's (the whole team, for a centralised critic) and each team's count of unfinished robots."""

    actor: RobotView
    critic: RobotView
    unfinished: torch.Tensor  # (B, 1): log(1 + robots still on the route)

    def __getitem__(self, rows: Any) -> SharedObs:
        actor = self.actor[rows]
        critic = actor if self.critic is self.actor else self.critic[rows]
        return SharedObs(actor, critic, self.unfinished[rows])

    def __len__(self) -> int:
        return self.unfinished.shape[0]


def _cells(x: torch.Tensor, cells: int, start: int) -> tuple[torch.Tensor, torch.Tensor]:
    """A weighted-hot code of ``cells`` cells beginning at column ``start``, as two (column, weight) entries per
    value: ``x.shape + (2,)`` each (docs/model.md §6.1)."""
    low, frac = weighted_hot_cells(x, cells)
    return torch.stack([low + start, low + start + 1], dim=-1), torch.stack([1.0 - frac, frac], dim=-1)


class SharedAgent(TeamAgent):
    """The shared per-robot actor (and its critic) of the module docstring."""

    joint_ratio = False
    ACTOR = ("actor_encoder", "speed_out", "guard_query")

    def __init__(
        self,
        scenario: Scenario,
        head: SpeedHead,
        hidden: int,
        critic: str = "central",
        observe_radius: float | None = None,
        critic_encoder: str = "actor",
        teammates: str = "mean+sum",
        observation: str = "positions",
        teammates_cap: int | None = None,
        zone_ends: bool = False,
        adversary_pool: str = "mean",
    ) -> None:
        super().__init__(scenario, head)
        if critic not in CRITICS or critic_encoder not in CRITIC_ENCODERS or teammates not in TEAMMATE_POOLS:
            raise ValueError(f"critic must be one of {', '.join(CRITICS)}; critic_encoder "
                             f"{', '.join(CRITIC_ENCODERS)}; teammates {', '.join(TEAMMATE_POOLS)}")  # fmt: skip
        if observation not in OBSERVATIONS or adversary_pool not in ADVERSARY_POOLS:
            raise ValueError(f"observation must be one of {', '.join(OBSERVATIONS)}; adversary_pool "
                             f"{', '.join(ADVERSARY_POOLS)}")  # fmt: skip
        self.critic_kind, self.observe_radius = critic, observe_radius
        self.value_per_robot = critic == "robot"
        self.reads_route = observation == "route"
        self.register_buffer("descriptors", adversary_descriptors(scenario), persistent=False)
        length = scenario.route_length
        summed = teammates == "mean+sum"
        kinds = ROUTE_FEATURES if self.reads_route else 3
        self.zone_ends = zone_ends and self.reads_route
        encoder = lambda: RobotEncoder(  # noqa: E731
            length, hidden, kinds, summed, self.reads_route, teammates_cap, self.zone_ends, adversary_pool
        )
        self.actor_encoder = encoder()
        self.speed_out = linear(hidden, head.params, 0.01)
        with torch.no_grad():
            self.speed_out.bias += head.init_bias()
        self.guard_query = linear(hidden, hidden, 0.01 / math.sqrt(hidden))
        own = critic_encoder == "own"
        self.critic_encoder = encoder() if own else None  # None: the actor's
        team = 2 * hidden + 1 if critic == "central" else hidden
        self.value_out = nn.Sequential(linear(team, hidden), Activation(), linear(hidden, 1, 1.0))

    def check_acting_size(self, batch: int, n_robots: int, radius: bool = False) -> None:
        """Refuse, with the estimate, to act for ``batch`` states of ``n_robots`` robots where the encoder's
        teammate tensors would exceed :data:`ACTING_MEMORY_LIMIT_BYTES` (``radius``: each state has its own)."""
        views = 2 if self.critic_kind == "central" and (radius or self.observe_radius is not None) else 1
        need = acting_bytes(batch, n_robots, self.scenario.n_adversaries, views, self.actor_encoder.anchors)
        if need > ACTING_MEMORY_LIMIT_BYTES:
            states = f"{batch:,} states of " if batch > 1 else ""
            raise CovermoveError(
                f"a shared policy acting for {states}{n_robots:,} robots needs about {need / 2**30:,.1f} GiB (each "
                f"robot sees every teammate: memory grows with the square of the team); the limit is "
                f"{ACTING_MEMORY_LIMIT_BYTES / 2**30:.0f} GiB: use fewer robots" + (" or states" if batch > 1 else "")
            )

    def observe(
        self,
        robots: np.ndarray,
        adversaries: np.ndarray,
        radius: np.ndarray | None = None,
        scenario: Scenario | None = None,
    ) -> tuple[Any, Context]:
        shape = np.shape(robots)
        if len(shape) == 2:  # before any (B, n, n) tensor is built
            self.check_acting_size(shape[0], shape[1], radius is not None)
        device = self.device
        r = torch.as_tensor(np.asarray(robots, dtype=np.float64), device=device)
        z = torch.as_tensor(np.asarray(adversaries, dtype=np.float64), device=device)
        edge = self.edge_speeds(robots, adversaries, scenario) if getattr(self.head, "atoms", False) else None
        each = None if radius is None else torch.as_tensor(np.asarray(radius, dtype=np.float64), device=device)
        route = None
        if self.reads_route:  # the route itself is observed: each robot's view of each adversary's zone and risk
            route = (scenario or self.scenario, route_features(scenario or self.scenario, robots, adversaries))
        return self.views(r, z, each, route=route), Context(edge)

    def views(
        self,
        robots: torch.Tensor,
        adversaries: torch.Tensor,
        radius: torch.Tensor | None = None,
        critic: bool = True,
        route: tuple[Scenario, np.ndarray] | None = None,
    ) -> SharedObs:
        """The actor's and the critic's views of positions (the critic sees everyone unless it is per robot;
        ``critic=False``: acting only, the critic's view is the actor's); ``radius`` ``(B,)``: each state's own
        observation radius instead of the agent's. ``route``: a route observation's scenario and
        :func:`route_features`."""
        seen = self.observe_radius if radius is None else radius
        scenario = self.scenario if route is None else route[0]
        length = scenario.route_length if self.reads_route else None
        zones = None
        if self.zone_ends:
            ends = [a.profile.zone_offsets for a in scenario.adversaries]
            zones = torch.tensor(ends, dtype=torch.float32, device=robots.device)
        actor = self.actor_encoder.view(robots, adversaries, seen, length, zones)
        central = critic and self.critic_kind == "central" and seen is not None
        critic = self.actor_encoder.view(robots, adversaries, None, length, zones) if central else actor
        if self.reads_route:
            if route is None:
                route = (scenario, route_features(scenario, robots.cpu().numpy(), adversaries.cpu().numpy()))
            pairs = torch.as_tensor(route[1], device=robots.device)
            strength = torch.full_like(actor.dense[..., :1], float(scenario.guard_strength))
            for view in {id(actor): actor, id(critic): critic}.values():
                view.pair_dense = pairs
                view.dense = torch.cat([view.dense, strength], dim=-1)
        unfinished = torch.log1p((robots < scenario.route_length).sum(-1, keepdim=True).float())
        return SharedObs(actor, critic, unfinished)

    @property
    def _descriptors(self) -> torch.Tensor | None:
        """The adversaries' descriptors of a fixed route; ``None`` where each view carries its route's."""
        return None if self.reads_route else self.descriptors

    def policy(self, view: RobotView) -> tuple[torch.Tensor, torch.Tensor]:
        """The speed head's parameters ``(B, n, P)`` and the guard scores ``(B, n, m)`` of every robot."""
        return self._heads(*self.actor_encoder(view, self._descriptors))

    def _heads(self, state: torch.Tensor, pair: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        guard = (pair * self.guard_query(state).unsqueeze(-2)).sum(-1)  # a pointer: the robot's query · each pair
        return self.speed_out(state), guard

    def forward(self, obs: SharedObs, critic: bool = True) -> tuple[ActionDistribution, torch.Tensor | None]:
        state, pair = self.actor_encoder(obs.actor, self._descriptors)
        speed, guard = self._heads(state, pair)
        value = None
        if critic:  # one encoding serves both where the critic reads the actor's encoder and sees what it sees
            shared = self.critic_encoder is None and obs.critic is obs.actor
            value = self.value(obs, state if shared else None)
        return ActionDistribution(self.head, speed, guard), value

    def value(self, obs: SharedObs, state: torch.Tensor | None = None) -> torch.Tensor:
        """The team's value ``(B,)`` (centralised critic) or each robot's ``(B, n)`` (per-robot critic); ``state``:
        the critic encoder's output for ``obs.critic``, where already computed."""
        if state is None:
            encoder = self.actor_encoder if self.critic_encoder is None else self.critic_encoder
            state, _ = encoder(obs.critic, self._descriptors)
        if self.critic_kind == "robot":
            return self.value_out(state).squeeze(-1)
        return self.value_out(torch.cat([pool(state, None, dim=-2), obs.unfinished], dim=-1)).squeeze(-1)
