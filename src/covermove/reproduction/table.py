"""Table I from the job records: one row per method and preset, seeds aggregated, the paper's number beside ours.

Gaps are measured against each preset's reference from :mod:`covermove.ruler` — the certified optimum over integer
speeds wherever it can be computed (the ``exact`` row's cost): ``(J − J*)/J*``. A
learner's row is the mean ± standard deviation over its seeds' crossings; a seed whose episode did not finish is
counted apart, never averaged in (docs/model.md §2.7).
"""

from __future__ import annotations

import csv
import io
import math
from collections.abc import Mapping, Sequence
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np

from covermove.reproduction.rows import PAPER_SCALE, PAPER_TABLE, PRESETS, ROWS
from covermove.ruler import Reference, certifies, describe


@dataclass(frozen=True)
class Cell:
    """One method on one preset."""

    row: str
    scenario: str
    runs: int  # records (seeds for a learner)
    finished: int  # runs that were crossings
    cost: float | None  # mean team cost J over the crossings
    cost_std: float | None  # over seeds (None for one run)
    gap: float | None  # (J − J*)/J*, J* the reference (the exact optimum over integer speeds where it reaches)
    lower_bound: float | None
    wall_seconds: float | None  # mean per run
    paper: tuple[float, float | None] | None  # the paper's −J/20 (and its ± over seeds)
    note: str = ""  # refused / failed / unfinished
    reference: str | None = None  # what the gap is measured against (a method of covermove.ruler.PREFERENCE)

    @property
    def reward(self) -> float | None:
        """Our J on the paper's scale, −J/20."""
        return None if self.cost is None else -self.cost / PAPER_SCALE

    def to_json(self) -> dict[str, Any]:
        data = asdict(self)
        data["paper_reward"] = None if self.paper is None else self.paper[0]
        data["paper_reward_std"] = None if self.paper is None else self.paper[1]
        del data["paper"]
        data["reward"] = self.reward
        return data


def cells(
    records: Sequence[dict[str, Any]], scenarios: Sequence[str], references: Mapping[str, Reference | None]
) -> list[Cell]:
    """Table I's cells, in row order per scenario, from the records of the table's jobs; each scenario's gaps are
    measured against its reference (:mod:`covermove.ruler`, ``None``: no gaps)."""
    out: list[Cell] = []
    for scenario in scenarios:
        mine = [r for r in records if r["scenario"] == scenario and r.get("table", True)]
        for row in ROWS:
            group = [r for r in mine if r["row"] == row]
            if group:
                out.append(_cell(row, scenario, group, references.get(scenario)))
    return out


def _cell(row: str, scenario: str, group: list[dict[str, Any]], ruler: Reference | None) -> Cell:
    crossings = [r["cost"] for r in group if r.get("cost") is not None]
    notes = sorted({_note(r) for r in group if r.get("cost") is None})
    cost = float(np.mean(crossings)) if crossings else None
    std = float(np.std(crossings, ddof=1)) if len(crossings) > 1 else None
    bounds = [r["lower_bound"] for r in group if r.get("lower_bound") is not None]
    walls = [r.get("wall_seconds") for r in group if r.get("wall_seconds") is not None]
    gap = None if ruler is None else ruler.gap(cost)
    if len(group) > 1 and len(crossings) < len(group):
        notes = [f"{len(group) - len(crossings)} of {len(group)} runs unfinished"]
    return Cell(
        row=row,
        scenario=scenario,
        runs=len(group),
        finished=len(crossings),
        cost=cost,
        cost_std=std,
        gap=gap,
        reference=None if ruler is None else ruler.method,
        lower_bound=max(bounds) if bounds else None,
        wall_seconds=float(np.mean(walls)) if walls else None,
        paper=PAPER_TABLE.get(row, {}).get(_preset(scenario)),
        note="; ".join(notes),
    )


def _note(record: dict[str, Any]) -> str:
    if "refused" in record:
        return "refused: " + record["refused"]
    if "failed" in record:
        return "failed: " + record["failed"]
    return "unfinished"


def _preset(scenario: str) -> str:
    """The paper's column for a scenario key (presets only; ``M2-5`` is not the paper's M2)."""
    return scenario if scenario in PRESETS else ""


