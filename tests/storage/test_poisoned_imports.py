"""Imports cannot poison a store: values bounded by what their metric can be, whole-file
validation before the first write, and boards that survive hostile values already stored."""

from __future__ import annotations

import base64
import json
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from importkit import refused, tampered

from lsbench.cli import main
from lsbench.components import PerCase
from lsbench.plugins import get_registry
from lsbench.report.leaderboard import board_rows
from lsbench.storage.records import MetricRecord, parse_record
from lsbench.storage.store import Store

HUGE = 1.7e308


def ok_records(data: dict[str, Any]) -> list[dict[str, Any]]:
    return [r for r in data["records"] if r["status"] == "ok"]


def with_per_case(data: dict[str, Any]) -> dict[str, Any]:
    """The first record whose per-case values are |e| (bounded below by 0)."""
    return next(r for r in ok_records(data) if r["metric"]["per_case"]
                and r["metric"]["per_case"]["kind"] == "abs_error")


def packed(values: list[float]) -> str:
    return base64.b64encode(np.asarray(values, dtype="<f8").tobytes()).decode("ascii")


def test_huge_values_and_per_case_values_are_refused(
        published: dict[str, Path], tmp_path: Path,
        capsys: pytest.CaptureFixture[str]) -> None:
    def poison(data: dict[str, Any]) -> None:
        for record in ok_records(data):
            record["metric"]["value"] = HUGE
            pc = record["metric"]["per_case"]
            if pc:
                pc["data"] = packed([HUGE] * pc["count"])

    err = refused(tampered(published["results"], tmp_path / "huge.json", poison), tmp_path,
                  capsys)
    assert "field metric.value" in err and "1e+300" in err, err


@pytest.mark.parametrize(("value", "why"), [(-1.0, "at least 0"), (HUGE, "1e+300")])
def test_a_per_case_value_beyond_its_kind_is_refused(
        published: dict[str, Path], tmp_path: Path,
        capsys: pytest.CaptureFixture[str], value: float, why: str) -> None:
    def poison(data: dict[str, Any]) -> None:
        pc = with_per_case(data)["metric"]["per_case"]
        pc["data"] = packed([value] * pc["count"])

    err = refused(tampered(published["results"], tmp_path / "neg.json", poison), tmp_path,
                  capsys)
    assert "field metric.per_case" in err and why in err, err


def test_a_negative_count_is_refused(published: dict[str, Path], tmp_path: Path,
                                     capsys: pytest.CaptureFixture[str]) -> None:
    def poison(data: dict[str, Any]) -> None:
        next(r for r in ok_records(data) if r["metric"]["name"] == "n_cases")[
            "metric"]["value"] = -3.0

    err = refused(tampered(published["results"], tmp_path / "count.json", poison), tmp_path,
                  capsys)
    assert "field metric.value" in err and "n_cases" in err, err


def test_a_per_case_length_that_disagrees_with_the_cell_is_refused(
        published: dict[str, Path], tmp_path: Path,
        capsys: pytest.CaptureFixture[str]) -> None:
    def shorten(data: dict[str, Any]) -> None:
        pc = with_per_case(data)["metric"]["per_case"]
        pc["data"], pc["count"] = packed([0.0] * (pc["count"] - 1)), pc["count"] - 1

    err = refused(tampered(published["results"], tmp_path / "short.json", shorten), tmp_path,
                  capsys)
    assert "field metric.per_case.count" in err and "n_cases" in err, err


def test_an_aggregate_that_its_per_case_values_do_not_give_is_refused(
        published: dict[str, Path], tmp_path: Path,
        capsys: pytest.CaptureFixture[str]) -> None:
    data = json.loads(published["results"].read_text())
    index = data["records"].index(with_per_case(data))

    def inflate(data: dict[str, Any]) -> None:
        data["records"][index]["metric"]["value"] += 1e-3

    err = refused(tampered(published["results"], tmp_path / "agg.json", inflate), tmp_path,
                  capsys)
    assert f"record {index}, field metric.value" in err and "recomputed" in err, err


