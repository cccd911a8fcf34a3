"""Arguments shared by several commands, so one thing has one flag everywhere.

``--plugin PATH``, ``--option KEY=VALUE``, ``--store PATH``, ``--quiet`` and
``--format table|md|csv|json`` (with ``--json`` as its alias), plus :func:`emit`, which
writes tables in the chosen format (Markdown by default when stdout is not a terminal).
"""

from __future__ import annotations

import argparse
import json
import shutil
import sys
from collections.abc import Iterable, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

from lsbench.errors import InputError
from lsbench.render import FORMATS

if TYPE_CHECKING:
    from lsbench.render import Table

__all__ = [
    "DefaultsHelpFormatter",
    "add_checkpoint_arguments",
    "add_format_argument",
    "add_option_argument",
    "add_plugin_argument",
    "add_quiet_argument",
    "add_store_argument",
    "emit",
    "output_format",
    "parse_options",
    "parse_scoped_options",
    "terminal_width",
]


class DefaultsHelpFormatter(argparse.HelpFormatter):
    """Every option's default shown one way, ``[default: X]``, when it has a real one."""

    def _get_help_string(self, action: argparse.Action) -> str | None:
        text = action.help or ""
        default = action.default
        if (default in (None, False, [], argparse.SUPPRESS) or "[default" in text
                or not action.option_strings):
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


def add_format_argument(parser: argparse.ArgumentParser) -> None:
    """Add ``--format table|md|csv|json`` and its alias ``--json`` (stored as ``args.format``).

    Left unset, :func:`output_format` picks ``table`` on a terminal and ``md`` otherwise.
    """
    parser.add_argument("--format", choices=FORMATS, default=None,
                        help="output format [default: table on a terminal, md otherwise]")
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
    """Add ``--checkpoint DIR`` and ``--seed N``: a learned approximator's trained state,
    the folder ``lsbench fit --out DIR`` wrote or a checkpoint's own folder
    (:func:`lsbench.execution.fitting.checkpoint_leaf` resolves them)."""
    parser.add_argument("--checkpoint", type=Path, metavar="DIR",
                        help="a learned approximator's trained state: the folder `lsbench "
                        "fit NAME --out DIR` wrote (DIR/NAME/seed-<seed>/ is loaded) or "
                        "the checkpoint's own folder")
    parser.add_argument("--seed", type=int, default=None, metavar="N",
                        help="with --checkpoint, the seed-N checkpoint of the folder "
                        "`lsbench fit --seed N --out DIR` wrote [default: 0]")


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
