"""The Lipschitz task at several radii (version 4): known answers of the worst-case
sensitivity it ranks by, a rough map against a smooth one too sensitive by 10 %, and the
one estimator of Theorem 1's constants over the sharp constant."""

from __future__ import annotations

import string
from datetime import UTC, datetime
from typing import Any, ClassVar

import lipkit
import numpy as np
import pytest
from lipkit import Constant, Scaled
from numpy.typing import ArrayLike, NDArray
from runnerkit import Exact as Oracle  # G_LS itself under another name
from runnerkit import bare_context

from lsbench.approximator import Approximator
from lsbench.grid import age_grid
from lsbench.operators import lotka_sharpe
from lsbench.plugins import get_registry
from lsbench.report.leaderboard import BoardRow, board_rows
from lsbench.storage.provenance import environment
from lsbench.storage.records import CellInfo, Metric, MetricRecord, Provenance
from lsbench.tasks import TaskContext
from lsbench.tasks.lipschitz import LipschitzOptions, LipschitzTask
from lsbench.theory import local_constants, sharp_constant

SPLITS = ("in-distribution", "out-of-distribution")
# 200 pairs' worth of profiles: 80 base members, one partner at each of 4 radii.
OPTIONS: dict[str, Any] = {"n_pairs": 200, "n": 201, "adversarial_pairs": 0}
DEFAULT_RADII = (1e-4, 1e-3, 1e-2, 1e-1)


class Damped(Approximator):
    """0.9 ζ: ten per cent less sensitive than G_LS on every pair."""

    name: ClassVar[str] = "damped"

    def predict(self, k: ArrayLike, mu: ArrayLike, a: ArrayLike) -> NDArray[np.float64]:
        return 0.9 * lotka_sharpe(k, mu, a)


# The rough map's error: 9e-5 at most (below 1e-4), oscillating in ζ with a period of
# 1e-6, far below the |Δζ| of the pairs even at the smallest radius (median 8e-4 there).
ROUGH_AMPLITUDE = 9e-5
ROUGH_PERIOD = 1e-6


class Rough(Approximator):
    """ζ plus an error below 1e-4 that oscillates far faster than any pair's scale: the
    most accurate map here, and the roughest."""

    name: ClassVar[str] = "rough"

    def predict(self, k: ArrayLike, mu: ArrayLike, a: ArrayLike) -> NDArray[np.float64]:
        zeta = lotka_sharpe(k, mu, a)
        return zeta + ROUGH_AMPLITUDE * np.sin(2 * np.pi * zeta / ROUGH_PERIOD)


def run(approximator: Approximator, context: TaskContext, **options: Any) -> dict[str, Metric]:
    return lipkit.run(approximator, context, OPTIONS, **options)


def profile(metrics: dict[str, Metric], split: str) -> dict[str, tuple[float, ...]]:
    series = metrics[f"{split}/radius_profile"].series
    assert series is not None
    return series


@pytest.fixture(scope="module")
def context() -> TaskContext:
    return bare_context()


@pytest.fixture(scope="module")
def measured(context: TaskContext) -> dict[str, dict[str, Metric]]:
    return {model.name: run(model, context)
            for model in (Oracle(), Scaled(), Damped(), Rough(), Constant())}


def test_the_default_radii_span_at_least_two_decades() -> None:
    radii = LipschitzOptions.model_validate({}).radii
    assert radii == DEFAULT_RADII and radii[-1] / radii[0] >= 100


def test_a_map_ten_per_cent_steeper_scores_1_1_at_every_radius(
        measured: dict[str, dict[str, Metric]]) -> None:
    metrics = measured["scaled"]
    for split in SPLITS:
        series = profile(metrics, split)
        assert series["radius"] == DEFAULT_RADII
        assert series["pairs"] == (80.0,) * 4
        for statistic in ("median", "p5", "p95", "factor_p95"):
            np.testing.assert_allclose(series[statistic], 1.1, rtol=1e-9)
        assert metrics[f"{split}/worst_sensitivity"].value == pytest.approx(1.1, rel=1e-9)
        assert metrics[f"{split}/radius_profile"].value == pytest.approx(1.1, rel=1e-9)
        per_member = metrics[f"{split}/worst_sensitivity"].per_case
        assert per_member is not None and per_member.kind == "p95"
        np.testing.assert_allclose(per_member.values(), 1.1, rtol=1e-9)
        assert per_member.count == 80  # one value per base member


