"""The exact operators of the paper: G_LS, G_κ, G_γ, G_π, R0 and the survival Π.

All functions are batched and pure: profiles have shape (..., n) on a uniform
age grid ``a`` of shape (n,) from 0 to A, scalars have shape (...). Every
integral uses the one quadrature of :mod:`lsbench.grid` (6th order), so the
discrete identities hold: ``F(ζ) = 1`` to ``tol`` at the returned ζ, and
``<π0, n> = κ`` to rounding.

Units: ζ, μ and k are rates (1 / time); ages and A are times. Errors of ζ are
absolute, in 1 / time.

Environment: ``LSBENCH_NO_JIT=1`` (read at the first small-batch solve of a process)
keeps the Lotka–Sharpe solve off its compiled kernel and numba unimported; the numpy
small-batch path runs instead.
"""

from __future__ import annotations

import itertools
import os
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from contextlib import AbstractContextManager, nullcontext
from dataclasses import dataclass
from functools import lru_cache

import numpy as np
from numpy.typing import ArrayLike, NDArray
from threadpoolctl import ThreadpoolController

from lsbench import _small_batch as small_batch
from lsbench._small_batch import SmallBatchGrid
from lsbench.errors import ConvergenceError, InputError, LsbenchError
from lsbench.grid import AgeGrid, as_grid
from lsbench.validation import as_profile, as_scalar_batch, broadcast_profiles

__all__ = [
    "LotkaSharpeSolution",
    "characteristic",
    "check_net_maternity",
    "gamma",
    "kappa",
    "lotka_sharpe",
    "net_reproduction",
    "pi0",
    "solve_lotka_sharpe",
    "stable_age_profile",
    "survival",
]

FloatArray = NDArray[np.float64]
RESIDUAL_TOL = 1e-13
_MAX_ITER = 60
# Re-expansions allowed per sample; each moves the centre by up to 4 / A.
_MAX_ROUNDS = 200
_TAYLOR_TERMS = 24
# Rows per block of the moment sweep: few enough blocks that the per-call cost of the
# matrix product stays small, small enough that (2048, 501) float64 (8 MB) stays near cache.
_ROWS = 2048
_LOG_FACTORIAL = float(np.sum(np.log(np.arange(1, _TAYLOR_TERMS + 1))))
# Trust region |ζ - ζc| A / 2 <= 2 of the truncated Taylor series.
_TRUST = 2.0
# exp overflows past ~709; beyond this |ζ| A the characteristic function is not
# representable in float64.
_EXP_LIMIT = 700.0


def _profiles(
    grid: AgeGrid, *, check_values: bool = True, **named: ArrayLike
) -> tuple[FloatArray, ...]:
    checked = {
        name: as_profile(name, value, grid.n, check_values=check_values)
        for name, value in named.items()
    }
    return broadcast_profiles(**checked)


def _log_survival(mu: FloatArray, grid: AgeGrid) -> FloatArray:
    """``-int_0^a mu(s) ds``, shape (..., n)."""
    return -grid.cumulative(mu)


def survival(mu: ArrayLike, a: ArrayLike | AgeGrid) -> FloatArray:
    """Survival ``Π(a) = exp(-int_0^a μ(s) ds)`` (section ``sec-oper``); shape (..., n)."""
    grid = as_grid(a)
    (mu_,) = _profiles(grid, mu=mu)
    return np.exp(_log_survival(mu_, grid))


def net_reproduction(k: ArrayLike, mu: ArrayLike, a: ArrayLike | AgeGrid) -> FloatArray:
    """Net reproduction number ``R0 = int_0^A k Π da`` (section ``sec-sims``); shape (...)."""
    grid = as_grid(a)
    k_, mu_ = _profiles(grid, k=k, mu=mu)
    return grid.integrate(k_ * np.exp(_log_survival(mu_, grid)))


def _log_profile(mu: FloatArray, zeta: FloatArray, grid: AgeGrid) -> FloatArray:
    """``-int_0^a (ζ + μ(s)) ds``, shape (..., n)."""
    zeta = as_scalar_batch("zeta", zeta)
    log_n = _log_survival(mu, grid)
    try:
        return log_n - zeta[..., None] * grid.a
    except ValueError:
        raise InputError(
            f"zeta has shape {zeta.shape}, which does not match the profiles' batch shape "
            f"{mu.shape[:-1]}",
            argument="zeta", value=zeta.shape,
        ) from None


