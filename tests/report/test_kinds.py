"""The generic per-case kinds the board recomputes (mean, median, p5, p95, share) and the
rank tests a task declares (MetricSpec.rank_test / rank_on)."""

from __future__ import annotations

from collections.abc import Sequence
from datetime import UTC, datetime

import numpy as np
import pytest

from lsbench.components import MetricSpec
from lsbench.report import stats
from lsbench.report.leaderboard import BoardRow, board_rows, ranking_summary
from lsbench.storage.provenance import environment
from lsbench.storage.records import CellInfo, Metric, MetricRecord, PerCase, Provenance

PROVENANCE = Provenance(environment=environment(), options={}, wall_time_s=0.1,
                        timestamp=datetime(2026, 1, 1, tzinfo=UTC))


def cell(approximator: str, task: str = "t", seed: int = 0) -> CellInfo:
    return CellInfo(suite="s", task=task, task_version="1", approximator=approximator,
                    approximator_version="1", approximator_kind="numeric",
                    options_hash="o", dataset_hash="d", seed=seed,
                    reference=approximator == "ref")


def record(approximator: str, name: str, kind: str | None, values: Sequence[float] | float,
           *, task: str = "t", split: str | None = None, better: str = "lower",
           seed: int = 0, value: float = 123.0) -> MetricRecord:
    per_case = None if kind is None else PerCase.encode(kind, np.asarray(values, float))
    return MetricRecord(cell=cell(approximator, task, seed), provenance=PROVENANCE,
                        metric=Metric(name=name, value=value, split=split, better=better,
                                      per_case=per_case))


def rows(records: Sequence[MetricRecord], declared: Sequence[MetricSpec] = (),
         task: str = "t") -> list[BoardRow]:
    return board_rows(records, {task: tuple(declared)})


VALUES = np.array([0.1, 0.4, 0.2, 0.9, 0.5, 0.3, 0.8, 0.05, 0.6, 0.7, np.nan])


@pytest.mark.parametrize(("kind", "expected"), [
    ("mean", float(np.nanmean(VALUES))),
    ("median", float(np.nanmedian(VALUES))),
    ("p5", float(np.nanquantile(VALUES, 0.05))),
    ("p95", float(np.nanquantile(VALUES, 0.95))),
])
def test_location_kinds_are_recomputed_with_a_bootstrap_interval(kind: str,
                                                                 expected: float) -> None:
    (row,) = rows([record("a", "m", kind, VALUES)])
    # The stored value (123) is not what the board shows: the per-case values are.
    assert row.metrics["m"] == pytest.approx(expected)
    lo, hi = row.intervals["m"]
    assert lo <= expected <= hi and lo < hi
    assert row.cases["m"] == 10  # the NaN is not a case
    statistic = {"mean": "mean", "median": "median", "p5": "p5", "p95": "p95"}[kind]
    ci = stats.bootstrap_interval([VALUES], statistic)
    assert (lo, hi) == (ci.lo, ci.hi)


def test_median_and_p5_are_named_statistics() -> None:
    x = np.arange(1.0, 101.0)
    assert stats.STATISTICS["median"](x) == pytest.approx(50.5)
    assert stats.STATISTICS["p5"](x) == pytest.approx(np.quantile(x, 0.05))
    ci = stats.bootstrap_interval([x], "median")
    assert ci.lo < 50.5 < ci.hi


def test_a_share_of_outcomes_is_bootstrapped_as_any_share() -> None:
    # One interval method per column, whatever the values: 0/1 outcomes are not switched
    # to the Wilson interval (issue 30 §4).
    outcomes = [1.0] * 17 + [0.0] * 3 + [np.nan]
    (row,) = rows([record("a", "agreement", "share", outcomes, better="higher")])
    ci = stats.bootstrap_interval([np.asarray(outcomes)], "mean")
    assert row.metrics["agreement"] == pytest.approx(0.85)
    assert row.intervals["agreement"] == (ci.lo, ci.hi)
    wilson = stats.wilson_interval(17, 20)
    assert row.intervals["agreement"] != (wilson.lo, wilson.hi)
    assert row.cases["agreement"] == 20


def test_a_share_of_fractions_bootstraps_over_the_units() -> None:
    fractions = [1.0, 0.8, 0.6, 1.0, 0.4, 1.0, 0.2, 1.0]  # per plant: not 0/1
    (row,) = rows([record("a", "agreement", "share", fractions, better="higher")])
    ci = stats.bootstrap_interval([np.asarray(fractions)], "mean")
    assert row.metrics["agreement"] == pytest.approx(np.mean(fractions))
    assert row.intervals["agreement"] == (ci.lo, ci.hi)
    wilson = stats.wilson_interval(6, 8)  # what treating them as outcomes would claim
    assert row.intervals["agreement"] != (wilson.lo, wilson.hi)


