"""Benchmark tasks: what is measured about one approximator.

A task takes an approximator (already fitted if it is learned), a
:class:`~lsbench.components.TaskContext` (the suite's specs, its splits and the run's
scenarios; defined with the value types a plugin sees, and re-exported here) and a
seed, and returns
:class:`~lsbench.components.Metric` values. It knows nothing about storage, tables or
other approximators: the runner stores what it returns, the leaderboard ranks it.

Tasks are plugins: they register through the ``register_tasks`` hook
(:mod:`lsbench.hookspecs`), the built-in ones from lsbench's ``core`` entry point like
any outside plugin. The runner resolves a suite's task names in its registry
(:meth:`lsbench.plugins.Registry.task`) when it expands the suite, and hands each
cell the class. How a task's metrics are shown is declared by the task itself, in
``metrics`` (:class:`~lsbench.components.MetricSpec`, defined with the other value
types a plugin sees in :mod:`lsbench.components`).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any, ClassVar, Generic, TypeVar

import numpy as np
from numpy.typing import NDArray
from pydantic import ValidationError

from lsbench.approximator import Approximator, option_fields
from lsbench.components import (
    DEFAULT_TOLERANCE,
    LABEL_RTOL,
    LEARNED_RTOL,
    NOT_JUDGED,
    ZETA_ATOL,
    MetricSpec,
    Task,
    TaskContext,
    TaskOptions,
    Tolerance,
    metric_tolerance,
    primary_metric,
)
from lsbench.errors import InputError, PluginError, validation_problem
from lsbench.suites import TaskSpec

__all__ = [
    "DEFAULT_TOLERANCE",
    "LABEL_RTOL",
    "LEARNED_RTOL",
    "NOT_JUDGED",
    "ZETA_ATOL",
    "MetricSpec",
    "Task",
    "TaskBase",
    "TaskContext",
    "TaskOptions",
    "Tolerance",
    "batches",
    "checked_predict",
    "make_task",
    "metric_tolerance",
    "primary_metric",
]

FloatArray = NDArray[np.float64]


OptionsT = TypeVar("OptionsT", bound=TaskOptions)


class TaskBase(Generic[OptionsT]):
    """Convenience base of the built-in tasks: stores options of the task's own model.

    Subclasses set ``name``, ``version`` and ``Options`` and implement ``run``; the
    constructor refuses options of another task's model.
    """

    name: ClassVar[str]
    version: ClassVar[str]
    Options: ClassVar[type[TaskOptions]]
    metrics: ClassVar[tuple[MetricSpec, ...]] = ()

    def __init__(self, options: OptionsT) -> None:
        if not isinstance(options, self.Options):
            raise TypeError(f"{type(self).__name__} takes {self.Options.__name__}, "
                            f"got {type(options).__name__}")
        self.options: OptionsT = options


def make_task(spec: TaskSpec, cls: type[Task]) -> Task:
    """An instance of ``cls``, the task of ``spec`` resolved from a registry, with the
    spec's options validated (an :class:`InputError` lists the valid ones)."""
    try:
        options = cls.Options(**spec.options)
    except ValidationError as exc:
        problem = validation_problem(exc, fallback="options")
        fields = {f.name: f for f in option_fields(cls.Options)}
        listed = ", ".join(f.summary() for f in fields.values()) or "none"
        if problem.kind == "extra_forbidden":
            message = f"task {spec.name!r} has no option {problem.where!r} (options: {listed})"
        else:
            known = fields.get(problem.where.split(".")[0])
            message = (f"task {spec.name!r} has an invalid option {problem.where!r}: "
                       f"{problem.message}"
                       + (f" ({known.summary()})" if known else f" (options: {listed})"))
        raise InputError(message, argument=f"tasks.{spec.name}.options",
                         value=problem.value, where=problem.where) from None
    return cls(options)


def checked_predict(approximator: Approximator, k: FloatArray, mu: FloatArray,
                    a: FloatArray) -> FloatArray:
    """``approximator.predict(k, mu, a)``, refusing anything but finite float64 of shape (B,).

    Raises :class:`PluginError` naming the approximator and what was wrong, so that a
    broken plugin fails its cell with a reason instead of poisoning the metrics.
    """
    out: Any = approximator.predict(k, mu, a)
    name = approximator.name
    expected = (k.shape[0],)
    if not isinstance(out, np.ndarray):
        raise PluginError(f"{name}.predict returned {type(out).__name__}, not a numpy array")
    if isinstance(out, np.ma.MaskedArray):  # its mask would hide NaNs from the checks below
        raise PluginError(f"{name}.predict returned a masked array; return a plain float64 "
                          "array (numpy.ma.filled)")
    if out.shape != expected:
        raise PluginError(f"{name}.predict returned shape {out.shape}, expected {expected}")
    if out.dtype != np.float64:
        raise PluginError(f"{name}.predict returned dtype {out.dtype}, expected float64")
    bad = ~np.isfinite(out)
    if bad.any():
        i = int(np.flatnonzero(bad)[0])
        raise PluginError(f"{name}.predict returned {int(bad.sum())} non-finite values, "
                          f"e.g. {float(out[i])!r} for case {i}")
    return out


def batches(size: int, batch: int) -> Sequence[slice]:
    """Consecutive slices of at most ``batch`` covering ``range(size)``."""
    return [slice(start, min(start + batch, size)) for start in range(0, size, batch)]