def _exp_checked(log_values: FloatArray, what: str) -> FloatArray:
    if log_values.size and np.max(log_values) > _EXP_LIMIT:
        raise InputError(
            f"{what} overflows float64: exp({np.max(log_values):.4g}); ζ is too negative "
            "for this grid",
            argument="zeta", value=float(np.max(log_values)),
        )
    return np.exp(log_values)


def stable_age_profile(
    mu: ArrayLike, zeta: ArrayLike, a: ArrayLike | AgeGrid
) -> FloatArray:
    """Stable age profile ``n(a) = exp(-int_0^a (ζ + μ(s)) ds)`` (eq. ``ss_profiles``).

    ``mu`` has shape (..., n), ``zeta`` shape (...); returns shape (..., n).
    """
    grid = as_grid(a)
    (mu_,) = _profiles(grid, mu=mu)
    return _exp_checked(_log_profile(mu_, np.asarray(zeta, dtype=np.float64), grid), "n(a)")


def characteristic(
    k: ArrayLike, mu: ArrayLike, zeta: ArrayLike, a: ArrayLike | AgeGrid
) -> FloatArray:
    """The characteristic function ``F(ζ) = int_0^A k(a) exp(-int_0^a (ζ + μ)) da``.

    The Lotka–Sharpe condition (eq. ``Lotkasharpe``) is ``F(ζ) = 1``, so
    ``|F(ζ̂) - 1|`` is a label-free residual of an estimate ζ̂. Shapes: k, mu
    (..., n), zeta (...); returns (...).
    """
    grid = as_grid(a)
    k_, mu_ = _profiles(grid, k=k, mu=mu)
    n_ = _exp_checked(_log_profile(mu_, np.asarray(zeta, dtype=np.float64), grid), "n(a)")
    return grid.integrate(k_ * n_)


def kappa(k: ArrayLike, mu: ArrayLike, zeta: ArrayLike, a: ArrayLike | AgeGrid) -> FloatArray:
    """``G_κ: κ = int_0^A a k(a) n(a) da`` (section ``sec-oper``, eq. ``eq-kappahat`` at ζ̂).

    Uses the moment weights of the grid, so ``<π0, n> = κ`` holds to rounding.
    Shapes: k, mu (..., n), zeta (...); returns (...).
    """
    grid = as_grid(a)
    k_, mu_ = _profiles(grid, k=k, mu=mu)
    n_ = _exp_checked(_log_profile(mu_, np.asarray(zeta, dtype=np.float64), grid), "n(a)")
    return np.asarray((k_ * n_) @ grid.moment_weights, dtype=np.float64)


def gamma(g: ArrayLike, zeta: ArrayLike, mu: ArrayLike, a: ArrayLike | AgeGrid) -> FloatArray:
    """``G_γ: γ = int_0^A g(a) n(a) da``, n from (ζ, μ) (eqs. ``eq-gamma1hat``, ``eq-gamma2hat``).

    The argument order is the paper's ``G_γ(g, ζ, μ)``: ``γ1 = gamma(g1, ζ2, μ2)``.
    Shapes: g, mu (..., n), zeta (...); returns (...).
    """
    grid = as_grid(a)
    g_, mu_ = _profiles(grid, g=g, mu=mu)
    n_ = _exp_checked(_log_profile(mu_, np.asarray(zeta, dtype=np.float64), grid), "n(a)")
    return grid.integrate(g_ * n_)


