"""Leaderboards: ranked rows read from the results store, and nothing else.

:func:`board_rows` turns the latest records of a store into one :class:`BoardRow`
per configuration (suite, task and its version, approximator, its version and
options, dataset): metrics over the seeds of that configuration that succeeded, the
failure reasons of its seeds that did not (a failed approximator is shown, never
hidden). Configurations of one approximator are never averaged: each is a row,
labelled by what differs (``latest=True`` keeps only the last one run).

Every statistic that aggregates cases is recomputed from the records' per-case values
(:class:`~lsbench.components.PerCase`: one value per unit of evidence, a case, a plant
or a pair), with its 95 % interval (:mod:`lsbench.report.stats`), by one method for
every column whatever its values: the percentile bootstrap over the units, and with
several seeds the hierarchical one (seeds, then units within each drawn seed), for MAE,
RMSE, P95 and P99 |e| and for the generic kinds (``mean``, ``median``, ``p5``, ``p95``:
that statistic; ``share`` and ``passed``: the mean, 0/1 outcomes or per-plant fractions
alike); max |e| is shown with its case count. A configuration whose seeds give
bit-identical per-case values (a deterministic one) is marked ``deterministic`` and
counted as one seed. A reference row's column that is 0 or 1 on every unit, its
comparison with itself (an error of 0, a share within tolerance of 1), is marked
``by_construction`` and has no interval; a column the task also measures on the exact
operator (``exact_<name>``) is a property of the reference, not a self-comparison, and
keeps its interval. Rows are ranked by the task's
primary metric with paired tests on the same cases (:data:`RANK_TESTS`) and Holm's
correction: contestants not separated at α = 0.05 share a rank group (``2–3``). The
reference row is pinned on top, marked, and never ranked. A row without per-case values
(records of schema 1) keeps its stored means and says so.

Each task's :class:`Board` is built from what the task declares (``Task.metrics``,
:class:`~lsbench.components.MetricSpec`), handed in as ``declarations`` (task name to
its declared metrics; a task missing from it declares none): its columns, their
titles, units, styles and help texts, ranked by its primary metric; a task that
declares none shows every metric, ranked by its first that has a direction, by value.
The headline table's columns are the ones tasks mark ``headline``. The faces build
``declarations`` from the plugin registry (``Registry.metric_declarations()``).

How the rows are written is :mod:`lsbench.report.format`; the tables every format
renders are :mod:`lsbench.report.tables`. The same records give the same rows.
"""

from __future__ import annotations

import json
import math
from collections import defaultdict
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any, Literal, Protocol

import numpy as np
from numpy.typing import NDArray
from pydantic import BaseModel, ConfigDict, PrivateAttr

from lsbench.components import Declarations, MetricSpec
from lsbench.errors import InputError
from lsbench.report import stats
from lsbench.report.configuration import OptionInfo, configured, derived
from lsbench.storage.labels import label_clash
from lsbench.storage.provenance import stable_hash
from lsbench.storage.records import SPEC_IDENTITY_SCHEMA, FailureRecord, MetricRecord, Record

__all__ = [
    "LEGEND",
    "RANK_TESTS",
    "Board",
    "BoardRow",
    "Column",
    "Declarations",
    "HeadlineRow",
    "board_columns",
    "board_rows",
    "declared_rank_test",
    "grouped_rows",
    "headline_columns",
    "headline_rows",
    "rank_test_for",
    "ranking_summary",
    "ranking_test",
    "row_title",
    "task_board",
]

# Task name -> the metrics that task declares (``Task.metrics``); a task not in it has none.


@dataclass(frozen=True)
class Column:
    """A leaderboard column: a metric column id (``split/name``) and how to show it, as
    the task declares it (:class:`~lsbench.components.MetricSpec`)."""

    metric: str
    title: str
    style: str = "sci"  # sci | time | rate | count | bytes | fraction
    task: str | None = None  # for headline columns drawn from another task
    unit: str | None = None  # None: undeclared (the records' unit applies)
    help: str = ""
    better: str | None = None


@dataclass(frozen=True)
class Board:
    """How a task's table is ranked and which columns it shows, in order."""

    rank_by: str
    columns: tuple[Column, ...]


def _spec_column(spec: MetricSpec, column: str, title: str, task: str | None = None) -> Column:
    split = column.rpartition("/")[0]
    return Column(column, title, spec.style, task=task, unit=spec.unit,
                  help=spec.help.replace("{split}", split or "its"), better=spec.better)


def _spec_columns(spec: MetricSpec, present: set[str]) -> list[Column]:
    """The board columns of one declared metric among the ``present`` column ids."""
    if spec.split is not None:
        return [_spec_column(spec, spec.column(), spec.title)]
    found = sorted((c for c in present if c.rpartition("/")[2] == spec.name),
                   key=lambda c: ("/" in c, c))
    if len(found) == 1:
        return [_spec_column(spec, found[0], spec.title)]
    return [_spec_column(spec, c, f"{spec.title} {c.rpartition('/')[0]}".strip())
            for c in found]


