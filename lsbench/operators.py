"""The exact operators of the paper: G_LS, G_κ, G_γ, G_π, R0 and the survival Π.

All functions are batched and pure: profiles have shape (..., n) on a uniform
age grid ``a`` of shape (n,) from 0 to A, scalars have shape (...). Every
integral uses the one quadrature of :mod:`lsbench.grid` (6th order), so the
discrete identities hold: ``F(ζ) = 1`` to ``tol`` at the returned ζ, and
``<π0, n> = κ`` to rounding.

Units: ζ, μ and k are rates (1 / time); ages and A are times. Errors of ζ are
absolute, in 1 / time.

Environment: ``LSBENCH_NO_JIT=1`` (read at the first Lotka–Sharpe solve of a process)
keeps the solve off its compiled kernel and numba unimported; the numpy path runs instead.
"""

from __future__ import annotations

import itertools
import os
from collections.abc import Callable, Iterator
from concurrent.futures import ThreadPoolExecutor
from contextlib import contextmanager
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from lsbench import _solver_grid
from lsbench._solver_grid import SolverGrid
from lsbench.errors import ConvergenceError, InputError, LsbenchError
from lsbench.grid import AgeGrid, as_grid
from lsbench.validation import as_profile, as_scalar_batch, broadcast_profiles

__all__ = [
    "LotkaSharpeSolution",
    "characteristic",
    "check_net_maternity",
    "gamma",
    "kappa",
    "limit_solver_threads",
    "lotka_sharpe",
    "net_reproduction",
    "pi0",
    "solve_lotka_sharpe",
    "solver_threads",
    "stable_age_profile",
    "survival",
]

FloatArray = NDArray[np.float64]
RESIDUAL_TOL = 1e-13
_MAX_ITER = 60
# Re-expansions allowed per sample; each moves the centre by up to 4 / A.
_MAX_ROUNDS = 200
_TAYLOR_TERMS = 24
# Rows per block of the moment sweep: few enough blocks that the per-call cost of numpy
# stays small, small enough that (2048, 501) float64 (8 MB) stays near cache.
_ROWS = 2048
# Trust region |ζ - ζc| A / 2 <= 2 of the truncated Taylor series.
_TRUST = 2.0
# exp overflows past ~709; beyond this |ζ| A the characteristic function is not
# representable in float64.
_EXP_LIMIT = 700.0


def _profiles(grid: AgeGrid, **named: ArrayLike) -> tuple[FloatArray, ...]:
    checked = {name: as_profile(name, value, grid.n) for name, value in named.items()}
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
    # einsum, not BLAS: each sample's sum in an order that does not depend on the batch.
    return np.asarray(np.einsum("...n,n->...", k_ * n_, grid.moment_weights),
                      dtype=np.float64)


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


def _moments_into(p: FloatArray, const: SolverGrid, out: FloatArray) -> None:
    """``ν_j = sum_i p_i u_i^j / j!`` (B, J) of the weighted maternity p (B, n), into out.

    ``u^j`` is even or odd in u about A/2, so each row is folded onto the nodes with
    u > 0: sums ``p(u) + p(-u)`` for the even moments, differences for the odd ones, and
    the centre node (u = 0, odd n) added to ν_0. Each moment is then one sum of products
    along a contiguous row by ``np.einsum`` (numpy's own loop, never BLAS), whose order
    depends on n alone: a sample's moments are the same bits at every batch size, block
    and thread count, where a BLAS product's order is not.
    """
    n = p.shape[1]
    half = n // 2
    right, left = p[:, n - half :], p[:, half - 1 :: -1]
    out[:, 0::2] = np.einsum("bi,ji->bj", right + left, const.even)
    out[:, 1::2] = np.einsum("bi,ji->bj", right - left, const.odd)
    if n % 2:
        out[:, 0] += p[:, half]


