"""Arguments shared by several commands, so one thing has one flag everywhere.

``--plugin PATH``, ``--option KEY=VALUE``, ``--store PATH``, ``--quiet``,
``--format table|md|csv|json`` (with ``--json`` as its alias), the approximator as a
positional NAME or ``-a/--approximator NAME`` (a name or a configuration label) and
``--checkpoint DIR --checkpoint-seed N``, plus :func:`emit`, which writes tables in the
chosen format (Markdown by default when stdout is not a terminal). A renamed option's
old spelling is a :class:`DeprecatedAlias`: it still works, and says what replaces it.
"""

from __future__ import annotations

import argparse
import json
import shutil
import sys
from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

from lsbench.errors import InputError
from lsbench.render import FORMATS

if TYPE_CHECKING:
    from lsbench.render import Table

__all__ = [
    "DefaultsHelpFormatter",
    "DeprecatedAlias",
    "add_approximator_argument",
    "add_checkpoint_arguments",
    "add_format_argument",
    "add_option_argument",
    "add_plugin_argument",
    "add_quiet_argument",
    "add_store_argument",
    "approximator_label",
    "check_label_options",
    "emit",
    "output_format",
    "parse_options",
    "parse_scoped_options",
    "selected_approximator",
    "shipped_suites_text",
    "terminal_width",
]


class DefaultsHelpFormatter(argparse.HelpFormatter):
    """Every option's default shown one way, ``[default: X]``, when it has a real one."""

    def _get_help_string(self, action: argparse.Action) -> str | None:
        text = action.help or ""
        default = action.default
        # No default to show: none, a flag's False, an empty list, or suppressed. Tested by
        # identity, not ==, since 0 == False: a default of 0 (or 0.0) is shown like any other.
        unset = (default is None or default is False or default is argparse.SUPPRESS
                 or (isinstance(default, list | tuple) and not default))
        if unset or "[default" in text or not action.option_strings:
            return text
        return f"{text} [default: {default}]"


def add_store_argument(parser: argparse.ArgumentParser) -> None:
    """Add ``--store PATH`` (the results store) to a CLI parser."""
    parser.add_argument("--store", metavar="PATH",
                        help="results store [default: $LSBENCH_STORE, else results.sqlite in "
                             "the user data directory]")


def add_quiet_argument(parser: argparse.ArgumentParser) -> None:
    """Add ``--quiet`` (no progress bar) to a CLI parser."""
    parser.add_argument("--quiet", action="store_true", help="no progress bar")


class DeprecatedAlias(argparse.Action):
    """An old spelling of a renamed option: it sets the new option's value and says, in
    one line on stderr, which option replaces it (hidden from ``--help``)."""

    def __init__(self, option_strings: Sequence[str], dest: str, *, new: str,
                 **kwargs: Any) -> None:
        self.new = new
        kwargs.setdefault("help", argparse.SUPPRESS)
        super().__init__(option_strings, dest, **kwargs)

    def __call__(self, parser: argparse.ArgumentParser, namespace: argparse.Namespace,
                 values: Any, option_string: str | None = None) -> None:
        print(f"{parser.prog}: warning: {option_string} is deprecated here: use {self.new} "
              "(the same value)", file=sys.stderr)
        setattr(namespace, self.dest, values)


def shipped_suites_text() -> str:
    """``quick, paper, data-efficiency``... : the shipped suites, for help text that
    stays true as suites are added (:func:`lsbench.suites.shipped_suites`)."""
    from lsbench.suites import shipped_suites

    return ", ".join(shipped_suites())


def add_format_argument(parser: argparse.ArgumentParser, *,
                        default: str = "table on a terminal, md otherwise") -> None:
    """Add ``--format table|md|csv|json`` and its alias ``--json`` (stored as ``args.format``).

    Left unset, :func:`output_format` picks ``table`` on a terminal and ``md`` otherwise
    (a command with a text summary of its own says so in ``default``).
    """
    parser.add_argument("--format", choices=FORMATS, default=None,
                        help=f"output format [default: {default}]")
    parser.add_argument("--json", dest="format", action="store_const", const="json",
                        help="the same as --format json")


