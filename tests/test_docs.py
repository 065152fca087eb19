"""The documentation site builds with warnings as errors (``mkdocs build --strict``): no broken link or anchor,
every page in the navigation, every docstring of the API reference parsed. ``make docs`` runs the same build."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

pytest.importorskip("mkdocstrings", reason="the documentation tools are not installed (pip install 'covermove[docs]')")
pytest.importorskip("material", reason="the documentation tools are not installed (pip install 'covermove[docs]')")

ROOT = Path(__file__).resolve().parents[1]


def test_the_documentation_builds_strictly(tmp_path):
    site = tmp_path / "site"
    env = {**os.environ, "NO_MKDOCS_2_WARNING": "1"}
    out = subprocess.run(
        [
            sys.executable,
            "-m",
            "mkdocs",
            "build",
            "--strict",
            "--config-file",
            str(ROOT / "mkdocs.yml"),
            "--site-dir",
            str(site),
        ],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=300,
        env=env,
    )
    assert out.returncode == 0, out.stderr[-3000:]
    assert "WARNING" not in out.stderr
    # the pages, the generated API reference and the benchmark results served beside them
    assert 'id="8-json-output"' in (site / "model" / "index.html").read_text(encoding="utf-8")
    assert 'id="covermove.route.cost.step"' in (site / "reference" / "cost" / "index.html").read_text(encoding="utf-8")
    assert (site / "results" / "learning_s3" / "index.html").is_file()
    assert (site / "m1_crossing.gif").is_file()
    benchmarks = (site / "benchmarks" / "index.html").read_text(encoding="utf-8")
    assert 'href="../results/exact_solver/"' in benchmarks  # ../benchmarks/results/… pointed at the site's copy


def test_the_readme_results_quote_their_results_files():
    """Every number with decimals or thousands in the README's Results table stands in a results file its row
    links: the README quotes the benchmarks, it does not keep numbers of its own."""
    import re

    text = (ROOT / "README.md").read_text(encoding="utf-8")
    section = text.split("## Results", 1)[1].split("\n## ", 1)[0]
    rows = [line for line in section.splitlines() if line.startswith("| ") and "benchmarks/results/" in line]
    assert len(rows) >= 6
    for row in rows:
        _, _, result, source, _ = row.split("|")
        files = re.findall(r"\(benchmarks/results/([\w.-]+\.md)\)", source)
        assert files, row
        quoted = "".join((ROOT / "benchmarks" / "results" / name).read_text(encoding="utf-8") for name in files)
        for number in re.findall(r"\d[\d,]*\.\d+|\d{1,3}(?:,\d{3})+", result):
            assert number in quoted, (number, files)


def test_a_page_includes_a_section_of_a_results_file():
    """The docs hook puts a results file's section where a page asks for it; a missing heading stops the build."""
    sys.path.insert(0, str(ROOT / "docs" / "hooks"))
    try:
        import results
    finally:
        sys.path.pop(0)
    table = results.section("exact_solver.md", "Small cases from the command line", "table")
    assert table.startswith("| scenario | robots |") and "| M2 | 3 | numpy |" in table
    whole = results.section("exact_solver.md", "Small cases from the command line")
    assert table in whole and not whole.startswith("#") and "### Larger teams" not in whole
    from mkdocs.exceptions import PluginError

    with pytest.raises(PluginError, match="no heading"):
        results.section("exact_solver.md", "No such heading")
    with pytest.raises(PluginError, match="no results file"):
        results.section("no_such_file.md", "Anything")
