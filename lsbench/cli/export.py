"""``lsbench export --suite NAME --out FILE.json``: a suite's results as one file."""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

from lsbench.cli.options import add_store_argument

__all__ = ["register"]


def register(subparsers: Any) -> None:
    parser = subparsers.add_parser(
        "export", help="write a suite's latest results to a file (to contribute or import)",
        description="Write the latest records of one suite of the store, with their "
        "provenance and per-case values, as a results file that `lsbench import` and "
        "`lsbench publish --contributed` verify. See docs/contributing-results.md.")
    parser.add_argument("--suite", required=True, metavar="NAME", help="the suite to export")
    parser.add_argument("--out", required=True, type=Path, metavar="FILE.json",
                        help="the file to write")
    add_store_argument(parser)
    parser.set_defaults(handler=handle)


def handle(args: argparse.Namespace) -> int:
    from lsbench.api import _opened
    from lsbench.cli.outputs import check_output_file, store_inputs
    from lsbench.storage.export import export_suite, write_export
    from lsbench.storage.store import resolve_store_path

    store_path = resolve_store_path(args.store)
    # Before the store is read: `--out` naming the store would replace it with JSON.
    check_output_file(args.out, "--out", inputs=store_inputs(store_path))
    with _opened(store_path) as store:
        results = export_suite(store, args.suite)
    write_export(results, args.out)
    cells = len({r.cell.key() for r in results.records})
    print(f"suite {results.suite}: {cells} cells, {len(results.records)} records written "
          f"to {args.out}")
    return 0
