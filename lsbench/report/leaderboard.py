"""Leaderboards: ranked tables read from the results store, and nothing else.

:func:`board_rows` turns the latest records of a store into one :class:`BoardRow`
per (suite, task, approximator): metrics averaged over the seeds that succeeded, the
failure reasons of the seeds that did not (a failed approximator is shown, never
hidden). Each task's :class:`Board` says which metric ranks it and which columns
matter; a task without one is ranked by its first metric that has a direction.

Renderers: :func:`render_table` (rich), :func:`render_markdown` (every
plugin-supplied string escaped, so a name such as ``<script>`` or one containing
``|`` renders inert), :func:`render_csv` and :func:`render_json`. Output is sorted
and formatted deterministically: the same store gives the same bytes.
"""

from __future__ import annotations

import csv
import html
import io
import json
import math
import re
from collections import defaultdict
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field

from pydantic import BaseModel, ConfigDict

from lsbench.results.records import FailureRecord, MetricRecord

__all__ = [
    "BOARDS",
    "HEADLINE",
    "Board",
    "BoardRow",
    "Column",
    "HeadlineRow",
    "board_columns",
    "board_rows",
    "csv_safe",
    "display_name",
    "grouped_rows",
    "headline_rows",
    "md_escape",
    "render_csv",
    "render_json",
    "render_markdown",
    "render_table",
    "status_text",
]

Record = MetricRecord | FailureRecord


@dataclass(frozen=True)
class Column:
    """A leaderboard column: a metric column id (``split/name``) and how to show it."""

    metric: str
    title: str
    style: str = "sci"  # sci | time | rate | count | bytes | fraction
    task: str | None = None  # for headline columns drawn from another task


@dataclass(frozen=True)
class Board:
    """How a task's table is ranked and which columns it shows first."""

    rank_by: str
    columns: tuple[Column, ...]
    # Also show this metric for every split besides the ranked one (e.g. shifted data).
    other_splits: Column | None = None


# Boards of the built-in tasks.
BOARDS: dict[str, Board] = {
    "accuracy": Board(rank_by="test/max_abs_error", columns=(
        Column("test/max_abs_error", "max |e|"),
        Column("test/mae", "MAE"),
        Column("test/rmse", "RMSE"),
        Column("test/p95_abs_error", "P95 |e|"),
        Column("test/max_rel_error", "max rel. e"),
        Column("test/max_residual", "max |F(ζ̂)−1|"),
        Column("test/ecdf_abs_error", "ECDF area", "fraction"),
    ), other_splits=Column("max_abs_error", "max |e|")),
    "cost": Board(rank_by="latency_batch1_s", columns=(
        Column("latency_batch1_s", "latency (batch 1)", "time"),
        Column("throughput_per_s", "throughput", "rate"),
        Column("fit_time_s", "fit time", "time"),
        Column("peak_traced_memory_bytes", "peak traced memory", "bytes"),
        Column("parameter_count", "parameters", "count"),
    )),
    "lipschitz": Board(rank_by="random/quotient_gap", columns=(
        Column("random/quotient_gap", "|max q − exact max q| / exact"),
        Column("random/ratio_to_L1", "max q / L1"),
        Column("random/ratio_to_L", "max q / L"),
        Column("random/ratio_to_exact", "max q / exact max q"),
        Column("random/max_quotient", "max q"),
        Column("random/violations", "pairs over L1", "count"),
        Column("adversarial/adversarial_ratio_to_L1", "adversarial max q / L1"),
        Column("adversarial/adversarial_violations", "adversarial pairs over L1", "count"),
    )),
    "closed-loop": Board(rank_by="pass_rate", columns=(
        Column("pass_rate", "pass rate", "fraction"),
        Column("min_u", "min u"),
        Column("ultimate_bound", "ultimate bound"),
        Column("ultimate_bound_ratio", "ultimate bound / exact"),
        Column("settling_time", "settling time"),
        Column("pde/final_rel_l2", "final rel. L2 (PDE)"),
        Column("u_violations", "u < 0 samples", "count"),
        Column("certificate/measured_delta", "measured δ"),
        Column("certificate/certified_fraction", "cases certified", "fraction"),
    )),
    "adaptive": Board(rank_by="figure6/final_u_error", columns=(
        Column("figure6/final_u_error", "|u(T) − u*|"),
        Column("figure6/final_eta", "max |η(T)|"),
        Column("figure6/final_zeta_error", "max |ζ̂(T) − ζ|"),
        Column("figure6/min_u", "min u"),
        Column("figure6/passed", "passed", "fraction"),
        Column("figure6/seconds_per_step", "time per step", "time"),
    )),
}

