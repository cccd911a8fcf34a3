"""The shared rendering: every board fits 80 and 200 columns and a pipe, no value cut."""

from __future__ import annotations

import html
import json
import re
import subprocess
import sys
from pathlib import Path

import pytest

import lsbench
from lsbench.cli import main
from lsbench.components import MetricSpec
from lsbench.plugins import get_registry
from lsbench.render import (
    Field,
    Table,
    md_escape,
    render_md,
    render_tables,
    render_text,
    terminal_escape,
)
from lsbench.report.format import format_cell
from lsbench.report.html import html_table
from lsbench.report.leaderboard import BoardRow, board_columns, grouped_rows
from lsbench.report.tables import board_tables, headline_table

ROOT = Path(__file__).resolve().parents[1]
TINY = ROOT / "docs" / "tutorial" / "tiny.json"


@pytest.fixture(scope="module")
def store(tmp_path_factory: pytest.TempPathFactory) -> Path:
    path = tmp_path_factory.mktemp("render") / "s.sqlite"
    summary = lsbench.run_suite(TINY, store=path, in_process=True)
    assert summary.exit_code == 0
    return path


@pytest.fixture(scope="module")
def declarations() -> dict[str, tuple[MetricSpec, ...]]:
    return get_registry().metric_declarations()


def _expected(rows: list[BoardRow], declarations: dict[str, tuple[MetricSpec, ...]]
              ) -> list[tuple[str, list[str]]]:
    """(column title, every row's value) of each board, as the leaderboard formats them."""
    out = []
    for (_, task), group in grouped_rows(rows):
        for column in board_columns(group, task, declarations):
            out.append((column.title, [format_cell(r, column) for r in group]))
    return out


def _dropped(text: str) -> set[str]:
    found = re.findall(r"\(not shown at \d+ columns: (.*?); --format", text)
    return {title for line in found for title in line.split(", ")}


@pytest.mark.parametrize("width", [80, 200])
def test_every_board_fits_the_width_and_shows_every_value_whole(
        store: Path, width: int, declarations: dict[str, tuple[MetricSpec, ...]]) -> None:
    rows = lsbench.api.board_rows(store)
    text = render_tables(board_tables(rows, declarations), "table", width=width)
    assert "…" not in text
    dropped = _dropped(text)
    if width == 200:
        # Cells carry their intervals, so a wide board may drop its minor columns at
        # 200 too, but never the headline ones.
        assert not dropped & {"max |e|", "MAE", "RMSE", "P95 |e|", "latency (batch 1)"}
    for title, values in _expected(rows, declarations):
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


def test_every_board_in_a_pipe_is_markdown_with_every_value(
        store: Path, declarations: dict[str, tuple[MetricSpec, ...]]) -> None:
    result = subprocess.run([sys.executable, "-m", "lsbench.cli", "leaderboard", "--store",
                             str(store)], capture_output=True, text=True, timeout=120)
    assert result.returncode == 0, result.stderr
    assert result.stdout.startswith("## tiny: accuracy")
    rows = lsbench.api.board_rows(store)
    for title, values in _expected(rows, declarations):
        for value in values:
            assert f"| {md_escape(value)} |" in result.stdout, (title, value)


@pytest.mark.parametrize("width", [80, 200])
def test_the_headline_board_keeps_its_key_columns(
        store: Path, width: int, declarations: dict[str, tuple[MetricSpec, ...]]) -> None:
    table = headline_table(lsbench.api.board_rows(store), "tiny", declarations)
    text = render_text(table, width)
    for record in table.records:
        assert record["approximator"] in text
    for cells in table.cells:
        for cell in cells[3:5]:  # max |e| and MAE (after the rank, name and kind)
            assert re.search(rf"(^|\s){re.escape(cell)}(\s|$)", text, re.M)


