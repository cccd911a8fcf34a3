"""``lsbench compare A B``: two stores, or two suites of one store, side by side; or two
configurations of one store (``--a LABEL --b LABEL``)."""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import TYPE_CHECKING, Any

from lsbench.cli.options import (
    add_format_argument,
    add_plugin_argument,
    add_store_argument,
    emit,
)
from lsbench.errors import InputError

if TYPE_CHECKING:
    from lsbench.render import Table
    from lsbench.report.compare import Comparison

__all__ = ["register"]


def register(subparsers: Any) -> None:
    parser = subparsers.add_parser(
        "compare", help="compare two runs: two stores, or two suites of one store",
        description="Per approximator and metric: the value in A, in B, B / A, and a "
        "verdict from the test that fits the metric, on the paired per-case values where "
        "the records carry them: Wilcoxon signed-rank for means (McNemar's exact test for "
        "0/1 outcomes), a paired bootstrap for quantiles, and for a maximum or minimum the "
        "two extremes of the same cases, compared exactly (no p-value). Better is the "
        "direction the task declares; a metric without one (a bias) differs or not. A "
        "and B are results stores (files), or, when they are not files, two suites of "
        "--store. With --a LABEL --b LABEL, two "
        "configurations of one store (A, else --store) are compared instead. Each "
        "configuration of a sweep is a row of its own, named by its label.")
    parser.add_argument("a", metavar="A", nargs="?",
                        help="the baseline: a store file or a suite name")
    parser.add_argument("b", metavar="B", nargs="?",
                        help="the new run: a store file or a suite name")
    parser.add_argument("--a", dest="a_label", metavar="LABEL",
                        help="the baseline configuration (its label) in one store")
    parser.add_argument("--b", dest="b_label", metavar="LABEL",
                        help="the configuration compared with --a, in the same store")
    add_store_argument(parser)
    parser.add_argument("-s", "--suite", metavar="NAME",
                        help="with two stores: only this suite")
    parser.add_argument("-t", "--task", metavar="NAME", help="only this task")
    parser.add_argument("--approximator", metavar="NAME",
                        help="only this approximator (every configuration of it) or this "
                        "configuration label, e.g. 'chebyshev[degree=8]' (no -a here: --a "
                        "and --b name the two configurations)")
    parser.add_argument("--all-metrics", action="store_true",
                        help="compare every stored metric, not only the board's columns")
    parser.add_argument("--alpha", type=float, default=0.05,
                        help="significance level of the paired test")
    add_format_argument(parser)
    add_plugin_argument(parser)
    parser.set_defaults(handler=handle)


# The verdict as the table prints it: short enough for one line at 80 columns (JSON and
# CSV keep the verdict as compare_records words it).
SHORT_VERDICT = {"no significant difference": "not significant"}


def _table(rows: list[Comparison], a: str, b: str, *, configurations: bool = False) -> Table:
    from lsbench.render import Field, Table
    from lsbench.report.format import format_value

    tasks = sorted({r.task for r in rows})
    # One task: named in the title, so that its column does not cost the verdict a line.
    one_task = len(tasks) == 1
    title = f"A = {a}, B = {b}" + (f"; task {tasks[0]}" if one_task else "")
    fields = [] if one_task else [Field("task", "task")]
    # Two configurations of one store: the title names both, so no row repeats them.
    if not configurations:
        fields.append(Field("approximator", "approximator"))
    table = Table(title=title, fields=[
        *fields,
        Field("metric", "metric"), Field("a", "A", True), Field("b", "B", True),
        # At 80 columns the count of pairs goes first, then B / A (A and B are shown):
        # p is what the verdict rests on, so it stays.
        Field("ratio", "B / A", True, 2), Field("p_value", "p", True),
        Field("pairs", "pairs", True, 3), Field("verdict", "verdict")])
    for r in rows:
        cells = [*([] if configurations else [r.label or r.approximator]), r.metric,
                 format_value(r.a), format_value(r.b),
                 format_value(r.ratio), format_value(r.p_value), str(r.pairs),
                 SHORT_VERDICT.get(r.verdict, r.verdict)]
        table.add([*([] if one_task else [r.task]), *cells],
                  {"task": r.task, "approximator": r.approximator, "metric": r.metric,
                   "better": r.better, "a": r.a, "b": r.b, "ratio": r.ratio,
                   "p_value": r.p_value, "pairs": r.pairs, "verdict": r.verdict,
                   "label": r.label or r.approximator, "test": r.test})
    tests = sorted({r.test for r in rows if r.test})
    table.note = " ".join(x for x in (table.note, "Tests: " + "; ".join(tests) + "."
                                      if tests else "") if x)
    return table


