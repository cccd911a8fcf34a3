"""Tests of lsbench.theory: Proposition 1, Theorem 1, the ζ bounds and Lemma lem-Lip-other."""

from __future__ import annotations

import json
import math
import subprocess
import sys
import warnings

import numpy as np
import pytest
from numpy.typing import NDArray
from scipy.optimize import brentq

from lsbench.control.equilibrium import steady_state
from lsbench.data.families import fertility, mortality, sample_paper_family
from lsbench.errors import HypothesisError, InfeasibleSetpointError, InputError
from lsbench.grid import AgeGrid, age_grid
from lsbench.operators import gamma, kappa, lotka_sharpe, net_reproduction, pi0
from lsbench.ranges import PAPER_RANGES
from lsbench.theory import (
    HYPOTHESIS_QUANTITY,
    Envelopes,
    check_in_domain,
    lipschitz_bound,
    lipschitz_constants,
    operator_lipschitz_constants,
    paper_envelopes,
    raised_fertility_domain,
    zeta_lower_bound,
    zeta_upper_bound,
)

GRID = age_grid(1.0, 201)


Profile = NDArray[np.float64]
Species = tuple[Profile, Profile, Profile, Profile, Profile, Profile]


def _species_pair(seed: int = 0, grid: AgeGrid = GRID) -> Species:
    """(k1, mu1, g1, k2, mu2, g2) from the paper's families."""
    s = sample_paper_family(2, seed, grid)
    return s.k[0], s.mu[0], s.g[0], s.k[1], s.mu[1], s.g[1]


def _threshold(k1: Profile, mu1: Profile, g1: Profile, k2: Profile, mu2: Profile,
               g2: Profile) -> float:
    """1 / (ζ2 γ2), computed here from the operators."""
    zeta1, zeta2 = lotka_sharpe(np.stack([k1, k2]), np.stack([mu1, mu2]), GRID)
    return float(1.0 / (zeta2 * gamma(g2, zeta1, mu1, GRID)))


def _smooth_fraction(rng: np.random.Generator, size: int, ages: Profile) -> Profile:
    """Random smooth functions with values in (0, 1), shape (size, n)."""
    coef = rng.normal(scale=1.5, size=(size, 5)) / (1.0 + np.arange(5))
    waves = np.cos(np.pi * np.arange(5)[:, None] * ages[None, :] / ages[-1])
    return 0.5 * (1.0 + np.tanh(coef @ waves))


def _inside(env: Envelopes, size: int, seed: int) -> tuple[Profile, Profile]:
    """Random smooth pairs (k, mu) of shape (size, n) between the envelopes."""
    rng = np.random.default_rng(seed)
    t = _smooth_fraction(rng, size, env.a)
    s = _smooth_fraction(rng, size, env.a)
    k = np.clip(env.k_min + t * (env.k_max - env.k_min), env.k_min, env.k_max)
    mu = np.clip(env.mu_min + s * (env.mu_max - env.mu_min), env.mu_min, env.mu_max)
    return k, mu


# --------------------------------------------------------------------------------------
# Proposition 1
# --------------------------------------------------------------------------------------


def test_equilibrium_closed_form_for_constant_rates() -> None:
    # With k = K, μ = m, g = G constant, choosing K = (ζ + m) / (1 - e^{-(ζ+m)A}) makes ζ
    # the root, and γ = G (1 - e^{-(ζ+m)A}) / (ζ + m) = G / K.
    A = 1.0
    grid = age_grid(A, 201)
    ones = np.ones(grid.n)
    z1, m1, G1 = 0.8, 0.1, 0.3
    z2, m2, G2 = 0.5, 0.2, 0.7
    K1 = (z1 + m1) / -math.expm1(-(z1 + m1) * A)
    K2 = (z2 + m2) / -math.expm1(-(z2 + m2) * A)
    gamma2, gamma1 = G2 / K1, G1 / K2
    x1 = 2.0 / (z2 * gamma2)
    eq = steady_state(K1 * ones, m1 * ones, G1 * ones, K2 * ones, m2 * ones, G2 * ones, grid, x1)
    u_star = z2 - 1.0 / (x1 * gamma2)
    x2 = (z1 - u_star) / gamma1
    assert eq.zeta1 == pytest.approx(z1, abs=1e-12)
    assert eq.zeta2 == pytest.approx(z2, abs=1e-12)
    assert eq.gamma1 == pytest.approx(gamma1, rel=1e-12)
    assert eq.gamma2 == pytest.approx(gamma2, rel=1e-12)
    assert eq.u_star == pytest.approx(u_star, rel=1e-11)
    assert eq.x2star0 == pytest.approx(x2, rel=1e-11)
    np.testing.assert_allclose(eq.x1star, x1 * np.exp(-(z1 + m1) * grid.a), rtol=1e-11)
    # κ = K ∫ a e^{-ca} da with c = ζ + μ.
    c = z1 + m1
    assert eq.kappa1 == pytest.approx(K1 * (1 - (1 + c * A) * math.exp(-c * A)) / c**2, rel=1e-11)


