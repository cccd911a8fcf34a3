"""Arguments shared by several commands: ``--plugin PATH`` and ``--option KEY=VALUE``."""

from __future__ import annotations

import argparse
import json
from collections.abc import Iterable
from typing import Any

from lsbench.errors import InputError

__all__ = ["add_option_argument", "add_plugin_argument", "parse_options"]


def add_plugin_argument(parser: argparse.ArgumentParser) -> None:
    """Add ``--plugin PATH`` (repeatable; stored as ``args.plugins``) to a CLI parser."""
    parser.add_argument(
        "--plugin", dest="plugins", action="append", default=[], metavar="PATH",
        help="load a local .py file as a plugin (repeatable)",
    )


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
