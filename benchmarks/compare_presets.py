"""Benchmark: the cost table of ``covermove compare M1 M2 M3`` (exact, baseline, full-speed; 3 robots, reference
placements, integer speeds), measured and written to ``benchmarks/results/compare.md``.

The costs are exact replays through the cost model, so they do not depend on the machine; the solve times do.
"""

from __future__ import annotations

import os
import platform
import tempfile
import time
from pathlib import Path

from covermove.compare import compare
from covermove.files import write_text_atomic

RESULTS = Path(__file__).parent / "results" / "compare.md"
SCENARIOS = ("M1", "M2", "M3")
METHODS = ("exact", "baseline", "full-speed")


def main() -> None:
    load = os.getloadavg()[0]
    with tempfile.TemporaryDirectory() as folder:
        compare(SCENARIOS, METHODS, out=Path(folder), figures=False)
        table = (Path(folder) / "costs.md").read_text(encoding="utf-8")
    text = (
        "## Method comparison\n\n"
        f"Measured {time.strftime('%Y-%m-%d')} on {os.cpu_count()} cores ({platform.machine()}), load average "
        f"{load:.1f}; `python benchmarks/compare_presets.py`, which runs `covermove compare {' '.join(SCENARIOS)} "
        f"--methods {','.join(METHODS)}`: 3 robots, the reference placements, integer speeds. Costs are replays "
        "through the cost model (the same on any machine); solve times include the first call's set-up.\n\n"
        "### The cost table\n\n" + table
    )
    write_text_atomic(RESULTS, text)
    print(text)


if __name__ == "__main__":
    main()