def test_equilibrium_satisfies_its_own_equations() -> None:
    k1, mu1, g1, k2, mu2, g2 = _species_pair()
    x1 = 1.7 * _threshold(k1, mu1, g1, k2, mu2, g2)
    eq = steady_state(k1, mu1, g1, k2, mu2, g2, GRID, x1)
    # eq:u_star_constraint, both forms, inside (0, min ζ).
    assert eq.u_star == pytest.approx(eq.zeta1 - eq.lambda2, abs=1e-13)
    assert eq.u_star == pytest.approx(eq.zeta2 - 1.0 / eq.lambda1, abs=1e-13)
    assert 0 < eq.u_star < min(eq.zeta1, eq.zeta2)
    # eq:def_lambda: λ1 = ∫ g2 x1*, λ2 = ∫ g1 x2*.
    assert eq.lambda1 == pytest.approx(float(GRID.integrate(g2 * eq.x1star)), rel=1e-13)
    assert eq.lambda2 == pytest.approx(float(GRID.integrate(g1 * eq.x2star)), rel=1e-13)
    # Boundary condition eq:bc: x_i*(0) = ∫ k_i x_i*.
    assert eq.x1star[0] == eq.x1star0 == x1
    assert float(GRID.integrate(k1 * eq.x1star)) == pytest.approx(eq.x1star0, rel=1e-12)
    assert float(GRID.integrate(k2 * eq.x2star)) == pytest.approx(eq.x2star0, rel=1e-12)
    assert eq.kappa1 == pytest.approx(float(kappa(k1, mu1, eq.zeta1, GRID)), rel=1e-15)
    np.testing.assert_allclose(eq.pi01, pi0(k1, mu1, eq.zeta1, GRID), rtol=1e-15)
    # The steady PDEs eq:ipde1/eq:ipde2, d/da x_i* = -(μ_i + u* + interaction) x_i*, by
    # 4th-order central differences: truncation O(h^4) ≈ 1e-9 relative at h = 1/200.
    h = GRID.h

    def derivative(x: Profile) -> Profile:
        return (x[:-4] - 8 * x[1:-3] + 8 * x[3:-1] - x[4:]) / (12 * h)

    rhs1 = -(mu1 + eq.u_star + eq.lambda2) * eq.x1star
    rhs2 = -(mu2 + eq.u_star + 1.0 / eq.lambda1) * eq.x2star
    assert np.max(np.abs(derivative(eq.x1star) - rhs1[2:-2])) < 1e-7 * eq.x1star0
    assert np.max(np.abs(derivative(eq.x2star) - rhs2[2:-2])) < 1e-7 * eq.x2star0


def test_infeasible_setpoint_below_threshold_names_value_and_threshold() -> None:
    species = _species_pair()
    threshold = _threshold(*species)
    for x1 in (0.5 * threshold, threshold * (1 - 1e-9)):
        with pytest.raises(InfeasibleSetpointError) as info:
            steady_state(*species, GRID, x1)
        assert info.value.argument == "x1star0"
        assert info.value.value == x1
        assert f"{x1:.6g}" in str(info.value)
        assert f"{threshold:.6g}" in str(info.value)
    eq = steady_state(*species, GRID, threshold * (1 + 1e-9))
    assert eq.u_star > 0


def test_infeasible_setpoint_above_upper_bound_when_predator_grows_slower() -> None:
    k1, mu1, g1, k2, mu2, g2 = _species_pair()
    zeta1, zeta2 = lotka_sharpe(np.stack([k1, k2]), np.stack([mu1, mu2]), GRID)
    if zeta2 < zeta1:  # make species 2 the faster one
        k1, mu1, k2, mu2 = k2, mu2, k1, mu1
        zeta1, zeta2 = zeta2, zeta1
    upper = float(1.0 / ((zeta2 - zeta1) * gamma(g2, zeta1, mu1, GRID)))
    with pytest.raises(InfeasibleSetpointError, match="x2\\*\\(0\\)") as info:
        steady_state(k1, mu1, g1, k2, mu2, g2, GRID, 1.01 * upper)
    assert info.value.argument == "x1star0"
    assert f"{upper:.6g}" in str(info.value)
    assert steady_state(k1, mu1, g1, k2, mu2, g2, GRID, 0.99 * upper).x2star0 > 0


