"""``lsbench run``: run a suite's cells, storing each as it finishes (resumable).

It ends with the suite's headline board (the rows of the README's headline table) and
how to publish it. Progress goes to stderr: a bar on a terminal, else one line per
finished cell with an estimate of the time left (a log or a CI job shows it as it comes).
"""

from __future__ import annotations

import argparse
import json
import signal
import sys
import threading
import time
from collections import Counter, defaultdict
from pathlib import Path
from typing import TYPE_CHECKING, Any

from lsbench.cli.options import (
    add_format_argument,
    add_plugin_argument,
    add_quiet_argument,
    add_store_argument,
    output_format,
    parse_scoped_options,
    shipped_suites_text,
    terminal_width,
)

if TYPE_CHECKING:
    from lsbench.execution.plan import Cell
    from lsbench.execution.runner import RunSummary
    from lsbench.render import Table


__all__ = ["register"]


def register(subparsers: Any) -> None:
    parser = subparsers.add_parser(
        "run", help="run a benchmark suite and store the results",
        description="Run every (approximator × task × seed) cell of a suite. Cells already "
        "stored with the same provenance keys are skipped (use --force to recompute them). "
        "Cells another run on the same store is computing are waited for (and run here if "
        "its lease lapses). Ends with the suite's headline board. Exit code 1 if any cell "
        "failed or is left unstored; the other cells are stored all the same. The "
        "approximators are options (-a NAME), not positional arguments as in check, "
        "evaluate and fit: a run's subject is its suite, and `lsbench run quick` would "
        "otherwise read the suite as an approximator.")
    parser.add_argument("-s", "--suite", default="quick",
                        help=f"a shipped suite ({shipped_suites_text()}) or a suite JSON file")
    parser.add_argument("-a", "--approximator", dest="approximators", action="append",
                        metavar="NAME", help="run only this approximator: a name (every "
                        "configuration of it), a label of the suite's, or a configuration "
                        "label such as 'chebyshev[degree=8]' (repeatable); the suite's "
                        "reference always runs")
    parser.add_argument("--option", dest="options", action="append", default=[],
                        metavar="NAME.KEY=VALUE",
                        help="override option KEY of approximator NAME (a name or a label; "
                        "VALUE read as JSON when it parses; repeatable)")
    parser.add_argument("-t", "--task", dest="tasks", action="append", metavar="NAME",
                        help="run only this task (repeatable)")
    parser.add_argument("--seed", dest="seeds", action="append", type=int, metavar="N",
                        help="run only this seed (repeatable)")
    add_store_argument(parser)
    add_plugin_argument(parser)
    parser.add_argument("-j", "--workers", type=int, default=1, metavar="N",
                        help="worker processes; each (approximator, seed) runs in one of "
                             "them, fitted once, so a crash fails only its cell")
    parser.add_argument("--cell-timeout", type=float, metavar="SECONDS",
                        help="wall-time limit of each cell in its worker process (the fit "
                        "included, for the first cell of an approximator and seed); a cell "
                        "that runs past it, or whose process dies, is recorded as failed "
                        "and the others go on; it also bounds the building of each of a "
                        "plugin's splits, in a worker process of its own [default: no "
                        "limit]")
    parser.add_argument("--cell-memory", metavar="SIZE",
                        help="address-space limit (RLIMIT_AS) of each worker process, in "
                        "MiB or with a unit: 512, 512M, 2G, 1.5GiB; a cell whose allocation "
                        "fails past it is recorded as failed, saying so, and the others go "
                        "on; virtual, not resident, memory: a worker maps about 0.6 GiB "
                        "once NumPy and lsbench are loaded, 1 GiB training a small PyTorch "
                        "network, and more with each thread [default: no limit]")
    parser.add_argument("--executor", choices=("local", "dask"), default="local",
                        help="local: worker processes on this machine (--workers of them; "
                             "--in-process for none); dask: a Dask distributed cluster")
    parser.add_argument("--scheduler", metavar="ADDRESS",
                        help="with --executor dask: an existing scheduler (tcp://host:port); "
                             "without it a LocalCluster of --workers processes is started")
    parser.add_argument("--in-process", action="store_true",
                        help="run the cells in this process, for debugging: plugin code "
                             "is not isolated (a crash, a chdir, a closed stdout or a hang "
                             "past --cell-timeout affects the whole run; what it prints is "
                             "this command's output, and the processes it starts are left "
                             "running)")
    parser.add_argument("--force", action="store_true",
                        help="recompute stored cells (and drop stale leases first); with "
                        "--approximator, only those approximators' cells: the reference, "
                        "which always runs for its board row, is recomputed only when "
                        "named too (-a newton) or not yet stored")
    parser.add_argument("--reuse-checkpoints", type=Path, metavar="DIR",
                        help="load learned approximators from DIR/<name>/seed-<seed> (the "
                        "layout `lsbench fit --out DIR` writes) when present, and save there "
                        "after fitting otherwise")
    add_quiet_argument(parser)
    # The old name of --quiet, kept so existing scripts work.
    parser.add_argument("--no-progress", dest="quiet", action="store_true",
                        help=argparse.SUPPRESS)
    add_format_argument(parser)
    parser.set_defaults(handler=handle)


