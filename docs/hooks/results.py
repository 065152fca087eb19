"""MkDocs hook: the pages quote the benchmarks' results files, never copies of their numbers.

1. ``benchmarks/results/`` is served at ``results/`` on the documentation site. The pages link results files as
   ``../benchmarks/results/NAME`` so that the links work when the Markdown is read on GitHub; MkDocs serves only
   ``docs/``, so this hook adds each results file to the site (as a page for ``.md``, a copy otherwise, not in the
   navigation) and points those links at it. A link to a results file that does not exist stays as written, and
   ``mkdocs build --strict`` fails on it.
2. A line ``<!-- results: NAME.md § HEADING -->`` is replaced by that section of the results file (from the heading
   to the next heading of the same or a higher level, the heading itself left out); ``<!-- results: NAME.md §
   HEADING | table -->`` by the first table of the section alone. The numbers a page shows are then those the
   benchmark wrote. A file or heading that does not exist stops the build. A quoted section's link to a file
   beside its results file (a figure) is pointed at that file on the site.
"""

from __future__ import annotations

import re
from pathlib import Path
from typing import Any

from mkdocs.exceptions import PluginError
from mkdocs.structure.files import File, Files, InclusionLevel

RESULTS = Path(__file__).resolve().parents[2] / "benchmarks" / "results"
SITE_FOLDER = "results"
INCLUDE = re.compile(r"^<!-- results: (?P<name>[\w.-]+\.md) § (?P<heading>.+?)(?: \| (?P<part>table))? -->$", re.M)


def on_files(files: Files, config: Any) -> Files:
    for path in sorted(RESULTS.iterdir()):
        if path.is_file() and not path.name.startswith("."):
            src_uri = f"{SITE_FOLDER}/{path.name}"
            files.append(
                File.generated(config, src_uri, abs_src_path=str(path), inclusion=InclusionLevel.NOT_IN_NAV)
            )
    return files


def section(name: str, heading: str, part: str | None = None) -> str:
    """The body of section ``heading`` of results file ``name`` (or its first table, with ``part="table"``)."""
    path = RESULTS / name
    if not path.is_file():
        raise PluginError(f"results include: no results file {name}")
    lines = path.read_text(encoding="utf-8").splitlines()
    starts = [k for k, line in enumerate(lines) if re.fullmatch(r"#+ " + re.escape(heading), line.strip())]
    if not starts:
        raise PluginError(f"results include: {name} has no heading {heading!r}")
    start = starts[0]
    level = len(lines[start]) - len(lines[start].lstrip("#"))
    end = next(
        (k for k in range(start + 1, len(lines)) if re.match(r"#{1,%d} " % level, lines[k])),
        len(lines),
    )
    body = lines[start + 1 : end]
    if part == "table":
        first = next((k for k, line in enumerate(body) if line.startswith("|")), None)
        if first is None:
            raise PluginError(f"results include: {name} § {heading} has no table")
        last = next((k for k in range(first, len(body)) if not body[k].startswith("|")), len(body))
        body = body[first:last]
    return "\n".join(body).strip("\n")


LOCAL_LINK = re.compile(r"\]\((?P<target>[\w.-]+)\)")
"""A link inside a results file to a file beside it (a figure), written relative to the results folder."""


def on_page_markdown(markdown: str, page: Any, **kwargs: Any) -> str:
    depth = page.file.src_uri.count("/")  # folders between docs/ and the page
    source = "../" * (depth + 1) + "benchmarks/results/"

    def beside(link: re.Match) -> str:  # a quoted section's link to a results file, as the page would write it
        return f"]({source}{link['target']})" if (RESULTS / link["target"]).is_file() else link[0]

    markdown = INCLUDE.sub(lambda m: LOCAL_LINK.sub(beside, section(m["name"], m["heading"], m["part"])), markdown)
    return markdown.replace(f"]({source}", f"]({'../' * depth}{SITE_FOLDER}/")
