"""docs/suites.md lists every built-in task's options, generated from their pydantic
models by scripts/gen_suites_doc.py: the committed page equals the generated text."""

from __future__ import annotations

import importlib.util
from pathlib import Path
from types import ModuleType

from lsbench.approximator import option_fields
from lsbench.suites.reference import BEGIN, END

ROOT = Path(__file__).resolve().parents[2]
DOC = ROOT / "docs" / "suites.md"


def _script() -> ModuleType:
    spec = importlib.util.spec_from_file_location("gen_suites_doc",
                                                  ROOT / "scripts" / "gen_suites_doc.py")
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_the_committed_task_options_are_the_generated_ones() -> None:
    script = _script()
    text = DOC.read_text(encoding="utf-8")
    assert script.updated(text) == text, "run: python scripts/gen_suites_doc.py"
    assert script.main(["--check"]) == 0


def test_every_builtin_task_and_option_is_listed() -> None:
    script = _script()
    tasks = script.builtin_tasks()
    assert set(tasks) == {"accuracy", "adaptive", "closed-loop", "cost", "lipschitz"}
    text = DOC.read_text(encoding="utf-8")
    section = text[text.index(script.BEGIN):text.index(script.END)]
    for name, cls in tasks.items():
        assert f"### `{name}`" in section
        part = section.split(f"### `{name}`")[1].split("### ")[0]
        for field in option_fields(cls.Options):
            assert f"| `{field.name}` | `{field.type.replace('|', chr(92) + '|')}`" in part
    assert "| `plants` | `int` (>= 0) | `20` |" in section


def test_task_options_are_not_typed_object() -> None:
    text = DOC.read_text(encoding="utf-8")
    schema = text[text.index(BEGIN):text.index(END)]
    task_spec = schema.split("### `TaskSpec`")[1]
    row = next(line for line in task_spec.splitlines() if line.startswith("| `options` |"))
    assert "| object |" not in row and "task options" in row


def test_a_drifted_page_is_caught() -> None:
    script = _script()
    text = DOC.read_text(encoding="utf-8")
    drifted = text.replace("| `plants` | `int` (>= 0) | `20` |", "| `plants` | object | `20` |")
    assert drifted != text and script.updated(drifted) == text
