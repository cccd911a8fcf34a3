"""One rendering of tabular output for every command: table, md, csv, json.

A command builds a :class:`Table` (a title, :class:`Field` columns and rows of cell
strings already formatted, plus the raw values for CSV and JSON) and hands it to
:func:`render`; the boards' tables come from :mod:`lsbench.report.tables`, and the web
page renders the same tables (:func:`lsbench.report.html.html_table`). The terminal
table fits the given width: columns of low priority are dropped first, then text
columns wrap at spaces; a numeric column is never narrowed, so a number is never cut
or elided (when nothing fits, the line runs wider than the terminal instead). Every
string shown on a terminal is escaped first (:func:`terminal_escape`): a plugin's name
cannot move the cursor or recolour it. Markdown cells are escaped (:func:`md_escape`),
and CSV cells cannot start a spreadsheet formula (:func:`csv_safe`).
"""

from __future__ import annotations

import csv
import html
import io
import json
import re
import textwrap
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, replace
from typing import Any

__all__ = ["FORMATS", "Field", "RowMarks", "Table", "csv_safe", "fields_table", "md_escape",
           "render", "render_md", "render_tables", "render_text", "terminal_escape"]

# The output formats of the commands that print tables.
FORMATS = ("table", "md", "csv", "json")

# Characters that start Markdown syntax inside a table cell (HTML is escaped apart).
_MD_SPECIAL = re.compile(r"([\\`*_{}\[\]#!|~])")
# A comparison sign between spaces, digits, '=' or '(' (``u < 0``, ``(>= 1)``) can start
# no tag, comment or autolink (those need a letter, '/', '!' or '?' after the '<'): it
# stays as written, where an entity would show as ``&lt;`` in the raw file.
_COMPARISON = re.compile(r"(?<=[\s(])&(lt|gt);(?=[\s=\d])")


def md_escape(text: object) -> str:
    """``text`` made inert in Markdown tables: HTML-escaped (comparison signs apart),
    Markdown punctuation backslash-escaped, newlines folded (a plugin's name can contain
    anything)."""
    flat = " ".join(str(text).split())
    # Markdown first: html.escape's entities must not have their '#' escaped.
    escaped = html.escape(_MD_SPECIAL.sub(r"\\\1", flat), quote=False)
    return _COMPARISON.sub(lambda m: "<" if m.group(1) == "lt" else ">", escaped)


_FORMULA_START = ("=", "+", "-", "@", "\t", "\r")


def csv_safe(value: object) -> object:
    """A CSV cell a spreadsheet will not run: text starting with ``= + - @`` (or a tab or
    carriage return) gets a leading ``'``, as OWASP advises; numbers stay numbers."""
    if not isinstance(value, str) or not value.startswith(_FORMULA_START):
        return value
    try:
        float(value)
    except ValueError:
        return "'" + value
    return value



# C0 and C1 control characters and DEL, except the tab (folded to a space).
_CONTROL = re.compile(r"[\x00-\x08\x0a-\x1f\x7f-\x9f]")


def terminal_escape(text: object) -> str:
    """``text`` safe on a terminal: control characters shown as ``\\xNN``, tabs as spaces."""
    return _CONTROL.sub(lambda m: f"\\x{ord(m.group()):02x}", str(text).replace("\t", " "))


@dataclass(frozen=True)
class Field:
    """A column: its key in the raw rows, its title, whether it is numeric, its priority.

    ``priority`` 0 is always shown; higher numbers are dropped first when the terminal
    is too narrow. ``short``: the title on a terminal (default ``title``); ``terminal``:
    whether a terminal shows the column at all. ``right``: whether Markdown right-aligns
    it (default: when numeric). ``help``: what the column means (the web page's tooltip).
    """

    key: str
    title: str
    numeric: bool = False
    priority: int = 0
    short: str | None = None
    terminal: bool = True
    right: bool | None = None
    help: str = ""


@dataclass(frozen=True)
class RowMarks:
    """What a row carries beside its cells, for the formats that use it.

    ``flat``: the row as CSV columns (``None``: its record); ``sort``: the raw value of
    each numeric field by key, for sorting a web page's table (missing or ``None``:
    none); ``kind``: the approximator kind the page filters by; ``classes``: the row's
    classes on the page (``reference``, ``failed``); ``alert``: its ``status`` cell
    is shown as a problem.
    """

    flat: Mapping[str, Any] | None = None
    sort: Mapping[str, float | None] = field(default_factory=dict)
    kind: str = ""
    classes: tuple[str, ...] = ()
    alert: bool = False


