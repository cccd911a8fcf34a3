"""The options in force (record schema 5) travel through export and import, checked.

A learned cell's record keeps the training budget it ran with in its key inputs
(``key_inputs.budget``, covered by the options hash an import recomputes) and the
options in force in its provenance (``options_in_force``). An export carries both, an
import keeps both, and an imported file whose options in force are not its options with
that budget applied, or whose budget holds no budget's numbers, is refused in one line;
a file of older records, which have neither, imports as before.
"""

from __future__ import annotations

import json
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import pytest
from budgetkit import run, write_suite

from lsbench.cli import main
from lsbench.storage.records import options_hash
from lsbench.storage.store import Store


@pytest.fixture(scope="module")
def exported(tmp_path_factory: pytest.TempPathFactory) -> Iterator[dict[str, Path]]:
    """A store of the suite run with fno's quick preset at 2 epochs, and its export."""
    folder = tmp_path_factory.mktemp("exported")
    with pytest.MonkeyPatch.context() as patch:
        patch.setenv("LSBENCH_DATA", str(folder / "data"))
        suite, store = write_suite(folder), folder / "r.sqlite"
        summary = run(suite, store, epochs=2)
        assert summary.ran == 2 and not summary.failures
        out = folder / "resized.json"
        assert main(["export", "--suite", str(suite), "--store", str(store),
                     "--out", str(out)]) == 0
        yield {"store": store, "file": out, "folder": folder}


def fno_records(data: dict[str, Any]) -> list[dict[str, Any]]:
    return [r for r in data["records"] if r["cell"]["approximator"] == "fno"]


def edited(source: Path, target: Path, change: Callable[[dict[str, Any]], None]) -> Path:
    data = json.loads(source.read_text(encoding="utf-8"))
    change(data)
    target.write_text(json.dumps(data), encoding="utf-8")
    return target


def test_export_and_import_keep_the_options_in_force(exported: dict[str, Path],
                                                     tmp_path: Path) -> None:
    data = json.loads(exported["file"].read_text(encoding="utf-8"))
    fno = fno_records(data)
    assert fno and all(r["schema_version"] == 5 for r in fno)
    assert all(r["provenance"]["options_in_force"]["epochs"] == 2
               and r["provenance"]["key_inputs"]["budget"]["epochs"] == 2 for r in fno)
    # A numeric approximator's records carry neither: their options are what ran.
    assert all("options_in_force" not in r["provenance"]
               and "budget" not in r["provenance"]["key_inputs"]
               for r in data["records"] if r["cell"]["approximator"] == "newton")
    target = tmp_path / "t.sqlite"
    assert main(["import", str(exported["file"]), "--store", str(target)]) == 0
    with Store(exported["store"], readonly=True) as a, Store(target, readonly=True) as b:
        before, after = a.records(suite="resized"), b.records(suite="resized")
    def kept(records: list[Any]) -> dict[str, tuple[Any, Any]]:
        return {r.cell.key(): (r.provenance.options_in_force, r.provenance.key_inputs)
                for r in records}

    assert kept(after) == kept(before)
    assert sum(v[0] is not None for v in kept(after).values()) == 1  # fno's cell


def refused(path: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str],
            *needles: str) -> None:
    code = main(["import", str(path), "--store", str(tmp_path / "x.sqlite")])
    err = capsys.readouterr().err
    assert code == 2, err
    assert len(err.strip().splitlines()) == 1, err
    for needle in needles:
        assert needle in err, err


def test_options_in_force_other_than_the_budget_gives_are_refused(
        exported: dict[str, Path], tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    def claim_more_epochs(data: dict[str, Any]) -> None:
        fno_records(data)[0]["provenance"]["options_in_force"]["epochs"] = 500

    path = edited(exported["file"], tmp_path / "more.json", claim_more_epochs)
    refused(path, tmp_path, capsys, "provenance.options_in_force", "refusing the file")


def test_a_budget_changed_without_its_hash_is_refused(
        exported: dict[str, Path], tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    def budget(data: dict[str, Any]) -> None:
        for record in fno_records(data):
            record["provenance"]["key_inputs"]["budget"]["epochs"] = 500
            record["provenance"]["options_in_force"]["epochs"] = 500

    path = edited(exported["file"], tmp_path / "budget.json", budget)
    refused(path, tmp_path, capsys, "cell.options_hash")


@pytest.mark.parametrize("value", [10**40, 1e300, "many", [1]])
def test_a_budget_beyond_a_budget_s_numbers_is_refused(
        exported: dict[str, Path], tmp_path: Path, capsys: pytest.CaptureFixture[str],
        value: object) -> None:
    def forged(data: dict[str, Any]) -> None:
        # Consistent all through (the hash recomputed): only the bound refuses it.
        for record in fno_records(data):
            p = record["provenance"]
            p["key_inputs"]["budget"]["epochs"] = value
            p["options_in_force"]["epochs"] = value
            record["cell"]["options_hash"] = options_hash(p["options"], p["key_inputs"])

    path = edited(exported["file"], tmp_path / "forged.json", forged)
    refused(path, tmp_path, capsys, "provenance.key_inputs.budget")


def test_a_file_of_older_records_without_the_fields_imports(
        exported: dict[str, Path], tmp_path: Path) -> None:
    def older(data: dict[str, Any]) -> None:
        # As an lsbench before record schema 5 wrote them: keyed without the budget.
        data["schema_version"] = 4
        for record in data["records"]:
            p = record["provenance"]
            record["schema_version"] = 4
            p.pop("options_in_force", None)
            p["key_inputs"].pop("budget", None)
            record["cell"]["options_hash"] = options_hash(p["options"], p["key_inputs"])

    path = edited(exported["file"], tmp_path / "older.json", older)
    target = tmp_path / "older.sqlite"
    assert main(["import", str(path), "--store", str(target)]) == 0
    with Store(target, readonly=True) as opened:
        records = opened.records(suite="resized")
    assert records and all(r.provenance.options_in_force is None for r in records)
    assert {r.schema_version for r in records} == {4}