def _elsewhere_note(summary: RunSummary) -> str:
    parts = []
    if summary.elsewhere:
        parts.append(f"{summary.elsewhere} stored by another run")
    if summary.missing:
        parts.append(f"{len(summary.missing)} NOT STORED")
    if summary.unstored:
        parts.append(f"{len(summary.unstored)} NOT STORED (the store refused them)")
    return "".join(f", {part}" for part in parts)


def _changed(cell: Cell) -> dict[str, Any]:
    """The options ``cell`` ran with away from its approximator's defaults (seed aside)."""
    from lsbench.report.configuration import configured, info_of

    return configured(cell.factory.name, cell.options, {cell.factory.name: info_of(
        cell.factory)}, cell.approximator.key_inputs())[1]


def _summary_table(summary: RunSummary) -> Table:
    from lsbench.render import Field, Table
    from lsbench.report.configuration import changed_note

    counts: dict[tuple[str, str], Counter[str]] = defaultdict(Counter)
    seconds: dict[tuple[str, str], float] = defaultdict(float)
    # Beside each name, as on the boards: the options it set away from the defaults.
    notes: dict[str, str] = {}
    for cell, status, wall in summary.by_cell:
        key = (cell.info.row_name, cell.info.task)
        counts[key][status] += 1
        seconds[key] += wall
        if cell.info.row_name not in notes:
            notes[cell.info.row_name] = changed_note(cell.info.row_name, _changed(cell))
    table = Table(
        title=f"{summary.total} cells: {summary.ran} ran, {summary.skipped} already stored, "
              f"{summary.failed} failed{_elsewhere_note(summary)} "
              f"({summary.wall_time_s:.1f} s)",
        fields=[Field("approximator", "approximator"), Field("task", "task"),
                *[Field(s, s, True) for s in ("ok", "failed", "skipped")],
                Field("seconds", "time (s)", True)])
    for (name, task), count in counts.items():
        shown = f"{name} ({notes[name]})" if notes.get(name) else name
        table.add([shown, task, *[str(count[s]) for s in ("ok", "failed", "skipped")],
                   f"{seconds[(name, task)]:.2f}"],
                  {"approximator": name, "task": task, "ok": count["ok"],
                   "failed": count["failed"], "skipped": count["skipped"],
                   "seconds": seconds[(name, task)]})
    # A fit is shared by its configuration's tasks: its own line, not the first task's.
    for name, fit in summary.fit_seconds.items():
        table.add([name, "(fit)", "", "", "", f"{fit:.2f}"],
                  {"approximator": name, "task": "(fit)", "ok": None, "failed": None,
                   "skipped": None, "seconds": fit})
    return table


def _missing_line(summary: RunSummary) -> str:
    """One line for the cells asked for that are neither stored nor in progress."""
    shown = "; ".join(f"{cell.label()}: {reason}" for cell, reason in summary.missing[:5])
    more = f"; and {len(summary.missing) - 5} more" if len(summary.missing) > 5 else ""
    return (f"{len(summary.missing)} cells not stored: {shown}{more} (rerun to compute "
            "them; `lsbench store leases --clear` drops stale leases)")


