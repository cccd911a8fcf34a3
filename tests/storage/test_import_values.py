"""Imports and contributions check every value: per-case NaNs only where a case did not
run, aggregates their per-case values give, series, seeds and times bounded, and the
reference, kind and version of every row what this installation says they are."""

from __future__ import annotations

import base64
import json
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from importkit import refused, tampered
from tinykit import export_tiny

from lsbench.cli import main
from lsbench.storage.bounds import MAX_SERIES_POINTS
from lsbench.storage.store import Store


@pytest.fixture(scope="module")
def exported(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    return export_tiny(tmp_path_factory.mktemp("values"))


def record(data: dict[str, Any], approximator: str, name: str,
           split: str | None = "test") -> dict[str, Any]:
    return next(r for r in data["records"] if r["status"] == "ok"
                and r["cell"]["approximator"] == approximator
                and r["metric"]["name"] == name and r["metric"].get("split") == split)


def packed(values: Any) -> str:
    return base64.b64encode(np.asarray(values, dtype="<f8").tobytes()).decode("ascii")


def nan_errors(data: dict[str, Any]) -> None:
    """The attack: euler-lotka's |e| all NaN and its MAE 1e-16, as good as chebyshev."""
    mae = record(data, "euler-lotka", "mae")["metric"]
    mae["per_case"]["data"] = packed([np.nan] * mae["per_case"]["count"])
    mae["value"] = 1e-16


def test_all_nan_errors_with_a_tiny_mae_are_refused(
        exported: dict[str, Path], tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    err = refused(tampered(exported["file"], tmp_path / "nan.json", nan_errors), tmp_path,
                  capsys)
    assert "field metric.per_case" in err and "NaN" in err, err


def test_all_nan_errors_are_refused_as_a_contribution(
        exported: dict[str, Path], tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    target = tmp_path / "c" / "mallory" / "tiny.json"
    target.parent.mkdir(parents=True)
    tampered(exported["file"], target, nan_errors)
    out = tmp_path / "out"
    assert main(["publish", "--store", str(exported["store"]), "--out", str(out),
                 "--contributed", str(tmp_path / "c")]) == 2
    err = capsys.readouterr().err
    assert "NaN" in err and "mallory" in err and len(err.strip().splitlines()) == 1, err
    assert not out.exists()


def test_one_nan_error_is_refused(exported: dict[str, Path], tmp_path: Path,
                                  capsys: pytest.CaptureFixture[str]) -> None:
    def one(data: dict[str, Any]) -> None:
        pc = record(data, "euler-lotka", "mae")["metric"]["per_case"]
        values = np.frombuffer(base64.b64decode(pc["data"]), "<f8").copy()
        values[3] = np.nan
        pc["data"] = packed(values)

    err = refused(tampered(exported["file"], tmp_path / "one.json", one), tmp_path, capsys)
    assert "1 of 100 abs_error values are NaN" in err, err


def test_a_nan_where_the_cell_measured_every_case_is_refused(
        exported: dict[str, Path], tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    def bias(data: dict[str, Any]) -> None:  # kind "mean": NaN allowed, but this case ran
        m = record(data, "euler-lotka", "bias")["metric"]
        values = np.frombuffer(base64.b64decode(m["per_case"]["data"]), "<f8").copy()
        values[0] = np.nan
        m["per_case"]["data"] = packed(values)
        m["value"] = float(np.nanmean(values))

    err = refused(tampered(exported["file"], tmp_path / "bias.json", bias), tmp_path, capsys)
    assert "field metric.per_case" in err and "at case 0" in err and "ran" in err, err


def test_an_aggregate_of_all_nan_values_is_refused(
        exported: dict[str, Path], tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    def bias(data: dict[str, Any]) -> None:
        m = record(data, "euler-lotka", "bias")["metric"]
        m["per_case"]["data"] = packed([np.nan] * m["per_case"]["count"])

    def drop_errors(data: dict[str, Any]) -> None:  # so that only the all-NaN check holds
        bias(data)
        for r in data["records"]:
            if r["status"] == "ok" and r["cell"]["approximator"] == "euler-lotka" \
                    and r["metric"].get("split") == "test" and r["metric"]["per_case"] \
                    and r["metric"]["name"] != "bias":
                r["metric"]["per_case"] = None

    err = refused(tampered(exported["file"], tmp_path / "agg.json", drop_errors), tmp_path,
                  capsys)
    assert "field metric.value" in err and "every one" in err and "NaN" in err, err


@pytest.mark.parametrize("fraction", [5.0, 1e308, -0.5])
def test_ecdf_fractions_beyond_zero_and_one_are_refused(
        exported: dict[str, Path], tmp_path: Path, capsys: pytest.CaptureFixture[str],
        fraction: float) -> None:
    def ecdf(data: dict[str, Any]) -> None:
        series = record(data, "chebyshev", "ecdf_abs_error")["metric"]["series"]
        series["fraction"][0] = fraction

    err = refused(tampered(exported["file"], tmp_path / "ecdf.json", ecdf), tmp_path, capsys)
    assert "field metric.series" in err and "fraction" in err, err


def test_a_series_longer_than_the_recorded_cap_is_refused(
        exported: dict[str, Path], tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    def long(data: dict[str, Any]) -> None:
        half = MAX_SERIES_POINTS // 2 + 1
        record(data, "chebyshev", "ecdf_abs_error")["metric"]["series"] = {
            "eps": [1e-3] * half, "fraction": [1.0] * half}

    err = refused(tampered(exported["file"], tmp_path / "long.json", long), tmp_path, capsys)
    assert "field metric.series" in err and str(MAX_SERIES_POINTS) in err, err


def test_a_huge_per_case_seed_is_refused(
        exported: dict[str, Path], tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    def seed(data: dict[str, Any]) -> None:
        record(data, "chebyshev", "mae")["metric"]["per_case"]["seed"] = 10**4000

    err = refused(tampered(exported["file"], tmp_path / "seed.json", seed), tmp_path, capsys)
    assert "field metric.per_case" in err and "seed" in err and len(err) < 1000, err


@pytest.mark.parametrize(("field", "value"), [("wall_time_s", 1e308), ("fit_time_s", 1e6)])
def test_times_no_cell_takes_are_refused(
        exported: dict[str, Path], tmp_path: Path, capsys: pytest.CaptureFixture[str],
        field: str, value: float) -> None:
    def slow(data: dict[str, Any]) -> None:
        record(data, "chebyshev", "mae")["provenance"][field] = value

    err = refused(tampered(exported["file"], tmp_path / "slow.json", slow), tmp_path, capsys)
    assert f"field provenance.{field}" in err, err


def test_the_untampered_export_imports(exported: dict[str, Path], tmp_path: Path) -> None:
    store = tmp_path / "s.sqlite"
    assert main(["import", str(exported["file"]), "--store", str(store)]) == 0
    with Store(store, readonly=True) as s:
        assert s.count_cells() == 6
    assert json.loads(exported["file"].read_text())["suite"] == "tiny"


def rows_of(data: dict[str, Any], approximator: str) -> list[dict[str, Any]]:
    return [r for r in data["records"] if r["cell"]["approximator"] == approximator]


def test_two_reference_rows_are_refused_by_import(
        exported: dict[str, Path], tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    def two(data: dict[str, Any]) -> None:
        for r in rows_of(data, "chebyshev"):
            r["cell"]["reference"] = True

    err = refused(tampered(exported["file"], tmp_path / "two.json", two), tmp_path, capsys)
    assert "2 reference configurations" in err and "chebyshev" in err, err


def test_a_reference_moved_to_another_row_is_refused_by_import(
        exported: dict[str, Path], tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    def moved(data: dict[str, Any]) -> None:
        for r in data["records"]:
            r["cell"]["reference"] = r["cell"]["approximator"] == "chebyshev"

    err = refused(tampered(exported["file"], tmp_path / "moved.json", moved), tmp_path, capsys)
    assert "'chebyshev'" in err and "'newton'" in err, err


def test_a_reference_other_than_the_stored_one_is_refused(
        exported: dict[str, Path], tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """A file without its suite names its reference freely: the store's must agree."""
    def anonymous(data: dict[str, Any]) -> None:
        del data["suite_definition"], data["suite_hash"]
        for r in data["records"]:
            r["cell"]["reference"] = r["cell"]["approximator"] == "chebyshev"

    store = tmp_path / "target.sqlite"
    assert main(["import", str(exported["file"]), "--store", str(store)]) == 0
    capsys.readouterr()
    with Store(store, readonly=True) as s:
        before = s.count_cells()
    path = tampered(exported["file"], tmp_path / "anon.json", anonymous)
    assert main(["import", str(path), "--store", str(store)]) == 2
    err = capsys.readouterr().err
    assert "store measures suite 'tiny' against newton" in err, err
    with Store(store, readonly=True) as s:
        assert s.count_cells() == before


def test_a_kind_forged_to_learned_is_refused(
        exported: dict[str, Path], tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    def learned(data: dict[str, Any]) -> None:
        for r in rows_of(data, "euler-lotka"):
            r["cell"]["approximator_kind"] = "learned"

    err = refused(tampered(exported["file"], tmp_path / "kind.json", learned), tmp_path,
                  capsys)
    assert "field cell.approximator_kind" in err and "numeric approximator" in err, err


@pytest.mark.parametrize(("field", "value"), [("approximator_version", "999"),
                                              ("task_version", "999"),
                                              ("approximator_version", "1-forged")])
def test_a_version_no_release_has_is_refused(
        exported: dict[str, Path], tmp_path: Path, capsys: pytest.CaptureFixture[str],
        field: str, value: str) -> None:
    def bump(data: dict[str, Any]) -> None:
        for r in rows_of(data, "chebyshev"):
            r["cell"][field] = value

    err = refused(tampered(exported["file"], tmp_path / "v.json", bump), tmp_path, capsys)
    assert f"field cell.{field}" in err and ("'999'" in err or "not comparable" in err), err


def test_an_older_task_version_still_imports(exported: dict[str, Path], tmp_path: Path
                                             ) -> None:
    """Rows of an earlier release (a contribution made before a task's bump) are fine:
    their cells have keys of their own."""
    def older(data: dict[str, Any]) -> None:
        for r in data["records"]:
            if r["cell"]["task"] == "accuracy":
                r["cell"]["task_version"] = "1"

    path = tampered(exported["file"], tmp_path / "older.json", older)
    assert main(["import", str(path), "--store", str(tmp_path / "s.sqlite")]) == 0


def test_a_forged_kind_is_refused_as_a_contribution(
        exported: dict[str, Path], tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    def learned(data: dict[str, Any]) -> None:
        for r in rows_of(data, "euler-lotka"):
            r["cell"]["approximator_kind"] = "learned"

    target = tmp_path / "c" / "mallory" / "tiny.json"
    target.parent.mkdir(parents=True)
    tampered(exported["file"], target, learned)
    assert main(["publish", "--store", str(exported["store"]), "--out", str(tmp_path / "out"),
                 "--contributed", str(tmp_path / "c")]) == 2
    err = capsys.readouterr().err
    assert "cell.approximator_kind" in err and "mallory" in err, err


def test_a_reason_with_control_characters_stored_earlier_publishes_escaped_and_imports(
        exported: dict[str, Path], tmp_path: Path) -> None:
    """A store written before reasons were escaped where recorded: its boards show the
    reason as text, and import it back."""
    from lsbench.storage.records import FailureRecord

    with Store(exported["store"], readonly=True) as s:
        records = list(s.records())
    failed = next(r for r in records if r.cell.approximator == "euler-lotka"
                  and r.cell.task == "accuracy")
    raw = "ValueError: \x1b[2J\x1b]0;owned\x07 \u202egnp.exe"
    failure = FailureRecord(cell=failed.cell, provenance=failed.provenance,
                            error_type="ValueError", reason="x").model_copy(
                                update={"reason": raw})  # unvalidated, as stored before
    store = tmp_path / "old.sqlite"
    with Store(store) as s:
        cells: dict[str, list[Any]] = {}
        for r in records:
            if r.cell.key() != failed.cell.key():
                cells.setdefault(r.cell.key(), []).append(r)
        for cell in cells.values():
            s.write_cell(cell)
        s.write_cell([failure])
    out = tmp_path / "out"
    assert main(["publish", "--store", str(store), "--out", str(out)]) == 0
    for name in ("README.md", "index.html", "results.csv", "results.json"):
        text = (out / "tiny" / name).read_text()
        assert "\x1b" not in text and "\u202e" not in text and "\\u001b" not in text, name
    assert "owned" in (out / "tiny" / "README.md").read_text()
    assert main(["import", str(out / "tiny" / "results.json"), "--store",
                 str(tmp_path / "back.sqlite")]) == 0