def test_a_seed_beyond_the_suite_schema_is_refused_before_any_write(
        published: dict[str, Path], tmp_path: Path,
        capsys: pytest.CaptureFixture[str]) -> None:
    def last_seed(data: dict[str, Any]) -> None:
        data["records"][-1]["cell"]["seed"] = 2**63

    err = refused(tampered(published["results"], tmp_path / "seed.json", last_seed), tmp_path,
                  capsys)
    assert "seed" in err and "OverflowError" not in err, err


def stored_with(tmp_path: Path, published: Path, values: Any,
                value: float = HUGE) -> Path:
    """A store holding the published records with every per-case value replaced (as an
    older lsbench's import would have let in), written past the import's checks."""
    store = tmp_path / "poisoned.sqlite"
    data = json.loads(published.read_text())
    cells: dict[str, list[Any]] = {}
    for raw in data["records"]:
        record = parse_record(raw)
        if isinstance(record, MetricRecord) and record.metric.per_case is not None:
            pc = record.metric.per_case
            metric = record.metric.model_copy(update={
                "value": value, "per_case": PerCase.encode(pc.kind, values(pc.count))})
            record = record.model_copy(update={"metric": metric})
        elif isinstance(record, MetricRecord):
            record = record.model_copy(update={"metric": record.metric.model_copy(
                update={"value": value})})
        cells.setdefault(record.cell.key(), []).append(record)
    for seed in (0, 1, 2):  # the same huge values on three seeds
        with Store(store) as s:
            for records in cells.values():
                s.write_cell([r.model_copy(update={"cell": r.cell.model_copy(
                    update={"seed": seed})}) for r in records])
    return store


def test_boards_survive_huge_values_already_stored(
        published: dict[str, Path], tmp_path: Path,
        capsys: pytest.CaptureFixture[str]) -> None:
    store = stored_with(tmp_path, published["results"], lambda n: [HUGE] * n)
    with Store(store, readonly=True) as s:
        rows = board_rows(s.records(), get_registry().metric_declarations())
    assert rows and all(not np.isnan(v) for r in rows for v in r.metrics.values())
    assert main(["leaderboard", "--store", str(store), "--suite", "imp"]) == 0
    out = capsys.readouterr()
    assert "internal error" not in out.err
    assert main(["publish", "--store", str(store), "--out", str(tmp_path / "out")]) == 0
    assert main(["compare", str(published["store"]), str(store)]) in (0, 1)
    assert "internal error" not in capsys.readouterr().err


def test_all_nan_per_case_values_show_no_finite_values(
        published: dict[str, Path], tmp_path: Path,
        capsys: pytest.CaptureFixture[str]) -> None:
    store = stored_with(tmp_path, published["results"], lambda n: [float("nan")] * n,
                        value=0.5)
    assert main(["leaderboard", "--store", str(store), "--suite", "imp"]) == 0
    out = capsys.readouterr()
    assert "internal error" not in out.err and "no finite values" in out.out, out


def test_a_generic_kind_aggregate_is_its_own_values_statistic() -> None:
    # Two metrics of one kind in one cell and split (offset and predicted_offset are both
    # medians over plants): each is checked against its own per-case values.
    from storeutil import metric_record

    from lsbench.components import Metric, PerCase
    from lsbench.storage.bounds import verify_values

    def record(name: str, value: float, values: list[float], kind: str) -> MetricRecord:
        return metric_record(Metric(name=name, value=value, unit="1/time", better="none",
                                    per_case=PerCase.encode(kind, values)))

    honest = [record("offset", 2.0, [1.0, 2.0, 9.0], "median"),
              record("predicted_offset", 5.0, [4.0, 5.0, 6.0], "median"),
              record("agreement", 0.5, [0.0, 1.0, float("nan")], "share")]
    assert verify_values(honest, {}) is None
    inflated = [*honest[:2], record("agreement", 0.75, [0.0, 1.0, float("nan")], "share")]
    problem = verify_values(inflated, {})
    assert problem is not None and problem[0] == 2 and "recomputed" in problem[2]
    beyond = [record("agreement", 1.5, [1.5, 1.5], "share")]
    problem = verify_values(beyond, {})
    assert problem is not None and "share values are at most 1" in problem[2]
