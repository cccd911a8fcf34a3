"""Per-step time attribution of the loop tasks: predict's time against lsbench's own."""

from __future__ import annotations

import time
from typing import ClassVar

import numpy as np
import pytest
from numpy.typing import ArrayLike, NDArray

from lsbench.approximator import Approximator
from lsbench.operators import lotka_sharpe
from lsbench.tasks import TaskContext
from lsbench.tasks.adaptive import AdaptiveOptions, AdaptiveTask
from lsbench.tasks.closed_loop import ClosedLoopOptions, ClosedLoopTask
from lsbench.tasks.timing import LoopClock, loop_time_metrics

PAUSE = 2e-3


class Slow(Approximator):
    """The exact ζ after a fixed pause: every call costs at least PAUSE seconds."""

    name: ClassVar[str] = "slow"

    def predict(self, k: ArrayLike, mu: ArrayLike, a: ArrayLike) -> NDArray[np.float64]:
        time.sleep(PAUSE)
        return lotka_sharpe(k, mu, a)


def _by_name(metrics):
    return {f"{m.split}:{m.name}": m.value for m in metrics}


def test_adaptive_task_attributes_the_pause_to_predict(task_context: TaskContext) -> None:
    opts = AdaptiveOptions(n=51, horizon=0.4)  # 20 steps, 21 calls
    m = _by_name(AdaptiveTask(opts).run(Slow(), task_context, 0))
    # Figure 6 runs in the cases' batch: its times are its share of the batch's, whose
    # one call per step (Figure 6 is asked at every step) pauses at least PAUSE.
    loops, steps = 1 + opts.plants * opts.estimates, 20
    assert m["figure6:predict_time_per_step"] * loops * steps >= (steps + 1) * PAUSE
    assert m["figure6:harness_time_per_step"] >= 0.0
    total = m["figure6:predict_time_per_step"] + m["figure6:harness_time_per_step"]
    assert total == pytest.approx(m["figure6:seconds_per_step"], rel=1e-9)


def test_closed_loop_task_reports_both_per_model(task_context: TaskContext) -> None:
    opts = ClosedLoopOptions(plants=0, n=51, horizon=1.0, certificate=False)
    m = _by_name(ClosedLoopTask(opts).run(Slow(), task_context, 0))
    steps = 2 * 2 * 50  # two cases, two controllers, 50 steps each
    # The reduced runs last until the exact loop settles: the median of two cases' horizons
    # is their mean, so they take that over the horizon as many steps.
    longer = m["None:read_horizon_median"] / opts.horizon
    for model, scale in (("reduced", longer), ("pde", 1.0)):
        # predict is called once per case: two pauses over the model's steps.
        assert m[f"{model}:predict_time_per_step"] >= 2 * PAUSE / (steps * scale)
        assert m[f"{model}:harness_time_per_step"] > 0.0


def test_loop_clock_counts_calls_and_failures() -> None:
    def broken(k, mu, a):
        raise RuntimeError("boom")

    clock = LoopClock(broken)
    with clock.loop(), pytest.raises(RuntimeError):
        clock(np.ones((1, 3)), np.ones((1, 3)), np.linspace(0, 1, 3))
    assert clock.calls == 1 and 0.0 <= clock.predict_seconds <= clock.loop_seconds
    out = {m.name: m for m in loop_time_metrics(1.0, 0.25, 10, split="pde")}
    assert out["predict_time_per_step"].value == pytest.approx(0.025)
    assert out["harness_time_per_step"].value == pytest.approx(0.075)
    assert out["harness_time_per_step"].split == "pde"
