"""The value types a plugin sees: what tasks, splits and scenarios are, and what they return.

One light module (numpy and pydantic only) below every layer that uses these types, so
that the contract of a plugin hook (:mod:`lsbench.hookspecs`), the tasks, the store and
the boards all read one definition, and none of them imports another to learn it:

- a task's contract: :class:`Task` (the protocol), :class:`TaskOptions`, the metric
  declarations :class:`MetricSpec` and their reproduction :class:`Tolerance`;
- what a task returns: :class:`Metric`, with its per-case values :class:`PerCase`;
- a dataset split (:class:`SplitInfo`, the ``register_splits`` hook) and a closed-loop
  scenario (:class:`Scenario`, the ``register_scenarios`` hook);
- what a task reads about its cell: :class:`TaskContext` (the suite's specs, its labelled
  splits and the run's registry's scenarios, each passed in, none defaulted).
"""

from __future__ import annotations

import base64
import binascii
import math
import re
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Annotated, Any, ClassVar, Literal, Protocol, runtime_checkable

import numpy as np
from numpy.typing import ArrayLike, NDArray
from pydantic import AfterValidator, BaseModel, ConfigDict, Field, field_validator, model_validator

from lsbench.errors import InputError

if TYPE_CHECKING:
    from lsbench.approximator import Approximator, LabelledSet
    from lsbench.suites import ApproximatorSpec, Suite, TaskSpec

__all__ = [
    "DEFAULT_TOLERANCE",
    "LABEL_RTOL",
    "LEARNED_RTOL",
    "NOT_JUDGED",
    "ZETA_ATOL",
    "Declarations",
    "Finite",
    "FrozenModel",
    "Identifier",
    "Metric",
    "MetricSpec",
    "Name",
    "PerCase",
    "Scenario",
    "SplitInfo",
    "Task",
    "TaskContext",
    "TaskOptions",
    "Tolerance",
    "finite",
    "metric_tolerance",
    "primary_metric",
]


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
    default of :func:`metric_tolerance`); ``rank_test`` (on the primary): the paired
    test behind the board's rank groups (``"wilcoxon"``, ``"mcnemar"``; ``None``: the
    board's fallback for the task, else by value), on the per-case values of the metric
    named ``rank_on`` (same split as the primary's column; ``None``: the primary's own),
    in the direction that metric declares ``better``.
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
    rank_test: Literal["wilcoxon", "mcnemar"] | None = None
    rank_on: str | None = None

    def __post_init__(self) -> None:
        # Every text a declaration gives reaches the boards (README, HTML, terminal, md).
        for attribute in ("name", "title", "unit", "help", "headline_title"):
            value = getattr(self, attribute)
            try:
                printable(value)
            except ValueError as exc:
                raise InputError(f"MetricSpec.{attribute} {exc}: a metric's {attribute} is "
                                 "shown on every board", argument=f"MetricSpec.{attribute}",
                                 value=value) from None

    def column(self, split: str | None = None) -> str:
        """The column id (``split/name``, or ``name``) of this metric on ``split``
        (default: its declared one)."""
        chosen = self.split if split is None else split
        return f"{chosen}/{self.name}" if chosen else self.name


class TaskOptions(BaseModel):
    """Base of a task's options: typed, immutable, unknown fields rejected."""

    model_config = ConfigDict(extra="forbid", frozen=True)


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


FloatArray = NDArray[np.float64]


@dataclass(frozen=True, kw_only=True)
class TaskContext:
    """What a task may read about its cell besides the approximator.

    Every field is passed by keyword; the splits and the scenarios have no default, so
    a context always holds those of the run's registry (``Registry.splits()`` built by
    the suite, ``Registry.scenarios()``), a plugin's included.

    Attributes
    ----------
    suite, task, approximator:
        The specs of the suite, of this task and of this approximator.
    splits:
        The suite's labelled splits by name (each a :class:`LabelledSet`).
    scenarios:
        The closed-loop scenarios of the run's registry by name (plants and initial
        conditions, :class:`Scenario`).
    fit_time_s:
        Wall time ``fit`` took for this approximator and seed (``0.0`` when it had
        nothing to fit, ``None`` when it was loaded from a checkpoint).
    """

    suite: Suite
    task: TaskSpec
    approximator: ApproximatorSpec
    splits: Mapping[str, LabelledSet]
    scenarios: Mapping[str, Scenario]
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