def _maternity_moments(
    k: FloatArray, mu: FloatArray, const: SolverGrid, centre: FloatArray | None = None
) -> tuple[FloatArray, bool]:
    """Moments ``ν_j = sum_i w_i k_i Π_i e^{-ζc a_i} u_i^j / j!`` (B, J) of the net
    maternity about ``ζc = centre`` (B,) (0 when None).

    Per block of ``_ROWS`` rows: ``int μ`` (:meth:`AgeGrid.cumulative_into`, row by
    row), one exp, the products with k and w, and the moments (:func:`_moments_into`).
    One (``_ROWS``, n) buffer is reused, so memory stays bounded and the buffer stays
    warm in cache. Every step is per row: each sample's moments depend on its own k and μ
    alone.

    The values are checked on the way, on blocks already in cache: the second result is
    true when some k or μ is negative, or non-finite (which leaves ``int μ`` or a moment
    non-finite), and the caller then words the error.
    """
    grid = const.grid
    rows = k.shape[0]
    moments = np.empty((rows, const.terms))
    buffer = np.empty((min(_ROWS, rows), grid.n))
    suspect = False
    # Bad values are caught below and reported by the caller; no warnings on the way.
    with np.errstate(invalid="ignore", over="ignore"):
        for start in range(0, rows, _ROWS):
            block = slice(start, start + _ROWS)
            k_rows, mu_rows = k[block], mu[block]
            suspect |= not (k_rows.min() >= 0 and mu_rows.min() >= 0)
            log_m = buffer[: k_rows.shape[0]]
            grid.cumulative_into(mu_rows, log_m)
            suspect |= not np.isfinite(log_m[:, -1]).all()
            np.negative(log_m, out=log_m)
            if centre is not None:
                log_m -= centre[block, None] * grid.a
            np.exp(log_m, out=log_m)
            log_m *= k_rows
            log_m *= grid.weights
            _moments_into(log_m, const, moments[block])
    return moments, suspect or not np.isfinite(moments).all()


@dataclass(frozen=True)
class _SeriesRoot:
    d: FloatArray
    residual_bound: FloatArray
    accepted: NDArray[np.bool_]


def _series_root(nu: FloatArray, d0: FloatArray, const: SolverGrid, tol: float) -> _SeriesRoot:
    """Root d of ``F(ζc + d) = e^{-d c} sum_j (-d)^j ν_j = 1``, by Newton on ``ln F``.

    ``ν`` (B, J) are the Taylor moments of ``p_i = w_i k_i Π_i e^{-ζc a_i}`` about
    ``c = A/2``. Steps stay in the trust region ``y = |d| A/2 <= 2``, where the
    truncated series differs from the discrete F by at most
    ``e^{-dc} ν_0 y^{J+1} / (J+1)! / (1 - y/(J+2))`` (all ``p_i >= 0``, ``|u_i| <= A/2``).
    ``residual_bound`` adds that and the rounding of the sum to ``|F_J(d) - 1|``, a
    rigorous bound on the discrete ``|F(ζc + d) - 1|``. Every operation is per row, and a
    row stops moving once it meets the stopping rule: a sample's root is the same bits
    whichever rows share its batch.
    """
    c, reach, terms = const.c, const.reach, const.terms
    d = np.minimum(np.maximum(d0, -reach), reach)
    log_f = np.zeros_like(d)
    rows = nu.shape[0]
    # The coefficients of S(x) = sum_j ν_j x^j and of S'(x) on x^j, one row each per
    # sample, so that one product and one sum give both.
    coefficients = np.zeros((rows, 2, terms))
    coefficients[:, 0] = nu
    np.multiply(nu[:, 1:], np.arange(1, terms), out=coefficients[:, 1, :-1])
    x_powers = np.ones((rows, 1, terms))
    powers = x_powers[:, 0, 1:]
    product = np.empty((rows, 2, terms))
    sums = np.empty((rows, 2))
    series, slope = sums[:, 0], sums[:, 1]
    for _ in range(const.max_iter):
        # S and S' at x = -d; the trust region keeps every term below ν_0 e^2, so plain
        # powers (running products, as np.vander's) lose nothing against Horner. Each
        # sum runs along one sample's contiguous row, as the moments' do.
        powers[:] = -d[:, None]
        np.multiply.accumulate(powers, axis=1, out=powers)
        np.multiply(coefficients, x_powers, out=product)
        np.add.reduce(product, axis=-1, out=sums)
        log_f = np.log(series) - d * c
        done = np.abs(np.expm1(log_f)) <= 0.25 * tol
        if done.all():
            break
        # g(d) = ln F = ln S(-d) - d c, so g'(d) = -S'/S - c.
        step = log_f / (c + slope / series)
        d = np.minimum(np.maximum(np.where(done, d, d + step), -reach), reach)
    y = np.abs(d) * c
    scale = np.exp(-d * c) * nu[:, 0]
    with np.errstate(divide="ignore"):
        tail = scale * np.exp(terms * np.log(y) - const.log_factorial)
    tail /= 1 - y / (terms + 1)
    rounding = const.rounding * scale * np.exp(y)
    bound = np.abs(np.expm1(log_f)) + tail + rounding
    return _SeriesRoot(d=d, residual_bound=bound, accepted=(bound <= tol) & (y < const.trust))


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
    k: FloatArray, mu: FloatArray, const: SolverGrid, tol: float,
    originals: tuple[FloatArray, FloatArray], offset: int,
) -> tuple[FloatArray, FloatArray, FloatArray, int]:
    """ζ, R0, the residual bound and the number of expansions for samples (B, n).

    ``originals`` are the whole inputs in their own batch shape, for wording an error;
    ``offset`` is the index of this block's first sample in them. Each sample's values
    depend on its own k and μ alone: it is re-expanded round by round as it would be by
    itself.
    """
    grid = const.grid
    nu, suspect = _maternity_moments(k, mu, const)
    if suspect:
        _profiles(grid, k=originals[0], mu=originals[1])
        raise ConvergenceError("F(ζ) overflows float64 for these profiles (k too large)")
    r0 = nu[:, 0].copy()
    check_net_maternity(r0, nu[:, 1] + (grid.A / 2) * nu[:, 0], offset)
    root = _series_root(nu, _second_order_start(nu, grid), const, tol)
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
        shifted = _maternity_moments(k[pending], mu[pending], const, centre)[0]
        again = _series_root(shifted, np.zeros_like(centre), const, tol)
        zeta[pending] = centre + again.d
        bound[pending] = again.residual_bound
        pending = pending[~again.accepted]
    return zeta, r0, bound, rounds


