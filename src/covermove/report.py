"""Method comparisons: a cost table and figures for several scenarios, written atomically to a folder."""

from __future__ import annotations

import json
import re
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from covermove.errors import CovermoveError
from covermove.io import write_text_atomic
from covermove.scenario import load_scenario


def compare(
    scenarios: Sequence[str],
    methods: Sequence[str],
    out: Path,
    n_robots: int | None = None,
    speed_levels: int | None = None,
    figures: bool = True,
) -> list[dict[str, Any]]:
    """Solve every scenario (at its reference placement) with every method; write ``costs.md``, ``costs.json``,
    one trajectory figure per run and one environment figure per scenario. Returns the table rows."""
    from covermove.solvers import METHODS, solve

    unknown = [m for m in methods if m not in METHODS]
    if unknown:
        raise CovermoveError(f"unknown method {unknown[0]!r} (known: {', '.join(METHODS)})")
    loaded = [load_scenario(name, n_robots=n_robots) for name in scenarios]  # validate all before any work
    stems = _file_stems([s.name for s in loaded])
    out.mkdir(parents=True, exist_ok=True)
    rows: list[dict[str, Any]] = []
    for scenario, stem in zip(loaded, stems, strict=True):
        if figures:
            from covermove.plots import plot_environment, save_figure

            save_figure(plot_environment(scenario), out / f"{stem}_environment.png")
        for method in methods:
            options = {"speed_levels": speed_levels} if speed_levels and method in ("exact", "baseline") else {}
            row: dict[str, Any] = {"scenario": scenario.name, "n_robots": scenario.n_robots, "method": method}
            try:
                result = solve(scenario, method, **options)
            except CovermoveError as exc:  # too large, or this method does not apply: the others still run
                row["refused"] = str(exc)
                rows.append(row)
                print(f"{scenario.name} {method}: refused ({exc})", file=sys.stderr)
                continue
            row.update({k: v for k, v in result.to_json().items() if k != "trajectory"})
            rows.append(row)
            print(f"{scenario.name} {method}: cost {result.cost:.4f} in {result.solve_seconds:.2f} s", file=sys.stderr)
            if figures:
                from covermove.plots import plot_trajectory, save_figure

                fig = plot_trajectory(scenario, result.trajectory, method=method)
                save_figure(fig, out / f"{stem}_{method}.png")
            write_text_atomic(out / f"{stem}_{method}.json", json.dumps(result.to_json()) + "\n")
    table = cost_table(rows)
    write_text_atomic(out / "costs.md", table)
    write_text_atomic(out / "costs.json", json.dumps(rows, indent=1) + "\n")
    print(table)
    return rows


def _file_stems(names: Sequence[str]) -> list[str]:
    """Safe, distinct file-name stems for scenario names (``../x`` must not leave the output folder)."""
    stems: list[str] = []
    for name in names:
        stem = re.sub(r"[^A-Za-z0-9_.-]+", "_", name).strip("._") or "scenario"
        candidate, k = stem, 2
        while candidate in stems:
            candidate, k = f"{stem}-{k}", k + 1
        stems.append(candidate)
    return stems


def cost_table(rows: Sequence[dict[str, Any]]) -> str:
    """A markdown table: cost, risk, time, steps, solve time and the gap to the exact optimum per run."""
    exact = {(r["scenario"], r["n_robots"]): r["cost"] for r in rows if r["method"] == "exact" and "cost" in r}
    lines = [
        "| scenario | robots | method | cost J | risk | time penalty | steps | above exact | solve s |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        if "cost" not in r:
            lines.append(f"| {r['scenario']} | {r['n_robots']} | {r['method']} | refused | | | | | |")
            continue
        best = exact.get((r["scenario"], r["n_robots"]))
        above = f"{100 * (r['cost'] - best) / best:+.1f} %" if best else "–"
        lines.append(
            f"| {r['scenario']} | {r['n_robots']} | {r['method']} | {r['cost']:.2f} | {r['risk']:.2f} | "
            f"{r['time_penalty']:.2f} | {r['steps']} | {above} | {r['solve_seconds']:.2f} |"
        )
    return "\n".join(lines) + "\n"
