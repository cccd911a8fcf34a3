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
    "declared_metrics",
    "get_task",
    "make_task",
    "metric_tolerance",
    "primary_metric",
    "task_names",
]

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class Tolerance:
    """How far a reproduction of a metric may land from its published value.

    ``lsbench reproduce`` (:mod:`lsbench.report.reproduce`) reruns a published board's
    cells and passes a reproduced value ``x`` of the published ``p`` when

        |x − p| <= atol + r · S,

    with ``r = rtol`` for a numeric approximator and ``r = learned_rtol`` for a learned
    one (``rtol`` when unset). ``S`` is, when ``scale`` names another metric of the same
    cell, that metric's published ``|value|`` (``"{split}/max_abs"``: ``{split}`` is this
    record's split; ``"name"``: the metric without a split): for a learned model, its own
    error. Otherwise ``S = |p|``, and for a per-case array, compared case by case, its
    largest published ``|p_i|``. A NaN (not measured) must stay a NaN.

    ``flips`` is for 0/1 per-case values decided by a threshold (a closed-loop case
    passes): the fraction of the cases, rounded down, that may differ beyond the above,
    and the aggregate of such an array (its mean) may move by that many cases over its
    count. ``judged=False``: reported, never judged (timings, memory, what the machine
    decides). ``why``: where the numbers come from, in one line. ``atol`` is in the
    metric's unit.
    """

    rtol: float = 0.0
    atol: float = 0.0
    learned_rtol: float | None = None
    scale: str | None = None
    flips: float = 0.0
    judged: bool = True
    why: str = ""

    def __post_init__(self) -> None:
        for name in ("rtol", "atol", "flips"):
            value = getattr(self, name)
            if not (value >= 0.0 and np.isfinite(value)):
                raise InputError(f"Tolerance.{name} must be finite and >= 0, got {value!r}",
                                 argument=f"tolerance.{name}", value=value)
        if self.learned_rtol is not None and not (
                self.learned_rtol >= 0.0 and np.isfinite(self.learned_rtol)):
            raise InputError(f"Tolerance.learned_rtol must be finite and >= 0, got "
                             f"{self.learned_rtol!r}", argument="tolerance.learned_rtol",
                             value=self.learned_rtol)

    def relative(self, learned: bool) -> float:
        """``r``: the relative part for a learned or a numeric approximator."""
        return self.learned_rtol if learned and self.learned_rtol is not None else self.rtol


# Labels are Newton's roots to |F(ζ) − 1| <= 1e-13, so within 1e-13 / κ of the root, with
# κ = −F′(ζ) >= 0.19 on the shipped splits: 5e-13 (1/time). Seen: the same specification
# labelled with the JIT on and off differs by up to 7e-14, and a label-grade |ζ̂ − ζ|
# moved by up to 1.0e-13 (chebyshev, adaptive split, JIT off, labels rebuilt): five times
# below this floor.
ZETA_ATOL = 5e-13
# A label-grade number computed in another summation order moves by a few ulps of the
# values it sums; 1e-12 relative leaves a ~4,000-ulp margin.
LABEL_RTOL = 1e-12
# A learned model's per-case |e| moved between an AVX-512 and an AVX2 machine (the
# paper board's checkpoints, every split) by up to 5.9e-4 of its own largest |e| on the
# split (krr-laplace on grid-1001; 4.6e-4 on test), fno 4e-5, the MLPs 1e-10; torch's
# SSE4.1 kernels (MKL_CBWR=COMPATIBLE ONEDNN_MAX_CPU_ISA=SSE41) the same. 2e-3 of its own
# error is three times the worst seen, and a hardware tremor, not another model.
LEARNED_RTOL = 2e-3
NOT_JUDGED = Tolerance(judged=False, why="measures the machine (time, memory): reported, "
                                         "never judged")
# A metric that declares no tolerance: 1e-9 relative (a deterministic computation
# reordered by another ISA moves few bits), 1e-12 absolute for values at zero, and
# LEARNED_RTOL of the value for learned approximators. Times and memory (unit s, 1/s,
# bytes) are not judged.
DEFAULT_TOLERANCE = Tolerance(rtol=1e-9, atol=1e-12, learned_rtol=LEARNED_RTOL,
                              why="the default of a metric that declares no tolerance")
_MACHINE_UNITS = frozenset({"s", "1/s", "bytes"})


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
    ``headline_title`` its title there (empty: ``title``); ``tolerance``: how far a
    reproduction may land from the published value (:class:`Tolerance`; ``None``: the
    default of :func:`metric_tolerance`).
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
    tolerance: Tolerance | None = None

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


def metric_tolerance(task: str, metric: str, unit: str = "1") -> Tolerance:
    """The reproduction tolerance of ``metric`` of the registered task ``task``: the one its
    :class:`MetricSpec` declares, else :data:`NOT_JUDGED` for a time, rate or memory
    (``unit`` ``s``, ``1/s`` or ``bytes``) and :data:`DEFAULT_TOLERANCE` for the rest (a
    task that declares none, or one not installed here)."""
    spec = next((m for m in declared_metrics(task) if m.name == metric), None)
    if spec is not None and spec.tolerance is not None:
        return spec.tolerance
    return NOT_JUDGED if (spec.unit if spec is not None else unit) in _MACHINE_UNITS \
        else DEFAULT_TOLERANCE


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
