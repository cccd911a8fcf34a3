"""The exact operators against closed forms and independent references.

Closed forms first (Lambert W for constant rates, exponential and linear
fertility), then an adaptive-quadrature reference for smooth non-polynomial
rates, then the order of convergence, then the error messages, then the solver's
compiled kernel against its numpy path (``solve_lotka_sharpe_numpy``, the oracle):
the same roots within the stated tolerance and the same errors word for word.
"""

from __future__ import annotations

import warnings
from collections.abc import Callable

import numpy as np
import pytest
from oracles import solve_lotka_sharpe_numpy
from scipy.integrate import quad
from scipy.optimize import brentq
from scipy.special import lambertw

import lsbench
from lsbench import (
    ConvergenceError,
    GridError,
    InputError,
    LsbenchError,
    _solver_grid,
    age_grid,
    characteristic,
    lotka_sharpe,
    net_reproduction,
    solve_lotka_sharpe,
    survival,
)
from lsbench.data.families import sample_paper_family
from lsbench.operators import RESIDUAL_TOL


def constant_rate_zeta(k0: float, m: float, A: float = 1.0) -> float:
    """ζ for k ≡ k0, μ ≡ m: s = ζ + m solves s = k0 (1 - e^{-sA}).

    Multiplying by A e^{-sA}... gives sA = k0 A + W(-k0 A e^{-k0 A}); the branch is W0
    when k0 A > 1 (the root s > 0) and W-1 otherwise (the root s < 0).
    """
    x = k0 * A
    branch = 0 if x > 1 else -1
    return float((x + lambertw(-x * np.exp(-x), branch).real) / A - m)


@pytest.mark.parametrize(
    ("k0", "m"),
    [(2.0, 0.1), (5.0, 0.3), (1.5, 0.4), (3.0, 0.0), (0.5, 0.05), (0.2, 1.0), (0.9, 0.0)],
)
def test_constant_rates_match_lambert_w(k0: float, m: float) -> None:
    a = age_grid().a
    zeta = lotka_sharpe(np.full(a.size, k0), np.full(a.size, m), a)
    assert zeta.shape == ()
    assert abs(float(zeta) - constant_rate_zeta(k0, m)) <= 1e-12


@pytest.mark.parametrize("A", [0.5, 1.0, 3.0, 20.0])
def test_constant_rates_on_other_horizons(A: float) -> None:
    a = np.linspace(0.0, A, 401)
    k0 = 2.0 / A
    zeta = lotka_sharpe(np.full(a.size, k0), np.full(a.size, 0.1 / A), a)
    assert abs(float(zeta) - constant_rate_zeta(k0, 0.1 / A, A)) <= 1e-10 / A


def test_exponential_fertility_closed_form() -> None:
    # k = k0 e^{-λa}, μ ≡ m: the same Lambert form with s = ζ + m + λ.
    a = age_grid().a
    k0, lam, m = 4.0, 0.7, 0.2
    zeta = float(lotka_sharpe(k0 * np.exp(-lam * a), np.full(a.size, m), a))
    assert abs(zeta - (constant_rate_zeta(k0, 0.0) - m - lam)) <= 1e-12


def test_linear_fertility_closed_form() -> None:
    # k = k0 a, μ = 0: F(ζ) = k0 (1 - e^{-ζ}(1 + ζ)) / ζ², solved by brentq to 1e-15.
    a = age_grid().a
    k0 = 9.0

    def f(z: float) -> float:
        return k0 * (-np.expm1(-z) - z * np.exp(-z)) / z**2 - 1.0

    expected = brentq(f, 1e-6, 20.0, xtol=1e-15, rtol=1e-15)
    assert abs(float(lotka_sharpe(k0 * a, np.zeros(a.size), a)) - expected) <= 1e-12


