"""The cost task: what an approximator costs to train and to run, on this hardware.

Metrics (the hardware is in every record's provenance):

- ``fit_time_s``: wall time of ``fit`` for this approximator and seed, as the runner
  measured it (absent when the approximator came from a checkpoint);
- ``latency_batch1_s``: the median over up to ``repeats`` calls of ``predict`` on one
  case, after ``warmup`` calls, as many as fit in ``time_budget_s`` (at least one);
  ``latency_repeats`` records how many;
- ``throughput_per_s``: cases per second of ``predict`` on a batch of at most
  ``throughput_batch`` cases (the best of up to ``throughput_repeats`` calls, as timeit
  advises: slower calls measure interference, not the code). A probe call on a small
  batch estimates the cost per case, and the batch is cut so that the repeats fit in
  ``time_budget_s`` together with the exact solver's calls beside them;
  ``throughput_batch`` and ``throughput_repeats`` record what was used (the batch is
  smaller too when the approximator spec caps cases);
- ``peak_traced_memory_bytes``: peak of Python and numpy allocations during one
  such call (tracemalloc; memory a native library allocates itself, such as
  torch's, is not traced), and ``max_rss_bytes``: the process's resident-set high-water
  mark after it (``getrusage``; process-wide, so an upper bound);
- ``speedup_batch1`` and ``speedup_large``: the exact solver's time over the
  approximator's, on one case (the medians, as the latency) and on the throughput batch
  (the bests, as the throughput); above 1 the approximator is faster than solving
  eq. ``Lotkasharpe``, which is the point of learning G_LS. The exact solver is lsbench's
  labeller, :func:`lsbench.operators.lotka_sharpe`, timed in the same cell on the same
  inputs (k, mu (B, n) on the split's grid; B = 1 and B = ``throughput_batch``), each
  of its calls right after the approximator's: whatever else the machine does then
  slows both, so the ratio measures the two solvers, not the moment.
  ``exact_latency_batch1_s`` and ``exact_throughput_per_s`` are its own times;
- intervals over the repeats (the machine's noise, which one number hides):
  ``latency_batch1_low_s`` and ``latency_batch1_high_s``, the 25th and 75th percentiles
  of the batch-1 calls; ``speedup_batch1_low`` and ``speedup_batch1_high``, those of the
  per-pair ratios (each exact call over the approximator's call before it);
  ``speedup_large_low`` and ``speedup_large_high``, the smallest and largest per-pair
  ratio of the throughput calls (three by default: too few for percentiles). The
  latency record carries every timed pair as its series (``latency_s``,
  ``exact_latency_s``);
- ``train_loss`` and ``val_loss``: for an approximator that records a training history
  (``history`` with per-epoch ``train_loss`` and ``val_loss`` lists, as the torch ones
  do), the normalised MSEs at the epoch kept (``best_epoch``); ``train_loss``'s series
  holds the whole history (``epoch`` from 1, ``train_loss``, and ``val_loss`` when
  there was a validation set), readable with :func:`lsbench.api.series`;
  ``target_std`` (1/time), the standard deviation of the training targets that the
  losses are normalised by, and ``train_loss_raw``, the train loss as an MSE of ζ in
  (1/time)² (``train_loss · target_std²``), for an approximator that exposes
  ``target_std``;
- ``parameter_count``: when the approximator exposes one (an integer attribute or
  method ``parameter_count``, or a torch module in ``module``, ``model`` or ``net``);
- ``device``: where predict ran, 1 on a CUDA device and 0 on the CPU, with the device's
  name as its split (``cpu``, or ``cuda:<GPU name>``; the CPU's model is in the
  provenance), from an approximator's ``device_name`` (default ``cpu``).
"""

from __future__ import annotations

import resource
import sys
import time
import tracemalloc
from collections.abc import Callable
from typing import ClassVar

import numpy as np
from numpy.typing import ArrayLike, NDArray
from pydantic import Field

from lsbench.approximator import Approximator
from lsbench.components import Metric
from lsbench.operators import lotka_sharpe
from lsbench.tasks import (
    NOT_JUDGED,
    MetricSpec,
    TaskBase,
    TaskContext,
    TaskOptions,
    Tolerance,
    checked_predict,
)

__all__ = ["CostOptions", "CostTask", "parameter_count"]

FloatArray = NDArray[np.float64]

# Reproduction tolerances (lsbench.tasks.Tolerance): the cost task measures the machine.
# Times, rates and memory are reported, never judged; the batch and repeat counts are
# chosen from measured times, and the device is the machine's: neither is judged either.
_CHOSEN_BY_TIME = Tolerance(judged=False, why="chosen from measured times: reported, never "
                                              "judged")