# Grids seen recently, by the bytes of their nodes: ``as_grid`` checks every node of ``a``
# (finite, from 0, uniform) on each call, and the same array comes back call after call.
_KNOWN_NODES: tuple[tuple[bytes, AgeGrid], ...] = ()
_KNOWN_NODES_MAX = 8
_SOLVER_GRIDS: dict[int, SolverGrid] = {}
_SOLVER_GRIDS_MAX = 32
# The threads a batch is split across (None: one per core this process may run on).
_THREADS: int | None = None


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


def _solver_constants(grid: AgeGrid) -> SolverGrid:
    """The solver's constants of ``grid`` (both paths read them), built on first use."""
    const = _SOLVER_GRIDS.get(id(grid))
    if const is None or const.grid is not grid:
        if len(_SOLVER_GRIDS) >= _SOLVER_GRIDS_MAX:
            _SOLVER_GRIDS.clear()
        const = SolverGrid.build(grid, terms=_TAYLOR_TERMS, trust=_TRUST, max_iter=_MAX_ITER)
        _SOLVER_GRIDS[id(grid)] = const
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
    at least ``2 × 2048`` rows are split across :func:`solver_threads` threads (numpy
    and the kernel release the GIL).

    On every grid with interior cells, a batch first runs the same algorithm in a compiled
    kernel (:mod:`lsbench._compiled`, numba), split across the threads likewise. Samples
    it cannot vouch for (bad values, no root, re-expansion) go to the numpy path, so
    errors and their messages are the same at every batch size. With ``LSBENCH_NO_JIT=1``,
    or when numba cannot be imported or compile the kernel, the numpy path solves the
    whole batch. The kernel compiles on the first call of a process, or loads from
    numba's on-disk cache.

    Reproducibility: on one machine and one path (kernel or numpy), a sample's ζ, R0 and
    bound are the same bits alone, in any batch, in any chunking and at any thread
    count: every sum runs along one sample's row, in an order fixed by n alone (no BLAS
    product). The two paths, and other CPUs, sum in other orders: they agree within the
    bound on ``|F(ζ) - 1|`` (ζ to about 1e-13 on the paper's families), not to the bit.
    Timings are in ``benchmarks/test_bench_lotka_sharpe.py``.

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
    if flat_k.shape[0] and _solver_grid.supported(grid):
        compiled = _compiled_solve()
        if compiled is not None:
            return _solve_compiled(compiled, flat_k, flat_mu, grid, tol, (k_, mu_))
    solution = _solve_general(flat_k, flat_mu, grid, tol, (k_, mu_))
    return solution.zeta, solution.R0, solution.residual, solution.iterations


def _solve_compiled(
    compiled: CompiledSolve, flat_k: FloatArray, flat_mu: FloatArray, grid: AgeGrid,
    tol: float, originals: tuple[FloatArray, FloatArray],
) -> tuple[FloatArray, FloatArray, FloatArray, int]:
    """The compiled kernel on k, mu (B, n), split across the threads as the numpy path
    (the kernels release the GIL); the samples it defers go to the numpy path, which
    solves each of them as it would alone.

    A deferred sample with bad values makes the numpy path raise; the whole batch is
    then solved by it once more, so that the error names the caller's sample.
    """
    const = _solver_constants(grid)
    # The kernel is compiled for aligned arrays; buffers unpickled out of band (as Dask
    # sends them) may not be, and a copy is cheap next to a second code path.
    k, mu = _aligned(flat_k), _aligned(flat_mu)
    parts = _split(k.shape[0]) if k.shape[0] >= 2 * _ROWS else []
    if len(parts) <= 1:
        zeta, r0, bound, defer = compiled(k, mu, const, tol)
    else:
        with ThreadPoolExecutor(max_workers=len(parts)) as pool:
            results = list(pool.map(lambda p: compiled(k[p], mu[p], const, tol), parts))
        # One concatenate per output by its literal index: a loop index would type them
        # all as the union of the four dtypes.
        zeta = np.concatenate([r[0] for r in results])
        r0 = np.concatenate([r[1] for r in results])
        bound = np.concatenate([r[2] for r in results])
        defer = np.concatenate([r[3] for r in results])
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
    [FloatArray, FloatArray, SolverGrid, float],
    tuple[FloatArray, FloatArray, FloatArray, NDArray[np.bool_]],
]
# The solver's kernel module; ``lsbench.jit.unavailable(KERNELS)`` says why it is not in use.
KERNELS = "lsbench._compiled"