def pi0(k: ArrayLike, mu: ArrayLike, zeta: ArrayLike, a: ArrayLike | AgeGrid) -> FloatArray:
    """``G_π: π0(a) = int_a^A k(s) exp(-int_a^s (ζ + μ)) ds`` (eq. ``eq-pihat`` at ζ̂).

    Computed in O(n) per sample as ``π0 = (int_a^A k n) / n(a)``, the tail summed from
    a = A down so that it keeps its relative accuracy where it is small.
    Shapes: k, mu (..., n), zeta (...); returns (..., n).
    """
    grid = as_grid(a)
    k_, mu_ = _profiles(grid, k=k, mu=mu)
    log_n = _log_profile(mu_, np.asarray(zeta, dtype=np.float64), grid)
    n_ = _exp_checked(log_n, "n(a)")
    # Sum the cells from the old end: `total - cumulative` would lose all relative
    # accuracy near a = A, where the tail is far smaller than the total.
    cells = grid.cell_integrals(k_ * n_)
    tail = np.zeros(n_.shape)
    np.cumsum(cells[..., ::-1], axis=-1, out=tail[..., -2::-1])
    with np.errstate(over="ignore", invalid="ignore"):
        out = tail * np.exp(-log_n)
    if not np.isfinite(out).all():
        raise InputError(
            "pi0 is not representable: n(a) underflows on this grid (ζ + μ too large)",
            argument="zeta", value=None,
        )
    return out


@dataclass(frozen=True)
class LotkaSharpeSolution:
    """Result of :func:`solve_lotka_sharpe`.

    Attributes
    ----------
    zeta:
        The root ζ, shape (...).
    R0:
        Net reproduction number, shape (...); ζ > 0 iff R0 > 1.
    residual:
        A rigorous upper bound on ``|F(ζ) - 1|`` at the returned ζ, shape (...).
    iterations:
        Taylor expansions used by the slowest sample (1 for ``|ζ| A < 4``).
    """

    zeta: FloatArray
    R0: FloatArray
    residual: FloatArray
    iterations: int


@lru_cache(maxsize=1)
def _blas_controller() -> ThreadpoolController:
    return ThreadpoolController()


def _blas_threads(count: int) -> AbstractContextManager[object]:
    """Limit BLAS to ``count`` threads: the solver's products are thin (K = n, N = 24),
    and a second BLAS thread that has to wait for a busy core stalls them by
    milliseconds, far more than it could save."""
    return _blas_controller().limit(limits=count, user_api="blas")


def _net_maternity(k: FloatArray, mu: FloatArray, grid: AgeGrid) -> FloatArray:
    """Quadrature-weighted net maternity ``w_i k_i Π_i``, shape (B, n)."""
    m = grid.cumulative(mu)
    np.negative(m, out=m)
    np.exp(m, out=m)
    m *= k
    m *= grid.weights
    return m


@lru_cache(maxsize=16)
def _taylor_basis(grid: AgeGrid) -> tuple[FloatArray, FloatArray]:
    """``V[i, j] = u_i^j / j!`` with ``u = a - A/2``: plain (n, J+1) and weighted ``w_i V[i, j]``.

    Centring at A/2 bounds ``|u| <= A/2``, which is what the truncation bound uses.
    """
    # Index arithmetic puts the centre node at exactly u = 0: a rounding residue there
    # would turn u^j into subnormals, which slow the matrix products a hundredfold.
    u = (np.arange(grid.n) - (grid.n - 1) / 2) * grid.h
    basis = np.ones((grid.n, _TAYLOR_TERMS))
    for j in range(1, _TAYLOR_TERMS):
        basis[:, j] = basis[:, j - 1] * u / j
    basis[np.abs(basis) < np.finfo(np.float64).tiny] = 0.0
    weighted = basis * grid.weights[:, None]
    basis.setflags(write=False)
    weighted.setflags(write=False)
    return basis, weighted


def _maternity_moments(
    k: FloatArray, mu: FloatArray, grid: AgeGrid
) -> tuple[FloatArray, bool]:
    """Moments ``ν_j = sum_i w_i k_i Π_i u_i^j / j!`` of the net maternity, shape (B, J+1).

    Per block of rows: one correlation and one cumulative sum for ``int μ``, one exp,
    one product with k, and one matrix product with the weighted Taylor basis (the
    weights w are folded into it). Working in blocks of ``_ROWS`` rows reuses one
    (``_ROWS``, n) buffer, so memory stays bounded and the buffer stays warm in cache.

    The values are checked on the way, on blocks already in cache: the second result is
    true when some k or μ is negative, or non-finite (which leaves ``int μ`` or a moment
    non-finite), and the caller then words the error.
    """
    basis = _taylor_basis(grid)[1]
    moments = np.empty((k.shape[0], _TAYLOR_TERMS))
    buffer = np.empty((min(_ROWS, k.shape[0]), grid.n))
    # Bad values are caught below and reported by the caller; no warnings on the way.
    with np.errstate(invalid="ignore", over="ignore"):
        return _sweep(k, mu, grid, basis, moments, buffer)


