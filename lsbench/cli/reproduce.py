"""``lsbench reproduce DIR``: re-run a published board here and compare within tolerance.

The cells that run without training (numeric approximators, and learned ones from the
board's ``checkpoints/``) run into a scratch store (:mod:`lsbench.execution.reproduce`);
every published metric value and per-case array is then compared with the reproduced
one within the tolerance its task declares (:mod:`lsbench.report.reproduce`). The first
line says how many of the board's rows were checked and how many skipped (a learned
row without its checkpoint would need training); above the table, the machine that
made the board and the one reproducing it. Exit code 0 when everything is within
tolerance and nothing was skipped (``--allow-skip``: skipped rows are accepted), 1 when
something is not (a cell failed here, or a row was skipped), 2 for bad input.
"""

from __future__ import annotations

import argparse
import json
import sys
from typing import TYPE_CHECKING, Any

from lsbench.cli.options import (
    add_format_argument,
    add_plugin_argument,
    add_quiet_argument,
    output_format,
    terminal_width,
)

if TYPE_CHECKING:
    from lsbench.execution.reproduce import Plan, Reproduction
    from lsbench.render import Table
    from lsbench.report.reproduce import Check, MetricRow

__all__ = ["register"]


def register(subparsers: Any) -> None:
    parser = subparsers.add_parser(
        "reproduce", help="re-run a published board here and compare within tolerance",
        description="Re-run every cell of a published board (a folder `lsbench publish` "
        "wrote) that needs no training: numeric approximators directly, learned ones from "
        "the board's checkpoints/ (learned cells without one are listed as skipped). "
        "Compare every published metric value and per-case array with the reproduced one, "
        "within the tolerance each task declares for it (timings and memory are reported, "
        "never judged). The first line says how many rows were checked and skipped. Exit "
        "code 0 when everything is within tolerance and no row was skipped, 1 otherwise "
        "(--allow-skip: skipped rows do not fail it), 2 for bad input.")
    parser.add_argument("folder", metavar="DIR",
                        help="the board's folder: results.json and, if any, checkpoints/")
    parser.add_argument("-s", "--suite", metavar="NAME|FILE",
                        help="the suite that made the board [default: DIR/suite.json, else "
                             "the shipped suite of the board's name]")
    parser.add_argument("-t", "--task", dest="tasks", action="append", metavar="NAME",
                        help="reproduce only this task (repeatable)")
    parser.add_argument("-a", "--approximator", dest="approximators", action="append",
                        metavar="NAME", help="reproduce only this approximator, a name or a "
                        "row label (repeatable)")
    parser.add_argument("--split", dest="splits", action="append", metavar="NAME",
                        help="evaluate only this dataset split of each task, and compare "
                             "only its records (repeatable)")
    parser.add_argument("-j", "--workers", type=int, default=1, metavar="N",
                        help="worker processes; each (approximator, seed) runs in one")
    parser.add_argument("--in-process", action="store_true",
                        help="run the cells in this process, unisolated (for debugging)")
    parser.add_argument("--store", metavar="PATH",
                        help="keep the reproduced results in this store (its cells are "
                             "recomputed) [default: a scratch store, deleted afterwards]")
    parser.add_argument("--allow-skip", action="store_true",
                        help="exit 0 although rows were skipped (learned rows whose "
                             "checkpoint the board does not ship) [default: exit 1]")
    add_plugin_argument(parser)
    add_quiet_argument(parser)
    add_format_argument(parser)
    parser.set_defaults(handler=handle)


def _reproduce(args: argparse.Namespace) -> Reproduction:
    from lsbench.execution.plan import Cell
    from lsbench.execution.reproduce import board_suite, read_board, reproduce

    board = read_board(args.folder)
    suite = board_suite(board, args.suite)
    from lsbench.progress import progress_bar

    progress = progress_bar(disable=args.quiet)
    bars: list[Any] = []

    # The bar starts once the plan stands, so that bad input is one line on stderr.
    def start(plan: Plan) -> None:
        progress.start()
        bars.append(progress.add_task(f"reproduce {args.folder}", total=len(plan.cells)))

    def done(cell: Cell, status: str) -> None:
        progress.update(bars[0], advance=1, description=f"{cell.label()}: {status}")

    try:
        return reproduce(board, suite=suite, tasks=args.tasks,
                         approximators=args.approximators, splits=args.splits,
                         workers=args.workers,
                         in_process=args.in_process, store=args.store,
                         plugin_paths=args.plugins, on_start=start, on_done=done)
    finally:
        progress.stop()


