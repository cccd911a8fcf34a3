"""Why the compiled kernels leave their exp pass to numpy: numpy's exp against a numba loop.

The solver's kernels (:mod:`lsbench._compiled`) and the adaptive loop's
(:mod:`lsbench.control._compiled`) stop before the survival's exp and resume after it:
on CPUs with AVX-512 numpy's exp runs vectorised over the whole (batch, n) array, where a
numba loop calls the scalar libm exp once per value; without AVX-512 the two are alike.
This benchmark times both on the arguments the solver exponentiates, ``-int_0^a μ`` of
the paper's families (n = 501), in one run. Run with ``make bench``; the ratio is the
median of ``numba exp loop`` over ``numpy exp`` in each batch's group.
"""

from __future__ import annotations

import math

import numba
import numpy as np
import pytest

from lsbench.data.families import sample_paper_family
from lsbench.grid import age_grid

GRID = age_grid()
LOG_SURVIVAL = -GRID.cumulative(sample_paper_family(10_000, seed=0, a=GRID).mu)


@numba.njit(cache=False)
def _exp_loop(values: np.ndarray, out: np.ndarray) -> None:  # pragma: no cover - compiled
    rows, n = values.shape
    for b in range(rows):
        for i in range(n):
            out[b, i] = math.exp(values[b, i])


@pytest.mark.parametrize("batch", [100, 10_000])
def test_numpy_exp(benchmark, batch: int) -> None:  # type: ignore[no-untyped-def]
    benchmark.group = f"exp pass, batch {batch}"
    benchmark.extra_info.update(role="numpy exp", batch=batch)
    values = np.ascontiguousarray(LOG_SURVIVAL[:batch])
    out = np.empty_like(values)
    benchmark(np.exp, values, out=out)
    assert np.array_equal(out, np.exp(values))


@pytest.mark.parametrize("batch", [100, 10_000])
def test_numba_exp_loop(benchmark, batch: int) -> None:  # type: ignore[no-untyped-def]
    benchmark.group = f"exp pass, batch {batch}"
    benchmark.extra_info.update(role="numba exp loop", batch=batch)
    values = np.ascontiguousarray(LOG_SURVIVAL[:batch])
    out = np.empty_like(values)
    _exp_loop(values, out)  # compile before timing
    benchmark(_exp_loop, values, out)
    # Two correctly rounded-to-an-ulp exps: the same values to rounding, not the bits.
    np.testing.assert_allclose(out, np.exp(values), rtol=4e-16, atol=0)
