"""docs/plugins.md's "Torch approximators" stays true: its worked example passes the
conformance kit, and it names every option and class attribute the base class has."""

from __future__ import annotations

import re
import typing
from pathlib import Path

import pytest

pytest.importorskip("torch", reason="the learned extra (torch) is not installed")

from lsbench.learned.base import LearnedOptions, TorchApproximator

ROOT = Path(__file__).resolve().parents[2]
PAGE = (ROOT / "docs" / "plugins.md").read_text(encoding="utf-8")


def _section() -> str:
    start = PAGE.index("## Torch approximators")
    return PAGE[start:PAGE.index("\n## ", start + 1)]


def test_the_section_names_every_learned_option() -> None:
    section = _section()
    missing = [f for f in LearnedOptions.model_fields if f"`{f}`" not in section]
    assert not missing


def test_the_section_names_every_class_attribute_a_subclass_may_set() -> None:
    hints = typing.get_type_hints(TorchApproximator)
    own = {name for name, hint in hints.items()
           if typing.get_origin(hint) is typing.ClassVar and name in vars(TorchApproximator)
           and name not in ("kind", "Options")}
    own |= {"threads"}
    assert {"budgets", "test_options", "select_on", "predict_chunk", "fixed_grid"} <= own
    section = _section()
    assert not [name for name in sorted(own) if f"`{name}`" not in section]


def test_the_section_has_one_example_the_worked_one() -> None:
    """The section's only example is the one run below (the page's others are run by
    tests/test_plugin_author_path.py)."""
    assert re.findall(r"<!-- example: (\S+) -->", _section()) == ["my_fno.py"]


def test_the_worked_example_passes_the_kit(tmp_path: Path,
                                          capsys: pytest.CaptureFixture[str]) -> None:
    pytest.importorskip("neuralop", reason="the neuralop extra is not installed")
    from lsbench.cli import main

    examples = dict(re.findall(r"<!-- example: (\S+) -->\n```python\n(.*?)```", PAGE, re.S))
    path = tmp_path / "my_fno.py"
    path.write_text(examples["my_fno.py"], encoding="utf-8")
    assert f"lsbench check my-fno --plugin {path.name}" in _section()
    code = main(["check", "my-fno", "--plugin", str(path)])
    out = capsys.readouterr().out
    assert code == 0, out
    assert re.search(r"my-fno: (\d+) of \1 checks passed", out)
    assert "PASS | check\\_differentiable" in out
    assert "PASS | check\\_save\\_load\\_round\\_trip" in out