def _sweep(k: FloatArray, mu: FloatArray, grid: AgeGrid, basis: FloatArray,
           moments: FloatArray, buffer: FloatArray) -> tuple[FloatArray, bool]:
    suspect = False
    for start in range(0, k.shape[0], _ROWS):
        rows = slice(start, start + _ROWS)
        k_rows, mu_rows = k[rows], mu[rows]
        suspect |= not (k_rows.min() >= 0 and mu_rows.min() >= 0)
        log_survival = buffer[: k_rows.shape[0]]
        grid.cumulative_into(mu_rows, log_survival)
        suspect |= not np.isfinite(log_survival[:, -1]).all()
        np.negative(log_survival, out=log_survival)
        np.exp(log_survival, out=log_survival)
        log_survival *= k_rows
        np.matmul(log_survival, basis, out=moments[rows])
    return moments, suspect or not np.isfinite(moments).all()


@dataclass(frozen=True)
class _SeriesRoot:
    d: FloatArray
    residual_bound: FloatArray
    accepted: NDArray[np.bool_]


def _series_root(nu: FloatArray, d0: FloatArray, grid: AgeGrid, tol: float) -> _SeriesRoot:
    """Root d of ``F(ζc + d) = e^{-d c} sum_j (-d)^j ν_j = 1``, by Newton on ``ln F``.

    ``ν`` (B, J+1) are the Taylor moments of ``p_i = w_i k_i Π_i e^{-ζc a_i}`` about
    ``c = A/2``. Steps stay in the trust region ``y = |d| A/2 <= 2``, where the
    truncated series differs from the discrete F by at most
    ``e^{-dc} ν_0 y^{J+1} / (J+1)! / (1 - y/(J+2))`` (all ``p_i >= 0``, ``|u_i| <= A/2``).
    ``residual_bound`` adds that and the rounding of the sum to ``|F_J(d) - 1|``, a
    rigorous bound on the discrete ``|F(ζc + d) - 1|``.
    """
    c = grid.A / 2
    reach = _TRUST / c
    d = np.clip(d0, -reach, reach)
    log_f = np.zeros_like(d)
    scaled = nu[:, 1:] * np.arange(1, _TAYLOR_TERMS)
    for _ in range(_MAX_ITER):
        # S(x) = sum_j ν_j x^j and S'(x) at x = -d; the trust region keeps every
        # term below ν_0 e^2, so plain powers lose nothing against Horner.
        x_powers = np.vander(-d, _TAYLOR_TERMS, increasing=True)
        series = np.einsum("bj,bj->b", nu, x_powers)
        slope = np.einsum("bj,bj->b", scaled, x_powers[:, :-1])
        log_f = np.log(series) - d * c
        done = np.abs(np.expm1(log_f)) <= 0.25 * tol
        if done.all():
            break
        # g(d) = ln F = ln S(-d) - d c, so g'(d) = -S'/S - c.
        step = log_f / (c + slope / series)
        d = np.clip(np.where(done, d, d + step), -reach, reach)
    y = np.abs(d) * c
    scale = np.exp(-d * c) * nu[:, 0]
    with np.errstate(divide="ignore"):
        tail = scale * np.exp(_TAYLOR_TERMS * np.log(y) - _LOG_FACTORIAL)
    tail /= 1 - y / (_TAYLOR_TERMS + 1)
    rounding = 4 * _TAYLOR_TERMS * np.finfo(np.float64).eps * scale * np.exp(y)
    bound = np.abs(np.expm1(log_f)) + tail + rounding
    return _SeriesRoot(d=d, residual_bound=bound, accepted=(bound <= tol) & (y < _TRUST))


