"""``lsbench publish``: write the leaderboard folders (Markdown, CSV, JSON, figures)."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

from lsbench.cli.options import add_plugin_argument, add_store_argument
from lsbench.errors import InputError

__all__ = ["register"]


def register(subparsers: Any) -> None:
    parser = subparsers.add_parser(
        "publish", help="write leaderboard files for every suite in the store",
        description="Write OUT/<suite>/README.md, CLAIMS.md, results.csv, results.json, "
        "index.html and PNG figures, the suite.json that made the results and the "
        "checkpoints of its learned rows (so that `lsbench reproduce OUT/<suite>` re-runs "
        "it). Each suite's folder is written into a temporary folder and swapped in whole. "
        "Publishing the same store twice gives byte-identical files.")
    add_store_argument(parser)
    parser.add_argument("-o", "--out", type=Path, default=Path("leaderboards"), metavar="DIR",
                        help="output folder")
    parser.add_argument("-s", "--suite", dest="suites", action="append", metavar="NAME",
                        help="only this suite (repeatable)")
    parser.add_argument("--contributed", type=Path, metavar="DIR",
                        help="also verify every contributed results file under DIR "
                        "(DIR/<who>/<name>.json, as `lsbench import` does) and publish the "
                        "community board to OUT/community/; a file that fails stops the "
                        "publish before anything is written")
    parser.add_argument("--suite-file", dest="suite_files", action="append", type=Path,
                        metavar="FILE", help="the suite file a suite of the store was run "
                        "from, written as OUT/<suite>/suite.json (repeatable; a shipped suite "
                        "needs none)")
    parser.add_argument("--checkpoints", type=Path, metavar="DIR",
                        help="the folder `lsbench run --reuse-checkpoints DIR` kept the fitted "
                        "models in: each learned row's checkpoint is published from it "
                        "[default: where the records say they were loaded from, else the "
                        "board's previous checkpoints/]")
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


def _suite_files(args: argparse.Namespace, published: list[str]) -> dict[str, Any]:
    """The suites of ``--suite-file``, by name; each must be a suite being published."""
    from lsbench.suites import load_suite

    suites: dict[str, Any] = {}
    for path in args.suite_files or []:
        suite = load_suite(path)
        if suite.name not in published:
            raise InputError(f"--suite-file {path} is suite {suite.name!r}, which this publish "
                             f"does not write ({', '.join(published)})",
                             argument="--suite-file", value=str(path))
        suites[suite.name] = suite
    return suites


def _say(message: str) -> None:
    from lsbench.render import terminal_escape

    print(terminal_escape(f"lsbench publish: note: {message}"), file=sys.stderr)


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
        suite_files = _suite_files(args, args.suites or available)
        written = publish(store, args.out, registry=get_registry(args.plugins),
                          suites=args.suites, contributed=args.contributed,
                          suite_files=suite_files, checkpoints=args.checkpoints, say=_say)
    for file in written:
        print(file)
    return 0
