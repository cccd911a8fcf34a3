"""Board rows as tables: the one adapter every format and command renders from.

:func:`board_tables` makes one :class:`~lsbench.render.Table` per (suite, task)
of :class:`~lsbench.report.leaderboard.BoardRow` rows, :func:`headline_table` the
suite's headline (one row per approximator, the key columns the tasks declare). The
terminal, Markdown, CSV and JSON renderers (:mod:`lsbench.render`) and the web
page (:mod:`lsbench.report.html`) all draw these tables, so a board reads the same in
each: the same columns, titles and cells, which a format may leave out (a terminal
has no room for the version column) but never words differently.

The raw values travel with the cells: JSON lists each row's fields, CSV one column per
metric (with ``_lo``/``_hi`` where a row has an interval), the page sorts by them. A
field a later version of the rows adds (one this module does not know) is shown
generically, so it reaches every format.
"""

from __future__ import annotations

import json
from collections.abc import Callable, Sequence
from typing import Any

from lsbench.render import Field, RowMarks, Table
from lsbench.report.captions import Notes, table_captions
from lsbench.report.configuration import DERIVED_MARK, DERIVED_NOTE, describe, marked
from lsbench.report.format import (
    BY_CONSTRUCTION,
    display_name,
    format_cell,
    format_seeds,
    format_value,
    rank_text,
    row_status,
    status_text,
    units_note,
)
from lsbench.report.leaderboard import (
    BoardRow,
    Column,
    Declarations,
    HeadlineRow,
    board_columns,
    grouped_rows,
    headline_columns,
    headline_rows,
    ranking_summary,
    row_title,
)

__all__ = ["board_tables", "configuration_table", "headline_table"]

# BoardRow fields every board shows in its own way; any other field (one a later
# version of the rows adds) is shown generically, so it reaches every format.
# rank_group, label, intervals and cases enter the rank, name and metric cells; the
# configuration hash, the test name and the flags are in the JSON and CSV formats.
_KNOWN_ROW_FIELDS = frozenset({
    "suite", "task", "rank", "approximator", "approximator_version", "kind", "reference",
    "status", "seeds", "failed_seeds", "metrics", "better", "failure", "rank_group",
    "config", "label", "options", "intervals", "cases", "per_case", "checkpoint",
    "rank_test", "configuration", "changed", "deterministic", "by_construction"})
_KNOWN_HEADLINE_FIELDS = frozenset({"approximator", "kind", "reference", "rank", "failed",
                                    "values", "intervals", "rank_group", "label", "changed",
                                    "configuration", "by_construction"})


def _titled(row: BoardRow | HeadlineRow) -> str:
    """:func:`row_title`, and beside it the options the row set away from the
    approximator's defaults (``fno (non-default: epochs=8)``: the first few; all of them
    in :func:`configuration_table`)."""
    return marked(row_title(row), row.changed)


def _shown(value: object, style: str = "sci") -> str:
    if isinstance(value, bool) or value is None or isinstance(value, str):
        return "–" if value is None else str(value)
    if isinstance(value, (int, float)):
        return format_value(float(value), style) if isinstance(value, float) else str(value)
    if isinstance(value, (list, tuple)):
        return "[" + ", ".join(_shown(v, style) for v in value) + "]"
    return str(value)


def _raw(value: Any) -> Any:
    return value.model_dump(mode="json") if hasattr(value, "model_dump") else value


Extras = tuple[list[Field], list[list[str]], list[dict[str, Any]]]


def _extras(objs: Sequence[Any], names: Sequence[str], columns: Sequence[Column],
            key_of: Callable[[Column], str]) -> Extras:
    """Generic columns for the fields ``names`` of ``objs``: the fields, each object's
    cells and raw values. A per-metric dict is spread into one column per ``columns``
    entry some object has."""
    fields: list[Field] = []
    cells: list[list[str]] = [[] for _ in objs]
    raws: list[dict[str, Any]] = [{} for _ in objs]
    for name in names:
        values = [getattr(obj, name, None) for obj in objs]
        for raw, value in zip(raws, values, strict=True):
            raw[name] = _raw(value)
        if not any(isinstance(v, dict) for v in values):
            fields.append(Field(name, name.replace("_", " "), False, 40))
            for row, value in zip(cells, values, strict=True):
                row.append(_shown(value))
            continue
        for column in columns:
            key = key_of(column)
            if any(isinstance(v, dict) and key in v for v in values):
                fields.append(Field(f"{name}:{key}", f"{column.title} {name}", True, 50))
                for row, value in zip(cells, values, strict=True):
                    row.append(_shown(value.get(key) if isinstance(value, dict) else None,
                                      column.style))
    return fields, cells, raws