def test_declining_species_and_bad_profiles_are_rejected() -> None:
    k1, mu1, g1, k2, mu2, g2 = _species_pair()
    with pytest.raises(InfeasibleSetpointError, match="ζ2") as info:
        steady_state(k1, mu1, g1, 0.1 * k2, mu2, g2, GRID, 10.0)
    assert info.value.argument == "k2"
    assert info.value.value < 0
    with pytest.raises(InputError, match="g1 is identically zero"):
        steady_state(k1, mu1, 0 * g1, k2, mu2, g2, GRID, 10.0)
    with pytest.raises(InputError, match="shape"):
        steady_state(np.stack([k1, k1]), mu1, g1, k2, mu2, g2, GRID, 10.0)
    with pytest.raises(InfeasibleSetpointError, match="finite"):
        steady_state(k1, mu1, g1, k2, mu2, g2, GRID, math.nan)


# --------------------------------------------------------------------------------------
# Theorem 1: hypothesis and envelopes
# --------------------------------------------------------------------------------------


@pytest.mark.parametrize("constant", [False, True])
def test_paper_ranges_violate_the_hypothesis(constant: bool) -> None:
    env = paper_envelopes(GRID, constant=constant)
    with pytest.raises(HypothesisError) as info:
        lipschitz_constants(env)
    value = info.value.value
    assert 0.3 < value < 0.4
    assert info.value.quantity == HYPOTHESIS_QUANTITY
    assert f"{value:.4f}" in str(info.value)
    assert value == pytest.approx(float(net_reproduction(env.k_min, env.mu_max, GRID)), rel=1e-14)


def test_constant_paper_envelopes_match_hand_derivation() -> None:
    # From PAPER_RANGES by hand: k_min = k_base_lo (the narrowest bump is ~e^{-158} at
    # a = 1), μ_max = mu_base_hi + mu_juv_amp_hi (attained at a = 0, above 0.2757 at
    # a = 1), so H = 0.40 (1 - e^{-0.29}) / 0.29.
    env = paper_envelopes(GRID, constant=True)
    k_lo = PAPER_RANGES["k_base"][0]
    m = PAPER_RANGES["mu_base"][1] + PAPER_RANGES["mu_juv_amp"][1]
    assert env.k_min[0] == pytest.approx(k_lo, rel=1e-15)
    assert env.mu_max[0] == pytest.approx(m, rel=1e-15)
    pointwise = paper_envelopes(GRID)
    with pytest.raises(HypothesisError) as constant_info:
        lipschitz_constants(env)
    with pytest.raises(HypothesisError) as pointwise_info:
        lipschitz_constants(pointwise)
    assert constant_info.value.value == pytest.approx(k_lo * -math.expm1(-m) / m, rel=1e-12)
    assert pointwise_info.value.value > constant_info.value.value


def test_pointwise_envelopes_are_attained_by_family_members() -> None:
    # At each age the extremes are attained by explicit parameters: the nearest (farthest)
    # fertility centre with the widest (narrowest) σ; a^s largest at s_hi for a > 1 only.
    grid = age_grid(1.5, 61)
    env = paper_envelopes(grid)
    a, r = grid.a, PAPER_RANGES
    lo = {name: v[0] for name, v in r.items()}
    hi = {name: v[1] for name, v in r.items()}
    c_near = np.clip(a, lo["k_center"], hi["k_center"])
    c_far = np.where(np.abs(a - lo["k_center"]) > np.abs(a - hi["k_center"]),
                     lo["k_center"], hi["k_center"])
    k_max = np.diag(fertility(a, hi["k_base"], hi["k_amp"], c_near, hi["k_sigma"]))
    k_min = np.diag(fertility(a, lo["k_base"], lo["k_amp"], c_far, lo["k_sigma"]))
    sen_max = np.where(a > 1, hi["mu_sen"], lo["mu_sen"])
    mu_max = np.diag(mortality(a, hi["mu_base"], hi["mu_juv_amp"], lo["mu_juv"],
                               hi["mu_sen_amp"], sen_max))
    mu_min = np.diag(mortality(a, lo["mu_base"], lo["mu_juv_amp"], hi["mu_juv"],
                               lo["mu_sen_amp"], np.where(a > 1, lo["mu_sen"], hi["mu_sen"])))
    for got, want in ((env.k_max, k_max), (env.k_min, k_min), (env.mu_max, mu_max),
                      (env.mu_min, mu_min)):
        np.testing.assert_allclose(got, want, rtol=1e-14)
    # And they contain every family member.
    s = sample_paper_family(300, 1, grid, r0_min=0.0)
    check_in_domain(env, s.k, s.mu)
    assert np.all(s.k <= env.k_max * (1 + 1e-12)) and np.all(s.mu >= env.mu_min * (1 - 1e-12))


