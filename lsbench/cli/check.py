"""``lsbench check NAME``: run the conformance kit; exit 0 only when every check passes."""

from __future__ import annotations

import argparse
import json
from dataclasses import asdict
from typing import Any

from lsbench.cli.options import (
    add_approximator_argument,
    add_format_argument,
    add_option_argument,
    add_plugin_argument,
    approximator_label,
    emit,
    output_format,
    parse_options,
    selected_approximator,
)
from lsbench.errors import InputError

__all__ = ["register"]


def _results(args: argparse.Namespace) -> tuple[str, list[Any]]:
    from lsbench.errors import plugin_call
    from lsbench.plugins import get_registry
    from lsbench.testing import check_approximator, check_split, check_task, instance_for_tests

    if args.what != "approximator" and args.approximator_flag is not None:
        raise InputError(f"--approximator names an approximator; with --{args.what} give "
                         f"the {args.what} as NAME", argument="--approximator",
                         value=args.approximator_flag)
    args.name = selected_approximator(args)
    registry = get_registry(args.plugins)
    options = parse_options(args.options)
    if args.what == "task":
        return args.name, check_task(registry.component("task", args.name),
                                      registry=registry, options=options)
    if args.what == "split":
        return args.name, check_split(args.name, registry.component("split", args.name))
    name, options, _ = approximator_label(args.name, options)
    if options:
        template = registry.create(name, **options)
    else:
        cls = registry.get(name)
        with plugin_call(name, "for_tests"):
            template = instance_for_tests(cls)
    return template.name, check_approximator(template)


def run(args: argparse.Namespace) -> int:
    name, results = _results(args)
    failed = [r for r in results if not r.passed]
    if output_format(args) == "json":
        print(json.dumps([asdict(r) for r in results], indent=2))
    else:
        from lsbench.render import Field, Table

        table = Table(title="", fields=[Field("result", "result"), Field("check", "check"),
                                        Field("error", "error")],
                      note=f"{name}: {len(results) - len(failed)} of {len(results)} "
                      "checks passed")
        for r in results:
            # A multi-line error (torch's state-dict messages) as one readable line:
            # the table would show each newline as an escaped control character.
            error = "; ".join(line.strip() for line in (r.error or "").splitlines()
                               if line.strip())
            table.add(["PASS" if r.passed else "FAIL", r.check, error], asdict(r))
        emit([table], args)
    return 1 if failed else 0


def register(subparsers: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    parser = subparsers.add_parser(
        "check", help="run the conformance kit on one approximator",
        description="Run every applicable check of lsbench.testing on the approximator "
        "NAME (built with its test options unless --option is given). Exit code 0 when "
        "every check passes, 1 when one fails, 2 on bad input, 3 when the plugin fails "
        "outside a check. Plugin code that raises SystemExit (any code) or "
        "KeyboardInterrupt fails the check it runs in (exit 1), or outside a check is a "
        "plugin failure (exit 3); only the user's Ctrl-C stops the kit.",
    )
    add_approximator_argument(parser, what="the approximator (with --task or --split: the "
                              "task or split)")
    kind = parser.add_mutually_exclusive_group()
    kind.add_argument("--task", dest="what", action="store_const", const="task",
                      default="approximator", help="NAME is a task: run the task checks "
                      "(--option sets task options)")
    kind.add_argument("--split", dest="what", action="store_const", const="split",
                      help="NAME is a split: run the split checks")
    add_format_argument(parser)
    add_option_argument(parser)
    add_plugin_argument(parser)
    parser.set_defaults(handler=run)