def output_format(args: argparse.Namespace) -> str:
    """The format asked for, else ``table`` when stdout is a terminal, else ``md``."""
    chosen = getattr(args, "format", None)
    if chosen is not None:
        return str(chosen)
    return "table" if sys.stdout.isatty() else "md"


def terminal_width() -> int:
    """The terminal's width (``$COLUMNS`` first), 80 when unknown."""
    return max(20, shutil.get_terminal_size((80, 24)).columns)


def emit(tables: Sequence[Table], args: argparse.Namespace) -> None:
    """Write ``tables`` to stdout in the format of ``args`` (see :func:`output_format`)."""
    from lsbench.render import render_tables

    sys.stdout.write(render_tables(tables, output_format(args), width=terminal_width()))


def add_plugin_argument(parser: argparse.ArgumentParser) -> None:
    """Add ``--plugin PATH`` (repeatable; stored as ``args.plugins``) to a CLI parser."""
    parser.add_argument(
        "--plugin", dest="plugins", action="append", default=[], metavar="PATH",
        help="load a local .py file as a plugin (repeatable)",
    )


def add_checkpoint_arguments(parser: argparse.ArgumentParser) -> None:
    """Add ``--checkpoint DIR`` and ``--checkpoint-seed N`` (``args.checkpoint_seed``): a
    learned approximator's trained state, the folder ``lsbench fit --out DIR`` wrote or a
    checkpoint's own folder (:func:`lsbench.execution.fitting.checkpoint_leaf` resolves
    them). ``--seed``, its old name, still works and says so on stderr: it is ``run``'s
    seed filter and ``fit``'s old data seed, three meanings for one flag."""
    parser.add_argument("--checkpoint", type=Path, metavar="DIR",
                        help="a learned approximator's trained state: the folder `lsbench "
                        "fit NAME --out DIR` wrote (DIR/NAME/seed-<seed>/ is loaded) or "
                        "the checkpoint's own folder")
    parser.add_argument("--checkpoint-seed", dest="checkpoint_seed", type=int, default=None,
                        metavar="N",
                        help="with --checkpoint, the seed-N checkpoint of the folder "
                        "`lsbench fit --data-seed N --out DIR` wrote [default: 0]")
    parser.add_argument("--seed", dest="checkpoint_seed", type=int, metavar="N",
                        action=DeprecatedAlias, new="--checkpoint-seed")


def add_approximator_argument(parser: argparse.ArgumentParser, *,
                              required: bool = True, what: str = "the approximator") -> None:
    """Add the approximator as a positional ``NAME`` and as ``-a/--approximator NAME``
    (either form; :func:`selected_approximator` reads them). NAME is a registry name or
    a configuration label, ``chebyshev[degree=8]`` (:func:`lsbench.suites.parse_label`)."""
    suffix = "" if required else " [default: none]"
    parser.add_argument("name", nargs="?", metavar="NAME",
                        help=f"{what}: a registry name or a configuration label such as "
                        f"'chebyshev[degree=8]' (or give it as -a NAME){suffix}")
    parser.add_argument("-a", "--approximator", dest="approximator_flag", metavar="NAME",
                        help="the same as the positional NAME")


def selected_approximator(args: argparse.Namespace, *, required: bool = True) -> str | None:
    """The NAME of :func:`add_approximator_argument`, given either way; both forms
    naming different approximators, or neither when ``required``, is an
    :class:`InputError` (exit 2)."""
    positional, flag = getattr(args, "name", None), getattr(args, "approximator_flag", None)
    if positional is not None and flag is not None and positional != flag:
        raise InputError(f"NAME {positional!r} and --approximator {flag!r} name two "
                         "approximators: give one", argument="--approximator", value=flag)
    chosen = positional if positional is not None else flag
    if chosen is None and required:
        raise InputError("no approximator: give NAME or -a/--approximator NAME",
                         argument="NAME", value=None)
    return chosen