def test_the_exact_operator_scores_one(measured: dict[str, dict[str, Metric]]) -> None:
    metrics = measured["exact"]
    for split in SPLITS:
        assert metrics[f"{split}/worst_sensitivity"].value == pytest.approx(1.0, abs=1e-9)
        np.testing.assert_allclose(profile(metrics, split)["factor_p95"], 1.0, atol=1e-9)


def test_the_score_is_two_sided(measured: dict[str, dict[str, Metric]]) -> None:
    # 0.9 ζ is as far from G_LS as 1/0.9 ζ: less sensitive is not better.
    damped = measured["damped"]["in-distribution/worst_sensitivity"].value
    assert damped == pytest.approx(1 / 0.9, rel=1e-9)
    assert measured["constant"]["in-distribution/worst_sensitivity"].value == pytest.approx(
        1e6, rel=1e-9)


def test_a_rough_map_looks_exact_at_the_largest_radius_only(
        measured: dict[str, dict[str, Metric]]) -> None:
    rough = measured["rough"]
    for split in SPLITS:
        series = profile(rough, split)
        # At 1e-1 of the ranges its roughness is invisible, well inside 1.1 ζ's 1.1; at
        # 1e-3 it is far more off than 1.1 ζ: the order flips with the scale.
        assert series["factor_p95"][-1] < 1.02
        assert series["factor_p95"][0] > 1.5
        assert rough[f"{split}/worst_sensitivity"].value > 1.5
    # Version 3's column, at one radius and by the median, put it ahead of 1.1 ζ.
    assert (rough["in-distribution/log_sensitivity_error"].value
            < measured["scaled"]["in-distribution/log_sensitivity_error"].value)


PROVENANCE = Provenance(environment=environment(), options={}, wall_time_s=0.1,
                        timestamp=datetime(2026, 1, 1, tzinfo=UTC))


def records(name: str, metrics: dict[str, Metric]) -> list[MetricRecord]:
    cell = CellInfo(suite="s", task="lipschitz", task_version=LipschitzTask.version,
                    approximator=name, approximator_version="1", approximator_kind="numeric",
                    options_hash="o", dataset_hash="d", seed=0, reference=name == "exact")
    return [MetricRecord(cell=cell, provenance=PROVENANCE, metric=m) for m in metrics.values()]


def board(measured: dict[str, dict[str, Metric]], *names: str) -> list[BoardRow]:
    stored = [r for name in ("exact", *names) for r in records(name, measured[name])]
    rows = board_rows(stored, get_registry().metric_declarations(), task="lipschitz")
    return [r for r in rows if not r.reference]


def test_a_rough_map_with_tiny_error_ranks_below_a_smooth_one_ten_per_cent_off(
        measured: dict[str, dict[str, Metric]]) -> None:
    rough = measured["rough"]
    zeta_error = ROUGH_AMPLITUDE  # |ê| <= the amplitude: below 1e-4 on every profile
    assert zeta_error < 1e-4
    ranked = board(measured, "scaled", "rough", "constant")
    by_name = {r.approximator: r for r in ranked}
    assert [r.approximator for r in ranked] == ["scaled", "rough", "constant"]
    assert by_name["scaled"].rank_test == "wilcoxon"
    assert by_name["scaled"].rank_group != by_name["rough"].rank_group
    # The board shows the headline recomputed from the per-member values: the task's own.
    assert by_name["rough"].metrics["in-distribution/worst_sensitivity"] == pytest.approx(
        rough["in-distribution/worst_sensitivity"].value)
    assert by_name["scaled"].metrics["in-distribution/worst_sensitivity"] == pytest.approx(1.1)


def test_the_rough_map_s_error_is_below_1e_4() -> None:
    grid = age_grid(1.0, 201)
    from lsbench.data.families import sample_paper_family

    family = sample_paper_family(200, 0, grid)
    error = Rough().predict(family.k, family.mu, grid.a) - lotka_sharpe(family.k, family.mu,
                                                                        grid)
    assert 0.5 * ROUGH_AMPLITUDE < np.abs(error).max() < 1e-4


# ---------------------------------------------------------------------------------------
# Theorem 1's constants against the sharp constant: one estimator, L beside L1
# ---------------------------------------------------------------------------------------