def _second_order_start(nu: FloatArray, grid: AgeGrid) -> FloatArray:
    """Second-order Euler–Lotka estimate from the moments at ζ = 0 (never below first order).

    ``ln R0 - ζ T + ζ^2 σ^2 / 2 = 0`` with T, σ^2 the mean and variance of the age at
    net maternity; its root nearest ``ln R0 / T`` is at least ``ln R0 / T``, which is
    itself a lower bound of ζ by Jensen's inequality.
    """
    r0 = nu[:, 0]
    mean_u = nu[:, 1] / r0
    T = mean_u + grid.A / 2
    var = 2 * nu[:, 2] / r0 - mean_u**2
    log_r0 = np.log(r0)
    first = log_r0 / T
    disc = T**2 - 2 * var * log_r0
    with np.errstate(invalid="ignore", divide="ignore"):
        second = (T - np.sqrt(disc)) / var
    ok = (disc > 0) & (var > 0) & np.isfinite(second)
    return np.asarray(np.where(ok, np.maximum(second, first), first), dtype=np.float64)


def check_net_maternity(r0: FloatArray, first_moment: FloatArray, offset: int = 0) -> None:
    """Refuse samples whose Lotka–Sharpe root does not exist or is not unique.

    ``r0`` = R0 and ``first_moment`` = ``int a k Π``, each (B,); ``offset`` is the index
    of the first of them in the caller's batch, for the messages.
    """
    # w_i > 0 and Π_i > 0, so R0 = 0 exactly when k vanishes at every node.
    zero = np.flatnonzero(~(r0 > 0))
    if zero.size:
        i = offset + int(zero[0])
        raise InputError(
            f"k is identically zero in sample {i}: there is no Lotka–Sharpe root",
            argument="k", value=0.0, where=f"sample {i}",
        )
    bad = np.flatnonzero(~(first_moment > 0))
    if bad.size:
        i = int(bad[0])
        raise InputError(
            f"k·Π vanishes at every age a > 0 in sample {offset + i}: F(ζ) is constant, "
            "so the Lotka–Sharpe condition has no unique root",
            argument="k", value=float(r0[i]), where=f"sample {offset + i}",
        )


def _solve_block(
    k: FloatArray, mu: FloatArray, grid: AgeGrid, tol: float,
    originals: tuple[FloatArray, FloatArray], offset: int,
) -> tuple[FloatArray, FloatArray, FloatArray, int]:
    """ζ, R0, the residual bound and the number of expansions for samples (B, n).

    ``originals`` are the whole inputs in their own batch shape, for wording an error;
    ``offset`` is the index of this block's first sample in them.
    """
    nu, suspect = _maternity_moments(k, mu, grid)
    if suspect:
        _profiles(grid, k=originals[0], mu=originals[1])
        raise ConvergenceError("F(ζ) overflows float64 for these profiles (k too large)")
    r0 = nu[:, 0].copy()
    check_net_maternity(r0, nu[:, 1] + (grid.A / 2) * nu[:, 0], offset)
    root = _series_root(nu, _second_order_start(nu, grid), grid, tol)
    zeta = root.d.copy()
    bound = root.residual_bound.copy()
    rounds = 1
    pending = np.flatnonzero(~root.accepted)
    # Roots outside the first expansion's trust region (|ζ| A >= 4), or not yet within
    # tolerance: re-centre the expansion at the current estimate and solve again.
    while pending.size:
        rounds += 1
        centre = zeta[pending]
        worst = int(np.argmax(np.abs(centre)))
        if rounds > _MAX_ROUNDS or abs(centre[worst]) * grid.A > _EXP_LIMIT:
            i = int(pending[worst])
            raise ConvergenceError(
                f"the Lotka–Sharpe solver did not reach |F(ζ) - 1| <= {tol:g} in sample "
                f"{offset + i} (ζ ≈ {zeta[i]:.6g}; |ζ| A must stay below {_EXP_LIMIT})"
            )
        m = _net_maternity(k[pending], mu[pending], grid)
        m *= np.exp(-centre[:, None] * grid.a)
        again = _series_root(m @ _taylor_basis(grid)[0], np.zeros_like(centre), grid, tol)
        zeta[pending] = centre + again.d
        bound[pending] = again.residual_bound
        pending = pending[~again.accepted]
    return zeta, r0, bound, rounds