# The headline table: one row per approximator, key columns across tasks.
HEADLINE: tuple[Column, ...] = (
    Column("test/max_abs_error", "max |e|", task="accuracy"),
    Column("test/mae", "MAE", task="accuracy"),
    Column("random/ratio_to_L1", "Lipschitz ratio (max q / L1)", task="lipschitz"),
    Column("pass_rate", "closed-loop pass rate", "fraction", task="closed-loop"),
    Column("min_u", "min u", task="closed-loop"),
    Column("ultimate_bound", "ultimate bound", task="closed-loop"),
    Column("latency_batch1_s", "latency", "time", task="cost"),
    Column("throughput_per_s", "throughput", "rate", task="cost"),
)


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


def _board(task: str, better: dict[str, str]) -> Board:
    board = BOARDS.get(task)
    if board is not None:
        return board
    ranked = sorted(c for c, b in better.items() if b != "none")
    columns = tuple(Column(c, c) for c in sorted(better))
    return Board(rank_by=ranked[0] if ranked else "", columns=columns)


def _rank(rows: list[BoardRow], board: Board) -> list[BoardRow]:
    def key(row: BoardRow) -> tuple[int, float, str]:
        value = row.metrics.get(board.rank_by)
        if row.status == "failed" or value is None:
            return (1, 0.0, row.approximator)
        sign = -1.0 if row.better.get(board.rank_by) == "higher" else 1.0
        return (0, sign * value, row.approximator)

    ordered = sorted(rows, key=key)
    out, rank = [], 0
    for row in ordered:
        rankable = key(row)[0] == 0
        rank += rankable
        out.append(row.model_copy(update={"rank": rank if rankable else None}))
    return out


def board_rows(records: Iterable[Record], *, suite: str | None = None,
               task: str | None = None) -> list[BoardRow]:
    """Ranked rows of every (suite, task) in ``records``, sorted by suite, task and rank.

    Only the latest configuration of each approximator counts: when its version or
    the suite's data changed between runs, the older cells are history, not rows.
    """
    groups: dict[tuple[str, str, str], dict[tuple[str, str], list[Record]]] = defaultdict(dict)
    for record in records:
        c = record.cell
        if (suite is None or c.suite == suite) and (task is None or c.task == task):
            configs = groups[(c.suite, c.task, c.approximator)]
            # Re-inserted on every record, so the dict's last entry is the configuration
            # seen last in store order: the latest.
            config = configs.pop((c.approximator_version, c.dataset_hash), [])
            config.append(record)
            configs[(c.approximator_version, c.dataset_hash)] = config
    by_board: dict[tuple[str, str], list[BoardRow]] = defaultdict(list)
    for (suite_name, task_name, _), configs in groups.items():
        latest = list(configs.values())[-1]
        by_board[(suite_name, task_name)].append(_row(latest))
    rows: list[BoardRow] = []
    for (_, task_name), group in sorted(by_board.items()):
        better = {k: v for row in group for k, v in row.better.items()}
        rows += _rank(group, _board(task_name, better))
    return rows


