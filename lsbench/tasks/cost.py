"""The cost task: what an approximator costs to train and to run, on this hardware.

Metrics (the hardware is in every record's provenance):

- ``fit_time_s``: wall time of ``fit`` for this approximator and seed, as the runner
  measured it (absent when the approximator came from a checkpoint);
- ``latency_batch1_s``: the median over ``repeats`` calls of ``predict`` on one case,
  after ``warmup`` calls;
- ``throughput_per_s``: cases per second of ``predict`` on a batch of
  ``throughput_batch`` cases (the best of ``throughput_repeats`` calls, as timeit
  advises: slower calls measure interference, not the code); ``throughput_batch``
  records the batch actually used (smaller when the approximator spec caps cases);
- ``peak_traced_memory_bytes``: peak of Python and numpy allocations during one
  such call (tracemalloc; memory a native library allocates itself, such as
  torch's, is not traced), and ``max_rss_bytes``: the process's resident-set high-water
  mark after it (``getrusage``; process-wide, so an upper bound);
- ``parameter_count``: when the approximator exposes one (an integer attribute or
  method ``parameter_count``, or a torch module in ``module``, ``model`` or ``net``).
"""

from __future__ import annotations

import resource
import sys
import time
import tracemalloc
from collections.abc import Callable
from typing import Annotated, ClassVar

import numpy as np
from numpy.typing import NDArray
from pydantic import Field

from lsbench.approximator import Approximator
from lsbench.results.records import Metric
from lsbench.tasks import TaskBase, TaskContext, TaskOptions, checked_predict

__all__ = ["CostOptions", "CostTask", "parameter_count"]

FloatArray = NDArray[np.float64]


class CostOptions(TaskOptions):
    """Options of :class:`CostTask`."""

    warmup: Annotated[int, Field(ge=0)] = 3
    repeats: Annotated[int, Field(ge=1)] = 25
    throughput_batch: Annotated[int, Field(ge=1)] = 10_000
    throughput_repeats: Annotated[int, Field(ge=1)] = 3


def parameter_count(approximator: Approximator) -> int | None:
    """The approximator's number of trainable parameters, when it exposes one."""
    declared = getattr(approximator, "parameter_count", None)
    if callable(declared):
        declared = declared()
    if isinstance(declared, int | np.integer) and not isinstance(declared, bool):
        return int(declared)
    for attribute in ("module", "model", "net"):
        parameters = getattr(getattr(approximator, attribute, None), "parameters", None)
        if callable(parameters):
            return int(sum(p.numel() for p in parameters()))
    return None


def _max_rss_bytes() -> int:
    usage = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    # Linux reports kibibytes, macOS bytes.
    return int(usage if sys.platform == "darwin" else usage * 1024)


def _timed(call: Callable[[], object]) -> float:
    start = time.perf_counter()
    call()
    return time.perf_counter() - start


class CostTask(TaskBase[CostOptions]):
    """Fit time, latency, throughput, memory and size (see the module docstring)."""

    name: ClassVar[str] = "cost"
    version: ClassVar[str] = "1"
    Options: ClassVar[type[TaskOptions]] = CostOptions


    def run(self, approximator: Approximator, context: TaskContext, seed: int) -> list[Metric]:
        opts = self.options
        a, k, mu, _ = context.cases(context.task.splits[0])
        one_k, one_mu = k[:1], mu[:1]
        for _ in range(opts.warmup):
            checked_predict(approximator, one_k, one_mu, a)
        latency = np.median([
            _timed(lambda: checked_predict(approximator, one_k, one_mu, a))
            for _ in range(opts.repeats)
        ])
        batch = min(opts.throughput_batch, context.approximator.max_cases or opts.throughput_batch)
        # Cycle through the split's cases to fill the batch: timing depends on the
        # batch size, not on which families it holds.
        index = np.arange(batch) % k.shape[0]
        big_k, big_mu = k[index], mu[index]
        best = min(_timed(lambda: checked_predict(approximator, big_k, big_mu, a))
                   for _ in range(opts.throughput_repeats))
        tracemalloc.start()
        try:
            checked_predict(approximator, big_k, big_mu, a)
            _, peak = tracemalloc.get_traced_memory()
        finally:
            tracemalloc.stop()

        metrics = [
            Metric(name="latency_batch1_s", value=float(latency), unit="s"),
            Metric(name="throughput_per_s", value=batch / max(best, 1e-12), unit="1/s",
                   better="higher"),
            Metric(name="throughput_batch", value=float(batch), better="none"),
            Metric(name="peak_traced_memory_bytes", value=float(peak), unit="bytes"),
            Metric(name="max_rss_bytes", value=float(_max_rss_bytes()), unit="bytes"),
        ]
        if context.fit_time_s is not None:
            metrics.append(Metric(name="fit_time_s", value=context.fit_time_s, unit="s"))
        count = parameter_count(approximator)
        if count is not None:
            metrics.append(Metric(name="parameter_count", value=float(count)))
        return metrics
