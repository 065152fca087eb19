"""The reproduction's figures and its ``report.md``: a page that reads on its own, with every figure embedded."""

from __future__ import annotations

import platform
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from covermove.files import write_text_atomic
from covermove.reproduction.jobs import FIGURES, RUNS
from covermove.reproduction.protocol import Protocol
from covermove.reproduction.rows import ABLATIONS, BASE_LEARNER, FIGURE_ROWS, LEARNERS, PAPER_TABLE
from covermove.reproduction.table import Cell, scenario_table, summary_table


def draw_figures(out: Path, records: Sequence[dict[str, Any]], scenarios: dict[str, Any]) -> dict[str, list[str]]:
    """Environment, training-curve and ablation figures per scenario; returns their paths by kind."""
    from covermove.drawing.plots import plot_environment, save_figure

    drawn: dict[str, list[str]] = {"environment": [], "training": [], "ablation": []}
    for key, scenario in scenarios.items():
        path = Path(FIGURES) / f"{key}_environment.png"
        save_figure(plot_environment(scenario), out / path)
        drawn["environment"].append(str(path))
        learners = {row.label: _runs(out, records, key, row.label, table=True) for row in LEARNERS}
        learners = {label: runs for label, runs in learners.items() if runs}
        if learners:
            drawn["training"].append(_curves(out, key, learners, scenario.name))
        ablation = {group.label: _runs(out, records, key, group.label, table=False) for group in ABLATIONS}
        ablation = {label: runs for label, runs in ablation.items() if runs}
        base = BASE_LEARNER.label
        # The ablation's base: an H-PPO run of the ablation's own budget where one was trained beside it (the learners'
        # rows being shipped runs), else the table's H-PPO runs.
        bases = _runs(out, records, key, base, table=False) or learners.get(base)
        if ablation and bases:
            drawn["ablation"].append(_ablation(out, key, {base: bases, **ablation}, scenario.name))
    return drawn


def _runs(out: Path, records: Sequence[dict[str, Any]], key: str, row: str, table: bool) -> list[Path]:
    return [
        out / r["run_dir"]
        for r in records
        if r["scenario"] == key and r["row"] == row and r.get("table", True) == table and "run_dir" in r
    ]


def _curves(out: Path, key: str, groups: dict[str, list[Path]], name: str) -> str:
    from covermove.drawing.curves import plot_training_curves, reference_cost
    from covermove.drawing.plots import save_figure

    first = next(iter(groups.values()))[0]
    fig = plot_training_curves(
        groups, x="wall_seconds", targets=(2.0, 5.0), optimum=reference_cost(first), title=f"{name}: training"
    )
    path = Path(FIGURES) / f"{key}_training.png"
    save_figure(fig, out / path)
    return str(path)


def _ablation(out: Path, key: str, groups: dict[str, list[Path]], name: str) -> str:
    from covermove.drawing.curves import plot_ablation
    from covermove.drawing.plots import save_figure

    fig = plot_ablation(groups, x="wall_seconds", targets=(5.0,), title=f"{name}: ablation (the paper's Fig. 6)")
    path = Path(FIGURES) / f"{key}_ablation.png"
    save_figure(fig, out / path)
    return str(path)


def write_report(
    out: Path,
    protocol: Protocol,
    table: Sequence[Cell],
    records: Sequence[dict[str, Any]],
    scenarios: dict[str, Any],
    figures: dict[str, list[str]],
    where: str,
    seconds: float,
) -> str:
    """``report.md``; returns its text."""
    keys = list(scenarios)
    parts = [
        "# covermove reproduction of Table I",
        "",
        f"*Learning Coordinated Maneuver in Adversarial Environments*, Table I and Fig. 6, reproduced by "
        f"`covermove reproduce --{protocol.name}` on {time.strftime('%Y-%m-%d')} ({platform.processor() or 'CPU'}, "
        f"{where}; this session's jobs took {seconds / 60:.1f} min of wall time).",
        "",
        _protocol_text(protocol),
        "",
        *_sources_text(records),
        "## Table I",
        "",
        "Rewards on the paper's scale, −J/20 (higher is better); learners are the mean ± standard deviation over "
        "seeds, evaluated deterministically at the reference placement.",
        "",
        summary_table(table, keys),
    ]
    for key, scenario in scenarios.items():
        parts += [f"## {scenario.name}", "", scenario_table(table, key), _image(f"{key}_environment.png", 70), ""]
        parts += [_figure_grid(out, records, key), ""]
        parts += [_image(p, 95) + "\n" for p in figures["training"] if Path(p).name == f"{key}_training.png"]
        parts += [_image(p, 95) + "\n" for p in figures["ablation"] if Path(p).name == f"{key}_ablation.png"]
    parts += ["## Where covermove's numbers and the paper's differ", "", _differences(table, keys), ""]
    parts += [_files_text(), ""]
    text = "\n".join(parts)
    write_text_atomic(out / "report.md", text)
    return text


def _image(path: str, width: int) -> str:
    name = Path(path).name
    return f'<img src="{FIGURES}/{name}" alt="{name}" width="{width}%">'


def _figure_grid(out: Path, records: Sequence[dict[str, Any]], key: str) -> str:
    """Each method's trajectory at the reference placement (a learner's first seed), two per line."""
    chosen = []
    for row in FIGURE_ROWS:
        mine = sorted((r for r in records if r["scenario"] == key and r["row"] == row and r.get("table", True)),
                      key=lambda r: r["id"])  # fmt: skip
        first = next((r for r in mine if (out / FIGURES / f"{r['id']}.png").is_file()), None)
        if first is not None:
            chosen.append(first["id"])
    cells = [_image(f"{job}.png", 49) for job in chosen]
    lines = [" ".join(cells[i : i + 2]) for i in range(0, len(cells), 2)]
    return "\n\n".join(lines)


