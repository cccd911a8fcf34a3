"""``lsbench compare A B``: two stores, or two suites of one store, side by side."""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import TYPE_CHECKING, Any

from lsbench.cli.options import add_format_argument, add_store_argument, emit
from lsbench.errors import InputError

if TYPE_CHECKING:
    from lsbench.render import Table
    from lsbench.report.compare import Comparison

__all__ = ["register"]


def register(subparsers: Any) -> None:
    parser = subparsers.add_parser(
        "compare", help="compare two runs: two stores, or two suites of one store",
        description="Per approximator and metric: the value in A, in B, B / A, and whether "
        "the difference is significant (Wilcoxon signed-rank test on the paired per-case "
        "values, where the records carry them). A and B are results stores (files), or, "
        "when they are not files, two suites of --store.")
    parser.add_argument("a", metavar="A", help="the baseline: a store file or a suite name")
    parser.add_argument("b", metavar="B", help="the new run: a store file or a suite name")
    add_store_argument(parser)
    parser.add_argument("--suite", metavar="NAME", help="with two stores: only this suite")
    parser.add_argument("--task", metavar="NAME", help="only this task")
    parser.add_argument("--approximator", metavar="NAME", help="only this approximator")
    parser.add_argument("--all-metrics", action="store_true",
                        help="compare every stored metric, not only the board's columns")
    parser.add_argument("--alpha", type=float, default=0.05,
                        help="significance level of the paired test")
    add_format_argument(parser)
    parser.set_defaults(handler=handle)


# The verdict as the table prints it: short enough for one line at 80 columns (JSON and
# CSV keep the verdict as compare_records words it).
SHORT_VERDICT = {"no significant difference": "not significant"}


def _table(rows: list[Comparison], a: str, b: str) -> Table:
    from lsbench.render import Field, Table
    from lsbench.report.format import format_value

    tasks = sorted({r.task for r in rows})
    # One task: named in the title, so that its column does not cost the verdict a line.
    one_task = len(tasks) == 1
    title = f"A = {a}, B = {b}" + (f"; task {tasks[0]}" if one_task else "")
    fields = [] if one_task else [Field("task", "task")]
    table = Table(title=title, fields=[
        *fields, Field("approximator", "approximator"),
        Field("metric", "metric"), Field("a", "A", True), Field("b", "B", True),
        # At 80 columns the count of pairs goes first, then B / A (A and B are shown):
        # p is what the verdict rests on, so it stays.
        Field("ratio", "B / A", True, 2), Field("p_value", "p", True),
        Field("pairs", "pairs", True, 3), Field("verdict", "verdict")])
    for r in rows:
        cells = [r.approximator, r.metric, format_value(r.a), format_value(r.b),
                 format_value(r.ratio), format_value(r.p_value), str(r.pairs),
                 SHORT_VERDICT.get(r.verdict, r.verdict)]
        table.add([*([] if one_task else [r.task]), *cells],
                  {"task": r.task, "approximator": r.approximator, "metric": r.metric,
                   "better": r.better, "a": r.a, "b": r.b, "ratio": r.ratio,
                   "p_value": r.p_value, "pairs": r.pairs, "verdict": r.verdict})
    return table


def handle(args: argparse.Namespace) -> int:
    from lsbench.api import load_records
    from lsbench.plugins import get_registry
    from lsbench.report.compare import compare_records

    if not 0.0 < args.alpha < 1.0:
        raise InputError(f"--alpha must be between 0 and 1, got {args.alpha}",
                         argument="--alpha", value=args.alpha)
    a_file, b_file = Path(args.a).is_file(), Path(args.b).is_file()
    if a_file != b_file:
        missing = args.b if a_file else args.a
        raise InputError(f"{missing!r} is not a store file, and the other is: compare two "
                         "stores or two suites", argument="A B", value=missing)
    if a_file:
        a = load_records(args.a, suite=args.suite, task=args.task)
        b = load_records(args.b, suite=args.suite, task=args.task)
        with_suite = True
    else:
        a = load_records(args.store, suite=args.a, task=args.task)
        b = load_records(args.store, suite=args.b, task=args.task)
        with_suite = False
    for name, records in ((args.a, a), (args.b, b)):
        if not records:
            raise InputError(f"no results for {name!r}", argument="A B", value=name)
    rows = compare_records(a, b, get_registry().metric_declarations(), with_suite=with_suite,
                           alpha=args.alpha, all_metrics=args.all_metrics)
    if args.approximator is not None:
        rows = [r for r in rows if r.approximator == args.approximator]
    emit([_table(rows, args.a, args.b)], args)
    return 0