def _configurations_table(a: list[Any], b: list[Any], a_name: str, b_name: str,
                          registry: Any, pairs: list[tuple[str, str]] | None = None) -> Table:
    """The options in force of each configuration compared (its training budget applied),
    in A and in B: what the verdicts compare. ``pairs`` (A's label, B's label) for two
    configurations of one store; else every label of A or B, matched by label."""
    from lsbench.render import Field, Table
    from lsbench.report.configuration import (
        DERIVED_MARK,
        DERIVED_NOTE,
        describe,
        option_info,
        record_configurations,
        record_derived,
    )

    info = option_info(registry)
    in_a, in_b = record_configurations(a, info), record_configurations(b, info)
    # Records made before they kept the options in force: derived from today's budgets.
    derived_a, derived_b = record_derived(a, info), record_derived(b, info)
    table = Table(title=f"options in force: A = {a_name}, B = {b_name}", fields=[
        Field("approximator", "approximator"), Field("a", "A"), Field("b", "B")],
        note="The options each configuration ran with, its training budget applied "
             "(epochs, batch size, patience, grid stride, L-BFGS steps); the seed aside.")
    for label_a, label_b in pairs or [(x, x) for x in sorted(set(in_a) | set(in_b))]:
        options_a = in_a[label_a][0] if label_a in in_a else None
        options_b = in_b[label_b][0] if label_b in in_b else None
        name = label_a if label_a == label_b else f"{label_a} vs {label_b}"
        mark_a = DERIVED_MARK if label_a in derived_a else ""
        mark_b = DERIVED_MARK if label_b in derived_b else ""
        shown_b = ("same as A" if options_b is not None and options_b == options_a
                   and mark_a == mark_b
                   else "–" if options_b is None else describe(options_b) + mark_b)
        table.add([name, "–" if options_a is None else describe(options_a) + mark_a,
                   shown_b], {"label": name, "a": options_a, "b": options_b})
    if derived_a or derived_b:
        table.note = f"{table.note} {DERIVED_NOTE}"
    return table


def handle(args: argparse.Namespace) -> int:
    from lsbench.api import load_records
    from lsbench.plugins import get_registry
    from lsbench.report.compare import compare_records

    if not 0.0 < args.alpha < 1.0:
        raise InputError(f"--alpha must be between 0 and 1, got {args.alpha}",
                         argument="--alpha", value=args.alpha)
    if args.a_label is not None or args.b_label is not None:
        return _configurations(args)
    if args.a is None or args.b is None:
        raise InputError("compare needs A and B (two stores or two suites), or --a LABEL "
                         "--b LABEL (two configurations of one store)", argument="A B",
                         value=args.a)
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
    if args.approximator is not None:
        a, b = (_only(records, args.approximator, "--approximator", a + b) for records in (a, b))
    registry = get_registry(args.plugins)
    rows = compare_records(a, b, registry.metric_declarations(),
                           with_suite=with_suite,
                           alpha=args.alpha, all_metrics=args.all_metrics)
    emit(_with_configurations(args, [_table(rows, args.a, args.b)],
                              _configurations_table(a, b, args.a, args.b, registry)), args)
    return 0


def _with_configurations(args: argparse.Namespace, tables: list[Table],
                         configurations: Table) -> list[Table]:
    """``tables``, then (on a terminal and in Markdown) the options in force of A and B;
    JSON and CSV keep the comparison's rows alone, one record shape."""
    from lsbench.cli.options import output_format

    return [*tables, configurations] if output_format(args) in ("table", "md") else tables


def _only(records: list[Any], chosen: str, option: str, known: list[Any]) -> list[Any]:
    """The records of the configuration labelled ``chosen``, or of every configuration of
    the approximator ``chosen``; an unknown one is an InputError listing the labels of
    ``known``."""
    picked = [r for r in records if chosen in (r.cell.row_name, r.cell.approximator)]
    if not any(chosen in (r.cell.row_name, r.cell.approximator) for r in known):
        labels = sorted({r.cell.row_name for r in known})
        raise InputError(f"{option} {chosen!r}: no such configuration in the results (their "
                         f"labels: {', '.join(labels)})", argument=option, value=chosen)
    return picked


def _configurations(args: argparse.Namespace) -> int:
    """``--a LABEL --b LABEL``: two configurations of one store, case by case."""
    from lsbench.api import load_records
    from lsbench.plugins import get_registry
    from lsbench.report.compare import compare_records

    if args.a_label is None or args.b_label is None:
        given = "--a" if args.a_label is not None else "--b"
        raise InputError(f"{given} needs {'--b' if given == '--a' else '--a'}: two "
                         "configurations of one store", argument=given,
                         value=args.a_label or args.b_label)
    if args.b is not None:
        raise InputError(f"with --a and --b, give one store (A, or --store), not also "
                         f"{args.b!r}", argument="B", value=args.b)
    store = args.a if args.a is not None else args.store
    records = load_records(store, suite=args.suite, task=args.task)
    a = _only(records, args.a_label, "--a", records)
    b = _only(records, args.b_label, "--b", records)
    for option, chosen, picked in (("--a", args.a_label, a), ("--b", args.b_label, b)):
        labels = sorted({r.cell.row_name for r in picked})
        if len(labels) > 1:
            raise InputError(f"{option} {chosen!r} names {len(labels)} configurations "
                             f"({', '.join(labels)}): give one label", argument=option,
                             value=chosen)
    row = f"{args.a_label} vs {args.b_label}"
    registry = get_registry(args.plugins)
    rows = compare_records(a, b, registry.metric_declarations(), row=row,
                           alpha=args.alpha, all_metrics=args.all_metrics)
    emit(_with_configurations(
        args, [_table(rows, args.a_label, args.b_label, configurations=True)],
        _configurations_table(a, b, args.a_label, args.b_label, registry,
                              pairs=[(args.a_label, args.b_label)])), args)
    return 0
