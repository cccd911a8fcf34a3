"""One suite name, one dataset in a store: `lsbench run`, `lsbench.run_suite` and
`lsbench import` refuse to add a second dataset under a suite name the store holds (two
suite files of one name, or a suite whose data was edited), before any cell runs; a
rerun of the same data (`--force`) still runs, and the suggested prune lets an edited
suite run again."""

from __future__ import annotations

import copy
import json
import shlex
from pathlib import Path
from typing import Any

import pytest
from storeutil import count_attempts

from lsbench.cli import main
from lsbench.errors import InputError
from lsbench.storage.store import Store

SUITE: dict[str, Any] = {
    "name": "tiny-clash", "reference": "newton",
    "dataset": {"seed": 5, "n": 51, "A": 1.0,
                "splits": {"test": {"size": 8}},
                "train_split": None, "val_split": None},
    "approximators": [{"name": "newton"}, {"name": "chebyshev"}],
    "tasks": [{"name": "accuracy", "splits": ["test"]}],
    "seeds": [0],
}


@pytest.fixture(autouse=True)
def _data(monkeypatch: pytest.MonkeyPatch, tmp_path_factory: pytest.TempPathFactory) -> None:
    monkeypatch.setenv("LSBENCH_DATA", str(tmp_path_factory.getbasetemp() / "data"))


def suite_file(root: Path, seed: int) -> Path:
    """The suite, its data drawn with ``seed``: one name, another dataset per seed."""
    suite = copy.deepcopy(SUITE)
    suite["dataset"]["seed"] = seed
    path = root / f"tiny-clash-{seed}.json"
    path.write_text(json.dumps(suite))
    return path


def run(suite: Path, store: Path, *flags: str) -> int:
    return main(["run", "--suite", str(suite), "--store", str(store), "--in-process",
                 "--no-progress", *flags])


def hashes(store: Path) -> set[str]:
    with Store(store, readonly=True) as opened:
        return {r.cell.dataset_hash for r in opened.records()}


def test_run_refuses_a_second_dataset_under_a_stored_suite_name_with_one_line(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    store, side = tmp_path / "s.sqlite", tmp_path / "side.sqlite"
    assert run(suite_file(tmp_path, 5), store) == 0
    assert run(suite_file(tmp_path, 6), side) == 0  # the other data's hash, elsewhere
    (old,), (new,) = hashes(store), hashes(side)
    assert old != new
    with Store(store, readonly=True) as opened:
        before = count_attempts(opened)
    capsys.readouterr()
    assert run(suite_file(tmp_path, 6), store) == 2
    out, err = capsys.readouterr()
    assert out == "" and len(err.strip().splitlines()) == 1, err
    assert "'tiny-clash'" in err and str(store) in err
    assert old[:12] in err and new[:12] in err
    assert "--store" in err and "a name of its own" in err
    assert f"lsbench store prune --suite tiny-clash --store {store}" in err
    assert "Traceback" not in err
    with Store(store, readonly=True) as opened:
        assert count_attempts(opened) == before  # nothing computed, nothing written
    assert hashes(store) == {old}


def test_run_suite_refuses_it_before_any_cell_runs(tmp_path: Path) -> None:
    from lsbench.api import run_suite

    store = tmp_path / "s.sqlite"
    assert run_suite(suite_file(tmp_path, 5), store=store, in_process=True).exit_code == 0
    done: list[str] = []
    with pytest.raises(InputError, match="holds suite 'tiny-clash' on dataset_hash"):
        run_suite(suite_file(tmp_path, 6), store=store, in_process=True,
                  on_done=lambda cell, status: done.append(status))
    assert done == []


def test_force_on_the_same_data_still_runs(tmp_path: Path) -> None:
    store = tmp_path / "s.sqlite"
    assert run(suite_file(tmp_path, 5), store) == 0
    with Store(store, readonly=True) as opened:
        before = count_attempts(opened)
    assert run(suite_file(tmp_path, 5), store, "--force") == 0
    with Store(store, readonly=True) as opened:
        assert count_attempts(opened) > before  # recomputed, not refused


def test_an_edited_suite_runs_after_the_suggested_prune(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    store = tmp_path / "s.sqlite"
    assert run(suite_file(tmp_path, 5), store) == 0
    capsys.readouterr()
    assert run(suite_file(tmp_path, 6), store) == 2  # the user edited the suite's data
    err = capsys.readouterr().err
    command = shlex.split(err.split("(lsbench ", 1)[1].rsplit(")", 1)[0])
    assert command[:2] == ["store", "prune"]
    assert main(command) == 0
    assert run(suite_file(tmp_path, 6), store) == 0
    assert len(hashes(store)) == 1


def test_import_refuses_a_file_of_a_second_dataset_under_a_stored_suite_name(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    store, side, results = tmp_path / "s.sqlite", tmp_path / "side.sqlite", tmp_path / "r.json"
    assert run(suite_file(tmp_path, 5), store) == 0
    other = suite_file(tmp_path, 6)
    assert run(other, side) == 0
    assert main(["export", "--suite", str(other), "--store", str(side),
                 "--out", str(results)]) == 0
    with Store(store, readonly=True) as opened:
        before = count_attempts(opened)
    (old,), (new,) = hashes(store), hashes(side)
    capsys.readouterr()
    assert main(["import", str(results), "--store", str(store)]) == 2
    err = capsys.readouterr().err
    assert len(err.strip().splitlines()) == 1, err
    assert old[:12] in err and new[:12] in err and "refusing the file" in err
    with Store(store, readonly=True) as opened:
        assert count_attempts(opened) == before
    # The same file into a store of its own data imports.
    assert main(["import", str(results), "--store", str(tmp_path / "fresh.sqlite")]) == 0
