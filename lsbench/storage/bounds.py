"""What an imported value may be: bounded by its metric, consistent with its cell.

An untrusted results file could carry values no task computes (1.7e308, a negative
count, a fraction of 3, per-case arrays of another length than the cell's cases, an
aggregate its own per-case values do not give). Boards then overflow or show what was
never measured, and the store is append-only, so :func:`verify_values` refuses such a
file before a cell is written. The bounds come from the metric itself (its unit), from
its task's declaration (:class:`~lsbench.components.MetricSpec`: style and tolerance)
and from the per-case kinds the shipped tasks write; an aggregate is recomputed from its
per-case values and must agree within the metric's declared tolerance
(:func:`~lsbench.components.metric_tolerance`).

A NaN per-case value marks a case that was not measured (a closed-loop case that failed
before it had the value), so it must match what the cell records: kinds measured on
every case a cell ran (|e|, pass/fail, quotients) hold none, no array of a cell and split
holds one at a case that such an array, or the cell's ``passed`` values, show ran to
the end, and a metric whose per-case values are all NaN has nothing to be computed
from. Series (curves) are bounded in length (:data:`MAX_SERIES_POINTS`, the cap the
runner applies when it records them) and magnitude, an ECDF's fractions lie in [0, 1],
a per-case seed is one a suite can have, and a wall time is at most
:data:`MAX_WALL_TIME_S`. A training budget in a cell's key inputs (record schema 5)
holds at most :data:`MAX_BUDGET_FIELDS` numbers, each finite and at most
:data:`MAX_BUDGET_VALUE` in magnitude (or null), and the options in force a record
shows are exactly its options with that budget applied
(:func:`lsbench.learned.in_force.options_in_force`): a file cannot show epochs its cell
did not run with.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import TypeAlias

import numpy as np
from numpy.typing import NDArray

from lsbench.components import (
    DEFAULT_TOLERANCE,
    LABEL_RTOL,
    Declarations,
    MetricSpec,
    metric_tolerance,
)
from lsbench.learned.in_force import options_in_force
from lsbench.storage.records import MetricRecord, Record
from lsbench.suites import MAX_SEED

__all__ = ["MAX_BUDGET_FIELDS", "MAX_BUDGET_VALUE", "MAX_MAGNITUDE", "MAX_SERIES_POINTS",
           "MAX_WALL_TIME_S", "Problem", "series_points", "verify_values"]

# (record index, field, message): the caller words the refusal.
Problem: TypeAlias = tuple[int, str, str]
FloatArray: TypeAlias = NDArray[np.float64]

# No task measures anything near float64's range; a sum of a few such values overflows.
MAX_MAGNITUDE = 1e300
# Units whose values cannot be negative (a time, a rate, a size).
_NON_NEGATIVE_UNITS = frozenset({"s", "1/s", "bytes"})
_NON_NEGATIVE_STYLES = frozenset({"count", "time", "rate", "bytes"})
# Per-case kinds the shipped tasks write, with the interval their values lie in.
_KIND_RANGE: dict[str, tuple[float, float]] = {
    "abs_error": (0.0, MAX_MAGNITUDE), "passed": (0.0, 1.0),
    "quotient": (0.0, MAX_MAGNITUDE), "exact_quotient": (0.0, MAX_MAGNITUDE),
    "share": (0.0, 1.0),
}
# The cell's number of cases on a split, which its per-case arrays must have.
_CASES = "n_cases"
# Per-case kinds a cell that succeeded measured on every one of its cases.
_EVERY_CASE_KINDS = frozenset({"abs_error", "passed", "quotient", "exact_quotient"})
# The metric whose 0/1 per-case values say which cases passed (ran to the end).
_PASSED = "passed"
# Values of all the series of one metric: the longest shipped curve has 4 x 201; a curve
# of millions of points is no figure, and its board would outgrow what import reads.
MAX_SERIES_POINTS = 100_000
# A cell's wall time: 115 days, far beyond any run, far below what overflows a sum.
MAX_WALL_TIME_S = 1e7
# A training budget's numbers (epochs, batch size, ...): TrainBudget has five besides the
# training size; a billion epochs is no budget, and a board shows the number as given.
MAX_BUDGET_FIELDS = 32
MAX_BUDGET_VALUE = 1e9
# Series whose values are fractions of cases (an ECDF's).
_FRACTION_SERIES = frozenset({"fraction"})


def _quantile(q: float) -> Callable[[FloatArray], float]:
    return lambda x: float(np.quantile(x, q))


def _rms(x: FloatArray) -> float:
    scale = float(np.max(np.abs(x)))
    return scale * float(np.sqrt(np.mean(np.square(x / scale)))) if scale > 0 else 0.0


# (per-case kind, metric name) -> how the metric aggregates the per-case values of its
# cell and split (finite values only), as the shipped tasks compute it.
_AGGREGATES: dict[tuple[str, str], Callable[[FloatArray], float]] = {
    ("abs_error", "mae"): lambda x: float(np.mean(x)),
    ("abs_error", "rmse"): _rms,
    ("abs_error", "max_abs"): lambda x: float(np.max(x)),
    ("abs_error", "p95_abs"): _quantile(0.95),
    ("abs_error", "p99_abs"): _quantile(0.99),
    ("passed", "pass_rate"): lambda x: float(np.mean(x)),
    ("min_u", "min_u"): lambda x: float(np.min(x)),
    ("ultimate_bound", "ultimate_bound"): lambda x: float(np.max(x)),
    ("quotient", "max_quotient"): lambda x: float(np.max(x)),
    ("exact_quotient", "exact_max_quotient"): lambda x: float(np.max(x)),
}


# The generic per-case kinds (lsbench.components.PerCase): the metric is that statistic
# of its own per-case values, whatever its name.
_OWN_AGGREGATES: dict[str, Callable[[FloatArray], float]] = {
    "mean": lambda x: float(np.mean(x)), "share": lambda x: float(np.mean(x)),
    "median": lambda x: float(np.median(x)), "p5": _quantile(0.05), "p95": _quantile(0.95),
}


def _spec(declarations: Declarations, task: str, name: str) -> MetricSpec | None:
    return next((m for m in declarations.get(task, ()) if m.name == name), None)


def _value_problem(record: MetricRecord, declarations: Declarations) -> str | None:
    """Why ``record``'s value cannot be what its metric measures, or None."""
    m = record.metric
    if not abs(m.value) <= MAX_MAGNITUDE:
        return f"{m.name} = {m.value!r} is beyond ±{MAX_MAGNITUDE:g}, which no metric measures"
    spec = _spec(declarations, record.cell.task, m.name)
    style = spec.style if spec is not None else None
    if style == "fraction" and not 0.0 <= m.value <= 1.0:
        return f"{m.name} = {m.value!r} is a fraction, so lies in [0, 1]"
    counts = style == "count" or m.name == _CASES
    if counts and not (m.value >= 0 and float(m.value).is_integer()):
        return f"{m.name} = {m.value!r} is a count, so a whole number at least 0"
    if (m.unit in _NON_NEGATIVE_UNITS or style in _NON_NEGATIVE_STYLES) and m.value < 0:
        return f"{m.name} = {m.value!r} is in {m.unit!r}, so at least 0"
    return None


