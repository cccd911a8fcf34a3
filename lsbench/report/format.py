"""How a board writes its values and names: fixed, locale-free text, the same for every format.

- values: :func:`format_value` (by a column's declared style), :func:`format_cell` (a
  row's value with its 95 % interval or case count, or ``by construction``),
  :func:`format_seeds` (a row's seeds, a deterministic row's marked), :func:`units_note`;
- names and states: :func:`display_name`, :func:`status_text`, :func:`row_status`,
  :func:`rank_text` (a row's name, ``row_title``, is defined beside
  :class:`~lsbench.report.leaderboard.BoardRow`);
- declarations: :func:`metric_spec` and :func:`metric_label` (a figure's axis label),
  read from a task's declared :class:`~lsbench.components.MetricSpec` tuple.

The escaping of plugin-supplied text (:func:`lsbench.render.md_escape`,
:func:`lsbench.render.csv_safe`) lives with the renderers. Only the standard library:
none of this needs the statistics behind the rows.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from lsbench.components import MetricSpec
    from lsbench.report.leaderboard import BoardRow, Column, HeadlineRow

__all__ = [
    "BY_CONSTRUCTION",
    "display_name",
    "format_cell",
    "format_seeds",
    "format_value",
    "metric_label",
    "metric_spec",
    "rank_text",
    "row_status",
    "status_text",
    "unit_suffix",
    "units_note",
]

_UNIT_IN_CELL = ("time", "rate", "bytes")  # styles whose cells print their unit


def format_value(value: float | None, style: str = "sci") -> str:
    """A fixed, locale-free rendering of a metric (the same value gives the same text)."""
    if value is None:
        return "–"
    if style == "count":
        return f"{value:,.0f}"
    if style == "fraction":
        return f"{value:.3f}"
    if style == "time":
        for unit, scale in (("s", 1.0), ("ms", 1e-3), ("µs", 1e-6), ("ns", 1e-9)):
            if abs(value) >= scale or unit == "ns":
                return f"{value / scale:.3g} {unit}"
    if style == "rate":
        return f"{value:.3g}/s"
    if style == "bytes":
        for unit, scale in (("GiB", 2.0**30), ("MiB", 2.0**20), ("KiB", 2.0**10)):
            if abs(value) >= scale:
                return f"{value / scale:.3g} {unit}"
        return f"{value:.0f} B"
    return f"{value:.3g}" if value == 0 or 1e-3 <= abs(value) < 1e4 else f"{value:.2e}"


def unit_suffix(unit: str | None) -> str:
    """`` (unit)`` for a label, empty for no unit or unit ``1``."""
    return f" ({unit})" if unit and unit != "1" else ""


def metric_spec(declared: Sequence[MetricSpec], name: str) -> MetricSpec | None:
    """The declaration of metric ``name`` among a task's ``declared`` metrics, or ``None``."""
    return next((s for s in declared if s.name == name), None)


def metric_label(declared: Sequence[MetricSpec], name: str, *, split: str | None = None) -> str:
    """A figure's axis label for metric ``name`` of a task that declares ``declared``: its
    declared title (``on split`` when given) and unit; the name when it is undeclared."""
    spec = metric_spec(declared, name)
    where = f" on {split}" if split else ""
    if spec is None:
        return f"{name}{where}"
    return f"{spec.title}{where}{unit_suffix(spec.unit)}"


def units_note(columns: Sequence[Column]) -> str:
    """``Units: max |e|, MAE in 1/time.`` for the declared units of ``columns`` whose
    cells do not print them (empty when there are none): every board's unit line."""
    by_unit: dict[str, list[str]] = {}
    for c in columns:
        if c.unit and c.unit != "1" and c.style not in _UNIT_IN_CELL:
            by_unit.setdefault(c.unit, []).append(c.title)
    if not by_unit:
        return ""
    return "Units: " + "; ".join(f"{', '.join(titles)} in {unit}"
                                 for unit, titles in by_unit.items()) + "."


def display_name(approximator: str, reference: bool) -> str:
    """A row's name as every board shows it: the reference is marked ``(reference)``."""
    return f"{approximator} (reference)" if reference else approximator


def status_text(status: str, failure: str | None) -> str:
    """A status as every board shows it: ``ok``, or ``failed: <why>``."""
    return "ok" if status == "ok" else f"{status}: {failure}"


def row_status(row: BoardRow) -> str:
    """A board row's status cell: :func:`status_text`, then what its values rest on
    (no per-case values, a checkpoint)."""
    notes = [] if row.per_case else ["no per-case values"]
    if getattr(row, "no_finite", ()):
        notes.append(f"no finite values ({', '.join(row.no_finite)})")
    if row.checkpoint:
        notes.append("from checkpoint")
    return "; ".join([status_text(row.status, row.failure), *notes])


def format_seeds(row: BoardRow) -> str:
    """The seeds cell: how many seeds ran; a deterministic row's (bit-identical seeds)
    ``3 (identical: counted as 1)``."""
    if getattr(row, "deterministic", False):
        return f"{row.seeds} (identical: counted as 1)"
    return str(row.seeds)


def rank_text(row: BoardRow | HeadlineRow) -> str:
    """The rank cell: ``ref`` for the reference, the rank group, or ``–``."""
    if row.reference:
        return "ref"
    return row.rank_group or (str(row.rank) if row.rank is not None else "–")


BY_CONSTRUCTION = "by construction"


def format_cell(row: BoardRow, column: Column) -> str:
    """``value [lo, hi]`` where the row has an interval; max |e| with its case count;
    ``value (by construction)`` for a reference's comparison with itself."""
    value = row.metrics.get(column.metric)
    text = format_value(value, column.style)
    if value is not None and column.metric in getattr(row, "by_construction", ()):
        return f"{text} ({BY_CONSTRUCTION})"
    interval = row.intervals.get(column.metric)
    if value is not None and interval is not None:
        lo, hi = (format_value(v, column.style) for v in interval)
        text = f"{text} [{lo}, {hi}]"
    cases = row.cases.get(column.metric)
    if value is not None and cases is not None and interval is None:
        text = f"{text} (n={cases:,})"
    return text
