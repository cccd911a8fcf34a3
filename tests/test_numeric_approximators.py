"""The numeric approximators: closed forms and exact identities, then properties."""

from __future__ import annotations

import itertools

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from lsbench_plugins._maternity import net_maternity
from lsbench_plugins.bisection import Bisection, bisection_root
from lsbench_plugins.chebyshev import Chebyshev, _roots_in_bracket, theorem1_bracket
from lsbench_plugins.euler_lotka import EulerLotka
from lsbench_plugins.newton import Newton
from numpy.polynomial import chebyshev as C

from lsbench.data.families import sample_paper_family
from lsbench.errors import InputError
from lsbench.grid import age_grid
from lsbench.operators import characteristic, lotka_sharpe

GRID = age_grid(1.0, 201)
FAMILIES = sample_paper_family(64, 11, GRID)
ZETA = lotka_sharpe(FAMILIES.k, FAMILIES.mu, GRID.a)
EXACT = {"newton": Newton(), "chebyshev": Chebyshev(degree=28)}


def point_maternity(i: int, R0: float, mu_value: float = 0.3) -> tuple[np.ndarray, np.ndarray]:
    """k nonzero at the single node i, with ∫kΠ = R0 on the grid's quadrature."""
    mu = np.full((1, GRID.n), mu_value)
    k = np.zeros((1, GRID.n))
    k[0, i] = 1.0
    k *= R0 / characteristic(k, mu, np.zeros(1), GRID.a)
    return k, mu


@pytest.mark.parametrize("R0", [0.5, 1.0, 2.5])
def test_point_maternity_has_root_ln_r0_over_age(R0: float) -> None:
    # F(ζ) = R0 e^{-ζ a_i} exactly on the grid: ζ = ln R0 / a_i, and σ² = 0, so even
    # the Euler–Lotka formulas are exact.
    # (chebyshev is left out: k here is a spike of height ~R0 / h, and the Theorem 1
    # bracket, 2 ||k||_∞ ln(2 R0) wide, is then far too wide for a low degree.)
    i = 80
    k, mu = point_maternity(i, R0)
    expected = np.log(R0) / GRID.a[i]
    for model in [Newton(), EulerLotka(order=1), EulerLotka(order=2)]:
        assert model.predict(k, mu, GRID.a)[0] == pytest.approx(expected, abs=1e-12), model


def test_second_order_matches_the_quadratic_for_two_point_maternity() -> None:
    # m = p δ(a1) + q δ(a2): T and σ² by hand, and the root of
    # ln R0 - ζ T + ζ² σ²/2 that is nearer ln R0 / T, found by numpy.roots.
    i1, i2, p, q = 40, 120, 0.9, 0.6
    mu = np.zeros((1, GRID.n))
    k = np.zeros((1, GRID.n))
    k[0, i1], k[0, i2] = p / GRID.weights[i1], q / GRID.weights[i2]
    a1, a2 = GRID.a[i1], GRID.a[i2]
    R0 = p + q
    T = (p * a1 + q * a2) / R0
    variance = (p * a1**2 + q * a2**2) / R0 - T**2
    roots = np.roots([variance / 2.0, -T, np.log(R0)])
    expected = roots[np.argmin(np.abs(roots - np.log(R0) / T))]
    assert EulerLotka(order=2).predict(k, mu, GRID.a)[0] == pytest.approx(expected, rel=1e-12)
    assert EulerLotka(order=1).predict(k, mu, GRID.a)[0] == pytest.approx(np.log(R0) / T,
                                                                          rel=1e-12)


