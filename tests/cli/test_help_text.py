"""Help texts: what a new user reads first (``lsbench --help`` opens with what lsbench does,
no line written for maintainers), what a plugin author reads (each default said once), and
what docs/plugins.md says ``pip install --target`` needs."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

from lsbench.cli import main

ROOT = Path(__file__).resolve().parents[2]


def test_help_opens_with_what_lsbench_does(capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as done:
        main(["--help"])
    assert done.value.code == 0
    text = capsys.readouterr().out
    opening = " ".join(text.split("\n\n")[1].split())
    assert opening.startswith("Benchmark approximators of the Lotka–Sharpe operator")
    assert "``" not in text and "thin argument parsing" not in text
    assert "command line" not in opening


def test_new_approximator_states_its_kind_default_once(capsys: pytest.CaptureFixture[str]
                                                       ) -> None:
    with pytest.raises(SystemExit) as done:
        main(["new", "approximator", "--help"])
    assert done.value.code == 0
    text = " ".join(capsys.readouterr().out.split())
    assert ("numeric (no training), learned (a ridge regression with JSON state) or torch "
            "(a small network on TorchApproximator) [default: numeric]") in text
    assert "[numeric]" not in text


def test_plugins_doc_says_target_needs_pythonpath_and_editable_avoids_reinstalls() -> None:
    text = " ".join((ROOT / "docs" / "plugins.md").read_text(encoding="utf-8").split())
    paragraph = next(p for p in re.split(r"(?<=\.) (?=`pip install -e`)", text)
                     if "--no-deps --target DIR" in p)
    assert "DIR on `PYTHONPATH`" in paragraph
    assert "reinstalled" in paragraph and "`pip install -e`" in text
    assert "no reinstall" in text
