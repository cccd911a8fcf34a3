"""One rendering of tabular output for every reporting command: table, md, csv, json.

A command builds a :class:`Table` (a title, :class:`Field` columns and rows of cell
strings already formatted, plus the raw values for CSV and JSON) and hands it to
:func:`render`. The terminal table fits the given width: columns of low priority are
dropped first, then text columns wrap at spaces; a numeric column is never narrowed,
so a number is never cut or elided (when nothing fits, the line runs wider than the
terminal instead). Every string shown on a terminal is escaped first
(:func:`terminal_escape`): a plugin's name cannot move the cursor or recolour it.
"""

from __future__ import annotations

import csv
import io
import json
import re
import textwrap
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

from lsbench.report import FORMATS
from lsbench.report.leaderboard import md_escape

__all__ = ["FORMATS", "Field", "Table", "render", "render_tables", "terminal_escape"]

# C0 and C1 control characters and DEL, except the tab (folded to a space).
_CONTROL = re.compile(r"[\x00-\x08\x0a-\x1f\x7f-\x9f]")


def terminal_escape(text: object) -> str:
    """``text`` safe on a terminal: control characters shown as ``\\xNN``, tabs as spaces."""
    return _CONTROL.sub(lambda m: f"\\x{ord(m.group()):02x}", str(text).replace("\t", " "))


@dataclass(frozen=True)
class Field:
    """A column: its key in the raw rows, its title, whether it is numeric, its priority.

    ``priority`` 0 is always shown; higher numbers are dropped first when the terminal
    is too narrow.
    """

    key: str
    title: str
    numeric: bool = False
    priority: int = 0


@dataclass
class Table:
    """One table: formatted ``cells`` for table/md, raw ``records`` for csv/json."""

    title: str
    fields: list[Field]
    cells: list[list[str]] = field(default_factory=list)
    records: list[dict[str, Any]] = field(default_factory=list)
    note: str = ""

    def add(self, cells: Sequence[str], record: dict[str, Any]) -> None:
        self.cells.append([str(c) for c in cells])
        self.records.append(record)


def _wrap(text: str, width: int) -> list[str]:
    # break_long_words=False: a long token (a number, a path) is never split.
    return textwrap.wrap(text, width, break_long_words=False, break_on_hyphens=False) or [""]


def _fit(table: Table, width: int) -> tuple[list[int], list[int]]:
    """Indices of the columns kept and their widths, for a terminal ``width`` wide."""
    cells = [[terminal_escape(c) for c in row] for row in table.cells]
    kept = list(range(len(table.fields)))

    def natural(i: int) -> int:
        return max([len(table.fields[i].title), *(len(r[i]) for r in cells)])

    def least(i: int) -> int:
        # A numeric column keeps its natural width; text may wrap down to its longest word.
        if table.fields[i].numeric:
            return natural(i)
        words = [w for r in cells for w in r[i].split()] + table.fields[i].title.split()
        return max([1, *(len(w) for w in words)])

    def total(widths: Sequence[int]) -> int:
        return sum(widths) + 2 * (len(widths) - 1)

    widths = [natural(i) for i in kept]
    while total(widths) > width:
        droppable = [i for i in kept if table.fields[i].priority > 0]
        if not droppable:
            break
        drop = max(droppable, key=lambda i: (table.fields[i].priority, i))
        widths.pop(kept.index(drop))
        kept.remove(drop)
    # Narrow the widest text columns one character at a time down to their least width.
    floor = [least(i) for i in kept]
    while total(widths) > width:
        slack = [j for j in range(len(kept)) if widths[j] > floor[j]]
        if not slack:
            break
        j = max(slack, key=lambda j: widths[j])
        widths[j] -= 1
    return kept, widths


