"""The Lotka–Sharpe solve (eq. ``Lotkasharpe``) as a compiled kernel (numba).

The algorithm of :func:`lsbench.operators.solve_lotka_sharpe`'s numpy path, on the same
per-grid constants (:class:`~lsbench._solver_grid.SolverGrid`): ``-int_0^a μ`` by the
grid's 6th-order cell weights and one running sum, the net maternity, the 24 Taylor
moments, the second-order Euler–Lotka start, Newton on ``ln F`` with the same stopping
rule and the same rigorous bound on ``|F(ζ) - 1|``. Samples are looped over inside two
kernels; the one exp pass between them stays numpy's: numpy vectorises exp on CPUs with
AVX-512, while a numba loop calls the scalar libm exp (``benchmarks/test_bench_exp_pass.py``
times the two).

It computes only the happy path: a sample with a negative or non-finite value, a
vanishing R0 or ``int a k Π``, a non-positive series or a root the first expansion
cannot certify (``|ζ| A >= 4``, bound above tol) is marked for the numpy path, which
re-expands it or words the error.

Every sample's moments are summed by the one kernel :func:`_moments_block`, in blocks of
four (a short last block is padded with zero rows), and everything else is per sample:
on one machine a sample's ζ, R0 and bound are the same bits alone, in any batch, in any
chunking and at any thread count. The numpy path sums in another order, and another CPU
may vectorise the kernel differently: across paths and machines results agree within
the solver's bound on ``|F(ζ) - 1|`` (ζ to about 1e-13 on the paper's families), not
to the bit.

Importing this module imports numba and compiles the kernels for one signature each,
or loads them from numba's on-disk cache (``__pycache__`` beside this file, else
numba's user-wide cache, or ``NUMBA_CACHE_DIR``); :mod:`lsbench.operators` imports it
lazily (:func:`lsbench.jit.kernels`) and falls back to the numpy path if that fails.

Shapes: k, mu (B, n) C-contiguous float64; ζ, R0 and the bound (B,), ζ in 1 / time, the
bound dimensionless.
"""

from __future__ import annotations

import math
from typing import Any

import numba
import numpy as np
from numba import types
from numba.core.typing import Signature
from numpy.typing import NDArray

from lsbench._solver_grid import SolverGrid

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]

# Inputs may be read-only (a mutable array converts to these types, not back), outputs
# are written; one signature each, so no call after the first compiles anything.
_IN_1D = types.Array(types.float64, 1, "C", readonly=True)
_IN_2D = types.Array(types.float64, 2, "C", readonly=True)
_OUT_1D = types.float64[::1]
_OUT_2D = types.float64[:, ::1]
_FLAGS = types.boolean[::1]
# Rows per pass of the two kernels, as the numpy path's sweep blocks.
_CHUNK = 2048
# Reassociation lets each sum of the moments run in vector lanes, as a BLAS product does.
_LANES = {"reassoc", "contract"}


def _kernel(signature: Signature, lanes: bool = False) -> Any:
    """``numba.njit`` for one signature, cached on disk, releasing the GIL; with
    error_model="numpy" a division by zero gives inf or NaN, which the checks catch."""
    return numba.njit(
        signature, cache=True, nogil=True, error_model="numpy",
        fastmath=_LANES if lanes else False,
    )


@_kernel(types.float64(_IN_1D, _IN_1D, types.int64))
def _cell(weights: FloatArray, values: FloatArray, first: int) -> float:
    """``sum_q weights[q] values[first + q]``, in the order of the interior cells."""
    cell = weights[0] * values[first]
    for q in range(1, weights.shape[0]):
        cell += weights[q] * values[first + q]
    return cell


