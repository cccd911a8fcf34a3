"""Per-cell cost of the executors: 200 cheap cells through `lsbench run`, one run each.

A local plugin file provides a numeric approximator (the exact solver); the suite has
one accuracy task on 12 cases at n = 41 and 200 seeds, so nearly all the time is the
runner's: expansion, provenance, validation, the store, and for the process and Dask
executors the start-up of their worker processes (included in the figures).

    python benchmarks/runner_executors.py
"""

from __future__ import annotations

import json
import tempfile
import time
from pathlib import Path

from lsbench.cli import main

CELLS = 200
PLUGIN = '''
import numpy as np
from lsbench.approximator import Approximator
from lsbench.hookspecs import hookimpl
from lsbench.operators import lotka_sharpe


class Cheap(Approximator):
    name = "cheap"

    def predict(self, k, mu, a):
        return np.asarray(lotka_sharpe(k, mu, a), dtype=np.float64)


@hookimpl
def register_approximators(register):
    register(Cheap)
'''


def suite(folder: Path) -> Path:
    path = folder / "cheap.json"
    path.write_text(json.dumps({
        "name": "cheap", "reference": "cheap",
        "dataset": {"n": 41, "splits": {"test": {"size": 12}}, "train_split": None,
                    "val_split": None},
        "approximators": [{"name": "cheap"}], "tasks": [{"name": "accuracy"}],
        "seeds": list(range(CELLS)),
    }))
    return path


def timed(args: list[str]) -> float:
    start = time.perf_counter()
    assert main(args) == 0
    return time.perf_counter() - start


def measure() -> dict[str, float]:
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        plugin = folder / "cheap_plugin.py"
        plugin.write_text(PLUGIN)
        base = ["run", "--suite", str(suite(folder)), "--plugin", str(plugin), "--no-progress"]
        runs = {
            "in-process": [],
            "2 worker processes": ["--workers", "2"],
            "dask LocalCluster (2 workers)": ["--executor", "dask", "--workers", "2"],
        }
        return {name: 1e3 * timed([*base, "--store", str(folder / f"{i}.sqlite"), *extra])
                / CELLS for i, (name, extra) in enumerate(runs.items())}


if __name__ == "__main__":
    for name, ms in measure().items():
        print(f"{name:>32}: {ms:6.2f} ms per cell (start-up included)")
