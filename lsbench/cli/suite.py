"""``lsbench suite show NAME`` and ``lsbench suite schema``: the suite format, from the source."""

from __future__ import annotations

import argparse
import json
from typing import TYPE_CHECKING, Any

from lsbench.cli.options import add_plugin_argument

if TYPE_CHECKING:
    from lsbench.plugins import Registry
    from lsbench.suites import ApproximatorSpec, Suite

__all__ = ["register"]


def _in_force(suite: Suite, spec: ApproximatorSpec, registry: Registry) -> dict[str, Any]:
    """The options ``spec`` runs with in ``suite``: its own, the suite's budget (preset,
    epochs, device) where it sets none, and the approximator's defaults and training
    budget for the rest (:func:`lsbench.report.configuration.in_force`), the seed aside
    (the configuration's ``train_size`` is its own key). An approximator the registry does
    not know keeps its own options and the budget's."""
    from lsbench.execution.plan import effective_options
    from lsbench.report.configuration import in_force

    if spec.name not in registry:
        budget = {"budget": suite.budget.preset, "epochs": suite.budget.epochs,
                  "device": suite.budget.device}
        return {**{k: v for k, v in budget.items() if v is not None}, **spec.options}
    cls = registry.get(spec.name)
    return in_force(cls, effective_options(cls, spec, suite, suite.seeds[0]))


def show(args: argparse.Namespace) -> int:
    from lsbench.plugins import get_registry
    from lsbench.suites import load_suite, shipped_suite_text

    suite = load_suite(args.name)  # validates, and says which suites ship
    if args.expanded:
        registry = get_registry(args.plugins)
        data = suite.model_dump(mode="json", exclude_none=True)
        data["approximators"] = [
            c.model_dump(mode="json", exclude_none=True)
            | {"options": _in_force(suite, c, registry)} for c in suite.configurations()]
        print(json.dumps(data, indent=2))
    else:
        print(shipped_suite_text(args.name) or json.dumps(
            suite.model_dump(mode="json", exclude_none=True), indent=2), end="")
    return 0


def schema(args: argparse.Namespace) -> int:
    from lsbench.suites import Suite
    from lsbench.suites.reference import suite_reference

    print(json.dumps(Suite.model_json_schema(), indent=2) if args.json else suite_reference(),
          end="" if not args.json else "\n")
    return 0


def register(subparsers: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    from lsbench.cli.options import shipped_suites_text

    parser = subparsers.add_parser(
        "suite", help="show a shipped suite or the suite format",
        description="Show a shipped suite (or a suite file) and the suite file format.")
    commands = parser.add_subparsers(dest="suite_command", required=True, metavar="ACTION",
                                     help="show a suite, or print the suite format")
    show_parser = commands.add_parser("show", help="print a shipped suite or a suite file")
    show_parser.add_argument("name", help=f"a shipped suite ({shipped_suites_text()}) or a "
                             "suite JSON file")
    show_parser.add_argument("--expanded", action="store_true",
                             help="print every configuration (grids expanded, labels set) "
                             "with the options it runs with: its own, the suite's budget "
                             "and the approximator's defaults and training budget applied")
    add_plugin_argument(show_parser)
    show_parser.set_defaults(handler=show)
    schema_parser = commands.add_parser("schema", help="print the suite format")
    schema_parser.add_argument("--json", action="store_true",
                               help="the JSON Schema instead of the Markdown reference")
    schema_parser.set_defaults(handler=schema)
