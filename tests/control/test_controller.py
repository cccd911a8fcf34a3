"""Controllers: the nominal law's two printed forms, the corrected reduced plant, and the
error propagation of Appendix app-functions+constants."""

from __future__ import annotations

import numpy as np
import pytest
from oracles import law_from_state

from lsbench.control import (
    approximate_controller,
    check_beta_epsilon,
    default_plant,
    delta_u,
    eta_rhs,
    nominal_controller,
    plant_coefficients,
    zeta_hat_from_errors,
)
from lsbench.errors import InputError
from lsbench.grid import age_grid
from lsbench.operators import gamma, kappa, pi0

BETA, EPS = 1.0, 0.1


@pytest.fixture(scope="module")
def setup():
    plant = default_plant(age_grid(n=201))
    return plant, plant.steady_state(8.45)


def _random_state(rng, eq):
    grid_a = np.linspace(0, 1, eq.n1.size)
    shape1 = 1 + 0.3 * np.sin(2 * np.pi * grid_a * rng.uniform(0.5, 2))
    shape2 = 1 + 0.3 * np.cos(np.pi * grid_a * rng.uniform(0.5, 2))
    return eq.x1star * rng.uniform(0.3, 3) * shape1, eq.x2star * rng.uniform(0.3, 3) * shape2


def test_nominal_law_matches_the_first_printed_form(setup):
    """eq:nominal-control-law equals the first printed form, written with the profiles'
    integrals ``∫ a k_i x_i*``. As printed, that form has ``1/λ2`` and ``λ1`` where its
    own rewriting (and the closed loop) needs ``1/λ1 = a`` and ``λ2 = b``."""
    plant, eq = setup
    grid = plant.grid
    law = nominal_controller(plant, eq, beta=BETA, epsilon=EPS)
    rng = np.random.default_rng(1)
    lam1, lam2 = eq.x1star0 * eq.gamma2, eq.x2star0 * eq.gamma1
    ak1 = grid.integrate(grid.a * plant.k[0] * eq.x1star)
    ak2 = grid.integrate(grid.a * plant.k[1] * eq.x2star)
    assert ak1 == pytest.approx(eq.x1star0 * eq.kappa1, rel=1e-8)
    assert ak2 == pytest.approx(eq.x2star0 * eq.kappa2, rel=1e-8)
    for _ in range(5):
        x1, x2 = _random_state(rng, eq)
        p1 = grid.integrate(eq.pi01 * x1)
        p2 = grid.integrate(eq.pi02 * x2)
        first = eq.u_star + BETA * ((1 - ak1 / p1) / lam1 - (1 + EPS) * lam2 * (1 - p2 / ak2))
        assert law_from_state(law, x1, x2) == pytest.approx(first, rel=1e-8)
        as_printed = eq.u_star + BETA * ((1 - ak1 / p1) / lam2
                                         - (1 + EPS) * lam1 * (1 - p2 / ak2))
        assert abs(as_printed - first) > 1e-6


def test_nominal_reduced_law_is_u_star_plus_phi(setup):
    plant, eq = setup
    a, b = plant_coefficients(eq)
    assert b == pytest.approx(eq.zeta1 - eq.zeta2 + a, rel=1e-12)
    law = nominal_controller(plant, eq).reduced(eq)
    eta = np.random.default_rng(2).uniform(-1, 1, (50, 2))
    phi1 = a * (1 - np.exp(-eta[:, 0]))
    phi2 = b * (np.exp(eta[:, 1]) - 1)
    np.testing.assert_allclose(law(eta), eq.u_star + BETA * (phi1 + (1 + EPS) * phi2),
                               rtol=1e-11)


def _printed_closed_loop(eta, eq):
    """The nominal closed loop printed under "For exact parameters"."""
    a, b = 1 / (eq.x1star0 * eq.gamma2), eq.zeta1 - eq.zeta2 + 1 / (eq.x1star0 * eq.gamma2)
    one = 1 - np.exp(-eta[..., 0])
    two = np.exp(eta[..., 1]) - 1
    return np.stack([-BETA * a * one - (1 + BETA * (1 + EPS)) * b * two,
                     (1 - BETA) * a * one - BETA * (1 + EPS) * b * two], axis=-1)


def _printed_eta_sys(eta, u, eq):
    """eq-eta-sys exactly as printed."""
    a = 1 / (eq.x1star0 * eq.gamma2)
    return np.stack([eq.zeta2 - a * np.exp(eta[..., 1]) - u,
                     eq.zeta1 - a * np.exp(-eta[..., 0]) - u], axis=-1)