def test_L1_over_sharp_is_the_median_of_the_widest_pairs_own_ratios(
        measured: dict[str, dict[str, Metric]]) -> None:
    from lsbench.tasks.lipschitz import _members, _splits

    metrics = measured["exact"]
    grid = age_grid(1.0, 201)
    ind, _, _ = _splits(grid, _members(200, DEFAULT_RADII), DEFAULT_RADII, 0, 1.25)
    local = local_constants(ind.k, ind.mu, ind.k_t[-1], ind.mu_t[-1], grid)
    assert local.holds.all()
    sharp = sharp_constant(ind.k, ind.mu, grid, ind.k_max_sup)
    got = {name: metrics[f"in-distribution/{name}"].value
           for name in ("L1_over_sharp", "L_over_sharp", "L1", "L", "sharp_constant")}
    assert got["L1_over_sharp"] == pytest.approx(np.median(local.L1 / sharp), rel=1e-9)
    assert got["L_over_sharp"] == pytest.approx(np.median(local.L / sharp), rel=1e-9)
    assert got["L1"] == pytest.approx(np.median(local.L1), rel=1e-9)
    assert got["L"] == pytest.approx(np.median(local.L), rel=1e-9)
    # Not L1 over the largest sharp constant: that divides the median of one quantity by
    # the maximum of another (CLAIMS.md's 1.52× against the note's 2× in version 3).
    assert got["L1_over_sharp"] > 1.1 * got["L1"] / got["sharp_constant"]
    # L (eq-Lip-const) is four to five orders of magnitude above L1 (eq:L1).
    assert 1e4 < got["L_over_sharp"] / got["L1_over_sharp"] < 1e5
    ood = {name: metrics[f"out-of-distribution/{name}"].value
           for name in ("L1_over_sharp", "L_over_sharp", "L1", "L", "sharp_constant")}
    assert ood["L1_over_sharp"] == pytest.approx(ood["L1"] / ood["sharp_constant"], rel=1e-12)
    assert ood["L_over_sharp"] == pytest.approx(ood["L"] / ood["sharp_constant"], rel=1e-12)


def test_the_notes_read_the_one_estimator(measured: dict[str, dict[str, Metric]]) -> None:
    values = {column: m.value for column, m in measured["exact"].items()}
    fields = {f for note in LipschitzTask.notes
              for _, f, _, _ in string.Formatter().parse(note) if f}
    assert {"in-distribution/L1_over_sharp", "out-of-distribution/L1_over_sharp",
            "in-distribution/L_over_sharp", "in-distribution/L"} <= fields
    text = " ".join(note.format_map(values) for note in LipschitzTask.notes)
    assert f"{values['in-distribution/L1_over_sharp']:.2f}× the operator's sharp" in text


def test_radii_must_increase() -> None:
    with pytest.raises(ValueError, match="increase"):
        LipschitzOptions.model_validate({"radii": (1e-2, 1e-3)})
    with pytest.raises(ValueError):
        LipschitzOptions.model_validate({"radii": ()})


def test_one_radius_reads_as_version_3_did(context: TaskContext) -> None:
    # With one radius the headline is the P95 over pairs of max(q̂/q, q/q̂) there.
    metrics = run(Scaled(), context, radii=(0.05,), n_pairs=40)
    assert metrics["in-distribution/worst_sensitivity"].per_case.count == 40  # type: ignore[union-attr]
    assert profile(metrics, "in-distribution")["radius"] == (0.05,)


def test_the_task_meets_the_task_contract() -> None:
    from lsbench.testing import check_task

    results = check_task(LipschitzTask, registry=get_registry(),
                         options={"n_pairs": 20, "n": 101, "adversarial_pairs": 2,
                                  "adversarial_steps": 2})
    assert [(r.check, r.error) for r in results if not r.passed] == []


def test_the_adversarial_quotient_is_read_against_the_sharp_constant(
        context: TaskContext) -> None:
    from lsbench_plugins.newton import Newton

    metrics = run(Newton(), context, n_pairs=20, adversarial_pairs=3, adversarial_steps=3)
    for split in SPLITS:
        attacked = metrics[f"{split}/adversarial_quotient"].value
        assert metrics[f"{split}/adversarial_over_sharp"].value == pytest.approx(
            attacked / metrics[f"{split}/sharp_constant"].value, rel=1e-12)
        # G_LS's quotient on a pair is its derivative's norm at a point of the segment,
        # within the pair's own radius of a member: not far above the sharp constant.
        assert metrics[f"{split}/max_quotient"].value <= attacked * (1 + 1e-9)
        assert attacked < 1.5 * metrics[f"{split}/sharp_constant"].value
