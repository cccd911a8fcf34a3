"""Where a loop's time goes: inside the approximator's ``predict`` or in lsbench's own code.

The closed-loop and adaptive tasks report, per loop step, ``predict_time_per_step``
(wall time inside ``predict``, the approximator's cost) and ``harness_time_per_step``
(the rest of the loop: plant, update laws, controller; lsbench's cost), so that a slow
cell says whose time it spent.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager

import numpy as np
from numpy.typing import NDArray

from lsbench.components import Metric

__all__ = ["LoopClock", "loop_time_metrics"]

FloatArray = NDArray[np.float64]
ZetaFn = Callable[[FloatArray, FloatArray, FloatArray], FloatArray]


def loop_time_metrics(loop_seconds: float, predict_seconds: float, steps: int,
                      split: str | None = None) -> list[Metric]:
    """``predict_time_per_step`` and ``harness_time_per_step`` (s) over ``steps`` steps."""
    steps = max(int(steps), 1)
    harness = max(loop_seconds - predict_seconds, 0.0)
    return [
        Metric(name="predict_time_per_step", value=predict_seconds / steps, unit="s",
               split=split),
        Metric(name="harness_time_per_step", value=harness / steps, unit="s", split=split),
    ]


class LoopClock:
    """Wraps a ζ̂ function and times it; :meth:`loop` times the loop around it.

    >>> clock = LoopClock(predict)
    >>> with clock.loop():
    ...     run_the_loop(clock)            # calls clock(k, mu, a)
    >>> clock.metrics(steps, split="pde")
    """

    def __init__(self, fn: ZetaFn) -> None:
        self.fn = fn
        self.predict_seconds = 0.0
        self.loop_seconds = 0.0
        self.calls = 0

    def __call__(self, k: FloatArray, mu: FloatArray, a: FloatArray) -> FloatArray:
        start = time.perf_counter()
        try:
            return self.fn(k, mu, a)
        finally:
            self.predict_seconds += time.perf_counter() - start
            self.calls += 1

    @contextmanager
    def loop(self) -> Iterator[None]:
        start = time.perf_counter()
        try:
            yield
        finally:
            self.loop_seconds += time.perf_counter() - start

    def metrics(self, steps: int, split: str | None = None) -> list[Metric]:
        return loop_time_metrics(self.loop_seconds, self.predict_seconds, steps, split)
