"""compare tests the statistics of |e| (max |e|, RMSE, ...) on the per-case |e| their
split's records carry, and at 80 columns keeps p and the verdict on one line."""

from __future__ import annotations

import json
from datetime import UTC, datetime
from pathlib import Path

import numpy as np
import pytest

from lsbench.cli import main
from lsbench.cli.compare import _table
from lsbench.components import MetricSpec, PerCase
from lsbench.render import render_text
from lsbench.report.compare import NOT_TESTED, compare_records
from lsbench.storage.provenance import environment
from lsbench.storage.records import CellInfo, Metric, MetricRecord, Provenance
from lsbench.storage.store import Store

PROVENANCE = Provenance(environment=environment(), options={}, wall_time_s=0.1,
                        timestamp=datetime(2026, 1, 1, tzinfo=UTC))
DECLARATIONS = {"accuracy": (
    MetricSpec("max_abs", "max |e|", unit="1/time", primary=True, split="test"),
    MetricSpec("mae", "MAE", unit="1/time", split="test"))}


def records(name: str, scale: float, *, seed: int = 0,
            with_errors: bool = True) -> list[MetricRecord]:
    """An accuracy cell as the task writes it: max_abs without per-case values, mae with
    the per-case |e| of the split."""
    cell = CellInfo(suite="s", task="accuracy", task_version="1", approximator=name,
                    approximator_version="1", approximator_kind="numeric", options_hash=name,
                    dataset_hash="d", seed=seed, reference=False, config_hash=name)
    cases = np.linspace(1e-4, 1e-3, 30) * scale
    per_case = PerCase.encode("abs_error", cases) if with_errors else None
    return [MetricRecord(cell=cell, provenance=PROVENANCE, metric=Metric(
                name="max_abs", value=float(cases.max()), split="test")),
            MetricRecord(cell=cell, provenance=PROVENANCE, metric=Metric(
                name="mae", value=float(cases.mean()), split="test", per_case=per_case))]


def test_max_abs_is_compared_exactly_on_the_splits_per_case_errors() -> None:
    rows = {r.metric: r for r in compare_records(records("krr-laplace", 1.0),
                                                 records("krr-laplace", 0.5), DECLARATIONS)}
    row = rows["test/max_abs"]
    # A max is one case's value: the two maxima of the same 30 cases, no rank test.
    assert row.verdict == "B better" and row.pairs == 30 and row.p_value is None
    assert row.test.startswith("exact")
    assert rows["test/mae"].p_value is not None
    assert row.ratio == pytest.approx(0.5)


def test_without_any_per_case_values_max_abs_is_still_not_tested() -> None:
    rows = {r.metric: r for r in compare_records(
        records("x", 1.0, with_errors=False), records("x", 0.5, with_errors=False),
        DECLARATIONS)}
    assert rows["test/max_abs"].verdict == NOT_TESTED and rows["test/max_abs"].pairs == 0


def _text(width: int, *names: str) -> list[str]:
    a = [r for name in names for r in records(name, 1.0)]
    b = [r for name in names for r in records(name, 1.0 if name == names[0] else 0.5)]
    table = _table(compare_records(a, b, DECLARATIONS), "before.sqlite", "after.sqlite")
    return render_text(table, width).splitlines()


def test_at_80_columns_p_is_kept_and_the_verdict_is_one_line() -> None:
    lines = _text(80, "gp-profile[nu=2.5]", "krr-laplace")
    header = lines[1].split()
    assert "p" in header and "verdict" in header
    body = [line for line in lines[3:] if line.startswith(("gp-profile", "krr-laplace"))]
    assert len(body) == 4, lines  # one line per row: nothing wrapped
    assert any(line.startswith("Tests: Wilcoxon") for line in lines)  # named in the note
    assert all(len(line) <= 80 for line in lines if not line.startswith("(not shown"))
    assert any(line.endswith("not significant") for line in body)
    assert "task accuracy" in lines[0]


def test_pairs_and_the_ratio_go_before_p() -> None:
    lines = _text(80, "gp-profile[nu=2.5]", "krr-laplace")
    assert any(line.startswith("(not shown at 80 columns: B / A, pairs;")
               for line in lines)
    wide = _text(140, "gp-profile[nu=2.5]", "krr-laplace")
    assert {"p", "pairs", "B", "/", "A"} <= set(wide[1].split())


def test_json_keeps_the_verdict_as_worded(tmp_path: Path,
                                          capsys: pytest.CaptureFixture[str]) -> None:
    a_path, b_path = tmp_path / "a.sqlite", tmp_path / "b.sqlite"
    with Store(a_path) as a, Store(b_path) as b:
        a.write_cell(records("krr-laplace", 1.0))
        b.write_cell(records("krr-laplace", 1.0))
    assert main(["compare", str(a_path), str(b_path), "--json", "--all-metrics"]) == 0
    rows = json.loads(capsys.readouterr().out)
    assert {r["metric"]: r["verdict"] for r in rows} == {
        "test/mae": "no significant difference", "test/max_abs": "same"}
    assert {r["metric"]: r["pairs"] for r in rows} == {"test/mae": 30, "test/max_abs": 30}
