"""Properties of the exact operators of lsbench.operators, on the paper's families and on
random positive smooth profiles."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays
from numpy.typing import NDArray

from lsbench.data.families import sample_paper_family
from lsbench.grid import age_grid
from lsbench.operators import (
    characteristic,
    gamma,
    kappa,
    lotka_sharpe,
    net_reproduction,
    pi0,
    solve_lotka_sharpe,
    stable_age_profile,
)

GRID = age_grid(1.0, 201)
AGES = GRID.a
MODES = 4
WAVES = np.cos(np.pi * np.arange(MODES)[:, None] * AGES[None, :] / GRID.A)
SETTINGS = settings(max_examples=30, deadline=None)
# Newton stops at |F(ζ) - 1| <= 1e-13; with |F'(ζ)| = mean age of the discounted maternity
# (>= 0.05 here) that leaves ζ within about 2e-12 of the discrete root.
ZETA_TOL = 1e-11

Profile = NDArray[np.float64]


@st.composite
def smooth_positive(draw: st.DrawFn, low: float, high: float) -> Profile:
    """``scale * exp(sum_j c_j cos(j π a / A))``: positive, smooth, of random shape."""
    coef = draw(arrays(np.float64, MODES, elements=st.floats(-0.5, 0.5)))
    scale = draw(st.floats(low, high))
    return np.asarray(scale * np.exp(coef @ WAVES), dtype=np.float64)


@st.composite
def family_pair(draw: st.DrawFn) -> tuple[Profile, Profile]:
    s = sample_paper_family(1, draw(st.integers(0, 2**20)), GRID, r0_min=0.0)
    return s.k[0], s.mu[0]


@st.composite
def random_pair(draw: st.DrawFn) -> tuple[Profile, Profile]:
    return draw(smooth_positive(0.5, 4.0)), draw(smooth_positive(0.01, 0.5))


PAIRS = st.one_of(family_pair(), random_pair())


def zeta_of(k: Profile, mu: Profile) -> float:
    return float(lotka_sharpe(k, mu, GRID))


# --------------------------------------------------------------------------------------
# Exact identities of the discrete operator
# --------------------------------------------------------------------------------------


@SETTINGS
@given(PAIRS, st.floats(0.0, 1.0), st.floats(0.0, 2.0))
def test_shifting_mortality_shifts_zeta(pair: tuple[Profile, Profile], lower: float,
                                        raise_by: float) -> None:
    # ∫ (ζ + μ + c) = ∫ (ζ + c + μ): ζ(k, μ + c) = ζ(k, μ) - c, for c down to -min μ.
    k, mu = pair
    c = raise_by - lower * float(mu.min())
    assert abs(zeta_of(k, mu + c) - (zeta_of(k, mu) - c)) <= ZETA_TOL


@SETTINGS
@given(PAIRS, st.floats(-2.0, 2.0))
def test_tilting_fertility_shifts_zeta(pair: tuple[Profile, Profile], c: float) -> None:
    # k e^{ca} e^{-(ζ + c) a} = k e^{-ζ a}: ζ(k e^{ca}, μ) = ζ(k, μ) + c.
    k, mu = pair
    assert abs(zeta_of(k * np.exp(c * AGES), mu) - (zeta_of(k, mu) + c)) <= ZETA_TOL


@SETTINGS
@given(PAIRS, st.floats(0.05, 3.0))
def test_characteristic_is_one_at_the_root(pair: tuple[Profile, Profile], scale: float) -> None:
    k, mu = pair
    solution = solve_lotka_sharpe(scale * k, mu, GRID)
    assert abs(float(characteristic(scale * k, mu, solution.zeta, GRID)) - 1.0) <= 1e-13
    assert float(solution.residual) <= 1e-13


@SETTINGS
@given(PAIRS)
def test_pi0_weighted_by_n_is_kappa(pair: tuple[Profile, Profile]) -> None:
    k, mu = pair
    zeta = zeta_of(k, mu)
    n = stable_age_profile(mu, zeta, GRID)
    inner = float(GRID.integrate(pi0(k, mu, zeta, GRID) * n))
    assert abs(inner - float(kappa(k, mu, zeta, GRID))) <= 1e-14 * max(1.0, abs(inner))


# --------------------------------------------------------------------------------------
# Monotonicity and sign
# --------------------------------------------------------------------------------------


@SETTINGS
@given(PAIRS, smooth_positive(1e-4, 2.0))
def test_zeta_nondecreasing_in_k(pair: tuple[Profile, Profile], bump: Profile) -> None:
    k, mu = pair
    assert zeta_of(k + bump, mu) >= zeta_of(k, mu) - ZETA_TOL


@SETTINGS
@given(PAIRS, smooth_positive(1e-4, 2.0))
def test_zeta_nonincreasing_in_mu(pair: tuple[Profile, Profile], bump: Profile) -> None:
    k, mu = pair
    assert zeta_of(k, mu + bump) <= zeta_of(k, mu) + ZETA_TOL


@SETTINGS
@given(PAIRS, st.floats(0.05, 3.0))
def test_sign_of_zeta_follows_R0(pair: tuple[Profile, Profile], scale: float) -> None:
    # R0 > 1 <=> ζ > 0 and R0 < 1 <=> ζ < 0: a declining population has a negative,
    # finite ζ, never NaN.
    k, mu = scale * pair[0], pair[1]
    R0 = float(net_reproduction(k, mu, GRID))
    zeta = zeta_of(k, mu)
    assert np.isfinite(zeta)
    if R0 > 1 + 1e-9:
        assert zeta > 0
    elif R0 < 1 - 1e-9:
        assert zeta < 0


def test_R0_equal_to_one_gives_zero_zeta() -> None:
    s = sample_paper_family(3, 11, GRID)
    k = s.k / s.R0[:, None]
    np.testing.assert_allclose(lotka_sharpe(k, s.mu, GRID), 0.0, atol=1e-12)


# --------------------------------------------------------------------------------------
# Batch invariance
# --------------------------------------------------------------------------------------


@settings(max_examples=10, deadline=None)
@given(st.lists(PAIRS, min_size=2, max_size=6), st.floats(0.05, 3.0))
def test_batch_equals_one_at_a_time(pairs: list[tuple[Profile, Profile]], scale: float) -> None:
    k = np.stack([p[0] for p in pairs]) * np.linspace(scale, 1.0, len(pairs))[:, None]
    mu = np.stack([p[1] for p in pairs])
    g = np.roll(k, 1, axis=0)
    zeta = lotka_sharpe(k, mu, GRID)
    single = np.array([zeta_of(ki, mi) for ki, mi in zip(k, mu, strict=True)])
    np.testing.assert_allclose(zeta, single, rtol=0, atol=ZETA_TOL)
    for batched, one in (
        (kappa(k, mu, zeta, GRID), [kappa(k[i], mu[i], zeta[i], GRID) for i in range(len(k))]),
        (gamma(g, zeta, mu, GRID), [gamma(g[i], zeta[i], mu[i], GRID) for i in range(len(k))]),
    ):
        np.testing.assert_allclose(batched, one, rtol=1e-14)
    # π0 = (∫_0^A k n - ∫_0^a k n) / n(a): the difference carries rounding of order
    # eps * ∫ k n = eps, which the division by n(a) magnifies up to eps / min n.
    pi_batched = pi0(k, mu, zeta, GRID)
    pi_single = np.stack([pi0(k[i], mu[i], zeta[i], GRID) for i in range(len(k))])
    n_min = stable_age_profile(mu, zeta, GRID).min(axis=-1, keepdims=True)
    assert np.all(np.abs(pi_batched - pi_single) <= 1e-14 * (np.abs(pi_single) + 1.0 / n_min))
    # A (2, m) batch gives the same as the flat one.
    if len(k) % 2 == 0:
        shaped = lotka_sharpe(k.reshape(2, -1, GRID.n), mu.reshape(2, -1, GRID.n), GRID)
        np.testing.assert_allclose(shaped.ravel(), zeta, rtol=0, atol=ZETA_TOL)
