"""``lsbench import``: validate a ``results.json`` and append it to the store.

The checks and the appending live in :mod:`lsbench.storage.exchange`.
"""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

from lsbench.cli.options import (
    add_format_argument,
    add_plugin_argument,
    add_store_argument,
    emit,
)

__all__ = ["register"]


def register(subparsers: Any) -> None:
    parser = subparsers.add_parser(
        "import", help="import a results.json (from `lsbench publish`) into the store",
        description="Validate a results.json against the results schema and append its "
        "cells to the store. Anything that does not validate is refused, with exit code 2, "
        "before a cell is written. Cells already stored are skipped.")
    parser.add_argument("results", type=Path, help="the results.json file")
    add_store_argument(parser)
    add_format_argument(parser)
    add_plugin_argument(parser)
    parser.set_defaults(handler=handle)


def handle(args: argparse.Namespace) -> int:
    # Validate before opening (and so creating) the store.
    from lsbench.plugins import get_registry
    from lsbench.storage.exchange import Installed, import_results, read_results_file
    from lsbench.storage.store import Store, resolve_store_path

    results = read_results_file(args.results)
    registry = get_registry(args.plugins)
    declarations = registry.metric_declarations()
    path = resolve_store_path(args.store)
    with Store(path) as store:
        summary = import_results(results, store, source=args.results,
                                 declarations=declarations, splits=registry.splits(),
                                 installed=Installed.of(registry))
    from lsbench.render import Field, Table

    table = Table(title="", fields=[Field("suite", "suite"),
                                    *[Field(k, k, True) for k in ("imported", "skipped",
                                                                  "records")],
                                    Field("store", "store")],
                  note=f"suite {summary.suite}: imported {summary.imported} cells "
                  f"({summary.records} records in the file), {summary.skipped} already "
                  f"stored, into {path}"
                  + (f" (import {summary.import_id}: `lsbench store prune --import "
                     f"{summary.import_id}` drops it)" if summary.import_id is not None
                     else ""))
    table.add([summary.suite, str(summary.imported), str(summary.skipped),
               str(summary.records), str(path)],
              {"suite": summary.suite, "imported": summary.imported,
               "skipped": summary.skipped, "records": summary.records, "store": str(path)})
    emit([table], args)
    return 0