def test_raised_fertility_domain_reaches_its_target() -> None:
    domain = raised_fertility_domain(GRID, hypothesis_value=1.25)
    assert domain.constants.hypothesis_value == pytest.approx(1.25, rel=1e-12)
    lo, hi = PAPER_RANGES["k_base"]
    assert domain.ranges["k_base"] == pytest.approx((lo + domain.shift, hi + domain.shift))
    assert domain.shift > 0
    assert {k: v for k, v in domain.ranges.items() if k != "k_base"} == {
        k: v for k, v in PAPER_RANGES.items() if k != "k_base"}
    # Already satisfied: no shift.
    again = raised_fertility_domain(GRID, domain.ranges, hypothesis_value=1.1)
    assert again.shift == 0.0
    with pytest.raises(InputError, match="hypothesis_value"):
        raised_fertility_domain(GRID, hypothesis_value=1.0)


def test_envelopes_reject_crossed_or_bad_profiles() -> None:
    k_min = np.full(GRID.n, 2.0)
    k_max = np.full(GRID.n, 3.0)
    k_max[17] = 1.5
    with pytest.raises(InputError, match="index 17") as info:
        Envelopes.from_profiles(k_min, k_max, 0.0, 1.0, GRID)
    assert info.value.argument == "k_min"
    with pytest.raises(InputError, match="mu_min exceeds mu_max"):
        Envelopes.from_profiles(2.0, 3.0, 1.0, 0.5, GRID)
    with pytest.raises(InputError, match="negative"):
        Envelopes.from_profiles(2.0, 3.0, -0.1, 0.5, GRID)
    with pytest.raises(InputError, match="unknown parameter"):
        paper_envelopes(GRID, {"k_width": (0.1, 0.2)})


# --------------------------------------------------------------------------------------
# Theorem 1: the constants and the bound
# --------------------------------------------------------------------------------------


def test_constants_closed_form_for_constant_envelopes() -> None:
    # k ∈ [2, 3], μ ∈ [0, 0.5] constant, A = 1: H = 2 (1 - e^{-0.5}) / 0.5,
    # M = ∫ a 2 e^{-0.5 a} = 2 (1 - 1.5 e^{-0.5}) / 0.25; ζ by an independent root finder.
    grid = age_grid(1.0, 401)
    c = lipschitz_constants(Envelopes.from_profiles(2.0, 3.0, 0.0, 0.5, grid))
    H = 2 * -math.expm1(-0.5) / 0.5
    M = 2 * (1 - 1.5 * math.exp(-0.5)) / 0.25
    zeta_min = brentq(lambda z: 2 * -math.expm1(-(z + 0.5)) / (z + 0.5) - 1, 0.01, 10, xtol=1e-15)
    zeta_max = brentq(lambda z: 3 * -math.expm1(-z) / z - 1, 0.01, 10, xtol=1e-15)
    assert c.hypothesis_value == pytest.approx(H, rel=1e-12)
    assert c.moment == pytest.approx(M, rel=1e-12)
    assert c.zeta_min == pytest.approx(zeta_min, abs=1e-11)
    assert c.zeta_max == pytest.approx(zeta_max, abs=1e-11)
    assert c.k_max_sup == 3.0 and c.A == 1.0
    assert math.isclose(c.L, 6.0**5 / (M * math.log(H)), rel_tol=1e-10)
    assert math.isclose(c.L1, math.expm1(zeta_max) / (zeta_min * M), rel_tol=1e-10)
    assert c.L1 <= c.L


