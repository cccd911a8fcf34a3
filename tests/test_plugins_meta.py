"""Every hook has a test and documentation (after datasette's meta-tests)."""

from __future__ import annotations

import ast
import inspect
import re
from pathlib import Path

from lsbench import hookspecs

ROOT = Path(__file__).resolve().parent.parent
DOCS = ROOT / "docs" / "plugins.md"


def hooks() -> dict[str, inspect.Signature]:
    marker = f"{hookspecs.PROJECT_NAME}_spec"
    return {name: inspect.signature(fn)
            for name, fn in inspect.getmembers(hookspecs, inspect.isfunction)
            if hasattr(fn, marker)}


def collected_test_names() -> set[str]:
    names: set[str] = set()
    for path in (ROOT / "tests").glob("test_plugins*.py"):
        names |= {node.name for node in ast.walk(ast.parse(path.read_text()))
                  if isinstance(node, ast.FunctionDef) and node.name.startswith("test_")}
    return names


def undocumented(hook_signatures: dict[str, inspect.Signature], text: str) -> list[str]:
    """Hooks without a ``### `name(params)` `` heading in the docs."""
    return [name for name, sig in hook_signatures.items()
            if f"### `{name}({', '.join(sig.parameters)})`" not in text]


def untested(hook_names: list[str], tests: set[str]) -> list[str]:
    return [name for name in hook_names if not any(t.startswith(f"test_hook_{name}")
                                                   for t in tests)]


def test_there_are_hooks() -> None:
    assert "register_approximators" in hooks()


def test_plugin_hooks_have_tests() -> None:
    tests = collected_test_names()
    assert untested(list(hooks()), tests) == []
    assert untested(["a_hook_nobody_wrote"], tests) == ["a_hook_nobody_wrote"]


def test_plugin_hooks_are_documented() -> None:
    text = DOCS.read_text()
    assert undocumented(hooks(), text) == []
    fake = {"a_hook_nobody_wrote": inspect.Signature()}
    assert undocumented(fake, text) == ["a_hook_nobody_wrote"]


def test_hookspec_parameters_are_documented_in_docstrings() -> None:
    for name, sig in hooks().items():
        doc = inspect.getdoc(getattr(hookspecs, name)) or ""
        for parameter in sig.parameters:
            assert re.search(rf":param {parameter}:", doc), (name, parameter)