# Batches of at most this many samples go to the small-batch path first: below 2 × _ROWS the
# general path runs on one thread, and is slower there at every size (measured).
_SMALL_BATCH_MAX = 2 * _ROWS - 1
# Grids seen recently, by the bytes of their nodes: validating ``a`` costs about as much
# as a small-batch solve, and the same array comes back call after call.
_KNOWN_NODES: tuple[tuple[bytes, AgeGrid], ...] = ()
_KNOWN_NODES_MAX = 8
_SMALL_GRIDS: dict[int, SmallBatchGrid] = {}
_SMALL_GRIDS_MAX = 32


def _grid(a: ArrayLike | AgeGrid) -> AgeGrid:
    """:func:`as_grid`, remembered by the nodes' bytes for float64 (n,) arrays.

    Equal bytes mean equal values, for which ``as_grid`` returns the same grid or
    raises; only arrays that passed are remembered, so errors are always its own.
    """
    global _KNOWN_NODES
    if isinstance(a, AgeGrid):
        return a
    if type(a) is np.ndarray and a.dtype == np.float64 and a.ndim == 1:
        key = a.tobytes()
        for known, grid in _KNOWN_NODES:
            if known == key:
                return grid
        grid = as_grid(a)
        _KNOWN_NODES = ((key, grid), *_KNOWN_NODES[: _KNOWN_NODES_MAX - 1])
        return grid
    return as_grid(a)


def _small_batch_grid(grid: AgeGrid) -> SmallBatchGrid:
    """The small-batch constants of ``grid``, built on first use."""
    const = _SMALL_GRIDS.get(id(grid))
    if const is None or const.grid is not grid:
        if len(_SMALL_GRIDS) >= _SMALL_GRIDS_MAX:
            _SMALL_GRIDS.clear()
        const = SmallBatchGrid.build(
            grid, _taylor_basis(grid)[1], trust=_TRUST, max_iter=_MAX_ITER,
            log_factorial=_LOG_FACTORIAL,
        )
        _SMALL_GRIDS[id(grid)] = const
    return const


def solve_lotka_sharpe(
    k: ArrayLike, mu: ArrayLike, a: ArrayLike | AgeGrid, *, tol: float = RESIDUAL_TOL
) -> LotkaSharpeSolution:
    """Solve the Lotka–Sharpe condition (eq. ``Lotkasharpe``) for the whole batch at once.

    ``F(ζ) = sum_i w_i k_i Π_i e^{-ζ a_i}`` is an exponential sum, so its Taylor series
    about any centre converges everywhere; with ages centred at A/2 the first 24
    moments of the net maternity give F to float64 accuracy within ``|ζ - ζc| A < 4``.
    One sweep over (k, μ) forms survival and those moments; Newton on ``ln F``
    (convex and decreasing) then runs on (B, 24) arrays from the second-order
    Euler–Lotka start. Each returned ζ carries a rigorous bound on ``|F(ζ) - 1|``
    (truncation + rounding) of at most ``tol``; samples that miss it, or whose root lies
    outside the trust region, are re-expanded about their current estimate. Batches of
    at least ``2 × 2048`` rows are split across the available cores (numpy releases the
    GIL in every kernel of the sweep), each thread with one BLAS thread.

    Every batch first runs the same algorithm in a compiled kernel
    (:mod:`lsbench._compiled`, numba; about a twentieth of the general path's time at
    batch 1, about half at 10,000), split across the cores likewise; each sample's ζ then
    depends on its own k and μ alone, the same to the bit in every batch and chunking.
    Samples it cannot vouch for (bad values, no root, re-expansion) go to the general
    path, so errors and their messages are the same at every batch size. With
    ``LSBENCH_NO_JIT=1``, or when numba cannot be imported or compile the kernel,
    batches below 4096 samples try the numpy small-batch path (:mod:`lsbench._small_batch`,
    about a sixth of the time at batch 1) instead. The kernel compiles on the first
    call of a process, or loads from numba's on-disk cache
    (``benchmarks/bench_jit_cache.py``).

    Shapes: k, mu (..., n) on ``a`` (n,); returns arrays of shape (...).
    """
    zeta, r0, bound, rounds = _solve(k, mu, a, tol)
    return LotkaSharpeSolution(zeta=zeta, R0=r0, residual=bound, iterations=rounds)


