"""A learned cell's key covers the training budget it runs with, not only its options.

fno's stored options say ``budget="quick"`` and leave the epochs unset; the quick
preset's numbers are code. A preset resized between two runs of one suite must make the
second run train its learned cells again, not serve the first run's as cached (the
numeric cells, which no budget touches, stay cached), and every record says the budget
it ran with.
"""

from __future__ import annotations

from pathlib import Path

import pytest
from budgetkit import ran_cells, resized, run, write_suite

from lsbench.api import board_rows
from lsbench.cli import main
from lsbench.execution.plan import expand
from lsbench.plugins import get_registry
from lsbench.storage.records import options_hash
from lsbench.storage.store import Store
from lsbench.suites import load_suite


@pytest.fixture
def data(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Path:
    monkeypatch.setenv("LSBENCH_DATA", str(tmp_path / "data"))
    return tmp_path


def test_a_resized_preset_changes_the_learned_cells_keys_only(data: Path) -> None:
    suite = load_suite(write_suite(data))
    keys = {}
    for epochs in (2, 3):
        with resized(epochs):
            keys[epochs] = {c.info.approximator: c
                            for c in expand(suite, registry=get_registry())}
    two, three = keys[2], keys[3]
    assert two["fno"].key != three["fno"].key
    assert two["fno"].info.config_hash != three["fno"].info.config_hash
    assert two["newton"].key == three["newton"].key
    # The key inputs carry the resolved budget (the options still leave the epochs unset),
    # and the hash an import recomputes from them is the cell's.
    for epochs, cell in ((2, two["fno"]), (3, three["fno"])):
        inputs = cell.key_inputs()
        assert cell.options["epochs"] is None and inputs["budget"]["epochs"] == epochs
        assert options_hash(cell.options, inputs) == cell.info.options_hash
        assert cell.options_in_force() == {**{k: v for k, v in cell.options.items()
                                              if k != "seed"}, **inputs["budget"]}
    assert "budget" not in two["newton"].key_inputs()
    assert two["newton"].options_in_force() is None


def test_a_resized_preset_recomputes_the_learned_cell_not_cached(data: Path) -> None:
    suite, store = write_suite(data), data / "r.sqlite"
    first = run(suite, store, epochs=2)
    assert ran_cells(first) == {"newton": "ok", "fno": "ok"}
    # The same preset again: every cell is stored.
    assert ran_cells(run(suite, store, epochs=2)) == {"newton": "skipped", "fno": "skipped"}
    # The preset resized: fno trains again; newton, which has no budget, stays cached.
    assert ran_cells(run(suite, store, epochs=3)) == {"newton": "skipped", "fno": "ok"}
    with Store(store, readonly=True) as opened:
        records = opened.records(suite="resized")
    # Both fits are stored, each under its own key, each saying the epochs it ran.
    fno = [r for r in records if r.cell.approximator == "fno"]
    assert {r.provenance.options_in_force["epochs"] for r in fno  # type: ignore[index]
            } == {2, 3}
    for record in fno:
        inputs, shown = record.provenance.key_inputs, record.provenance.options_in_force
        assert inputs is not None and shown is not None
        assert record.provenance.options["epochs"] is None
        assert shown["epochs"] == inputs["budget"]["epochs"]
        assert options_hash(record.provenance.options, inputs) == record.cell.options_hash
    # The board keeps the two fits apart, named by the budget each ran with; its latest
    # view shows the run at the preset as resized.
    rows = [r for r in board_rows(store) if r.approximator == "fno"]
    assert sorted(r.configuration["epochs"] for r in rows) == [2, 3]
    assert all(f"epochs={r.configuration['epochs']} " in str(r.label) for r in rows), rows
    [latest] = [r for r in board_rows(store, latest=True) if r.approximator == "fno"]
    assert latest.configuration["epochs"] == 3 and latest.label == "fno"


def test_prune_not_in_suite_selects_the_cell_of_the_old_preset_only(data: Path) -> None:
    suite, store = write_suite(data), data / "p.sqlite"
    run(suite, store, epochs=2)
    with resized(3):
        code = main(["store", "prune", "--store", str(store), "--not-in-suite-file",
                     str(suite), "--dry-run"])
    assert code == 0
    with Store(store, readonly=True) as opened:
        kept = opened.records(suite="resized")
    assert {r.cell.approximator for r in kept} == {"newton", "fno"}  # a dry run
    with resized(3):
        assert main(["store", "prune", "--store", str(store), "--not-in-suite-file",
                     str(suite)]) == 0
    with Store(store, readonly=True) as opened:
        left = opened.records(suite="resized")
    # fno's cell trained under the old preset is no longer one the suite computes.
    assert {r.cell.approximator for r in left} == {"newton"}
