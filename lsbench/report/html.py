"""The leaderboard web pages: self-contained static HTML, reproducible to the byte.

:func:`render_suite_page` renders ``OUT/<suite>/index.html`` from the same records and
:class:`~lsbench.report.leaderboard.BoardRow` rows as the suite's ``README.md``: the hardware,
the headline table, one table per task, the failed cells, the figures (the PNGs
beside the page, by relative link) and what every column means. :func:`render_index`
renders ``OUT/index.html``: each published suite with its headline table. The headline
and task tables are the boards' own tables (:mod:`lsbench.report.tables`), rendered by
:func:`html_table`, so the page shows the cells the README and the terminal show.

Every table is sortable by any column and every row can be filtered by approximator
kind (numeric or learned), by a few lines of inline script; nothing is fetched from
elsewhere. Every plugin-supplied string is HTML-escaped, and a Content-Security-Policy
admits only the page's own script and style (by hash), so a plugin named
``<script>...`` renders as text. Inputs are sorted and nothing depends on the clock.
"""

from __future__ import annotations

import base64
import hashlib
import html
from collections.abc import Mapping, Sequence
from pathlib import Path

from pydantic import ValidationError

from lsbench.errors import InputError
from lsbench.render import Field, RowMarks, Table
from lsbench.report.captions import Notes
from lsbench.report.configuration import OptionInfo
from lsbench.report.leaderboard import (
    LEGEND,
    BoardRow,
    Column,
    Declarations,
    board_columns,
    board_rows,
    grouped_rows,
)
from lsbench.report.tables import board_tables, configuration_table, headline_table
from lsbench.storage.provenance import machine_text, machines
from lsbench.storage.records import FailureRecord, MetricRecord, Record, ResultsFile

__all__ = ["html_table", "read_published", "render_index", "render_suite_page"]


_STYLE = """\
body{font:14px/1.45 system-ui,-apple-system,"Segoe UI",sans-serif;margin:0;color:#1b1f24;
background:#fafbfc}
header,main,footer{max-width:1400px;margin:0 auto;padding:0 1.5rem}
header{padding-top:1.2rem}h1{font-size:1.6rem;margin:.2rem 0}h2{margin-top:2rem;
border-bottom:1px solid #d0d7de;padding-bottom:.2rem}h3{margin-top:1.4rem}
a{color:#0b5cad}nav{font-size:.9rem}.hardware{color:#444;font-size:.9rem}
.controls{position:sticky;top:0;background:#fafbfc;padding:.5rem 1.5rem;z-index:2;
border-bottom:1px solid #eaeef2;max-width:1400px;margin:0 auto}
.scroll{overflow-x:auto;max-width:100%}
table.board{border-collapse:collapse;font-variant-numeric:tabular-nums;margin:.4rem 0;
background:#fff}
table.board th,table.board td{border:1px solid #d0d7de;padding:.25rem .5rem;white-space:nowrap}
table.board td.num{text-align:right}table.board thead th{background:#f0f3f6;
vertical-align:bottom}
th button{all:unset;cursor:pointer;font-weight:600}th button:focus-visible{outline:2px solid
#0b5cad}
th[aria-sort=ascending] button::after{content:" ▲"}
th[aria-sort=descending] button::after{content:" ▼"}
tr.reference td{font-weight:600;background:#f6f8fa}tr.failed td{color:#a40e26}
td.status-bad{color:#a40e26;white-space:normal;min-width:14rem}
dl.help dt{font-weight:600;margin-top:.4rem}dl.help dd{margin-left:1.2rem}
.dir{color:#555;font-size:.85rem}
figure{display:inline-block;margin:.6rem 1rem .6rem 0;vertical-align:top;max-width:100%}
figure img{max-width:100%;height:auto;border:1px solid #d0d7de;background:#fff}
figcaption{font-size:.9rem;color:#444}
p.summary{font-style:italic;margin:.2rem 0}p.note{color:#444;margin:.2rem 0}
"""

