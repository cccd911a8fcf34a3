"""The adaptive loop's compiled kernels against the numpy path they replace (the oracle)."""

from __future__ import annotations

from types import SimpleNamespace
from typing import Any

import numpy as np
import pytest

from lsbench import jit
from lsbench.control import default_plant, figure5_ic
from lsbench.control.adaptive import (
    AdaptiveGains,
    _moved_rows,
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


def test_the_trigger_kernel_asks_the_rows_the_numpy_trigger_asks() -> None:
    """adaptive_moved against _moved_rows: zero and positive tolerances, stopped cases,
    a NaN estimate (never a trigger) and a move just above and below the tolerance."""
    kernels = compiled_kernels()
    rng = np.random.default_rng(3)
    size, n = 5, 9
    asked_k, asked_mu = rng.random((2 * size, n)), rng.random((2 * size, n))
    k_hat, mu_hat = asked_k.copy(), asked_mu.copy()
    tolerance = np.array([0.0, 0.0, 1e-3, 1e-3, 1e-3, 1e-3, 1e-3, 1e-3, 1e-3, 1e-3])
    k_hat[2, 4] += 2e-3  # moved
    k_hat[3, 1] += 4e-4
    mu_hat[3, 2] += 4e-4  # 8e-4 in all: held
    k_hat[4, 0] += 6e-4
    mu_hat[4, 8] -= 6e-4  # 1.2e-3 in all: moved
    mu_hat[5, 3] = np.nan  # never asked while NaN
    k_hat[6, 6] += 1.0  # moved, but case 3 has stopped
    k_hat[9, 0] += 1e-2  # moved
    running = np.array([True, True, True, False, True])
    loop = SimpleNamespace(flat_k=k_hat, flat_mu=mu_hat)
    expected = _moved_rows(loop, asked_k, asked_mu, tolerance, running)  # type: ignore[arg-type]
    rows = np.full(2 * size, -1, dtype=np.int64)
    count = kernels.adaptive_moved(k_hat, mu_hat, asked_k, asked_mu, tolerance, running, rows)
    np.testing.assert_array_equal(rows[:count], expected)
    assert expected.tolist() == [0, 1, 2, 4, 9]