def _note(plan: Plan) -> str:
    parts = []
    if plan.skipped:
        shown = ", ".join(f"{row} seed {seed}" for row, seed, _ in plan.skipped)
        parts.append(f"skipped (learned, no checkpoint in the board: would need training): "
                     f"{shown}")
    if plan.published_failed:
        shown = ", ".join(f"{row} · {task} · seed {seed}"
                          for task, row, seed, _ in plan.published_failed)
        parts.append(f"published as failed, not compared: {shown}")
    return "; ".join(parts)


def coverage(plan: Plan) -> tuple[list[str], list[str]]:
    """The board rows (configuration labels) the reproduction checks, and those it skips
    a seed of, each sorted."""
    checked = sorted({c.info.row_name for c in plan.cells})
    skipped = sorted({row for row, _, _ in plan.skipped})
    return checked, skipped


def headline(args: argparse.Namespace, plan: Plan) -> str:
    """The first line: how many rows were checked and skipped, and what that means for
    the exit code."""
    checked, skipped = coverage(plan)
    line = (f"reproduce {args.folder}: {len(checked)} row{'s' * (len(checked) != 1)} "
            f"checked, {len(skipped)} skipped")
    if not skipped:
        return line
    seeds = ", ".join(f"{row} seed {seed}" for row, seed, _ in plan.skipped)
    verdict = ("accepted (--allow-skip)" if args.allow_skip else
               "exit code 1; --allow-skip accepts them")
    return f"{line} ({seeds}: learned, no checkpoint in the board): {verdict}"


def _title(args: argparse.Namespace, done: Reproduction, rows: list[MetricRow]) -> str:
    bad = [r for r in rows if r.judged and not r.ok]
    verdict = (f"{len(bad)} of {len(rows)} metrics out of tolerance" if bad else
               "nothing to compare" if not rows else "every judged metric within tolerance")
    return (f"reproduce {args.folder}: {done.summary.ran} cells ran, {done.summary.failed} "
            f"failed, in {done.seconds:.1f} s; {verdict}")


def _payload(args: argparse.Namespace, done: Reproduction, exit_code: int,
             tables: list[Table], checks: list[Check]) -> dict[str, Any]:
    machines, comparison = tables
    plan = done.plan
    checked, skipped = coverage(plan)
    return {"board": str(args.folder), "suite": plan.suite.name, "exit_code": exit_code,
            "rows_checked": len(checked), "rows_skipped": len(skipped),
            "allow_skip": bool(args.allow_skip),
            "seconds": done.seconds, "cells": len(plan.cells), "failed_cells": [
                {"cell": cell.label(), "reason": reason}
                for cell, reason in done.summary.failures],
            "skipped": [{"approximator": row, "seed": seed, "reason": why}
                        for row, seed, why in plan.skipped],
            "published_failed": [{"task": t, "approximator": row, "seed": s, "reason": why}
                                 for t, row, s, why in plan.published_failed],
            "machines": machines.records, "metrics": comparison.records,
            "checks": [c.record() for c in checks]}


def handle(args: argparse.Namespace) -> int:
    from lsbench.api import check_run_options
    from lsbench.execution.reproduce import Terminated
    from lsbench.plugins import get_registry
    from lsbench.render import render_tables, terminal_escape
    from lsbench.report.reproduce import (
        compare,
        comparison_table,
        machine_table,
        machines,
        summarise,
    )

    check_run_options(workers=args.workers, in_process=args.in_process)
    fmt = output_format(args)
    try:
        done = _reproduce(args)
    except Terminated:  # the scratch folder is gone already: only the exit code is left
        print("lsbench reproduce: terminated (SIGTERM)", file=sys.stderr)
        return Terminated.code
    # The tolerances of the tasks as the plugins that reproduced them declare them.
    checks = compare(done.published, done.records,
                     get_registry(args.plugins).metric_declarations())
    rows = summarise(checks)
    skipped = bool(done.plan.skipped) and not args.allow_skip
    exit_code = 1 if (done.failed or skipped or any(r.judged and not r.ok for r in rows)) else 0
    tables = [machine_table(machines(done.published or done.plan.published, done.records)),
              comparison_table(rows, _title(args, done, rows), _note(done.plan))]
    for cell, reason in done.summary.failures:
        print(terminal_escape(f"failed here: {cell.label()}: {reason}"), file=sys.stderr)
    if fmt == "json":
        payload = _payload(args, done, exit_code, tables, checks)
        sys.stdout.write(json.dumps(payload, indent=2, sort_keys=True, ensure_ascii=False,
                                    default=str) + "\n")
    else:
        shown = tables if fmt != "csv" else tables[1:]
        if fmt != "csv":  # CSV stays one table a reader can parse
            sys.stdout.write(terminal_escape(headline(args, done.plan)) + "\n\n")
        sys.stdout.write(render_tables(shown, fmt, width=terminal_width()))
    if fmt == "csv":  # JSON has rows_checked and rows_skipped
        print(terminal_escape(headline(args, done.plan)), file=sys.stderr)
    return exit_code