_SCRIPT = """\
"use strict";
(() => {
  const key = (row, i, numeric) => {
    const cell = row.cells[i];
    const raw = cell.dataset.sort;
    if (raw === undefined || raw === "") return null;
    return numeric ? Number(raw) : raw;
  };
  for (const table of document.querySelectorAll("table.board")) {
    const heads = Array.from(table.tHead.rows[0].cells);
    heads.forEach((th, i) => {
      th.querySelector("button").addEventListener("click", () => {
        const ascending = th.getAttribute("aria-sort") !== "ascending";
        for (const h of heads) h.setAttribute("aria-sort", "none");
        th.setAttribute("aria-sort", ascending ? "ascending" : "descending");
        const numeric = th.dataset.type === "num";
        const body = table.tBodies[0];
        const rows = Array.from(body.rows);
        rows.sort((a, b) => {
          const x = key(a, i, numeric), y = key(b, i, numeric);
          // Missing values stay last whichever way the column is sorted.
          if (x === null || y === null) return (x === null) - (y === null);
          const order = numeric ? x - y : x.localeCompare(y);
          return ascending ? order : -order;
        });
        body.append(...rows);
      });
    });
  }
  const filter = document.getElementById("kind-filter");
  const apply = () => {
    for (const row of document.querySelectorAll("tr[data-kind]")) {
      row.hidden = filter.value !== "all" && row.dataset.kind !== filter.value;
    }
  };
  filter.addEventListener("change", apply);
  apply();
})();
"""


def _e(text: object) -> str:
    """Escaped for element content and double-quoted attributes alike."""
    return html.escape(str(text), quote=True)


def _digest(text: str) -> str:
    return base64.b64encode(hashlib.sha256(text.encode("utf-8")).digest()).decode("ascii")


def _page(title: str, body: str) -> str:
    # Only this page's own script and style run: an injected one would not match a hash.
    policy = (f"default-src 'none'; img-src 'self' data:; script-src 'sha256-{_digest(_SCRIPT)}'; "
              f"style-src 'sha256-{_digest(_STYLE)}'; base-uri 'none'; form-action 'none'")
    return (f'<!DOCTYPE html>\n<html lang="en">\n<head>\n<meta charset="utf-8">\n'
            f'<meta http-equiv="Content-Security-Policy" content="{_e(policy)}">\n'
            f'<meta name="viewport" content="width=device-width, initial-scale=1">\n'
            # An empty icon, so that browsers do not ask the server for /favicon.ico.
            '<link rel="icon" href="data:,">\n'
            f"<title>{_e(title)}</title>\n<style>{_STYLE}</style>\n</head>\n<body>\n{body}"
            f"<script>{_SCRIPT}</script>\n</body>\n</html>\n")


# -- tables --------------------------------------------------------------------


def _head(title: str, numeric: bool, help_text: str = "") -> str:
    tip = f' title="{_e(help_text)}"' if help_text else ""
    kind = "num" if numeric else "text"
    return (f'<th scope="col" aria-sort="none" data-type="{kind}"{tip}>'
            f'<button type="button">{_e(title)}</button></th>')


def _text(text: str, css: str = "") -> str:
    cls = f' class="{css}"' if css else ""
    return f'<td{cls} data-sort="{_e(text)}">{_e(text)}</td>'


def _row(kind: str, cells: Sequence[str], classes: Sequence[str]) -> str:
    cls = f' class="{_e(" ".join(classes))}"' if classes else ""
    return f'<tr data-kind="{_e(kind)}"{cls}>' + "".join(cells) + "</tr>"


def _td(f: Field, text: str, marks: RowMarks) -> str:
    if f.numeric:
        value = marks.sort.get(f.key)
        sort = "" if value is None else repr(float(value))
        return f'<td class="num" data-sort="{sort}">{_e(text)}</td>'
    return _text(text, "status-bad" if marks.alert and f.key == "status" else "")


def _table(table_id: str, caption: str, heads: Sequence[str], body: Sequence[str]) -> str:
    return (f'<div class="scroll"><table class="board" id="{_e(table_id)}">'
            f"<caption hidden>{_e(caption)}</caption>\n<thead><tr>{''.join(heads)}</tr></thead>"
            "\n<tbody>\n" + "\n".join(body) + "\n</tbody></table></div>\n")


def html_table(table: Table, table_id: str, caption: str | None = None) -> str:
    """``table`` as a sortable HTML table: a numeric column sorts by the rows' raw values
    (:class:`~lsbench.render.RowMarks`), a text column by its text; every row
    carries its approximator kind for the page's filter. ``caption`` (default: the
    table's title) is for screen readers."""
    heads = [_head(f.title, f.numeric, f.help) for f in table.fields]
    body = [_row(marks.kind, [_td(f, text, marks)
                              for f, text in zip(table.fields, cells, strict=True)],
                 marks.classes)
            for cells, marks in zip(table.cells, table.marks, strict=True)]
    return _table(table_id, table.title if caption is None else caption, heads, body)


def _help(column: Column) -> str:
    """What the column means, as its task declares it (its id when undeclared)."""
    return column.help or column.metric


