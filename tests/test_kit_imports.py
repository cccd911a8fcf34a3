"""The tests load each module once: the shared kits by their plain names (``runnerkit``,
found through pytest's ``pythonpath = ["tests"]``), never as ``tests.runnerkit``, and no
test module imports another. A kit imported both ways is two modules with two sets of
classes: conftest clears ``runnerkit.Mean.fits`` between tests, not ``tests.runnerkit``'s,
and an isinstance check across the two fails."""

from __future__ import annotations

import ast
from pathlib import Path

TESTS = Path(__file__).resolve().parent


def second_loads(source: str) -> list[str]:
    """The imports of ``source`` that load a module a second time: any of the ``tests``
    package, or a test module (``test_*``) by any name."""
    found = []
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, ast.Import):
            names = [alias.name for alias in node.names]
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            names = [node.module] + [f"{node.module}.{a.name}" for a in node.names]
        else:
            continue
        for name in names:
            parts = name.split(".")
            if parts[0] == "tests" or any(p.startswith("test_") for p in parts):
                found.append(f"line {node.lineno}: {name}")
                break
    return found


def test_no_test_imports_a_kit_as_tests_dot_or_another_test_module() -> None:
    offending = {str(path.relative_to(TESTS)): lines for path in sorted(TESTS.rglob("*.py"))
                 if (lines := second_loads(path.read_text()))}
    assert offending == {}


def test_the_check_sees_each_way_of_loading_a_module_twice() -> None:
    assert second_loads("from tests.runnerkit import Mean") == ["line 1: tests.runnerkit"]
    assert second_loads("import tests.storeutil") == ["line 1: tests.storeutil"]
    assert second_loads("from tests.cli import test_reproduce") == ["line 1: tests.cli"]
    assert second_loads("\nfrom test_import import published") == ["line 2: test_import"]
    assert second_loads("def f():\n    from runnerkit import Mean\n"
                        "    from storeutil import info\n    import lsbench.tests_x") == []
