"""The adaptive design of Section sec-adaptive and its estimate dataset (tiny sizes)."""

from __future__ import annotations

import numpy as np
import pytest

from lsbench.control import (
    AdaptiveGains,
    adaptive_dataset,
    default_plant,
    figure5_ic,
    simulate_adaptive,
)
from lsbench.data.families import sample_paper_family
from lsbench.errors import InputError
from lsbench.grid import age_grid
from lsbench.operators import lotka_sharpe


@pytest.fixture(scope="module")
def setup():
    plant = default_plant(age_grid(n=51))
    return plant, plant.steady_state(8.45)


def _drift_at_equilibrium(n: int) -> float:
    plant = default_plant(age_grid(n=n))
    eq = plant.steady_state(8.45)
    x0 = np.stack([eq.x1star, eq.x2star])
    run = simulate_adaptive(plant, eq, x0, plant.k, plant.mu, None, 2.0)
    assert run.trajectory.completed
    # x(0) = ∫ k x at equilibrium: the k̂ law has nothing to correct.
    np.testing.assert_allclose(run.k_hat, plant.k, rtol=1e-9)
    assert np.abs(run.trajectory.u - eq.u_star).max() < 10 * 2.0 / (n - 1)
    return float(np.abs(run.trajectory.zeta_hat - [eq.zeta1, eq.zeta2]).max())


def test_true_estimates_at_equilibrium_drift_only_by_discretisation():
    """At x = x* with k̂ = k, μ̂ = μ the update laws see no error except the O(h) one of the
    explicit filters and the finite-difference ∂a x: ζ̂ drifts by O(h)."""
    coarse, fine = _drift_at_equilibrium(51), _drift_at_equilibrium(201)
    assert fine < 3e-3
    assert coarse / fine > 3.0


def test_mismatched_estimates_converge(setup):
    """Figure 6 setting: estimates start from other family members; ζ̂ → ζ, u → u*."""
    plant, eq = setup
    start = sample_paper_family(2, 0, plant.grid)
    calls = []

    def exact(k, mu, a):
        calls.append(k.shape)
        return lotka_sharpe(k, mu, a)

    run = simulate_adaptive(plant, eq, figure5_ic(eq, plant.grid), start.k, start.mu, exact,
                            15.0, gains=AdaptiveGains(20.0, 20.0, 1.0))
    traj = run.trajectory
    assert traj.completed and len(calls) == traj.t.size and calls[0] == (2, 51)
    err0 = np.abs(traj.zeta_hat[0] - [eq.zeta1, eq.zeta2]).max()
    err1 = np.abs(traj.zeta_hat[-1] - [eq.zeta1, eq.zeta2]).max()
    assert err0 > 0.3 and err1 < 1e-2
    assert abs(traj.u[-1] - eq.u_star) < 2e-2 and np.abs(traj.eta[-1]).max() < 2e-2
    assert (run.k_hat >= 0).all() and (run.mu_hat >= 0).all()


def test_bad_online_estimate_is_a_failure(setup):
    plant, eq = setup
    x0 = np.stack([eq.x1star, eq.x2star])
    counter = iter(range(10**6))

    def broken(k, mu, a):
        return np.full(k.shape[0], np.nan) if next(counter) > 10 else lotka_sharpe(k, mu, a)

    run = simulate_adaptive(plant, eq, x0, plant.k, plant.mu, broken, 1.0)
    assert not run.trajectory.completed and "zeta_hat" in run.trajectory.failure
    assert run.trajectory.t.size <= 12


def test_adaptive_dataset_tiny():
    grid = age_grid(n=51)
    data = adaptive_dataset(4, 6, seed=3, horizon=2.0, a=grid)
    assert data.k.shape == (24, 51) and data.mu.shape == (24, 51)
    np.testing.assert_allclose(data.zeta, lotka_sharpe(data.k, data.mu, grid), rtol=1e-12)
    assert set(data.trajectory.tolist()) == {0, 1} and set(data.species.tolist()) == {0, 1}
    assert ((data.t >= 0) & (data.t <= 2.0)).all()
    assert data.params.shape == (4, 13) and data.metadata["pairs"] == 24
    again = adaptive_dataset(4, 6, seed=3, horizon=2.0, a=grid)
    np.testing.assert_array_equal(again.k, data.k)
    with pytest.raises(InputError, match="even"):
        adaptive_dataset(3, 6, a=grid)
