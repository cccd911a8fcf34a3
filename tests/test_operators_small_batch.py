"""The small-batch path of the Lotka–Sharpe solve against the general path, its oracle.

``solve_lotka_sharpe`` sends batches below 4096 samples to the compiled kernel
(:mod:`lsbench._compiled`) or, without it, to :mod:`lsbench._small_batch` first;
``_solve_lotka_sharpe_general`` runs the general path alone. They must agree to rounding
on ζ, R0 and the bound on ``|F(ζ) - 1|``, and raise the same errors with the same
messages, at every batch size. Every test here runs twice: with the kernel and with the
numpy path (as under ``LSBENCH_NO_JIT=1``).
"""

from __future__ import annotations

import warnings

import numpy as np
import pytest

from lsbench import _small_batch, operators
from lsbench.data.families import sample_paper_family
from lsbench.errors import ConvergenceError, GridError, InputError, LsbenchError
from lsbench.grid import age_grid
from lsbench.operators import (
    RESIDUAL_TOL,
    _solve_lotka_sharpe_general,
    characteristic,
    lotka_sharpe,
    solve_lotka_sharpe,
)

GRID = age_grid()
SAMPLE = sample_paper_family(600, seed=11, a=GRID)
EPS = float(np.finfo(np.float64).eps)


@pytest.fixture(autouse=True, params=["compiled", "numpy"])
def small_path(request: pytest.FixtureRequest, monkeypatch: pytest.MonkeyPatch) -> str:
    """Which small-batch path ``solve_lotka_sharpe`` takes in this test."""
    if request.param == "compiled":
        assert operators._compiled_solve() is not None, operators.jit_unavailable()
    else:
        monkeypatch.setattr(operators, "_compiled_solve", lambda: None)
    return str(request.param)


def assert_same_solution(k: np.ndarray, mu: np.ndarray, a: object) -> None:
    new = solve_lotka_sharpe(k, mu, a)
    old = _solve_lotka_sharpe_general(k, mu, a)
    assert new.zeta.shape == old.zeta.shape == new.R0.shape == new.residual.shape
    assert new.iterations == old.iterations
    # Both are roots certified to |F - 1| <= 1e-13; the paths differ only in rounding.
    scale = np.maximum(1.0, np.abs(old.zeta))
    assert np.max(np.abs(new.zeta - old.zeta) / scale, initial=0.0) <= 2e-14
    # A sample the kernel defers is solved by the general path among the deferred rows
    # alone, and BLAS sums a product of one row in another order than one of several.
    assert np.allclose(new.R0, old.R0, rtol=4e-14, atol=0)
    assert np.max(np.abs(new.residual - old.residual), initial=0.0) <= 1e-15
    assert np.all(new.residual <= RESIDUAL_TOL)


@pytest.mark.parametrize("batch", [1, 2, 3, 7, 100, 600])
def test_paper_families_match_the_general_path(batch: int) -> None:
    k, mu = SAMPLE.k[:batch], SAMPLE.mu[:batch]
    assert_same_solution(k, mu, GRID.a)
    zeta = lotka_sharpe(k, mu, GRID.a)
    assert np.max(np.abs(characteristic(k, mu, zeta, GRID.a) - 1)) <= RESIDUAL_TOL


def test_most_zetas_are_identical_to_rounding(small_path: str) -> None:
    new = lotka_sharpe(SAMPLE.k, SAMPLE.mu, GRID)
    old = _solve_lotka_sharpe_general(SAMPLE.k, SAMPLE.mu, GRID).zeta
    relative = np.abs(new - old) / np.abs(old)
    if small_path == "numpy":
        # The same BLAS product forms the moments on both paths.
        assert np.median(relative) <= 1e-15
        assert np.mean(relative <= 4e-16) >= 0.9
    else:
        # The kernel sums the 501 terms of each moment in another order than BLAS: F
        # differs by a few ulps, ζ by that over F'(ζ) = -T (T, the generation time).
        assert np.median(relative) <= 8 * EPS
        assert np.max(relative) <= 64 * EPS