def _row_extras(rows: Sequence[BoardRow]) -> list[str]:
    return sorted({n for row in rows for n in type(row).model_fields
                   if n not in _KNOWN_ROW_FIELDS})


def _flat(row: BoardRow, metrics: Sequence[str], bounded: set[str]) -> dict[str, Any]:
    """The row as CSV columns: its fields, every metric of the board (with ``_lo`` and
    ``_hi`` where some row has an interval), the options (JSON), then the failure."""
    flat: dict[str, Any] = {
        "suite": row.suite, "task": row.task, "rank": row.rank, "rank_group": row.rank_group,
        "approximator": row.approximator, "label": row.label,
        "approximator_version": row.approximator_version, "kind": row.kind,
        "reference": str(row.reference).lower(), "status": row.status, "seeds": row.seeds,
        "failed_seeds": row.failed_seeds}
    for m in metrics:
        flat[m] = row.metrics.get(m)
        if m in bounded:
            flat[f"{m}_lo"], flat[f"{m}_hi"] = row.intervals.get(m, (None, None))
    # One JSON column: the header stays the same whatever options the plugins have.
    flat["options"] = json.dumps(row.options, sort_keys=True)
    flat["failure"] = row.failure
    return flat


def _board_fields(columns: Sequence[Column], extras: Sequence[Field]) -> list[Field]:
    return [Field("rank", "rank", True, short="#"), Field("approximator", "approximator"),
            Field("approximator_version", "version", terminal=False),
            Field("kind", "kind", priority=30),
            # Cells carry intervals: Markdown leaves them unaligned, as text.
            *[Field(c.metric, c.title, True, 0 if i < 2 else 2 + i, right=False,
                    help=c.help or c.metric) for i, c in enumerate(columns)],
            *extras, Field("seeds", "seeds", True, 29, right=False), Field("status", "status")]


def _board_table(suite: str, task: str, group: Sequence[BoardRow],
                 declarations: Declarations, metrics: Sequence[str],
                 bounded: set[str], notes: Notes) -> Table:
    columns = board_columns(group, task, declarations)
    extra_fields, extra_cells, extra_raws = _extras(group, _row_extras(group), columns,
                                                    lambda c: c.metric)
    # Under the table: the units, then its sample size, listed cases and notes.
    captions = table_captions(group, declarations.get(task, ()), notes.get(task, ()))
    table = Table(title=f"{suite}: {task}", fields=_board_fields(columns, extra_fields),
                  note=" ".join(x for x in (units_note(columns), *captions) if x),
                  summary=ranking_summary(group, task, declarations))
    for row, cells, raw in zip(group, extra_cells, extra_raws, strict=True):
        flat = _flat(row, metrics, bounded) | raw
        sort = {"rank": row.rank, "seeds": row.seeds,
                **{c.metric: row.metrics.get(c.metric) for c in columns}}
        classes = tuple(c for c, on in (("reference", row.reference),
                                        ("failed", row.status == "failed")) if on)
        table.add([rank_text(row), display_name(_titled(row), row.reference),
                   row.approximator_version, row.kind,
                   *[format_cell(row, c) for c in columns], *cells, format_seeds(row),
                   row_status(row)],
                  row.model_dump(mode="json"),
                  RowMarks(flat=flat, sort=sort, kind=row.kind, classes=classes,
                           alert=row.status != "ok"))
    return table


def board_tables(rows: Sequence[BoardRow], declarations: Declarations,
                 notes: Notes | None = None) -> list[Table]:
    """One :class:`Table` per (suite, task) of ``rows``, in :func:`grouped_rows` order:
    ranked as on the leaderboard, its columns as ``declarations`` say; its note the units,
    then the captions of :mod:`lsbench.report.captions` (with the tasks' ``notes``)."""
    metrics = sorted({k for row in rows for k in row.metrics})
    bounded = {k for row in rows for k in row.intervals}
    return [_board_table(suite, task, group, declarations, metrics, bounded, notes or {})
            for (suite, task), group in grouped_rows(rows)]