def test_mortality_shift_identity() -> None:
    # ζ(k, μ + c) = ζ(k, μ) - c exactly (section `sec-oper`): F depends on ζ + μ only.
    for c in (0.05, 0.4):
        for name, model in EXACT.items():
            shifted = model.predict(FAMILIES.k[:16], FAMILIES.mu[:16] + c, GRID.a)
            np.testing.assert_allclose(shifted, ZETA[:16] - c, atol=1e-11, err_msg=name)
        # The trapezoid rule integrates the constant exactly, so bisection shifts too.
        plain = Bisection(tol=1e-13).predict(FAMILIES.k[:4], FAMILIES.mu[:4], GRID.a)
        moved = Bisection(tol=1e-13).predict(FAMILIES.k[:4], FAMILIES.mu[:4] + c, GRID.a)
        np.testing.assert_allclose(moved, plain - c, atol=1e-11)


def test_newton_is_the_exact_operator() -> None:
    np.testing.assert_array_equal(Newton().predict(FAMILIES.k, FAMILIES.mu, GRID.a), ZETA)
    loose = Newton(tol=1e-6).predict(FAMILIES.k, FAMILIES.mu, GRID.a)
    residual = np.abs(characteristic(FAMILIES.k, FAMILIES.mu, loose, GRID.a) - 1.0)
    assert residual.max() <= 1e-6


def test_newton_gradient_of_a_mortality_shift_is_minus_one() -> None:
    torch = pytest.importorskip("torch")
    mu = torch.tensor(FAMILIES.mu[:5], requires_grad=True)
    zeta = Newton().torch_forward(torch.tensor(FAMILIES.k[:5]), mu, torch.tensor(GRID.a))
    np.testing.assert_allclose(zeta.detach().numpy(), ZETA[:5], atol=1e-12)
    zeta.sum().backward()
    assert mu.grad is not None
    # dζ/dc along μ + c·1 is -1: the gradient's components sum to -1 for each sample.
    np.testing.assert_allclose(mu.grad.numpy().sum(axis=-1), -1.0, atol=1e-10)


def test_bisection_has_trapezoid_accuracy() -> None:
    # The O(h²) error of the trapezoid rule: about 4x smaller per halving of h.
    errors = []
    for n in (101, 201, 401):
        sample = sample_paper_family(8, 3, age_grid(1.0, n))
        exact = lotka_sharpe(sample.k, sample.mu, sample.a)
        errors.append(np.abs(Bisection().predict(sample.k, sample.mu, sample.a) - exact).max())
    ratios = np.array(errors[:-1]) / np.array(errors[1:])
    assert np.all((ratios > 3.0) & (ratios < 5.0)), ratios
    assert errors[-1] < 1e-4


def test_bisection_tolerance_option() -> None:
    k, mu = FAMILIES.k[0], FAMILIES.mu[0]
    fine = bisection_root(k, mu, GRID.a, tol=1e-13)
    for tol in (1e-2, 1e-5):
        assert abs(bisection_root(k, mu, GRID.a, tol=tol) - fine) <= tol
    np.testing.assert_array_equal(Bisection(tol=1e-5).predict(FAMILIES.k[:1], FAMILIES.mu[:1],
                                                              GRID.a),
                                  [bisection_root(k, mu, GRID.a, tol=1e-5)])


def test_euler_lotka_errors_on_the_paper_families() -> None:
    first = np.abs(EulerLotka(order=1).predict(FAMILIES.k, FAMILIES.mu, GRID.a) - ZETA)
    second = np.abs(EulerLotka(order=2).predict(FAMILIES.k, FAMILIES.mu, GRID.a) - ZETA)
    # Jensen: F(ln R0 / T) >= 1, so the first order always lies below the root.
    assert np.all(EulerLotka(order=1).predict(FAMILIES.k, FAMILIES.mu, GRID.a) <= ZETA + 1e-12)
    assert 5e-3 < second.mean() < 3e-2 < first.mean()


