"""The adaptive loop's per-step workspace against the reference operators it replaces."""

from __future__ import annotations

import numpy as np
import pytest

from lsbench.control import default_plant, figure5_ic, simulate_adaptive
from lsbench.control.adaptive import _GainsWorkspace, _gradient, simulate_adaptive_batch
from lsbench.control.controller import controller_gains
from lsbench.data.families import sample_paper_family
from lsbench.grid import age_grid
from lsbench.operators import lotka_sharpe


@pytest.fixture(scope="module")
def plant():
    return default_plant(age_grid(n=101))


def test_workspace_gains_match_controller_gains(plant):
    grid = plant.grid
    draw = sample_paper_family(6, 3, grid)
    k, mu = draw.k.reshape(3, 2, grid.n), draw.mu.reshape(3, 2, grid.n)
    g = np.stack([plant.g] * 3)
    zeta = lotka_sharpe(draw.k, draw.mu, grid).reshape(3, 2) + 0.05
    kappa, gamma_, pi0, usable = _GainsWorkspace(grid, g)(k, mu, zeta)
    reference = controller_gains(k, mu, g, zeta, grid)
    assert usable.all()
    np.testing.assert_allclose(kappa, reference.kappa_hat, rtol=1e-13)
    np.testing.assert_allclose(gamma_, reference.gamma_hat, rtol=1e-13)
    np.testing.assert_allclose(pi0, reference.pi0_hat, rtol=1e-12, atol=1e-300)


def test_workspace_flags_only_the_unusable_case(plant):
    grid = plant.grid
    k = np.stack([plant.k, plant.k])
    mu = np.stack([plant.mu, plant.mu])
    g = np.stack([plant.g, plant.g])
    zeta = np.array([[0.5, 0.5], [-800.0, 0.5]])  # n(a) overflows for case 1
    with np.errstate(all="ignore"):
        *_, usable = _GainsWorkspace(grid, g)(k, mu, zeta)
    assert usable.tolist() == [True, False]


def test_gradient_matches_numpy(plant):
    x = np.random.default_rng(0).random((2, 2, plant.grid.n))
    out = np.empty_like(x)
    np.testing.assert_allclose(_gradient(x, plant.grid.h, out),
                               np.gradient(x, plant.grid.h, axis=-1, edge_order=2),
                               rtol=1e-12, atol=1e-9)


def test_unusable_estimate_fails_its_case_with_the_controllers_reason(plant):
    eq = plant.steady_state(8.45)
    x0 = figure5_ic(eq, plant.grid)

    def poisoned(k, mu, a):
        z = lotka_sharpe(k, mu, a)
        z[2:] = -800.0  # case 1 only: gains not representable
        return z

    runs = simulate_adaptive_batch([plant] * 2, [eq] * 2, [x0] * 2, [plant.k] * 2,
                                   [plant.mu] * 2, poisoned, 0.2)
    assert runs[0].trajectory.completed
    assert not runs[1].trajectory.completed
    assert "zeta_hat" in (runs[1].trajectory.failure or "")
    assert runs[1].trajectory.t.size == 1


def test_predict_time_is_part_of_the_loop_time(plant):
    eq = plant.steady_state(8.45)
    run = simulate_adaptive(plant, eq, figure5_ic(eq, plant.grid), plant.k, plant.mu, None, 0.5)
    assert 0.0 < run.predict_seconds < run.seconds
