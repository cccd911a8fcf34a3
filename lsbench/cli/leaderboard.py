"""``lsbench leaderboard``: ranked tables from the results store."""

from __future__ import annotations

import argparse
import sys
from typing import Any

from lsbench.cli.options import (
    add_format_argument,
    add_plugin_argument,
    add_store_argument,
    output_format,
)

__all__ = ["register"]


def register(subparsers: Any) -> None:
    parser = subparsers.add_parser(
        "leaderboard", help="print ranked tables from the results store",
        description="Print one ranked table per (suite, task) from the results store, "
        "then every configuration's options in force (its training budget applied); a row "
        "whose options differ from the approximator's defaults says which beside its name.")
    add_store_argument(parser)
    parser.add_argument("-s", "--suite", metavar="NAME", help="only this suite")
    parser.add_argument("-t", "--task", metavar="NAME", help="only this task")
    parser.add_argument("--latest", action="store_true",
                        help="per approximator, only the configuration run last (else one "
                             "row per configuration)")
    add_format_argument(parser)
    add_plugin_argument(parser)
    parser.set_defaults(handler=handle)


def handle(args: argparse.Namespace) -> int:
    from lsbench.api import load_records
    from lsbench.cli.options import terminal_width
    from lsbench.cli.safe import safe_records
    from lsbench.plugins import get_registry
    from lsbench.render import render_tables
    from lsbench.report.board_files import refuse_mixed_datasets
    from lsbench.report.captions import task_notes
    from lsbench.report.configuration import option_info
    from lsbench.report.leaderboard import board_rows
    from lsbench.report.tables import board_tables, configuration_table
    from lsbench.storage.store import resolve_store_path

    fmt = output_format(args)
    path = resolve_store_path(args.store)
    records = load_records(path, suite=args.suite, task=args.task)
    # The rule publish applies: two suite files of one name run into one store give rows
    # that no board can rank together (two references, ranks across the datasets).
    by_suite: dict[str, list[Any]] = {}
    for record in records:
        by_suite.setdefault(record.cell.suite, []).append(record)
    for suite, of_suite in by_suite.items():
        refuse_mixed_datasets(of_suite, suite, f"the results store {path}")
    if fmt in ("md", "csv"):  # tables escape themselves, JSON escapes control characters
        records = safe_records(records)
    registry = get_registry(args.plugins)
    declarations = registry.metric_declarations()
    rows = board_rows(records, declarations, latest=args.latest,
                      approximators=option_info(registry))
    if not rows:
        what = " and ".join(f"{k} {v!r}" for k, v in (("suite", args.suite),
                                                      ("task", args.task)) if v)
        print(f"lsbench leaderboard: no results in {path}{' for ' + what if what else ''}",
              file=sys.stderr)
        if fmt == "json":
            sys.stdout.write(render_tables([], "json"))
        return 1
    # The boards, then every row's options in force: the details of its non-default mark
    # (JSON and CSV rows carry them as the configuration and changed fields).
    tables = board_tables(rows, declarations, task_notes(registry))
    if fmt in ("table", "md"):
        tables.append(configuration_table(rows))
    sys.stdout.write(render_tables(tables, fmt, width=terminal_width()))
    return 0
