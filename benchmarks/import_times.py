"""Start-up cost of lsbench: median wall time of fresh processes.

Each command runs ``--repeat`` times (default 10) in a new interpreter, so nothing is
cached in memory; the script prints the median and the target of each.
Run: ``python benchmarks/import_times.py [--repeat N] [--json]``.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import time
from pathlib import Path

BIN = Path(sys.executable).parent
# (label, argv, target in seconds)
COMMANDS: list[tuple[str, list[str], float]] = [
    ("python -c pass", [sys.executable, "-c", "pass"], float("inf")),
    ("import lsbench.approximator", [sys.executable, "-c", "import lsbench.approximator"], 0.150),
    ("import lsbench", [sys.executable, "-c", "import lsbench"], 0.150),
    ("lsbench --help", [str(BIN / "lsbench"), "--help"], 0.300),
    ("lsbench list", [str(BIN / "lsbench"), "list"], 1.0),
]


def median_time(argv: list[str], repeat: int) -> float:
    """Median wall time of ``repeat`` fresh runs of ``argv`` (seconds)."""
    times = []
    env = {**os.environ, "PYTHONDONTWRITEBYTECODE": "0"}
    subprocess.run(argv, check=True, capture_output=True, env=env)  # warm the bytecode cache
    for _ in range(repeat):
        start = time.perf_counter()
        subprocess.run(argv, check=True, capture_output=True, env=env)
        times.append(time.perf_counter() - start)
    return statistics.median(times)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=10, help="fresh processes per command")
    parser.add_argument("--json", action="store_true", help="print JSON instead of a table")
    args = parser.parse_args()
    rows = []
    for label, argv, target in COMMANDS:
        seconds = median_time(argv, args.repeat)
        rows.append({"command": label, "median_s": seconds, "target_s": target,
                     "ok": seconds <= target})
    if args.json:
        print(json.dumps(rows, indent=2))
    else:
        for row in rows:
            finite = row["target_s"] != float("inf")
            target = f"  (target ≤ {row['target_s']:.3f} s)" if finite else ""
            print(f"{row['command']:<30} {row['median_s'] * 1e3:8.1f} ms{target}")
    return 0 if all(row["ok"] for row in rows) else 1


if __name__ == "__main__":
    raise SystemExit(main())