def _compiled_solve() -> CompiledSolve | None:
    """:func:`lsbench._compiled.solve`, imported (and compiled, or loaded from numba's
    cache) on the first solve; None when ``LSBENCH_NO_JIT`` is set to
    anything but 0, or numba cannot be imported or compile the kernel
    (``lsbench.jit.unavailable(KERNELS)`` says why)."""
    from lsbench import jit

    module = jit.kernels(KERNELS)
    return None if module is None else module.solve


def _solve_general(
    flat_k: FloatArray, flat_mu: FloatArray, grid: AgeGrid, tol: float,
    originals: tuple[FloatArray, FloatArray],
) -> LotkaSharpeSolution:
    """The numpy path of :func:`solve_lotka_sharpe` on k, mu (B, n), C-contiguous.

    ``originals`` are the broadcast inputs (..., n): their batch shape is the result's,
    and the errors are worded on them.
    """
    k_, mu_ = originals
    shape = k_.shape[:-1]
    const = _solver_constants(grid)
    # Unaligned buffers (unpickled out of band) would make numpy's loops buffer them.
    flat_k, flat_mu = _aligned(flat_k), _aligned(flat_mu)
    parts = _split(flat_k.shape[0])

    def solve(part: slice) -> tuple[FloatArray, FloatArray, FloatArray, int]:
        return _solve_block(flat_k[part], flat_mu[part], const, tol, (k_, mu_), part.start)

    if len(parts) == 1:
        zeta, r0, bound, rounds = solve(parts[0])
    else:
        with ThreadPoolExecutor(max_workers=len(parts)) as pool:
            results = list(pool.map(solve, parts))
        zeta, r0, bound = (np.concatenate([r[i] for r in results]) for i in range(3))
        rounds = max(r[3] for r in results)
    return LotkaSharpeSolution(
        zeta=zeta.reshape(shape), R0=r0.reshape(shape), residual=bound.reshape(shape),
        iterations=rounds,
    )


def _split(batch: int) -> list[slice]:
    """Contiguous row ranges, one per thread, each at least one sweep block long."""
    workers = 1 if batch < 2 * _ROWS else max(1, min(solver_threads(), batch // _ROWS))
    edges = [batch * i // workers for i in range(workers + 1)]
    return [slice(lo, hi) for lo, hi in itertools.pairwise(edges)]


def solver_threads() -> int:
    """The threads a large batch of the Lotka–Sharpe solve is split across: the count
    :func:`limit_solver_threads` set, else one per core this process may run on.

    Batches below ``2 × 2048`` samples run on the calling thread. The count decides
    the time only, never a sample's bits.
    """
    if _THREADS is not None:
        return _THREADS
    cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count()
    return max(1, cores or 1)


@contextmanager
def limit_solver_threads(count: int) -> Iterator[None]:
    """A block in which :func:`solver_threads` is ``count`` (>= 1), for this process.

    Raises :class:`~lsbench.errors.InputError` for a count that is not a positive int.
    """
    global _THREADS
    if isinstance(count, bool) or not isinstance(count, int | np.integer) or count < 1:
        raise InputError(f"count must be a positive int, got {count!r}", argument="count",
                         value=count, where="limit_solver_threads")
    before = _THREADS
    _THREADS = int(count)
    try:
        yield
    finally:
        _THREADS = before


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
