"""The adaptive loop's compiled kernels against the numpy path they replace (the oracle)."""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest

from lsbench import jit
from lsbench.control import default_plant, figure5_ic
from lsbench.control.adaptive import (
    AdaptiveGains,
    simulate_adaptive_batch,
)
from lsbench.control.pde import compiled_kernels
from lsbench.data.families import sample_paper_family
from lsbench.grid import age_grid
from lsbench.operators import lotka_sharpe


def _simulate_adaptive_batch_numpy(*args: Any, **kwargs: Any) -> Any:
    """:func:`simulate_adaptive_batch` on its numpy path (the fallback, and the oracle)."""
    with jit.hidden("lsbench.control._compiled"):
        return simulate_adaptive_batch(*args, **kwargs)

pytestmark = pytest.mark.skipif(compiled_kernels() is None,
                                reason="numba is not installed: the numpy path is the only one")


def _cases(plant, size, seed=0):
    eq = plant.steady_state(8.45)
    start = sample_paper_family(2 * size, seed, plant.grid)
    return ([plant] * size, [eq] * size, [figure5_ic(eq, plant.grid)] * size,
            list(start.k.reshape(size, 2, -1)), list(start.mu.reshape(size, 2, -1)))


def _assert_same(new, old):
    """Every recorded quantity to 1e-12 of its scale; reasons and stop steps exactly."""
    for a, b in zip(new, old, strict=True):
        assert a.trajectory.failure == b.trajectory.failure
        assert a.trajectory.t.size == b.trajectory.t.size
        np.testing.assert_array_equal(a.recorded_t, b.recorded_t)
        pairs = [(getattr(a.trajectory, q), getattr(b.trajectory, q))
                 for q in ("u", "eta", "zeta_hat")]
        pairs += [(getattr(a, q), getattr(b, q))
                  for q in ("k_hat", "mu_hat", "recorded_k", "recorded_mu")]
        for one, two in pairs:
            assert one.shape == two.shape
            finite = np.isfinite(two)
            np.testing.assert_array_equal(np.isfinite(one), finite)
            scale = float(np.max(np.abs(two[finite]))) if finite.any() else 0.0
            np.testing.assert_allclose(one[finite], two[finite], rtol=1e-12,
                                       atol=1e-12 * scale)


@pytest.mark.parametrize("n, horizon, size", [(101, 5.0, 3), (501, 0.6, 2)])
def test_kernels_match_the_numpy_path(n, horizon, size):
    plant = default_plant(age_grid(n=n))
    args = _cases(plant, size)
    steps = round(horizon / plant.grid.h)
    record = [np.arange(0, steps + 1, 7 + b) for b in range(size)]
    options = dict(record_steps=record, gains=AdaptiveGains(gamma_k=30.0, alpha=2.0))
    new = simulate_adaptive_batch(*args, None, horizon, **options)
    old = _simulate_adaptive_batch_numpy(*args, None, horizon, **options)
    assert all(r.trajectory.completed for r in old)
    _assert_same(new, old)


def test_failing_cases_stop_at_the_same_step_with_the_same_reason():
    plant = default_plant(age_grid(n=101))
    args = _cases(plant, 4)

    def poisoned(k, mu, a):
        z = lotka_sharpe(k, mu, a)
        z[2:4] = np.where(z[2:4] > 0, -800.0, z[2:4])  # case 1: gains not representable
        z[4] = np.nan if z[4] > 0 else z[4]  # case 2: ζ̂ not finite
        z[6:] += 40.0  # case 3: a far-off ζ̂, the plant blows up
        return z

    new = simulate_adaptive_batch(*args, poisoned, 5.0, blowup=3.0)
    old = _simulate_adaptive_batch_numpy(*args, poisoned, 5.0, blowup=3.0)
    _assert_same(new, old)
    reasons = [r.trajectory.failure for r in old]
    assert reasons[0] is None
    assert "zeta_hat" in str(reasons[1]) and "zeta_hat is" in str(reasons[2])
    assert "blew up" in str(reasons[3])