def task_board(declared: Sequence[MetricSpec], better: Mapping[str, str]) -> Board:
    """The board of a task that declares ``declared``, for rows whose metric columns (and
    directions) are ``better``: the declared columns, ranked by the primary metric; a task
    that declares none shows every column, ranked by its first with a direction."""
    specs = [s for s in declared if s.board or s.primary]
    present = set(better)
    if not specs:
        ranked = sorted(c for c, b in better.items() if b != "none")
        return Board(rank_by=ranked[0] if ranked else "",
                     columns=tuple(Column(c, c) for c in sorted(better)))
    columns = [c for s in specs if s.board for c in _spec_columns(s, present)]
    for spec in (s for s in specs if s.board and s.other_splits):
        own = spec.column()
        columns += [_spec_column(spec, c, f"{spec.title} {c.rpartition('/')[0]}")
                    for c in sorted(present) if c != own and "/" in c
                    and c.rpartition("/")[2] == spec.name]
    primary = next((s for s in specs if s.primary), None)
    rank_by = ""
    if primary is not None:
        candidates = [c.metric for c in _spec_columns(primary, present)]
        rank_by = next((c for c in candidates if c in present), candidates[0] if candidates
                       else "")
    return Board(rank_by=rank_by, columns=tuple(columns))


def headline_columns(tasks: Iterable[str], declarations: Declarations) -> list[Column]:
    """The headline columns the ``tasks`` declare (``MetricSpec.headline``), in order."""
    found = []
    for task in sorted(set(tasks)):
        for i, spec in enumerate(declarations.get(task, ())):
            if spec.headline is not None:
                column = _spec_column(spec, spec.column(), spec.headline_title or spec.title,
                                      task)
                found.append(((spec.headline, task, i), column))
    return [c for _, c in sorted(found, key=lambda item: item[0])]