# --------------------------------------------------------------------------- formatting


def _num(value: float | None, digits: int = 2) -> str:
    return "–" if value is None or not math.isfinite(value) else f"{value:.{digits}f}"


def _paper(cell: Cell) -> str:
    if cell.paper is None:
        return "N/A" if cell.row in PAPER_TABLE and _preset(cell.scenario) else "–"
    mean, std = cell.paper
    return f"{mean:.2f}" + (f" ± {std:.1f}" if std is not None else "")


def _cost(cell: Cell) -> str:
    if cell.cost is None:
        return cell.note.split(":")[0] if cell.note else "–"
    text = _num(cell.cost)
    if cell.cost_std is not None:
        text += f" ± {cell.cost_std:.2f}"
    return text


def _reward(cell: Cell) -> str:
    if cell.reward is None:
        return cell.note.split(":")[0] if cell.note else "–"
    text = f"{cell.reward:.2f}"
    if cell.cost_std is not None:
        text += f" ± {cell.cost_std / PAPER_SCALE:.2f}"
    return text


def _gap(cell: Cell) -> str:
    return "–" if cell.gap is None else f"{100 * cell.gap:+.2f} %"


def _wall(cell: Cell) -> str:
    if cell.wall_seconds is None:
        return "–"
    return f"{cell.wall_seconds:.1f} s" if cell.wall_seconds < 600 else f"{cell.wall_seconds / 60:.1f} min"


def scenario_table(table: Sequence[Cell], scenario: str) -> str:
    """The detailed Markdown table of one preset."""
    lines = [
        "| method | runs | team cost J | −J/20 | paper (−J/20) | above the optimum | lower bound | wall time |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for c in (c for c in table if c.scenario == scenario):
        runs = f"{c.finished}/{c.runs}" if c.finished < c.runs else str(c.runs)
        lines.append(
            f"| {c.row} | {runs} | {_cost(c)} | {_reward(c)} | {_paper(c)} | {_gap(c)} | {_num(c.lower_bound)} | "
            f"{_wall(c)} |"
        )
    rulers = {c.reference for c in table if c.scenario == scenario and c.reference is not None}
    if not all(certifies(m) for m in rulers):  # the column is headed "the optimum": say where it is not
        lines[0] = lines[0].replace("above the optimum", "above the reference")
        lines.append(f"\nGaps are to {describe(rulers.pop()) if len(rulers) == 1 else describe('mixed')}.")
    notes = [f"- {c.row}: {c.note}" for c in table if c.scenario == scenario and c.note]
    return "\n".join(lines) + "\n" + ("\n" + "\n".join(notes) + "\n" if notes else "")


def summary_table(table: Sequence[Cell], scenarios: Sequence[str]) -> str:
    """Table I as the paper prints it: −J/20 per method and preset, ours beside the paper's (for its presets)."""
    columns = [(s, paper) for s in scenarios for paper in (False, True) if not paper or _preset(s)]
    head = "| method | " + " | ".join(f"{s} paper" if paper else f"{s} covermove" for s, paper in columns) + " |"
    lines = [head, "|---|" + "---|" * len(columns)]
    for row in ROWS:
        by_scenario = {c.scenario: c for c in table if c.row == row}
        if not by_scenario:
            continue
        parts = []
        for s, paper in columns:
            c = by_scenario.get(s)
            parts.append("–" if c is None else _paper(c) if paper else _reward(c))
        lines.append(f"| {row} | " + " | ".join(parts) + " |")
    return "\n".join(lines) + "\n"


CSV_FIELDS = (
    "scenario", "row", "runs", "finished", "cost", "cost_std", "reward", "paper_reward", "paper_reward_std", "gap",
    "lower_bound", "wall_seconds", "note",
)  # fmt: skip


def to_csv(table: Sequence[Cell]) -> str:
    buffer = io.StringIO()
    writer = csv.DictWriter(buffer, CSV_FIELDS, lineterminator="\n")
    writer.writeheader()
    for cell in table:
        data = cell.to_json()
        writer.writerow({k: "" if data[k] is None else data[k] for k in CSV_FIELDS})
    return buffer.getvalue()
