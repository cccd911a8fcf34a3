"""compare judges each metric by the test that fits it, in its declared direction:
a max by the extremes of the same cases, a bias (no better direction) as differing."""

from __future__ import annotations

from datetime import UTC, datetime
from typing import Literal

import numpy as np

from lsbench.components import MetricSpec, PerCase
from lsbench.report.compare import TESTS, Comparison, compare_records
from lsbench.storage.provenance import environment
from lsbench.storage.records import CellInfo, Metric, MetricRecord, Provenance

PROVENANCE = Provenance(environment=environment(), options={}, wall_time_s=0.1,
                        timestamp=datetime(2026, 1, 1, tzinfo=UTC))
DECLARATIONS = {"accuracy": (
    MetricSpec("max_abs", "max |e|", unit="1/time", split="shifted"),
    MetricSpec("mae", "MAE", unit="1/time", primary=True, split="shifted"),
    MetricSpec("p95_abs", "P95 |e|", unit="1/time", split="shifted"),
    MetricSpec("bias", "bias", unit="1/time", better="none", split="shifted"))}


def cell(seed: int = 0) -> CellInfo:
    return CellInfo(suite="s", task="accuracy", task_version="1", approximator="fno",
                    approximator_version="1", approximator_kind="learned", options_hash="o",
                    dataset_hash="d", seed=seed, reference=False, config_hash="c")


def accuracy(errors: np.ndarray, *,
             better: Literal["lower", "higher"] = "lower") -> list[MetricRecord]:
    """One accuracy cell as the task writes it: MAE with the per-case |e|, max and P95 |e|
    without (they borrow MAE's), the bias with the per-case signed errors."""
    absolute = np.abs(errors)
    metrics = [
        Metric(name="mae", value=float(absolute.mean()), split="shifted", better=better,
               per_case=PerCase.encode("abs_error", absolute)),
        Metric(name="max_abs", value=float(absolute.max()), split="shifted", better=better),
        Metric(name="p95_abs", value=float(np.quantile(absolute, 0.95)), split="shifted"),
        Metric(name="bias", value=float(errors.mean()), split="shifted", better="none",
               per_case=PerCase.encode("mean", errors))]
    return [MetricRecord(cell=cell(), provenance=PROVENANCE, metric=m) for m in metrics]


def by_metric(a: np.ndarray, b: np.ndarray) -> dict[str, Comparison]:
    return {r.metric: r for r in compare_records(accuracy(a), accuracy(b), DECLARATIONS)}


def test_a_larger_max_is_never_b_better_though_every_other_case_is_smaller() -> None:
    rng = np.random.default_rng(3)
    a = rng.uniform(1e-3, 2e-3, 400)
    b = a * 0.3
    b[17] = 0.333  # one case far worse than anything A has: B's max is larger
    rows = by_metric(a, b)
    mae, worst = rows["shifted/mae"], rows["shifted/max_abs"]
    assert mae.verdict == "B better"  # the per-case test: most cases are better
    assert worst.a is not None and worst.b is not None
    assert worst.b > worst.a and worst.verdict == "B worse"
    assert worst.p_value is None and worst.test == TESTS["extreme"]


def test_an_equal_max_is_the_same_and_a_smaller_one_b_better() -> None:
    a = np.linspace(1e-4, 1e-2, 200)
    b = a.copy()
    b[:100] *= 0.5  # the max case unchanged
    assert by_metric(a, b)["shifted/max_abs"].verdict == "same"
    c = a * 2.0
    assert by_metric(c, a)["shifted/max_abs"].verdict == "B better"


def test_a_bias_that_the_paired_test_separates_differs() -> None:
    rng = np.random.default_rng(5)
    a = rng.normal(0.0, 1e-3, 300)
    b = a + 5e-4  # shifted: the paired test rejects
    row = by_metric(a, b)["shifted/bias"]
    assert row.p_value is not None and row.p_value < 1e-10
    assert row.verdict == "differs"
    same = by_metric(a, a)["shifted/bias"]
    assert same.verdict == "no significant difference"


def test_better_is_the_declared_direction_not_the_records() -> None:
    a = np.linspace(1e-4, 1e-3, 100)
    declared = {"accuracy": (MetricSpec("mae", "MAE", better="higher", primary=True,
                                        split="shifted"),)}
    (row,) = compare_records(accuracy(a, better="lower"), accuracy(a * 2.0, better="lower"),
                             declared)
    assert row.better == "higher" and row.verdict == "B better"


def test_a_quantile_is_bootstrapped_in_its_own_direction() -> None:
    a = np.linspace(1e-4, 1e-3, 300)
    b = a * 0.5
    b[-30:] = a[-30:] * 3.0  # the top 10 % worse: P95 larger, most cases smaller
    row = by_metric(a, b)["shifted/p95_abs"]
    assert row.test == TESTS["quantile"] and row.p_value is not None
    assert row.verdict == "B worse"
