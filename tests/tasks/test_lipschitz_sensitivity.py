"""The Lipschitz task's sensitivity ratio q̂/q (since version 3) and the theory behind it:
known answers per pair, the rank order on a board, the Fréchet derivative of G_LS, its
sharp constant and Theorem 1 on each pair's own envelopes."""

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

from lsbench.approximator import Approximator
from lsbench.data.families import sample_paper_family
from lsbench.grid import age_grid
from lsbench.operators import lotka_sharpe
from lsbench.plugins import get_registry
from lsbench.report.leaderboard import board_rows
from lsbench.storage.provenance import environment
from lsbench.storage.records import CellInfo, Metric, MetricRecord, Provenance
from lsbench.tasks import TaskContext
from lsbench.tasks.lipschitz import (
    IN_DISTRIBUTION,
    OUT_OF_DISTRIBUTION,
    RADII,
    RATIO_FLOOR,
    LipschitzOptions,
    LipschitzTask,
    _splits,
)
from lsbench.theory import (
    Envelopes,
    lipschitz_constants,
    local_constants,
    raised_fertility_domain,
    sharp_constant,
    zeta_gradient,
)

GRID = age_grid(1.0, 201)
OPTIONS: dict[str, Any] = {"n_pairs": 40, "n": 201, "adversarial_pairs": 0}
SPLITS = (IN_DISTRIBUTION, OUT_OF_DISTRIBUTION)


def run(approximator: Approximator, context: TaskContext, **options: Any) -> dict[str, Metric]:
    return lipkit.run(approximator, context, OPTIONS, **options)


def per_pair(metrics: dict[str, Metric], column: str) -> NDArray[np.float64]:
    per_case = metrics[column].per_case
    assert per_case is not None
    return per_case.values()


def test_the_exact_operator_under_another_name_has_ratio_one_on_every_pair(
        task_context: TaskContext) -> None:
    metrics = run(Oracle(), task_context)
    for split in SPLITS:
        ratios = per_pair(metrics, f"{split}/sensitivity_ratio")
        # 40 pairs' worth of profiles: 16 members, one partner at each of 4 radii.
        assert ratios.size == 4 * 16 and np.all(np.abs(ratios - 1.0) <= 1e-9)
        assert metrics[f"{split}/sensitivity_ratio"].per_case.kind == "median"  # type: ignore[union-attr]
        assert np.all(per_pair(metrics, f"{split}/log_sensitivity_error") <= 1e-9)
        for name in ("sensitivity_ratio", "sensitivity_ratio_p5", "sensitivity_ratio_p95"):
            assert metrics[f"{split}/{name}"].value == pytest.approx(1.0, abs=1e-9)


def test_a_map_ten_per_cent_steeper_has_median_ratio_1_1(task_context: TaskContext) -> None:
    metrics = run(Scaled(), task_context)
    for split in SPLITS:
        assert metrics[f"{split}/sensitivity_ratio"].value == pytest.approx(1.1, rel=1e-9)
        assert metrics[f"{split}/sensitivity_ratio_p5"].per_case.kind == "p5"  # type: ignore[union-attr]
        assert metrics[f"{split}/sensitivity_ratio_p95"].per_case.kind == "p95"  # type: ignore[union-attr]
        assert metrics[f"{split}/log_sensitivity_error"].value == pytest.approx(
            np.log(1.1), rel=1e-9)


def test_a_constant_map_scores_zero_and_the_floor_of_the_log_error(
        task_context: TaskContext) -> None:
    metrics = run(Constant(), task_context)
    assert metrics[f"{IN_DISTRIBUTION}/sensitivity_ratio"].value == 0.0
    assert metrics[f"{IN_DISTRIBUTION}/log_sensitivity_error"].value == pytest.approx(
        -np.log(RATIO_FLOOR))
    # Version 2 ranked by closeness of max q̂ to max q, and showed max q / L1 as lower
    # is better: a constant map scored best there; these say nothing of it any more.
    assert metrics[f"{IN_DISTRIBUTION}/max_quotient"].value == 0.0


PROVENANCE = Provenance(environment=environment(), options={}, wall_time_s=0.1,
                        timestamp=datetime(2026, 1, 1, tzinfo=UTC))