def smooth_reference(k0: float, A: float = 1.0) -> tuple[float, object, object]:
    """A smooth non-polynomial case: k = k0 a e^{-a} (1 + cos 3a)/2, μ = 0.2 + 0.3 sin(2a)^2.

    ∫μ has the closed form 0.35 a - 0.0375 sin 4a, and F is integrated adaptively by quad,
    independently of lsbench's quadrature.
    """

    def k(x: np.ndarray | float) -> np.ndarray | float:
        return k0 * x * np.exp(-x) * (1 + np.cos(3 * x)) / 2

    def mu(x: np.ndarray | float) -> np.ndarray | float:
        return 0.2 + 0.3 * np.sin(2 * x) ** 2

    def F(z: float) -> float:
        value, _ = quad(
            lambda x: k(x) * np.exp(-(0.35 * x - 0.0375 * np.sin(4 * x)) - z * x),
            0.0, A, epsabs=1e-14, epsrel=1e-13, limit=200,
        )
        return value - 1.0

    return brentq(F, -5.0, 20.0, xtol=1e-15, rtol=1e-15), k, mu


def test_smooth_inputs_on_default_grid_within_1e9() -> None:
    expected, k, mu = smooth_reference(12.0)
    a = age_grid().a
    assert abs(float(lotka_sharpe(k(a), mu(a), a)) - expected) <= 1e-9


def test_at_least_fourth_order_convergence() -> None:
    expected, k, mu = smooth_reference(12.0)
    errors = []
    for n in (11, 21, 41, 81):
        a = np.linspace(0.0, 1.0, n)
        errors.append(abs(float(lotka_sharpe(k(a), mu(a), a)) - expected))
    orders = np.log2(np.array(errors[:-1]) / np.array(errors[1:]))
    assert np.all(orders >= 4.0), orders


def test_trapezoid_would_not_do() -> None:
    # The premise of the 6th-order rule: on the paper's families at n = 501 a trapezoid
    # solve is off by more than 1e-6, while lsbench at n = 501 and n = 2001 agree to 1e-9.
    from lsbench.data.families import profiles_from_params, sample_paper_family

    coarse = age_grid(1.0, 501)
    fine = age_grid(1.0, 2001)
    params = sample_paper_family(64, 3, coarse).params
    k, mu, _ = profiles_from_params(params, coarse)
    kf, muf, _ = profiles_from_params(params, fine)
    zeta = lotka_sharpe(k, mu, coarse)
    zeta_fine = lotka_sharpe(kf, muf, fine)
    assert np.max(np.abs(zeta - zeta_fine)) <= 1e-9
    h = coarse.h
    trap_cum = np.concatenate(
        [np.zeros((len(mu), 1)), np.cumsum((mu[:, 1:] + mu[:, :-1]) * h / 2, axis=1)], axis=1
    )

    def trap_F(z: np.ndarray) -> np.ndarray:
        g = k * np.exp(-trap_cum - z[:, None] * coarse.a)
        return np.asarray((g[:, 1:] + g[:, :-1]).sum(axis=1) * h / 2 - 1)

    lo, hi = np.full(len(k), -1.0), np.full(len(k), 10.0)
    for _ in range(60):
        mid = (lo + hi) / 2
        up = trap_F(mid) > 0
        lo, hi = np.where(up, mid, lo), np.where(up, hi, mid)
    assert np.max(np.abs(lo - zeta_fine)) > 1e-6


def test_residual_and_sign_of_zeta() -> None:
    from lsbench.data.families import sample_paper_family

    grid = age_grid()
    sample = sample_paper_family(300, 1, grid)
    scale = np.geomspace(0.2, 3.0, 300)[:, None]
    k = sample.k * scale
    solution = solve_lotka_sharpe(k, sample.mu, grid.a)
    r0 = net_reproduction(k, sample.mu, grid.a)
    assert np.allclose(solution.R0, r0, rtol=1e-13)
    assert np.all(np.sign(solution.zeta) == np.sign(np.log(r0)))
    assert np.all(solution.residual <= 1e-13)
    assert np.max(np.abs(characteristic(k, sample.mu, solution.zeta, grid.a) - 1)) <= 1e-13


def test_critical_population_has_zero_growth() -> None:
    a = age_grid().a
    k = np.ones(a.size)  # R0 = 1 with μ = 0 and A = 1
    assert abs(float(lotka_sharpe(k, np.zeros(a.size), a))) <= 1e-13


def test_large_and_negative_roots_are_found() -> None:
    a = age_grid().a
    for k0, m in [(40.0, 0.0), (0.01, 3.0), (1e-3, 0.0)]:
        zeta = float(lotka_sharpe(np.full(a.size, k0), np.full(a.size, m), a))
        assert abs(zeta - constant_rate_zeta(k0, m)) <= 1e-8 * max(1.0, abs(zeta))