# Each task's declared metrics by task name (Registry.metric_declarations()): what the
# boards and the import checks read.
Declarations = Mapping[str, Sequence[MetricSpec]]


def metric_tolerance(declared: Sequence[MetricSpec], metric: str, unit: str = "1") -> Tolerance:
    """The reproduction tolerance of ``metric`` among a task's ``declared`` metrics: the one
    its :class:`MetricSpec` declares, else :data:`NOT_JUDGED` for a time, rate or memory
    (``unit`` ``s``, ``1/s`` or ``bytes``) and :data:`DEFAULT_TOLERANCE` for the rest (a
    task that declares none, or one not installed here: ``declared`` empty)."""
    spec = next((m for m in declared if m.name == metric), None)
    if spec is not None and spec.tolerance is not None:
        return spec.tolerance
    return NOT_JUDGED if (spec.unit if spec is not None else unit) in _MACHINE_UNITS \
        else DEFAULT_TOLERANCE


def primary_metric(task: type[Task]) -> MetricSpec | None:
    """The metric a task declares primary, or ``None`` when it declares none."""
    return next((m for m in getattr(task, "metrics", ()) if m.primary), None)


# Per-case values and metrics: the records' vocabulary.
_PER_CASE_MAX = 10_000_000
_NAME_MAX = 200


def finite(value: float) -> float:
    if not math.isfinite(value):
        raise ValueError(f"must be finite, got {value!r}")
    return value


def _finite_series(values: tuple[float, ...]) -> tuple[float, ...]:
    for i, v in enumerate(values):
        if not math.isfinite(v):
            raise ValueError(f"must be finite, got {v!r} at index {i}")
    return values


# C0 and C1 control characters, DEL and the bidirectional overrides: a name holding one
# would reach a terminal, a README, a web page or a spreadsheet as a command, not text.
_CONTROL = re.compile("[\x00-\x1f\x7f-\x9f\u202a-\u202e\u2066-\u2069]")


def printable(name: str) -> str:
    """``name`` if it holds no control character (see ``_CONTROL``), else ValueError."""
    if (bad := _CONTROL.search(name)) is not None:
        raise ValueError(f"{name!r} holds the control character U+{ord(bad.group()):04X}")
    return name


Finite = Annotated[float, AfterValidator(finite)]
FiniteSeries = Annotated[tuple[float, ...], AfterValidator(_finite_series)]
Name = Annotated[str, Field(min_length=1, max_length=_NAME_MAX)]
# A metric's or a per-case kind's name: shown on every board, so printable.
MetricName = Annotated[str, Field(min_length=1, max_length=_NAME_MAX),
                       AfterValidator(printable)]
# Suites and tasks name folders and files when published: no separators, no dot-dot.
Identifier = Annotated[str, Field(min_length=1, max_length=_NAME_MAX,
                                  pattern=r"^[A-Za-z0-9][A-Za-z0-9_.\-]*$")]


