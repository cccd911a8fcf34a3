"""Runner overhead per cell: a synthetic suite of 200 cheap cells.

The baseline runs the same tasks directly (no expansion, provenance, validation or
store); the runner runs them through :func:`lsbench.execution.runner.run_suite` into a fresh
SQLite store (WAL, one transaction per cell, records validated on write). The
overhead per cell is ``(runner - baseline) / 200``, both measured in this process.

Run as a script (``python benchmarks/bench_runner_overhead.py``) for the figures, or
through pytest-benchmark (``pytest benchmarks/bench_runner_overhead.py
--benchmark-only``).
"""

from __future__ import annotations

import hashlib
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from lsbench.approximator import Approximator
from lsbench.control.scenarios import BUILTIN_SCENARIO_MAP
from lsbench.data.families import sample_paper_family
from lsbench.execution.fitting import FIT_CACHE
from lsbench.execution.plan import Cell, expand
from lsbench.execution.runner import run_suite
from lsbench.grid import age_grid
from lsbench.operators import lotka_sharpe
from lsbench.plugins import get_registry
from lsbench.storage.store import Store
from lsbench.suites import Suite
from lsbench.tasks import TaskContext, make_task

FloatArray = NDArray[np.float64]
CELLS = 200


@dataclass(frozen=True)
class Split:
    a: FloatArray
    k: FloatArray
    mu: FloatArray
    zeta: FloatArray
    content_hash: str


def _split(size: int, seed: int) -> Split:
    grid = age_grid(1.0, 41)
    sample = sample_paper_family(size, seed, grid)
    zeta = lotka_sharpe(sample.k, sample.mu, grid)
    return Split(grid.a, sample.k, sample.mu, zeta,
                 hashlib.sha256(sample.k.tobytes() + zeta.tobytes()).hexdigest())


class Constant(Approximator):
    name = "constant"

    def predict(self, k: ArrayLike, mu: ArrayLike, a: ArrayLike) -> FloatArray:
        return np.ones(np.shape(k)[0])


SPLITS = {"test": _split(8, 0)}
SUITE = Suite.model_validate({
    "name": "overhead", "reference": "constant",
    "dataset": {"n": 41, "splits": {"test": {}}, "train_split": None, "val_split": None},
    "approximators": [{"name": "constant"}],
    "tasks": [{"name": "accuracy"}],
    "seeds": list(range(CELLS)),
})


def cells() -> list[Cell]:
    return expand(SUITE, registry=get_registry(), approximators=[Constant], splits=SPLITS)


def baseline(work: list[Cell]) -> None:
    for cell in work:
        context = TaskContext(suite=cell.suite, task=cell.task, approximator=cell.approximator,
                              splits=SPLITS, scenarios=BUILTIN_SCENARIO_MAP,
                              fit_time_s=0.0)
        make_task(cell.task, cell.task_class).run(Constant(seed=cell.seed), context, cell.seed)


def through_runner(work: list[Cell], folder: Path) -> None:
    FIT_CACHE.clear()
    with Store(folder / f"{time.perf_counter_ns()}.sqlite") as store:
        summary = run_suite(work, store)
    assert summary.ran == CELLS and summary.exit_code == 0


def measure(repeats: int = 5) -> dict[str, float]:
    work = cells()
    with tempfile.TemporaryDirectory() as tmp:
        base, run = [], []
        for _ in range(repeats):  # interleaved, so drift affects both alike
            start = time.perf_counter()
            baseline(work)
            base.append(time.perf_counter() - start)
            start = time.perf_counter()
            through_runner(work, Path(tmp))
            run.append(time.perf_counter() - start)
    b, r = min(base), min(run)
    return {"baseline_s": b, "runner_s": r, "ratio": r / b,
            "overhead_ms_per_cell": 1e3 * (r - b) / CELLS}


def test_runner_overhead(benchmark: Any, tmp_path: Path) -> None:
    work = cells()
    benchmark.pedantic(through_runner, args=(work, tmp_path), rounds=3, iterations=1)


def test_baseline(benchmark: Any) -> None:
    work = cells()
    benchmark.pedantic(baseline, args=(work,), rounds=3, iterations=1)


if __name__ == "__main__":
    figures = measure()
    print(f"{CELLS} cells: baseline {figures['baseline_s']:.3f} s, runner "
          f"{figures['runner_s']:.3f} s (x{figures['ratio']:.2f}); overhead "
          f"{figures['overhead_ms_per_cell']:.2f} ms per cell")