class BoardRow(BaseModel):
    """One row of a leaderboard (what ``--format json`` lists)."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    suite: str
    task: str
    rank: int | None
    approximator: str
    approximator_version: str
    kind: str
    reference: bool
    status: str  # ok | partial | failed
    seeds: int
    failed_seeds: int
    metrics: dict[str, float]
    better: dict[str, str]
    failure: str | None = None
    # Rank group ("1", "2–3"); None for the reference and unranked rows.
    rank_group: str | None = None
    # The configuration: its hash, and the row's name: the suite's label of the
    # configuration, the approximator's name when it has one configuration, else what
    # differs from its other configurations on this board (None only in rows built by
    # hand); and its options (the seed aside).
    config: str = ""
    label: str | None = None
    options: dict[str, Any] = {}
    # 95 % intervals [lo, hi] and case counts of recomputed columns.
    intervals: dict[str, tuple[float, float]] = {}
    cases: dict[str, int] = {}
    per_case: bool = True
    checkpoint: bool = False
    # The paired test behind rank_group ("wilcoxon", "mcnemar"); None: ranked by value.
    rank_test: str | None = None
    # The options in force (the training budget applied; lsbench.report.configuration)
    # and those set away from the approximator's defaults (the seed aside): empty when
    # board_rows is given no approximators.
    configuration: dict[str, Any] = {}
    changed: dict[str, Any] = {}
    # Columns whose per-case values are all NaN: shown as "no finite values", nothing
    # recomputed from them. Private, so the row's fields and JSON keep their shape.
    # Several seeds with bit-identical per-case values: counted as one seed (its
    # intervals, its paired tests); ``seeds`` still says how many ran.
    deterministic: bool = False
    # The reference row's columns that are 0 or 1 by construction (its comparison with
    # itself): shown without an interval.
    by_construction: tuple[str, ...] = ()
    _no_finite: tuple[str, ...] = PrivateAttr(default=())
    # Whether ``configuration`` is derived from the training budgets installed now, its
    # records predating those that keep the options in force (configuration.derived).
    _derived: bool = PrivateAttr(default=False)

    @property
    def no_finite(self) -> tuple[str, ...]:
        """The columns whose per-case values hold no finite value (every case NaN)."""
        return self._no_finite

    @property
    def derived(self) -> bool:
        """Whether the row's options in force are derived from the budget presets
        installed now, not read from its records
        (:func:`lsbench.report.configuration.derived`): they may not be what ran."""
        return self._derived


class _Named(Protocol):
    approximator: str
    label: str | None


def row_title(row: _Named) -> str:
    """A row's name (a :class:`BoardRow`'s, a :class:`HeadlineRow`'s, a contributed
    entry's): its label when it names the approximator already (``chebyshev``,
    ``chebyshev[degree=8]``), else ``approximator (label)``."""
    if row.label and row.label.startswith(row.approximator):
        return str(row.label)
    return f"{row.approximator} ({row.label})" if row.label else str(row.approximator)


FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class RankTest:
    """How a task's contestants are compared: the per-case values of ``column`` (the
    :class:`~lsbench.components.PerCase` of that metric), with ``test``."""

    column: str
    test: Literal["wilcoxon", "mcnemar"]
    better: Literal["lower", "higher"]
    description: str
    # Rows in one rank group are ordered by this column's value ("": the board's rank_by).
    order_by: str = ""


# Paired tests behind the rank groups, by task.
RANK_TESTS: dict[str, RankTest] = {
    "accuracy": RankTest("test/mae", "wilcoxon", "lower",
                         "Wilcoxon signed-rank on per-case |e| of the test split"),
    "closed-loop": RankTest("pass_rate", "mcnemar", "higher",
                            "McNemar's exact test on per-case pass/fail (both models)"),
    "lipschitz": RankTest("random/max_quotient", "wilcoxon", "lower",
                          "Wilcoxon signed-rank on per-pair |q̂ − q|"),
}
_TEST_NAMES = {"wilcoxon": "Wilcoxon signed-rank", "mcnemar": "McNemar's exact test"}
# What one per-case value of a task stands for: its unit of evidence, for the captions.
# Lipschitz: its ranked worst sensitivity has one value per base member (the largest
# factor over the member's radii); its per-pair columns pool a member's pairs.
_UNITS: dict[str, str] = {"closed-loop": "plant", "adaptive": "plant", "lipschitz": "member"}


def declared_rank_test(task: str, declared: Sequence[MetricSpec],
                       rank_by: str) -> RankTest | None:
    """The paired test the primary of ``declared`` names (``MetricSpec.rank_test``), on
    the per-case values of its ``rank_on`` metric in ``rank_by``'s split, in that
    metric's declared direction; ``None`` when it names none, or when that metric has no
    direction (nothing a one-sided ranking could mean)."""
    primary = next((s for s in declared if s.primary), None)
    if primary is None or primary.rank_test is None:
        return None
    name = primary.rank_on or primary.name
    on = next((s for s in declared if s.name == name), primary)
    if on.better == "none":
        return None
    split = rank_by.rpartition("/")[0]
    column = f"{split}/{name}" if split else name
    unit = _UNITS.get(task, "case")
    return RankTest(column, primary.rank_test, on.better,
                    f"{_TEST_NAMES[primary.rank_test]} over {unit}s on the per-{unit} "
                    f"{on.title}", order_by=column)


def rank_test_for(task: str, declared: Sequence[MetricSpec], rank_by: str) -> RankTest | None:
    """The test behind ``task``'s rank groups: the one its primary declares, else the
    built-in fallback of :data:`RANK_TESTS` (tasks and records that declare none)."""
    primary = next((s for s in declared if s.primary), None)
    if primary is not None and primary.rank_test is not None:
        return declared_rank_test(task, declared, rank_by)
    return RANK_TESTS.get(task)


LEGEND = (
    "Cells read `value [lo, hi]`: a 95 % interval, by one method in every column: the "
    f"percentile bootstrap over the units of evidence ({stats.RESAMPLES} resamples, "
    "seeded), for MAE, RMSE, P95 and P99 |e|, means, medians, quantiles and shares alike "
    "(a share of 0/1 outcomes, a pass rate, is the mean of its units and bootstrapped as "
    "one, never switched to another interval by its values). When a row has several "
    "seeds the bootstrap is hierarchical: it draws seeds with replacement, then units "
    "within each drawn seed, so the interval carries the spread between seeds "
    "(retraining) as well as between units. A row whose seeds give bit-identical "
    "per-case values is deterministic: its seeds repeat one run, it is counted as one "
    "seed and its seeds column says so. With one seed an interval covers the units only, "
    "not retraining. Where every unit has the same value the bootstrap has no spread and "
    "the interval is that value (`[1, 1]`): no unit differed, which bounds nothing beyond "
    "the units seen. The reference row's comparisons with itself (an error of 0, an "
    "agreement of 1) read `by construction`, without an interval. The unit is the case, "
    "the plant for the closed loop and the adaptive loop (their intervals bootstrap over "
    "plants, since the cases of one plant share its errors (e1, e2) or its dynamics), "
    "and for Lipschitz the base member for its worst sensitivity (the member's largest "
    "factor over its radii) and the pair for its other columns (a member's pairs, one "
    "per radius, are resampled as if independent, so those intervals are somewhat too "
    "narrow). Max |e| is the largest of the cases counted under `cases`. "
    "Rank groups come from pairwise paired tests on the same units, the test each task "
    "declares (accuracy: Wilcoxon signed-rank on |e| of the test split; closed loop: "
    "Wilcoxon signed-rank over plants on the per-plant offset; Lipschitz: Wilcoxon over "
    "base members on the per-member worst sensitivity; records of older task versions: "
    "McNemar's exact test on pass/fail, Wilcoxon on per-pair |q̂ − q|), with Holm's "
    "correction at α = 0.05: rows not separated share a group (`2–3`), exact ties share "
    "a rank. Each table's caption names its test. Tasks without per-case values are "
    "ranked by value. The reference row is pinned on top and not ranked."
)

_SEED_FREE = ("seed",)


def _config_hash(record: Record) -> str:
    """The record's configuration without its seed (schema 1 records: rebuilt from the
    options in their provenance, the versions and the dataset).

    The dataset enters by the cell's ``dataset_hash``: the identity of its specification
    from record schema 3 on, so one configuration is one row whichever machine or code
    path computed its seeds; older records name the data by content, and stay rows apart.
    """
    c = record.cell
    if c.config_hash:
        return c.config_hash
    options = {k: v for k, v in record.provenance.options.items() if k not in _SEED_FREE}
    return stable_hash([c.approximator_version, c.task_version, c.dataset_hash, options])


@dataclass
class _Evidence:
    """Per-case values of one row: column -> one array per seed (seed order)."""

    arrays: dict[str, list[FloatArray]] = field(default_factory=dict)
    kinds: dict[str, str] = field(default_factory=dict)

    def add(self, record: MetricRecord) -> None:
        pc = record.metric.per_case
        if pc is not None:
            self.arrays.setdefault(record.metric.column, []).append(pc.values())
            self.kinds[record.metric.column] = pc.kind

    def deterministic(self) -> bool:
        """Whether the row has several seeds and each per-case column's values are
        bit-identical across them (:func:`~lsbench.report.stats.identical_seeds`)."""
        columns = [a for a in self.arrays.values() if len(a) > 1]
        return bool(columns) and all(len(a) == len(columns[0]) and stats.identical_seeds(a)
                                     for a in columns)

    def one_seed(self) -> _Evidence:
        """The evidence of the first seed alone (what a deterministic row rests on)."""
        return _Evidence({c: a[:1] for c, a in self.arrays.items()}, dict(self.kinds))

    def paired(self, column: str) -> FloatArray | None:
        """Per-case values averaged over seeds (common leading cases), or None."""
        arrays = self.arrays.get(column)
        if not arrays:
            return None
        n = min(a.size for a in arrays)
        with np.errstate(all="ignore"):
            stacked = np.stack([a[:n] for a in arrays])
            out = np.nanmean(stacked, axis=0) if stacked.shape[0] > 1 else stacked[0]
        return np.asarray(out, dtype=np.float64)


def _accuracy_columns(split: str, arrays: list[FloatArray]) -> tuple[
        dict[str, float], dict[str, tuple[float, float]], dict[str, int]]:
    values, intervals, cases = {}, {}, {}
    for name, statistic in (("mae", "mean"), ("rmse", "rms"), ("p95_abs", "p95"),
                            ("p99_abs", "p99")):
        ci = stats.bootstrap_interval(arrays, statistic)
        values[f"{split}/{name}"] = ci.estimate
        intervals[f"{split}/{name}"] = (ci.lo, ci.hi)
    pooled = np.concatenate(arrays)
    values[f"{split}/max_abs"] = float(np.nanmax(pooled))
    cases[f"{split}/max_abs"] = int(np.isfinite(pooled).sum())
    return values, intervals, cases


# Generic per-case kinds (``PerCase.kind``) and the statistic each is recomputed with.
LOCATION_KINDS: dict[str, str] = {"mean": "mean", "median": "median", "p5": "p5", "p95": "p95"}


def _generic_column(kind: str, arrays: list[FloatArray]) -> tuple[float, tuple[float, float]]:
    """The value and 95 % interval of a generic kind (contract: mean, median, p5, p95,
    share, passed): that statistic (a share, a pass rate: the mean), by the percentile
    bootstrap over the units, seeds then units when there are several seeds. One method
    whatever the values: a share of 0/1 outcomes and one of per-plant fractions alike."""
    ci = stats.bootstrap_interval(arrays, LOCATION_KINDS.get(kind, "mean"))
    return ci.estimate, (ci.lo, ci.hi)


# The columns an abs_error per-case column (``split/mae``) determines.
_ACCURACY_NAMES = ("mae", "rmse", "p95_abs", "p99_abs", "max_abs")


def _by_construction(evidence: _Evidence, present: Iterable[str]) -> tuple[str, ...]:
    """The reference row's columns that are 0 or 1 by construction: per-case values that
    are all one value, 0 or 1 (its comparison with itself), in a column whose task does
    not also measure it on the exact operator (``exact_<name>`` among ``present``: then it
    is a property of the reference, e.g. whether the exact controller kept the theorem's
    bound). An abs_error column brings the accuracy columns it determines."""
    known = set(present)
    out: list[str] = []
    for column, arrays in sorted(evidence.arrays.items()):
        split, _, name = column.rpartition("/")
        pooled = np.concatenate(arrays)
        finite = pooled[np.isfinite(pooled)]
        if not finite.size or not np.all(finite == finite[0]) or finite[0] not in (0.0, 1.0):
            continue
        if f"{split}/exact_{name}".lstrip("/") in known:
            continue
        if evidence.kinds[column] == "abs_error" and name == "mae":
            out += [f"{split}/{n}".lstrip("/") for n in _ACCURACY_NAMES]
        else:
            out.append(column)
    return tuple(sorted(out))


def _recompute(evidence: _Evidence) -> tuple[dict[str, float], dict[str, tuple[float, float]],
                                             dict[str, int]]:
    """Every statistic the per-case values determine, with intervals and case counts."""
    values: dict[str, float] = {}
    intervals: dict[str, tuple[float, float]] = {}
    cases: dict[str, int] = {}
    for column, arrays in sorted(evidence.arrays.items()):
        kind = evidence.kinds[column]
        split, _, name = column.rpartition("/")
        pooled = np.concatenate(arrays)
        finite = pooled[np.isfinite(pooled)]
        if not finite.size:
            continue  # nothing to recompute from: the row says so (_no_finite_values)
        if kind == "abs_error" and name == "mae":
            v, i, c = _accuracy_columns(split, arrays)
            values.update(v)
            intervals.update(i)
            cases.update(c)
        elif kind in LOCATION_KINDS or kind == "share":
            values[column], intervals[column] = _generic_column(kind, arrays)
            cases[column] = int(finite.size)
        elif kind == "passed":
            # 0/1 per case, or a pass fraction: the mean of the outcomes (> 0.5 passes).
            outcomes = [np.where(np.isfinite(a), (a > 0.5).astype(np.float64), np.nan)
                        for a in arrays]
            values[column], intervals[column] = _generic_column(kind, outcomes)
            cases[column] = int(finite.size)
        elif kind == "ultimate_bound" and finite.size:
            values[column], cases[column] = float(finite.max()), int(finite.size)
        elif kind == "min_u" and finite.size:
            values[column], cases[column] = float(finite.min()), int(finite.size)
        elif kind in ("quotient", "exact_quotient") and finite.size:
            values[column], cases[column] = float(finite.max()), int(finite.size)
    hat, exact = (f"random/{n}" for n in ("max_quotient", "exact_max_quotient"))
    if hat in values and exact in values and values[exact] > 0:
        values["random/quotient_gap"] = abs(values[hat] - values[exact]) / values[exact]
    return values, intervals, cases


def _sibling_intervals(metrics: Mapping[str, float], known: Mapping[str, tuple[float, float]]
                       ) -> dict[str, tuple[float, float]]:
    """Intervals a task computed itself (a statistic without per-case values, e.g. a rank
    correlation bootstrapped over plants): metric ``X`` with siblings ``X_lo`` and ``X_hi``
    on the same split shows ``[X_lo, X_hi]``."""
    return {column: (metrics[f"{column}_lo"], metrics[f"{column}_hi"]) for column in metrics
            if column not in known and f"{column}_lo" in metrics and f"{column}_hi" in metrics}


def _no_finite_values(evidence: _Evidence) -> tuple[str, ...]:
    """The columns whose per-case values hold no finite value (every case NaN)."""
    return tuple(column for column, arrays in sorted(evidence.arrays.items())
                 if not any(np.isfinite(a).any() for a in arrays))


def _row(records: Sequence[Record]) -> tuple[BoardRow, _Evidence]:
    first = records[0].cell
    values: dict[str, list[float]] = defaultdict(list)
    better: dict[str, str] = {}
    ok_seeds: set[int] = set()
    failures: dict[int, str] = {}
    evidence = _Evidence()
    aggregates = 0
    checkpoint = False
    for record in sorted(records, key=lambda r: r.cell.seed):
        if isinstance(record, FailureRecord):
            failures[record.cell.seed] = record.reason
            continue
        ok_seeds.add(record.cell.seed)
        values[record.metric.column].append(record.metric.value)
        better[record.metric.column] = record.metric.better
        evidence.add(record)
        aggregates += record.metric.per_case is not None
        checkpoint |= record.provenance.checkpoint is not None
    # A seed that failed and later succeeded is not a failure of this configuration.
    failures = {s: r for s, r in failures.items() if s not in ok_seeds}
    status = "failed" if not ok_seeds else ("partial" if failures else "ok")
    failure = "; ".join(f"seed {s}: {r}" for s, r in sorted(failures.items())) or None
    metrics = {k: stats.safe_mean(v) for k, v in sorted(values.items())}
    # A deterministic configuration's seeds repeat one run: one seed's evidence.
    deterministic = evidence.deterministic()
    counted = evidence.one_seed() if deterministic else evidence
    recomputed, intervals, cases = _recompute(counted)
    constructed = (_by_construction(counted, [*metrics, *recomputed]) if first.reference
                   else ())
    intervals = {c: i for c, i in intervals.items() if c not in constructed}
    unmeasured = _no_finite_values(evidence)
    metrics.update(recomputed)
    intervals.update(_sibling_intervals(metrics, intervals))
    for column in recomputed:
        better.setdefault(column, "lower")
    expects = first.task in RANK_TESTS
    row = BoardRow(
        suite=first.suite, task=first.task, rank=None, approximator=first.approximator,
        approximator_version=first.approximator_version, kind=first.approximator_kind,
        reference=first.reference, status=status, seeds=len(ok_seeds),
        failed_seeds=len(failures), metrics=dict(sorted(metrics.items())),
        better=dict(sorted(better.items())), failure=failure, config=_config_hash(records[0]),
        intervals=dict(sorted(intervals.items())), cases=dict(sorted(cases.items())),
        per_case=bool(aggregates) or not expects or not ok_seeds, checkpoint=checkpoint,
        deterministic=deterministic, by_construction=constructed,
    )
    row._no_finite = unmeasured
    return row, counted


def _data_label(record: Record) -> str:
    """The first 8 digits of the dataset identity; ``(content)`` when it hashes floats."""
    short = record.cell.dataset_hash[:8]
    return short if record.schema_version >= SPEC_IDENTITY_SCHEMA else f"{short} (content)"


def _budget_label(record: Record) -> str:
    """``epochs=3 batch_size=16 ...``: the training budget the record's cell ran with
    (record schema 5 keeps it in its key inputs); "" when it records none."""
    budget = (record.provenance.key_inputs or {}).get("budget")
    if not isinstance(budget, dict) or not budget:
        return ""
    return " ".join(f"{k}={json.dumps(v)}" for k, v in budget.items())


def _labels(records_by_config: Mapping[str, Sequence[Record]]) -> dict[str, str]:
    """A short label per configuration of one approximator: the options, version,
    dataset or training budget that differ from its other configurations (a dataset
    named by content, in records from before spec identity, is marked so; a budget
    not recorded, in records from before record schema 5, too)."""
    described: dict[str, dict[str, str]] = {}
    budgeted = any(_budget_label(records[0]) for records in records_by_config.values())
    for config, records in records_by_config.items():
        r = records[0]
        options = {k: v for k, v in r.provenance.options.items() if k not in _SEED_FREE}
        described[config] = {"version": r.cell.approximator_version,
                             "task": r.cell.task_version, "data": _data_label(r),
                             **{k: json.dumps(v, sort_keys=True) for k, v in options.items()}}
        if budgeted:  # one preset at two sizes: the same options, another budget
            described[config]["budget"] = _budget_label(r) or "not recorded"
    keys = sorted({k for d in described.values() for k in d})
    differing = [k for k in keys if len({d.get(k) for d in described.values()}) > 1]
    out = {}
    for config, d in described.items():
        parts = [f"{k}={d.get(k, '–')}" for k in differing] or [f"config {config[:8]}"]
        out[config] = ", ".join(parts)
    return out


def _row_names(configs: Mapping[tuple[str, str], Sequence[Record]]
               ) -> dict[tuple[str, str], str]:
    """Each configuration's row name on one board: its label (:attr:`CellInfo.row_name`),
    with what differs (:func:`_labels`) when configurations share it, e.g. the label run
    at two approximator versions. A label naming two configurations is refused."""
    by_label: dict[str, dict[tuple[str, str], Sequence[Record]]] = defaultdict(dict)
    for config, records in configs.items():
        by_label[records[0].cell.row_name][config] = records
    names: dict[tuple[str, str], str] = {}
    for label, shared in by_label.items():
        clash = label_clash([r for records in shared.values() for r in records[:1]])
        if clash is not None:
            raise InputError(clash, argument="store", value=label)
        if len(shared) == 1:
            names.update(dict.fromkeys(shared, label))
            continue
        differs = _labels({config[1]: records for config, records in shared.items()})
        names.update({config: f"{label} ({differs[config[1]]})" for config in shared})
    return names


def _order_by_value(rows: list[BoardRow], board: Board) -> list[BoardRow]:
    """Competition ranks by the rank metric's value (exact ties share a rank)."""
    def value(row: BoardRow) -> float:
        sign = -1.0 if row.better.get(board.rank_by) == "higher" else 1.0
        return sign * row.metrics[board.rank_by]

    ordered = sorted(rows, key=lambda r: (value(r), r.approximator, r.label or ""))
    out: list[BoardRow] = []
    for i, row in enumerate(ordered):
        rank = out[-1].rank if out and value(out[-1]) == value(row) else i + 1
        out.append(row.model_copy(update={"rank": rank, "rank_group": str(rank)}))
    return out


