"""Benchmark tasks: what is measured about one approximator.

A task takes an approximator (already fitted if it is learned), a
:class:`TaskContext` (the suite's splits and specs) and a seed, and returns
:class:`~lsbench.storage.records.Metric` values. It knows nothing about storage, tables or
other approximators: the runner stores what it returns, the leaderboard ranks it.

Tasks are plugins: they register through the ``register_tasks`` hook
(:mod:`lsbench.hookspecs`), the built-in ones from lsbench's ``core`` entry point like
any outside plugin, and are found by name in the current registry
(:func:`lsbench.plugins.current_registry`). How a task's metrics are shown is declared
by the task itself, in ``metrics`` (:class:`MetricSpec`).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any, ClassVar, Generic, Literal, Protocol, TypeVar, runtime_checkable

import numpy as np
from numpy.typing import NDArray
from pydantic import BaseModel, ConfigDict, ValidationError

from lsbench.approximator import Approximator, LabelledSet
from lsbench.errors import InputError, LsbenchError, PluginError, validation_problem
from lsbench.storage.records import Metric
from lsbench.suites import ApproximatorSpec, Suite, TaskSpec

__all__ = [
    "MetricSpec",
    "Task",
    "TaskBase",
    "TaskContext",
    "TaskOptions",
    "batches",
    "checked_predict",
    "declared_metrics",
    "get_task",
    "make_task",
    "primary_metric",
    "task_names",
]

FloatArray = NDArray[np.float64]



@dataclass(frozen=True)
class MetricSpec:
    """How one metric of a task is shown, declared by the task (``Task.metrics``).

    Every board (Markdown, terminal, HTML) and figure reads these, so a task declares
    once what its columns are called, in which unit, which way is better and which
    metric ranks it. Attributes:

    ``name``: the metric's name (``Metric.name``); ``title``: its column title;
    ``unit`` and ``better``: as in :class:`~lsbench.storage.records.Metric` (the kit
    checks that the task's metrics agree); ``primary``: the metric boards rank by (one
    per task); ``split``: the split whose value the board shows (a split name, ``""``
    for the value without a split, ``None`` for every split the metric has);
    ``style``: how a value is formatted (``sci``, ``time``, ``rate``, ``count``,
    ``bytes``, ``fraction``; the last three of the first are in their unit already);
    ``help``: what the column means (``{split}`` is replaced by the column's split);
    ``board``: whether it is a column of the task's board (``False``: stored only);
    ``other_splits``: also one column per other split the metric has; ``headline``:
    its position in the suite's headline table (lower first; ``None``: not there), with
    ``headline_title`` its title there (empty: ``title``).
    """

    name: str
    title: str
    unit: str = "1"
    better: Literal["lower", "higher", "none"] = "lower"
    primary: bool = False
    split: str | None = None
    style: Literal["sci", "time", "rate", "count", "bytes", "fraction"] = "sci"
    help: str = ""
    board: bool = True
    other_splits: bool = False
    headline: int | None = None
    headline_title: str = ""

    def column(self, split: str | None = None) -> str:
        """The column id (``split/name``, or ``name``) of this metric on ``split``
        (default: its declared one)."""
        chosen = self.split if split is None else split
        return f"{chosen}/{self.name}" if chosen else self.name


class TaskOptions(BaseModel):
    """Base of a task's options: typed, immutable, unknown fields rejected."""

    model_config = ConfigDict(extra="forbid", frozen=True)


OptionsT = TypeVar("OptionsT", bound=TaskOptions)


@dataclass(frozen=True)
class TaskContext:
    """What a task may read about its cell besides the approximator.

    Attributes
    ----------
    suite, task, approximator:
        The specs of the suite, of this task and of this approximator.
    splits:
        The suite's labelled splits by name (each a :class:`LabelledSet`).
    fit_time_s:
        Wall time ``fit`` took for this approximator and seed (``0.0`` when it had
        nothing to fit, ``None`` when it was loaded from a checkpoint).
    """

    suite: Suite
    task: TaskSpec
    approximator: ApproximatorSpec
    splits: Mapping[str, LabelledSet]
    fit_time_s: float | None = None

    def cases(self, split: str) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
        """``(a, k, mu, zeta)`` of ``split``, the first ``max_cases`` when the spec caps them."""
        if split not in self.splits:
            raise InputError(f"task {self.task.name!r} needs split {split!r}, which the suite "
                             f"does not define", argument="split", value=split)
        data = self.splits[split]
        stop = self.approximator.max_cases
        return (np.asarray(data.a), np.asarray(data.k)[:stop], np.asarray(data.mu)[:stop],
                np.asarray(data.zeta)[:stop])


@runtime_checkable
class Task(Protocol):
    """A benchmark task (see the module docstring).

    ``name`` is the task's registry name and ``version`` enters every cell key: bump
    it when a change alters what the task measures, so stored cells are recomputed.
    """

    name: ClassVar[str]
    version: ClassVar[str]
    Options: ClassVar[type[TaskOptions]]
    metrics: ClassVar[tuple[MetricSpec, ...]]

    def __init__(self, options: TaskOptions) -> None: ...

    def run(self, approximator: Approximator, context: TaskContext, seed: int) -> list[Metric]:
        """Measure ``approximator``; raise on failure (the runner records the reason)."""
        ...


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


def task_names() -> list[str]:
    """Names of the registered tasks, sorted."""
    from lsbench.plugins import current_registry

    return current_registry().component_names("task")


def get_task(name: str) -> type[Task]:
    """The task class registered as ``name`` (through the ``register_tasks`` hook)."""
    from lsbench.plugins import current_registry

    cls: type[Task] = current_registry().component("task", name)
    return cls


def primary_metric(task: type[Task]) -> MetricSpec | None:
    """The metric a task declares primary, or ``None`` when it declares none."""
    return next((m for m in getattr(task, "metrics", ()) if m.primary), None)


def declared_metrics(name: str) -> tuple[MetricSpec, ...]:
    """The metric declarations of the registered task ``name``; ``()`` when no task of
    that name is registered (records of a plugin not installed here) or it declares none."""
    try:
        task = get_task(name)
    except LsbenchError:
        return ()
    return tuple(getattr(task, "metrics", ()))


def make_task(spec: TaskSpec) -> Task:
    """An instance of the task of ``spec``, with its options validated."""
    cls = get_task(spec.name)
    try:
        options = cls.Options(**spec.options)
    except ValidationError as exc:
        problem = validation_problem(exc, fallback="options")
        raise InputError(f"task {spec.name!r} has an invalid option {problem.where!r}: "
                         f"{problem.message}", argument=f"tasks.{spec.name}.options",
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