def _solve(
    k: ArrayLike, mu: ArrayLike, a: ArrayLike | AgeGrid, tol: float
) -> tuple[FloatArray, FloatArray, FloatArray, int]:
    """ζ, R0, the bound (each of the batch shape) and the expansions used."""
    grid = _grid(a)
    k_ = as_profile("k", k, grid.n, check_values=False)
    mu_ = as_profile("mu", mu, grid.n, check_values=False)
    if k_.shape != mu_.shape:
        k_, mu_ = broadcast_profiles(k=k_, mu=mu_)
    flat_k = np.ascontiguousarray(k_.reshape(-1, grid.n))
    flat_mu = np.ascontiguousarray(mu_.reshape(-1, grid.n))
    if flat_k.shape[0] and small_batch.supported(grid):
        compiled = _compiled_solve()
        if compiled is not None:
            return _solve_compiled(compiled, flat_k, flat_mu, grid, tol, (k_, mu_))
        if flat_k.shape[0] <= _SMALL_BATCH_MAX:
            found = _solve_small(flat_k, flat_mu, _small_batch_grid(grid), tol)
            if found is not None:
                shape = k_.shape[:-1]
                return (found[0].reshape(shape), found[1].reshape(shape),
                        found[2].reshape(shape), 1)
    solution = _solve_general(flat_k, flat_mu, grid, tol, (k_, mu_))
    return solution.zeta, solution.R0, solution.residual, solution.iterations


def _solve_small(
    flat_k: FloatArray, flat_mu: FloatArray, const: SmallBatchGrid, tol: float
) -> tuple[FloatArray, FloatArray, FloatArray] | None:
    """The numpy small-batch path; None hands the batch to the general path."""
    threads = (
        _blas_threads(1) if small_batch.needs_serial_blas(flat_k.shape[0], const)
        else nullcontext()
    )
    # Bad values are handed back to the general path, which words them; no warnings on
    # the way.
    with np.errstate(invalid="ignore", over="ignore"), threads:
        return small_batch.solve(flat_k, flat_mu, const, tol, _second_order_start)


def _solve_compiled(
    compiled: CompiledSolve, flat_k: FloatArray, flat_mu: FloatArray, grid: AgeGrid,
    tol: float, originals: tuple[FloatArray, FloatArray],
) -> tuple[FloatArray, FloatArray, FloatArray, int]:
    """The compiled kernel on k, mu (B, n), split across the cores as the general path
    (the kernels release the GIL); the samples it defers go to the general path.

    A deferred sample with bad values makes the general path raise; the whole batch is
    then solved by it once more, so that the error names the caller's sample.
    """
    const = _small_batch_grid(grid)
    # The kernel is compiled for aligned arrays; buffers unpickled out of band (as Dask
    # sends them) may not be, and a copy is cheap next to a second code path.
    k, mu = _aligned(flat_k), _aligned(flat_mu)
    parts = _split(k.shape[0]) if k.shape[0] >= 2 * _ROWS else []
    if len(parts) <= 1:
        zeta, r0, bound, defer = compiled(k, mu, const, tol)
    else:
        with ThreadPoolExecutor(max_workers=len(parts)) as pool:
            results = list(pool.map(lambda p: compiled(k[p], mu[p], const, tol), parts))
        zeta, r0, bound, defer = (np.concatenate([r[i] for r in results]) for i in range(4))
    rounds = 1
    if defer.any():
        pending = np.flatnonzero(defer)
        rows = (flat_k[pending], flat_mu[pending])
        try:
            solution = _solve_general(*rows, grid, tol, rows)
        except LsbenchError:
            solution = _solve_general(flat_k, flat_mu, grid, tol, originals)
            return solution.zeta, solution.R0, solution.residual, solution.iterations
        zeta[pending], r0[pending] = solution.zeta, solution.R0
        bound[pending] = solution.residual
        rounds = solution.iterations
    shape = originals[0].shape[:-1]
    return zeta.reshape(shape), r0.reshape(shape), bound.reshape(shape), rounds


