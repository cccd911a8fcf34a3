"""``lsbench list``: every registered approximator, its provider, and the plugins that failed."""

from __future__ import annotations

import argparse
import json
from typing import TYPE_CHECKING, Any

from lsbench.cli.options import add_format_argument, add_plugin_argument, emit, output_format

if TYPE_CHECKING:
    from lsbench.plugins import Registry


__all__ = ["register", "rows"]

COLUMNS = ("name", "version", "kind", "tags", "provider", "distribution", "status")


def rows(registry: Registry) -> list[dict[str, Any]]:
    """One object per approximator (``status`` "ok") and per failed plugin ("failed").

    Keys: name, version, kind, tags (list), provider (the plugin), distribution,
    distribution_version, path (local files), status, error. A failed plugin has
    ``name``, ``version`` and ``kind`` null.
    """
    out: list[dict[str, Any]] = []
    for reg in registry:
        p = reg.provider
        out.append({
            "name": reg.name, "version": reg.version, "kind": reg.kind, "tags": list(reg.tags),
            "provider": p.plugin, "distribution": p.distribution,
            "distribution_version": p.distribution_version, "path": p.path,
            "status": "ok", "error": None,
        })
    for failure in registry.failures:
        p = failure.provider
        out.append({
            "name": None, "version": None, "kind": None, "tags": [],
            "provider": p.plugin, "distribution": p.distribution,
            "distribution_version": p.distribution_version, "path": p.path,
            "status": "failed", "error": failure.error,
        })
    return out


def _cell(row: dict[str, Any], column: str) -> str:
    value = row[column]
    if column == "tags":
        return ",".join(value) or "-"
    if column == "distribution" and value is not None and row["distribution_version"]:
        return f"{value} {row['distribution_version']}"
    if column == "distribution" and value is None and row["path"]:
        return row["path"]
    return "-" if value is None else str(value)


def run(args: argparse.Namespace) -> int:
    from lsbench.plugins import get_registry
    from lsbench.report.render import Field, Table

    table = rows(get_registry(args.plugins))
    if output_format(args) == "json":
        print(json.dumps(table, indent=2))
        return 0
    low = {"tags": 3, "distribution": 2, "provider": 1}
    out = Table(title="", fields=[*[Field(c, c, priority=low.get(c, 0)) for c in COLUMNS],
                                  Field("error", "error")])
    for row in table:
        out.add([*[_cell(row, c) for c in COLUMNS], row["error"] or ""], row)
    emit([out], args)
    return 0


def register(subparsers: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    parser = subparsers.add_parser(
        "list", help="list the approximators and their providers",
        description="List every registered approximator (name, version, kind, tags, "
        "provider) and every plugin that failed to load.",
    )
    add_format_argument(parser)
    add_plugin_argument(parser)
    parser.set_defaults(handler=run)
