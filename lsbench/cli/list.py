"""``lsbench list``: every registered approximator, its provider, and the plugins that failed.

``--options NAME`` prints one component's options instead: an approximator's or a
task's (type, default and description, from its pydantic model; a learned
approximator's training budget presets after them, from its registered ``budgets``),
a split's size, grid,
version and options, a scenario's kind and description. ``--tasks``, ``--splits`` and
``--scenarios`` list the other registered components, one clean line each.
"""

from __future__ import annotations

import argparse
import inspect
import json
import re
import sys
from typing import TYPE_CHECKING, Any

from lsbench.cli.options import add_format_argument, add_plugin_argument, emit, output_format

if TYPE_CHECKING:
    from lsbench.plugins import Registry
    from lsbench.render import Table


__all__ = ["describe", "option_rows", "preset_rows", "register", "resolve", "rows"]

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
    """One object per option of ``cls`` (an approximator or task class): name, type (with
    its bounds, e.g. ``int``), bounds, required, default, description."""
    from lsbench.approximator import option_fields

    return [{"name": f.name, "type": f.type, "bounds": f.bounds, "required": f.required,
             "default": f.default, "description": f.description}
            for f in option_fields(cls.Options)]


def preset_rows(cls: Any) -> list[dict[str, Any]]:
    """One object per training budget preset of approximator class ``cls`` (``preset``
    and the :class:`~lsbench.learned.budgets.TrainBudget` fields), read from its
    registered ``budgets``; none for an approximator without them."""
    from lsbench.learned.budgets import TrainBudget, budget_rows

    budgets = getattr(cls, "budgets", None)
    if not isinstance(budgets, dict) or not all(
            isinstance(b, TrainBudget) for b in budgets.values()):
        return []
    return budget_rows(budgets)


def _rows_table(columns: tuple[str, ...], table: list[dict[str, Any]], *, title: str = "",
                note: str = "") -> Table:
    from lsbench.render import Field, Table

    out = Table(title=title, fields=[Field(c, c) for c in columns], note=note)
    for row in table:
        out.add([_text(row[c]) for c in columns], row)
    return out


def _emit_tables(args: argparse.Namespace, tables: list[Table]) -> int:
    emit(tables, args)
    return 0


def _emit_rows(args: argparse.Namespace, columns: tuple[str, ...],
               table: list[dict[str, Any]], note: str = "") -> int:
    if output_format(args) == "json":
        print(json.dumps(table, indent=2, default=str))
        return 0
    return _emit_tables(args, [_rows_table(columns, table, note=note)])


def _text(value: Any) -> str:
    return value if isinstance(value, str) else json.dumps(value, default=str)


KINDS = ("approximator", "task", "split", "scenario")


def resolve(registry: Registry, name: str) -> tuple[str, list[str]]:
    """The kind ``name`` is looked up as, and every kind that has it, in the order
    approximator, task, split, scenario. ``KIND:NAME`` (``split:adaptive``) picks one.

    :class:`InputError` lists the known names when no kind has it.
    """
    from lsbench.errors import InputError

    wanted, _, bare = name.rpartition(":")
    if wanted and wanted not in KINDS:
        raise InputError(f"--options {name!r}: {wanted!r} is not one of {', '.join(KINDS)}",
                         argument="--options", value=name)
    found = [kind for kind in KINDS if _has(registry, kind, bare)]
    if wanted:
        if wanted not in found:
            _lookup(registry, wanted, bare)  # raises, listing the known names
        return wanted, found
    if not found:
        known = "; ".join(f"{kind}s: {', '.join(_names(registry, kind)) or 'none'}"
                          for kind in KINDS)
        raise InputError(f"unknown name {bare!r}: no approximator, task, split or scenario "
                         f"has it ({known})", argument="--options", value=name)
    return found[0], found


def _has(registry: Registry, kind: str, name: str) -> bool:
    if kind == "approximator":
        return name in registry or name in registry.conflicts
    return name in registry.components[kind] or name in registry.component_conflicts[kind]


def _names(registry: Registry, kind: str) -> list[str]:
    return registry.names() if kind == "approximator" else registry.component_names(kind)


def _lookup(registry: Registry, kind: str, name: str) -> Any:
    return registry.get(name) if kind == "approximator" else registry.component(kind, name)


