"""A crossing of a graph by the shared graph policy (docs/model.md §11.7): every robot picks its option from its own
view, all at once, on many problems in one batch; greedy, sampled, or the cheapest of several."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import torch

from covermove.graph import cost, exact
from covermove.graph.policy import GraphPolicy, GraphView, team_views


@dataclass
class Crossing:
    """A crossing by the policy: the nodes at every step, its replayed cost, whether every robot arrived, and how
    many of its steps the loop repair took."""

    path: np.ndarray
    cost: float
    finished: bool
    repaired: int = 0  # steps taken by the loop repair rather than the policy


def sample_options(logits: torch.Tensor, mask: torch.Tensor, rng: np.random.Generator) -> np.ndarray:
    """One option per row drawn from the policy's probabilities (the valid options come first in each row)."""
    probs = torch.softmax(logits, -1).numpy().astype(np.float64)
    u = rng.random(len(probs))[:, None]
    choice = (probs.cumsum(-1) < u * probs.sum(-1, keepdims=True)).sum(-1)
    return np.minimum(choice, mask.sum(-1).numpy() - 1)


PATIENCE = 4
"""Planning with the policy (:func:`best_crossing`): the steps a team may go without coming closer to its goals
than ever before (its summed full-cost distance) before it takes the repair. Measured in
benchmarks/results/graph_learning.md (§ The patience of the loop repair): with 2 to 10 steps the held-out gaps stay
as they are or fall, and the worst wandering on 50–100-node graphs falls from 43× the best baseline to under 5×."""


def cross(policy: GraphPolicy, views: list[GraphView], horizon: Callable[[GraphView], int] | None = None,
          sample: np.random.Generator | None = None, unstick: bool = True,
          patience: int | None = None) -> list[Crossing]:  # fmt: skip
    """Every problem crossed by the policy at once (greedy, or sampled with ``sample``), cut at its horizon
    (``max_steps``, else ``4·V``); each cost is the replay of its path through the cost model.

    With ``unstick`` (docs/model.md §11.7), a team back at a joint state it has stood at once before samples its
    moves there (seeded; greedy crossings only), and a team there for the third time or more takes the loop
    repair: each robot not at its goal steps along its shortest path at full cost (:func:`next_hops`), the others
    stay. A repaired step lowers the team's summed full-cost distance to its goals, and every state is left by the
    policy at most twice, so a crossing can no longer loop forever. A team that wanders without looping takes the
    repair too once the steps left are no more than its longest repair path (:func:`repair_steps`), so it arrives
    by the horizon; with ``patience``, so does a team that has gone that many steps without coming closer to its
    goals than ever before, until it does. Runs on one torch thread (its batches are small, and several threads
    spin against each other on a busy machine)."""
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        return _cross(policy, views, horizon, sample, unstick, patience)
    finally:
        torch.set_num_threads(threads)


def next_hops(view: GraphView) -> np.ndarray:
    """``(n, V)``: each robot's next node from each node along its shortest path to its goal at full cost (the
    lowest-numbered such neighbour; its goal stays)."""
    t = view.tables
    costs = [t.cost[t.edge[u, nb]] for u, nb in enumerate(t.neighbours)]
    hops = np.empty((view.n_robots, view.problem.n_nodes), dtype=np.int64)
    for i, dist in enumerate(view.d_unsupported):
        for u, nb in enumerate(t.neighbours):
            hops[i, u] = exact.shortest_step(u, nb, costs[u], dist)
    return hops


def repair_steps(view: GraphView, hops: np.ndarray) -> np.ndarray:
    """``(n, V)``: the steps each robot's repair path (``hops``, from :func:`next_hops`) takes from each node to its
    goal."""
    n, V = hops.shape
    rows = np.arange(n)[:, None]
    steps = np.zeros((n, V), dtype=np.int64)
    for _ in range(V):
        nxt = np.where(hops == np.arange(V)[None], 0, 1 + steps[rows, hops])
        if (nxt == steps).all():
            break
        steps = nxt
    return steps


