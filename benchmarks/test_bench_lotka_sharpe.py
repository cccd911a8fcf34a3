"""Benchmark of the exact solver against an exp pass and textbook bisection, in one run.

Run with ``make bench`` (pytest-benchmark; not part of ``make test``). The terminal
summary prints, for each batch size, the solver's time in units of one numpy exp
pass over the same (batch, n) array, and its throughput against bisection.

The bisection reference evaluates the residual the way eq. ``Lotkasharpe`` reads:
``trapezoid(k exp(-cumulative_trapezoid(ζ + μ)), a) - 1``, ~35 halvings from
[-10, 10] to 1e-9, one root at a time, as a script would. The ``bisection`` plugin
(trapezoid survival computed once per sample) is timed too, as a leaner baseline.

``lotka_sharpe`` runs the compiled kernel; role ``numpy path`` is the same call with the
kernel hidden (:func:`lsbench.jit.hidden`, as under ``LSBENCH_NO_JIT=1``), and role
``compiled kernel`` :func:`lsbench._compiled.solve` alone. The kernel is compiled (or
loaded from numba's cache) before any timing starts.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
import pytest
from lsbench_plugins.bisection import bisection_root
from scipy.integrate import cumulative_trapezoid, trapezoid

from lsbench import _compiled, jit, lotka_sharpe, operators
from lsbench.data.families import sample_paper_family
from lsbench.grid import age_grid
from lsbench.operators import RESIDUAL_TOL

GRID = age_grid()
SAMPLE = sample_paper_family(10_000, seed=0, a=GRID)
BISECTION_ROOTS = 20


def textbook_bisection(k: np.ndarray, mu: np.ndarray, a: np.ndarray) -> float:
    """ζ for one sample by bisection on the trapezoid residual, as eq. Lotkasharpe reads."""

    def residual(zeta: float) -> float:
        return float(trapezoid(k * np.exp(-cumulative_trapezoid(zeta + mu, a, initial=0.0)), a))

    lo, hi = -10.0, 10.0
    while hi - lo > 1e-9:
        mid = 0.5 * (lo + hi)
        if residual(mid) > 1.0:
            lo = mid
        else:
            hi = mid
    return 0.5 * (lo + hi)


def _per_root(solve: Callable[[np.ndarray, np.ndarray, np.ndarray], float]) -> Callable[[], None]:
    def run() -> None:
        for i in range(BISECTION_ROOTS):
            solve(SAMPLE.k[i], SAMPLE.mu[i], GRID.a)

    return run


BATCHES = [1, 2, 100, 10_000]


@pytest.fixture(scope="module", autouse=True)
def compiled_kernel() -> None:
    """Compile (or load) the kernel and run it once, so that no timing includes either."""
    assert operators._compiled_solve() is not None, jit.unavailable(operators.KERNELS)
    lotka_sharpe(SAMPLE.k[:3], SAMPLE.mu[:3], GRID.a)


@pytest.mark.parametrize("batch", BATCHES)
def test_numpy_path(benchmark, batch: int) -> None:  # type: ignore[no-untyped-def]
    benchmark.group = f"batch {batch}"
    benchmark.extra_info.update(role="numpy path", batch=batch)
    k, mu = SAMPLE.k[:batch], SAMPLE.mu[:batch]
    with jit.hidden("lsbench._compiled"):
        zeta = benchmark(lotka_sharpe, k, mu, GRID.a)
    assert zeta.shape == (batch,)


@pytest.mark.parametrize("batch", BATCHES)
def test_compiled_kernel(benchmark, batch: int) -> None:  # type: ignore[no-untyped-def]
    benchmark.group = f"batch {batch}"
    benchmark.extra_info.update(role="compiled kernel", batch=batch)
    k = np.ascontiguousarray(SAMPLE.k[:batch])
    mu = np.ascontiguousarray(SAMPLE.mu[:batch])
    const = operators._solver_constants(GRID)
    found = benchmark(_compiled.solve, k, mu, const, RESIDUAL_TOL)
    assert found is not None


@pytest.mark.parametrize("batch", BATCHES)
def test_exact_solver(benchmark, batch: int) -> None:  # type: ignore[no-untyped-def]
    benchmark.group = f"batch {batch}"
    benchmark.extra_info.update(role="lotka_sharpe", batch=batch)
    k, mu = SAMPLE.k[:batch], SAMPLE.mu[:batch]
    zeta = benchmark(lotka_sharpe, k, mu, GRID.a)
    assert zeta.shape == (batch,)


def test_exact_solver_single_profile(benchmark) -> None:  # type: ignore[no-untyped-def]
    # One profile of shape (n,), as the plugin is called.
    benchmark.group = "batch 1"
    benchmark.extra_info.update(role="lotka_sharpe (n,)", batch=1)
    zeta = benchmark(lotka_sharpe, SAMPLE.k[0], SAMPLE.mu[0], GRID.a)
    assert zeta.shape == ()


def test_bisection_plugin_single_root(benchmark) -> None:  # type: ignore[no-untyped-def]
    benchmark.group = "batch 1"
    benchmark.extra_info.update(role="bisection plugin", batch=1)
    benchmark(bisection_root, SAMPLE.k[0], SAMPLE.mu[0], GRID.a)


@pytest.mark.parametrize("batch", [1, 100, 10_000])
def test_exp_pass(benchmark, batch: int) -> None:  # type: ignore[no-untyped-def]
    benchmark.group = f"batch {batch}"
    benchmark.extra_info.update(role="exp", batch=batch)
    values = -SAMPLE.mu[:batch] * GRID.a
    benchmark(np.exp, values)


def test_textbook_bisection(benchmark) -> None:  # type: ignore[no-untyped-def]
    benchmark.group = "bisection"
    benchmark.extra_info.update(role="textbook", roots=BISECTION_ROOTS)
    benchmark.pedantic(_per_root(textbook_bisection), rounds=3, iterations=1)


def test_bisection_plugin(benchmark) -> None:  # type: ignore[no-untyped-def]
    benchmark.group = "bisection"
    benchmark.extra_info.update(role="plugin", roots=BISECTION_ROOTS)
    benchmark.pedantic(_per_root(bisection_root), rounds=3, iterations=1)
