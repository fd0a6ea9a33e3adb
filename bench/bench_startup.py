"""CLI start-up: `quatanim --version` and `quatanim validate` on a small file against
`python -c "import numpy, click"` (the floor for a numpy + click tool), median of N runs.

Run: .venv/bin/python bench/bench_startup.py [--runs 20]
"""

from __future__ import annotations

import argparse
import statistics
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
PY = sys.executable
QUATANIM = str(ROOT / ".venv" / "bin" / "quatanim")
SMALL = str(ROOT / "samples" / "spin.csv")


def median_seconds(cmd: list[str], runs: int) -> float:
    times = []
    for _ in range(runs):
        start = time.perf_counter()
        subprocess.run(cmd, capture_output=True, check=False)
        times.append(time.perf_counter() - start)
    return statistics.median(times)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=20)
    args = parser.parse_args()
    base = median_seconds([PY, "-c", "import numpy, click"], args.runs)
    rows = [
        ("python -c 'import numpy, click'", base),
        ("quatanim --version", median_seconds([QUATANIM, "--version"], args.runs)),
        (
            "quatanim validate spin.csv --input-fps 24",
            median_seconds([QUATANIM, "validate", SMALL, "--input-fps", "24"], args.runs),
        ),
    ]
    print(f"# bench_startup: {' '.join(sys.argv)} (median of {args.runs} runs)")
    print("| command | median ms | ratio to import numpy, click |")
    print("|---|---:|---:|")
    for name, seconds in rows:
        print(f"| {name} | {1000 * seconds:.0f} | {seconds / base:.2f} |")


if __name__ == "__main__":
    main()