def _unstored_lines(summary: RunSummary, shown: int = 20) -> list[str]:
    """A line per cell the store refused, with its own reason: the first ``shown`` of
    them, then one line counting the rest by reason (a suite of a million cells on a
    locked store says so in a few lines)."""
    lines = [f"not stored: {cell.label()} (cell {cell.key}): {reason}; it runs again next "
             "time" for cell, reason in summary.unstored[:shown]]
    rest = Counter(reason for _, reason in summary.unstored[shown:])
    if rest:
        lines.append(f"not stored: {sum(rest.values())} more cells: " + "; ".join(
            f"{count} {reason}" for reason, count in rest.most_common()))
    return lines


def _checkout(folder: Path) -> Path | None:
    """The git work tree ``folder`` lies in (itself or an ancestor holding ``.git``)."""
    for parent in (folder, *folder.parents):
        if (parent / ".git").exists():
            return parent
    return None


def _board_folder(path: Path) -> tuple[Path, Path | None]:
    """Where to suggest publishing the board of the store at ``path``, and the checkout
    it would still lie in (None when outside every one): ``leaderboards`` beside the
    store, unless that is inside a git checkout, whose committed ``leaderboards/`` the
    publish would overwrite; then the user data folder's."""
    from platformdirs import user_data_path

    beside = path.parent / "leaderboards"
    if _checkout(beside.resolve()) is None:
        return beside, None
    elsewhere = user_data_path("lsbench", appauthor=False) / "leaderboards"
    return elsewhere, _checkout(elsewhere.resolve())


def _publish_hint(path: Path) -> str:
    out, checkout = _board_folder(path)
    note = (f" (inside the checkout {checkout}: this updates its committed "
            f"{out.name}/index.html)" if checkout is not None else "")
    return (f"publish this board: lsbench publish --store {path} --out {out}{note}; "
            f"the results store is {path}")


def _duration(seconds: float) -> str:
    """``seconds`` as ``1 h 02 min``, ``3 min 05 s`` or ``42 s``."""
    whole = max(0, round(seconds))
    hours, rest = divmod(whole, 3600)
    minutes, secs = divmod(rest, 60)
    if hours:
        return f"{hours} h {minutes:02d} min"
    return f"{minutes} min {secs:02d} s" if minutes else f"{secs} s"


class _CellLines:
    """One line per settled cell, for a stream that is not a terminal (no bar there):
    ``[n/N] approximator · task · seed s: status in 1.2 s (elapsed ..., ETA ...)``.

    The ETA assumes the cells still to run take, on average, what the cells run so far
    took (wall time since the start per cell run; cells skipped or stored elsewhere
    are not counted): a rough figure while the costly first fits are still running.
    """

    def __init__(self, write: Any, clock: Any = time.monotonic) -> None:
        self.write, self.clock = write, clock
        self.start = clock()
        self.total = 0
        self.settled = 0
        self.ran = 0
        self.free = 0  # settled without running here: skipped, stored by another run

    def begin(self, total: int) -> None:
        self.total, self.start = total, self.clock()

    def done(self, label: str, status: str, seconds: float) -> None:
        self.settled += 1
        if status in ("ok", "failed"):
            self.ran += 1
        else:
            self.free += 1
        elapsed = self.clock() - self.start
        left = self.total - self.settled
        if left <= 0:
            eta = "done"
        elif self.ran:
            eta = f"ETA {_duration(elapsed / self.ran * left)}"
        else:
            eta = "ETA unknown"
        took = f" in {seconds:.1f} s" if status in ("ok", "failed") else ""
        self.write(f"[{self.settled}/{self.total}] {label}: {status}{took} "
                   f"(elapsed {_duration(elapsed)}, {eta})")


def handle(args: argparse.Namespace) -> int:
    from lsbench.execution.reproduce import Terminated

    # A SIGTERM unwinds the run, as Ctrl-C does: the worker processes are killed with
    # every process their plugin code started (a daemon included), and the cells stored
    # so far are kept. Killed outright, the run would leave those processes running.
    def terminate(signum: int, frame: object) -> None:
        raise Terminated

    if threading.current_thread() is not threading.main_thread():  # no handler there
        return _handle(args)
    previous = signal.signal(signal.SIGTERM, terminate)
    try:
        return _handle(args)
    except Terminated:
        print("lsbench run: terminated (SIGTERM); the cells stored are kept: rerun to "
              "resume", file=sys.stderr)
        return Terminated.code
    finally:
        signal.signal(signal.SIGTERM, previous)


