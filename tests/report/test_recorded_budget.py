"""A board shows the options that ran, from the record, after the preset has changed.

fno's records leave its epochs unset in their options (``budget="quick"``); the quick
preset's numbers are code that may change after a run. A record keeps the options in
force of its run (record schema 5), and every board shows those; an older record, which
does not, still renders, with the options derived from the preset installed now and
marked as such.
"""

from __future__ import annotations

import contextlib
import io
import json
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest
from budgetkit import resized, run, write_suite

from lsbench.cli import main
from lsbench.plugins import get_registry
from lsbench.report.configuration import DERIVED_MARK, DERIVED_NOTE, option_info
from lsbench.report.leaderboard import board_rows
from lsbench.report.tables import configuration_table
from lsbench.storage.records import Record, parse_record
from lsbench.storage.store import Store


@pytest.fixture(scope="module")
def ran(tmp_path_factory: pytest.TempPathFactory) -> Iterator[dict[str, Any]]:
    """The suite run once with fno's quick preset at 2 epochs."""
    folder = tmp_path_factory.mktemp("recorded")
    with pytest.MonkeyPatch.context() as patch:
        patch.setenv("LSBENCH_DATA", str(folder / "data"))
        suite, store = write_suite(folder), folder / "r.sqlite"
        summary = run(suite, store, epochs=2)
        assert summary.ran == summary.total == 2 and not summary.failures
        with Store(store, readonly=True) as opened:
            records = opened.records(suite="resized")
        yield {"store": store, "suite": suite, "records": records}


def cli(*argv: str) -> tuple[int, str]:
    out = io.StringIO()
    with contextlib.redirect_stdout(out):
        code = main(list(argv))
    return code, out.getvalue()


def fno_row(records: list[Record]) -> Any:
    registry = get_registry()
    rows = board_rows(records, registry.metric_declarations(),
                      approximators=option_info(registry))
    [row] = [r for r in rows if r.approximator == "fno"]
    return row


def as_older(record: Record) -> Record:
    """``record`` as an lsbench before record schema 5 wrote it: no options in force, no
    budget in its key inputs."""
    data = json.loads(record.model_dump_json())
    data["schema_version"] = 4
    data["provenance"].pop("options_in_force", None)
    data["provenance"]["key_inputs"].pop("budget", None)
    return parse_record(data)


def test_a_record_shows_its_own_epochs_after_the_preset_changes(ran: dict[str, Any]) -> None:
    with resized(5):
        row = fno_row(ran["records"])
        assert row.configuration["epochs"] == 2 and not row.derived
        # Not an option set away from the defaults: the preset's own epochs.
        assert "epochs" not in row.changed
        table = configuration_table([row])
        [options] = [cells[3] for cells in table.cells]
        assert "epochs=2" in options and DERIVED_MARK not in options
        assert DERIVED_NOTE not in table.note
        assert [r["options_derived"] for r in table.records] == [False]
        code, out = cli("leaderboard", "--store", str(ran["store"]), "--format", "md")
    assert code == 0
    [line] = [x for x in out.partition("## configurations")[2].splitlines() if "| fno |" in x]
    assert "epochs=2" in line and "epochs=5" not in line and DERIVED_MARK not in line


def test_compare_shows_the_recorded_epochs_of_each_side(ran: dict[str, Any]) -> None:
    with resized(5):
        code, out = cli("compare", str(ran["store"]), str(ran["store"]), "--format", "md")
    assert code in (0, 1)
    [line] = [x for x in out.partition("## options in force")[2].splitlines()
              if x.startswith("| fno |")]
    assert "epochs=2" in line and DERIVED_MARK not in line


def test_an_older_record_renders_with_todays_budget_marked(ran: dict[str, Any]) -> None:
    older = [as_older(r) for r in ran["records"]]
    assert all(r.provenance.options_in_force is None for r in older)
    with resized(5):
        row = fno_row(older)
        # Derived from the preset installed now, and the row says so.
        assert row.configuration["epochs"] == 5 and row.derived
        table = configuration_table([row])
    [options] = [cells[3] for cells in table.cells]
    assert options.endswith(DERIVED_MARK) and "epochs=5" in options
    assert table.note.endswith(DERIVED_NOTE)
    assert [r["options_derived"] for r in table.records] == [True]  # its JSON says so too
    # A numeric row (no budget) is never marked: its options are what ran.
    newton = [r for r in board_rows(older, get_registry().metric_declarations(),
                                    approximators=option_info(get_registry()))
              if r.approximator == "newton"]
    assert newton and not newton[0].derived


def test_an_older_store_renders_on_every_board(ran: dict[str, Any], tmp_path: Path) -> None:
    older = [as_older(r) for r in ran["records"]]
    store = tmp_path / "older.sqlite"
    with Store(store) as opened:
        for key in dict.fromkeys(r.cell.key() for r in older):
            opened.write_cell([r for r in older if r.cell.key() == key])
    code, out = cli("leaderboard", "--store", str(store), "--format", "md")
    assert code == 0
    [line] = [x for x in out.partition("## configurations")[2].splitlines() if "| fno |" in x]
    assert line.rstrip(" |").endswith(DERIVED_MARK.strip())
    assert "Recorded before records kept the options in force" in out
