"""The main job end to end: ``lsbench run --suite quick --workers 2`` from an empty store
and data cache, its wall and CPU time, and its five slowest cells and fits.

Both the store and the data cache (``LSBENCH_DATA``) live in a fresh temporary folder,
so every split is built and every learned approximator trained, as on a fresh clone.
The CPU time is that of the run's whole process tree (the command and its worker
processes, waited for: ``RUSAGE_CHILDREN``). Run as a script::

    python benchmarks/bench_quick_suite.py [--suite quick] [--workers 2] [--timeout 1200]

It is not collected by pytest (the whole run takes minutes); the README's figure for
``make run`` comes from it. Other load on the machine's cores shows in the wall time.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

__all__ = ["main", "slowest"]


def slowest(cells: list[dict[str, Any]], count: int = 5) -> tuple[list[dict[str, Any]],
                                                                  list[dict[str, Any]]]:
    """The ``count`` slowest task cells and the ``count`` slowest fits of the run's
    summary records (``lsbench run --format json``'s ``cells``), slowest first."""
    def seconds(row: dict[str, Any]) -> float:
        return float(row.get("seconds") or 0.0)

    tasks = [c for c in cells if c.get("task") != "(fit)"]
    fits = [c for c in cells if c.get("task") == "(fit)"]
    return (sorted(tasks, key=seconds, reverse=True)[:count],
            sorted(fits, key=seconds, reverse=True)[:count])


def _run(suite: str, workers: int, timeout: float, folder: Path) -> tuple[dict[str, Any], float,
                                                                           float, int]:
    env = {**os.environ, "LSBENCH_DATA": str(folder / "data"),
           "LSBENCH_STORE": str(folder / "store.sqlite")}
    command = [sys.executable, "-m", "lsbench.cli", "run", "--suite", suite, "--workers",
               str(workers), "--store", str(folder / "store.sqlite"), "--format", "json",
               "--quiet"]
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    start = time.perf_counter()
    # A session of its own: on --timeout the run's workers are killed with it.
    with subprocess.Popen(command, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                          text=True, start_new_session=True) as process:
        try:
            stdout, stderr = process.communicate(timeout=timeout)
        except subprocess.TimeoutExpired:
            os.killpg(process.pid, signal.SIGKILL)
            process.communicate()
            print(f"the run passed --timeout {timeout:g} s and was killed", file=sys.stderr)
            return {"cells": []}, time.perf_counter() - start, 0.0, 124
    done = subprocess.CompletedProcess(command, process.returncode, stdout, stderr)
    wall = time.perf_counter() - start
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    if done.stderr.strip():
        print(done.stderr.strip()[-2000:], file=sys.stderr)
    try:
        payload = json.loads(done.stdout)
    except json.JSONDecodeError:
        payload = {"cells": []}
    return payload, wall, cpu, done.returncode


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--suite", default="quick")
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--timeout", type=float, default=1200.0,
                        help="seconds before the run is killed")
    parser.add_argument("--keep", type=Path, help="keep the store and data cache here "
                        "(an empty or new folder) instead of a temporary one")
    args = parser.parse_args(argv)
    if args.keep is not None and args.keep.exists() and any(args.keep.iterdir()):
        # A stored cell or a built split would be skipped: the run would not be a fresh one.
        parser.error(f"--keep {args.keep}: not an empty folder")
    with tempfile.TemporaryDirectory(prefix="lsbench-quick-") as tmp:
        folder = args.keep or Path(tmp)
        folder.mkdir(parents=True, exist_ok=True)
        payload, wall, cpu, code = _run(args.suite, args.workers, args.timeout, folder)
    tasks, fits = slowest(payload.get("cells", []))
    print(f"lsbench run --suite {args.suite} --workers {args.workers} (empty store and data "
          f"cache): {wall:.1f} s wall ({wall / 60:.2f} min), {cpu:.1f} s CPU "
          f"({cpu / 60:.2f} min), exit code {code}, {os.cpu_count()} CPUs")
    print("five slowest cells:")
    for row in tasks:
        print(f"  {row['approximator']:<14} {row['task']:<12} {float(row['seconds']):8.1f} s")
    print("five slowest fits:")
    for row in fits:
        print(f"  {row['approximator']:<14} {'(fit)':<12} {float(row['seconds']):8.1f} s")
    return code


if __name__ == "__main__":
    sys.exit(main())