_MACHINE = Tolerance(judged=False, why="where predict ran: the machine's, not the model's")
_PARAMETERS = Tolerance(why="the model's parameter count: exact")
_TRAINING = Tolerance(judged=False, why="a training loss: its last bits follow the machine's "
                                        "float arithmetic over every step")


class CostOptions(TaskOptions):
    """Options of :class:`CostTask`."""

    warmup: int = Field(3, ge=0, description="predict calls before the latency is timed")
    repeats: int = Field(25, ge=1, description="at most this many timed batch-1 calls "
                         "(their median is the latency)")
    throughput_batch: int = Field(10_000, ge=1, description="at most this many cases per "
                                  "throughput call")
    throughput_repeats: int = Field(3, ge=1, description="throughput calls (the best counts)")
    time_budget_s: float = Field(5.0, gt=0.0, description="seconds the latency calls, and "
                                 "the throughput calls, may each take (with the exact "
                                 "solver's calls beside them)")
    probe_batch: int = Field(64, ge=1, description="cases of the probe call that sizes the "
                             "throughput batch")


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


class _ExactSolver(Approximator):
    """lsbench's labeller, :func:`lsbench.operators.lotka_sharpe` (eq. ``Lotkasharpe``), as
    an approximator: timed through :func:`checked_predict` like the one it is compared
    with, so that both pay the same output checks."""

    name = "lotka-sharpe"
    kind = "numeric"

    def predict(self, k: ArrayLike, mu: ArrayLike, a: ArrayLike) -> FloatArray:
        """ζ (B,) for k, mu (B, n) on the grid ``a`` (n,), in 1/time."""
        return lotka_sharpe(k, mu, a)


_EXACT = _ExactSolver()


def _timed(call: Callable[[], object]) -> float:
    start = time.perf_counter()
    call()
    return time.perf_counter() - start


