"""Community boards: results contributed by others, verified, beside the committed ones.

A contributed file is what ``lsbench export`` writes, placed at
``leaderboards/contributed/<who>/<name>.json`` (``<who>``: the contributor, as the
board shows them). :func:`verify_contributed` checks every file exactly as ``lsbench
import`` does (:func:`lsbench.storage.exchange.read_results_file`, then
:func:`~lsbench.storage.exchange.import_results` into a scratch store), and further: its
suite must be shipped or embedded in the file (:func:`~lsbench.storage.exchange.verify_suite`),
and its records of that suite's data and reference. It stops at the first file that
fails, naming it and the reason. :func:`community_table` is the
board: one row per (suite, who, approximator) with the hardware the rows were run on.
"""

from __future__ import annotations

import hashlib
import re
import tempfile
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

from lsbench.errors import InputError
from lsbench.storage.provenance import machine_text, machines
from lsbench.storage.records import Record, ResultsFile

if TYPE_CHECKING:
    from lsbench.components import Declarations, SplitInfo
    from lsbench.render import Table
    from lsbench.report.configuration import OptionInfo
    from lsbench.storage.exchange import Installed

__all__ = ["COMMITTED", "Contribution", "community_table", "hardware", "publish_community",
           "verify_contributed"]

COMMITTED = "this store"
_WHO = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_.\-]{0,99}$")


@dataclass(frozen=True)
class Contribution:
    """One verified contributed file: who ran it, where it is, its records."""

    who: str
    path: Path
    results: ResultsFile


def _refuse(path: Path, message: str) -> InputError:
    return InputError(f"{path}: {message}; refusing the file", argument="--contributed",
                      value=str(path))


def _inside(path: Path, folder: Path) -> None:
    """Refuse a file, or a contributor's folder, that is a link leading out of ``folder``."""
    root = folder.resolve()
    for link in (path.parent, path):
        if link.is_symlink() and root not in link.resolve().parents:
            raise _refuse(link, f"a link to {link.resolve()}, outside {folder}")


def _verify_suite(results: ResultsFile, path: Path, splits: Mapping[str, SplitInfo]) -> None:
    """A file's suite is shipped or embedded, its records hold that suite's data and
    reference, and it holds exactly one reference configuration."""
    from lsbench.storage.exchange import verify_suite, verify_suite_data
    from lsbench.suites import shipped_suites

    references = sorted({r.cell.row_name for r in results.records if r.cell.reference})
    if len(references) != 1:
        raise _refuse(path, f"{len(references)} reference configurations "
                      f"({', '.join(references) or 'none'}); a suite has exactly one")
    suite = verify_suite(results, path, splits=splits)
    if suite is None:
        raise _refuse(path, f"suite {results.suite!r} is neither shipped "
                      f"({', '.join(shipped_suites())}) nor embedded in the file: export it "
                      "with `lsbench export --suite FILE.json`, the suite file it was run "
                      "from, which embeds its definition")
    what = "the embedded suite" if results.suite_definition is not None else "the shipped suite"
    if results.suite_definition is None:  # an embedded one's data was checked with it
        verify_suite_data(results, suite, path, what, splits=splits)
    if references != [suite.reference]:
        raise _refuse(path, f"the reference is {references[0]!r}, but {what} "
                      f"{results.suite!r} is measured against {suite.reference!r}")


def _verify(path: Path, folder: Path, declarations: Declarations,
            splits: Mapping[str, SplitInfo], installed: Installed | None) -> Contribution:
    from lsbench.storage.exchange import import_results, read_results_file
    from lsbench.storage.store import Store

    _inside(path, folder)
    relative = path.relative_to(folder)
    if len(relative.parts) != 2 or not _WHO.match(relative.parts[0]):
        raise InputError(f"{path}: a contributed file goes in a folder named after its "
                         f"contributor, {folder}/<who>/<name>.json", argument="--contributed",
                         value=str(path))
    try:
        results = read_results_file(path)
        # The import's own checks, on a scratch store: exactly what `lsbench import` does.
        with tempfile.TemporaryDirectory() as scratch, Store(Path(scratch) / "s.sqlite") as s:
            import_results(results, s, source=path, declarations=declarations,
                           splits=splits, installed=installed)
        _verify_suite(results, path, splits)
    except InputError as exc:
        message = str(exc) if str(path) in str(exc) else f"{path}: {exc}"
        raise InputError(message, argument="--contributed", value=str(path)) from None
    return Contribution(relative.parts[0], path, results)


