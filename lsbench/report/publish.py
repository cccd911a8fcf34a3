"""``lsbench publish``: per-suite leaderboard folders, reproducible to the byte.

For each suite in the store, ``OUT/<suite>/`` receives:

- ``README.md``: the hardware and software the results were measured on, the
  headline table (one row per approximator, key columns across tasks), how to read
  it, a ranked table per task, the failures with their reasons, and the figures;
- ``results.csv``: every latest record, one row per (cell, metric), with its
  configuration's label and options (JSON);
- ``CLAIMS.md``: the paper's claims, each with lsbench's number and a verdict
  (:mod:`lsbench.report.claims`), linked from the README;
- ``results.json``: the same records as a :class:`~lsbench.storage.records.ResultsFile`,
  validated against the schema before it is written;
- PNG figures (:mod:`lsbench.report.plots`) for what the store holds;
- ``suite.json``, the suite that made the results (a suite file given, else the shipped
  suite of the name), and ``checkpoints/<row>/seed-<seed>/``, the checkpoint of each
  learned row whose folder is known, so that ``lsbench reproduce`` of the folder re-runs
  the board (:mod:`lsbench.report.board_files`).

Each suite's folder is written whole into a temporary folder beside it and then swapped
in, so that a publish that fails leaves the previous board as it was. A suite named as
something publish writes beside the suites (``community``, ``index.html``) and a suite
whose records span two datasets (two suite files of one name in one store) are refused.

Everything is sorted and nothing depends on the clock, so publishing the same store
twice gives byte-identical files. The store is not trusted: every suite name read from
it must be a valid suite name (no separators, no dot-dot), every record must belong to
the suite it is filed under, and every suite's results must validate, all before the
first file is written; nothing is ever written outside ``OUT``.
"""

from __future__ import annotations

import csv
import dataclasses
import io
import json
import os
import shutil
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import TYPE_CHECKING

from pydantic import TypeAdapter, ValidationError

from lsbench.atomic import write_atomic
from lsbench.errors import InputError, validation_problem
from lsbench.render import csv_safe, md_escape, render_md
from lsbench.report import plots
from lsbench.report.board_files import (
    CHECKPOINTS,
    SUITE_FILE,
    Shipped,
    copy_checkpoints,
    refuse_mixed_datasets,
    refuse_reserved,
    suite_for,
    suite_text,
    swap_folder,
)
from lsbench.report.captions import (
    Notes,
    delta_findings,
    filled_notes,
    mu_c_findings,
    speedup_findings,
    task_notes,
)
from lsbench.report.claims import claims, claims_markdown
from lsbench.report.configuration import OptionInfo, option_info
from lsbench.report.efficiency import efficiency_drawn, efficiency_findings
from lsbench.report.html import read_published, render_index, render_suite_page
from lsbench.report.leaderboard import (
    LEGEND,
    BoardRow,
    Column,
    Declarations,
    board_rows,
    grouped_rows,
    headline_columns,
    headline_rows,
)
from lsbench.report.sweeps import sweep_figure
from lsbench.report.tables import board_tables, configuration_table, headline_table
from lsbench.storage.labels import label_clash
from lsbench.storage.provenance import machine_text, machines
from lsbench.storage.records import FailureRecord, Identifier, MetricRecord, Record, ResultsFile
from lsbench.storage.store import Store

if TYPE_CHECKING:
    from lsbench.plugins import Registry
    from lsbench.suites import Suite

__all__ = ["FIGURES", "publish", "publish_suite"]

# Each figure: its caption, and how it is drawn from a suite's records into a PNG path
# (with the tasks' declared metrics, for titles and units); False when nothing to draw.
Draw = Callable[[Sequence[Record], Path, Declarations], bool]


def _undeclared(draw: Callable[[Sequence[Record], Path], bool]) -> Draw:
    """A figure that reads no declarations, as a :data:`Draw`."""
    return lambda records, path, _: draw(records, path)