class CostTask(TaskBase[CostOptions]):
    """Fit time, latency, throughput, memory and size, and the speed-ups over the exact
    solver (see the module docstring)."""

    name: ClassVar[str] = "cost"
    version: ClassVar[str] = "4"
    Options: ClassVar[type[TaskOptions]] = CostOptions
    metrics: ClassVar[tuple[MetricSpec, ...]] = (
        MetricSpec("latency_batch1_s", "latency (batch 1)", "s", primary=True, style="time",
                   headline=42, headline_title="latency", tolerance=NOT_JUDGED,
                   help="median wall time of one predict call on a single case"),
        MetricSpec("throughput_per_s", "throughput", "1/s", better="higher", style="rate",
                   headline=43, tolerance=NOT_JUDGED,
                   help="cases per second of predict on a large batch (best of repeats; "
                        "a smaller batch for baselines whose cases the suite caps: see "
                        "throughput_batch in results.csv)"),
        MetricSpec("speedup_batch1", "speed-up (batch 1)", better="higher", headline=40,
                   tolerance=NOT_JUDGED,
                   help="the exact solver's batch-1 latency over the approximator's, timed "
                        "in the same cell on the same case: > 1 means faster than the "
                        "exact solver"),
        MetricSpec("speedup_large", "speed-up (large batch)", better="higher", headline=41,
                   tolerance=NOT_JUDGED,
                   help="the exact solver's time on the throughput batch over the "
                        "approximator's, same cell, same cases: > 1 means faster than the "
                        "exact solver"),
        MetricSpec("fit_time_s", "fit time", "s", style="time", tolerance=NOT_JUDGED,
                   help="wall time of fit (absent for an approximator loaded from a "
                        "checkpoint)"),
        MetricSpec("peak_traced_memory_bytes", "peak traced memory", "bytes", style="bytes",
                   tolerance=NOT_JUDGED,
                   help="peak Python and numpy allocations of one batch call "
                        "(memory a native library allocates itself is not traced)"),
        MetricSpec("parameter_count", "parameters", style="count", tolerance=_PARAMETERS,
                   help="number of trained parameters, when the approximator exposes one"),
        MetricSpec("latency_repeats", "latency repeats", better="none", board=False,
                   tolerance=_CHOSEN_BY_TIME),
        MetricSpec("throughput_batch", "throughput batch", better="none", board=False,
                   tolerance=_CHOSEN_BY_TIME),
        MetricSpec("throughput_repeats", "throughput repeats", better="none", board=False,
                   tolerance=_CHOSEN_BY_TIME),
        MetricSpec("max_rss_bytes", "max RSS", "bytes", style="bytes", board=False,
                   tolerance=NOT_JUDGED),
        MetricSpec("device", "on CUDA", better="none", board=False, tolerance=_MACHINE),
        MetricSpec("latency_batch1_low_s", "latency (batch 1), 25th percentile", "s",
                   style="time", board=False, tolerance=NOT_JUDGED),
        MetricSpec("latency_batch1_high_s", "latency (batch 1), 75th percentile", "s",
                   style="time", board=False, tolerance=NOT_JUDGED),
        MetricSpec("speedup_batch1_low", "speed-up (batch 1), 25th percentile",
                   better="higher", board=False, tolerance=NOT_JUDGED),
        MetricSpec("speedup_batch1_high", "speed-up (batch 1), 75th percentile",
                   better="higher", board=False, tolerance=NOT_JUDGED),
        MetricSpec("speedup_large_low", "speed-up (large batch), smallest", better="higher",
                   board=False, tolerance=NOT_JUDGED),
        MetricSpec("speedup_large_high", "speed-up (large batch), largest", better="higher",
                   board=False, tolerance=NOT_JUDGED),
        MetricSpec("train_loss", "train loss (normalised MSE)", board=False,
                   tolerance=_TRAINING,
                   help="training loss at the epoch kept; its series is the per-epoch history"),
        MetricSpec("val_loss", "validation loss (normalised MSE)", board=False,
                   tolerance=_TRAINING, help="validation loss at the epoch kept"),
        MetricSpec("target_std", "target standard deviation", "1/time", board=False,
                   tolerance=_TRAINING, help="standard deviation of the training targets, "
                   "which the losses are normalised by"),
        MetricSpec("train_loss_raw", "train loss (MSE of ζ)", "1/time^2", board=False,
                   tolerance=_TRAINING, help="train_loss · target_std²"),
        MetricSpec("exact_latency_batch1_s", "exact latency (batch 1)", "s", style="time",
                   board=False, tolerance=NOT_JUDGED),
        MetricSpec("exact_throughput_per_s", "exact throughput", "1/s", better="higher",
                   style="rate", board=False, tolerance=NOT_JUDGED),
    )


    def run(self, approximator: Approximator, context: TaskContext, seed: int) -> list[Metric]:
        opts = self.options
        a, k, mu, _ = context.cases(context.task.splits[0])
        latencies, exact_latencies = self._latencies(approximator, k[:1], mu[:1], a)
        cap = min(opts.throughput_batch, context.approximator.max_cases or opts.throughput_batch)
        batch, times, exact_times = self._throughput(approximator, k, mu, a, cap)
        big_k, big_mu = _filled(k, mu, batch)
        tracemalloc.start()
        try:
            checked_predict(approximator, big_k, big_mu, a)
            _, peak = tracemalloc.get_traced_memory()
        finally:
            tracemalloc.stop()
        device = str(getattr(approximator, "device_name", "cpu"))
        latency, exact_latency = float(np.median(latencies)), float(np.median(exact_latencies))
        best, exact_best = max(min(times), 1e-12), max(min(exact_times), 1e-12)
        metrics = [
            Metric(name="speedup_batch1", value=exact_latency / max(latency, 1e-12),
                   better="higher"),
            Metric(name="speedup_large", value=exact_best / best, better="higher"),
            Metric(name="exact_latency_batch1_s", value=exact_latency, unit="s"),
            Metric(name="exact_throughput_per_s", value=batch / exact_best, unit="1/s",
                   better="higher"),
            Metric(name="latency_batch1_s", value=latency, unit="s",
                   series={"latency_s": tuple(latencies),
                           "exact_latency_s": tuple(exact_latencies)}),
            Metric(name="latency_repeats", value=float(len(latencies)), better="none"),
            Metric(name="throughput_per_s", value=batch / best, unit="1/s", better="higher"),
            Metric(name="throughput_batch", value=float(batch), better="none"),
            Metric(name="throughput_repeats", value=float(len(times)), better="none"),
            Metric(name="peak_traced_memory_bytes", value=float(peak), unit="bytes"),
            Metric(name="max_rss_bytes", value=float(_max_rss_bytes()), unit="bytes"),
            Metric(name="device", value=float(device.startswith("cuda")), split=device,
                   better="none"),
        ]
        metrics += _intervals(latencies, exact_latencies, times, exact_times)
        metrics += _training_history(getattr(approximator, "history", None),
                                     getattr(approximator, "target_std", None))
        if context.fit_time_s is not None:
            metrics.append(Metric(name="fit_time_s", value=context.fit_time_s, unit="s"))
        count = parameter_count(approximator)
        if count is not None:
            metrics.append(Metric(name="parameter_count", value=float(count)))
        return metrics

    def _latencies(self, approximator: Approximator, k: FloatArray, mu: FloatArray,
                   a: FloatArray) -> tuple[list[float], list[float]]:
        """Batch-1 call times of the approximator and of the exact solver, in pairs: up to
        ``repeats`` pairs within the budget (at least one)."""
        opts = self.options
        # The exact solver is the yardstick, not the subject: one untimed call, whatever
        # the warmup, so that its JIT compilation never enters its time.
        checked_predict(_EXACT, k, mu, a)
        for _ in range(opts.warmup):
            checked_predict(approximator, k, mu, a)
            checked_predict(_EXACT, k, mu, a)
        deadline = time.perf_counter() + opts.time_budget_s
        times: list[float] = []
        exact: list[float] = []
        # Each exact call right after the approximator's: a load on the machine (other
        # processes, frequency scaling) then slows both, and their ratio stays fair.
        while len(times) < opts.repeats and (not times or time.perf_counter() < deadline):
            times.append(_timed(lambda: checked_predict(approximator, k, mu, a)))
            exact.append(_timed(lambda: checked_predict(_EXACT, k, mu, a)))
        return times, exact

    def _throughput(self, approximator: Approximator, k: FloatArray, mu: FloatArray,
                    a: FloatArray, cap: int) -> tuple[int, list[float], list[float]]:
        """The batch that fits ``throughput_repeats`` pairs of calls (the approximator's,
        then the exact solver's) in the budget, and both's times on it."""
        opts = self.options
        probe = min(cap, opts.probe_batch)
        probe_k, probe_mu = _filled(k, mu, probe)
        per_case = (_timed(lambda: checked_predict(approximator, probe_k, probe_mu, a))
                    + _timed(lambda: checked_predict(_EXACT, probe_k, probe_mu, a))) / probe
        fits = int(opts.time_budget_s / max(per_case * opts.throughput_repeats, 1e-12))
        batch = max(probe, min(cap, fits))
        big_k, big_mu = _filled(k, mu, batch)
        deadline = time.perf_counter() + opts.time_budget_s
        times: list[float] = []
        exact: list[float] = []
        while len(times) < opts.throughput_repeats and (
                not times or time.perf_counter() + times[-1] + exact[-1] <= deadline):
            times.append(_timed(lambda: checked_predict(approximator, big_k, big_mu, a)))
            exact.append(_timed(lambda: checked_predict(_EXACT, big_k, big_mu, a)))
        return batch, times, exact