def render_text(table: Table, width: int = 80) -> str:
    """The terminal table of ``table``, fitted to ``width`` columns."""
    kept, widths = _fit(table, width)
    fields = [table.fields[i] for i in kept]
    lines = [terminal_escape(table.title)] if table.title else []

    def emit(row: Sequence[str]) -> None:
        wrapped = [_wrap(terminal_escape(text), w) for text, w in zip(row, widths, strict=True)]
        for n in range(max(len(w) for w in wrapped)):
            parts = []
            for f, w, lines_ in zip(fields, widths, wrapped, strict=True):
                text = lines_[n] if n < len(lines_) else ""
                parts.append(text.rjust(w) if f.numeric else text.ljust(w))
            lines.append("  ".join(parts).rstrip())

    emit([f.title for f in fields])
    lines.append("  ".join("-" * w for w in widths))
    for row in table.cells:
        emit([row[i] for i in kept])
    dropped = [f.title for i, f in enumerate(table.fields) if i not in kept]
    if dropped:
        lines.append(f"(not shown at {width} columns: {', '.join(dropped)}; "
                     "--format md or a wider terminal shows them)")
    if table.note:
        lines.append(terminal_escape(table.note))
    return "\n".join(lines) + "\n"


def render_md(table: Table, heading_level: int = 2) -> str:
    """A Markdown table, every cell escaped (names come from plugins)."""
    out = [f"{'#' * heading_level} {md_escape(table.title)}\n"] if table.title else []
    out.append("| " + " | ".join(md_escape(f.title) for f in table.fields) + " |")
    out.append("|" + "|".join("---:" if f.numeric else "---" for f in table.fields) + "|")
    for row in table.cells:
        out.append("| " + " | ".join(md_escape(c) for c in row) + " |")
    if table.note:
        out += ["", md_escape(table.note)]
    return "\n".join(out) + "\n"


def _csv(tables: Sequence[Table]) -> str:
    keys: list[str] = []
    for table in tables:
        for record in table.records:
            keys += [k for k in record if k not in keys]
    buffer = io.StringIO()
    writer = csv.writer(buffer, lineterminator="\n")
    writer.writerow(keys)
    for table in tables:
        for record in table.records:
            writer.writerow(["" if record.get(k) is None else
                             repr(record[k]) if isinstance(record[k], float) else
                             json.dumps(record[k]) if isinstance(record[k], (list, dict)) else
                             record[k] for k in keys])
    return buffer.getvalue()


def render_tables(tables: Sequence[Table], fmt: str, *, width: int = 80) -> str:
    """``tables`` in one of :data:`FORMATS` (``width`` is for ``table``)."""
    if fmt == "table":
        return "\n".join(render_text(t, width) for t in tables)
    if fmt == "md":
        return "\n".join(render_md(t) for t in tables)
    if fmt == "csv":
        return _csv(tables)
    if fmt == "json":
        records = [r for t in tables for r in t.records]
        return json.dumps(records, indent=2, sort_keys=True, ensure_ascii=False,
                          default=str) + "\n"
    raise ValueError(f"unknown format {fmt!r}; expected one of {', '.join(FORMATS)}")


def render(table: Table, fmt: str, *, width: int = 80) -> str:
    """One table in ``fmt``."""
    return render_tables([table], fmt, width=width)


# -- boards ------------------------------------------------------------------------

# BoardRow fields every board shows in its own way; any other field (one a later
# version of the rows adds) is shown generically, so it reaches every format.
# rank_group, label, intervals and cases enter the rank, name and metric cells; the
# configuration hash, the test name and the flags are in the JSON and CSV formats.
_KNOWN_ROW_FIELDS = frozenset({
    "suite", "task", "rank", "approximator", "approximator_version", "kind", "reference",
    "status", "seeds", "failed_seeds", "metrics", "better", "failure", "rank_group",
    "config", "label", "intervals", "cases", "per_case", "checkpoint", "rank_test"})
_KNOWN_HEADLINE_FIELDS = frozenset({"approximator", "kind", "reference", "rank", "failed",
                                    "values", "intervals", "rank_group", "label"})


def _shown(value: object, style: str = "sci") -> str:
    from lsbench.report.leaderboard import format_value

    if isinstance(value, bool) or value is None or isinstance(value, str):
        return "–" if value is None else str(value)
    if isinstance(value, (int, float)):
        return format_value(float(value), style) if isinstance(value, float) else str(value)
    if isinstance(value, (list, tuple)):
        return "[" + ", ".join(_shown(v, style) for v in value) + "]"
    return str(value)