def _handle(args: argparse.Namespace) -> int:
    from lsbench.api import board_rows, check_run_options, run_suite
    from lsbench.execution.limits import parse_memory
    from lsbench.plugins import get_registry
    from lsbench.progress import progress_bar, stderr_console
    from lsbench.render import render_tables, terminal_escape
    from lsbench.report.tables import configuration_table, headline_table
    from lsbench.storage.store import resolve_store_path
    from lsbench.suites import load_suite

    # Refused before the progress bar starts, so a bad option is one line on stderr.
    cell_memory = (parse_memory(args.cell_memory, "--cell-memory")
                   if args.cell_memory is not None else None)
    check_run_options(workers=args.workers, cell_timeout=args.cell_timeout,
                      executor=args.executor, scheduler=args.scheduler,
                      in_process=args.in_process, cell_memory=cell_memory)
    if args.reuse_checkpoints is not None:
        from lsbench.cli.outputs import check_output_folder

        check_output_folder(args.reuse_checkpoints, "--reuse-checkpoints")
    fmt = output_format(args)
    suite_name = load_suite(args.suite).name
    path = resolve_store_path(args.store)
    errors = stderr_console()
    # A bar on a terminal; elsewhere (a log, a pipe, CI) a line per cell as it settles.
    lines = (None if args.quiet or errors.is_terminal else
             _CellLines(lambda text: print(terminal_escape(text), file=sys.stderr,
                                           flush=True)))
    progress = progress_bar(console=errors, disable=args.quiet or lines is not None)
    with progress:
        bar = progress.add_task(f"suite {suite_name}", total=None)

        def start(cells: Any) -> None:
            progress.update(bar, total=len(cells))
            if lines is not None:
                lines.begin(len(cells))

        def done(cell: Cell, status: str, seconds: float = 0.0) -> None:
            progress.update(bar, advance=1, description=f"{cell.label()}: {status}")
            if lines is not None:
                lines.done(cell.label(), status, seconds)

        def waiting(message: str) -> None:
            # A line of its own (a non-terminal shows no bar), and the bar's caption.
            if not args.quiet:
                progress.console.print(terminal_escape(message), markup=False, soft_wrap=True)
            progress.update(bar, description=terminal_escape(message))

        summary = run_suite(args.suite, store=path, approximators=args.approximators,
                            tasks=args.tasks, seeds=args.seeds, plugins=args.plugins,
                            workers=args.workers, cell_timeout=args.cell_timeout,
                            executor=args.executor, scheduler=args.scheduler,
                            in_process=args.in_process, force=args.force,
                            cell_memory=cell_memory,
                            reuse_checkpoints=args.reuse_checkpoints,
                            options=parse_scoped_options(args.options), on_start=start,
                            on_done=done, on_wait=waiting)
        progress.update(bar, description=f"suite {suite_name}")
    registry = get_registry(args.plugins)
    rows = board_rows(path, suite=suite_name, registry=registry)
    headline = headline_table(rows, suite_name, registry.metric_declarations())
    # The options in force of every configuration this run asked for (budget applied).
    ran = {cell.info.row_name for cell, _, _ in summary.by_cell}
    configurations = configuration_table([r for r in rows if r.label in ran])
    for cell, reason in summary.failures:
        print(terminal_escape(f"failed: {cell.label()}: {reason}"), file=sys.stderr)
    if summary.elsewhere:
        print(f"{summary.elsewhere} cells were computed and stored by another run on this "
              "store", file=sys.stderr)
    if summary.missing:
        print(terminal_escape(_missing_line(summary)), file=sys.stderr)
    for line in _unstored_lines(summary):
        print(terminal_escape(line), file=sys.stderr)
    if summary.lost is not None:
        print(terminal_escape(f"lsbench run: error: {summary.lost}"), file=sys.stderr)
    if fmt == "json":
        payload = {"suite": suite_name, "store": str(path), "exit_code": summary.exit_code,
                   "cells": _summary_table(summary).records, "headline": headline.records,
                   "configurations": configurations.records}
        sys.stdout.write(json.dumps(payload, indent=2, sort_keys=True, ensure_ascii=False,
                                    default=str) + "\n")
        return summary.exit_code
    tables = [_summary_table(summary), headline, configurations]
    sys.stdout.write(render_tables(tables, fmt, width=terminal_width()))
    if fmt != "csv":
        print(("\n" if fmt == "md" else "") + terminal_escape(_publish_hint(path)))
    return summary.exit_code
