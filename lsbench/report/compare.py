"""Two runs side by side: per approximator and metric, A, B, B / A and a verdict.

``lsbench compare A B`` is what a plugin author runs before and after a change. The
values are the leaderboard's (the mean over seeds that succeeded). Where the records
carry per-case values (one value per test case, in case order), the per-case values
of the seeds both runs have are paired, and each metric is judged by the test that
fits the statistic it is (:func:`statistic_of`, :data:`TESTS`):

- a mean of per-case values (MAE, a bias, a mean, a share): the Wilcoxon signed-rank
  test on the paired values (:func:`paired_test`; RMSE: on the squared values), or
  McNemar's exact test when every value is a 0/1 outcome;
- a quantile (P95, P99 |e|, a median): a paired percentile bootstrap of the difference
  of the two quantiles (cases resampled together, seeded);
- a maximum or minimum (max |e|, the largest quotient): no test, since one case decides
  it: the two extremes of the same cases are compared exactly, and the verdict is their
  direction, without a p-value.

"Better" is the direction the task declares for the metric (``MetricSpec.better``; the
record's own where the task declares none). A metric with no better direction (a bias)
is "differs" when the test rejects, never "better" or "worse". Where the records carry
no per-case values the row says so and nothing is tested. Cases pair only on one
dataset: runs of one task on different datasets (another ``dataset_hash``: another
dataset seed, size or split) are refused, naming both.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

from lsbench.errors import InputError
from lsbench.storage.records import MetricRecord, Record

if TYPE_CHECKING:
    from numpy.typing import NDArray

    from lsbench.components import Declarations

    FloatArray = NDArray[Any]

__all__ = ["ALPHA", "TESTS", "Comparison", "compare_records", "paired_test",
           "per_case_values", "statistic_of"]

ALPHA = 0.05
NOT_TESTED = "no per-case values: not tested"
NO_DIFFERENCE = "no significant difference"
# Resamples of the paired bootstrap of a quantile (seeded: the same runs give the same p).
BOOTSTRAP_RESAMPLES = 2000
_BOOTSTRAP_SEED = 20240917

# The statistic each metric is of, by name (the statistics of |e| that boards recompute
# from one split's per-case |e|) and else by the kind of its own per-case values.
_BY_NAME = {"mae": "mean", "rmse": "rms", "max_abs": "max", "p95_abs": "p95",
            "p99_abs": "p99"}
_BY_KIND = {"abs_error": "mean", "mean": "mean", "share": "mean", "passed": "mean",
            "median": "median", "p5": "p5", "p95": "p95", "ultimate_bound": "max",
            "quotient": "max", "exact_quotient": "max", "min_u": "min"}
_QUANTILES = {"median": 0.5, "p5": 0.05, "p95": 0.95, "p99": 0.99}
# What ``Comparison.test`` names, by statistic.
TESTS = {"mean": "Wilcoxon signed-rank on the paired per-case values",
         "rms": "Wilcoxon signed-rank on the paired squared per-case values",
         "share": "McNemar's exact test on the paired 0/1 outcomes",
         "quantile": "paired bootstrap of the difference of the quantiles",
         "extreme": "exact: the extremes of the same cases, no p-value"}


def statistic_of(name: str, kind: str | None) -> str:
    """What a metric named ``name`` whose per-case values are of ``kind`` is: ``mean``,
    ``rms``, ``median``, ``p5``, ``p95``, ``p99``, ``max`` or ``min`` (a kind this
    module does not know is taken for a mean, the contract's default)."""
    if name in _BY_NAME:
        return _BY_NAME[name]
    return _BY_KIND.get(kind or "", "mean")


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


def paired_test(a_values: Sequence[float] | FloatArray,
                b_values: Sequence[float] | FloatArray) -> float:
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
    # "B better" | "B worse" | "differs" | "same" | "no significant difference" |
    # NOT_TESTED | "only in A" | …
    verdict: str
    # The configuration's label (its board row's name; the name when it has one).
    label: str = ""
    # How the verdict was reached (a value of TESTS; "" when nothing was tested).
    test: str = ""


@dataclass
class _Side:
    values: dict[int, float]
    per_case: dict[int, tuple[float, ...] | None]
    better: str
    datasets: dict[int, str]
    approximator: str = ""
    statistic: str = "mean"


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
        kind = getattr(r.metric.per_case, "kind", None)
        side = sides.setdefault((task, name, r.metric.column), _Side(
            {}, {}, _declared_better(declarations, c.task, r.metric.name, r.metric.better),
            {}, c.approximator, statistic_of(r.metric.name, kind)))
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


def _declared_better(declarations: Declarations, task: str, name: str, recorded: str) -> str:
    """The direction of "better" the task declares for metric ``name``, else the
    record's own (a task that declares none, an undeclared metric)."""
    spec = next((s for s in declarations.get(task, ()) if s.name == name), None)
    return spec.better if spec is not None else recorded


def _direction(b_lower: bool | None, better: str) -> str:
    """The verdict of a difference found: ``b_lower`` (None: no difference at all)."""
    if b_lower is None:
        return "same"
    if better not in ("lower", "higher"):
        return "differs"
    return "B better" if b_lower == (better == "lower") else "B worse"


def _paired_cases(side_a: _Side, side_b: _Side) -> tuple[list[float], list[float]] | str:
    """The per-case values of the seeds both sides ran on one dataset, concatenated, or
    the reason there are none to pair."""
    # Only seeds run on one dataset pair their cases (case i is then the same profile).
    seeds = sorted(seed for seed in set(side_a.per_case) & set(side_b.per_case)
                   if side_a.datasets[seed] == side_b.datasets[seed])
    a_cases: list[float] = []
    b_cases: list[float] = []
    for seed in seeds:
        pa, pb = side_a.per_case[seed], side_b.per_case[seed]
        if pa is None or pb is None:
            return NOT_TESTED
        if len(pa) != len(pb):
            return "per-case values of different cases: not tested"
        a_cases += pa
        b_cases += pb
    return (a_cases, b_cases) if a_cases else NOT_TESTED


def _extreme(statistic: str, a: FloatArray, b: FloatArray) -> bool | None:
    """Whether B's extreme (``max`` or ``min``) of the cases both measured is the lower
    one; None when they are equal (or neither has a finite case)."""
    import numpy as np

    keep = np.isfinite(a) & np.isfinite(b)
    if not keep.any():
        return None
    reduce = np.max if statistic == "max" else np.min
    ea, eb = float(reduce(a[keep])), float(reduce(b[keep]))
    return None if ea == eb else eb < ea


def _bootstrap_quantile(q: float, a: FloatArray, b: FloatArray) -> tuple[float, bool | None]:
    """Two-sided p-value of a paired percentile bootstrap of quantile ``q`` of B minus
    that of A (cases resampled together), and whether B's observed quantile is lower.
    Written with numpy: scipy's bootstrap gives intervals, not this test's p-value."""
    import numpy as np

    keep = np.isfinite(a) & np.isfinite(b)
    a, b = a[keep], b[keep]
    observed = float(np.quantile(b, q) - np.quantile(a, q))
    if observed == 0.0 or a.size < 2:
        return 1.0, None if observed == 0.0 else observed < 0
    rng = np.random.default_rng(_BOOTSTRAP_SEED)
    index = rng.integers(0, a.size, size=(BOOTSTRAP_RESAMPLES, a.size))
    diff = np.quantile(b[index], q, axis=1) - np.quantile(a[index], q, axis=1)
    # The share of resampled differences on the other side of zero, twice (two-sided).
    other = np.mean(diff >= 0.0) if observed < 0 else np.mean(diff <= 0.0)
    return float(min(1.0, 2.0 * other)), observed < 0


def _verdict(side_a: _Side, side_b: _Side, alpha: float
             ) -> tuple[int, float | None, str, str]:
    """(pairs, p-value, verdict, test) of one metric of both runs (see the module)."""
    import numpy as np

    from lsbench.report.stats import (
        mcnemar_pvalue,
        safe_mean,
        safe_rms,
        wilcoxon_pvalue_of_squares,
    )

    paired = _paired_cases(side_a, side_b)
    if isinstance(paired, str):
        return 0, None, paired, ""
    a = np.asarray(paired[0], dtype=np.float64)
    b = np.asarray(paired[1], dtype=np.float64)
    statistic, better = side_a.statistic, side_a.better
    if statistic in ("max", "min"):
        return a.size, None, _direction(_extreme(statistic, a, b), better), TESTS["extreme"]
    if statistic in _QUANTILES:
        p, b_lower = _bootstrap_quantile(_QUANTILES[statistic], a, b)
        verdict = _direction(b_lower, better) if p < alpha else NO_DIFFERENCE
        return a.size, p, verdict, TESTS["quantile"]
    values = np.concatenate([a, b])
    outcomes = bool(np.all((values[np.isfinite(values)] == 0.0)
                           | (values[np.isfinite(values)] == 1.0)))
    test = "share" if outcomes and statistic == "mean" else statistic
    # An RMS is tested on the squared values, squared inside the test: values near
    # float64's limit (legal stored values) have squares past it.
    p = (mcnemar_pvalue(a, b) if test == "share"
         else wilcoxon_pvalue_of_squares(a, b) if test == "rms" else paired_test(a, b))
    if p >= alpha:
        return a.size, p, NO_DIFFERENCE, TESTS[test]
    keep = np.isfinite(a) & np.isfinite(b)
    # Paired cases, one count: the means (of the squares: as the RMS orders them) order
    # as the sums do, and cannot overflow.
    reduce = safe_rms if test == "rms" else safe_mean
    mean_a, mean_b = reduce(a[keep].tolist()), reduce(b[keep].tolist())
    b_lower = None if mean_a == mean_b else mean_b < mean_a
    return a.size, p, _direction(b_lower, better), TESTS[test]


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
        test = ""
        if side_a is None or side_b is None:
            pairs, p, verdict = 0, None, f"only in {'B' if side_a is None else 'A'}"
        else:
            _refuse_other_datasets(key, side_a, side_b)
            pairs, p, verdict, test = _verdict(side_a, side_b, alpha)
        better = (side_a or side_b).better  # type: ignore[union-attr]
        out.append(Comparison(task, approximator, metric, better, mean_a, mean_b, ratio,
                              pairs, p, verdict, label, test))
    return out
