"""What the compiled kernel's first call costs a fresh process: cold cache, warm cache, no JIT.

Usage: ``.venv/bin/python benchmarks/bench_jit_cache.py [--repeats 3]``

Each figure is one fresh Python process timing its first ``lotka_sharpe`` call at batch 1
(``import lsbench`` and the data are outside the timing). ``cold``: numba's cache in an
empty folder (``NUMBA_CACHE_DIR``), so the kernels compile and are written there;
``warm``: the same folder again, so they load; ``default``: numba's own cache location
(``__pycache__`` beside ``lsbench/_compiled.py``, else numba's user-wide cache);
``no jit``: ``LSBENCH_NO_JIT=1``, the numpy path. ``import numba`` alone is timed too,
since every first call with the kernel pays it. Medians over the repeats, in seconds,
then the median of the next 200 calls of that process, with numba's cache hits and
misses of the last process.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

_FIRST_CALL = """
import json, time
import numpy as np
from lsbench import operators
from lsbench.grid import age_grid
grid = age_grid()
a = grid.a
k = 0.6 + 2.5 * np.exp(-((a - 0.2) ** 2) / (2 * 0.1**2))
mu = 0.05 + 0.1 * np.exp(-4 * a) + 0.1 * a**2
start = time.perf_counter()
operators.lotka_sharpe(k, mu, a)
first = time.perf_counter() - start
times = []
for _ in range(200):
    start = time.perf_counter()
    operators.lotka_sharpe(k, mu, a)
    times.append(time.perf_counter() - start)
out = {"first": first, "then": sorted(times)[100], "jit": operators._compiled_solve() is not None}
if out["jit"]:
    import sys
    sys.path.insert(0, TESTS)
    from jitkit import cache_stats
    out["stats"] = cache_stats()
print(json.dumps(out))
""".replace("TESTS", repr(str(Path(__file__).resolve().parents[1] / "tests")))

_IMPORT_NUMBA = """
import json, time
start = time.perf_counter()
import numba
print(json.dumps({"first": time.perf_counter() - start}))
"""


def _process(code: str, **env: str) -> dict[str, object]:
    out = subprocess.run([sys.executable, "-c", code], check=True, capture_output=True,
                         text=True, env={**os.environ, **env}).stdout
    return dict(json.loads(out.splitlines()[-1]))


def _cases(repeats: int) -> dict[str, list[dict[str, object]]]:
    runs: dict[str, list[dict[str, object]]] = {
        "cold": [], "warm": [], "default": [], "no jit": [], "import numba": []}
    for _ in range(repeats):
        # Round-robin, so that a change of load on the machine touches every case alike.
        with tempfile.TemporaryDirectory() as cache:
            runs["cold"].append(_process(_FIRST_CALL, NUMBA_CACHE_DIR=cache))
            runs["warm"].append(_process(_FIRST_CALL, NUMBA_CACHE_DIR=cache))
        runs["default"].append(_process(_FIRST_CALL))
        runs["no jit"].append(_process(_FIRST_CALL, LSBENCH_NO_JIT="1"))
        runs["import numba"].append(_process(_IMPORT_NUMBA))
    return runs


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args()
    runs = _cases(args.repeats)
    print(f"first lotka_sharpe call in a fresh process (median of {args.repeats}):")
    for name, results in runs.items():
        first = statistics.median(float(str(r["first"])) for r in results)
        line = f"  {name:>12}: {first:8.3f} s"
        if "then" in results[-1]:
            then = statistics.median(float(str(r["then"])) for r in results)
            line += f"   (then {1e6 * then:6.1f} µs a call)"
        stats = results[-1].get("stats")
        if isinstance(stats, dict):
            line += "   " + ", ".join(
                f"{kernel}: {s['hits']} hit / {s['misses']} miss" for kernel, s in stats.items())
            line += f"   cache {next(iter(stats.values()))['path']}"
        print(line)


if __name__ == "__main__":
    main()