def test_batch_shapes_and_broadcasting() -> None:
    grid = age_grid(2.0, 101)
    rng = np.random.default_rng(0)
    k = 1 + rng.random((2, 3, grid.n))
    mu = 0.1 + rng.random(grid.n)  # one mortality for every sample
    zeta = lotka_sharpe(k, mu, grid.a)
    assert zeta.shape == (2, 3) and zeta.dtype == np.float64
    one = lotka_sharpe(k[1, 2], mu, grid.a)
    assert abs(float(one) - zeta[1, 2]) <= 1e-14


def test_large_batch_matches_small_batches() -> None:
    from lsbench.data.families import sample_paper_family

    grid = age_grid()
    sample = sample_paper_family(5000, 2, grid)
    big = lotka_sharpe(sample.k, sample.mu, grid)
    small = np.concatenate(
        [lotka_sharpe(sample.k[i : i + 7], sample.mu[i : i + 7], grid) for i in range(0, 70, 7)]
    )
    assert np.max(np.abs(big[:70] - small)) <= 1e-13


def test_survival_of_constant_mortality_is_exponential() -> None:
    a = age_grid().a
    assert np.allclose(survival(np.full(a.size, 0.7), a), np.exp(-0.7 * a), rtol=0, atol=1e-14)


def test_public_api_is_reexported() -> None:
    for name in ("lotka_sharpe", "kappa", "gamma", "pi0", "net_reproduction", "survival",
                 "stable_age_profile", "solve_lotka_sharpe", "characteristic"):
        assert name in lsbench.__all__ and callable(getattr(lsbench, name))


# --- bad input -----------------------------------------------------------------------

A501 = age_grid().a


@pytest.mark.parametrize(
    ("k", "mu", "a", "error", "words"),
    [
        (np.r_[np.ones(17), -0.02, np.ones(483)], np.ones(501), A501, InputError,
         ["k", "-0.02", "index 17"]),
        (np.ones((4, 501)), np.where(np.arange(501) == 9, np.nan, 1.0) * np.ones((4, 1)), A501,
         InputError, ["mu", "nan", "index 9", "sample 0"]),
        (np.ones(501), np.r_[np.ones(500), np.inf], A501, InputError, ["mu", "inf", "index 500"]),
        (np.vstack([np.ones(501), np.zeros(501)]), np.ones(501), A501, InputError,
         ["k", "identically zero", "sample 1"]),
        (np.ones(501), np.ones(400), A501, InputError, ["mu", "(400,)", "501"]),
        (np.ones((3, 501)), np.ones((2, 501)), A501, InputError, ["mismatched", "k", "mu"]),
        (np.ones(5), np.ones(5), np.array([0.0, 0.1, 0.3, 0.4, 0.5]), GridError,
         ["not uniform", "index 2"]),
        (np.ones(5), np.ones(5), np.array([0.0, 0.2, 0.1, 0.3, 0.4]), GridError,
         ["not increasing", "index 2"]),
        (np.ones(2), np.ones(2), np.array([0.0, 1.0]), GridError, ["at least 3 points", "2"]),
        (np.ones(3), np.ones(3), np.array([0.5, 1.0, 1.5]), GridError, ["start at age 0"]),
        (np.r_[1.0, np.zeros(500)], np.ones(501), A501, InputError, ["vanishes", "a > 0"]),
    ],
)
def test_bad_input_names_argument_value_and_place(
    k: np.ndarray, mu: np.ndarray, a: np.ndarray, error: type[Exception], words: list[str]
) -> None:
    with pytest.raises(error) as info:
        lotka_sharpe(k, mu, a)
    message = str(info.value)
    for word in words:
        assert word in message, (word, message)


def test_errors_in_a_large_batch_name_the_sample_in_the_whole_batch() -> None:
    # Large batches are split across threads; indices must still be the caller's.
    a = age_grid(1.0, 51).a
    k = np.ones((5000, a.size))
    k[4321] = 0.0
    with pytest.raises(InputError, match="sample 4321"):
        lotka_sharpe(k, np.ones(a.size), a)
    k[4321] = 1.0
    k[4999, 7] = -1.0
    with pytest.raises(InputError, match="index 7 of sample 4999"):
        lotka_sharpe(k, np.ones(a.size), a)