def _filled(k: FloatArray, mu: FloatArray, batch: int) -> tuple[FloatArray, FloatArray]:
    """``batch`` cases cycled from the split: timing depends on the batch size, not on
    which families it holds."""
    index = np.arange(batch) % k.shape[0]
    return k[index], mu[index]


def _intervals(latencies: list[float], exact_latencies: list[float], times: list[float],
               exact_times: list[float]) -> list[Metric]:
    """The spread over the repeats: quartiles of the batch-1 times and of their per-pair
    speed-ups, and the range of the throughput calls' per-pair speed-ups."""
    calls = np.asarray(latencies, dtype=np.float64)
    ratios = np.asarray(exact_latencies) / np.maximum(calls, 1e-12)
    large = np.asarray(exact_times) / np.maximum(np.asarray(times, dtype=np.float64), 1e-12)
    low, high = np.quantile(calls, [0.25, 0.75])
    ratio_low, ratio_high = np.quantile(ratios, [0.25, 0.75])
    return [
        Metric(name="latency_batch1_low_s", value=float(low), unit="s"),
        Metric(name="latency_batch1_high_s", value=float(high), unit="s"),
        Metric(name="speedup_batch1_low", value=float(ratio_low), better="higher"),
        Metric(name="speedup_batch1_high", value=float(ratio_high), better="higher"),
        Metric(name="speedup_large_low", value=float(large.min()), better="higher"),
        Metric(name="speedup_large_high", value=float(large.max()), better="higher"),
    ]


def _training_history(history: object, target_std: object = None) -> list[Metric]:
    """``train_loss`` (with the per-epoch history as its series) and ``val_loss`` at the
    epoch kept, from a ``history`` holding ``train_loss``, ``val_loss`` and
    ``best_epoch``; none when there is no such history or a loss is not finite. With a
    finite positive ``target_std`` (1/time), also it and ``train_loss_raw``."""
    train = list(getattr(history, "train_loss", None) or [])
    val = list(getattr(history, "val_loss", None) or [])
    best = getattr(history, "best_epoch", None)
    if not train or not isinstance(best, int) or not 0 <= best < len(train):
        return []
    if not np.isfinite(train).all() or not np.isfinite(val).all():
        return []
    series = {"epoch": tuple(float(e) for e in range(1, len(train) + 1)),
              "train_loss": tuple(float(v) for v in train)}
    if len(val) == len(train):
        series["val_loss"] = tuple(float(v) for v in val)
    metrics = [Metric(name="train_loss", value=float(train[best]), series=series)]
    if best < len(val):
        metrics.append(Metric(name="val_loss", value=float(val[best])))
    if isinstance(target_std, float) and np.isfinite(target_std) and target_std > 0:
        metrics += [Metric(name="target_std", value=target_std, unit="1/time"),
                    Metric(name="train_loss_raw", value=float(train[best]) * target_std**2,
                           unit="1/time^2")]
    return metrics