def test_run_ends_with_the_headline_and_how_to_publish(store: Path,
                                                       capsys: pytest.CaptureFixture[str]
                                                       ) -> None:
    assert main(["run", "--suite", str(TINY), "--store", str(store), "--quiet",
                 "--in-process", "--format", "table"]) == 0
    out = capsys.readouterr().out
    assert "6 cells: 0 ran, 6 already stored" in out
    assert "tiny: headline" in out and "chebyshev" in out and "max |e|" in out
    # Outside any checkout, the board goes beside the store (tests/cli/test_run_progress.py).
    assert out.strip().splitlines()[-1] == (f"publish this board: lsbench publish --store "
                                            f"{store} --out {store.parent / 'leaderboards'}; "
                                            f"the results store is {store}")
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


def _html_cells(page: str) -> list[list[str]]:
    """The text of every body cell of an HTML table, row by row."""
    body = page.split("<tbody>", 1)[1]
    return [[html.unescape(c) for c in re.findall(r"<td[^>]*>(.*?)</td>", row)]
            for row in re.findall(r"<tr[^>]*>(.*?)</tr>", body)]


def test_every_format_draws_the_same_board_table(
        store: Path, declarations: dict[str, tuple[MetricSpec, ...]]) -> None:
    rows = lsbench.api.board_rows(store)
    tables = board_tables(rows, declarations)
    assert [t.title for t in tables] == [f"{s}: {t}" for (s, t), _ in grouped_rows(rows)]
    for table in tables:
        # The page shows the very cells the README and the terminal show.
        assert _html_cells(html_table(table, "t")) == table.cells
        markdown = render_md(table).splitlines()
        assert markdown[2].startswith("| rank | approximator | version | kind |")
        assert markdown[3].startswith("|---:|---|---|---|---|")  # only the rank is aligned
        assert markdown[-1].startswith("*rank") and markdown[-1].endswith("*")
        assert md_escape(table.note) in markdown[-1]
        # Wide enough for every column: the reference's "(by construction)" cells widen it.
        terminal = render_text(table, 600).splitlines()
        assert terminal[1].split()[:3] == ["#", "approximator", "kind"]  # no version
        assert "ranked" not in render_text(table, 600)
        assert terminal[-1] == table.note or not table.note
    # CSV: one header for every board, each metric a column (with its interval), the
    # failure last; JSON: the rows as they are.
    header, *lines = render_tables(tables, "csv").splitlines()
    columns = header.split(",")
    metrics = sorted({k for r in rows for k in r.metrics})
    assert columns[:12] == ["suite", "task", "rank", "rank_group", "approximator", "label",
                            "approximator_version", "kind", "reference", "status", "seeds",
                            "failed_seeds"]
    assert [c for c in columns[12:-2] if not c.endswith(("_lo", "_hi"))] == metrics
    assert columns[-2:] == ["options", "failure"] and len(lines) == len(rows)
    assert {line.split(",")[8] for line in lines} == {"true", "false"}
    assert json.loads(render_tables(tables, "json")) == [r.model_dump(mode="json")
                                                         for r in rows]


def test_the_headline_ranks_in_documents_not_on_the_terminal(
        store: Path, declarations: dict[str, tuple[MetricSpec, ...]]) -> None:
    table = headline_table(lsbench.api.board_rows(store), "tiny", declarations)
    assert render_md(table).splitlines()[2].startswith("| accuracy rank | approximator |")
    assert [c[0] for c in table.cells] == ["ref", "1", "2"]
    assert render_text(table, 400).splitlines()[1].split()[0] == "approximator"


def test_the_markdown_summary_is_emphasised_and_the_terminal_keeps_the_note() -> None:
    table = Table(title="t", fields=[Field("x", "x", True)], note="Units: x in furlong.",
                  summary="ranked by x_1, by value.")
    table.add(["1"], {"x": 1.0})
    assert render_md(table).endswith("\n\n*ranked by x\\_1, by value. Units: x in furlong.*\n")
    text = render_text(table, 80)
    assert text.endswith("Units: x in furlong.\n") and "ranked" not in text


def test_no_csv_cell_starts_a_formula() -> None:
    table = Table(title="", fields=[Field("name", "name")])
    table.add(["=HYPERLINK()"], {"name": "=HYPERLINK()", "x": -1.5, "n": "-2", "at": "@x"})
    assert render_tables([table], "csv").splitlines() == ["name,x,n,at",
                                                         "'=HYPERLINK(),-1.5,-2,'@x"]
