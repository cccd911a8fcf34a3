"""Benchmark tasks: what is measured about one approximator.

A task takes an approximator (already fitted if it is learned), a
:class:`TaskContext` (the suite's splits and specs) and a seed, and returns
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

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any, ClassVar, Generic, TypeVar

import numpy as np
from numpy.typing import NDArray
from pydantic import ValidationError

from lsbench.approximator import Approximator, LabelledSet, option_fields
from lsbench.components import (
    DEFAULT_TOLERANCE,
    LABEL_RTOL,
    LEARNED_RTOL,
    NOT_JUDGED,
    ZETA_ATOL,
    MetricSpec,
    Scenario,
    Task,
    TaskOptions,
    Tolerance,
    metric_tolerance,
    primary_metric,
)
from lsbench.errors import InputError, PluginError, validation_problem
from lsbench.suites import ApproximatorSpec, Suite, TaskSpec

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


def _builtin_scenarios() -> Mapping[str, Scenario]:
    # Imported here: the tasks package stays importable without the closed loop's
    # modules, which a task that needs no scenario never loads.
    from lsbench.control.scenarios import BUILTIN_SCENARIO_MAP

    return BUILTIN_SCENARIO_MAP


@dataclass(frozen=True)
class TaskContext:
    """What a task may read about its cell besides the approximator.

    Attributes
    ----------
    suite, task, approximator:
        The specs of the suite, of this task and of this approximator.
    splits:
        The suite's labelled splits by name (each a :class:`LabelledSet`).
    scenarios:
        The closed-loop scenarios of the run's registry by name (plants and initial
        conditions, :class:`~lsbench.components.Scenario`); by default lsbench's own.
    fit_time_s:
        Wall time ``fit`` took for this approximator and seed (``0.0`` when it had
        nothing to fit, ``None`` when it was loaded from a checkpoint).
    """

    suite: Suite
    task: TaskSpec
    approximator: ApproximatorSpec
    splits: Mapping[str, LabelledSet]
    fit_time_s: float | None = None
    scenarios: Mapping[str, Scenario] = field(default_factory=_builtin_scenarios)

    def cases(self, split: str) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
        """``(a, k, mu, zeta)`` of ``split``, the first ``max_cases`` when the spec caps them."""
        if split not in self.splits:
            raise InputError(f"task {self.task.name!r} needs split {split!r}, which the suite "
                             f"does not define", argument="split", value=split)
        data = self.splits[split]
        stop = self.approximator.max_cases
        return (np.asarray(data.a), np.asarray(data.k)[:stop], np.asarray(data.mu)[:stop],
                np.asarray(data.zeta)[:stop])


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