@dataclass
class Table:
    """One table: formatted ``cells`` for table/md/html, raw ``records`` for csv/json.

    ``note`` follows the table in every text format (a units line); ``summary`` (how the
    table is ranked) precedes it, emphasised, in Markdown only.
    """

    title: str
    fields: list[Field]
    cells: list[list[str]] = field(default_factory=list)
    records: list[dict[str, Any]] = field(default_factory=list)
    note: str = ""
    summary: str = ""
    marks: list[RowMarks] = field(default_factory=list)

    def add(self, cells: Sequence[str], record: dict[str, Any],
            marks: RowMarks | None = None) -> None:
        self.cells.append([str(c) for c in cells])
        self.records.append(record)
        self.marks.append(marks if marks is not None else RowMarks())

    def csv_rows(self) -> list[Mapping[str, Any]]:
        """Each row as CSV columns: its ``flat`` mark, else its record."""
        return [m.flat if m.flat is not None else r
                for r, m in zip(self.records, self.marks, strict=True)]


def fields_table(title: str, values: Mapping[str, Any], *, digits: str = ".6g",
                 skip: Sequence[str] = ()) -> Table:
    """A summary as a two-column table, one row per field of ``values`` (but ``skip``):
    floats shown to ``digits``, every value kept raw for csv/json."""
    table = Table(title=title, fields=[Field("field", "field"), Field("value", "value")])
    for key, value in values.items():
        if key not in skip:
            table.add([key, format(value, digits) if isinstance(value, float) else str(value)],
                      {"field": key, "value": value})
    return table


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


def _on_terminal(table: Table) -> Table:
    """``table`` as a terminal shows it: its terminal fields, by their short titles."""
    shown = [i for i, f in enumerate(table.fields) if f.terminal]
    fields = [replace(table.fields[i], title=table.fields[i].short or table.fields[i].title)
              for i in shown]
    return Table(title=table.title, fields=fields, note=table.note,
                 cells=[[row[i] for i in shown] for row in table.cells])


def render_text(table: Table, width: int = 80) -> str:
    """The terminal table of ``table``, fitted to ``width`` columns."""
    table = _on_terminal(table)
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
        # A board with many split columns has a long units line: it wraps like a cell.
        lines.extend(_wrap(terminal_escape(table.note), width))
    return "\n".join(lines) + "\n"


def _right(f: Field) -> bool:
    return f.right if f.right is not None else f.numeric


def render_md(table: Table, heading_level: int = 2) -> str:
    """A Markdown table, every cell escaped (names come from plugins); no heading when
    the table has no title. The summary and the note follow it in one line, emphasised
    when there is a summary."""
    out = [f"{'#' * heading_level} {md_escape(table.title)}\n"] if table.title else []
    out.append("| " + " | ".join(md_escape(f.title) for f in table.fields) + " |")
    out.append("|" + "|".join("---:" if _right(f) else "---" for f in table.fields) + "|")
    for row in table.cells:
        out.append("| " + " | ".join(md_escape(c) for c in row) + " |")
    after = md_escape(" ".join(x for x in (table.summary, table.note) if x))
    if after:
        out += ["", f"*{after}*" if table.summary else after]
    return "\n".join(out) + "\n"


def _csv_cell(value: object) -> object:
    """A raw value as CSV text: floats exactly (``repr``), lists and dicts as JSON."""
    if value is None:
        return ""
    if isinstance(value, float):
        return repr(value)
    if isinstance(value, (list, dict)):
        return json.dumps(value)
    return value


def _csv(tables: Sequence[Table]) -> str:
    rows = [row for table in tables for row in table.csv_rows()]
    keys: list[str] = []
    for row in rows:
        keys += [k for k in row if k not in keys]
    buffer = io.StringIO()
    writer = csv.writer(buffer, lineterminator="\n")
    writer.writerow(keys)
    for row in rows:
        writer.writerow([csv_safe(_csv_cell(row.get(k))) for k in keys])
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


