"""Start-up cost of lsbench: median wall time of fresh processes.

Each command runs ``--repeat`` times (default 10) in a new interpreter, so nothing is
cached in memory; the script prints the median and the target of each. With
``--baseline BIN`` (the ``bin/`` folder of another virtualenv, e.g. one with an older
lsbench installed) both are measured, interleaved run by run so that machine noise hits
them alike, and the ratio baseline / current is printed.

Run: ``python benchmarks/import_times.py [--repeat N] [--baseline BIN] [--json]``.
"""

from __future__ import annotations

import argparse
import json
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

# (label, argv after the bin folder's python or console script, target in seconds)
COMMANDS: list[tuple[str, list[str], float]] = [
    ("python -c pass", ["python", "-c", "pass"], float("inf")),
    ("import lsbench.approximator", ["python", "-c", "import lsbench.approximator"], 0.150),
    ("import lsbench", ["python", "-c", "import lsbench"], 0.150),
    ("lsbench --help", ["lsbench", "--help"], 0.300),
    ("lsbench list", ["lsbench", "list"], 1.0),
]


def _argv(bin_dir: Path, argv: list[str]) -> list[str]:
    return [str(bin_dir / argv[0]), *argv[1:]]


def _once(argv: list[str]) -> float:
    start = time.perf_counter()
    # From a neutral folder: `python -c` puts the working directory first on sys.path,
    # which would import a source tree found there instead of the installed one.
    subprocess.run(argv, check=True, capture_output=True, cwd=tempfile.gettempdir())
    return time.perf_counter() - start


def measure(bins: list[Path], argv: list[str], repeat: int) -> list[float]:
    """Median wall time (s) of ``argv`` under each bin folder, runs interleaved."""
    for bin_dir in bins:
        _once(_argv(bin_dir, argv))  # warm the bytecode and page caches
    samples: list[list[float]] = [[] for _ in bins]
    for _ in range(repeat):
        for i, bin_dir in enumerate(bins):
            samples[i].append(_once(_argv(bin_dir, argv)))
    return [statistics.median(s) for s in samples]


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=10, help="fresh processes per command")
    parser.add_argument("--baseline", type=Path, metavar="BIN",
                        help="bin/ folder of a virtualenv to compare against")
    parser.add_argument("--json", action="store_true", help="print JSON instead of a table")
    args = parser.parse_args()
    bins = [Path(sys.executable).parent, *([args.baseline] if args.baseline else [])]
    rows = []
    for label, argv, target in COMMANDS:
        times = measure(bins, argv, args.repeat)
        row = {"command": label, "median_s": times[0], "target_s": target,
               "ok": times[0] <= target}
        if args.baseline:
            row["baseline_s"] = times[1]
            row["speedup"] = times[1] / times[0]
        rows.append(row)
    if args.json:
        print(json.dumps(rows, indent=2))
    else:
        for row in rows:
            finite = row["target_s"] != float("inf")
            target = f"  (target ≤ {row['target_s']:.3f} s)" if finite else ""
            base = (f"  baseline {row['baseline_s'] * 1e3:8.1f} ms, {row['speedup']:.1f}× faster"
                    if args.baseline else "")
            print(f"{row['command']:<30} {row['median_s'] * 1e3:8.1f} ms{base}{target}")
    return 0 if all(row["ok"] for row in rows) else 1


if __name__ == "__main__":
    raise SystemExit(main())
