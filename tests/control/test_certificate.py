"""Theorem thm-spas per case: the certified δ (checked against c*_δ of eq:cdelta-star), the
proof's bounds β_c + μ_c (checked on simulated loops) and the closed-loop equilibrium η∞
under û(η; e) (checked against the simulated reduced loop)."""

from __future__ import annotations

import numpy as np
import pytest

from lsbench.control import (
    DEFAULT_X1STAR0,
    TheoremBounds,
    c_star,
    certified_delta,
    certified_delta_many,
    closed_loop_offset,
    default_plant,
    eta_rhs,
    lyapunov_v1,
    omega_c_boundary,
    r_eta,
    simulate_reduced,
    stability_constants,
    theorem_bounds,
    ultimate_bound,
)
from lsbench.control.certificate import _domain_level, _min_over_level, _separable_law
from lsbench.control.controller import ReducedLaw
from lsbench.control.stability import reduced_laws
from lsbench.errors import InputError
from lsbench.grid import age_grid
from lsbench.tasks.closed_loop import closed_loop_cases


@pytest.fixture(scope="module")
def cases():
    """(name, plant, eq, level) of the default plant's perturbed start and three sampled
    plants' starts (sampled-0's c*_0 is limited by positivity, the default's by D*)."""
    out = []
    for case in closed_loop_cases(3, 0, 101, random_starts=1, radius=0.2):
        eq = case.plant.steady_state(case.x1star0)
        level = float(lyapunov_v1(case.reduced_start(eq), stability_constants(eq)))
        out.append((case.name, case.plant, eq, level))
    return {name: (plant, eq, level) for name, plant, eq, level in out}


def _one(law: ReducedLaw, i: int) -> ReducedLaw:
    return ReducedLaw(d0=np.asarray(law.d0)[i], d1=np.asarray(law.d1)[i],
                      d2=np.asarray(law.d2)[i])


def _sphere(delta: float, count: int = 64) -> np.ndarray:
    theta = np.linspace(0.0, 2.0 * np.pi, count, endpoint=False)
    unit = np.stack([np.cos(theta), np.sin(theta)], axis=1)
    return delta * unit / np.abs(unit).sum(axis=1, keepdims=True)


def test_separable_law_reproduces_reduced_laws(cases):
    rng = np.random.default_rng(0)
    for plant, eq, _ in cases.values():
        scale = 0.5 * min(eq.zeta1, eq.zeta2)
        law = _separable_law(plant, eq, scale, 1.0, 0.1)
        errors = rng.uniform(-scale, scale, (40, 2))
        direct = reduced_laws(plant, eq, errors)
        for got, want in zip(law.coefficients(errors), (direct.d0, direct.d1, direct.d2),
                             strict=True):
            np.testing.assert_allclose(got, want, rtol=0, atol=1e-12)


def test_exact_minimum_over_omega_c_matches_the_sampled_boundary(cases):
    plant, eq, _ = cases["sampled-1"]
    k = stability_constants(eq)
    laws = reduced_laws(plant, eq, _sphere(0.02, 16))
    for c in (1e-4, 0.01, 0.04):
        eta = omega_c_boundary(c, k, 8192)
        sampled = np.asarray(laws(eta[:, None, :])).min(axis=0)
        exact = _min_over_level(np.asarray(laws.d0), np.asarray(laws.d1),
                                np.asarray(laws.d2), np.array(c), k)
        assert (exact <= sampled + 1e-12).all()
        np.testing.assert_allclose(exact, sampled, rtol=0, atol=1e-6)


def test_domain_level_is_c_star_domain_limit(cases):
    for plant, eq, _ in cases.values():
        want = c_star(plant, eq, 0.0).c_domain
        assert _domain_level(stability_constants(eq)) == pytest.approx(want, rel=1e-6)


@pytest.mark.parametrize("name", ["default-perturbed", "sampled-0", "sampled-1-random-0",
                                  "sampled-2"])
def test_certified_delta_is_where_c_star_crosses_the_level(cases, name):
    # eq:cdelta-star alone (ball=False): the proof's lower bound on c is tested apart.
    plant, eq, level = cases[name]
    delta = certified_delta(plant, eq, level, ball=False)
    assert certified_delta(plant, eq, level) <= delta * (1 + 1e-6)
    assert delta > 0
    assert c_star(plant, eq, delta).c_star > level * (1 - 1e-6)
    assert c_star(plant, eq, 1.05 * delta).c_star <= level