def test_several_seeds_bootstrap_stratified_over_seeds() -> None:
    a, b = np.linspace(0.0, 1.0, 12), np.linspace(0.5, 2.0, 12)
    (row,) = rows([record("x", "m", "median", a, seed=0), record("x", "m", "median", b, seed=1)])
    ci = stats.bootstrap_interval([a, b], "median")
    assert row.metrics["m"] == pytest.approx(np.median(np.concatenate([a, b])))
    assert row.intervals["m"] == (ci.lo, ci.hi)
    assert row.seeds == 2


def test_a_kind_the_board_does_not_know_keeps_the_stored_value() -> None:
    (row,) = rows([record("a", "m", "something-else", VALUES, value=7.0)])
    assert row.metrics["m"] == 7.0 and "m" not in row.intervals


# -- rank tests a task declares ----------------------------------------------------

LIPSCHITZ = (
    MetricSpec("sensitivity_ratio", "q̂/q", better="none", primary=True,
               split="in-distribution", rank_test="wilcoxon",
               rank_on="log_sensitivity_error"),
    MetricSpec("log_sensitivity_error", "|log(q̂/q)|", split="in-distribution"),
)


def sensitivity(name: str, ratios: np.ndarray) -> list[MetricRecord]:
    split = "in-distribution"
    return [record(name, "sensitivity_ratio", "median", ratios, task="lipschitz",
                   split=split, better="none"),
            record(name, "log_sensitivity_error", "median",
                   np.abs(np.log(np.maximum(ratios, 1e-6))), task="lipschitz", split=split)]


def test_a_declared_test_ranks_on_the_named_metric_in_its_direction() -> None:
    rng = np.random.default_rng(1)
    base = rng.uniform(0.9, 1.1, 40)
    records = (sensitivity("ref", np.ones(40)) + sensitivity("exact-twin", np.ones(40))
               + sensitivity("close", base) + sensitivity("constant", np.zeros(40))
               + sensitivity("loud", 3.0 * base))
    ranked = rows(records, LIPSCHITZ, task="lipschitz")
    order = [(r.approximator, r.rank_group) for r in ranked]
    # A constant map has the smallest ratio (0), yet the largest |log(q̂/q)|: last.
    assert order[0] == ("ref", None)
    assert [name for name, _ in order[1:]] == ["exact-twin", "close", "loud", "constant"]
    assert order[-1] == ("constant", "4")
    assert all(r.rank_test == "wilcoxon" for r in ranked[1:])
    summary = ranking_summary(ranked, "lipschitz", {"lipschitz": LIPSCHITZ})
    assert "Wilcoxon signed-rank over members on the per-member |log(q̂/q)|" in summary


def test_the_direction_is_the_rank_on_metrics_declared_better() -> None:
    declared = (MetricSpec("score", "score", better="lower", primary=True,
                           rank_test="wilcoxon", rank_on="agreement"),
                MetricSpec("agreement", "agreement", better="higher"))
    rng = np.random.default_rng(2)
    records = []
    for name, level in (("a", 0.2), ("b", 0.5), ("c", 0.9)):
        records += [record(name, "score", "median", np.full(30, 1.0)),
                    record(name, "agreement", "median",
                           np.clip(level + rng.normal(0, 0.02, 30), 0, 1), better="higher")]
    ranked = rows(records, declared)
    assert [(r.approximator, r.rank_group) for r in ranked] == [
        ("c", "1"), ("b", "2"), ("a", "3")]


def test_a_task_that_declares_no_test_falls_back_to_the_built_in_ones() -> None:
    passed = {"a": [1.0] * 30, "b": [0.0] * 30}
    records = [record(n, "pass_rate", "passed", v, task="closed-loop", better="higher")
               for n, v in passed.items()]
    ranked = rows(records, (), task="closed-loop")
    assert [(r.approximator, r.rank_test, r.rank_group) for r in ranked] == [
        ("a", "mcnemar", "1"), ("b", "mcnemar", "2")]
    assert "McNemar" in ranking_summary(ranked, "closed-loop", {})


def test_a_statistic_with_its_own_interval_shows_it() -> None:
    from lsbench.report.leaderboard import _sibling_intervals

    metrics = {"delta/spearman_delta": 0.5, "delta/spearman_delta_lo": 0.2,
               "delta/spearman_delta_hi": 0.7, "offset": 1.0}
    assert _sibling_intervals(metrics, {"offset": (0.0, 2.0)}) == {
        "delta/spearman_delta": (0.2, 0.7)}
