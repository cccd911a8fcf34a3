"""``lsbench export --suite NAME|FILE.json --out FILE.json``: a suite's results as one
file, with the suite's definition embedded."""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

from lsbench.cli.options import add_plugin_argument, add_store_argument, shipped_suites_text

__all__ = ["register"]


def register(subparsers: Any) -> None:
    parser = subparsers.add_parser(
        "export", help="write a suite's latest results to a file (to contribute or import)",
        description="Write the latest records of one suite of the store, with their "
        "provenance and per-case values, as a results file that `lsbench import` and "
        "`lsbench publish --contributed` verify. See docs/contributing-results.md.")
    parser.add_argument("-s", "--suite", required=True, metavar="NAME|FILE.json",
                        help="the suite to export, as `lsbench run` was given it: a shipped "
                        f"suite ({shipped_suites_text()}) or the suite file, whose definition "
                        "and hash "
                        "the file embeds; a bare name of the store's exports the records "
                        "alone, which `publish --contributed` refuses")
    parser.add_argument("-o", "--out", required=True, type=Path, metavar="FILE.json",
                        help="the file to write")
    add_store_argument(parser)
    add_plugin_argument(parser)
    parser.set_defaults(handler=handle)


def handle(args: argparse.Namespace) -> int:
    import sys

    from lsbench.api import _opened
    from lsbench.cli.outputs import check_output_file, store_inputs
    from lsbench.plugins import get_registry
    from lsbench.storage.export import export_suite, resolve_suite, write_export
    from lsbench.storage.store import resolve_store_path

    store_path = resolve_store_path(args.store)
    # Before the store is read: `--out` naming the store would replace it with JSON.
    check_output_file(args.out, "--out", inputs=store_inputs(store_path))
    definition = resolve_suite(args.suite)
    # The definition's data is checked against the records by the registered splits.
    splits = get_registry(args.plugins).splits()
    with _opened(store_path) as store:
        results = export_suite(store, args.suite if definition is None else definition,
                               splits=splits)
    write_export(results, args.out)
    cells = len({r.cell.key() for r in results.records})
    print(f"suite {results.suite}: {cells} cells, {len(results.records)} records written "
          f"to {args.out}")
    if definition is None:
        print(f"note: {args.out} embeds no suite definition ({args.suite!r} is neither a "
              "shipped suite nor a file), so `lsbench publish --contributed` refuses it; "
              "give the suite file with --suite FILE.json", file=sys.stderr)
    return 0
