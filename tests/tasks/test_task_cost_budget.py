"""The cost task measures within a time budget and records the batch and repeats it used."""

from __future__ import annotations

import time
from typing import ClassVar

import numpy as np
from numpy.typing import ArrayLike, NDArray

from lsbench.approximator import Approximator
from lsbench.control.scenarios import BUILTIN_SCENARIO_MAP
from lsbench.operators import lotka_sharpe
from lsbench.suites import Suite
from lsbench.tasks import TaskContext
from lsbench.tasks.cost import CostOptions, CostTask

PER_CASE = 1e-3


class Sluggish(Approximator):
    """The exact ζ after ``PER_CASE`` seconds per case: its cost per case is known."""

    name: ClassVar[str] = "sluggish"
    device_name = "cuda:Imaginary GPU"

    def predict(self, k: ArrayLike, mu: ArrayLike, a: ArrayLike) -> NDArray[np.float64]:
        k_ = np.asarray(k)
        time.sleep(PER_CASE * k_.shape[0])
        return lotka_sharpe(k_, mu, a)


def _context(max_cases: int | None = None) -> TaskContext:
    from lsbench.data.families import sample_paper_family
    from lsbench.grid import age_grid

    suite = Suite.model_validate({
        "name": "t", "reference": "sluggish",
        "dataset": {"n": 51, "splits": {"train": {}, "val": {}, "test": {}}},
        "approximators": [{"name": "sluggish", **({"max_cases": max_cases} if max_cases else {})}],
        "tasks": [{"name": "cost"}]})
    grid = age_grid(1.0, 51)
    draw = sample_paper_family(16, 0, grid)

    class Split:
        a, k, mu = grid.a, draw.k, draw.mu
        zeta = lotka_sharpe(draw.k, draw.mu, grid)
        content_hash = "x"

    return TaskContext(suite=suite, task=suite.tasks[0], approximator=suite.approximators[0],
                       splits={"test": Split()}, scenarios=BUILTIN_SCENARIO_MAP)


def test_the_throughput_batch_is_cut_to_fit_the_budget() -> None:
    budget, repeats = 0.2, 2
    options = CostOptions(warmup=0, repeats=5, throughput_batch=10_000,
                          throughput_repeats=repeats, time_budget_s=budget, probe_batch=8)
    metrics = {m.name: m for m in CostTask(options).run(Sluggish(), _context(), 0)}
    batch = metrics["throughput_batch"].value
    # The probe saw at least PER_CASE per case, so the batch cannot exceed what fits.
    assert 8 <= batch <= budget / (repeats * PER_CASE)
    assert 1 <= metrics["throughput_repeats"].value <= repeats
    assert metrics["throughput_per_s"].value <= 1 / PER_CASE
    assert 1 <= metrics["latency_repeats"].value <= 5


def test_a_cheap_approximator_gets_the_full_batch_and_repeats() -> None:
    class Exact(Sluggish):
        def predict(self, k: ArrayLike, mu: ArrayLike, a: ArrayLike) -> NDArray[np.float64]:
            return lotka_sharpe(k, mu, a)

    options = CostOptions(warmup=1, repeats=4, throughput_batch=200, throughput_repeats=2)
    metrics = {m.name: m.value for m in CostTask(options).run(Exact(), _context(), 0)}
    assert metrics["throughput_batch"] == 200
    assert metrics["throughput_repeats"] == 2
    assert metrics["latency_repeats"] == 4


def test_the_device_is_recorded_with_its_name() -> None:
    options = CostOptions(warmup=0, repeats=1, throughput_batch=4, throughput_repeats=1)
    metrics = CostTask(options).run(Sluggish(), _context(max_cases=4), 0)
    device = next(m for m in metrics if m.name == "device")
    assert device.value == 1.0 and device.split == "cuda:Imaginary GPU"
    assert next(m for m in metrics if m.name == "throughput_batch").value == 4