def _order_by_tests(rows: list[BoardRow], evidence: Mapping[int, _Evidence],
                    board: Board, spec: RankTest) -> list[BoardRow]:
    per_case = {str(i): evidence[id(r)].paired(spec.column) for i, r in enumerate(rows)}
    test = spec.test
    if spec.test == "mcnemar" and any(r.seeds > 1 and not r.deterministic for r in rows):
        test = "wilcoxon"  # per-case pass fractions over seeds are not 0/1
    if spec.column == "random/max_quotient":
        # Compare |q̂ − q| per pair: how far each map is from G_LS's own quotient.
        for i, r in enumerate(rows):
            exact = evidence[id(r)].paired("random/exact_max_quotient")
            hat = per_case[str(i)]
            per_case[str(i)] = (None if hat is None or exact is None
                                else np.abs(hat - exact[:hat.size]))
    present = {k: v for k, v in per_case.items() if v is not None}
    tests = stats.pairwise_tests(present, better=spec.better, test=test)
    groups = stats.rank_groups(list(present), tests)

    order_by = spec.order_by or board.rank_by

    def value(row: BoardRow) -> float:
        direction = spec.better if spec.order_by else row.better.get(board.rank_by)
        sign = -1.0 if direction == "higher" else 1.0
        return sign * row.metrics.get(order_by, math.inf)

    ranked = []
    for i, row in enumerate(rows):
        g = groups.get(str(i))
        if g is None:
            ranked.append((row.model_copy(update={"rank": None, "rank_group": None}),
                           (1, 0, 0, value(row))))
        else:
            ranked.append((row.model_copy(update={"rank": g.best, "rank_group": str(g),
                                                  "rank_test": test}),
                           (0, g.best, g.worst, value(row))))
    ranked.sort(key=lambda item: (*item[1], item[0].approximator, item[0].label or ""))
    return [r for r, _ in ranked]


