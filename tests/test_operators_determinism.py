"""A sample's answer never depends on its neighbours (one machine, one code path).

On a given machine and path (the compiled kernel, or the numpy path with the kernels
hidden, as under ``LSBENCH_NO_JIT=1``), a sample's ζ, R0 and residual bound are the same
bits alone, at every batch size, at every position in a batch, in every chunking and at
every thread count: each sum runs along one sample's row in an order fixed by n alone.
Every test here runs on both paths and compares a path with itself only. Across the
two paths the results agree within a stated tolerance, never to the bit.
"""

from __future__ import annotations

import importlib
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest
from oracles import solve_lotka_sharpe_numpy
from threadpoolctl import threadpool_limits

from lsbench import jit, operators
from lsbench.cli.solve import solve_chunked
from lsbench.data.families import sample_paper_family
from lsbench.errors import InputError
from lsbench.grid import age_grid
from lsbench.operators import RESIDUAL_TOL, limit_solver_threads, solve_lotka_sharpe

GRID = age_grid()
# Three sweep blocks and three more rows: split across 1, 2 and 3 threads at those counts.
LARGE = 3 * 2048 + 3
SAMPLE = sample_paper_family(LARGE, seed=19, a=GRID)
# Both roots are certified to |F(ζ) - 1| <= 1e-13, and F'(ζ) = -κ with κ >= 0.2 on the
# paper's families (κ, the mean age at net maternity in the stable population), so two
# certified roots lie within 2e-13 / 0.2 = 1e-12 of each other.
ZETA_ATOL = 1e-12


def _edge_rows() -> tuple[np.ndarray, np.ndarray]:
    """Samples off the kernel's happy path: re-expanded (|ζ| A >= 4), R0 < 1, R0 = 1."""
    cases = [(40.0, 0.0), (0.01, 3.0), (150.0, 0.0), (0.9, 0.0), (1.0, 0.0)]
    k = np.array([np.full(GRID.n, k0) for k0, _ in cases])
    mu = np.array([np.full(GRID.n, m) for _, m in cases])
    return k, mu


EDGE_K, EDGE_MU = _edge_rows()


def _use_kernel(monkeypatch: pytest.MonkeyPatch) -> None:
    """``solve_lotka_sharpe`` on the kernel, imported directly (so under LSBENCH_NO_JIT=1
    too): a failing numba fails the test rather than falling back."""
    kernel = importlib.import_module("lsbench._compiled")
    monkeypatch.setattr(operators, "_compiled_solve", lambda: kernel.solve)


@pytest.fixture(params=["kernel", "numpy"])
def path(request: pytest.FixtureRequest, monkeypatch: pytest.MonkeyPatch) -> Iterator[str]:
    """The code path ``solve_lotka_sharpe`` takes in this test."""
    if request.param == "kernel":
        _use_kernel(monkeypatch)
        yield "kernel"
    else:
        with jit.hidden("lsbench._compiled"):
            yield "numpy"


def _solve(k: np.ndarray, mu: np.ndarray) -> np.ndarray:
    """ζ, R0 and the bound, stacked (3, B)."""
    solution = solve_lotka_sharpe(k, mu, GRID.a)
    return np.stack([solution.zeta, solution.R0, solution.residual])


def _alone(k: np.ndarray, mu: np.ndarray) -> np.ndarray:
    """Each sample solved by itself, stacked (3, B)."""
    return np.concatenate([_solve(k[i : i + 1], mu[i : i + 1]) for i in range(k.shape[0])],
                          axis=1)


def _batch_with(probe_k: np.ndarray, probe_mu: np.ndarray, size: int, at: int
                ) -> tuple[np.ndarray, np.ndarray]:
    """A batch of ``size`` paper-family samples with the probe sample in row ``at``."""
    k, mu = SAMPLE.k[:size].copy(), SAMPLE.mu[:size].copy()
    k[at], mu[at] = probe_k, probe_mu
    return k, mu


