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


def test_a_default_of_zero_is_shown_and_a_flag_s_false_is_not(
        capsys: pytest.CaptureFixture[str]) -> None:
    # 0 == False: a default of 0 was taken for an unset flag and hidden.
    with pytest.raises(SystemExit) as done:
        main(["fit", "--help"])
    assert done.value.code == 0
    text = capsys.readouterr().out
    # The option's entry: its first line and the indented lines that continue it.
    entry = re.search(r"^  --data-seed N.*?(?=^  -)", text, re.M | re.S)
    assert entry is not None, text
    assert "[default: 0]" in " ".join(entry.group().split()), entry.group()
    assert "[default: False]" not in text


def test_the_formatter_shows_zero_defaults_and_hides_unset_ones() -> None:
    import argparse

    from lsbench.cli.options import DefaultsHelpFormatter

    parser = argparse.ArgumentParser(prog="p", formatter_class=DefaultsHelpFormatter)
    parser.add_argument("--count", type=int, default=0, help="count")
    parser.add_argument("--rate", type=float, default=0.0, help="rate")
    parser.add_argument("--flag", action="store_true", help="flag")
    parser.add_argument("--names", nargs="*", default=[], help="names")
    parser.add_argument("--path", help="path")
    text = " ".join(parser.format_help().split())
    assert "count [default: 0]" in text and "rate [default: 0.0]" in text
    assert "flag [default" not in text and "names [default" not in text
    assert "path [default" not in text


def test_plugins_doc_says_target_needs_pythonpath_and_editable_avoids_reinstalls() -> None:
    text = " ".join((ROOT / "docs" / "plugins.md").read_text(encoding="utf-8").split())
    paragraph = next(p for p in re.split(r"(?<=\.) (?=`pip install -e`)", text)
                     if "--no-deps --target DIR" in p)
    assert "DIR on `PYTHONPATH`" in paragraph
    assert "reinstalled" in paragraph and "`pip install -e`" in text
    assert "no reinstall" in text
