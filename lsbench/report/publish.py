"""``lsbench publish``: per-suite leaderboard folders, reproducible to the byte.

For each suite in the store, ``OUT/<suite>/`` receives:

- ``README.md``: the hardware and software the results were measured on, the
  headline table (one row per approximator, key columns across tasks), how to read
  it, a ranked table per task, the failures with their reasons, and the figures;
- ``results.csv``: every latest record, one row per (cell, metric);
- ``results.json``: the same records as a :class:`~lsbench.storage.records.ResultsFile`,
  validated against the schema before it is written;
- PNG figures (:mod:`lsbench.report.plots`) for what the store holds.

Everything is sorted and nothing depends on the clock, so publishing the same store
twice gives byte-identical files. The store is not trusted: every suite name read from
it must be a valid suite name (no separators, no dot-dot), every record must belong to
the suite it is filed under, and every suite's results must validate, all before the
first file is written; nothing is ever written outside ``OUT``.
"""

from __future__ import annotations

import csv
import io
from collections.abc import Callable, Sequence
from pathlib import Path

from pydantic import TypeAdapter, ValidationError

from lsbench.atomic import write_atomic
from lsbench.errors import InputError, validation_problem
from lsbench.report import plots
from lsbench.report.html import read_published, render_index, render_suite_page
from lsbench.report.leaderboard import (
    LEGEND,
    BoardRow,
    Column,
    board_rows,
    csv_safe,
    display_name,
    format_value,
    headline_columns,
    headline_rows,
    md_escape,
    render_markdown,
    row_title,
    status_text,
)
from lsbench.report.sweeps import sweep_figure
from lsbench.storage.provenance import machine_text, machines
from lsbench.storage.records import FailureRecord, Identifier, MetricRecord, ResultsFile
from lsbench.storage.store import Store

__all__ = ["FIGURES", "publish", "publish_suite"]

Record = MetricRecord | FailureRecord
FIGURES: dict[str, tuple[str, Callable[[Sequence[Record], Path], bool]]] = {
    "accuracy_cost_pareto.png": ("Accuracy against cost", plots.pareto_figure),
    "ecdf_abs_error.png": ("ECDF of |e|", plots.ecdf_figure),
    "closed_loop_trajectories.png": ("Closed-loop trajectories", plots.trajectory_figure),
    "lipschitz_quotients.png": ("Lipschitz quotients", plots.lipschitz_figure),
    "rank_groups.png": ("Rank groups (paired tests, Holm, α = 0.05)", plots.rank_figure),
    "sweeps.png": ("Sweeps: error against the swept option", sweep_figure),
}

_HOW_TO_READ = """\
How to read it: each row is one configuration of an approximator, its values
recomputed from the per-case values of the seeds that succeeded. The row marked
(reference) is the suite's reference, in the shipped suites the exact operator
(Newton's method to |F(ζ) − 1| ≤ 1e-13): the floor every approximator is measured
against. Times, rates and memory were measured on the hardware above. A row whose
status is not ok failed on some seeds; the reasons are in the task tables. The
columns, as their tasks declare them:
"""
_DIRECTION = {"lower": "lower is better", "higher": "higher is better"}


def _how_to_read(columns: Sequence[Column]) -> str:
    """The legend of the headline table: the prose above, then each column's help."""
    lines = [_HOW_TO_READ]
    for c in columns:
        notes = ", ".join(x for x in (c.unit if c.unit not in (None, "", "1") else "",
                                      _DIRECTION.get(c.better or "", "")) if x)
        lines.append(f"- {md_escape(c.title)}" + (f" ({md_escape(notes)})" if notes else "")
                     + (f": {md_escape(c.help)}" if c.help else ""))
    return "\n".join(lines) + "\n"


def _write(path: Path, data: str | bytes) -> None:
    """Write atomically, so a reader never sees half a file."""
    write_atomic(path, data)


def _sort_key(record: Record) -> tuple[str, str, int, str, str]:
    metric = record.metric.column if isinstance(record, MetricRecord) else ""
    return (record.cell.task, record.cell.approximator, record.cell.seed, record.status, metric)


