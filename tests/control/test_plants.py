"""Plants: the PDE scheme's exact identities, its agreement with the reduced η-ODE, batching,
and blow-ups recorded as failures."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from lsbench.control import (
    approximate_controller,
    default_plant,
    lyapunov_v1,
    manifold_ic,
    nominal_controller,
    perturbed_ic,
    simulate_pde,
    simulate_pde_batch,
    simulate_reduced,
    stability_constants,
)
from lsbench.errors import InputError
from lsbench.grid import age_grid


@pytest.fixture(scope="module")
def setup():
    plant = default_plant(age_grid(n=101))
    eq = plant.steady_state(8.45)
    return plant, eq, nominal_controller(plant, eq)


def test_equilibrium_is_a_fixed_point_of_the_scheme(setup):
    plant, eq, law = setup
    traj = simulate_pde(plant, eq, law, np.stack([eq.x1star, eq.x2star]), 2.0)
    assert traj.completed
    np.testing.assert_allclose(traj.u, eq.u_star, rtol=1e-10)
    np.testing.assert_allclose(traj.eta, 0.0, atol=1e-10)
    np.testing.assert_allclose(traj.x1[-1], eq.x1star, rtol=1e-9)


def _manifold_error(n: int, horizon: float = 5.0) -> float:
    plant = default_plant(age_grid(n=n))
    eq = plant.steady_state(8.45)
    law = nominal_controller(plant, eq)
    eta0 = np.array([0.4, -0.3])
    pde = simulate_pde(plant, eq, law, manifold_ic(eq, eta0), horizon)
    ode = simulate_reduced(eq, law.reduced(eq), eta0, horizon, rtol=1e-12, atol=1e-13,
                           samples=pde.t.size)
    np.testing.assert_allclose(pde.t, ode.t, atol=1e-12)
    return float(np.abs(pde.eta - ode.eta).max())


def test_pde_on_the_manifold_is_the_reduced_ode_to_second_order():
    coarse, fine = _manifold_error(101), _manifold_error(201)
    assert fine < 1e-4
    assert 3.0 < coarse / fine < 5.0  # AB2: error ∝ h²


def test_euler_scheme_is_first_order(setup):
    plant, eq, law = setup
    x0 = manifold_ic(eq, [0.4, -0.3])
    ab2 = simulate_pde(plant, eq, law, x0, 3.0)
    euler = simulate_pde(plant, eq, law, x0, 3.0, scheme="euler")
    ode = simulate_reduced(eq, law.reduced(eq), [0.4, -0.3], 3.0, rtol=1e-12, atol=1e-13,
                           samples=ab2.t.size)
    assert np.abs(euler.eta - ode.eta).max() > 10 * np.abs(ab2.eta - ode.eta).max()


def test_batch_equals_single_runs(setup):
    plant, eq, law = setup
    x0s = [perturbed_ic(eq, plant.grid), manifold_ic(eq, [0.2, 0.1])]
    biased = approximate_controller(plant, eq.x1star0, [eq.zeta1 - 0.01, eq.zeta2])
    batch = simulate_pde_batch([plant] * 2, [eq] * 2, [law, biased], x0s, 2.0)
    for traj, single_law, x0 in zip(batch, [law, biased], x0s, strict=True):
        single = simulate_pde(plant, eq, single_law, x0, 2.0)
        np.testing.assert_array_equal(traj.u, single.u)
        np.testing.assert_array_equal(traj.x2, single.x2)


def test_blow_up_is_recorded_and_the_batch_survives(setup):
    plant, eq, law = setup
    wild = approximate_controller(plant, eq.x1star0, [eq.zeta1, eq.zeta2 + 1.5])
    x0 = perturbed_ic(eq, plant.grid)
    good, bad = simulate_pde_batch([plant] * 2, [eq] * 2, [law, wild], [x0, x0], 60.0,
                                   blowup=8.0)
    assert good.completed and good.t[-1] == pytest.approx(60.0)
    assert not bad.completed and "blew up" in bad.failure
    assert bad.t[-1] < 60.0 and np.isfinite(bad.eta).all()


def test_reduced_methods_agree(setup):
    _, eq, law = setup
    reduced = law.reduced(eq)
    runs = [simulate_reduced(eq, reduced, [0.5, -0.5], 10.0, method=m, rtol=1e-10,
                             atol=1e-12) for m in ("LSODA", "Radau", "BDF")]
    for other in runs[1:]:
        np.testing.assert_allclose(other.eta, runs[0].eta, atol=1e-6)
    with pytest.raises(InputError, match="method"):
        simulate_reduced(eq, reduced, [0.0, 0.0], 1.0, method="RK45")


@settings(max_examples=15, deadline=None)
@given(st.floats(-1.0, 1.0), st.floats(-0.6, 0.6))
def test_v1_decreases_along_the_nominal_reduced_loop(setup, h1, h2):
    """V̇1 = -φᵀQφ ≤ 0 for the exact controller (unconstrained u)."""
    _, eq, law = setup
    traj = simulate_reduced(eq, law.reduced(eq), [h1, h2], 5.0, samples=201)
    v = lyapunov_v1(traj.eta, stability_constants(eq))
    assert np.all(np.diff(v) <= 1e-9 * max(v[0], 1e-12) + 1e-13)


def test_bad_initial_condition_is_rejected(setup):
    plant, eq, law = setup
    x0 = np.stack([eq.x1star, -eq.x2star])
    with pytest.raises(InputError, match="species 2"):
        simulate_pde(plant, eq, law, x0, 1.0)
