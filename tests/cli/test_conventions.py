"""One flag for one thing: help on every option, one way of showing defaults, --format."""

from __future__ import annotations

import argparse
import re
import subprocess
import sys

import pytest

from lsbench.cli import build_parser

REPORTING = ("run", "leaderboard", "list", "evaluate", "simulate", "import", "check",
             "compare", "fit", "solve", "dataset build", "dataset info")


def _parsers() -> dict[str, argparse.ArgumentParser]:
    parser = build_parser()
    found: dict[str, argparse.ArgumentParser] = {"lsbench": parser}

    def walk(p: argparse.ArgumentParser, prefix: str) -> None:
        for action in p._actions:
            if isinstance(action, argparse._SubParsersAction):
                for name, sub in action.choices.items():
                    found[f"{prefix} {name}".strip()] = sub
                    walk(sub, f"{prefix} {name}")

    walk(parser, "")
    return found


def test_every_option_and_argument_has_help() -> None:
    for name, parser in _parsers().items():
        for action in parser._actions:
            assert action.help, f"{name}: {action.option_strings or action.dest} has no help"


def test_defaults_are_shown_one_way() -> None:
    for name, parser in _parsers().items():
        text = parser.format_help()
        assert "(default" not in text, name
        for match in re.finditer(r"\[([^\]]*)\]", " ".join(text.split())):
            inner = match.group(1)
            # Usage brackets hold options; help brackets are "[default: …]".
            assert inner.startswith(("-", "default:")) or " " not in inner or "..." in inner \
                or inner.startswith("{"), (name, inner)


@pytest.mark.parametrize("command", REPORTING)
def test_every_reporting_command_takes_format_and_json(command: str) -> None:
    parser = _parsers()[command]
    options = {s for a in parser._actions for s in a.option_strings}
    assert {"--format", "--json"} <= options
    (fmt,) = [a for a in parser._actions if "--format" in a.option_strings]
    assert tuple(fmt.choices or ()) == ("table", "md", "csv", "json")


def test_shared_flags_have_one_name() -> None:
    for name, parser in _parsers().items():
        options = {s for a in parser._actions for s in a.option_strings}
        assert "--no-progress" not in options or name == "run", name
        assert not options & {"--store-path", "--plugins", "--output-format"}, name
    run = _parsers()["run"]
    (hidden,) = [a for a in run._actions if "--no-progress" in a.option_strings]
    assert hidden.dest == "quiet" and hidden.help == argparse.SUPPRESS


def test_version_prints_the_version_and_the_commit() -> None:
    out = subprocess.run([sys.executable, "-m", "lsbench.cli", "--version"],
                         capture_output=True, text=True, timeout=60)
    assert out.returncode == 0
    assert re.fullmatch(r"lsbench \d+\.\d+\.\d+\S* \(commit ([0-9a-f]{40}(\+dirty)?|"
                        r"unknown: not a git checkout)\)\n", out.stdout), out.stdout


def test_the_default_format_in_a_pipe_is_markdown() -> None:
    out = subprocess.run([sys.executable, "-m", "lsbench.cli", "list"], capture_output=True,
                         text=True, timeout=60)
    assert out.returncode == 0
    assert out.stdout.startswith("| name | version | kind |")
