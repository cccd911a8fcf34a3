"""Wall time of ``lsbench publish`` for one suite of a results store (target: ≤ 30 s for
the paper suite's store on 2 cores).

Usage: ``python benchmarks/bench_publish.py --store STORE [--suite paper] [--repeat 2]``.
Each repeat publishes into a fresh temporary folder in a fresh process, so the interval
memo starts empty; prints every wall time and the median.
"""

from __future__ import annotations

import argparse
import statistics
import subprocess
import sys
import tempfile
import time


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--store", required=True, help="the results store to publish")
    parser.add_argument("--suite", default="paper", help="the suite to publish [paper]")
    parser.add_argument("--repeat", type=int, default=2, help="fresh processes [2]")
    parser.add_argument("--target", type=float, default=30.0, help="seconds [30]")
    args = parser.parse_args()
    times = []
    for _ in range(args.repeat):
        with tempfile.TemporaryDirectory() as out:
            start = time.perf_counter()
            subprocess.run([sys.executable, "-m", "lsbench.cli", "publish", "--store",
                            args.store, "--suite", args.suite, "--out", out],
                           check=True, capture_output=True)
            times.append(time.perf_counter() - start)
    median = statistics.median(times)
    print(f"publish {args.suite}: " + ", ".join(f"{t:.1f} s" for t in times)
          + f"; median {median:.1f} s (target ≤ {args.target:g} s)")
    return 0 if median <= args.target else 1


if __name__ == "__main__":
    raise SystemExit(main())