def series_points(series: dict[str, tuple[float, ...]] | None) -> int:
    """How many values a metric's ``series`` hold in all."""
    return sum(len(v) for v in (series or {}).values())


def _series_problem(record: MetricRecord) -> str | None:
    """Why ``record``'s series cannot be a curve a task draws, or None."""
    series = record.metric.series or {}
    if (points := series_points(series)) > MAX_SERIES_POINTS:
        return f"{points} values in all, more than a metric may hold ({MAX_SERIES_POINTS})"
    for name, values in series.items():
        arr = np.asarray(values, dtype=np.float64)
        if arr.size and not float(np.max(np.abs(arr))) <= MAX_MAGNITUDE:
            return f"{name!r} has a value beyond ±{MAX_MAGNITUDE:g}, which no curve holds"
        if name in _FRACTION_SERIES and arr.size and not (
                float(arr.min()) >= 0.0 and float(arr.max()) <= 1.0):
            bad = float(arr[(arr < 0.0) | (arr > 1.0)][0])
            return f"{name!r} holds {bad!r}; fractions of cases lie in [0, 1]"
    return None


def _provenance_problem(record: Record) -> tuple[str, str] | None:
    """(field, why) when ``record``'s wall or fit time cannot be a cell's, else None."""
    p = record.provenance
    if not p.wall_time_s <= MAX_WALL_TIME_S:
        return "provenance.wall_time_s", (f"{p.wall_time_s!r} s, more than a cell may take "
                                          f"({MAX_WALL_TIME_S:g} s)")
    if p.fit_time_s is not None and not p.fit_time_s <= p.wall_time_s:
        return "provenance.fit_time_s", (f"{p.fit_time_s!r} s, more than the cell's wall "
                                         f"time {p.wall_time_s!r} s that includes it")
    budget = (p.key_inputs or {}).get("budget")
    if budget is not None and (why := _budget_problem(budget)) is not None:
        return "provenance.key_inputs.budget", why
    if p.options_in_force is not None and p.options_in_force != options_in_force(
            p.options, budget if isinstance(budget, dict) else None):
        return "provenance.options_in_force", ("not the record's options with the training "
                                               "budget of its key inputs applied")
    return None