def test_corrected_plant_reproduces_the_printed_closed_loop(setup):
    plant, eq = setup
    law = approximate_controller(plant, eq.x1star0, zeta_hat_from_errors(eq, 0.0, 0.0)).reduced(eq)
    eta = np.random.default_rng(3).uniform(-1.5, 1.5, (100, 2))
    np.testing.assert_allclose(eta_rhs(eta, law(eta), eq), _printed_closed_loop(eta, eq),
                               rtol=1e-10, atol=1e-12)
    # The printed plant does not: at η = 0 and u = u* it gives η̇2 = ζ1 - ζ2.
    printed = _printed_eta_sys(eta, law(eta), eq)
    assert np.abs(printed - _printed_closed_loop(eta, eq)).max() > 0.1
    at_rest = _printed_eta_sys(np.zeros(2), eq.u_star, eq)
    assert at_rest[1] == pytest.approx(eq.zeta1 - eq.zeta2, rel=1e-10)
    np.testing.assert_allclose(eta_rhs(np.zeros(2), eq.u_star, eq), 0.0, atol=1e-12)


def test_delta_u_matches_appendix_formula(setup):
    """Δ_u = -e2 - (â - a) + β (Ŝ - S) with Γ_i, K_i, P_i of app-functions+constants."""
    plant, eq = setup
    grid = plant.grid
    k1, k2 = plant.k
    mu1, mu2 = plant.mu
    g1, g2 = plant.g
    a = 1 / (eq.x1star0 * eq.gamma2)
    pn1 = grid.integrate(eq.pi01 * eq.n1)
    pn2 = grid.integrate(eq.pi02 * eq.n2)
    m1 = eq.kappa1 / (eq.x1star0 * eq.gamma2 * pn1)
    m2 = eq.gamma1 * eq.x2star0 * pn2 / eq.kappa2
    eta = np.array([[0.3, -0.2], [-0.1, 0.25]])
    for e1, e2 in [(0.02, -0.01), (-0.03, 0.0), (0.0, 0.015)]:
        G1 = gamma(g1, eq.zeta2 - e2, mu2, grid) - eq.gamma1
        G2 = gamma(g2, eq.zeta1 - e1, mu1, grid) - eq.gamma2
        K1 = kappa(k1, mu1, eq.zeta1 - e1, grid) - eq.kappa1
        K2 = kappa(k2, mu2, eq.zeta2 - e2, grid) - eq.kappa2
        P1 = grid.integrate((pi0(k1, mu1, eq.zeta1 - e1, grid) - eq.pi01) * eq.n1)
        P2 = grid.integrate((pi0(k2, mu2, eq.zeta2 - e2, grid) - eq.pi02) * eq.n2)
        a_hat = 1 / (eq.x1star0 * (eq.gamma2 + G2))
        m1_hat = (eq.kappa1 + K1) / (eq.x1star0 * (eq.gamma2 + G2) * (pn1 + P1))
        m2_hat = (eq.gamma1 + G1) * eq.x2star0 * (pn2 + P2) / (eq.kappa2 + K2)
        gain = ((1 + EPS) * (e1 - e2) - EPS * (a_hat - a)
                - (m1_hat - m1) * np.exp(-eta[:, 0])
                + (1 + EPS) * (m2_hat - m2) * np.exp(eta[:, 1]))
        expected = -e2 - (a_hat - a) + BETA * gain
        got = delta_u(plant, eq, eta, [[e1, e2]], beta=BETA, epsilon=EPS)[0]
        np.testing.assert_allclose(got, expected, rtol=1e-9, atol=1e-13)
    np.testing.assert_allclose(delta_u(plant, eq, eta, [[0.0, 0.0]]), 0.0, atol=1e-14)


def test_beta_epsilon_condition():
    check_beta_epsilon(1.0, 0.1)
    bound = 0.1 / (4 * 1.1)
    check_beta_epsilon(bound * 1.001, 0.1)
    with pytest.raises(InputError, match="beta") as info:
        check_beta_epsilon(bound * 0.999, 0.1)
    assert info.value.argument == "beta"
    with pytest.raises(InputError, match="epsilon"):
        check_beta_epsilon(1.0, 0.0)


@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
def test_non_finite_zeta_hat_is_rejected(setup, bad):
    plant, eq = setup
    with pytest.raises(InputError, match="species 2") as info:
        approximate_controller(plant, eq.x1star0, [eq.zeta1, bad])
    assert info.value.argument == "zeta_hat"


def test_zeta_hat_that_breaks_the_gains_is_rejected(setup):
    plant, eq = setup
    with pytest.raises(InputError) as info:
        approximate_controller(plant, eq.x1star0, [-2000.0, eq.zeta2])
    assert info.value.argument == "zeta_hat"


def test_error_convention(setup):
    _, eq = setup
    np.testing.assert_allclose(zeta_hat_from_errors(eq, 0.1, -0.2),
                               [eq.zeta1 - 0.1, eq.zeta2 + 0.2])