def _rank(rows: list[BoardRow], evidence: Mapping[int, _Evidence], board: Board,
          task: str, declared: Sequence[MetricSpec] = ()) -> list[BoardRow]:
    """Reference first (unranked), then contestants by rank group, then failed rows."""
    reference = [r.model_copy(update={"rank": None, "rank_group": None})
                 for r in rows if r.reference]
    unrankable = [r.model_copy(update={"rank": None, "rank_group": None})
                  for r in rows if not r.reference
                  and (r.status == "failed" or board.rank_by not in r.metrics)]
    contestants = [r for r in rows if not r.reference and r.status != "failed"
                   and board.rank_by in r.metrics]
    spec = rank_test_for(task, declared, board.rank_by)
    if spec is not None and any(evidence[id(r)].paired(spec.column) is not None
                                for r in contestants):
        ranked = _order_by_tests(contestants, evidence, board, spec)
    else:
        ranked = _order_by_value(contestants, board)
    key = lambda r: (r.approximator, r.label or "")  # noqa: E731
    return sorted(reference, key=key) + ranked + sorted(unrankable, key=key)


def board_rows(records: Iterable[Record], declarations: Declarations, *,
               suite: str | None = None, task: str | None = None,
               latest: bool = False,
               approximators: Mapping[str, OptionInfo] | None = None) -> list[BoardRow]:
    """Ranked rows of every (suite, task) in ``records``, sorted by suite and task, the
    reference first and then by rank group; each task ranked as ``declarations`` say.

    One row per configuration (see the module docstring); ``latest`` keeps only the
    configuration of each approximator seen last in ``records`` (store order).
    ``approximators`` (:func:`lsbench.report.configuration.option_info` of the registry)
    gives each row its ``configuration``, the options in force (the training budget
    applied), and ``changed``, those set away from the approximator's defaults; without
    it both stay empty.
    """
    groups: dict[tuple[str, str, str], dict[str, list[Record]]] = defaultdict(dict)
    for record in records:
        c = record.cell
        if (suite is None or c.suite == suite) and (task is None or c.task == task):
            configs = groups[(c.suite, c.task, c.approximator)]
            config = _config_hash(record)
            # Re-inserted on every record: the dict's last entry is the latest configuration.
            entries = configs.pop(config, [])
            entries.append(record)
            configs[config] = entries
    by_board: dict[tuple[str, str], list[tuple[BoardRow, _Evidence]]] = defaultdict(list)
    # Configurations by (approximator, configuration hash): one row each.
    chosen_by_board: dict[tuple[str, str], dict[tuple[str, str], list[Record]]] = (
        defaultdict(dict))
    for (suite_name, task_name, approximator), configs in groups.items():
        chosen = dict(list(configs.items())[-1:]) if latest else configs
        chosen_by_board[(suite_name, task_name)].update(
            {(approximator, config): entries for config, entries in chosen.items()})
    for board_key, on_board in chosen_by_board.items():
        names = _row_names(on_board)
        for config_key, entries in on_board.items():
            row, evidence = _row(entries)
            options = {k: v for k, v in entries[0].provenance.options.items()
                       if k not in _SEED_FREE}
            row = row.model_copy(update={"label": names[config_key], "options": options})
            if approximators is not None:
                provenance = entries[0].provenance
                configuration, changed = configured(
                    row.approximator, provenance.options, approximators,
                    provenance.key_inputs, provenance.options_in_force)
                row = row.model_copy(update={"configuration": configuration,
                                             "changed": changed})
                row._derived = derived(row.approximator, provenance.options_in_force,
                                       approximators)
            by_board[board_key].append((row, evidence))
    rows: list[BoardRow] = []
    for (_, task_name), group in sorted(by_board.items()):
        better = {k: v for row, _ in group for k, v in row.better.items()}
        found = {id(row): ev for row, ev in group}
        declared = declarations.get(task_name, ())
        board = task_board(declared, better)
        rows += _rank([row for row, _ in group], found, board, task_name, declared)
    return rows