def _results_csv(records: Sequence[Record]) -> str:
    buffer = io.StringIO()
    writer = csv.writer(buffer, lineterminator="\n")
    writer.writerow(["suite", "task", "approximator", "approximator_version", "kind",
                     "reference", "seed", "status", "split", "metric", "value", "unit",
                     "better", "reason"])
    for r in records:
        c = r.cell
        head = [c.suite, c.task, c.approximator, c.approximator_version, c.approximator_kind,
                str(c.reference).lower(), c.seed, r.status]
        if isinstance(r, MetricRecord):
            m = r.metric
            row = [*head, m.split or "", m.name, repr(m.value), m.unit, m.better, ""]
        else:
            row = [*head, "", "", "", "", "", r.reason]
        writer.writerow([csv_safe(v) for v in row])
    return buffer.getvalue()


def _environments(records: Sequence[Record]) -> list[str]:
    lines = set()
    for e, isa in machines(r.provenance.environment for r in records):
        lines.add(
            f"- {md_escape(machine_text(e, isa))}, "
            f"{md_escape(e.platform)}; Python {md_escape(e.python)}, numpy {md_escape(e.numpy)}, "
            f"torch {md_escape(e.torch or 'not installed')}; lsbench "
            f"{md_escape(e.lsbench_version)}, "
            f"commit {md_escape(e.git_commit or 'none (not a git checkout)')}"
        )
    return sorted(lines)


def _headline_present(rows: Sequence[BoardRow], suite: str) -> list[Column]:
    entries = headline_rows(rows, suite)
    columns = headline_columns(r.task for r in rows if r.suite == suite)
    return [c for c in columns if any(c.title in e.values for e in entries)]


def _headline_markdown(rows: Sequence[BoardRow], suite: str) -> str:
    entries = headline_rows(rows, suite)
    present = _headline_present(rows, suite)
    header = ["accuracy rank", "approximator", "kind", *[c.title for c in present], "status"]
    lines = ["| " + " | ".join(md_escape(h) for h in header) + " |",
             "|" + "|".join("---" for _ in header) + "|"]
    for e in entries:
        name = display_name(row_title(e), e.reference)
        rank = "ref" if e.reference else (e.rank_group or "–")
        status = status_text("failed" if e.failed else "ok", ", ".join(e.failed))
        values = []
        for c in present:
            text = format_value(e.values.get(c.title), c.style)
            if c.title in e.intervals:
                lo, hi = (format_value(v, c.style) for v in e.intervals[c.title])
                text = f"{text} [{lo}, {hi}]"
            values.append(md_escape(text))
        lines.append("| " + " | ".join([rank, md_escape(name), md_escape(e.kind), *values,
                                        md_escape(status)]) + " |")
    return "\n".join(lines) + "\n"


def _readme(suite: str, records: Sequence[Record], rows: Sequence[BoardRow],
            figures: Sequence[str]) -> str:
    parts = [f"# lsbench leaderboard: {md_escape(suite)}\n",
             "Measured on:\n", *_environments(records), "",
             "## Headline\n", _headline_markdown(rows, suite),
             _how_to_read(_headline_present(rows, suite)), LEGEND + "\n",
             "## Tasks\n", render_markdown(rows, heading_level=3)]
    failures = sorted((r for r in records if isinstance(r, FailureRecord)), key=_sort_key)
    if failures:
        parts.append("## Failed cells\n")
        parts += [f"- {md_escape(f.cell.approximator)} · {md_escape(f.cell.task)} · seed "
                  f"{f.cell.seed}: {md_escape(f.reason)}" for f in failures]
        parts.append("")
    if figures:
        parts.append("## Figures\n")
        for name in figures:
            parts.append(f"![{FIGURES[name][0]}]({name})\n")
    parts.append("Files: `results.csv` (one row per cell and metric), `results.json` "
                 "(the same records with provenance and per-case values, record schema "
                 "version 2).\n")
    return "\n".join(parts)


_SUITE_NAME: TypeAdapter[str] = TypeAdapter(Identifier)