def _row(records: Sequence[Record]) -> BoardRow:
    first = records[0].cell
    values: dict[str, list[float]] = defaultdict(list)
    better: dict[str, str] = {}
    ok_seeds: set[int] = set()
    failures: dict[int, str] = {}
    for record in records:
        if isinstance(record, FailureRecord):
            failures[record.cell.seed] = record.reason
            continue
        ok_seeds.add(record.cell.seed)
        values[record.metric.column].append(record.metric.value)
        better[record.metric.column] = record.metric.better
    status = "failed" if not ok_seeds else ("partial" if failures else "ok")
    failure = "; ".join(f"seed {s}: {r}" for s, r in sorted(failures.items())) or None
    return BoardRow(
        suite=first.suite, task=first.task, rank=None, approximator=first.approximator,
        approximator_version=first.approximator_version, kind=first.approximator_kind,
        reference=first.reference, status=status, seeds=len(ok_seeds),
        failed_seeds=len(failures),
        metrics={k: math.fsum(v) / len(v) for k, v in sorted(values.items())},
        better=dict(sorted(better.items())), failure=failure,
    )


@dataclass
class HeadlineRow:
    """One approximator's key columns across tasks (:data:`HEADLINE` titles to values)."""

    approximator: str
    kind: str
    reference: bool
    rank: int | None = None
    failed: list[str] = field(default_factory=list)
    values: dict[str, float] = field(default_factory=dict)


def headline_rows(rows: Sequence[BoardRow], suite: str) -> list[HeadlineRow]:
    """One row per approximator of ``suite`` with the :data:`HEADLINE` columns present.

    Ordered by the accuracy rank (then name); values are the per-task row means.
    """
    by_name: dict[str, HeadlineRow] = {}
    for row in rows:
        if row.suite != suite:
            continue
        entry = by_name.setdefault(row.approximator, HeadlineRow(
            approximator=row.approximator, kind=row.kind, reference=row.reference))
        if row.task == "accuracy":
            entry.rank = row.rank
        if row.status != "ok":
            entry.failed.append(row.task)
        for column in HEADLINE:
            if column.task == row.task and column.metric in row.metrics:
                entry.values[column.title] = row.metrics[column.metric]
    return sorted(by_name.values(),
                  key=lambda e: (e.rank is None, e.rank or 0, e.approximator))


# -- formatting ------------------------------------------------------------------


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


# Characters that start Markdown syntax inside a table cell (HTML is escaped apart).
_MD_SPECIAL = re.compile(r"([\\`*_{}\[\]#!|~])")


def md_escape(text: object) -> str:
    """``text`` made inert in Markdown tables: HTML-escaped, Markdown punctuation
    backslash-escaped, newlines folded (a plugin's name can contain anything)."""
    flat = " ".join(str(text).split())
    # Markdown first: html.escape's entities must not have their '#' escaped.
    return html.escape(_MD_SPECIAL.sub(r"\\\1", flat), quote=False)


def board_columns(rows: Sequence[BoardRow], task: str) -> list[Column]:
    """The columns a task's table shows for ``rows``: its board's, then the others present."""
    present = {k for row in rows for k in row.metrics}
    better = {k: v for row in rows for k, v in row.better.items()}
    board = _board(task, better)
    columns = [c for c in board.columns if c.metric in present]
    extra = board.other_splits
    if extra is not None:
        main = board.rank_by.partition("/")[0]
        splits = sorted({k.partition("/")[0] for k in present
                         if k.endswith(f"/{extra.metric}")} - {main})
        columns += [Column(f"{s}/{extra.metric}", f"{extra.title} {s}", extra.style)
                    for s in splits]
    return columns


def display_name(approximator: str, reference: bool) -> str:
    """A row's name as every board shows it: the reference is marked ``(reference)``."""
    return f"{approximator} (reference)" if reference else approximator


def status_text(status: str, failure: str | None) -> str:
    """A row's status as every board shows it: ``ok``, or ``failed: <why>``."""
    return "ok" if status == "ok" else f"{status}: {failure}"