def test_certified_delta_is_zero_outside_omega_c_star_0(cases):
    plant, eq, _ = cases["sampled-0"]
    zero = c_star(plant, eq, 0.0)
    assert zero.limited_by == "positivity"
    assert certified_delta(plant, eq, 0.999 * zero.c_star) > 0
    assert certified_delta(plant, eq, 1.001 * zero.c_star) == 0.0  # u < 0 at e = 0
    assert certified_delta(plant, eq, 1.001 * zero.c_domain) == 0.0  # Ω_c ⊄ D*
    assert certified_delta(*cases["default-figure5"]) == 0.0


def test_certified_delta_many_agrees_with_one_at_a_time(cases):
    plants, eqs, levels = zip(*cases.values(), strict=True)
    together = certified_delta_many(plants, eqs, levels)
    alone = [certified_delta(p, e, c) for p, e, c in cases.values()]
    assert together.shape == (len(cases),)
    np.testing.assert_allclose(together, alone, rtol=1e-5, atol=0)
    # A start at the equilibrium itself (level 0) is in Ω_{c*_δ} up to where u(0; e) < 0,
    # but no ball of the proof's lower bound on c fits in Ω_0 = {0}.
    plant, eq, level = cases["default-perturbed"]
    assert certified_delta(plant, eq, 0.0, ball=False) > certified_delta(plant, eq, level,
                                                                         ball=False)
    assert certified_delta(plant, eq, 0.0) == 0.0


def test_certified_delta_rejects_bad_levels(cases):
    plant, eq, _ = cases["default-perturbed"]
    for bad in (-1e-3, float("nan"), float("inf")):
        with pytest.raises(InputError, match="level"):
            certified_delta(plant, eq, bad)
    with pytest.raises(InputError, match="one entry per start"):
        certified_delta_many([plant], [eq], [0.1, 0.2])
    with pytest.raises(InputError, match="rtol"):
        certified_delta(plant, eq, 0.1, rtol=0.0)


def test_theorem_bounds_are_the_proofs_functions(cases):
    plant, eq, level = cases["default-perturbed"]
    bounds = theorem_bounds(plant, eq, level, 1e-3)
    k = stability_constants(eq)
    r_max = float(r_eta(omega_c_boundary(level, k), k).max())
    assert abs(bounds.R - r_max) <= 1e-9 * r_max
    ub = ultimate_bound(plant, eq, 1e-3, bounds.R, c=level)
    assert (bounds.C_R, bounds.M_c, bounds.m_c, bounds.mu_c) == pytest.approx(
        (ub.C_R, ub.M_c, ub.m_c, ub.mu_c), rel=1e-12)
    assert bounds.decay == pytest.approx(k.lambda_min / (4 * ub.M_c))
    t = np.array([0.0, 1.0, 100.0])
    np.testing.assert_allclose(bounds.beta_c(0.3, t),
                               np.sqrt(ub.M_c / ub.m_c) * np.exp(-bounds.decay * t) * 0.3)
    np.testing.assert_allclose(bounds.bound(0.3, t) - bounds.beta_c(0.3, t), ub.mu_c)
    exact = theorem_bounds(plant, eq, level, 0.0)
    assert isinstance(exact, TheoremBounds)
    assert (exact.C_R, exact.mu_c) == (0.0, 0.0) and exact.M_c == bounds.M_c


def test_theorem_bounds_rejects_levels_outside_the_theorem(cases):
    plant, eq, _ = cases["default-perturbed"]
    for bad in (0.0, 0.2):  # c = 0, and Ω_c ⊄ D* (c_domain ≈ 0.157 here)
        with pytest.raises(InputError, match="level"):
            theorem_bounds(plant, eq, bad, 1e-3)
    with pytest.raises(InputError, match="delta"):
        theorem_bounds(plant, eq, 0.1, -1.0)


@pytest.mark.parametrize("name", ["default-perturbed", "sampled-2"])
def test_covered_loops_obey_the_theorem(cases, name):
    """At errors below the certified δ the simulated loop keeps u ≥ 0, stays in Ω_c and
    keeps r(η(t)) under β_c(r(η0), t) + μ_c(δ)."""
    plant, eq, level = cases[name]
    k = stability_constants(eq)
    delta = 0.5 * certified_delta(plant, eq, level)
    bounds = theorem_bounds(plant, eq, level, delta)
    errors = _sphere(delta, 8)
    laws = reduced_laws(plant, eq, errors)
    eta0 = next(c for c in closed_loop_cases(3, 0, 101, random_starts=1, radius=0.2)
                if c.name == name).reduced_start(eq)
    for i in range(len(errors)):
        run = simulate_reduced(eq, _one(laws, i), eta0, horizon=25.0, samples=501)
        assert run.failure is None
        assert run.u.min() >= 0
        assert lyapunov_v1(run.eta, k).max() <= level * (1 + 1e-9)
        r0 = float(r_eta(eta0, k))
        assert (r_eta(run.eta, k) <= bounds.bound(r0, run.t)).all()