def _headline_cell(entry: HeadlineRow, column: Column) -> str:
    text = format_value(entry.values.get(column.title), column.style)
    if column.title in entry.by_construction:
        return f"{text} ({BY_CONSTRUCTION})"
    if column.title in entry.intervals:
        lo, hi = (format_value(v, column.style) for v in entry.intervals[column.title])
        text = f"{text} [{lo}, {hi}]"
    return text


def _headline_fields(columns: Sequence[Column], extras: Sequence[Field]) -> list[Field]:
    return [Field("rank", "accuracy rank", True, right=False, terminal=False),
            Field("approximator", "approximator"), Field("kind", "kind", priority=30),
            *[Field(f"{c.task}:{c.metric}", c.title, True, 0 if i < 3 else 2 + i,
                    right=False, help=c.help or c.metric) for i, c in enumerate(columns)],
            *extras, Field("status", "status")]


def headline_table(rows: Sequence[BoardRow], suite: str, declarations: Declarations) -> Table:
    """The headline of ``suite``: one row per approximator, ordered by its accuracy rank,
    with the key columns across tasks that ``declarations`` mark ``headline``."""
    entries = headline_rows(rows, suite, declarations)
    columns = headline_columns((r.task for r in rows if r.suite == suite), declarations)
    present = [c for c in columns if any(c.title in e.values for e in entries)]
    names = sorted({n for e in entries for n in vars(e) if n not in _KNOWN_HEADLINE_FIELDS})
    extra_fields, extra_cells, extra_raws = _extras(entries, names, present,
                                                    lambda c: c.title)
    table = Table(title=f"{suite}: headline", fields=_headline_fields(present, extra_fields),
                  note=units_note(present))
    for e, cells, raw in zip(entries, extra_cells, extra_raws, strict=True):
        status = status_text("failed" if e.failed else "ok", ", ".join(e.failed))
        sort = {"rank": e.rank, **{f"{c.task}:{c.metric}": e.values.get(c.title)
                                   for c in present}}
        classes = tuple(c for c, on in (("reference", e.reference),
                                        ("failed", bool(e.failed))) if on)
        table.add([rank_text(e), display_name(_titled(e), e.reference), e.kind,
                   *[_headline_cell(e, c) for c in present], *cells, status],
                  {"suite": suite, "approximator": e.approximator,
                   "label": e.label or e.approximator, "kind": e.kind,
                   "reference": e.reference, "rank": e.rank, "failed": list(e.failed),
                   "changed": dict(e.changed), "configuration": dict(e.configuration),
                   **{c.title: e.values.get(c.title) for c in present}, **raw},
                  RowMarks(sort=sort, kind=e.kind, classes=classes, alert=bool(e.failed)))
    return table


def configuration_table(rows: Sequence[BoardRow], title: str = "configurations") -> Table:
    """One row per configuration of ``rows`` (per suite and row name): its options in
    force (the training budget applied: :func:`lsbench.report.configuration.in_force`)
    and those set away from the approximator's defaults; the details of every board's
    ``(non-default: …)`` mark."""
    table = Table(title=title, fields=[
        Field("suite", "suite", priority=5), Field("approximator", "approximator"),
        Field("changed", "non-default", priority=2), Field("options", "options in force")],
        note="Options in force: the approximator's options with its training budget "
             "applied (epochs, batch size, patience, grid stride, L-BFGS steps); the seed "
             "is the row's. Non-default: the options set away from the approximator's "
             "defaults.")
    seen: set[tuple[str, str]] = set()
    for row in sorted(rows, key=lambda r: (r.suite, not r.reference, row_title(r))):
        key = (row.suite, row_title(row))
        if key in seen:
            continue
        seen.add(key)
        options = row.configuration or row.options
        # A row whose records predate the options in force says its budget is today's.
        mark = DERIVED_MARK if row.derived else ""
        table.add([row.suite, display_name(row_title(row), row.reference),
                   describe(row.changed) or "–", (describe(options) or "–") + mark],
                  {"suite": row.suite, "approximator": row.approximator,
                   "label": row.label or row.approximator, "reference": row.reference,
                   "changed": dict(row.changed), "options": dict(options),
                   "options_derived": row.derived})
    if any(row.derived for row in rows):
        table.note = f"{table.note} {DERIVED_NOTE}"
    return table
