"""Training on a set of routes (docs/learning.md, "One policy for any route").

A set of routes (``generated:SEED:COUNT`` or a folder of TOML files) is split once: its last ``eval_routes`` routes
are held out — never trained on — and evaluated at their reference placement; the others are trained on, each at
its reference placement (each training route's adversaries stand at one position, so that its teacher is one table
per team size). ``route_batch`` training routes are trained on at once, each with every team size, and every
``route_every`` updates the next ones of a seeded order take their place (every route once per pass, in a new
order each pass): which routes an update trains on depends on the update's number alone, so a resumed run trains
on the routes it would have.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from covermove.errors import CovermoveError
from covermove.learning.config import TrainConfig
from covermove.route.generate import route_set
from covermove.route.scenario import Scenario, load_scenario, save_scenario

ROUTES = "routes"
"""The run folder's copy of its set of routes, one TOML file per route in the set's order."""


class RouteSet:
    """The training and held-out routes of a run, and which training routes each update trains on."""

    def __init__(self, routes: list[Scenario], config: TrainConfig, sizes: tuple[int, ...]) -> None:
        held = config.eval_routes
        if len(routes) <= held:
            raise CovermoveError(
                f"{config.scenario}: {len(routes)} route(s), but the last {held} are held out for evaluation "
                f"(--eval-routes): give more routes or a smaller --eval-routes"
            )
        self.routes, self.sizes = routes, sizes
        self.train = [r.with_overrides(adversary_positions=r.reference_positions) for r in routes[:-held]]
        self.held_out = routes[-held:]
        self.batch = min(config.route_batch, len(self.train))
        self.every = config.route_every
        self.seed = config.seed

    @classmethod
    def load(cls, config: TrainConfig, sizes: tuple[int, ...], run_dir: Path | None = None) -> RouteSet:
        """The set of ``config.scenario`` (or, resuming, the run folder's copy of it)."""
        if run_dir is not None:
            folder = Path(run_dir) / ROUTES
            files = sorted(folder.glob("*.toml")) if folder.is_dir() else []
            if not files:
                raise CovermoveError(f"{folder}: missing (the run's routes)")
            routes = [load_scenario(path) for path in files]
        else:
            routes = route_set(config.scenario)
        names = [r.name for r in routes]
        twice = next((name for k, name in enumerate(names) if name in names[:k]), None)
        if twice is not None:
            raise CovermoveError(f"{config.scenario}: two routes are named {twice!r}")
        return cls(routes, config, sizes)

    def save(self, run_dir: Path) -> None:
        """The run folder's copy of the set (``routes/00000.toml``, …)."""
        folder = Path(run_dir) / ROUTES
        folder.mkdir(exist_ok=True)
        for k, route in enumerate(self.routes):
            save_scenario(route, folder / f"{k:05d}.toml")

    def block(self, update: int) -> int:
        """The number of the group of updates ``update`` belongs to (the routes change between blocks)."""
        return update // self.every

    def active(self, update: int) -> list[int]:
        """The training routes (indices) that update ``update`` trains on."""
        count, block = len(self.train), self.block(update)
        picks = []
        for k in range(block * self.batch, (block + 1) * self.batch):
            lap, at = divmod(k, count)
            order = np.random.default_rng([self.seed, 3, lap]).permutation(count)
            picks.append(int(order[at]))
        return picks

    def tasks(self, update: int) -> list[tuple[str, Scenario]]:
        """Update ``update``'s worlds: ``(key, scenario)`` for each active route and team size."""
        return [(f"{r}:{n}", self._sized(self.train[r], n)) for r in self.active(update) for n in self.sizes]

    def task(self, key: str) -> Scenario:
        """The scenario of task ``key`` (``"route:size"``, as :meth:`tasks` names them); a key that names no training
        route and size of this set is a ``ValueError``."""
        route, _, size = key.partition(":")
        r, n = int(route), int(size)
        if not (0 <= r < len(self.train)) or n not in self.sizes:
            raise ValueError(f"{key!r} names no training route and team size of this set")
        return self._sized(self.train[r], n)

    def cases(self) -> list[Scenario]:
        """The held-out routes at every team size, as evaluated."""
        return [self._sized(route, n) for route in self.held_out for n in self.sizes]

    @staticmethod
    def _sized(route: Scenario, n: int) -> Scenario:
        return route if route.n_robots == n else route.with_overrides(n_robots=n)
