"""The shared rendering: every board fits 80 and 200 columns and a pipe, no value cut."""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

import pytest

import lsbench
from lsbench.cli import main
from lsbench.report.leaderboard import board_columns, format_cell, grouped_rows, md_escape
from lsbench.report.render import (
    Field,
    Table,
    board_tables,
    headline_table,
    render_tables,
    render_text,
    terminal_escape,
)

ROOT = Path(__file__).resolve().parents[1]
TINY = ROOT / "docs" / "tutorial" / "tiny.json"


@pytest.fixture(scope="module")
def store(tmp_path_factory: pytest.TempPathFactory) -> Path:
    path = tmp_path_factory.mktemp("render") / "s.sqlite"
    summary = lsbench.run_suite(TINY, store=path, in_process=True)
    assert summary.exit_code == 0
    return path


def _expected(rows: list) -> list[tuple[str, list[str]]]:  # type: ignore[type-arg]
    """(column title, every row's value) of each board, as the leaderboard formats them."""
    out = []
    for (_, task), group in grouped_rows(rows):
        for column in board_columns(group, task):
            out.append((column.title, [format_cell(r, column) for r in group]))
    return out


def _dropped(text: str) -> set[str]:
    found = re.findall(r"\(not shown at \d+ columns: (.*?); --format", text)
    return {title for line in found for title in line.split(", ")}


@pytest.mark.parametrize("width", [80, 200])
def test_every_board_fits_the_width_and_shows_every_value_whole(store: Path,
                                                                width: int) -> None:
    rows = lsbench.api.board_rows(store)
    text = render_tables(board_tables(rows), "table", width=width)
    assert "…" not in text
    dropped = _dropped(text)
    if width == 200:
        # Cells carry their intervals, so a wide board may drop its minor columns at
        # 200 too, but never the headline ones.
        assert not dropped & {"max |e|", "MAE", "RMSE", "P95 |e|", "latency (batch 1)"}
    for title, values in _expected(rows):
        if title in dropped:
            continue
        for value in values:
            # Whole: the value appears between column gaps, never split across lines.
            assert re.search(rf"(^|\s){re.escape(value)}(\s|$)", text, re.M), (title, value)
    for line in text.splitlines():
        if not line.startswith("(not shown"):
            # Numbers are never narrowed, so a line may only overflow when nothing else can
            # give; the tiny boards always fit.
            assert len(line) <= width, line
    # The ranked metric is never dropped.
    assert "max |e|" not in dropped and "latency (batch 1)" not in dropped


def test_every_board_in_a_pipe_is_markdown_with_every_value(store: Path) -> None:
    result = subprocess.run([sys.executable, "-m", "lsbench.cli", "leaderboard", "--store",
                             str(store)], capture_output=True, text=True, timeout=120)
    assert result.returncode == 0, result.stderr
    assert result.stdout.startswith("## tiny: accuracy")
    rows = lsbench.api.board_rows(store)
    for title, values in _expected(rows):
        for value in values:
            assert f"| {md_escape(value)} |" in result.stdout, (title, value)


@pytest.mark.parametrize("width", [80, 200])
def test_the_headline_board_keeps_its_key_columns(store: Path, width: int) -> None:
    table = headline_table(lsbench.api.board_rows(store), "tiny")
    text = render_text(table, width)
    for record in table.records:
        assert record["approximator"] in text
    for cells in table.cells:
        for cell in cells[2:4]:  # max |e| and MAE
            assert re.search(rf"(^|\s){re.escape(cell)}(\s|$)", text, re.M)


def test_run_ends_with_the_headline_and_how_to_publish(store: Path,
                                                       capsys: pytest.CaptureFixture[str]
                                                       ) -> None:
    assert main(["run", "--suite", str(TINY), "--store", str(store), "--quiet",
                 "--in-process", "--format", "table"]) == 0
    out = capsys.readouterr().out
    assert "6 cells: 0 ran, 6 already stored" in out
    assert "tiny: headline" in out and "chebyshev" in out and "max |e|" in out
    assert out.strip().splitlines()[-1] == (f"publish this board: lsbench publish --store "
                                            f"{store} --out leaderboards; the results store "
                                            f"is {store}")
    # --no-progress is the old name of --quiet.
    assert main(["run", "--suite", str(TINY), "--store", str(store), "--no-progress",
                 "--in-process", "--json"]) == 0


def test_text_columns_wrap_and_low_priority_columns_go_first() -> None:
    table = Table(title="t", fields=[Field("name", "name"), Field("x", "x", True),
                                     Field("extra", "extra", True, priority=5),
                                     Field("why", "why")])
    table.add(["a-long-name", "1.23456789e-10", "42", "a reason with many words " * 4],
              {"name": "a"})
    text = render_text(table, 40)
    assert "1.23456789e-10" in text and "a-long-name" in text
    assert "(not shown at 40 columns: extra;" in text
    assert all(len(line) <= 40 for line in text.splitlines()[:-1])
    # Too narrow for the numbers: they overflow rather than being cut.
    narrow = render_text(table, 10)
    assert "1.23456789e-10" in narrow and "a-long-name" in narrow


def test_terminal_strings_are_escaped() -> None:
    assert terminal_escape("evil\x1b[2Jname\x07") == "evil\\x1b[2Jname\\x07"
    assert terminal_escape("a\nb\tc") == "a\\x0ab c"
    table = Table(title="\x1b[31mred", fields=[Field("n", "n")])
    table.add(["\x1b]0;title\x07"], {"n": 1})
    text = render_text(table, 80)
    assert "\x1b" not in text and "\x07" not in text


def test_the_formats_carry_the_raw_values() -> None:
    table = Table(title="t", fields=[Field("v", "v", True)])
    table.add(["0.1"], {"v": 0.1 + 2e-17, "who": "x"})
    assert render_tables([table], "csv") == f"v,who\n{0.1 + 2e-17!r},x\n"
    assert '"v": 0.1' in render_tables([table], "json")
    assert render_tables([table], "md").startswith("## t\n")
