"""The cost task's speed-ups: the exact solver's time over the approximator's, same cell."""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import ClassVar

import numpy as np
import pytest
from numpy.typing import ArrayLike
from runnerkit import SPLITS, Exact, FloatArray, context

import lsbench.tasks.cost as cost
from lsbench.approximator import Approximator
from lsbench.operators import lotka_sharpe
from lsbench.tasks.cost import CostOptions, CostTask

# Fake durations (s) of the approximator's calls and of the exact solver's.
APPROXIMATOR_TIME, EXACT_TIME = 1.0, 3.0


class Recorded(Approximator):
    """The exact ζ, recording what it is asked into a shared log."""

    name: ClassVar[str] = "recorded"

    def __init__(self, log: list[tuple[str, FloatArray, FloatArray]]) -> None:
        super().__init__()
        self.log = log

    def predict(self, k: ArrayLike, mu: ArrayLike, a: ArrayLike) -> FloatArray:
        self.log.append(("approximator", np.asarray(k), np.asarray(mu)))
        return lotka_sharpe(k, mu, a)


@pytest.fixture
def log(monkeypatch: pytest.MonkeyPatch) -> list[tuple[str, FloatArray, FloatArray]]:
    """Calls of the approximator and of the cost task's exact solver, in order, on a fake
    clock: a call takes APPROXIMATOR_TIME, or EXACT_TIME when it is the exact solver's."""
    calls: list[tuple[str, FloatArray, FloatArray]] = []

    def exact(k: ArrayLike, mu: ArrayLike, a: ArrayLike) -> FloatArray:
        calls.append(("exact", np.asarray(k), np.asarray(mu)))
        return lotka_sharpe(k, mu, a)

    def timed(call: Callable[[], object]) -> float:
        before = sum(c[0] == "exact" for c in calls)
        call()
        return EXACT_TIME if sum(c[0] == "exact" for c in calls) > before else APPROXIMATOR_TIME

    monkeypatch.setattr(cost, "lotka_sharpe", exact)
    monkeypatch.setattr(cost, "_timed", timed)
    return calls


OPTIONS = CostOptions(warmup=1, repeats=4, throughput_batch=40, throughput_repeats=2,
                      time_budget_s=1e3, probe_batch=8)


def test_speedups_are_the_exact_time_over_the_approximators(
        log: list[tuple[str, FloatArray, FloatArray]]) -> None:
    metrics = {m.name: m for m in CostTask(OPTIONS).run(Recorded(log), context(), 0)}
    ratio = EXACT_TIME / APPROXIMATOR_TIME
    assert metrics["speedup_batch1"].value == pytest.approx(ratio)
    assert metrics["speedup_large"].value == pytest.approx(ratio)
    assert metrics["speedup_batch1"].better == metrics["speedup_large"].better == "higher"
    assert metrics["exact_latency_batch1_s"].value == pytest.approx(EXACT_TIME)
    assert metrics["latency_batch1_s"].value == pytest.approx(APPROXIMATOR_TIME)
    batch = metrics["throughput_batch"].value
    assert metrics["exact_throughput_per_s"].value == pytest.approx(batch / EXACT_TIME)
    assert metrics["throughput_per_s"].value == pytest.approx(batch / APPROXIMATOR_TIME)


def test_the_exact_solver_runs_on_the_same_inputs_right_after_each_timed_call(
        log: list[tuple[str, FloatArray, FloatArray]]) -> None:
    metrics = {m.name: m.value for m in CostTask(OPTIONS).run(Recorded(log), context(), 0)}
    batch = int(metrics["throughput_batch"])
    for size, pairs in ((1, int(metrics["latency_repeats"])),
                        (batch, int(metrics["throughput_repeats"]))):
        sized = [c for c in log if c[1].shape[0] == size]
        # The large batch's last call is the traced-memory one, untimed; before it, the
        # last 2 x pairs calls of this size are the timed ones, alternating.
        tail = sized[:-1][-2 * pairs:] if size == batch else sized[-2 * pairs:]
        assert [c[0] for c in tail] == ["approximator", "exact"] * pairs, size
        for (_, k, mu), (_, k_exact, mu_exact) in zip(tail[::2], tail[1::2], strict=True):
            np.testing.assert_array_equal(k, k_exact)
            np.testing.assert_array_equal(mu, mu_exact)
    assert batch == 40 and int(metrics["throughput_repeats"]) == 2


def test_the_reference_speedups_are_positive_and_near_one() -> None:
    # Not a timing assertion: the exact solver against itself is ~1 whenever both were
    # timed on the same inputs; [0.2, 5] leaves room for any machine's noise.
    options = CostOptions(warmup=1, repeats=5, throughput_batch=24, throughput_repeats=2)
    metrics = {m.name: m.value for m in CostTask(options).run(Exact(), context(), 0)}
    for name in ("speedup_batch1", "speedup_large"):
        assert math.isfinite(metrics[name]) and metrics[name] > 0, name
        assert 0.2 <= metrics[name] <= 5.0, (name, metrics[name])
    assert metrics["throughput_batch"] == SPLITS["test"].zeta.size


def test_the_speedups_lead_the_cost_headline() -> None:
    specs = {s.name: s for s in CostTask.metrics}
    assert (specs["speedup_batch1"].headline, specs["speedup_large"].headline) == (40, 41)
    assert specs["speedup_batch1"].title == "speed-up (batch 1)"
    assert specs["speedup_large"].title == "speed-up (large batch)"
    for name in ("speedup_batch1", "speedup_large"):
        assert specs[name].better == "higher" and "> 1 means faster" in specs[name].help
        assert specs[name].tolerance is not None and not specs[name].tolerance.judged
    # Latency and throughput stay in the headline, after the speed-ups.
    assert specs["latency_batch1_s"].headline == 42 and specs["throughput_per_s"].headline == 43
    assert CostTask.version == "4"