class FrozenModel(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


class PerCase(FrozenModel):
    """Per-case values of an aggregate metric: ``count`` float64 values (little-endian,
    base64 in ``data``), in case order; NaN marks a case where the value was not
    measured (a closed-loop case that failed before it had a minimum of u).

    ``kind`` says what they are (``"abs_error"``, ``"passed"`` as 0/1, ``"ultimate_bound"``,
    ``"min_u"``, ``"quotient"``, ``"exact_quotient"``); ``seed`` is the seed that drew
    the cases, when they depend on it.
    """

    kind: MetricName
    count: Annotated[int, Field(ge=1, le=_PER_CASE_MAX)]
    data: str
    seed: int | None = None

    @model_validator(mode="after")
    def _decodes(self) -> PerCase:
        try:
            raw = base64.b64decode(self.data.encode("ascii"), validate=True)
        except (binascii.Error, UnicodeEncodeError) as exc:
            raise ValueError(f"per_case.data is not base64: {exc}") from None
        if len(raw) != 8 * self.count:
            raise ValueError(f"per_case.data holds {len(raw)} bytes, expected 8 x count = "
                             f"{8 * self.count}")
        if np.isinf(np.frombuffer(raw, dtype="<f8")).any():
            raise ValueError("per_case values must be finite or NaN (not measured)")
        return self

    @classmethod
    def encode(cls, kind: str, values: ArrayLike, seed: int | None = None) -> PerCase:
        """Pack ``values`` (any shape, flattened to (count,)) as float64."""
        arr = np.ascontiguousarray(np.asarray(values, dtype="<f8").reshape(-1))
        return cls(kind=kind, count=arr.size, seed=seed,
                   data=base64.b64encode(arr.tobytes()).decode("ascii"))

    def values(self) -> NDArray[np.float64]:
        """The values, shape (count,), float64."""
        raw = base64.b64decode(self.data.encode("ascii"))
        return np.frombuffer(raw, dtype="<f8").astype(np.float64)


class Metric(FrozenModel):
    """One measured quantity, as a task returns it.

    Attributes
    ----------
    name:
        Metric name, e.g. ``"max_abs"``.
    value:
        A finite float (a task raises rather than returning NaN).
    unit:
        ``"1/time"`` for ζ errors, ``"s"``, ``"bytes"``, ``"1"`` for ratios and counts.
    split:
        The dataset split it was measured on, or ``None``.
    better:
        Which direction ranks higher on a leaderboard.
    series:
        Named equal-length arrays for curves (an ECDF, a trajectory), or ``None``.
    per_case:
        The per-case values the metric aggregates (:class:`PerCase`), or ``None``.
    """

    name: MetricName
    value: Finite
    unit: Annotated[str, AfterValidator(printable)] = "1"
    split: MetricName | None = None
    better: Literal["lower", "higher", "none"] = "lower"
    series: dict[str, FiniteSeries] | None = None
    per_case: PerCase | None = None

    @field_validator("series")
    @classmethod
    def _same_length(
        cls, series: dict[str, tuple[float, ...]] | None
    ) -> dict[str, tuple[float, ...]] | None:
        if series:
            lengths = {name: len(v) for name, v in series.items()}
            if len(set(lengths.values())) > 1:
                raise ValueError(f"series must have equal lengths, got {lengths}")
        return series

    @property
    def column(self) -> str:
        """``split/name`` (or ``name``): the metric's column on a leaderboard."""
        return f"{self.split}/{self.name}" if self.split else self.name


@dataclass(frozen=True)
class SplitInfo:
    """A split: its default size, the grid size it forces (if any) and its builder.

    ``build(spec)`` takes a :class:`lsbench.data.datasets.DatasetSpec` and returns its
    labelled :class:`lsbench.data.datasets.Dataset`.

    ``version`` and ``options`` (JSON values) say what the builder makes, for the
    identity of its datasets (:func:`lsbench.data.datasets.spec_identity`): a plugin
    bumps ``version`` when its sampling or labelling changes meaning, and lists in
    ``options`` the constants it builds from (family, ranges, transforms).
    """

    size: int
    build: Callable[[Any], Any]
    n: int | None = None
    description: str = ""
    version: str = "1"
    options: Mapping[str, Any] = field(default_factory=dict, hash=False)

    def identity_options(self) -> dict[str, Any]:
        """What the identity hashes: ``options``, as a plain dict."""
        return dict(self.options)


@dataclass(frozen=True)
class Scenario:
    """A closed-loop scenario, registered through the ``register_scenarios`` hook.

    ``kind="plant"``: ``build(grid) -> Plant``. ``kind="initial-condition"``:
    ``build(eq, grid, eta0) -> (2, n)`` float64 initial densities (``eta0`` is ``None``
    unless the user gave one).
    """

    name: str
    kind: Literal["plant", "initial-condition"]
    build: Callable[..., Any]
    description: str = ""


