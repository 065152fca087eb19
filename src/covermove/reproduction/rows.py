"""Table I's rows, declared once: label, method (or learner), options, file stem and the paper's values.

The protocol builds its jobs from these rows, the table orders and labels its cells by them, and the report page
draws its figures by them; no other module spells a row's name.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from covermove.route.scenario import Scenario

Paper = Mapping[str, tuple[float, float | None] | None]
"""The paper's Table I entries of a row per preset: mean reward −J/20 and its ± over seeds (``None``: N/A)."""

PAPER_SCALE = 20.0
"""The paper reports rewards −J/20 (its reshaped reward's scale, docs/model.md §6.2)."""


@dataclass(frozen=True)
class TableRow:
    """One row of Table I: a solver run (``method``) or a learner trained over seeds (``algo``)."""

    label: str  # as the table prints it, and the ``row`` of its jobs' records
    stem: str  # in the job ids and file names: ``<scenario>-<stem>`` (solvers), ``<scenario>-<stem>-seed<k>``
    method: str | None = None  # a solver row's method
    algo: str | None = None  # a learner row's TrainConfig algo
    options: Callable[[Any, Scenario], dict[str, Any] | None] = lambda p, s: {}
    """The solver's options under a protocol (a :class:`~covermove.reproduction.protocol.Protocol`) on a scenario;
    ``None``: the row does not apply there."""
    estimate: Callable[[Any], float] = lambda p: 1.0
    """Seconds one job takes (a learner's: one seed), to schedule the longest jobs first."""
    paper: Paper | None = None  # None: a row the paper does not have
    figure_rank: int = 0  # the order of the report's trajectory figures (the certified optimum first)


def _half_integer(p: Any, s: Scenario) -> dict[str, Any] | None:
    """Speeds 0, 0.5, 1, …, vmax (K = 2·vmax), where the protocol asks for them and 2·vmax is an integer."""
    half = 2 * s.max_speed
    return {"speed_levels": int(half)} if p.half_integer and float(half).is_integer() else None


def _train_seconds(p: Any) -> float:
    return (60 * p.train_minutes if p.train_minutes else 600.0) + 20


TABLE_I: tuple[TableRow, ...] = (
    TableRow("baseline", "baseline", method="baseline", estimate=lambda p: 2.0, figure_rank=6,
             paper={"M1": (-9.94, None), "M2": (-20.18, None), "M3": (-44.70, None)}),
    TableRow("D-PPO", "dppo", algo="dppo", estimate=_train_seconds, figure_rank=5,
             paper={"M1": (-5.80, 0.2), "M2": (-8.63, 0.7), "M3": (-40.13, 8.5)}),
    TableRow("H-PPO", "hppo", algo="hppo", estimate=_train_seconds, figure_rank=4,
             paper={"M1": (-5.78, 0.0), "M2": (-8.22, 0.4), "M3": (-26.87, 2.0)}),
    TableRow("MINLP", "MINLP", method="minlp", options=lambda p, s: {"time_limit": p.minlp_time_limit},
             estimate=lambda p: p.minlp_time_limit + 10, figure_rank=2,
             paper={"M1": (-5.78, None), "M2": (-8.03, None), "M3": (-30.32, None)}),  # BONMIN, stopped at 10 min
    TableRow("surrogate", "surrogate", method="surrogate",
             options=lambda p, s: {"budget": p.surrogate_budget, "time_limit": p.surrogate_time_limit},
             estimate=lambda p: p.surrogate_time_limit + 5, figure_rank=3,
             paper={"M1": (-6.11, None), "M2": None, "M3": None}),  # MATLAB surrogateopt: N/A beyond M1
    TableRow("exact", "exact", method="exact", estimate=lambda p: 5.0, figure_rank=0),
    TableRow("exact (half-integer)", "exact-half", method="exact", options=_half_integer, estimate=lambda p: 40.0,
             figure_rank=1),
)  # fmt: skip
"""The rows in the table's order. The exact rows are what the paper could not report: the certified optimum over
integer speeds (the ruler of every gap) and over half-integer speeds."""

LEARNERS: tuple[TableRow, ...] = tuple(row for row in TABLE_I if row.algo is not None)
SOLVERS: tuple[TableRow, ...] = tuple(row for row in TABLE_I if row.method is not None)
ROWS: tuple[str, ...] = tuple(row.label for row in TABLE_I)
"""Table I's row labels, in the table's order."""
FIGURE_ROWS: tuple[str, ...] = tuple(row.label for row in sorted(TABLE_I, key=lambda r: r.figure_rank))
"""The report's trajectory figures, in order."""
PAPER_TABLE: dict[str, Paper] = {row.label: row.paper for row in TABLE_I if row.paper is not None}
"""The paper's Table I: mean reward (and its ± over seeds) on the paper's scale, −J/20, per row and preset."""
PRESETS = ("M1", "M2", "M3")
"""The paper's columns (a scenario named otherwise, such as ``M2-5``, is not the paper's)."""


@dataclass(frozen=True)
class AblationRow:
    """A group of the ablation (the paper's Fig. 6): H-PPO with one of the paper's techniques taken away."""

    label: str
    stem: str
    changes: dict[str, Any] = field(default_factory=dict)  # TrainConfig fields that differ from H-PPO's


BASE_LEARNER = next(row for row in LEARNERS if row.algo == "hppo")
"""The learner the ablation takes techniques away from."""
ABLATIONS: tuple[AblationRow, ...] = (
    AblationRow("no shaping", "hppo-no-shaping", {"shaping": False}),
    AblationRow("scalar encoding", "hppo-scalar-encoding", {"encoding": "scalar"}),
)