def _extras(obj: Any, names: Sequence[str], columns: Sequence[Any],
            key_of: Any) -> tuple[list[Field], list[str], dict[str, Any]]:
    """Generic columns for the fields ``names`` of ``obj`` (per-metric dicts spread out)."""
    fields: list[Field] = []
    cells: list[str] = []
    raw: dict[str, Any] = {}
    for name in names:
        value = getattr(obj, name)
        raw[name] = value.model_dump(mode="json") if hasattr(value, "model_dump") else value
        if isinstance(value, dict):
            for column in columns:
                key = key_of(column)
                if key in value:
                    fields.append(Field(f"{name}:{key}", f"{column.title} {name}", True, 50))
                    cells.append(_shown(value[key], column.style))
        else:
            fields.append(Field(name, name.replace("_", " "), False, 40))
            cells.append(_shown(value))
    return fields, cells, raw


def _row_extras(row: Any) -> list[str]:
    return sorted(n for n in type(row).model_fields if n not in _KNOWN_ROW_FIELDS)


def board_tables(rows: Sequence[Any]) -> list[Table]:
    """One :class:`Table` per (suite, task) of board rows, columns as on the leaderboard."""
    from lsbench.report.leaderboard import (
        board_columns,
        display_name,
        format_cell,
        grouped_rows,
        rank_text,
        row_title,
        units_note,
    )

    tables: list[Table] = []
    for (suite, task), group in grouped_rows(rows):
        columns = board_columns(group, task)
        extras = sorted({n for row in group for n in _row_extras(row)})
        table = Table(title=f"{suite}: {task}", fields=[], note=units_note(columns))
        for row in group:
            name = display_name(row_title(row), row.reference)
            status = "ok" if row.status == "ok" else f"{row.status}: {row.failure}"
            if not row.per_case:
                status += "; no per-case values"
            extra_fields, extra_cells, _ = _extras(row, extras, columns,
                                                           lambda c: c.metric)
            fields = [Field("rank", "#", True), Field("approximator", "approximator"),
                      Field("kind", "kind", priority=30),
                      *[Field(c.metric, c.title, True, 0 if i < 2 else 2 + i)
                        for i, c in enumerate(columns)],
                      *extra_fields, Field("seeds", "seeds", True, 29),
                      Field("status", "status")]
            if len(fields) > len(table.fields):
                table.fields = fields
            table.add([rank_text(row), name, row.kind,
                       *[format_cell(row, c) for c in columns],
                       *extra_cells, str(row.seeds), status],
                      row.model_dump(mode="json"))
        tables.append(table)
    return tables


def headline_table(rows: Sequence[Any], suite: str) -> Table:
    """The suite's headline board (one row per approximator, key columns across tasks)."""
    from lsbench.report.leaderboard import (
        display_name,
        format_value,
        headline_columns,
        headline_rows,
        row_title,
        units_note,
    )

    entries = headline_rows(rows, suite)
    columns = headline_columns(r.task for r in rows if r.suite == suite)
    present = [c for c in columns if any(c.title in e.values for e in entries)]
    extras = sorted({n for e in entries for n in vars(e) if n not in _KNOWN_HEADLINE_FIELDS})
    table = Table(title=f"{suite}: headline", fields=[], note=units_note(present))
    def cell(e: Any, c: Any) -> str:
        text = format_value(e.values.get(c.title), c.style)
        if c.title in e.intervals:
            lo, hi = (format_value(v, c.style) for v in e.intervals[c.title])
            text = f"{text} [{lo}, {hi}]"
        return text

    for e in entries:
        name = display_name(row_title(e), e.reference)
        status = "ok" if not e.failed else "failed: " + ", ".join(e.failed)
        extra_fields, extra_cells, extra_raw = _extras(e, extras, present, lambda c: c.title)
        table.fields = [Field("approximator", "approximator"),
                        Field("kind", "kind", priority=30),
                        *[Field(c.metric, c.title, True, 0 if i < 3 else 2 + i)
                          for i, c in enumerate(present)],
                        *extra_fields, Field("status", "status")]
        table.add([name, e.kind, *[cell(e, c) for c in present], *extra_cells, status],
                  {"suite": suite, "approximator": e.approximator, "kind": e.kind,
                   "reference": e.reference, "rank": e.rank, "failed": list(e.failed),
                   **{c.title: e.values.get(c.title) for c in present}, **extra_raw})
    return table
