"""lsbench compare: ratios, the paired Wilcoxon test on per-case values, the fallback."""

from __future__ import annotations

import json
from datetime import UTC, datetime
from pathlib import Path

import numpy as np
import pytest
from scipy.stats import wilcoxon

from lsbench.cli import main
from lsbench.components import MetricSpec
from lsbench.errors import InputError
from lsbench.report.compare import NOT_TESTED, compare_records, paired_test
from lsbench.storage.provenance import environment
from lsbench.storage.records import CellInfo, Metric, MetricRecord, Provenance
from lsbench.storage.store import Store

PROVENANCE = Provenance(environment=environment(), options={}, wall_time_s=0.1,
                        timestamp=datetime(2026, 1, 1, tzinfo=UTC))
# A mean of per-case values (MAE): compared by the Wilcoxon signed-rank test.
DECLARATIONS = {"accuracy": (MetricSpec("mae", "MAE", unit="1/time", primary=True,
                                        split="test"),)}


def record(name: str, value: float, per_case: np.ndarray | None = None, seed: int = 0,
           suite: str = "s") -> MetricRecord:
    cell = CellInfo(suite=suite, task="accuracy", task_version="1", approximator=name,
                    approximator_version="1", approximator_kind="numeric", options_hash="o",
                    dataset_hash="d", seed=seed, reference=False)
    series = None if per_case is None else {"per_case": tuple(per_case.tolist())}
    metric = Metric(name="mae", value=value, split="test", series=series)
    return MetricRecord(cell=cell, provenance=PROVENANCE, metric=metric)


def test_paired_test_is_scipys_wilcoxon() -> None:
    rng = np.random.default_rng(0)
    a = rng.random(30)
    b = a + 0.05 + 0.01 * rng.standard_normal(30)
    assert paired_test(a, b) == pytest.approx(wilcoxon(a, b).pvalue)
    assert paired_test(a, b) < 1e-4
    assert paired_test(a, a) == 1.0
    with pytest.raises(ValueError, match="equal"):
        paired_test(a, b[:-1])


def test_per_case_values_are_paired_and_tested() -> None:
    rng = np.random.default_rng(1)
    cases = rng.random(40) * 1e-3
    a = [record("x", float(cases.mean()), cases)]
    better = cases * 0.5
    b = [record("x", float(better.mean()), better)]
    (row,) = compare_records(a, b, DECLARATIONS)
    assert row.ratio == pytest.approx(0.5) and row.pairs == 40
    assert row.p_value is not None and row.p_value < 0.05 and row.verdict == "B better"
    (same,) = compare_records(a, a, DECLARATIONS)
    assert same.verdict == "no significant difference" and same.p_value == 1.0


def test_without_per_case_values_nothing_is_tested() -> None:
    (row,) = compare_records([record("x", 2.0)], [record("x", 1.0)], DECLARATIONS)
    assert row.ratio == 0.5 and row.p_value is None and row.verdict == NOT_TESTED
    rows = compare_records([record("x", 2.0)], [record("y", 1.0)], DECLARATIONS)
    assert [r.verdict for r in rows] == ["only in A", "only in B"]


def test_cli_compares_two_stores_and_two_suites(tmp_path: Path,
                                                capsys: pytest.CaptureFixture[str]) -> None:
    cases = np.linspace(1e-4, 1e-3, 25)
    a_path, b_path = tmp_path / "a.sqlite", tmp_path / "b.sqlite"
    with Store(a_path) as a, Store(b_path) as b:
        a.write_cell([record("x", 1e-3, cases)])
        a.write_cell([record("x", 2e-3, cases * 2, suite="t")])
        b.write_cell([record("x", 2e-3, cases * 2)])
    assert main(["compare", str(a_path), str(b_path), "--json"]) == 0
    rows = {r["task"]: r for r in json.loads(capsys.readouterr().out)}
    # Two suites in A: each row names its suite.
    assert rows["t: accuracy"]["verdict"] == "only in A"
    row = rows["s: accuracy"]
    assert row["ratio"] == pytest.approx(2.0) and row["verdict"] == "B worse"
    assert main(["compare", "s", "t", "--store", str(a_path), "--format", "csv"]) == 0
    out = capsys.readouterr().out
    assert out.splitlines()[0].startswith("task,approximator,metric,better,a,b,ratio")
    assert "B worse" in out
    assert main(["compare", str(a_path), "nope", "--store", str(a_path)]) == 2
    assert "not a store file" in capsys.readouterr().err


def test_compare_refuses_runs_on_different_datasets(tmp_path: Path,
                                                   capsys: pytest.CaptureFixture[str]) -> None:
    cases = np.linspace(1e-4, 1e-3, 25)
    a = [record("x", 1e-3, cases)]
    other = record("x", 2e-3, cases * 2)
    b = [other.model_copy(update={"cell": other.cell.model_copy(
        update={"dataset_hash": "e" * 32})})]
    with pytest.raises(InputError, match=r"A and B ran 'accuracy' on different datasets "
                                         r"\(dataset_hash d in A, eeeeeeeeeeee in B"):
        compare_records(a, b, DECLARATIONS)
    a_path, b_path = tmp_path / "a.sqlite", tmp_path / "b.sqlite"
    with Store(a_path) as sa, Store(b_path) as sb:
        sa.write_cell(a)
        sb.write_cell(b)
    assert main(["compare", str(a_path), str(b_path)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "different datasets" in err[0]
