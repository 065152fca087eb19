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
