"""Two runs side by side: per approximator and metric, A, B, B / A and a paired test.

``lsbench compare A B`` is what a plugin author runs before and after a change. The
values are the leaderboard's (the mean over seeds that succeeded). Where the records
carry per-case values (one value per test case, in case order), the per-case values
of the seeds both runs have are paired and tested with the Wilcoxon signed-rank test
(:func:`paired_test`); where they do not, the row says so and nothing is tested.
Cases pair only on one dataset: runs of one task on different datasets (another
``dataset_hash``: another dataset seed, size or split) are refused, naming both.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING

from lsbench.errors import InputError
from lsbench.storage.records import MetricRecord, Record

if TYPE_CHECKING:
    from lsbench.components import Declarations

__all__ = ["ALPHA", "Comparison", "compare_records", "paired_test", "per_case_values"]

ALPHA = 0.05
NOT_TESTED = "no per-case values: not tested"


def per_case_values(record: MetricRecord) -> tuple[float, ...] | None:
    """The record's per-case values, or ``None`` when it carries none.

    Looked up as the metric's ``per_case`` field, then the record's, then a
    ``per_case`` series: records written before per-case values existed have none.
    """
    for owner in (record.metric, record):
        values = getattr(owner, "per_case", None)
        if values is not None:
            # A records.PerCase blob decodes with .values(); a plain sequence is used as is.
            raw = values.values() if callable(getattr(values, "values", None)) else values
            return tuple(float(v) for v in raw)
    series = record.metric.series or {}
    values = series.get("per_case")
    return tuple(values) if values is not None else None


def paired_test(a_values: Sequence[float], b_values: Sequence[float]) -> float:
    """Two-sided p-value of the Wilcoxon signed-rank test on paired values (float64).

    Identical samples give 1.0 (there is no difference to test). Raises
    :class:`ValueError` when the lengths differ or there are no pairs.
    """
    import numpy as np

    from lsbench.report.stats import wilcoxon_pvalue

    a = np.asarray(a_values, dtype=np.float64)
    b = np.asarray(b_values, dtype=np.float64)
    if a.shape != b.shape or a.ndim != 1 or a.size == 0:
        raise ValueError(f"paired values need two equal non-empty 1-D samples, got "
                         f"{a.shape} and {b.shape}")
    # Pairs with a NaN (a case not measured) are dropped; identical samples give 1.0.
    return wilcoxon_pvalue(a, b)


@dataclass(frozen=True)
class Comparison:
    """One (task, approximator, metric) of both runs."""

    task: str
    approximator: str
    metric: str
    better: str
    a: float | None
    b: float | None
    ratio: float | None  # b / a; None when a is 0 or missing
    pairs: int  # paired per-case values tested (0: none)
    p_value: float | None
    verdict: str  # "B better" | "B worse" | "no significant difference" | NOT_TESTED | …
    # The configuration's label (its board row's name; the name when it has one).
    label: str = ""


@dataclass
class _Side:
    values: dict[int, float]
    per_case: dict[int, tuple[float, ...] | None]
    better: str
    datasets: dict[int, str]
    approximator: str = ""


def _collect(records: Iterable[Record], declarations: Declarations, with_suite: bool,
             all_metrics: bool, row: str | None = None) -> dict[tuple[str, str, str], _Side]:
    # Keyed by configuration label (row, when given, names every record's configuration):
    # the configurations of a sweep are compared one by one, never pooled.
    from lsbench.report.leaderboard import board_columns, board_rows, grouped_rows

    # Only what the leaderboard shows: the latest configuration of each approximator,
    # and (unless all_metrics) the columns of its board.
    rows = board_rows(list(records), declarations)
    shown = {(r.suite, r.task, r.approximator, r.approximator_version) for r in rows}
    columns = {(suite, task): {c.metric for c in board_columns(group, task, declarations)}
               for (suite, task), group in grouped_rows(rows)}
    sides: dict[tuple[str, str, str], _Side] = {}
    errors: dict[tuple[str, str, str, int], tuple[float, ...] | None] = {}
    for r in records:
        c = r.cell
        if not isinstance(r, MetricRecord) or (c.suite, c.task, c.approximator,
                                                c.approximator_version) not in shown:
            continue
        task = f"{c.suite}: {c.task}" if with_suite else c.task
        name = row or c.row_name
        if getattr(r.metric.per_case, "kind", None) == "abs_error":
            errors[(task, name, r.metric.split or "", c.seed)] = per_case_values(r)
        if not all_metrics and r.metric.column not in columns[(c.suite, c.task)]:
            continue
        side = sides.setdefault((task, name, r.metric.column),
                                _Side({}, {}, r.metric.better, {}, c.approximator))
        side.values[c.seed] = r.metric.value
        side.per_case[c.seed] = per_case_values(r)
        side.datasets[c.seed] = c.dataset_hash
    _borrow_errors(sides, errors)
    return sides


# Statistics of a split's |e| that the boards recompute from the per-case |e| one record
# of that split carries (the accuracy task's ``mae``): their cases are those values.
FROM_ERRORS = frozenset({"mae", "rmse", "max_abs", "p95_abs", "p99_abs"})


def _borrow_errors(sides: dict[tuple[str, str, str], _Side],
                   errors: dict[tuple[str, str, str, int], tuple[float, ...] | None]) -> None:
    """Give a statistic of |e| without per-case values of its own (``max_abs``) the
    per-case |e| its split's records carry, seed by seed, so that it is paired and tested
    on those cases instead of reported as having none."""
    for (task, approximator, column), side in sides.items():
        split, _, name = column.rpartition("/")
        if name not in FROM_ERRORS:
            continue
        for seed, values in side.per_case.items():
            if values is None:
                side.per_case[seed] = errors.get((task, approximator, split, seed))


def _verdict(side_a: _Side, side_b: _Side, alpha: float) -> tuple[int, float | None, str]:
    # Only seeds run on one dataset pair their cases (case i is then the same profile).
    seeds = sorted(seed for seed in set(side_a.per_case) & set(side_b.per_case)
                   if side_a.datasets[seed] == side_b.datasets[seed])
    a_cases: list[float] = []
    b_cases: list[float] = []
    for seed in seeds:
        pa, pb = side_a.per_case[seed], side_b.per_case[seed]
        if pa is None or pb is None:
            return 0, None, NOT_TESTED
        if len(pa) != len(pb):
            return 0, None, "per-case values of different cases: not tested"
        a_cases += pa
        b_cases += pb
    if not a_cases:
        return 0, None, NOT_TESTED
    p = paired_test(a_cases, b_cases)
    if p >= alpha or side_a.better == "none":
        return len(a_cases), p, "no significant difference"
    from lsbench.report.stats import safe_mean

    # Paired cases, one count: the means order as the sums do, and cannot overflow.
    b_lower = safe_mean(b_cases) < safe_mean(a_cases)
    b_better = b_lower == (side_a.better == "lower")
    return len(a_cases), p, "B better" if b_better else "B worse"


def _refuse_other_datasets(key: tuple[str, str, str], side_a: _Side, side_b: _Side) -> None:
    a_data, b_data = set(side_a.datasets.values()), set(side_b.datasets.values())
    if a_data.isdisjoint(b_data):
        def shown(hashes: set[str]) -> str:
            return ", ".join(sorted(h[:12] for h in hashes))

        raise InputError(f"A and B ran {key[0]!r} on different datasets (dataset_hash "
                         f"{shown(a_data)} in A, {shown(b_data)} in B: another dataset seed, "
                         "size or split): their cases cannot be paired; compare two runs of "
                         "one dataset", argument="A B", value=key[0])


def compare_records(a: Sequence[Record], b: Sequence[Record], declarations: Declarations, *,
                    with_suite: bool = True, alpha: float = ALPHA,
                    all_metrics: bool = False, row: str | None = None) -> list[Comparison]:
    """Every (task, approximator, metric) of ``a`` or ``b``, sorted, with its comparison.

    ``with_suite=False`` matches cells across suites (two suites of one store); with
    it, the task is labelled ``suite: task`` when the records hold several suites.
    Only the metrics the task's board shows (as ``declarations`` say) are compared
    unless ``all_metrics``. Raises :class:`~lsbench.errors.InputError` when a task of
    both was run on different datasets (no seed shares a ``dataset_hash``).

    Rows are configurations, by label (:attr:`~lsbench.storage.records.CellInfo.row_name`);
    ``row`` names the one configuration of ``a`` and of ``b`` alike, to compare two
    configurations of one store case by case.
    """
    suites = {r.cell.suite for r in (*a, *b)}
    with_suite = with_suite and len(suites) > 1
    sides_a = _collect(a, declarations, with_suite, all_metrics, row)
    sides_b = _collect(b, declarations, with_suite, all_metrics, row)
    from lsbench.report.stats import safe_mean

    out: list[Comparison] = []
    for key in sorted(set(sides_a) | set(sides_b)):
        task, label, metric = key
        side_a, side_b = sides_a.get(key), sides_b.get(key)
        approximator = (side_a or side_b).approximator  # type: ignore[union-attr]
        mean_a = safe_mean(list(side_a.values.values())) if side_a else None
        mean_b = safe_mean(list(side_b.values.values())) if side_b else None
        ratio = mean_b / mean_a if mean_a not in (None, 0.0) and mean_b is not None else None
        if side_a is None or side_b is None:
            pairs, p, verdict = 0, None, f"only in {'B' if side_a is None else 'A'}"
        else:
            _refuse_other_datasets(key, side_a, side_b)
            pairs, p, verdict = _verdict(side_a, side_b, alpha)
        better = (side_a or side_b).better  # type: ignore[union-attr]
        out.append(Comparison(task, approximator, metric, better, mean_a, mean_b, ratio,
                              pairs, p, verdict, label))
    return out