def _name(row: BoardRow) -> str:
    return display_name(row.approximator, row.reference)


def _status(row: BoardRow) -> str:
    return status_text(row.status, row.failure)


def render_markdown(rows: Sequence[BoardRow], *, heading_level: int = 2) -> str:
    """Markdown tables, one per (suite, task), ranked; every plugin string escaped."""
    out: list[str] = []
    for (suite, task), group in grouped_rows(rows):
        columns = board_columns(group, task)
        out.append(f"{'#' * heading_level} {md_escape(suite)}: {md_escape(task)}\n")
        header = ["rank", "approximator", "version", "kind", *[c.title for c in columns],
                  "seeds", "status"]
        out.append("| " + " | ".join(md_escape(h) for h in header) + " |")
        out.append("|" + "|".join("---:" if i == 0 else "---" for i in range(len(header))) + "|")
        for row in group:
            # Names, versions, kinds and reasons come from plugins: all escaped.
            cells = [str(row.rank) if row.rank is not None else "–", md_escape(_name(row)),
                     md_escape(row.approximator_version), md_escape(row.kind),
                     *[format_value(row.metrics.get(c.metric), c.style) for c in columns],
                     str(row.seeds), md_escape(_status(row))]
            out.append("| " + " | ".join(cells) + " |")
        out.append("")
    return "\n".join(out)


def grouped_rows(rows: Sequence[BoardRow]) -> list[tuple[tuple[str, str], list[BoardRow]]]:
    """``rows`` grouped by (suite, task), sorted: one table each."""
    groups: dict[tuple[str, str], list[BoardRow]] = defaultdict(list)
    for row in rows:
        groups[(row.suite, row.task)].append(row)
    return sorted(groups.items())


def render_table(rows: Sequence[BoardRow]) -> list[object]:
    """rich renderables (one table per (suite, task)) for the terminal."""
    from rich.table import Table
    from rich.text import Text

    tables: list[object] = []
    for (suite, task), group in grouped_rows(rows):
        columns = board_columns(group, task)
        table = Table(title=Text(f"{suite}: {task}"), title_justify="left")
        table.add_column("#", justify="right")
        table.add_column("approximator", no_wrap=True)
        for title in ("kind", *[c.title for c in columns], "status"):
            table.add_column(title)
        for row in group:
            # Text() keeps rich from reading markup such as "[bold]" in a plugin's name.
            table.add_row(
                Text(str(row.rank) if row.rank is not None else "–"), Text(_name(row)),
                Text(row.kind),
                *[Text(format_value(row.metrics.get(c.metric), c.style)) for c in columns],
                Text(_status(row), style="red" if row.status != "ok" else ""),
            )
        tables.append(table)
    return tables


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


def render_csv(rows: Sequence[BoardRow]) -> str:
    """CSV of the rows: fixed columns, then every metric column (raw float64 values)."""
    metrics = sorted({k for row in rows for k in row.metrics})
    buffer = io.StringIO()
    writer = csv.writer(buffer, lineterminator="\n")
    writer.writerow(["suite", "task", "rank", "approximator", "approximator_version", "kind",
                     "reference", "status", "seeds", "failed_seeds", *metrics, "failure"])
    for row in rows:
        writer.writerow([csv_safe(v) for v in (
            row.suite, row.task, "" if row.rank is None else row.rank,
            row.approximator, row.approximator_version, row.kind,
            str(row.reference).lower(), row.status, row.seeds, row.failed_seeds,
            *[repr(row.metrics[m]) if m in row.metrics else "" for m in metrics],
            row.failure or "")])
    return buffer.getvalue()


def render_json(rows: Sequence[BoardRow]) -> str:
    """A JSON list of row objects, each naming its approximator and task."""
    return json.dumps([row.model_dump(mode="json") for row in rows], indent=2,
                      sort_keys=True, ensure_ascii=False) + "\n"
