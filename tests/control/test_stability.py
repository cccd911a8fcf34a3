"""Theorem thm-spas quantities: Q, Ω_c, c*_δ (checked by brute force) and C_R of Lemma
lem-Delta_u (closed-form sup over T_R checked by sampling)."""

from __future__ import annotations

import itertools

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from lsbench.control import (
    c_star,
    default_plant,
    delta_u,
    lyapunov_v1,
    omega_c_boundary,
    r_eta,
    stability_constants,
    ultimate_bound,
)
from lsbench.control.stability import reduced_laws
from lsbench.errors import InputError
from lsbench.grid import age_grid


@pytest.fixture(scope="module")
def setup():
    plant = default_plant(age_grid(n=101))
    return plant, plant.steady_state(8.45)


def test_q_matrix_and_its_determinant(setup):
    _, eq = setup
    for beta, eps in [(1.0, 0.1), (0.3, 0.5), (2.0, 0.01)]:
        k = stability_constants(eq, beta, eps)
        assert np.linalg.det(k.Q) == pytest.approx(eps * (4 * beta * (1 + eps) - eps) / 4)
        assert k.lambda_min == pytest.approx(np.linalg.eigvalsh(k.Q).min())
        assert k.lambda_min > 0


def test_omega_c_boundary_is_the_level_set(setup):
    _, eq = setup
    k = stability_constants(eq)
    for c in (1e-10, 1e-3, 0.1, 2.0):
        points = omega_c_boundary(c, k, 512)
        np.testing.assert_allclose(lyapunov_v1(points, k), c, rtol=1e-9)
        # All four quadrants of the curve are covered.
        assert (points[:, 0] > 0).any() and (points[:, 0] < 0).any()
        assert (points[:, 1] > 0).any() and (points[:, 1] < 0).any()


def _brute_force_ok(plant, eq, c, delta, grid_points=201):
    """Ω_c ⊂ D* and u ≥ 0 on Ω_c for the ball's vertices and edge midpoints, on a dense
    η lattice (independent of the boundary parametrisation)."""
    k = stability_constants(eq)
    span = min(2.5, 4 * np.sqrt(c))  # Ω_c ⊂ [-span, span]² for these a, b
    h = np.linspace(-span, span, grid_points)
    eta = np.stack(np.meshgrid(h, h), axis=-1).reshape(-1, 2)
    edge = (np.abs(eta) == span).any(axis=1)
    assert (lyapunov_v1(eta[edge], k) > c).all()  # the lattice covers Ω_c
    inside = eta[lyapunov_v1(eta, k) <= c]
    errors = delta * np.array([[1, 0], [0, 1], [-1, 0], [0, -1], [.5, .5], [-.5, .5],
                               [.5, -.5], [-.5, -.5]])
    law = reduced_laws(plant, eq, errors)
    u = law.d0[:, None] - law.d1[:, None] * np.exp(-inside[:, 0]) + law.d2[:, None] * np.exp(
        inside[:, 1])
    return bool((r_eta(inside, k) < k.radius).all() and (u >= 0).all())


@pytest.mark.parametrize("delta", [0.0, 0.1, 0.25])
def test_c_star_against_brute_force(setup, delta):
    plant, eq = setup
    result = c_star(plant, eq, delta, boundary_samples=1024)
    assert result.c_star > 0
    assert _brute_force_ok(plant, eq, 0.98 * result.c_star, delta)
    assert not _brute_force_ok(plant, eq, 1.1 * result.c_star, delta)
    if result.limited_by == "positivity":
        assert result.min_u == pytest.approx(0.0, abs=1e-6)


def test_c_star_shrinks_with_delta(setup):
    plant, eq = setup
    values = [c_star(plant, eq, d, boundary_samples=512).c_star for d in (0, 0.05, 0.2, 0.3)]
    assert all(b <= a for a, b in itertools.pairwise(values))
    assert values[-1] < values[0]
    with pytest.raises(InputError, match="delta"):
        c_star(plant, eq, 5.0)


def test_c_r_sup_over_t_r_matches_sampling(setup):
    plant, eq = setup
    k = stability_constants(eq)
    R, delta = 0.5 * k.radius, 0.05
    bound = ultimate_bound(plant, eq, delta, R, c=0.05)
    # Sample T_R densely (in p = e^{-η1}, q = e^{η2}) and many errors in the ball.
    rng = np.random.default_rng(0)
    theta, rho = rng.uniform(0, 2 * np.pi, 4000), np.sqrt(rng.uniform(0, 1, 4000))
    rho[:500] = 1.0
    p = 1 - R / k.a * rho * np.cos(theta)
    q = 1 + R / k.b * rho * np.sin(theta)
    eta = np.stack([-np.log(p), np.log(q)], axis=-1)
    assert (r_eta(eta, k) <= R * (1 + 1e-9)).all()
    errors = rng.uniform(-1, 1, (200, 2))
    errors *= delta * rng.uniform(0.01, 1, (200, 1)) / np.abs(errors).sum(axis=1, keepdims=True)
    ratio = np.abs(delta_u(plant, eq, eta, errors)).max(axis=1) / np.abs(errors).sum(axis=1)
    assert ratio.max() <= bound.C_R * (1 + 1e-6)
    assert ratio.max() >= 0.9 * bound.C_R
    assert bound.radius == pytest.approx(k.c_eps * bound.C_R * delta / k.lambda_min)
    assert bound.mu_c is not None and bound.mu_c >= bound.radius


def test_ultimate_bound_rejects_r_outside_domain(setup):
    plant, eq = setup
    k = stability_constants(eq)
    with pytest.raises(InputError, match="R must lie"):
        ultimate_bound(plant, eq, 0.1, k.radius * 1.01)


@settings(max_examples=25, deadline=None)
@given(st.floats(-1.0, 1.0), st.floats(0.05, 1.0), st.floats(0, 2 * np.pi),
       st.floats(0.0, 1.0))
def test_lemma_delta_u_bound_holds(setup, direction, size, theta, rho):
    """|Δ_u(η, e)| <= C_R (|e1| + |e2|) for η ∈ T_R and |e1| + |e2| <= δ."""
    plant, eq = setup
    k = stability_constants(eq)
    R, delta = 0.6 * k.radius, 0.1
    bound = _bound_cache(plant, eq, delta, R)
    e = np.array([direction, 1 - abs(direction)]) * delta * size
    p = 1 - R / k.a * rho * np.cos(theta)
    q = 1 + R / k.b * rho * np.sin(theta)
    eta = np.array([[-np.log(p), np.log(q)]])
    value = abs(delta_u(plant, eq, eta, e[None])[0, 0])
    assert value <= bound.C_R * np.abs(e).sum() * (1 + 1e-6)


_BOUNDS: dict[tuple[float, float], object] = {}


def _bound_cache(plant, eq, delta, R):
    key = (delta, R)
    if key not in _BOUNDS:
        _BOUNDS[key] = ultimate_bound(plant, eq, delta, R)
    return _BOUNDS[key]
