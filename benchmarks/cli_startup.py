"""Benchmark: wall time of ``covermove --help`` (the CLI imports its heavy modules lazily).

Writes ``benchmarks/results/cli_startup.md``: the median and the maximum of 15 runs in fresh processes.
"""

from __future__ import annotations

import os
import statistics
import subprocess
import sys
import time
from pathlib import Path

RESULTS = Path(__file__).parent / "results" / "cli_startup.md"
RUNS = 15


def main() -> None:
    command = [sys.executable, "-m", "covermove.cli", "--help"]
    subprocess.run(command, check=True, capture_output=True)  # warm the file cache
    times = []
    for _ in range(RUNS):
        start = time.perf_counter()
        subprocess.run(command, check=True, capture_output=True)
        times.append(time.perf_counter() - start)
    text = (
        "## CLI start-up\n\n"
        f"Measured {time.strftime('%Y-%m-%d')} on {os.cpu_count()} cores; `python benchmarks/cli_startup.py`. "
        f"`covermove --help` in a fresh process, {RUNS} runs: median {statistics.median(times):.3f} s, "
        f"max {max(times):.3f} s (target < 0.5 s).\n"
    )
    RESULTS.parent.mkdir(parents=True, exist_ok=True)
    tmp = RESULTS.with_suffix(".tmp")
    tmp.write_text(text)
    os.replace(tmp, RESULTS)
    print(text)


if __name__ == "__main__":
    main()
