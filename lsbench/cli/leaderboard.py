"""``lsbench leaderboard``: ranked tables from the results store."""

from __future__ import annotations

import argparse
import sys
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    pass



__all__ = ["register"]


def register(subparsers: Any) -> None:
    from lsbench.report import FORMATS

    parser = subparsers.add_parser(
        "leaderboard", help="print ranked tables from the results store",
        description="Print one ranked table per (suite, task) from the results store.")
    parser.add_argument("--store", metavar="PATH",
                        help="results store (default: $LSBENCH_STORE, else the user data dir)")
    parser.add_argument("--suite", metavar="NAME", help="only this suite")
    parser.add_argument("--task", metavar="NAME", help="only this task")
    parser.add_argument("--format", choices=FORMATS, default="table",
                        help="table (terminal), md, csv or json [table]")
    parser.set_defaults(handler=handle)


def handle(args: argparse.Namespace) -> int:
    from lsbench.report.leaderboard import (
        board_rows,
        render_csv,
        render_json,
        render_markdown,
        render_table,
    )
    from lsbench.results.store import Store, resolve_store_path

    path = resolve_store_path(args.store)
    with Store(path, readonly=True) as store:
        rows = board_rows(store.records(suite=args.suite, task=args.task))
    if not rows:
        what = " and ".join(f"{k} {v!r}" for k, v in (("suite", args.suite),
                                                      ("task", args.task)) if v)
        print(f"lsbench leaderboard: no results in {path}{' for ' + what if what else ''}",
              file=sys.stderr)
        if args.format == "json":
            sys.stdout.write(render_json(rows))
        return 1
    if args.format == "table":
        from rich.console import Console

        console = Console()
        for table in render_table(rows):
            console.print(table)
    else:
        render = {"md": render_markdown, "csv": render_csv, "json": render_json}[args.format]
        sys.stdout.write(render(rows))
    return 0
