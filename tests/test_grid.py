"""The shared quadrature: positivity, polynomial exactness, order, and the blocked form."""

from __future__ import annotations

import numpy as np
import pytest

from lsbench.grid import QUADRATURE_ORDER, age_grid, as_grid


def test_outer_weights_are_positive_for_every_size() -> None:
    # Positive weights keep F(ζ) a positive sum of exponentials: convex and decreasing.
    for n in range(3, 400):
        assert np.all(age_grid(1.0, n).weights > 0), n


@pytest.mark.parametrize("n", [6, 7, 10, 33, 501])
def test_exact_for_polynomials_below_the_order(n: int) -> None:
    grid = age_grid(2.0, n)
    for degree in range(QUADRATURE_ORDER):
        f = grid.a**degree
        exact = grid.a ** (degree + 1) / (degree + 1)
        assert np.allclose(grid.cumulative(f), exact, rtol=1e-13, atol=1e-14)
        assert abs(grid.integrate(f) - 2.0 ** (degree + 1) / (degree + 1)) <= 1e-12


def test_small_grids_are_exact_to_their_own_order() -> None:
    for n in (3, 4, 5):
        grid = age_grid(1.0, n)
        for degree in range(n):
            assert abs(grid.integrate(grid.a**degree) - 1 / (degree + 1)) <= 1e-14


def test_cumulative_converges_at_sixth_order() -> None:
    errors = []
    for n in (21, 41, 81, 161):
        grid = age_grid(1.0, n)
        exact = (np.exp(2 * grid.a) * (2 * np.cos(3 * grid.a) + 3 * np.sin(3 * grid.a)) - 2) / 13
        f = np.exp(2 * grid.a) * np.cos(3 * grid.a)
        errors.append(np.max(np.abs(grid.cumulative(f) - exact)))
    orders = np.log2(np.array(errors[:-1]) / np.array(errors[1:]))
    assert np.all(orders > 5.5), orders


@pytest.mark.parametrize("n", [3, 5, 16, 17, 64, 501, 1001])
def test_blocked_cumulative_matches_the_scan(n: int) -> None:
    grid = age_grid(1.0, n)
    f = np.random.default_rng(n).random((40, n))  # 40 rows takes the blocked path
    scan = np.zeros_like(f)
    scan[:, 1:] = np.cumsum(grid.cell_integrals(f), axis=-1)
    assert np.max(np.abs(grid.cumulative(f) - scan)) <= 1e-14 * n


def test_moment_weights_give_the_first_moment() -> None:
    grid = age_grid(3.0, 301)
    f = np.exp(-grid.a) * (1 + grid.a**2)
    expected = grid.integrate(grid.a * f)
    assert abs(grid.moment_weights @ f - expected) <= 1e-12


def test_as_grid_reuses_cached_grids() -> None:
    assert as_grid(np.linspace(0, 1, 501)) is age_grid()