def _options(args: argparse.Namespace) -> int:
    from lsbench.plugins import get_registry

    registry = get_registry(args.plugins)
    kind, found = resolve(registry, args.options_of)
    bare = args.options_of.rpartition(":")[2]
    obj = _lookup(registry, kind, bare)
    others = [k for k in found if k != kind]
    note = (f"{bare!r} is also a {' and a '.join(others)} ("
            + ", ".join(f"--options {k}:{bare}" for k in others) + ")" if others else "")
    if others and output_format(args) == "json":
        print(f"lsbench list: note: {note}", file=sys.stderr)
    if kind in ("approximator", "task"):
        table = option_rows(obj)
        presets = preset_rows(obj) if kind == "approximator" else []
        for row in table:
            if row["bounds"] and output_format(args) != "json":
                row["type"] = f"{row['type']} ({row['bounds']})"
            row["default"] = "required" if row["required"] else row["default"]
            if presets and row["name"] == "budget" and output_format(args) == "json":
                row["presets"] = {p["preset"]: {k: v for k, v in p.items() if k != "preset"}
                                  for p in presets}
        head = f"{kind} {bare}: {describe(obj)}" if kind == "task" else ""
        if not presets or output_format(args) == "json":
            return _emit_rows(args, ("name", "type", "default", "description"), table,
                              note="; ".join(t for t in (head, note) if t))
        return _emit_tables(args, [
            _rows_table(("name", "type", "default", "description"), table, note=note),
            _rows_table(tuple(presets[0]), presets, title=f"budget presets of {bare}",
                        note="What each value of option budget trains: the options of the "
                        "same names override these; train_size is the samples lsbench fit "
                        "draws (a suite trains on its train split).")])
    fields = (("size", "n", "version", "options", "description") if kind == "split"
              else ("kind", "description"))
    table = [{"field": f, "value": getattr(obj, f) if f != "options" else dict(obj.options)}
             for f in fields]
    if output_format(args) == "json":
        print(json.dumps({"name": bare, "component": kind,
                          **{row["field"]: row["value"] for row in table}},
                         indent=2, default=str))
        return 0
    return _emit_rows(args, ("field", "value"), table,
                      note="; ".join(t for t in (f"{kind} {bare}", note) if t))


def _components(args: argparse.Namespace, kind: str) -> int:
    from lsbench.plugins import get_registry

    registry = get_registry(args.plugins)
    table = [{"name": c.name, "provider": c.provider.describe(), "status": "ok",
              "description": describe(c.obj)} for c in registry.components[kind].values()]
    table += [{"name": c.name, "provider": c.provider.describe(), "status": "conflict",
               "description": describe(c.obj)}
              for clashing in registry.component_conflicts[kind].values() for c in clashing]
    table.sort(key=lambda row: (row["name"], row["provider"]))
    # A plugin whose hook raised (or exited) is listed too, after what did register.
    table += [{"name": "-", "provider": f.provider.describe(), "status": "failed",
               "description": f.error} for f in registry.failures]
    return _emit_rows(args, ("name", "status", "provider", "description"), table)


# :class:`~a.b.C` -> C, :meth:`f` -> f: the role and the path go, the name stays.
_ROLE = re.compile(r":[a-z]+(?::[a-z]+)?:`~?(?:[\w.]*\.)?([^`]+)`")
_LITERAL = re.compile(r"``([^`]*)``|`([^`]*)`")
_POINTER = re.compile(r"\s*\((?:see )?(?:the )?module docstring\)", re.I)
_SENTENCE_END = re.compile(r"(?<!e\.g)(?<!i\.e)\.(?:\s|$)")


def describe(obj: Any) -> str:
    """One clean line about a task, split or scenario: its ``description`` when set, else
    the first sentence of its docstring, without reStructuredText markup or a pointer to
    a docstring the reader of a terminal cannot see."""
    text = getattr(obj, "description", "")
    if not (isinstance(text, str) and text.strip()):
        text = (inspect.getdoc(obj) or "").split("\n\n")[0]
    text = " ".join(str(text).split())
    text = _LITERAL.sub(lambda m: m.group(1) if m.group(1) is not None else m.group(2),
                        _ROLE.sub(r"\1", text))
    text = _POINTER.sub("", text)
    end = _SENTENCE_END.search(text)
    return text[:end.start()] if end else text.rstrip(".")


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
                      help="print NAME's options: an approximator's or task's fields (type, "
                      "default, description), a split's size, n, version and options, a "
                      "scenario's kind and description; NAME is looked up as an "
                      "approximator, task, split, scenario in that order (KIND:NAME picks "
                      "one, e.g. split:adaptive)")
    for kind in ("tasks", "splits", "scenarios"):
        what.add_argument(f"--{kind}", action="store_true",
                          help=f"list the registered {kind} instead")
    add_plugin_argument(parser)
    parser.set_defaults(handler=run)
