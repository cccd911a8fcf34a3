"""``lsbench store check``: SQLite's full integrity check of a results store."""

from __future__ import annotations

import argparse
from typing import Any

__all__ = ["register"]


def register(subparsers: Any) -> None:
    from lsbench.cli.options import add_store_argument

    parser = subparsers.add_parser(
        "store", help="inspect the results store",
        description="Maintenance of the results store.")
    actions = parser.add_subparsers(dest="action", required=True, metavar="ACTION",
                                    help="check: the full integrity check")
    check = actions.add_parser(
        "check", help="run the full integrity check",
        description="Run SQLite's full integrity_check on the store (every page, index and "
        "constraint) and read every record against the results schema. Exit code 0 when "
        "sound, 2 when damaged (each problem on its own line), read-only throughout.")
    add_store_argument(check)
    check.set_defaults(handler=handle_check)


def handle_check(args: argparse.Namespace) -> int:
    import sys

    from lsbench.cli.safe import escape_controls
    from lsbench.storage.store import Store, StoreError, resolve_store_path

    path = resolve_store_path(args.store)
    with Store(path, readonly=True, quick_check=False) as store:
        problems = store.check()
        try:
            cells: int | str = store.count_cells()
        except StoreError:
            cells = "unknown"
        version = store.version
    if problems:
        for problem in problems:
            print(escape_controls(f"{path}: {problem}", one_line=True), file=sys.stderr)
        print(f"{path}: damaged ({len(problems)} problems)", file=sys.stderr)
        return 2
    print(f"{path}: ok ({cells} cell attempts, store schema version {version})")
    return 0