FIGURES: dict[str, tuple[str, Draw]] = {
    "accuracy_cost_pareto.png": ("Accuracy against cost", plots.pareto_figure),
    "ecdf_abs_error.png": ("ECDF of |e|", plots.ecdf_figure),
    "closed_loop_trajectories.png": ("Closed-loop trajectories",
                                     _undeclared(plots.trajectory_figure)),
    "delta_effect.png": ("Closed loop: offset per plant against δ = |e1| + |e2| and "
                         "|e1 − e2|, with μ_c(δ)", _undeclared(plots.delta_figure)),
    "lipschitz_quotients.png": ("Lipschitz: the sensitivity ratio q̂/q per pair",
                                _undeclared(plots.lipschitz_figure)),
    "rank_groups.png": ("Rank groups (paired tests, Holm, α = 0.05)", plots.rank_figure),
    "sweeps.png": ("Sweeps: error against the swept option", sweep_figure),
    "data_efficiency.png": ("Data efficiency: test MAE against N_train, with the log–log "
                            "slopes", efficiency_drawn),
}

# The claims table beside each suite's README (lsbench.report.claims).
CLAIMS_FILE = "CLAIMS.md"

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


def _sort_key(record: Record) -> tuple[str, str, str, int, str, str]:
    metric = record.metric.column if isinstance(record, MetricRecord) else ""
    return (record.cell.task, record.cell.approximator, record.cell.row_name, record.cell.seed,
            record.status, metric)


def _results_csv(records: Sequence[Record]) -> str:
    buffer = io.StringIO()
    writer = csv.writer(buffer, lineterminator="\n")
    # The options are one JSON column: the header is the same whatever options the
    # plugins have, and a value keeps its JSON type.
    writer.writerow(["suite", "task", "approximator", "label", "approximator_version", "kind",
                     "reference", "seed", "status", "split", "metric", "value", "unit",
                     "better", "reason", "options"])
    for r in records:
        c = r.cell
        head = [c.suite, c.task, c.approximator, c.row_name, c.approximator_version,
                c.approximator_kind, str(c.reference).lower(), c.seed, r.status]
        options = json.dumps({k: v for k, v in r.provenance.options.items() if k != "seed"},
                             sort_keys=True)
        if isinstance(r, MetricRecord):
            m = r.metric
            row = [*head, m.split or "", m.name, repr(m.value), m.unit, m.better, "", options]
        else:
            row = [*head, "", "", "", "", "", r.reason, options]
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


def _headline_present(rows: Sequence[BoardRow], suite: str,
                      declarations: Declarations) -> list[Column]:
    entries = headline_rows(rows, suite, declarations)
    columns = headline_columns((r.task for r in rows if r.suite == suite), declarations)
    return [c for c in columns if any(c.title in e.values for e in entries)]


def _legend_notes(rows: Sequence[BoardRow], notes: Notes) -> list[str]:
    """The tasks' filled notes, one bullet each (``- task: sentence``), for the legend."""
    lines = []
    for (_, task), group in grouped_rows(rows):
        lines += [f"- {md_escape(task)}: {md_escape(text)}"
                  for text in filled_notes(notes.get(task, ()), group)]
    return ["Notes, by task:\n", *lines, ""] if lines else []