def test_theorem1_bracket_contains_the_root() -> None:
    # Halving k gives R0 on both sides of 1: both branches of the bracket are used.
    halved = FAMILIES.k * 0.5
    for k in (FAMILIES.k, halved):
        m = net_maternity(k, FAMILIES.mu, GRID.a)
        lo, hi = theorem1_bracket(m)
        zeta = lotka_sharpe(k, FAMILIES.mu, GRID.a)
        assert np.all((lo <= zeta) & (zeta <= hi) & (lo < hi))
    R0 = net_maternity(halved, FAMILIES.mu, GRID.a).R0
    assert (R0 < 1).any() and (R0 > 1).any()


def test_chebyshev_error_falls_with_the_degree() -> None:
    errors = [np.abs(Chebyshev(degree=d).predict(FAMILIES.k, FAMILIES.mu, GRID.a) - ZETA).max()
              for d in (4, 8, 12, 16)]
    assert all(a > 10 * b for a, b in itertools.pairwise(errors)), errors
    assert np.abs(Chebyshev().predict(FAMILIES.k, FAMILIES.mu, GRID.a) - ZETA).max() < 1e-12


def test_chebyshev_handles_r0_at_and_below_one() -> None:
    k = FAMILIES.k[:6] / FAMILIES.R0[:6, None] * np.array([1.0, 0.5, 0.9, 1.0, 0.7, 1.3])[:, None]
    mu = FAMILIES.mu[:6]
    np.testing.assert_allclose(Chebyshev().predict(k, mu, GRID.a), lotka_sharpe(k, mu, GRID.a),
                               atol=1e-12)


def test_batched_colleague_roots_match_numpy_chebroots() -> None:
    rng = np.random.default_rng(0)
    # Series with one root in [-1, 1]: (x - r) times a positive factor.
    roots = rng.uniform(-0.9, 0.9, size=5)
    coef = np.stack([C.chebmul(C.chebfromroots([r]), [2.0, 0.3, 0.1]) for r in roots])
    got = _roots_in_bracket(coef)
    for row, value in zip(coef, got, strict=True):
        real = [z.real for z in C.chebroots(row) if abs(z.imag) < 1e-12 and abs(z.real) <= 1]
        assert value == pytest.approx(real[0], abs=1e-13)
    np.testing.assert_allclose(got, roots, atol=1e-13)


@pytest.mark.parametrize("model", [Newton(), Chebyshev(), EulerLotka(), Bisection()],
                         ids=lambda m: m.name)
def test_bad_input_is_an_input_error(model: object) -> None:
    k = FAMILIES.k[:2].copy()
    k[1, 7] = -0.02
    with pytest.raises(InputError, match=r"k has a negative value -0\.02 at index 7 of sample 1"):
        model.predict(k, FAMILIES.mu[:2], GRID.a)  # type: ignore[attr-defined]
    with pytest.raises(InputError, match="a must start at age 0"):
        model.predict(FAMILIES.k[:2], FAMILIES.mu[:2], GRID.a + 1.0)  # type: ignore[attr-defined]


def test_maternity_concentrated_at_age_zero_is_rejected() -> None:
    k = np.zeros((2, GRID.n))
    k[:, 0] = 1.0
    with pytest.raises(InputError, match="vanishes at every age a > 0 in sample 0"):
        Chebyshev().predict(k, FAMILIES.mu[:2], GRID.a)


@settings(max_examples=25, deadline=None)
@given(scale=st.floats(0.3, 3.0), shift=st.floats(0.0, 1.0), seed=st.integers(0, 10_000))
def test_chebyshev_matches_newton_on_scaled_families(scale: float, shift: float,
                                                     seed: int) -> None:
    sample = sample_paper_family(4, seed, GRID)
    k, mu = sample.k * scale, sample.mu + shift
    exact = lotka_sharpe(k, mu, GRID.a)
    np.testing.assert_allclose(Chebyshev().predict(k, mu, GRID.a), exact, atol=1e-10)
    order1 = EulerLotka(order=1).predict(k, mu, GRID.a)
    assert np.all(order1 <= exact + 1e-12)  # Jensen, for any sign of ln R0