# --- the compiled kernel against the numpy path -----------------------------------------
# solve_lotka_sharpe runs the kernel (numba) and hands the samples it cannot vouch for to
# the numpy path; under LSBENCH_NO_JIT=1 both sides below are the numpy path.

GRID = age_grid()
SAMPLE = sample_paper_family(600, seed=11, a=GRID)
# Both roots are certified to |F(ζ) - 1| <= 1e-13, and |F'(ζ)| = κ >= 0.2 on the paper's
# families, so they lie within 2e-13 / 0.2 = 1e-12 of each other. For the large roots of
# the edge cases (k ≡ k0 >> 1) κ falls like 1 / ζ: the tolerance scales with max(1, |ζ|).
ZETA_ATOL = 1e-12


def assert_same_solution(k: np.ndarray, mu: np.ndarray, a: object) -> None:
    new = solve_lotka_sharpe(k, mu, a)
    old = solve_lotka_sharpe_numpy(k, mu, a)
    assert new.zeta.shape == old.zeta.shape == new.R0.shape == new.residual.shape
    assert new.iterations == old.iterations
    scale = np.maximum(1.0, np.abs(old.zeta))
    assert np.max(np.abs(new.zeta - old.zeta) / scale, initial=0.0) <= ZETA_ATOL
    # R0 = ν_0: a sum of n positive terms, in another order on each path.
    assert np.allclose(new.R0, old.R0, rtol=1e-13, atol=0)
    assert np.all(new.residual <= RESIDUAL_TOL) and np.all(old.residual <= RESIDUAL_TOL)


@pytest.mark.parametrize("batch", [1, 2, 3, 7, 100, 600])
def test_paper_families_match_the_numpy_path(batch: int) -> None:
    k, mu = SAMPLE.k[:batch], SAMPLE.mu[:batch]
    assert_same_solution(k, mu, GRID.a)
    zeta = lotka_sharpe(k, mu, GRID.a)
    assert np.max(np.abs(characteristic(k, mu, zeta, GRID.a) - 1)) <= RESIDUAL_TOL


def test_single_profile_returns_a_scalar() -> None:
    solution = solve_lotka_sharpe(SAMPLE.k[0], SAMPLE.mu[0], GRID.a)
    assert solution.zeta.shape == solution.R0.shape == solution.residual.shape == ()
    assert solution.iterations == 1
    assert solution.zeta.dtype == np.float64


@pytest.mark.parametrize("batch", [1, 2, 100])
@pytest.mark.parametrize(
    ("k0", "m"),
    [(40.0, 0.0), (0.01, 3.0), (1e-3, 0.0), (1.0, 0.0), (0.9, 0.0), (5.0, 0.3), (150.0, 0.0)],
)
def test_edge_cases_match_the_numpy_path(batch: int, k0: float, m: float) -> None:
    # Large |ζ| (re-expansion), R0 < 1 and R0 = 1, alone and among paper families.
    k = SAMPLE.k[:batch].copy()
    mu = SAMPLE.mu[:batch].copy()
    k[-1], mu[-1] = k0, m
    assert_same_solution(k, mu, GRID.a)
    assert_same_solution(k[-1], mu[-1], GRID.a)


def test_broadcast_mortality_and_batch_shapes_match_the_numpy_path() -> None:
    k = SAMPLE.k[:6].reshape(2, 3, GRID.n)
    mu = SAMPLE.mu[0]
    assert_same_solution(k, mu, GRID.a)
    assert lotka_sharpe(k, mu, GRID.a).shape == (2, 3)


def test_other_grids_and_batches_split_across_threads() -> None:
    grid = age_grid(3.0, 51)
    sample = sample_paper_family(2 * 2048 + 1, seed=5, a=grid)
    for batch in (1, 2, 50, 2 * 2048 - 1, 2 * 2048 + 1):
        assert_same_solution(sample.k[:batch], sample.mu[:batch], grid.a)
    tiny = age_grid(1.0, 9)  # too few nodes for the kernel: the numpy path alone
    assert not _solver_grid.supported(tiny)
    assert_same_solution(np.full(9, 2.0), np.full(9, 0.1), tiny.a)