def test_theorem_bound_holds_on_random_pairs() -> None:
    domain = raised_fertility_domain(GRID)
    c = domain.constants
    assert c.L1 <= c.L
    k, mu = _inside(domain.envelopes, 200, seed=3)
    family = sample_paper_family(100, 4, GRID, ranges=domain.ranges)
    k = np.concatenate([k, family.k])
    mu = np.concatenate([mu, family.mu])
    zeta = lotka_sharpe(k, mu, GRID)
    assert np.all((zeta >= c.zeta_min - 1e-12) & (zeta <= c.zeta_max + 1e-12))
    # Far pairs (a permutation) and near pairs (small moves towards another member).
    rng = np.random.default_rng(5)
    other = rng.permutation(len(k))
    t = 10.0 ** rng.uniform(-6, 0, size=(len(k), 1))
    pairs = [(k[other], mu[other]), (k + t * (k[other] - k), mu + t * (mu[other] - mu))]
    for k_tilde, mu_tilde in pairs:
        gap = np.abs(lotka_sharpe(k_tilde, mu_tilde, GRID) - zeta)
        sharp = lipschitz_bound(c, k, mu, k_tilde, mu_tilde)
        loose = lipschitz_bound(c, k, mu, k_tilde, mu_tilde, sharp=False)
        assert np.all(gap <= sharp)
        assert np.all(sharp <= loose)
    # Batched over pairs equals one pair at a time.
    one = [float(lipschitz_bound(c, k[i], mu[i], k[other[i]], mu[other[i]])) for i in range(3)]
    np.testing.assert_array_equal(lipschitz_bound(c, k, mu, k[other], mu[other])[:3], one)


def test_constant_envelopes_give_valid_larger_constants() -> None:
    pointwise = raised_fertility_domain(GRID).constants
    constant = lipschitz_constants(raised_fertility_domain(GRID).envelopes.constant())
    assert constant.hypothesis_value < pointwise.hypothesis_value
    assert constant.zeta_min <= pointwise.zeta_min and constant.zeta_max >= pointwise.zeta_max


def test_overflowing_L_is_inf_without_warning() -> None:
    env = Envelopes.from_profiles(400.0, 500.0, 0.0, 1.0, GRID)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        c = lipschitz_constants(env)
        k, mu = np.full(GRID.n, 450.0), np.full(GRID.n, 0.5)
        bounds = lipschitz_bound(c, k, mu, np.stack([k, k + 1]), mu, sharp=False)
    # log L ≈ 999 ln 1000 ≈ 6900 > 709.8, while ζ_max A ≈ 500 keeps L1 finite.
    assert math.isinf(c.L)
    assert math.isfinite(c.L1) and c.L1 > 0
    assert bounds[0] == 0.0 and bounds[1] == math.inf


def test_pairs_outside_the_domain_are_named() -> None:
    c = raised_fertility_domain(GRID).constants
    k, mu = _inside(c.envelopes, 4, seed=6)
    bad = k.copy()
    bad[3, 17] = c.envelopes.k_max[17] + 0.5
    with pytest.raises(InputError, match="k_tilde is outside the domain S") as info:
        lipschitz_bound(c, k, mu, bad, mu)
    assert info.value.argument == "k_tilde"
    assert info.value.where == "index 17 of sample 3"
    assert f"{c.envelopes.k_max[17]:.6g}" in str(info.value)
    low = mu.copy()
    low[1, 0] = c.envelopes.mu_min[0] / 2
    with pytest.raises(InputError, match="mu_min") as info:
        check_in_domain(c.envelopes, k, low)
    assert info.value.argument == "mu"


# --------------------------------------------------------------------------------------
# ζ bounds of the proof, Lemma lem-Lip-other
# --------------------------------------------------------------------------------------


def test_zeta_bounds_closed_form_for_constant_rates() -> None:
    # k = K, μ = m on [0, A]: R0 = K (1 - e^{-mA}) / m and ||k|| = K.
    grid = age_grid(2.0, 201)
    K, m = 1.5, 0.3
    R0 = K * -math.expm1(-m * 2.0) / m
    k, mu = np.full(grid.n, K), np.full(grid.n, m)
    assert float(zeta_lower_bound(k, mu, grid)) == pytest.approx(math.log(R0) / 2.0, rel=1e-13)
    assert float(zeta_upper_bound(k, mu, grid)) == pytest.approx(
        2 * K * math.log(2 * 2.0 * K), rel=1e-13)
    assert float(zeta_upper_bound(k, mu, grid, sharp=True)) == pytest.approx(
        2 * K * math.log(2 * R0), rel=1e-13)