def records(approximator: Approximator, context: TaskContext) -> list[MetricRecord]:
    cell = CellInfo(suite="s", task="lipschitz", task_version=LipschitzTask.version,
                    approximator=approximator.name, approximator_version="1",
                    approximator_kind="numeric", options_hash="o", dataset_hash="d", seed=0,
                    reference=approximator.name == Oracle.name)
    task = LipschitzTask(LipschitzOptions(**OPTIONS))
    return [MetricRecord(cell=cell, provenance=PROVENANCE, metric=m)
            for m in task.run(approximator, context, 0)]


class Gentle(Approximator):
    """1.02 ζ: closer to G_LS's sensitivity than 1.1 ζ, farther than G_LS itself."""

    name: ClassVar[str] = "gentle"

    def predict(self, k: ArrayLike, mu: ArrayLike, a: ArrayLike) -> NDArray[np.float64]:
        return 1.02 * lotka_sharpe(k, mu, a)


def test_a_constant_map_ranks_last_on_the_board(task_context: TaskContext) -> None:
    stored = [r for model in (Oracle(), Constant(), Scaled(), Gentle())
              for r in records(model, task_context)]
    rows = board_rows(stored, get_registry().metric_declarations(), task="lipschitz")
    ranked = [r for r in rows if not r.reference]
    assert [r.approximator for r in sorted(ranked, key=lambda r: r.rank or 0)] == [
        "gentle", "scaled", "constant"]
    # Ranked by the paired test on |log q̂/q|: every pair separates the three.
    assert len({r.rank_group for r in ranked}) == 3


def test_declarations_follow_the_contract() -> None:
    specs = {m.name: m for m in LipschitzTask.metrics}
    assert LipschitzTask.version == "4"
    primary = [m for m in specs.values() if m.primary]
    assert [m.name for m in primary] == ["worst_sensitivity"]
    assert primary[0].split == IN_DISTRIBUTION and primary[0].better == "lower"
    assert (primary[0].rank_test, primary[0].rank_on) == ("wilcoxon", None)
    # Version 3's ranked column stays, as a secondary column out of the headline.
    assert specs["log_sensitivity_error"].better == "lower"
    assert specs["log_sensitivity_error"].board
    assert (specs["worst_sensitivity"].headline, specs["sensitivity_ratio"].headline) == (
        20, 21)
    assert specs["log_sensitivity_error"].headline is None
    for name in ("L1", "L", "sharp_constant", "L1_over_sharp", "L_over_sharp",
                 "paper_hypothesis_value", "ratio_to_L1", "radius_profile"):
        assert not specs[name].board and specs[name].headline is None
    for spec in specs.values():
        assert spec.tolerance is not None and spec.tolerance.why


def test_notes_name_metrics_the_task_reports(task_context: TaskContext) -> None:
    metrics = {column: m.value for column, m in run(Oracle(), task_context).items()}
    for note in LipschitzTask.notes:
        fields = [f for _, f, _, _ in string.Formatter().parse(note) if f]
        assert fields and all(f in metrics for f in fields)
        assert "{" not in note.format_map(metrics)
    # On the paper's ranges the hypothesis fails; every pair's own envelopes meet it.
    assert metrics[f"{IN_DISTRIBUTION}/paper_hypothesis_value"] == pytest.approx(0.364, abs=1e-3)
    assert metrics[f"{IN_DISTRIBUTION}/local_hypothesis_share"] == 1.0
    assert metrics[f"{OUT_OF_DISTRIBUTION}/hypothesis_value"] == pytest.approx(1.25)


def test_in_distribution_pairs_perturb_members_of_the_training_distribution() -> None:
    ind, ood, _ = _splits(GRID, 50, RADII, 0, 1.25)
    zeta = lotka_sharpe(ind.k, ind.mu, GRID)
    train = lotka_sharpe(sample_paper_family(500, 0, GRID).k, sample_paper_family(
        500, 0, GRID).mu, GRID)
    assert train.min() - 0.1 < zeta.min() and zeta.max() < train.max() + 0.1
    # Out of distribution, ζ lies mostly above the training maximum.
    assert np.mean(lotka_sharpe(ood.k, ood.mu, GRID) > train.max()) > 0.3