def test_the_grid_is_remembered_by_value_not_by_object() -> None:
    a = np.linspace(0.0, 2.0, 201)
    k, mu = np.full(201, 1.5), np.full(201, 0.2)
    first = float(lotka_sharpe(k, mu, a))
    assert float(lotka_sharpe(k, mu, list(a))) == first
    assert float(lotka_sharpe(k, mu, age_grid(2.0, 201))) == first
    a[-1] = 2.5  # the same array, now not uniform: it must be validated again
    with pytest.raises(GridError, match="not uniform"):
        lotka_sharpe(k, mu, a)
    a[:] = np.linspace(0.0, 4.0, 201)
    expected = float(solve_lotka_sharpe_numpy(k, mu, np.linspace(0.0, 4.0, 201)).zeta)
    assert abs(float(lotka_sharpe(k, mu, a)) - expected) <= ZETA_ATOL


def _bad_cases(batch: int) -> list[tuple[str, np.ndarray, np.ndarray]]:
    k = SAMPLE.k[:batch].copy()
    mu = SAMPLE.mu[:batch].copy()
    last = batch - 1

    def with_k(row: int, index: int | slice, value: float) -> tuple[np.ndarray, np.ndarray]:
        out = k.copy()
        out[row, index] = value
        return out, mu

    def with_mu(row: int, index: int | slice, value: float) -> tuple[np.ndarray, np.ndarray]:
        out = mu.copy()
        out[row, index] = value
        return k, out

    vanishing = k.copy()
    vanishing[last, 1:] = 0.0
    return [
        ("negative k", *with_k(last, 17, -0.02)),
        ("negative mu", *with_mu(last, 300, -1e-9)),
        ("nan k", *with_k(last, 3, np.nan)),
        ("nan mu", *with_mu(last, 9, np.nan)),
        ("inf k", *with_k(last, 250, np.inf)),
        ("inf mu", *with_mu(last, 500, np.inf)),
        ("-inf mu", *with_mu(last, 0, -np.inf)),
        ("huge k", *with_k(last, slice(None), 1e308)),
        ("huge mu", *with_mu(last, slice(None), 1e308)),
        ("zero k", *with_k(last, slice(None), 0.0)),
        ("vanishing k", vanishing, mu),
        ("short mu", k, mu[:, :400]),
        ("mismatched", np.ones((batch + 2, GRID.n)), np.ones((batch + 1, GRID.n))),
    ]


def _raised(call: Callable[[], object]) -> tuple[type[BaseException], str, tuple[object, ...]]:
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        with pytest.raises(LsbenchError) as info:
            call()
    error = info.value
    details = tuple(getattr(error, name, None) for name in ("argument", "value", "where"))
    return type(error), str(error), details


@pytest.mark.parametrize("batch", [1, 2, 100])
def test_bad_input_raises_the_numpy_paths_errors_word_for_word(batch: int) -> None:
    for name, k, mu in _bad_cases(batch):
        # At batch 1, also as single profiles (..., n) = (n,), where shapes still differ.
        single = batch == 1 and name != "mismatched"
        for kk, mm in ((k, mu), (k[-1], mu[-1])) if single else ((k, mu),):
            new = _raised(lambda kk=kk, mm=mm: lotka_sharpe(kk, mm, GRID.a))
            old = _raised(lambda kk=kk, mm=mm: solve_lotka_sharpe_numpy(kk, mm, GRID.a))
            assert new[:2] == old[:2], name
            assert repr(new[2]) == repr(old[2]), name
            assert issubclass(new[0], InputError | ConvergenceError), name


@pytest.mark.parametrize("batch", [1, 2, 100])
def test_bad_values_are_located_in_the_callers_batch(batch: int) -> None:
    k = SAMPLE.k[:batch].copy()
    k[batch - 1, 42] = -3.0
    with pytest.raises(InputError) as info:
        lotka_sharpe(k, SAMPLE.mu[:batch], GRID.a)
    assert f"index 42 of sample {batch - 1}" in str(info.value) or batch == 1
    assert "-3" in str(info.value)


def test_bad_grid_raises_the_same_error() -> None:
    a = GRID.a.copy()
    a[5] += 1e-4
    k, mu = SAMPLE.k[:2], SAMPLE.mu[:2]
    new = _raised(lambda: lotka_sharpe(k, mu, a))
    old = _raised(lambda: solve_lotka_sharpe_numpy(k, mu, a))
    assert new[:2] == old[:2]