def _budget_problem(budget: object) -> str | None:
    """Why ``budget`` (a cell's ``key_inputs.budget``) cannot be a training budget."""
    if not isinstance(budget, dict):
        return f"is a {type(budget).__name__}, not an object of a budget's numbers"
    if len(budget) > MAX_BUDGET_FIELDS:
        return f"{len(budget)} fields, more than a budget has ({MAX_BUDGET_FIELDS})"
    for name, value in budget.items():
        number = isinstance(value, int | float) and not isinstance(value, bool)
        if value is not None and not (number and abs(value) <= MAX_BUDGET_VALUE):
            shown = _short(value) if isinstance(value, int) else repr(value)[:40]
            return (f"{name} = {shown}: a budget's numbers are null or at most "
                    f"{MAX_BUDGET_VALUE:g} in magnitude")
    return None


def _per_case_problem(record: MetricRecord) -> str | None:
    """Why ``record``'s per-case values cannot be what their kind is, or None."""
    pc = record.metric.per_case
    if pc is None:
        return None
    if pc.seed is not None and not 0 <= pc.seed <= MAX_SEED:
        return f"seed {_short(pc.seed)} is not a seed a suite can have (0 to {MAX_SEED})"
    values = pc.values()
    missing = int(np.isnan(values).sum())
    if missing and pc.kind in _EVERY_CASE_KINDS:
        return (f"{missing} of {pc.count} {pc.kind} values are NaN, but {pc.kind} is "
                "measured on every case a cell ran")
    measured = values[~np.isnan(values)]
    if measured.size and not float(np.max(np.abs(measured))) <= MAX_MAGNITUDE:
        return f"a value is beyond ±{MAX_MAGNITUDE:g}, which no metric measures"
    lo, hi = _KIND_RANGE.get(pc.kind, (-MAX_MAGNITUDE, MAX_MAGNITUDE))
    if measured.size and float(measured.min()) < lo:
        return f"{pc.kind} values are at least {lo:g}, got {float(measured.min())!r}"
    if measured.size and float(measured.max()) > hi:
        return f"{pc.kind} values are at most {hi:g}, got {float(measured.max())!r}"
    return None


def _short(number: int) -> str:
    """``number`` in at most a few dozen characters (an import may hold 10**4000)."""
    text = str(number) if abs(number) < 10**30 else f"of {len(str(abs(number)))} digits"
    return text


def _own_problems(records: Sequence[Record], declarations: Declarations) -> list[Problem]:
    out: list[Problem] = []
    for index, record in enumerate(records):
        if (found := _provenance_problem(record)) is not None:
            out.append((index, *found))
        if not isinstance(record, MetricRecord):
            continue
        if (why := _value_problem(record, declarations)) is not None:
            out.append((index, "metric.value", why))
        if (why := _per_case_problem(record)) is not None:
            out.append((index, "metric.per_case", why))
        if (why := _series_problem(record)) is not None:
            out.append((index, "metric.series", why))
    return out


def _by_cell_split(records: Sequence[Record]) -> dict[tuple[str, str], list[int]]:
    groups: dict[tuple[str, str], list[int]] = {}
    for index, record in enumerate(records):
        if isinstance(record, MetricRecord):
            groups.setdefault((record.cell.key(), record.metric.split or ""), []).append(index)
    return groups