def _checked_suite(name: object, source: str) -> str:
    """``name`` if it is a valid suite name (it becomes a folder), else InputError."""
    try:
        return _SUITE_NAME.validate_python(name, strict=True)
    except ValidationError:
        raise InputError(f"{source} names a suite {str(name)[:80]!r}, which is not a valid "
                         "suite name (letters, digits, '_', '.', '-'; no separators): "
                         "refusing to publish it", argument="suite", value=str(name)[:80],
                         where=source) from None


def _folder(out: Path, suite: str) -> Path:
    folder = out / suite
    root = out.resolve()
    if folder.resolve().parent != root or suite in (".", ".."):
        raise InputError(f"suite {suite!r} would be published outside {out}",
                         argument="suite", value=suite, where=str(out))
    return folder


def _results_text(records: Sequence[Record], suite: str) -> str:
    """The results.json of a suite, checked to validate and to read back."""
    for index, record in enumerate(records):
        if record.cell.suite != suite:
            raise InputError(f"the store files a record of suite {record.cell.suite!r} under "
                             f"suite {suite!r} (record {index}): refusing to publish it",
                             argument="suite", value=suite, where=f"record {index}")
    try:
        results = ResultsFile(suite=suite, records=tuple(records))
        text = results.model_dump_json(indent=2) + "\n"
        ResultsFile.model_validate_json(text)  # what is published must read back
    except ValidationError as exc:
        problem = validation_problem(exc, fallback="the top level")
        raise InputError(f"the results of suite {suite!r} do not validate at "
                         f"{problem.where}: {problem.message}", argument="suite",
                         value=suite, where=problem.where) from None
    return text


def publish_suite(records: Sequence[Record], suite: str, folder: Path) -> list[Path]:
    """Write the leaderboard folder of one suite from its latest records."""
    suite = _checked_suite(suite, "the caller")
    ordered = sorted(records, key=_sort_key)
    text = _results_text(ordered, suite)
    rows = board_rows(ordered, suite=suite)
    written: list[Path] = []
    figures: list[str] = []
    for name, (_, draw) in sorted(FIGURES.items()):
        path = folder / name
        if draw(ordered, path):
            figures.append(name)
            written.append(path)
        elif path.exists():
            path.unlink()  # a figure from an older store must not outlive its data
    for name, content in (("README.md", _readme(suite, ordered, rows, figures)),
                          ("results.csv", _results_csv(ordered)),
                          ("results.json", text)):
        _write(folder / name, content)
        written.append(folder / name)
    # The web page: the same boards, sortable and filterable (lsbench.report.html).
    _write(folder / "index.html", render_suite_page(
        suite, ordered, rows, figures, captions={n: FIGURES[n][0] for n in figures}))
    written.append(folder / "index.html")
    return sorted(written)


def publish(store: Store, out: Path, *, suites: Sequence[str] | None = None,
            contributed: Path | None = None) -> list[Path]:
    """Publish every suite of ``store`` (or those named) under ``out``; returns the files.

    With ``contributed`` (a folder of contributed result files), every file is verified
    first, nothing is written when one fails, and ``out/community/`` gets the community
    board (:mod:`lsbench.report.contributed`).
    """
    from lsbench.report.contributed import publish_community, verify_contributed

    contributions = verify_contributed(contributed) if contributed is not None else None
    if out.exists() and not out.is_dir():
        raise InputError(f"--out {out} is a file, not a folder", argument="--out",
                         value=str(out))
    names = [_checked_suite(name, f"the results store {store.path}")
             for name in (suites if suites is not None else store.suites())]
    prepared = []
    for suite in names:
        records = sorted(store.records(suite=suite), key=_sort_key)
        _results_text(records, suite)
        prepared.append((suite, records, _folder(out, suite)))
    written: list[Path] = []
    try:
        for suite, records, folder in prepared:
            written += publish_suite(records, suite, folder)
        _write(out / "index.html", render_index(read_published(out)))
    except OSError as exc:
        raise InputError(f"cannot write under --out {out}: {exc}", argument="--out",
                         value=str(out)) from None
    # The index page (written above) lists every suite published under out.
    written.append(out / "index.html")
    if contributions is not None:
        chosen = suites if suites is not None else store.suites()
        committed = [r for suite in chosen for r in store.records(suite=suite)]
        written += publish_community(committed, contributions, out / "community")
    return written
