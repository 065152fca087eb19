"""Method comparisons: a cost table and figures for several scenarios, written atomically to a folder."""

from __future__ import annotations

import json
import re
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from covermove.errors import CovermoveError
from covermove.files import write_text_atomic
from covermove.route.scenario import load_scenario
from covermove.ruler import certifies, describe, reference, remember


def notice(line: str) -> None:
    """Say ``line`` on stderr at once (progress and notices of the command line and of :func:`compare`)."""
    print(line, file=sys.stderr, flush=True)


def compare(
    scenarios: Sequence[str],
    methods: Sequence[str],
    out: Path,
    n_robots: int | None = None,
    figures: bool = True,
    **options: Any,
) -> list[dict[str, Any]]:
    """Solve every scenario (at its reference placement) with every method; write ``costs.md``, ``costs.json``,
    one trajectory figure per run and one environment figure per scenario. Returns the table rows; a solved row's
    ``file`` names its result (file names are distinct for distinct scenarios and methods).

    ``options`` (e.g. ``speed_levels=6``) go to every method that takes them; an option that no listed method
    takes is an error. Everything is validated before any work starts.
    """
    from covermove.solvers import get_method, solve

    if not methods:
        raise CovermoveError("compare needs at least one method")
    repeated = sorted({m for m in methods if list(methods).count(m) > 1})
    if repeated:
        raise CovermoveError(f"method {repeated[0]!r} is listed twice")
    entries = {spec: get_method(spec)[0] for spec in methods}
    for key in options:
        if not any(key in e.option_names for e in entries.values()):
            raise CovermoveError(f"no listed method takes {key!r} ({', '.join(methods)})")
    per_method = {
        spec: entry.check_options({k: v for k, v in options.items() if k in entry.option_names})
        for spec, entry in entries.items()
    }
    loaded = [load_scenario(name, n_robots=n_robots) for name in scenarios]
    names = _result_names([s.name for s in loaded], methods)
    out.mkdir(parents=True, exist_ok=True)
    rows: list[dict[str, Any]] = []
    for k, scenario in enumerate(loaded):
        if figures:
            from covermove.drawing.plots import plot_environment, save_figure

            save_figure(plot_environment(scenario), out / f"{names[k, None]}.png")
        for spec in methods:
            name = names[k, spec]
            row: dict[str, Any] = {"scenario": scenario.name, "n_robots": scenario.n_robots, "method": spec}
            try:
                result = solve(scenario, spec, notify=notice, **per_method[spec])
            except CovermoveError as exc:  # too large, or this method does not apply: the others still run
                row["refused"] = str(exc)
                rows.append(row)
                print(f"{scenario.name} {spec}: refused ({exc})", file=sys.stderr)
                continue
            row.update({key: v for key, v in result.to_json().items() if key != "trajectory"})
            row["file"] = f"{name}.json"
            remember(result, per_method[spec])  # a reference method's solve serves as the ruler's reference
            rows.append(row)
            outcome = f"cost {result.cost:.4f}" if result.finished else "unfinished"
            print(f"{scenario.name} {spec}: {outcome} in {result.solve_seconds:.2f} s", file=sys.stderr)
            if figures:
                from covermove.drawing.plots import plot_trajectory, save_figure

                fig = plot_trajectory(scenario, result.trajectory, method=spec)
                save_figure(fig, out / f"{name}.png")
            write_text_atomic(out / f"{name}.json", json.dumps(result.to_json()) + "\n")
        _measure(scenario, [r for r in rows if r["scenario"] == scenario.name and r["n_robots"] == scenario.n_robots])
    table = cost_table(rows)
    write_text_atomic(out / "costs.md", table)
    write_text_atomic(out / "costs.json", json.dumps(rows, indent=1) + "\n")
    print(table)
    return rows


def file_stems(names: Sequence[str]) -> list[str]:
    """Safe, distinct file-name stems for names (``../x`` must not leave the output folder); a name that flattens
    to one given before gets ``-2``, ``-3``, …"""
    stems: list[str] = []
    for name in names:
        stem = re.sub(r"[^A-Za-z0-9_.-]+", "_", name).strip("._") or "scenario"
        candidate, k = stem, 2
        while candidate in stems:
            candidate, k = f"{stem}-{k}", k + 1
        stems.append(candidate)
    return stems


def _result_names(scenarios: Sequence[str], methods: Sequence[str]) -> dict[tuple[int, str | None], str]:
    """The file stem of every output of a comparison: ``(k, None)`` scenario ``k``'s environment figure, ``(k,
    spec)`` its result with method ``spec``. Distinct over the whole folder (``policy:runs/a`` and ``policy:runs_a``
    flatten to one name, and so may a scenario and a method: ``A_b`` + ``c``, ``A`` + ``b_c``), and safe: no name
    leaves the output folder."""
    keys: list[tuple[int, str | None]] = []
    wanted: list[str] = []
    for k, stem in enumerate(file_stems(scenarios)):
        keys.append((k, None))
        wanted.append(f"{stem}_environment")
        for spec, label in zip(methods, file_stems(methods), strict=True):
            keys.append((k, spec))
            wanted.append(f"{stem}_{label}")
    return dict(zip(keys, file_stems(wanted), strict=True))


def _measure(scenario: Any, rows: list[dict[str, Any]]) -> None:
    """Give every crossing of ``rows`` (one scenario, one team size) its reference and gap, as
    :mod:`covermove.ruler` decides them."""
    if not any(r.get("cost") is not None for r in rows):
        return
    try:
        found = reference(scenario, log=notice)
    except CovermoveError as exc:
        notice(f"{scenario.name}: no reference ({exc}); costs are shown without gaps")
        return
    for r in rows:
        if r.get("cost") is not None:
            r["reference"] = found.to_json()
            r["gap_to_reference"] = found.gap(r["cost"])


def cost_table(rows: Sequence[dict[str, Any]]) -> str:
    """A markdown table: cost, risk, time, steps, solve time and the gap to the reference per run (each row's
    ``reference``, from :mod:`covermove.ruler`); unfinished episodes are not crossings and get no cost
    (docs/model.md §2.7). A note under the table says what the gaps are measured against."""
    lines = [
        "| scenario | robots | method | cost J | risk | time penalty | steps | above the optimum | solve s |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    rulers: dict[tuple[str, int], str] = {}
    for r in rows:
        if "refused" in r:
            lines.append(f"| {r['scenario']} | {r['n_robots']} | {r['method']} | refused | | | | | |")
            continue
        if r.get("cost") is None:
            lines.append(
                f"| {r['scenario']} | {r['n_robots']} | {r['method']} | unfinished | | | {r['steps']} | | "
                f"{r['solve_seconds']:.2f} |"
            )
            continue
        gap_value = r.get("gap_to_reference")
        above = f"{100 * gap_value:+.1f} %" if gap_value is not None else "–"
        if "reference" in r:
            rulers[(r["scenario"], r["n_robots"])] = r["reference"]["method"]
        lines.append(
            f"| {r['scenario']} | {r['n_robots']} | {r['method']} | {r['cost']:.2f} | {r['risk']:.2f} | "
            f"{r['time_penalty']:.2f} | {r['steps']} | {above} | {r['solve_seconds']:.2f} |"
        )
    if not all(certifies(m) for m in rulers.values()):  # the column says "the optimum": say where it is not
        lines[0] = lines[0].replace("above the optimum", "above the reference")
        notes = [f"{s} with {n} robots: gaps are to {describe(m)}" for (s, n), m in rulers.items()]
        lines.append("\n" + "; ".join(notes) + ".")
    return "\n".join(lines) + "\n"
