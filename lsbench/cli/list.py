"""``lsbench list``: every registered approximator, its provider, and the plugins that failed.

``--options NAME`` prints one approximator's options instead (type, default and
description, from its pydantic model); ``--tasks``, ``--splits`` and ``--scenarios``
list the other registered components.
"""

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
    """One object per approximator (``status`` "ok"), per provider of a name that several
    register ("conflict") and per failed plugin ("failed").

    Keys: name, version, kind, tags (list), provider (the plugin), distribution,
    distribution_version, path (local files), status, error. A failed plugin has
    ``name``, ``version`` and ``kind`` null.
    """
    out: list[dict[str, Any]] = []
    for reg in registry:
        p = reg.provider
        out.append({
            "name": reg.cls.name, "version": reg.cls.version, "kind": reg.cls.kind,
            "tags": sorted(reg.cls.tags),
            "provider": p.plugin, "distribution": p.distribution,
            "distribution_version": p.distribution_version, "path": p.path,
            "status": "ok", "error": None,
        })
    for name, clashing in sorted(registry.conflicts.items()):
        for reg in clashing:
            p = reg.provider
            others = "; ".join(o.provider.describe() for o in clashing if o is not reg)
            out.append({
                "name": name, "version": reg.cls.version, "kind": reg.cls.kind,
                "tags": sorted(reg.cls.tags), "provider": p.plugin, "distribution": p.distribution,
                "distribution_version": p.distribution_version, "path": p.path,
                "status": "conflict", "error": f"also registered by {others}",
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


def option_rows(cls: Any) -> list[dict[str, Any]]:
    """One object per option of approximator class ``cls``: name, type, default, description."""
    out = []
    for name, info in cls.Options.model_fields.items():
        annotation = info.annotation
        kind = (annotation.__name__ if isinstance(annotation, type)
                else str(annotation).replace("typing.", ""))
        default = None if info.is_required() else info.get_default(call_default_factory=True)
        out.append({"name": name, "type": kind, "required": info.is_required(),
                    "default": default, "description": info.description or ""})
    return out


def _emit_rows(args: argparse.Namespace, columns: tuple[str, ...],
               table: list[dict[str, Any]]) -> int:
    from lsbench.render import Field, Table

    if output_format(args) == "json":
        print(json.dumps(table, indent=2, default=str))
        return 0
    out = Table(title="", fields=[Field(c, c) for c in columns])
    for row in table:
        out.add([_text(row[c]) for c in columns], row)
    emit([out], args)
    return 0


def _text(value: Any) -> str:
    return value if isinstance(value, str) else json.dumps(value, default=str)


def _options(args: argparse.Namespace) -> int:
    from lsbench.plugins import get_registry

    table = option_rows(get_registry(args.plugins).get(args.options_of))
    for row in table:
        row["default"] = "required" if row["required"] else row["default"]
    return _emit_rows(args, ("name", "type", "default", "description"), table)


def _components(args: argparse.Namespace, kind: str) -> int:
    from lsbench.plugins import get_registry

    registry = get_registry(args.plugins)
    table = [{"name": c.name, "provider": c.provider.describe(), "status": "ok",
              "description": _describe(c.obj)} for c in registry.components[kind].values()]
    table += [{"name": c.name, "provider": c.provider.describe(), "status": "conflict",
               "description": _describe(c.obj)}
              for clashing in registry.component_conflicts[kind].values() for c in clashing]
    table.sort(key=lambda row: (row["name"], row["provider"]))
    # A plugin whose hook raised (or exited) is listed too, after what did register.
    table += [{"name": "-", "provider": f.provider.describe(), "status": "failed",
               "description": f.error} for f in registry.failures]
    return _emit_rows(args, ("name", "status", "provider", "description"), table)


def _describe(obj: Any) -> str:
    text = getattr(obj, "description", "") or (obj.__doc__ or "").strip()
    return str(text).splitlines()[0] if text else ""


def run(args: argparse.Namespace) -> int:
    from lsbench.plugins import get_registry
    from lsbench.render import Field, Table

    if args.options_of is not None:
        return _options(args)
    for kind in ("task", "split", "scenario"):
        if getattr(args, f"{kind}s"):
            return _components(args, kind)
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
    what = parser.add_mutually_exclusive_group()
    what.add_argument("--options", dest="options_of", metavar="NAME",
                      help="print approximator NAME's options: type, default, description")
    for kind in ("tasks", "splits", "scenarios"):
        what.add_argument(f"--{kind}", action="store_true",
                          help=f"list the registered {kind} instead")
    add_plugin_argument(parser)
    parser.set_defaults(handler=run)