def verify_contributed(folder: Path, *, declarations: Declarations,
                       splits: Mapping[str, SplitInfo],
                       installed: Installed | None = None) -> list[Contribution]:
    """Every ``*.json`` under ``folder``, verified (sorted by path), each content once (a
    copy under another name is left out); :class:`InputError` names the first file that
    fails and why. ``declarations`` and ``splits`` (a registry's
    :meth:`~lsbench.plugins.Registry.metric_declarations` and
    :meth:`~lsbench.plugins.Registry.splits`) bound the values and name the suites' data;
    ``installed`` (:meth:`~lsbench.storage.exchange.Installed.of` the registry) the kinds
    and versions of the rows of what is installed here."""
    if not folder.is_dir():
        raise InputError(f"{folder} is not a folder", argument="--contributed",
                         value=str(folder))
    for entry in sorted(folder.iterdir()):
        _inside(entry / "x.json", folder)
    out: list[Contribution] = []
    seen: set[str] = set()
    for path in sorted(folder.rglob("*.json")):
        contribution = _verify(path, folder, declarations, splits, installed)
        content = hashlib.sha256(contribution.results.model_dump_json().encode()).hexdigest()
        if content not in seen:
            seen.add(content)
            out.append(contribution)
    return out


def hardware(records: Sequence[Record]) -> str:
    """The machines ``records`` ran on, e.g. ``Intel Xeon (2 cores, x86_64; numpy X86_V3,
    ..., JIT on, threads 2 BLAS, 2 solver)``: the CPU and what decided the bits."""
    texts = sorted({machine_text(e, isa) for e, isa in
                    machines(r.provenance.environment for r in records)})
    return "; ".join(texts) or "unknown"


def community_table(committed: Sequence[Record], contributions: Sequence[Contribution],
                    declarations: Declarations, *,
                    approximators: Mapping[str, OptionInfo] | None = None) -> Table:
    """The community board: the committed rows and every contribution's, with who and
    where, their columns the accuracy and cost headline columns ``declarations`` declare.
    ``approximators`` (:func:`lsbench.report.configuration.option_info` of the registry)
    marks a row that set options away from its approximator's defaults as the other
    boards do (``fno (non-default: epochs=8)``); without it no row is marked."""
    from lsbench.render import Field, Table
    from lsbench.report.configuration import marked
    from lsbench.report.format import display_name, format_value
    from lsbench.report.leaderboard import board_rows, headline_columns, headline_rows, row_title

    sources: list[tuple[str, str, list[Record]]] = []
    for suite in sorted({r.cell.suite for r in committed}):
        sources.append((COMMITTED, suite, [r for r in committed if r.cell.suite == suite]))
    for c in contributions:
        sources.append((c.who, c.results.suite, list(c.results.records)))
    columns = headline_columns(("accuracy", "cost"), declarations)
    table = Table(title="community board", fields=[
        Field("suite", "suite"), Field("approximator", "approximator"),
        Field("kind", "kind", priority=30), Field("who", "who ran it"),
        Field("hardware", "hardware", priority=20),
        *[Field(c.metric, c.title, True) for c in columns], Field("status", "status")])
    for who, suite, records in sorted(sources, key=lambda s: (s[1], s[0] != COMMITTED, s[0])):
        machine = hardware(records)
        rows = board_rows(records, declarations, approximators=approximators)
        for e in headline_rows(rows, suite, declarations):
            name = display_name(marked(row_title(e), e.changed), e.reference)
            status = "ok" if not e.failed else "failed: " + ", ".join(e.failed)
            table.add([suite, name, e.kind, who, machine,
                       *[format_value(e.values.get(c.title), c.style) for c in columns],
                       status],
                      {"suite": suite, "approximator": e.approximator,
                       "label": e.label or e.approximator, "kind": e.kind,
                       "reference": e.reference, "changed": dict(e.changed),
                       "who": who, "hardware": machine,
                       **{c.title: e.values.get(c.title) for c in columns},
                       "status": status})
    return table


_INTRO = """\
# lsbench community board

One row per suite, contributor and approximator: the published store's results ("this
store"), then every verified file under `{folder}/`. Values are as on
the suite boards (means over the seeds that succeeded, on the contributor's hardware:
latency and throughput compare machines as much as approximators). How to contribute:
docs/contributing-results.md.

"""


def _folder_text(source: Path) -> str:
    """``source`` as the README names it: POSIX separators, no backtick or control
    character to break out of its code span."""
    from lsbench.render import terminal_escape

    return terminal_escape(source.as_posix().rstrip("/") or "/").replace("`", "'")


def publish_community(committed: Sequence[Record], contributions: Sequence[Contribution],
                      folder: Path, declarations: Declarations, *,
                      source: Path = Path("leaderboards/contributed"),
                      approximators: Mapping[str, OptionInfo] | None = None) -> list[Path]:
    """Write ``folder/README.md`` and ``folder/board.json``; returns them. The README
    names ``source``, the folder the contributions were read from, as it was given;
    ``approximators`` marks the rows' non-default options (:func:`community_table`)."""
    from lsbench.atomic import write_atomic
    from lsbench.render import render_md, render_tables

    table = community_table(committed, contributions, declarations,
                            approximators=approximators)
    readme, board = folder / "README.md", folder / "board.json"
    intro = _INTRO.replace("{folder}", _folder_text(source))
    write_atomic(readme, intro + render_md(table, heading_level=2))
    write_atomic(board, render_tables([table], "json"))
    return [readme, board]