def _cross(policy: GraphPolicy, views: list[GraphView], horizon: Callable[[GraphView], int] | None,
           sample: np.random.Generator | None, unstick: bool, patience: int | None) -> list[Crossing]:  # fmt: skip
    horizon = horizon or (lambda v: v.problem.max_steps or 4 * v.problem.n_nodes)
    paths = [[np.array(v.problem.starts, dtype=np.int64)] for v in views]
    visits: list[dict[tuple[int, ...], int]] = [{tuple(p[0].tolist()): 1} for p in paths]
    goals = [np.array(v.problem.goals, dtype=np.int64) for v in views]
    active = [k for k in range(len(views)) if not (paths[k][0] == goals[k]).all()]
    limit = [horizon(v) for v in views]
    again = np.random.default_rng(0)
    before = dict.fromkeys(range(len(views)), 0)  # how often the team stood at its joint state before
    repaired = dict.fromkeys(range(len(views)), 0)
    phi = [float(v.d_unsupported[np.arange(v.n_robots), p[0]].sum()) for v, p in zip(views, paths, strict=True)]
    since = dict.fromkeys(range(len(views)), 0)
    hops: dict[int, tuple[np.ndarray, np.ndarray]] = {}  # a team's next hops and repair steps, once needed
    with torch.no_grad():
        while active:
            x = team_views([views[k] for k in active], [paths[k][-1] for k in active])
            logits, _ = policy(x)
            sizes = [views[k].n_robots for k in active]
            starts = np.cumsum([0, *sizes[:-1]])
            if sample is not None:
                choice = sample_options(logits, x.option_mask, sample)
            else:
                choice = logits.argmax(-1).numpy()
                rows = [r for k, a, n in zip(active, starts, sizes, strict=True) if before[k] == 1
                        for r in range(a, a + n)]  # fmt: skip
                if unstick and rows:
                    choice[rows] = sample_options(logits[rows], x.option_mask[rows], again)
            targets = x.options.numpy()[np.arange(len(choice)), choice]
            for k, a, n in zip(active, starts, sizes, strict=True):
                here, left = paths[k][-1], limit[k] - (len(paths[k]) - 1)
                tired = patience is not None and since[k] >= patience
                if not unstick or (before[k] < 2 and left > views[k].problem.n_nodes and not tired):
                    continue  # no repair path is longer than V − 1 steps
                if k not in hops:
                    hops[k] = (h := next_hops(views[k]), repair_steps(views[k], h))
                if tired or before[k] >= 2 or left <= hops[k][1][np.arange(n), here].max():
                    targets[a : a + n] = hops[k][0][np.arange(n), here]
                    repaired[k] += 1
            still = []
            for k, a, n in zip(active, starts, sizes, strict=True):
                paths[k].append(targets[a : a + n].copy())
                state = tuple(paths[k][-1].tolist())
                before[k] = visits[k].get(state, 0)
                visits[k][state] = before[k] + 1
                now = float(views[k].d_unsupported[np.arange(n), paths[k][-1]].sum())
                since[k] = 0 if now < phi[k] - 1e-9 else since[k] + 1
                phi[k] = min(phi[k], now)
                if not (paths[k][-1] == goals[k]).all() and len(paths[k]) - 1 < limit[k]:
                    still.append(k)
            active = still
    out = []
    for k, v in enumerate(views):
        path = np.stack(paths[k])
        out.append(Crossing(path, cost.replay(v.problem, path), bool((path[-1] == goals[k]).all()), repaired[k]))
    return out


def best_crossing(policy: GraphPolicy, view: GraphView, samples: int = 0, seed: int = 0,
                  patience: int | None = PATIENCE) -> Crossing:  # fmt: skip
    """The cheapest finished crossing among the greedy one and ``samples`` sampled ones (seeded; at most
    :data:`BATCH_CELLS` robot × node² cells at once), or the greedy one where none finishes."""
    greedy = cross(policy, [view], patience=patience)[0]
    if samples <= 0:
        return greedy
    rng = np.random.default_rng(seed)
    chunk = max(1, BATCH_CELLS // (view.n_robots * view.problem.n_nodes**2))
    drawn = []
    for start in range(0, samples, chunk):
        drawn += cross(policy, [view] * min(chunk, samples - start), sample=rng, patience=patience)
    finished = [c for c in (greedy, *drawn) if c.finished]
    return min(finished, key=lambda c: c.cost) if finished else greedy


BATCH_CELLS = 500_000
"""The most robots × nodes² crossed in one batch by :func:`best_crossing`: the network's dense messages take
``hidden`` floats per cell (0.13 GB at 64; larger batches were no faster)."""
