"""Known answers for the board statistics (lsbench.report.stats)."""

from __future__ import annotations

import numpy as np
import pytest

from lsbench.report.stats import (
    bootstrap_interval,
    holm,
    mcnemar_pvalue,
    pairwise_tests,
    rank_groups,
    wilcoxon_pvalue,
    wilson_interval,
)


def test_identical_contestants_form_one_group() -> None:
    rng = np.random.default_rng(0)
    x = rng.exponential(1e-4, 300)
    per_case = {"a": x, "b": x.copy(), "c": x.copy()}
    groups = rank_groups(list(per_case), pairwise_tests(per_case))
    assert {str(g) for g in groups.values()} == {"1–3"}


def test_a_constant_shift_separates_every_contestant() -> None:
    rng = np.random.default_rng(1)
    x = rng.exponential(1.0, 200)
    per_case = {"best": x, "middle": x + 0.5, "worst": x + 1.0}
    groups = rank_groups(list(per_case), pairwise_tests(per_case))
    assert {n: str(g) for n, g in groups.items()} == {"best": "1", "middle": "2",
                                                       "worst": "3"}


def test_higher_is_better_reverses_the_order() -> None:
    x = np.linspace(0.0, 1.0, 100)
    per_case = {"low": x, "high": x + 1.0}
    groups = rank_groups(list(per_case), pairwise_tests(per_case, better="higher"))
    assert (str(groups["high"]), str(groups["low"])) == ("1", "2")


def test_noise_alone_leaves_contestants_in_one_group() -> None:
    rng = np.random.default_rng(2)
    per_case = {name: rng.normal(0.0, 1.0, 50) for name in "abcd"}
    groups = rank_groups(list(per_case), pairwise_tests(per_case))
    # Independent draws of one distribution: Holm keeps the family-wise error at 5 %.
    assert all(g.best == 1 and g.worst == 4 for g in groups.values())


def test_mcnemar_counts_only_discordant_pairs() -> None:
    a = np.array([1] * 20 + [0] * 5, float)
    b = np.array([0] * 20 + [0] * 5, float)
    # 20 discordant pairs all one way: p = 2 * 0.5**20.
    assert mcnemar_pvalue(a, b) == pytest.approx(2 * 0.5**20)
    assert mcnemar_pvalue(a, a) == 1.0
    per_case = {"always": np.ones(30), "half": np.r_[np.ones(15), np.zeros(15)]}
    tests = pairwise_tests(per_case, better="higher", test="mcnemar")
    assert tests[0].winner == "always" and tests[0].separated()


def test_wilcoxon_of_identical_values_is_one() -> None:
    assert wilcoxon_pvalue(np.ones(10), np.ones(10)) == 1.0
    assert wilcoxon_pvalue(np.arange(20.0), np.arange(20.0) + 1) < 1e-3


def test_holm_matches_its_definition() -> None:
    p = [0.01, 0.04, 0.03, 0.005]
    # sorted 0.005, 0.01, 0.03, 0.04 -> 4*0.005, 3*0.01, 2*0.03, 1*0.04, running max.
    assert holm(p) == pytest.approx([0.03, 0.06, 0.06, 0.02])
    assert holm([0.5, 0.9]) == pytest.approx([1.0, 1.0])


def test_wilson_interval_known_values() -> None:
    ci = wilson_interval(8, 10)
    # Wilson 95 % of 8/10: [0.4902, 0.9433] (standard tables).
    assert (ci.lo, ci.hi) == pytest.approx((0.4902, 0.9433), abs=1e-4)
    full = wilson_interval(100, 100)
    assert full.hi == pytest.approx(1.0) and full.lo == pytest.approx(0.963, abs=1e-3)
    with pytest.raises(ValueError):
        wilson_interval(1, 0)


def test_bootstrap_is_seeded_and_brackets_the_estimate() -> None:
    x = np.random.default_rng(3).exponential(1.0, 200)
    one, two = bootstrap_interval([x], "mean"), bootstrap_interval([x], "mean")
    assert one == two
    assert one.lo < one.estimate < one.hi
    assert bootstrap_interval([x], "mean", seed=1) != one


def test_bootstrap_coverage_on_a_known_distribution() -> None:
    """Percentile bootstrap of the mean of Exp(1), n = 60, 300 replications: the
    coverage of the true mean 1 must lie in [0.88, 0.99] (nominal 0.95; the percentile
    interval under-covers slightly for a skewed law, and 300 replications give a
    binomial standard error of 0.013)."""
    rng = np.random.default_rng(4)
    hits = 0
    for r in range(300):
        ci = bootstrap_interval([rng.exponential(1.0, 60)], "mean", resamples=400, seed=r)
        hits += ci.lo <= 1.0 <= ci.hi
    assert 0.88 <= hits / 300 <= 0.99


def test_stratified_bootstrap_covers_seed_to_seed_variation() -> None:
    """Three seeds whose means differ: the stratified interval is wider than the
    cases-only interval of the pooled values, and covers the true mean far more often
    (measured: 0.70 against 0.10 over these 200 replications; three seeds cannot give
    nominal coverage of a seed-level effect, so the band is [0.55, 1.0] against <= 0.2)."""
    rng = np.random.default_rng(5)
    hits = flat_hits = 0
    for r in range(200):
        offsets = rng.normal(0.0, 0.3, 3)
        groups = [1.0 + o + rng.normal(0.0, 0.1, 100) for o in offsets]
        strat = bootstrap_interval(groups, "mean", resamples=300, seed=r)
        flat = bootstrap_interval([np.concatenate(groups)], "mean", resamples=300, seed=r)
        assert strat.hi - strat.lo > flat.hi - flat.lo
        hits += strat.lo <= 1.0 <= strat.hi
        flat_hits += flat.lo <= 1.0 <= flat.hi
    assert hits / 200 >= 0.55 and flat_hits / 200 <= 0.2


def test_constant_values_give_a_point_interval() -> None:
    ci = bootstrap_interval([np.full(10, 2.5)], "p99")
    assert (ci.lo, ci.estimate, ci.hi) == (2.5, 2.5, 2.5)
