"""The paired test of an RMS and the RMS itself with values near float64's limits: a
stored value near 1.7e308 is legal (finite), and its square is past float64's range."""

from __future__ import annotations

import math
from datetime import UTC, datetime

import numpy as np
import pytest

from lsbench.components import MetricSpec, PerCase
from lsbench.report.compare import TESTS, compare_records
from lsbench.report.stats import safe_rms, wilcoxon_pvalue, wilcoxon_pvalue_of_squares
from lsbench.storage.provenance import environment
from lsbench.storage.records import CellInfo, Metric, MetricRecord, Provenance

HUGE = 1.7e308
PROVENANCE = Provenance(environment=environment(), options={}, wall_time_s=0.1,
                        timestamp=datetime(2026, 1, 1, tzinfo=UTC))
CELL = CellInfo(suite="s", task="accuracy", task_version="1", approximator="fno",
                approximator_version="1", approximator_kind="learned", options_hash="o",
                dataset_hash="d", seed=0, reference=False, config_hash="c")


def test_squares_past_float64_are_tested_with_every_case() -> None:
    # Every case has a**2 > b**2, so the exact two-sided p of n = 10 untied pairs is
    # 2 / 2**10 whatever the ranks. Squaring the huge values overflows (the old code
    # failed, or dropped those cases); scaling every value down before squaring would
    # make the tiny cases' differences zero and drop them instead.
    a = np.array([HUGE, 1.6e308, 1.5e308, 1e200, 1e-3, 2e-3, 3e-3, 4e-3, 1e-200, 5e-324])
    b = a * 0.5
    b[-1] = 0.0  # 5e-324 halves to 0.0 in float64 (and 0 < 5e-324 still)
    assert wilcoxon_pvalue_of_squares(a, b) == pytest.approx(2 / 2**10, rel=1e-12)
    # The other direction, and NaN pairs dropped as wilcoxon_pvalue drops them.
    with_nan = np.append(b, np.nan), np.append(a, 1.0)
    assert wilcoxon_pvalue_of_squares(*with_nan) == pytest.approx(2 / 2**10, rel=1e-12)


@pytest.mark.parametrize("factor", [2.0 ** 1000, 2.0 ** -1000])
def test_the_exact_path_agrees_with_plain_squares(factor: float) -> None:
    # Scaling every value by a power of two changes no rank: the p-value of values whose
    # squares overflow (or underflow) is the p-value of the plain values' squares.
    rng = np.random.default_rng(7)
    for n in (12, 80):  # scipy's exact and normal-approximation branches
        a = rng.uniform(0.1, 1.0, n)
        b = a * rng.uniform(0.7, 1.2, n)
        b[:3] = a[:3]  # zero differences, dropped by the test
        plain = wilcoxon_pvalue(np.square(a), np.square(b))
        assert 0.0 < plain < 1.0
        assert wilcoxon_pvalue_of_squares(a * factor, b * factor) == pytest.approx(
            plain, rel=1e-12)
        assert wilcoxon_pvalue_of_squares(a, b) == pytest.approx(plain, rel=1e-12)


def test_safe_rms_of_huge_and_tiny_values() -> None:
    assert safe_rms([HUGE, HUGE, HUGE]) == pytest.approx(HUGE, rel=1e-15)
    assert safe_rms([HUGE, -HUGE]) == pytest.approx(HUGE, rel=1e-15)
    assert safe_rms([3e-200, 4e-200]) == pytest.approx(math.sqrt(12.5) * 1e-200, rel=1e-15)
    assert safe_rms([3.0, 4.0]) == pytest.approx(math.sqrt(12.5), rel=1e-15)
    assert safe_rms([0.0, 0.0]) == 0.0
    with pytest.raises(ValueError, match="values is empty"):
        safe_rms([])


def test_compare_judges_an_rmse_of_huge_per_case_errors() -> None:
    declarations = {"accuracy": (MetricSpec("rmse", "RMSE", unit="1/time", primary=True,
                                            split="shifted"),)}

    def records(errors: np.ndarray) -> list[MetricRecord]:
        return [MetricRecord(cell=CELL, provenance=PROVENANCE, metric=Metric(
            name="rmse", value=safe_rms(errors.tolist()), split="shifted", better="lower",
            per_case=PerCase.encode("abs_error", errors)))]

    a = np.linspace(1e307, HUGE, 40)
    (row,) = compare_records(records(a), records(a * 0.5), declarations)
    assert row.test == TESTS["rms"] and row.pairs == 40
    assert row.p_value is not None and row.p_value < 1e-6
    assert row.verdict == "B better"
    assert row.a == pytest.approx(safe_rms(a.tolist()), rel=1e-12)