def _sources_text(records: Sequence[dict[str, Any]]) -> list[str]:
    """Which learner rows come from runs shipped with covermove (and how those were made) and which were trained in
    this run."""
    shipped = [r for r in records if r.get("source") == "shipped"]
    trained = [r for r in records if "train_seconds" in r and r.get("source") != "shipped"]
    if not shipped:
        return []
    lines = ["**Where the learners' numbers come from.**", ""]
    for r in shipped:
        p = r.get("provenance", {})
        made = f"`{p.get('command', '?')}` at commit {str(p.get('commit', '?'))[:10]} on {p.get('date', '?')}"
        minutes = (r.get("train_seconds") or 0) / 60
        steps = r.get("env_steps") or 0
        lines.append(f"- {r['scenario']} {r['row']}: a run shipped with covermove, evaluated here, not retrained "
                     f"({minutes:.0f} min, {steps:,} env-steps of training; made by {made}).")  # fmt: skip
    for r in trained:
        lines.append(f"- {r['scenario']} {r['row']} ({r['id']}, for the ablation): trained in this run, "
                     f"{(r.get('train_seconds') or 0) / 60:.1f} min.")  # fmt: skip
    return [*lines, ""]


def _protocol_text(p: Protocol) -> str:
    train = f"{p.train_minutes:g} min" if p.train_minutes else f"{p.train_steps:,} env-steps"
    ablation = ", ".join(p.ablation_scenarios) or "none"
    learners = (
        f"D-PPO and H-PPO: {p.seeds} shipped run{'s' if p.seeds > 1 else ''} each (see below), the ablation "
        f"{train} of training each on one core"
        if p.shipped_runs
        else f"D-PPO and H-PPO {p.seeds} seed{'s' if p.seeds > 1 else ''} × {train} of training each on one core"
    )
    return (
        f"Protocol `{p.name}`: {p.n_robots or 'the preset number of'} robots, reference placements; "
        f"{learners}; SCIP's MINLP stopped at {p.minlp_time_limit:g} s; the surrogate optimiser "
        f"{p.surrogate_budget} evaluations or {p.surrogate_time_limit:g} s; ablation "
        f"({', '.join(g.label for g in ABLATIONS)}; {p.ablation_seeds} seed{'s' if p.ablation_seeds != 1 else ''}) "
        f"on {ablation}." + (" **A quick run is a preview: its optimisers stop early.**" if p.name == "quick" else "")
    )


def _differences(table: Sequence[Cell], keys: Sequence[str]) -> str:
    lines = [
        "The presets are reconstructed from the paper's text (docs/model.md §4, §10): its exact zone shapes, peak "
        "risks and the scale of its rewards are not all stated, so absolute numbers are not expected to match. "
        "What should carry over is the ordering of the methods and their ratios. Per preset, the methods ranked "
        "from best to worst, ours by J and the paper's by its reward, with each one's cost relative to the best "
        "of its own table:",
        "",
    ]
    for key in keys:
        ours = sorted((c for c in table if c.scenario == key and c.cost is not None), key=lambda c: c.cost or 0)
        if not ours:
            continue
        best = ours[0].cost or 1.0
        mine = ", ".join(f"{c.row} ×{c.cost / best:.2f}" for c in ours if c.cost is not None)
        line = f"- **{key}** — covermove: {mine}."
        paper = sorted(
            ((row, col[key][0]) for row, col in PAPER_TABLE.items() if col.get(key) is not None),
            key=lambda item: -item[1],
        )
        if paper:
            top = paper[0][1]
            line += " Paper: " + ", ".join(f"{row} ×{reward / top:.2f}" for row, reward in paper) + "."
        lines.append(line)
    lines += [
        "",
        "Reasons the numbers differ, beyond the reconstructed presets:",
        "",
        "- The paper's MINLP column is BONMIN, a local solver stopped at 10 minutes; covermove's is SCIP, which "
        "solves the non-convex MINLP globally and reports a proven dual bound, also time-limited.",
        "- The paper's learners were trained far longer than a quick run; a quick run's learner rows are a preview.",
        "- The exact rows are new: the certified optimum over integer and half-integer speeds, which the paper "
        "could not compute. Every gap in this report is measured against the integer optimum, so a negative gap "
        "(finer speeds, continuous speeds) is a method beating the integer lattice.",
        "- covermove's environments follow docs/model.md exactly (post-move costs, finished robots guard at L); "
        "where the paper's simulator differs (§10), costs differ accordingly.",
    ]
    return "\n".join(lines)


def _files_text() -> str:
    return "\n".join(
        [
            "## Files",
            "",
            "- `table.md`, `table.csv`, `table.json`: Table I per preset (JSON: every cell and every job's record).",
            "- `solutions/<job>.json`: each run's full result (docs/model.md §8), its trajectory included.",
            f"- `{FIGURES}/`: every trajectory, environment, training-curve and ablation figure.",
            f"- `{RUNS}/<job>/`: each training run (config, metrics, TensorBoard logs, model); "
            "`covermove evaluate` and `covermove solve --method policy:RUN_DIR` read them.",
            "- `jobs/<job>.json`: the record that marks a job done; rerunning the command resumes the rest.",
        ]
    )


__all__ = ["draw_figures", "write_report"]
