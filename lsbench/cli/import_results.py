"""``lsbench import``: validate a ``results.json`` and append it to the store.

The checks and the appending live in :mod:`lsbench.results.exchange`.
"""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    pass



__all__ = ["register"]


def register(subparsers: Any) -> None:
    parser = subparsers.add_parser(
        "import", help="import a results.json (from `lsbench publish`) into the store",
        description="Validate a results.json against the results schema and append its "
        "cells to the store. Anything that does not validate is refused, with exit code 2, "
        "before a cell is written. Cells already stored are skipped.")
    parser.add_argument("results", type=Path, help="the results.json file")
    parser.add_argument("--store", metavar="PATH",
                        help="results store (default: $LSBENCH_STORE, else the user data dir)")
    parser.set_defaults(handler=handle)


def handle(args: argparse.Namespace) -> int:
    # Validate before opening (and so creating) the store.
    from lsbench.results.exchange import import_results, read_results_file
    from lsbench.results.store import Store, resolve_store_path

    results = read_results_file(args.results)
    path = resolve_store_path(args.store)
    with Store(path) as store:
        summary = import_results(results, store, source=args.results)
    print(f"suite {summary.suite}: imported {summary.imported} cells ({summary.records} "
          f"records in the file), {summary.skipped} already stored, into {path}")
    return 0