def _aligned(values: FloatArray) -> FloatArray:
    return values if values.flags.aligned else values.copy()


CompiledSolve = Callable[
    [FloatArray, FloatArray, SmallBatchGrid, float],
    tuple[FloatArray, FloatArray, FloatArray, NDArray[np.bool_]],
]
def _compiled_solve() -> CompiledSolve | None:
    """:func:`lsbench._compiled.solve`, imported (and compiled, or loaded from numba's
    cache) on the first small-batch solve; None when ``LSBENCH_NO_JIT`` is set to
    anything but 0, or numba cannot be imported or compile the kernel
    (:func:`jit_unavailable` says why)."""
    from lsbench import jit

    module = jit.kernels("lsbench._compiled")
    return None if module is None else module.solve


def jit_unavailable() -> str | None:
    """Why the solver's compiled kernel is not in use (None when it is)."""
    from lsbench import jit

    return jit.unavailable("lsbench._compiled")


def _solve_general(
    flat_k: FloatArray, flat_mu: FloatArray, grid: AgeGrid, tol: float,
    originals: tuple[FloatArray, FloatArray],
) -> LotkaSharpeSolution:
    """The general path of :func:`solve_lotka_sharpe` on k, mu (B, n), C-contiguous.

    ``originals`` are the broadcast inputs (..., n): their batch shape is the result's,
    and the errors are worded on them.
    """
    k_, mu_ = originals
    shape = k_.shape[:-1]
    parts = _split(flat_k.shape[0])

    def solve(part: slice) -> tuple[FloatArray, FloatArray, FloatArray, int]:
        return _solve_block(flat_k[part], flat_mu[part], grid, tol, (k_, mu_), part.start)

    with _blas_threads(1):
        if len(parts) == 1:
            results = [solve(parts[0])]
        else:
            with ThreadPoolExecutor(max_workers=len(parts)) as pool:
                results = list(pool.map(solve, parts))
    zeta, r0, bound = (np.concatenate([r[i] for r in results]) for i in range(3))
    return LotkaSharpeSolution(
        zeta=zeta.reshape(shape), R0=r0.reshape(shape), residual=bound.reshape(shape),
        iterations=max(r[3] for r in results),
    )


def _solve_lotka_sharpe_general(
    k: ArrayLike, mu: ArrayLike, a: ArrayLike | AgeGrid, *, tol: float = RESIDUAL_TOL
) -> LotkaSharpeSolution:
    """:func:`solve_lotka_sharpe` by the general path alone, at any batch size.

    The oracle of the small-batch path in tests, and its baseline in benchmarks.
    """
    grid = as_grid(a)
    k_, mu_ = _profiles(grid, check_values=False, k=k, mu=mu)
    flat_k = np.ascontiguousarray(k_.reshape(-1, grid.n))
    flat_mu = np.ascontiguousarray(mu_.reshape(-1, grid.n))
    return _solve_general(flat_k, flat_mu, grid, tol, (k_, mu_))


def _split(batch: int) -> list[slice]:
    """Contiguous row ranges, one per core, each at least one sweep block long."""
    cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count()
    workers = max(1, min(cores or 1, batch // _ROWS))
    edges = np.linspace(0, batch, workers + 1).astype(int)
    return [slice(int(lo), int(hi)) for lo, hi in itertools.pairwise(edges)]


def lotka_sharpe(
    k: ArrayLike, mu: ArrayLike, a: ArrayLike | AgeGrid, *, tol: float = RESIDUAL_TOL
) -> FloatArray:
    """The Lotka–Sharpe operator ``G_LS: (k, μ) ↦ ζ`` (eq. ``Lotkasharpe``).

    Returns the unique real root of ``int_0^A k(a) exp(-int_0^a (ζ + μ)) da = 1``: ζ > 0
    when R0 > 1, ζ = 0 when R0 = 1, ζ < 0 when R0 < 1. Shapes: k, mu (..., n) on the
    uniform grid ``a`` (n,); returns (...). Error against the continuous operator is
    O(h^6) in absolute units of 1 / time (below 1e-9 for smooth inputs at n = 501).
    """
    return _solve(k, mu, a, tol)[0]