def _readme(suite: str, records: Sequence[Record], rows: Sequence[BoardRow],
            figures: Sequence[str], declarations: Declarations, notes: Notes,
            findings: Sequence[str] = (), links: Sequence[tuple[str, str]] = ()) -> str:
    # The headline under its own heading, its units in the legend below it.
    headline = dataclasses.replace(headline_table(rows, suite, declarations), title="",
                                   note="")
    tasks = "\n".join(render_md(t, heading_level=3)
                      for t in board_tables(rows, declarations, notes))
    parts = [f"# lsbench leaderboard: {md_escape(suite)}\n",
             "Measured on:\n", *_environments(records), "",
             *[f"See [{md_escape(title)}]({name}).\n" for name, title in links],
             "## Headline\n", render_md(headline),
             _how_to_read(_headline_present(rows, suite, declarations)), LEGEND + "\n",
             *_legend_notes(rows, notes)]
    if findings:
        parts += ["## Notes\n", *[f"- {md_escape(f)}" for f in findings], ""]
    parts += ["## Tasks\n", tasks]
    # The details of every row's non-default mark: the options each configuration ran with.
    parts += ["## Configurations\n", render_md(configuration_table(rows, title=""))]
    failures = sorted((r for r in records if isinstance(r, FailureRecord)), key=_sort_key)
    if failures:
        parts.append("## Failed cells\n")
        parts += [f"- {md_escape(f.cell.row_name)} · {md_escape(f.cell.task)} · seed "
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
        checked = _SUITE_NAME.validate_python(name, strict=True)
    except ValidationError:
        raise InputError(f"{source} names a suite {str(name)[:80]!r}, which is not a valid "
                         "suite name (letters, digits, '_', '.', '-'; no separators): "
                         "refusing to publish it", argument="suite", value=str(name)[:80],
                         where=source) from None
    refuse_reserved(checked, source)
    return checked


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


def publish_suite(records: Sequence[Record], suite: str, folder: Path,
                  declarations: Declarations, notes: Notes | None = None, *,
                  approximators: Mapping[str, OptionInfo] | None = None,
                  ran: Suite | None = None) -> list[Path]:
    """Write the leaderboard folder of one suite from its latest records, its boards and
    figures as the tasks' ``declarations`` (task name to its declared metrics) say, with
    the tasks' ``notes`` (task name to its ``Task.notes``) under their tables.
    ``approximators`` (:func:`lsbench.report.configuration.option_info` of the registry)
    gives every row its options in force and its non-default mark (README.md and
    CLAIMS.md list them); without it the rows show their stored options only. ``ran``,
    the suite the records ran from, sizes the training splits for CLAIMS.md (without it,
    the shipped suite of that name)."""
    notes = notes or {}
    suite = _checked_suite(suite, "the caller")
    ordered = sorted(records, key=_sort_key)
    text = _results_text(ordered, suite)
    rows = board_rows(ordered, declarations, suite=suite, approximators=approximators)
    written: list[Path] = []
    figures: list[str] = []
    for name, (_, draw) in sorted(FIGURES.items()):
        path = folder / name
        # The rank figure names its rows as the boards do, the non-default mark included.
        drawn = (plots.rank_figure(ordered, path, declarations, approximators=approximators)
                 if draw is plots.rank_figure else draw(ordered, path, declarations))
        if drawn:
            figures.append(name)
            written.append(path)
        elif path.exists():
            path.unlink()  # a figure from an older store must not outlive its data
    findings = [*speedup_findings(rows), *delta_findings(rows), *mu_c_findings(ordered),
                *efficiency_findings(ordered)]
    links = {CLAIMS_FILE: "the paper's claims, checked on this suite"}
    readme = _readme(suite, ordered, rows, figures, declarations, notes, findings,
                     tuple(links.items()))
    for name, content in (("README.md", readme),
                          (CLAIMS_FILE, claims_markdown(suite, claims(rows, ordered, suite=ran),
                                                      rows)),
                          ("results.csv", _results_csv(ordered)),
                          ("results.json", text)):
        _write(folder / name, content)
        written.append(folder / name)
    # The web page: the same boards, sortable and filterable (lsbench.report.html).
    _write(folder / "index.html", render_suite_page(
        suite, ordered, rows, figures, declarations,
        captions={n: FIGURES[n][0] for n in figures}, notes=notes, findings=findings,
        links=links))
    written.append(folder / "index.html")
    return sorted(written)


def _publish_folder(records: Sequence[Record], suite: str, folder: Path,
                    declarations: Declarations, notes: Notes, *, checkpoints: Path | None,
                    found: Shipped, approximators: Mapping[str, OptionInfo]) -> list[Path]:
    """:func:`publish_suite` with ``suite.json`` and the checkpoints, written into a
    temporary folder beside ``folder`` and swapped in whole; returns the files at their
    final paths. On any failure the temporary folder goes and ``folder`` stays as it was."""
    staged = folder.with_name(f".{folder.name}.publishing-{os.getpid()}")
    if staged.exists():
        shutil.rmtree(staged)
    staged.mkdir(parents=True)
    try:
        written = publish_suite(records, suite, staged, declarations, notes,
                                approximators=approximators, ran=found.suite)
        if found.suite is not None:
            _write(staged / SUITE_FILE, suite_text(found.suite))
            written.append(staged / SUITE_FILE)
        written += copy_checkpoints(records, staged, checkpoints, folder / CHECKPOINTS, found)
        swap_folder(staged, folder)
    except BaseException:
        shutil.rmtree(staged, ignore_errors=True)
        raise
    return sorted(folder / path.relative_to(staged) for path in written)


def publish(store: Store, out: Path, *, registry: Registry,
            suites: Sequence[str] | None = None,
            contributed: Path | None = None,
            suite_files: Mapping[str, Suite] | None = None,
            checkpoints: Path | None = None,
            say: Callable[[str], None] | None = None) -> list[Path]:
    """Publish every suite of ``store`` (or those named) under ``out``; returns the files.

    With ``contributed`` (a folder of contributed result files), every file is verified
    first, nothing is written when one fails, and ``out/community/`` gets the community
    board (:mod:`lsbench.report.contributed`). The boards read the tasks' declared
    metrics from ``registry`` (``lsbench publish`` builds it from ``--plugin`` and
    ``LSBENCH_PLUGINS``: :func:`lsbench.plugins.get_registry`), and the contributed files'
    data its splits.

    ``suite_files`` (suite name to the suite it was run from; a shipped suite needs none)
    become each folder's ``suite.json``; ``checkpoints`` is the folder ``run
    --reuse-checkpoints`` kept the fitted models in
    (:func:`~lsbench.report.board_files.copy_checkpoints` says where else they are looked
    for). ``say`` receives, once everything is written,
    a line for each thing not published (a suite.json, a learned row's checkpoint) and how
    to publish it.
    """
    from lsbench.report.contributed import publish_community, verify_contributed
    from lsbench.storage.exchange import Installed

    declarations = registry.metric_declarations()
    notes = task_notes(registry)
    approximators = option_info(registry)

    names = [_checked_suite(name, f"the results store {store.path}")
             for name in (suites if suites is not None else store.suites())]
    if contributed is not None:
        _refuse_reading_outputs(out, contributed, names)
    contributions = (verify_contributed(contributed, declarations=declarations,
                                        splits=registry.splits(),
                                        installed=Installed.of(registry))
                     if contributed is not None else None)
    if out.exists() and not out.is_dir():
        raise InputError(f"--out {out} is a file, not a folder", argument="--out",
                         value=str(out))
    prepared = []
    for suite in names:
        records = sorted(store.records(suite=suite), key=_sort_key)
        _results_text(records, suite)
        _refuse_label_clash(records, store)
        refuse_mixed_datasets(records, suite, f"the results store {store.path}")
        found = Shipped()
        suite_for(suite, records, suite_files or {}, found)
        prepared.append((suite, records, _folder(out, suite), found))
    written: list[Path] = []
    try:
        for suite, records, folder, found in prepared:
            written += _publish_folder(records, suite, folder, declarations, notes,
                                       checkpoints=checkpoints, found=found,
                                       approximators=approximators)
        _write(out / "index.html", render_index(read_published(out), declarations,
                                                approximators=approximators))
    except OSError as exc:
        raise InputError(f"cannot write under --out {out}: {exc}", argument="--out",
                         value=str(out)) from None
    # The index page (written above) lists every suite published under out.
    written.append(out / "index.html")
    # What was not published (a suite.json, checkpoints), once everything else was.
    for note in (n for *_, found in prepared for n in found.notes):
        if say is not None:
            say(note)
    if contributions is not None and contributed is not None:
        chosen = suites if suites is not None else store.suites()
        committed = [r for suite in chosen for r in store.records(suite=suite)]
        written += publish_community(committed, contributions, out / "community",
                                     declarations, source=contributed,
                                     approximators=approximators)
    return written


def _refuse_label_clash(records: Sequence[Record], store: Store) -> None:
    """Refuse, before anything is written, a label that names two configurations: it
    would be two board rows no reader can tell apart."""
    clash = label_clash(records)
    if clash is not None:
        raise InputError(f"the results store {store.path}: {clash}; refusing to publish it",
                         argument="--store", value=str(store.path))


def _refuse_reading_outputs(out: Path, contributed: Path, suites: Sequence[str]) -> None:
    """Refuse a ``contributed`` folder that holds what this publish writes: it would read
    its own ``community/board.json`` and ``<suite>/results.json`` as contributions."""
    folder = contributed.resolve()
    root = out.resolve()
    for target in (root / "community", *(root / suite for suite in suites)):
        if target == folder or folder in target.parents:
            raise InputError(f"--contributed {contributed} holds {target}, which this publish "
                             f"writes (--out {out}): give the contributed files a folder of "
                             f"their own, such as {out / 'contributed'}",
                             argument="--contributed", value=str(contributed))