def test_zeta_bounds_hold_on_samples() -> None:
    family = sample_paper_family(200, 7, GRID, r0_min=1.0)
    k_rand = 0.5 + 4.0 * _smooth_fraction(np.random.default_rng(8), 200, GRID.a)
    mu_rand = 0.5 * _smooth_fraction(np.random.default_rng(9), 200, GRID.a)
    keep = net_reproduction(k_rand, mu_rand, GRID) > 1
    k = np.concatenate([family.k, k_rand[keep]])
    mu = np.concatenate([family.mu, mu_rand[keep]])
    zeta = lotka_sharpe(k, mu, GRID)
    lower = zeta_lower_bound(k, mu, GRID)
    sharp = zeta_upper_bound(k, mu, GRID, sharp=True)
    upper = zeta_upper_bound(k, mu, GRID)
    assert lower.shape == zeta.shape == upper.shape
    assert np.all(lower > 0)
    assert np.all((lower <= zeta) & (zeta <= sharp) & (sharp <= upper))


def test_zeta_bounds_reject_declining_pairs() -> None:
    family = sample_paper_family(3, 7, GRID)
    k = family.k.copy()
    k[2] *= 0.01
    with pytest.raises(HypothesisError, match="sample 2") as info:
        zeta_upper_bound(k, family.mu, GRID)
    assert info.value.quantity == "R0"
    assert info.value.value < 1


def test_lemma_constants_bound_finite_differences() -> None:
    domain = raised_fertility_domain(GRID)
    family = sample_paper_family(20, 10, GRID, ranges=domain.ranges)
    zmin, zmax = domain.constants.zeta_min, domain.constants.zeta_max
    zetas = np.linspace(zmin, zmax, 41)
    dz = zetas[1] - zetas[0]
    k, mu, g = (x[:, None, :] for x in (family.k, family.mu, family.g))
    z = np.broadcast_to(zetas, (20, 41))
    const = operator_lipschitz_constants(family.g, family.k, zmax, GRID)
    slope_gamma = np.abs(np.diff(gamma(g, z, mu, GRID), axis=-1)) / dz
    slope_kappa = np.abs(np.diff(kappa(k, mu, z, GRID), axis=-1)) / dz
    slope_pi = np.max(np.abs(np.diff(pi0(k, mu, z, GRID), axis=-2)), axis=-1) / dz
    assert np.all(slope_gamma <= const.L_gamma[:, None])
    assert np.all(slope_kappa <= const.L_kappa[:, None])
    assert np.all(slope_pi <= const.L_pi[:, None])


def test_lemma_constants_closed_form_and_errors() -> None:
    grid = age_grid(2.0, 101)
    g = np.linspace(0.0, 3.0, grid.n)
    k = np.full(grid.n, 1.5)
    c = operator_lipschitz_constants(g, k, 0.25, grid)
    e = math.exp(0.5)
    assert float(c.L_gamma) == pytest.approx(2.0 * 3.0 * e, rel=1e-15)
    assert float(c.L_kappa) == pytest.approx(4.0 * 1.5 * e, rel=1e-15)
    assert float(c.L_pi) == pytest.approx(2.0 * 1.5 * e, rel=1e-15)
    with pytest.raises(InputError, match="zeta_max must be nonnegative"):
        operator_lipschitz_constants(g, k, -0.1, grid)


def test_the_theory_reads_the_ranges_not_the_data_control_tasks_or_plugins() -> None:
    """lsbench.theory sits below the data, the control code, the tasks and the registry:
    importing it, in a fresh process, loads none of them (the ranges come from
    lsbench.ranges), and the families still hand out the same range objects."""
    code = ("import json, sys, lsbench.theory; "
            "print(json.dumps(sorted(m for m in sys.modules if 'lsbench' in m)))")
    out = subprocess.run([sys.executable, "-c", code], check=True, capture_output=True,
                         text=True).stdout
    loaded = json.loads(out.splitlines()[-1])
    assert "lsbench.theory" in loaded and "lsbench.ranges" in loaded
    above = ("lsbench.data", "lsbench.control", "lsbench.tasks", "lsbench.plugins",
             "lsbench_plugins")
    assert [m for m in loaded if any(m == a or m.startswith(a + ".") for a in above)] == []
    from lsbench import ranges
    from lsbench.data import families

    for name in ranges.__all__:
        assert getattr(families, name) is getattr(ranges, name), name
