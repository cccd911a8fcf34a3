"""``lsbench publish``: write the leaderboard folders (Markdown, CSV, JSON, figures)."""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

from lsbench.cli.options import add_plugin_argument, add_store_argument
from lsbench.errors import InputError

__all__ = ["register"]


def register(subparsers: Any) -> None:
    parser = subparsers.add_parser(
        "publish", help="write leaderboard files for every suite in the store",
        description="Write OUT/<suite>/README.md, results.csv, results.json and PNG figures. "
        "Publishing the same store twice gives byte-identical files.")
    add_store_argument(parser)
    parser.add_argument("--out", type=Path, default=Path("leaderboards"), metavar="DIR",
                        help="output folder")
    parser.add_argument("--suite", dest="suites", action="append", metavar="NAME",
                        help="only this suite (repeatable)")
    parser.add_argument("--contributed", type=Path, metavar="DIR",
                        help="also verify every contributed results file under DIR "
                        "(DIR/<who>/<name>.json, as `lsbench import` does) and publish the "
                        "community board to OUT/community/; a file that fails stops the "
                        "publish before anything is written")
    add_plugin_argument(parser)
    parser.set_defaults(handler=handle)


def _check_out(args: argparse.Namespace, store: Path, suites: list[str]) -> None:
    """Refuse an --out that is a file, or under which publish would write over the
    store or the contributed folder it reads (OUT/<suite>/, OUT/community/, the index)."""
    from lsbench.cli.outputs import check_output_folder, store_inputs

    out = Path(args.out)
    check_output_folder(out, "--out", written=[out / "community", *(out / s for s in suites)],
                        files=[out / "index.html"],
                        inputs=[*store_inputs(store), ("--contributed", args.contributed)])


def handle(args: argparse.Namespace) -> int:
    from lsbench.plugins import get_registry
    from lsbench.report.publish import publish
    from lsbench.storage.store import Store, resolve_store_path

    path = resolve_store_path(args.store)
    with Store(path, readonly=True) as store:
        available = store.suites()
        for name in args.suites or []:
            if name not in available:
                raise InputError(f"the store {path} has no suite {name!r} (it has "
                                 f"{', '.join(available) or 'none'})", argument="--suite",
                                 value=name)
        if not available:
            raise InputError(f"the store {path} holds no results yet", argument="--store",
                             value=str(path))
        _check_out(args, path, args.suites or available)
        written = publish(store, args.out, registry=get_registry(args.plugins),
                          suites=args.suites, contributed=args.contributed)
    for file in written:
        print(file)
    return 0