def _headline_table(rows: Sequence[BoardRow], suite: str, table_id: str,
                    declarations: Declarations) -> str:
    return html_table(headline_table(rows, suite, declarations), table_id)


# -- page parts ----------------------------------------------------------------


def _hardware(records: Sequence[Record]) -> str:
    lines = sorted({
        f"{machine_text(e, isa)}, {e.platform}; Python {e.python}, "
        f"numpy {e.numpy}, torch {e.torch or 'not installed'}; lsbench {e.lsbench_version}, "
        f"commit {e.git_commit or 'none (not a git checkout)'}"
        for e, isa in machines(r.provenance.environment for r in records)})
    items = "".join(f"<li>{_e(line)}</li>" for line in lines)
    return f'<div class="hardware">Measured on:<ul>{items}</ul></div>\n'


def _kind_filter(kinds: Sequence[str]) -> str:
    options = "".join(f'<option value="{_e(k)}">{_e(k)} only</option>' for k in kinds)
    return ('<div class="controls"><label for="kind-filter">Approximator kind: </label>'
            f'<select id="kind-filter"><option value="all">all</option>{options}</select>'
            " · click a column header to sort</div>\n")


def _units(records: Sequence[Record]) -> dict[tuple[str, str], str]:
    return {(r.cell.task, r.metric.column): r.metric.unit
            for r in records if isinstance(r, MetricRecord)}


def _explanations(tables: Sequence[tuple[str, list[Column], Sequence[BoardRow]]],
                  units: Mapping[tuple[str, str], str]) -> str:
    parts = ['<section id="metrics"><h2>What the columns mean</h2>\n',
             "<p>Each row is one approximator, its values the mean over the seeds that "
             "succeeded. Errors e = ζ̂ − ζ are absolute, in 1/time, against the exact labels; "
             "the row marked (reference) is the suite's reference, the floor every "
             "approximator is measured against. Times, rates and memory were measured on the "
             "hardware above. A row whose status is not ok failed on some seeds, with the "
             f"reason in its status.</p>\n<p>{_e(LEGEND)}</p>\n"]
    for task, columns, group in tables:
        better = {k: v for row in group for k, v in row.better.items()}
        items = []
        for c in columns:
            # Declared by the task; the records' for a task not registered here.
            unit = c.unit if c.unit is not None else units.get((task, c.metric), "")
            direction = {"lower": "lower is better", "higher": "higher is better"}.get(
                c.better or better.get(c.metric, ""), "")
            # Unit "1" marks ratios and counts: nothing worth saying.
            shown = f"unit {unit}" if unit not in ("", "1") else ""
            notes = ", ".join(x for x in (shown, direction) if x)
            items.append(f"<dt>{_e(c.title)}</dt><dd>{_e(_help(c))}"
                         + (f' <span class="dir">({_e(notes)})</span>' if notes else "")
                         + "</dd>")
        parts.append(f"<h3>{_e(task)}</h3><dl class=\"help\">{''.join(items)}</dl>\n")
    parts.append("</section>\n")
    return "".join(parts)


def _under(table: Table) -> str:
    """What follows a task's table: how it is ranked, then its note (units, sample size,
    listed cases, the task's notes), as on the README."""
    return "".join(f'<p class="{css}">{_e(text)}</p>\n'
                   for css, text in (("summary", table.summary), ("note", table.note))
                   if text)