def approximator_label(label: str, options: Mapping[str, Any] | None = None
                       ) -> tuple[str, dict[str, Any], str]:
    """``(name, options, label)`` of an approximator given as a name or a configuration
    label: ``chebyshev[degree=8]`` -> ``("chebyshev", {"degree": 8, **options},
    "chebyshev[degree=8]")``. The label is written as a suite writes it (options in
    key order), so that it names the checkpoint folder ``run`` uses for that row;
    ``options`` (``--option``) override the label's."""
    from lsbench.suites import ApproximatorSpec, override_label, parse_label

    name, given = parse_label(label)
    canonical = override_label(ApproximatorSpec(name=name), given) if given else name
    return name, {**given, **(options or {})}, canonical


def check_label_options(approximator: Any, given: Mapping[str, Any], label: str) -> None:
    """Refuse a checkpoint whose options differ from those its label ``label`` names
    (``given``): a checkpoint holds the options it was trained with, and the label must
    not call another configuration by its name."""
    if not given:
        return
    actual = approximator.options.model_dump(mode="json")
    for key, value in given.items():
        if key not in actual:
            raise InputError(f"approximator {label!r}: {approximator.name} has no option "
                             f"{key!r} (its options: {', '.join(sorted(actual))})",
                             argument="NAME", value=label)
        if actual[key] != value:
            raise InputError(f"--checkpoint holds {approximator.name} with {key}="
                             f"{json.dumps(actual[key])}, not the {json.dumps(value)} that "
                             f"{label!r} names", argument="--checkpoint", value=label)


def add_option_argument(parser: argparse.ArgumentParser) -> None:
    """Add ``--option KEY=VALUE`` (repeatable; stored as ``args.options``) to a CLI parser."""
    parser.add_argument(
        "--option", dest="options", action="append", default=[], metavar="KEY=VALUE",
        help="an approximator option; VALUE is read as JSON when it parses (repeatable)",
    )


def parse_options(pairs: Iterable[str]) -> dict[str, Any]:
    """``["degree=16", "tol=1e-8", "budget=test"]`` -> ``{"degree": 16, ...}``.

    Values are JSON when they parse as JSON, else strings.
    """
    options: dict[str, Any] = {}
    for pair in pairs:
        key, sep, raw = pair.partition("=")
        if not sep or not key.strip():
            raise InputError(
                f"--option {pair!r} is not KEY=VALUE", argument="--option", value=pair
            )
        try:
            value: Any = json.loads(raw)
        except json.JSONDecodeError:
            value = raw
        options[key.strip()] = value
    return options


def parse_scoped_options(pairs: Iterable[str]) -> dict[str, dict[str, Any]]:
    """``["chebyshev.degree=16"]`` -> ``{"chebyshev": {"degree": 16}}`` (``lsbench run``).

    The scope before the last ``.`` of the key is an approximator name or label (labels
    such as ``chebyshev[degree=8]`` may contain ``=``, so the key is split at the first
    ``=`` after the closing bracket).
    """
    scoped: dict[str, dict[str, Any]] = {}
    for pair in pairs:
        bracket = pair.rfind("]")
        equals = pair.find("=", bracket + 1)
        key, raw = (pair[:equals], pair[equals + 1:]) if equals > 0 else (pair, "")
        scope, dot, option = key.rpartition(".")
        if equals < 0 or not dot or not scope.strip() or not option.strip():
            raise InputError(f"--option {pair!r} is not NAME.KEY=VALUE", argument="--option",
                             value=pair)
        scoped.setdefault(scope.strip(), {}).update(parse_options([f"{option}={raw}"]))
    return scoped