def test_closed_loop_offset_is_zero_without_error_and_linear_in_it(cases):
    plant, eq, _ = cases["default-perturbed"]
    eta, r = closed_loop_offset(plant, eq, np.zeros((1, 2)))
    np.testing.assert_allclose(eta, 0.0, atol=1e-12)
    assert r[0] < 1e-12
    direction = np.array([[0.3, -0.7]])
    _, small = closed_loop_offset(plant, eq, 1e-5 * direction)
    _, large = closed_loop_offset(plant, eq, 1e-3 * direction)
    assert large[0] / small[0] == pytest.approx(100.0, rel=1e-2)
    # Errors of one sign on both species largely cancel (the offset follows |e1 - e2|).
    _, rs = closed_loop_offset(plant, eq, 1e-3 * np.array([[0.5, 0.5], [0.5, -0.5]]))
    assert rs[0] < 0.2 * rs[1]


def test_simulated_loop_ends_at_the_predicted_equilibrium(cases):
    plant, eq, _ = cases["sampled-0"]
    errors = np.array([[2e-3, -1e-3], [-4e-3, 0.0], [0.0, 5e-3]])
    eta_inf, r_inf = closed_loop_offset(plant, eq, errors)
    assert r_inf.shape == (3,) and eta_inf.shape == (3, 2)
    laws = reduced_laws(plant, eq, errors)
    eta0 = np.array([0.1, -0.1])
    for i in range(len(errors)):
        run = simulate_reduced(eq, _one(laws, i), eta0, horizon=120.0, samples=601)
        np.testing.assert_allclose(run.eta[-1], eta_inf[i], rtol=0, atol=1e-7)
    saturated, _ = closed_loop_offset(plant, eq, errors, actuation="saturated")
    np.testing.assert_allclose(saturated, eta_inf)  # û(η∞) > 0: saturation is inactive


def test_saturated_equilibrium_is_unforced_where_u_would_be_negative(cases):
    plant, eq, _ = cases["default-perturbed"]
    errors = np.array([[-1.0, 0.6]])
    raw, _ = closed_loop_offset(plant, eq, errors)
    law = _one(reduced_laws(plant, eq, errors), 0)
    assert float(law(raw[0])) < 0
    saturated, r = closed_loop_offset(plant, eq, errors, actuation="saturated")
    assert np.isfinite(r).all() and float(law(saturated[0])) <= 0
    np.testing.assert_allclose(eta_rhs(saturated[0], 0.0, eq), 0.0, atol=1e-12)


def test_closed_loop_offset_rejects_bad_errors(cases):
    plant, eq, _ = cases["default-perturbed"]
    with pytest.raises(InputError, match="errors"):
        closed_loop_offset(plant, eq, np.zeros(2))
    with pytest.raises(InputError, match="errors"):
        closed_loop_offset(plant, eq, np.array([[np.nan, 0.0]]))


def test_omega_c_is_not_invariant_below_the_level_of_eta_inf():
    """With e ≠ 0 the loop settles at η∞ ≠ 0: a start inside Ω_c with c < V1(η∞) leaves
    Ω_c, although c < c*_δ. Theorem thm-spas's "every c ∈ (0, c*_δ)" fails for such c."""
    plant = default_plant(age_grid(n=101))
    eq = plant.steady_state(DEFAULT_X1STAR0)
    k = stability_constants(eq)
    errors = np.array([[0.0, 1e-3]])
    eta_inf, _ = closed_loop_offset(plant, eq, errors)
    level_inf = float(lyapunov_v1(eta_inf[0], k))
    c = 0.5 * level_inf
    assert 0 < c < c_star(plant, eq, 1e-3).c_star
    run = simulate_reduced(eq, _one(reduced_laws(plant, eq, errors), 0), np.zeros(2),
                           horizon=60.0)
    assert lyapunov_v1(run.eta[-1], k) > 1.9 * c