def render_suite_page(suite: str, records: Sequence[Record], rows: Sequence[BoardRow],
                      figures: Sequence[str], declarations: Declarations, *,
                      captions: Mapping[str, str] | None = None,
                      notes: Notes | None = None,
                      findings: Sequence[str] = (), links: Mapping[str, str] | None = None,
                      ) -> str:
    """The page of one suite: ``records`` its latest records, ``rows`` their board rows,
    ``figures`` the PNG file names written beside the page (``captions`` by name),
    ``declarations`` the tasks' declared metrics, by task, ``notes`` their notes;
    ``findings``: sentences for its notes section; ``links``: further files beside the
    page (name to title), such as the claims table."""
    captions = captions or {}
    kinds = sorted({row.kind for row in rows})
    parts = [f'<header><nav><a href="../index.html">all suites</a></nav>'
             f"<h1>lsbench leaderboard: {_e(suite)}</h1>\n{_hardware(records)}</header>\n",
             _kind_filter(kinds), "<main>\n<h2>Headline</h2>\n",
             _headline_table(rows, suite, "headline", declarations), "<h2>Tasks</h2>\n"]
    tables = []
    shown = [r for r in rows if r.suite == suite]
    boards = board_tables(shown, declarations, notes)
    for ((_, task), group), board in zip(grouped_rows(shown), boards, strict=True):
        table = html_table(board, f"task-{task}", caption=task)
        parts.append(f'<section id="section-{_e(task)}"><h3>{_e(task)}</h3>\n{table}'
                     f"{_under(board)}</section>\n")
        tables.append((task, board_columns(group, task, declarations), group))
    # The details of every row's non-default mark: the options each configuration ran with.
    configurations = configuration_table(shown, title="")
    items = "".join(f"<li><b>{_e(name)}</b>: non-default {_e(changed)}; in force "
                    f"{_e(options)}</li>" for _, name, changed, options in configurations.cells)
    parts.append(f'<section id="configurations"><h2>Configurations</h2>\n'
                 f'<ul class="configurations">{items}</ul>\n'
                 f"{_under(configurations)}</section>\n")
    failures = sorted((r for r in records if isinstance(r, FailureRecord)),
                      key=lambda f: (f.cell.task, f.cell.row_name, f.cell.seed))
    if failures:
        items = "".join(f"<li>{_e(f.cell.row_name)} · {_e(f.cell.task)} · seed "
                        f"{f.cell.seed}: {_e(f.reason)}</li>" for f in failures)
        parts.append(f'<h2>Failed cells</h2><ul class="failures">{items}</ul>\n')
    if figures:
        parts.append('<h2>Figures</h2>\n<div class="figures">')
        for name in figures:
            caption = captions.get(name, name)
            parts.append(f'<figure><a href="{_e(name)}"><img src="{_e(name)}" '
                         f'alt="{_e(caption)}"></a><figcaption>{_e(caption)}</figcaption>'
                         "</figure>")
        parts.append("</div>\n")
    if findings:
        items = "".join(f"<li>{_e(f)}</li>" for f in findings)
        parts.append(f'<h2>Notes</h2><ul class="notes">{items}</ul>\n')
    if links:
        items = "".join(f'<li><a href="{_e(name)}">{_e(title)}</a></li>'
                        for name, title in sorted(links.items()))
        parts.append(f"<ul>{items}</ul>\n")
    parts.append(_explanations(tables, _units(records)))
    parts.append('</main>\n<footer><p>Files: <a href="results.csv">results.csv</a> (one row '
                 'per cell and metric), <a href="results.json">results.json</a> (the same '
                 'records with provenance), <a href="README.md">README.md</a>.</p></footer>\n')
    return _page(f"lsbench leaderboard: {suite}", "".join(parts))


def render_index(suites: Mapping[str, Sequence[Record]], declarations: Declarations, *,
                 approximators: Mapping[str, OptionInfo] | None = None) -> str:
    """The index page: every suite (name to its latest records) with its headline table,
    linking to ``<suite>/index.html``; ``approximators`` as for
    :func:`~lsbench.report.leaderboard.board_rows` (the rows' non-default marks)."""
    rows_by_suite = {name: board_rows(records, declarations, suite=name,
                                      approximators=approximators)
                     for name, records in sorted(suites.items())}
    kinds = sorted({row.kind for rows in rows_by_suite.values() for row in rows})
    parts = ["<header><h1>lsbench leaderboards</h1>\n<p>Approximators of the Lotka–Sharpe "
             "operator (k, μ) ↦ ζ, benchmarked by suite. Open a suite for every task's "
             "table, the figures and what each column means.</p></header>\n",
             _kind_filter(kinds), "<main>\n"]
    if not rows_by_suite:
        parts.append("<p>No suite has been published yet.</p>\n")
    for name, rows in rows_by_suite.items():
        parts.append(f'<section id="suite-{_e(name)}"><h2><a href="{_e(name)}/index.html">'
                     f"{_e(name)}</a></h2>\n{_hardware(suites[name])}"
                     f"{_headline_table(rows, name, f'headline-{name}', declarations)}"
                     "</section>\n")
    parts.append("</main>\n")
    return _page("lsbench leaderboards", "".join(parts))


def read_published(out: Path) -> dict[str, list[Record]]:
    """The records of every suite published under ``out`` (``<suite>/results.json``)."""
    suites: dict[str, list[Record]] = {}
    for path in sorted(out.glob("*/results.json")):
        try:
            results = ResultsFile.model_validate_json(path.read_bytes())
        except (OSError, ValidationError) as exc:
            raise InputError(f"{path} is not a readable results file: {exc}",
                             argument="out", value=str(out), where=str(path)) from exc
        suites[results.suite] = list(results.records)
    return suites
