"""The PDE loop's compiled kernel against the numpy path it replaces (the oracle)."""

from __future__ import annotations

import os
import subprocess
import sys
from typing import Any

import numpy as np
import pytest

from lsbench import jit
from lsbench.control import approximate_controller, default_plant, figure5_ic, simulate_pde
from lsbench.control.pde import _compiled_kernel, simulate_pde_batch
from lsbench.grid import age_grid


def _simulate_pde_batch_numpy(*args: Any, **kwargs: Any) -> Any:
    """:func:`simulate_pde_batch` on its numpy path (the fallback, and the oracle)."""
    with jit.hidden("lsbench.control._compiled"):
        return simulate_pde_batch(*args, **kwargs)

pytestmark = pytest.mark.skipif(_compiled_kernel() is None,
                                reason="numba is not installed: the numpy path is the only one")


@pytest.fixture(scope="module")
def plant():
    return default_plant(age_grid(n=101))


def _batch(plant, offsets, x1star0s=(8.45,)):
    """One case per (setpoint, ζ̂ offset, start): plants, equilibria, laws, starts."""
    plants, eqs, laws, x0s = [], [], [], []
    for x1star0 in x1star0s:
        eq = plant.steady_state(x1star0)
        for dz in offsets:
            law = approximate_controller(plant, x1star0, [eq.zeta1 + dz[0], eq.zeta2 + dz[1]])
            for x0 in (figure5_ic(eq, plant.grid), 1.2 * np.stack([eq.x1star, eq.x2star])):
                plants.append(plant)
                eqs.append(eq)
                laws.append(law)
                x0s.append(x0)
    return plants, eqs, laws, x0s


def _assert_same(new, old):
    """Every recorded quantity to 1e-12 of its scale; reasons and stop steps exactly."""
    assert len(new) == len(old)
    for a, b in zip(new, old, strict=True):
        assert a.failure == b.failure
        assert a.t.size == b.t.size and a.horizon == b.horizon
        np.testing.assert_array_equal(a.t_x, b.t_x)
        for name in ("u", "eta", "x1", "x2"):
            va, vb = getattr(a, name), getattr(b, name)
            assert va.shape == vb.shape, name
            scale = float(np.max(np.abs(vb))) if vb.size else 0.0
            np.testing.assert_allclose(va, vb, rtol=1e-12, atol=1e-12 * scale, err_msg=name)


@pytest.mark.parametrize("options", [
    {}, {"scheme": "euler"}, {"actuation": "saturated"}, {"snapshots": 7},
])
def test_kernel_matches_the_numpy_path(plant, options):
    args = _batch(plant, [(0.0, 0.0), (-0.05, 0.03), (0.2, -0.1)], (8.45, 6.0))
    new = simulate_pde_batch(*args, 10.0, **options)
    old = _simulate_pde_batch_numpy(*args, 10.0, **options)
    assert all(t.completed for t in old)
    _assert_same(new, old)


def test_kernel_matches_on_the_default_grid():
    plant = default_plant()
    args = _batch(plant, [(0.0, 0.0), (0.02, -0.01)])
    _assert_same(simulate_pde_batch(*args, 3.0), _simulate_pde_batch_numpy(*args, 3.0))


def test_blow_ups_stop_at_the_same_step_with_the_same_reason(plant):
    # Far-off ζ̂ drive η out of the blow-up bound (small bound: it happens early) or the
    # state to inf/NaN; the good cases of the batch run on.
    args = _batch(plant, [(0.0, 0.0), (0.9, -0.9), (-3.0, 3.0), (40.0, -40.0)])
    for blowup in (30.0, 2.0):
        new = simulate_pde_batch(*args, 25.0, blowup=blowup)
        old = _simulate_pde_batch_numpy(*args, 25.0, blowup=blowup)
        _assert_same(new, old)
        assert new[0].completed and new[1].completed
        assert any(t.failure for t in old)
    reasons = {t.failure.split(": ", 1)[1] for t in old if t.failure}
    assert any("exceeds" in r for r in reasons)


def test_a_non_finite_state_stops_like_the_numpy_path(plant):
    eq = plant.steady_state(8.45)
    law = approximate_controller(plant, 8.45, [eq.zeta1, eq.zeta2])
    x0 = figure5_ic(eq, plant.grid)
    huge = x0 * 1e300  # u overflows, the densities vanish, 1 / <g2, x1> is inf
    args = ([plant] * 2, [eq] * 2, [law] * 2, [x0, huge])
    new = simulate_pde_batch(*args, 5.0, blowup=710.0)
    old = _simulate_pde_batch_numpy(*args, 5.0, blowup=710.0)
    _assert_same(new, old)
    assert new[0].completed and "no longer finite" in str(new[1].failure)


def test_a_case_does_not_depend_on_its_batch(plant):
    args = _batch(plant, [(0.0, 0.0), (-3.0, 3.0), (40.0, -40.0)])
    together = simulate_pde_batch(*args, 25.0)
    for i, traj in enumerate(together):
        alone = _simulate_pde_batch_numpy(*(a[i:i + 1] for a in args), 25.0)
        _assert_same([traj], alone)


def test_single_case_entry_uses_the_kernel(plant):
    eq = plant.steady_state(8.45)
    law = approximate_controller(plant, 8.45, [eq.zeta1, eq.zeta2])
    x0 = figure5_ic(eq, plant.grid)
    one = simulate_pde(plant, eq, law, x0, 2.0)
    _assert_same([one], _simulate_pde_batch_numpy([plant], [eq], [law], [x0], 2.0))


def test_no_jit_falls_back_to_numpy():
    code = ("from lsbench.control import default_plant, figure5_ic, nominal_controller, "
            "simulate_pde\nfrom lsbench.control import pde\nimport sys\n"
            "p = default_plant(); eq = p.steady_state(8.45)\n"
            "t = simulate_pde(p, eq, nominal_controller(p, eq), figure5_ic(eq, p.grid), 0.1)\n"
            "assert t.completed and pde._compiled_kernel() is None\n"
            "from lsbench.control import simulate_adaptive\n"
            "r = simulate_adaptive(p, eq, figure5_ic(eq, p.grid), p.k, p.mu, None, 0.05)\n"
            "assert r.trajectory.completed\n"
            "from lsbench import jit\n"
            "print(jit.unavailable(pde.KERNELS), 'numba' in sys.modules)")
    out = subprocess.run([sys.executable, "-c", code], check=True, capture_output=True,
                         text=True, env={**os.environ, "LSBENCH_NO_JIT": "1"}).stdout
    assert out.strip() == "LSBENCH_NO_JIT is set False"