@_kernel(types.void(_IN_2D, _IN_2D, _IN_2D, types.int64, _OUT_2D, _FLAGS))
def _log_survival(
    k: FloatArray, mu: FloatArray, stencil: FloatArray, shift: int, out: FloatArray,
    defer: BoolArray,
) -> None:
    """``-int_0^{a_i} μ`` (B, n) into ``out``; ``defer`` (B,) marks the samples that need
    the numpy path (a negative or NaN k or μ, a non-finite integral), their rows 0.

    ``stencil`` (n - 1, p) holds the negated weights of each cell on the p nodes from
    ``min(max(j - shift, 0), n - p)``: the grid's head, interior and tail weights.
    """
    rows, n = mu.shape
    p = stencil.shape[1]
    tail = n - 1 - (p - 2 - shift)
    interior = stencil[shift]
    for b in range(rows):
        k_b, mu_b, row = k[b], mu[b], out[b]
        ok = True
        for i in range(n):
            # NaN fails both comparisons; no branch, so the loop vectorises.
            ok &= (k_b[i] >= 0.0) & (mu_b[i] >= 0.0)
        if not ok:
            defer[b] = True
            row[:] = 0.0
            continue
        # The interior cells weight by weight, each pass a vector loop over the cells.
        # Views indexed from 0: an index with an offset would carry numba's negative-
        # index wraparound, which stops the loop from vectorising.
        cells = row[shift + 1 : tail + 1]
        count = cells.shape[0]
        nodes = mu_b[:count]
        for j in range(count):
            cells[j] = interior[0] * nodes[j]
        for q in range(1, p):
            weight = interior[q]
            nodes = mu_b[q : q + count]
            for j in range(count):
                cells[j] += weight * nodes[j]
        # The one-sided cells at both ends, on the first and the last p nodes.
        for j in range(shift):
            row[j + 1] = _cell(stencil[j], mu_b, 0)
        for j in range(tail, n - 1):
            row[j + 1] = _cell(stencil[j], mu_b, n - p)
        row[0] = 0.0
        total = 0.0
        for j in range(1, n):
            total += row[j]
            row[j] = total
        if not math.isfinite(total):
            defer[b] = True
            row[:] = 0.0


@_kernel(types.float64(types.float64, types.float64, types.float64, types.float64))
def _start(nu0: float, nu1: float, nu2: float, c: float) -> float:
    """:func:`lsbench.operators._second_order_start` for one sample, ζ in 1 / time.

    A scalar transcription, operation for operation: the numpy function works on (B,)
    arrays, which a kernel would allocate per sample, and numba cannot compile its
    ``np.errstate``. ``tests/test_operators_compiled.py`` holds the two together.
    """
    mean_u = nu1 / nu0
    T = mean_u + c
    var = 2 * nu2 / nu0 - mean_u * mean_u
    log_r0 = math.log(nu0)
    first = log_r0 / T
    disc = T * T - 2 * var * log_r0
    if disc > 0 and var > 0:
        second = (T - math.sqrt(disc)) / var
        if math.isfinite(second):
            return max(second, first)
    return first


# Samples whose moments are formed together: each basis value loaded serves all of
# them, which keeps the product off the L2 bandwidth that limits it one sample at a time.
# Every sample goes through this one kernel (a short block is padded): under
# reassociation a second kernel for single samples would get another summation tree,
# and a sample's moments would depend on its position in the batch.
_BLOCK = 4


@_kernel(types.void(_IN_2D, _IN_2D, _OUT_2D), lanes=True)
def _moments_block(maternity: FloatArray, basis: FloatArray, nu: FloatArray) -> None:
    """``ν_bj = sum_i m_bi V_ji`` (4, J) for the net maternity m (4, n) and ``V = basis``
    (J, n), the weighted Taylor basis transposed. The four rows' sums are separate
    accumulators of one loop, vectorised alike: a row's ν does not depend on its slot."""
    m0, m1, m2, m3 = maternity[0], maternity[1], maternity[2], maternity[3]
    for j in range(basis.shape[0]):
        weights = basis[j]
        t0 = t1 = t2 = t3 = 0.0
        for i in range(weights.shape[0]):
            v = weights[i]
            t0 += m0[i] * v
            t1 += m1[i] * v
            t2 += m2[i] * v
            t3 += m3[i] * v
        nu[0, j] = t0
        nu[1, j] = t1
        nu[2, j] = t2
        nu[3, j] = t3


@_kernel(
    types.float64(
        _IN_1D, _OUT_1D, types.float64, types.float64, types.float64, types.float64,
        types.float64, types.int64, types.float64,
    )
)
def _root(
    nu: FloatArray, scaled: FloatArray, c: float, reach: float, trust: float,
    log_factorial: float, rounding: float, max_iter: int, tol: float,
) -> float:
    """Root d of one sample's series and, in ``scaled[0]``, its bound on ``|F - 1|``;
    NaN when the first expansion cannot certify it. :func:`lsbench.operators._series_root`
    for one sample, from the start :func:`_start`."""
    terms = nu.shape[0]
    for j in range(terms - 1):
        scaled[j] = nu[j + 1] * (j + 1)
    d = min(max(_start(nu[0], nu[1], nu[2], c), -reach), reach)
    target = 0.25 * tol
    log_f = 0.0
    for _ in range(max_iter):
        # S(x) and S'(x) at x = -d, powers by running products as np.vander's.
        x = -d
        power = 1.0
        series = nu[0]
        slope = scaled[0]
        for j in range(1, terms):
            power *= x
            series += nu[j] * power
            if j < terms - 1:
                slope += scaled[j] * power
        if not series > 0:
            return math.nan
        log_f = math.log(series) - d * c
        if abs(math.expm1(log_f)) <= target:
            break
        # g(d) = ln F = ln S(-d) - d c, so g'(d) = -S'/S - c.
        d = min(max(d + log_f / (c + slope / series), -reach), reach)
    y = abs(d) * c
    if not y < trust:
        return math.nan
    scale = math.exp(-d * c) * nu[0]
    tail = scale * math.exp(terms * math.log(y) - log_factorial) if y > 0 else 0.0
    tail /= 1 - y / (terms + 1)
    certified = abs(math.expm1(log_f)) + tail + rounding * scale * math.exp(y)
    if not certified <= tol:
        return math.nan
    scaled[0] = certified
    return d