# ---------------------------------------------------------------------------------------
# lsbench.theory: the Fréchet derivative, the sharp constant, local envelopes
# ---------------------------------------------------------------------------------------


def test_the_gradient_is_the_derivative_of_the_discrete_operator() -> None:
    family = sample_paper_family(6, 3, GRID)
    d_k, d_mu = zeta_gradient(family.k, family.mu, GRID)
    rng = np.random.default_rng(0)
    h_k, h_mu = rng.normal(size=(2, *family.k.shape))
    eps = 1e-5
    central = (lotka_sharpe(family.k + eps * h_k, family.mu + eps * h_mu, GRID)
               - lotka_sharpe(family.k - eps * h_k, family.mu - eps * h_mu, GRID)) / (2 * eps)
    np.testing.assert_allclose(np.sum(d_k * h_k + d_mu * h_mu, axis=-1), central,
                               rtol=1e-6, atol=1e-9)
    # In the continuum ||∂ζ/∂μ||_1 = int a k p / M = 1; the quadrature keeps it.
    np.testing.assert_allclose(np.abs(d_mu).sum(axis=-1), 1.0, rtol=1e-9)


def test_the_sharp_constant_bounds_nearby_quotients_and_is_attained() -> None:
    family = sample_paper_family(8, 4, GRID)
    K = 3.8
    sharp = sharp_constant(family.k, family.mu, GRID, K)
    # The worst direction puts the whole budget on h_k (its sign is that of ∂ζ/∂k > 0):
    # a constant shift of k by t has distance t and quotient -> ||∂ζ/∂k||_1.
    t = 1e-6
    shifted = (lotka_sharpe(family.k + t, family.mu, GRID) - lotka_sharpe(
        family.k, family.mu, GRID)) / t
    np.testing.assert_allclose(shifted, sharp, rtol=1e-4)
    rng = np.random.default_rng(1)
    for _ in range(5):
        h_k, h_mu = rng.uniform(-1e-4, 1e-4, size=(2, *family.k.shape))
        D = np.abs(h_k).max(-1) + K * GRID.A * np.abs(h_mu).max(-1)
        q = np.abs(lotka_sharpe(family.k + h_k, family.mu + h_mu, GRID)
                   - lotka_sharpe(family.k, family.mu, GRID)) / D
        assert np.all(q <= sharp * (1 + 1e-3))


def test_the_sharp_constant_on_the_widened_domain_is_far_below_L1() -> None:
    grid = age_grid(1.0, 501)
    domain = raised_fertility_domain(grid)
    members = sample_paper_family(400, 0, grid, ranges=domain.ranges)
    sharp = sharp_constant(members.k, members.mu, grid, domain.constants.k_max_sup).max()
    assert 1.5 < sharp < 1.9  # the exact pairs' largest quotient there is 0.874
    assert domain.constants.L1 / sharp > 100


def test_local_constants_are_theorem_1_on_the_pair_s_own_envelopes() -> None:
    family = sample_paper_family(4, 5, GRID)
    k, mu, k_t, mu_t = family.k[:2], family.mu[:2], family.k[2:], family.mu[2:]
    local = local_constants(k, mu, k_t, mu_t, GRID)
    for i in range(2):
        env = Envelopes.from_profiles(np.minimum(k[i], k_t[i]), np.maximum(k[i], k_t[i]),
                                      np.minimum(mu[i], mu_t[i]), np.maximum(mu[i], mu_t[i]),
                                      GRID)
        if local.holds[i]:
            c = lipschitz_constants(env)
            assert local.hypothesis_value[i] == pytest.approx(c.hypothesis_value, rel=1e-12)
            assert local.L1[i] == pytest.approx(c.L1, rel=1e-9)
            assert local.L[i] == pytest.approx(c.L, rel=1e-9)
            assert local.k_max_sup[i] == c.k_max_sup
        else:
            assert np.isnan(local.L1[i]) and np.isnan(local.L[i])


def test_local_constants_are_nan_where_the_local_hypothesis_fails() -> None:
    family = sample_paper_family(2, 6, GRID)
    low = 0.2 * family.k  # R0 well below 1: H < 1 on these envelopes
    local = local_constants(low, family.mu, low * 1.01, family.mu, GRID)
    assert not local.holds.any() and np.isnan(local.L1).all()