@pytest.mark.parametrize("batch", [1, 2, 100])
def test_the_small_path_itself_solves_paper_families(batch: int) -> None:
    # Guards against a silent hand-back: on the paper's families it must not defer.
    const = operators._small_batch_grid(GRID)
    k = np.ascontiguousarray(SAMPLE.k[:batch])
    mu = np.ascontiguousarray(SAMPLE.mu[:batch])
    found = _small_batch.solve(k, mu, const, RESIDUAL_TOL, operators._second_order_start)
    assert found is not None
    old = _solve_lotka_sharpe_general(k, mu, GRID)
    assert np.allclose(found[0], old.zeta, rtol=2e-14, atol=0)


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
def test_edge_cases_match_the_general_path(batch: int, k0: float, m: float) -> None:
    # Large |ζ| (re-expansion), R0 < 1 and R0 = 1, alone and among paper families.
    k = SAMPLE.k[:batch].copy()
    mu = SAMPLE.mu[:batch].copy()
    k[-1], mu[-1] = k0, m
    assert_same_solution(k, mu, GRID.a)
    assert_same_solution(k[-1], mu[-1], GRID.a)


def test_critical_population_is_exactly_zero_growth_on_both_paths() -> None:
    k, mu = np.ones(GRID.n), np.zeros(GRID.n)
    assert abs(float(lotka_sharpe(k, mu, GRID.a))) <= 1e-13
    assert_same_solution(k, mu, GRID.a)


def test_broadcast_mortality_and_batch_shapes() -> None:
    k = SAMPLE.k[:6].reshape(2, 3, GRID.n)
    mu = SAMPLE.mu[0]
    assert_same_solution(k, mu, GRID.a)
    assert lotka_sharpe(k, mu, GRID.a).shape == (2, 3)


def test_other_grids_and_the_size_limit() -> None:
    grid = age_grid(3.0, 51)
    sample = sample_paper_family(operators._SMALL_BATCH_MAX + 1, seed=5, a=grid)
    for batch in (1, 2, 50, operators._SMALL_BATCH_MAX, operators._SMALL_BATCH_MAX + 1):
        assert_same_solution(sample.k[:batch], sample.mu[:batch], grid.a)
    tiny = age_grid(1.0, 9)  # too few nodes for the small path: general path only
    assert not _small_batch.supported(tiny)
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
    assert float(lotka_sharpe(k, mu, a)) == float(
        _solve_lotka_sharpe_general(k, mu, np.linspace(0.0, 4.0, 201)).zeta
    )


# --- bad input: the same errors, word for word, at batch 1, 2 and 100 --------------------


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


def _raised(call: object) -> tuple[type[BaseException], str, tuple[object, ...]]:
    assert callable(call)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        with pytest.raises(LsbenchError) as info:
            call()
    error = info.value
    details = tuple(getattr(error, name, None) for name in ("argument", "value", "where"))
    return type(error), str(error), details


@pytest.mark.parametrize("batch", [1, 2, 100])
def test_bad_input_raises_the_general_paths_errors(batch: int) -> None:
    for name, k, mu in _bad_cases(batch):
        # At batch 1, also as single profiles (..., n) = (n,), where shapes still differ.
        single = batch == 1 and name != "mismatched"
        for kk, mm in ((k, mu), (k[-1], mu[-1])) if single else ((k, mu),):
            new = _raised(lambda kk=kk, mm=mm: lotka_sharpe(kk, mm, GRID.a))
            old = _raised(lambda kk=kk, mm=mm: _solve_lotka_sharpe_general(kk, mm, GRID.a))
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
    old = _raised(lambda: _solve_lotka_sharpe_general(k, mu, a))
    assert new[:2] == old[:2]