@_kernel(
    types.void(
        _IN_2D, _IN_2D, _IN_2D, types.float64, types.float64, types.float64, types.float64,
        types.float64, types.int64, types.float64, _OUT_1D, _OUT_1D, _OUT_1D, _FLAGS,
    )
)
def _roots(
    k: FloatArray, survival: FloatArray, basis: FloatArray, c: float, reach: float,
    trust: float, log_factorial: float, rounding: float, max_iter: int, tol: float,
    zeta: FloatArray, r0: FloatArray, bound: FloatArray, defer: BoolArray,
) -> None:
    """ζ, R0 and the bound (B,) from k and Π (B, n), for the samples ``defer`` (B,) does
    not mark; it marks those the first expansion cannot certify too. ``basis`` (J, n)
    is the weighted Taylor basis, transposed."""
    rows, n = k.shape
    terms = basis.shape[0]
    maternity = np.empty((_BLOCK, n))
    nu = np.empty((_BLOCK, terms))
    scaled = np.empty(terms)
    for first in range(0, rows, _BLOCK):
        size = min(_BLOCK, rows - first)
        for r in range(size):
            k_b, survival_b, m = k[first + r], survival[first + r], maternity[r]
            for i in range(n):
                m[i] = k_b[i] * survival_b[i]
        if size < _BLOCK:
            # Zero rows pad a short last block; their moments are formed and never read.
            maternity[size:] = 0.0
        _moments_block(maternity, basis, nu)
        for r in range(size):
            b = first + r
            nu_b = nu[r]
            d = math.nan
            # Finite moments, R0 > 0 and int a k Π > 0, else the numpy path words it.
            if not defer[b] and (
                math.isfinite(nu_b.sum()) and nu_b[0] > 0 and nu_b[1] + c * nu_b[0] > 0
            ):
                d = _root(nu_b, scaled, c, reach, trust, log_factorial, rounding, max_iter, tol)
            if math.isnan(d):
                defer[b] = True
                zeta[b] = r0[b] = bound[b] = math.nan
            else:
                zeta[b] = d
                r0[b] = nu_b[0]
                bound[b] = scaled[0]


def solve(
    k: FloatArray, mu: FloatArray, const: SolverGrid, tol: float
) -> tuple[FloatArray, FloatArray, FloatArray, BoolArray]:
    """ζ, R0, the bound on ``|F(ζ) - 1|`` and the samples deferred to the numpy path
    (each (B,)) for k, mu (B, n). A deferred sample's ζ, R0 and bound are NaN.

    Each sample's values depend on its own k and μ alone: the same bits in any batch.
    """
    rows = k.shape[0]
    zeta, r0, bound = np.empty(rows), np.empty(rows), np.empty(rows)
    defer = np.zeros(rows, dtype=np.bool_)
    # One (≤ _CHUNK, n) buffer for Π: memory stays bounded, and the buffer stays in cache.
    survival = np.empty((min(rows, _CHUNK), k.shape[1]))
    if rows <= _CHUNK:
        _chunk(k, mu, const, tol, survival, zeta, r0, bound, defer)
        return zeta, r0, bound, defer
    for first in range(0, rows, _CHUNK):
        part = slice(first, first + _CHUNK)
        _chunk(k[part], mu[part], const, tol, survival[: min(_CHUNK, rows - first)],
               zeta[part], r0[part], bound[part], defer[part])
    return zeta, r0, bound, defer


def _chunk(
    k: FloatArray, mu: FloatArray, const: SolverGrid, tol: float, survival: FloatArray,
    zeta: FloatArray, r0: FloatArray, bound: FloatArray, defer: BoolArray,
) -> None:
    _log_survival(k, mu, const.stencil, const.shift, survival, defer)
    np.exp(survival, out=survival)
    _roots(
        k, survival, const.basis_t, const.c, const.reach, const.trust, const.log_factorial,
        const.rounding, const.max_iter, tol, zeta, r0, bound, defer,
    )