@dataclass
class HeadlineRow:
    """One approximator's key columns across tasks (:func:`headline_columns` titles to
    values)."""

    approximator: str
    kind: str
    reference: bool
    rank: int | None = None
    failed: list[str] = field(default_factory=list)
    values: dict[str, float] = field(default_factory=dict)
    intervals: dict[str, tuple[float, float]] = field(default_factory=dict)
    rank_group: str | None = None
    label: str | None = None
    # Titles of the columns that are 0 or 1 by construction (BoardRow.by_construction).
    by_construction: list[str] = field(default_factory=list)
    # The options in force and those set away from the approximator's defaults
    # (BoardRow.configuration and BoardRow.changed).
    configuration: dict[str, Any] = field(default_factory=dict)
    changed: dict[str, Any] = field(default_factory=dict)


def headline_rows(rows: Sequence[BoardRow], suite: str,
                  declarations: Declarations) -> list[HeadlineRow]:
    """One row per approximator of ``suite`` with its :func:`headline_columns` present.

    Ordered by the accuracy rank (then name); values are the per-task row means.
    """
    by_name: dict[str, HeadlineRow] = {}
    headline = headline_columns((r.task for r in rows if r.suite == suite), declarations)
    for row in rows:
        if row.suite != suite:
            continue
        name = row_title(row)
        entry = by_name.setdefault(name, HeadlineRow(
            approximator=row.approximator, kind=row.kind, reference=row.reference,
            label=row.label, configuration=dict(row.configuration),
            changed=dict(row.changed)))
        if row.task == "accuracy":
            entry.rank, entry.rank_group = row.rank, row.rank_group
        if row.status != "ok":
            entry.failed.append(row.task)
        for column in headline:
            if column.task == row.task and column.metric in row.metrics:
                entry.values[column.title] = row.metrics[column.metric]
                if column.metric in row.intervals:
                    entry.intervals[column.title] = row.intervals[column.metric]
                if column.metric in row.by_construction:
                    entry.by_construction.append(column.title)
    return sorted(by_name.values(),
                  key=lambda e: (not e.reference, e.rank is None, e.rank or 0,
                                 e.approximator, e.label or ""))


