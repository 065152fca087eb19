"""MkDocs hook: serve ``benchmarks/results/`` at ``results/`` on the documentation site.

The pages link results files as ``../benchmarks/results/NAME`` so that the links work when the Markdown is read
on GitHub; MkDocs serves only ``docs/``, so this hook adds each results file to the site (as a page for ``.md``, a
copy otherwise, not in the navigation) and points those links at it. A link to a results file that does not exist
stays as written, and ``mkdocs build --strict`` fails on it.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from mkdocs.structure.files import File, Files, InclusionLevel

RESULTS = Path(__file__).resolve().parents[2] / "benchmarks" / "results"
SITE_FOLDER = "results"


def on_files(files: Files, config: Any) -> Files:
    for path in sorted(RESULTS.iterdir()):
        if path.is_file() and not path.name.startswith("."):
            src_uri = f"{SITE_FOLDER}/{path.name}"
            files.append(
                File.generated(config, src_uri, abs_src_path=str(path), inclusion=InclusionLevel.NOT_IN_NAV)
            )
    return files


def on_page_markdown(markdown: str, page: Any, **kwargs: Any) -> str:
    depth = page.file.src_uri.count("/")  # folders between docs/ and the page
    source = "../" * (depth + 1) + "benchmarks/results/"
    return markdown.replace(f"]({source}", f"]({'../' * depth}{SITE_FOLDER}/")