def _length_problems(records: Sequence[Record], indices: Sequence[int]) -> list[Problem]:
    """Per-case arrays of one cell and split have one length: the split's ``n_cases``."""
    metrics = {i: records[i] for i in indices}
    cases = next((float(r.metric.value) for r in metrics.values()
                  if isinstance(r, MetricRecord) and r.metric.name == _CASES), None)
    first: tuple[int, int] | None = None
    out: list[Problem] = []
    for index, record in metrics.items():
        pc = record.metric.per_case if isinstance(record, MetricRecord) else None
        if pc is None:
            continue
        if cases is not None and pc.count != cases:
            out.append((index, "metric.per_case.count", f"{pc.count} per-case values, but the "
                        f"cell reports {_CASES} = {cases:g} on this split"))
        elif first is not None and pc.count != first[1]:
            out.append((index, "metric.per_case.count", f"{pc.count} per-case values, but "
                        f"record {first[0]} of the same cell and split has {first[1]}"))
        first = first or (index, pc.count)
    return out


def _nan_problems(records: Sequence[Record], indices: Sequence[int]) -> list[Problem]:
    """A NaN (a case not measured) only where the cell and split show the case did not
    run to the end: never where a kind measured on every case, or ``passed`` = 1, says
    it did."""
    metrics = [(i, r) for i in indices if isinstance(r := records[i], MetricRecord)
               and r.metric.per_case is not None]
    ran: tuple[str, NDArray[np.bool_]] | None = None
    for _, r in metrics:
        pc = r.metric.per_case
        assert pc is not None
        if pc.kind in _EVERY_CASE_KINDS:
            ran = (f"the cell's {pc.kind} values", np.ones(pc.count, dtype=bool))
            break
        if r.metric.name == _PASSED:
            ran = ("the cell's passed values", pc.values() == 1.0)
    if ran is None:
        return []
    out: list[Problem] = []
    for index, r in metrics:
        values = r.metric.per_case.values() if r.metric.per_case is not None else None
        if values is None or values.shape != ran[1].shape:
            continue  # another length is refused by the length check
        if (bad := np.flatnonzero(np.isnan(values) & ran[1])).size:
            out.append((index, "metric.per_case", f"{bad.size} NaN values (not measured), "
                        f"the first at case {int(bad[0])}, where {ran[0]} show the case ran"))
    return out


def _aggregate_problems(records: Sequence[Record], indices: Sequence[int],
                        declarations: Declarations) -> list[Problem]:
    """Each aggregate recomputed from the per-case values of its cell and split."""
    metrics = [(i, r) for i in indices if isinstance(r := records[i], MetricRecord)]
    arrays = {r.metric.per_case.kind: r.metric.per_case.values()
              for _, r in metrics if r.metric.per_case is not None}
    out: list[Problem] = []
    for index, record in metrics:
        own = record.metric.per_case
        pairs = [(kind, _AGGREGATES.get((kind, record.metric.name)), values)
                 for kind, values in arrays.items()]
        if own is not None and own.kind in _OWN_AGGREGATES:
            pairs = [(own.kind, _OWN_AGGREGATES[own.kind], own.values())]
        for kind, statistic, values in pairs:
            finite = values[np.isfinite(values)]
            if statistic is None:
                continue
            if not finite.size:  # nothing was measured, so nothing gives the value
                out.append((index, "metric.value", f"{record.metric.name} = "
                            f"{record.metric.value!r}, but every one of the cell's {kind} "
                            "per-case values is NaN (not measured)"))
                continue
            with np.errstate(all="ignore"):
                expected = statistic(finite)
            tolerance = metric_tolerance(declarations.get(record.cell.task, ()),
                                         record.metric.name, record.metric.unit)
            if not tolerance.judged:
                tolerance = DEFAULT_TOLERANCE
            allowed = tolerance.atol + max(tolerance.rtol, LABEL_RTOL) * abs(expected)
            if not abs(record.metric.value - expected) <= allowed:
                out.append((index, "metric.value", f"{record.metric.name} = "
                            f"{record.metric.value!r}, but recomputed from the cell's "
                            f"{kind} per-case values it is {expected!r} (tolerance "
                            f"{allowed:.3g})"))
    return out


def verify_values(records: Sequence[Record], declarations: Declarations) -> Problem | None:
    """The first value of ``records`` that its metric cannot have (see the module doc),
    or None: every record's own bounds first, then each cell's consistency."""
    own = _own_problems(records, declarations)
    if own:
        return own[0]
    for indices in _by_cell_split(records).values():
        found = (_length_problems(records, indices) or _nan_problems(records, indices)
                 or _aggregate_problems(records, indices, declarations))
        if found:
            return min(found)
    return None