def _group_board(rows: Sequence[BoardRow], task: str, declarations: Declarations) -> Board:
    better = {k: v for row in rows for k, v in row.better.items()}
    return task_board(declarations.get(task, ()), better)


def board_columns(rows: Sequence[BoardRow], task: str,
                  declarations: Declarations) -> list[Column]:
    """The columns the table of ``task`` shows for ``rows``: its declared ones present."""
    present = {k for row in rows for k in row.metrics}
    return [c for c in _group_board(rows, task, declarations).columns if c.metric in present]


def ranking_test(rows: Sequence[BoardRow], task: str,
                 declarations: Declarations) -> RankTest | None:
    """The test behind the rank groups of the table of ``task`` (:func:`rank_test_for`)."""
    board = _group_board(rows, task, declarations)
    return rank_test_for(task, declarations.get(task, ()), board.rank_by)


def ranking_summary(rows: Sequence[BoardRow], task: str, declarations: Declarations) -> str:
    """How the table of ``task`` is ranked, in one sentence (plain text): the paired test
    behind its rank groups, or the metric it is ranked by; and, when every row has one
    seed, that its intervals cover the cases only."""
    board = _group_board(rows, task, declarations)
    spec = ranking_test(rows, task, declarations)
    tested = spec is not None and any(r.rank_test for r in rows)
    # Named by its column's title, as the table shows it, not by the metric's id.
    title = next((c.title for c in board.columns if c.metric == board.rank_by), board.rank_by)
    how = (f"rank groups by {spec.description}, Holm-adjusted, α = 0.05" if tested and spec
           else f"ranked by {title or 'nothing'}, by value (no per-case test)")
    unit = _UNITS.get(task, "case")
    over = (f" Intervals bootstrap over {unit}s, the unit of evidence."
            if unit != "case" else "")
    seeds = sorted({1 if r.deterministic else r.seeds for r in rows if r.status != "failed"})
    one = f" One seed: intervals cover {unit}s only." if seeds == [1] else ""
    return f"{how}.{over}{one}"


def grouped_rows(rows: Sequence[BoardRow]) -> list[tuple[tuple[str, str], list[BoardRow]]]:
    """``rows`` grouped by (suite, task), sorted: one table each."""
    groups: dict[tuple[str, str], list[BoardRow]] = defaultdict(list)
    for row in rows:
        groups[(row.suite, row.task)].append(row)
    return sorted(groups.items())