@pytest.mark.parametrize("size", [1, 3, 4, 5, 9, 2048 + 3])
def test_a_sample_is_the_same_bits_alone_and_anywhere_in_a_batch(path: str, size: int) -> None:
    probes_k = np.concatenate([SAMPLE.k[-4:], EDGE_K])
    probes_mu = np.concatenate([SAMPLE.mu[-4:], EDGE_MU])
    alone = _alone(probes_k, probes_mu)
    # Every slot of the kernel's blocks of four, the ends, and the middle.
    places = sorted({0, 1, 2, 3, size // 2, size - 2, size - 1} & set(range(size)))
    for i in range(probes_k.shape[0]):
        for at in places:
            found = _solve(*_batch_with(probes_k[i], probes_mu[i], size, at))
            assert np.array_equal(found[:, at], alone[:, i]), (path, size, at, i)


def test_every_sample_of_a_batch_is_its_own_alone(path: str) -> None:
    k = np.concatenate([SAMPLE.k[:9], EDGE_K])
    mu = np.concatenate([SAMPLE.mu[:9], EDGE_MU])
    assert np.array_equal(_solve(k, mu), _alone(k, mu))


def test_chunked_calls_give_the_one_shot_bits(path: str) -> None:
    k = np.concatenate([SAMPLE.k, EDGE_K])
    mu = np.concatenate([SAMPLE.mu, EDGE_MU])
    whole = _solve(k, mu)
    for chunk in (3, 7, 2048, 2051, 5000):
        parts = [_solve(k[s : s + chunk], mu[s : s + chunk]) for s in range(0, k.shape[0], chunk)]
        assert np.array_equal(np.concatenate(parts, axis=1), whole), (path, chunk)


def test_the_thread_count_does_not_change_a_bit(path: str) -> None:
    k = np.concatenate([SAMPLE.k, EDGE_K])
    mu = np.concatenate([SAMPLE.mu, EDGE_MU])
    results = []
    for threads in (1, 2, 3):
        with limit_solver_threads(threads), threadpool_limits(limits=threads, user_api="blas"):
            assert len(operators._split(k.shape[0])) == threads
            results.append(_solve(k, mu))
    assert np.array_equal(results[0], results[1]) and np.array_equal(results[0], results[2])
    # The rows the thread split puts at the start or the end of a part, alone.
    rows = [0, 2049, 2050, 3074, 4098, LARGE - 1, LARGE + 2]
    assert np.array_equal(results[0][:, rows], _alone(k[rows], mu[rows]))


def test_the_cli_chunked_solve_gives_the_one_shot_bits(path: str, tmp_path: Path) -> None:
    sample = sample_paper_family(3 * 2048 + 517, 11, GRID)
    data = tmp_path / "d.npz"
    np.savez_compressed(data, a=GRID.a, k=sample.k, mu=sample.mu)
    whole = _solve(sample.k, sample.mu)
    for chunk_rows in (2048, 3, 1000):
        a, zeta, r0, residual, _ = solve_chunked(data, chunk_bytes=8 * GRID.n * chunk_rows)
        assert np.array_equal(a, GRID.a)
        assert np.array_equal(np.stack([zeta, r0, residual]), whole), (path, chunk_rows)


def test_the_two_paths_agree_within_the_stated_tolerance(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    k = np.concatenate([SAMPLE.k[:600], EDGE_K])
    mu = np.concatenate([SAMPLE.mu[:600], EDGE_MU])
    numpy_path = solve_lotka_sharpe_numpy(k, mu, GRID.a)
    _use_kernel(monkeypatch)
    kernel = solve_lotka_sharpe(k, mu, GRID.a)
    # κ = |F'(ζ)| falls like 1 / ζ for the edge cases' large roots: the tolerance
    # scales with max(1, |ζ|).
    scale = np.maximum(1.0, np.abs(numpy_path.zeta))
    assert np.max(np.abs(kernel.zeta - numpy_path.zeta) / scale) <= ZETA_ATOL
    # R0 = ν_0 is a sum of 501 positive terms in another order: a few ulps apart.
    assert np.allclose(kernel.R0, numpy_path.R0, rtol=1e-13, atol=0)
    assert np.all(kernel.residual <= RESIDUAL_TOL) and np.all(numpy_path.residual <= RESIDUAL_TOL)
    kappa = operators.kappa(k[:600], mu[:600], numpy_path.zeta[:600], GRID.a)
    assert kappa.min() >= 0.2  # the premise of ZETA_ATOL


def test_the_thread_knob_is_explicit_and_checked() -> None:
    default = operators.solver_threads()
    assert default >= 1
    with limit_solver_threads(2):
        assert operators.solver_threads() == 2
        with limit_solver_threads(1):
            assert operators.solver_threads() == 1
            assert len(operators._split(LARGE)) == 1
        assert operators.solver_threads() == 2
    assert operators.solver_threads() == default
    for bad in (0, -1, 1.5, True, "2"):
        with pytest.raises(InputError, match="count"), limit_solver_threads(bad):  # type: ignore[arg-type]
            pass


@pytest.mark.parametrize("size", [1, 3, 5, 9, 2048 + 3])
def test_the_other_operators_give_each_sample_its_own_bits(size: int) -> None:
    # κ, γ, π0, Π and R0 sum along each sample's row too (no BLAS gemv, whose last rows
    # of a batch are summed in another order): a sample's value is its value alone.
    from lsbench.operators import gamma, kappa, net_reproduction, pi0, survival

    k, mu, g = SAMPLE.k[:size], SAMPLE.mu[:size], SAMPLE.g[:size]
    zeta = solve_lotka_sharpe(k, mu, GRID.a).zeta
    batch = {"kappa": kappa(k, mu, zeta, GRID.a), "gamma": gamma(g, zeta, mu, GRID.a),
             "pi0": pi0(k, mu, zeta, GRID.a), "survival": survival(mu, GRID.a),
             "R0": net_reproduction(k, mu, GRID.a)}
    for i in sorted({0, size // 2, size - 1}):
        one = slice(i, i + 1)
        alone = {"kappa": kappa(k[one], mu[one], zeta[one], GRID.a),
                 "gamma": gamma(g[one], zeta[one], mu[one], GRID.a),
                 "pi0": pi0(k[one], mu[one], zeta[one], GRID.a),
                 "survival": survival(mu[one], GRID.a),
                 "R0": net_reproduction(k[one], mu[one], GRID.a)}
        for name, values in alone.items():
            assert np.array_equal(values[0], batch[name][i]), (name, size, i)
