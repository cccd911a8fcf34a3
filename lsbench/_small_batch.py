"""The Lotka–Sharpe solve (eq. ``Lotkasharpe``) for small batches, with few numpy calls.

:func:`lsbench.operators.solve_lotka_sharpe` is built for throughput: a blocked sweep,
BLAS thread limits and a thread pool. For one or a few hundred samples its cost is the
~150 numpy and Python calls around the arithmetic, not the arithmetic. This module runs
the same algorithm (the same quadrature, the same 24 Taylor moments, the same
second-order start, the same Newton iteration on ``ln F`` and the same rigorous bound
on ``|F(ζ) - 1|``) with as few calls as the algorithm allows:

* ``-int_0^a μ`` of every sample in one correlation over the flattened batch (rows do
  not mix in the cells that are kept), two small products for the one-sided cells at
  the ends, and one cumulative sum;
* one exp, one product with k and one matrix product for the moments;
* Newton in Python floats for one or two samples, in (B,) arrays otherwise.

It computes only the happy path. Whatever it cannot vouch for (a negative or
non-finite value, a vanishing R0 or ``int a k Π``, a non-positive series value, a root
outside the first expansion's trust region) makes it return ``None``, and the caller
runs the general path, which words every error and re-expands where needed. So the
messages and the behaviour on bad input are those of the general path by construction.

Shapes: k, mu (B, n) C-contiguous float64; ζ, R0 and the bound (B,), ζ in 1 / time, the
bound dimensionless (on ``|F(ζ) - 1|``).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from lsbench.grid import AgeGrid

FloatArray = NDArray[np.float64]
_EPS = float(np.finfo(np.float64).eps)

# At or below this many samples Newton runs in Python floats: a numpy call on a (B,)
# array costs about as much as the Python arithmetic for two samples.
SCALAR_NEWTON_MAX = 2
# OpenBLAS runs a gemm of at most m n k = 4 * 65536 on the calling thread.
SERIAL_GEMM = 4 * 65536


@dataclass(frozen=True, eq=False)
class SmallBatchGrid:
    """Per-grid constants of the small-batch solve, built once per grid.

    Attributes
    ----------
    grid:
        The grid, kept so that a lookup by ``id`` can be confirmed.
    kernel:
        The interior cell weights, negated, shape (p,): correlating μ with it gives
        ``-int`` over each interior cell.
    head, tail:
        Negated one-sided cell weights, shapes (p, nb) and (p, nt), applied to the
        first and last p nodes.
    offset:
        Index in the full correlation of the value that belongs at node 0 of sample 0.
    stencil, shift:
        The same negated weights cell by cell, shape (n - 1, p): cell j on the p nodes
        from ``min(max(j - shift, 0), n - p)``, for the compiled kernel.
    basis:
        The weighted Taylor basis ``w_i u_i^j / j!`` (n, J), the general path's own
        array, so both paths form the moments with the same weights.
    basis_t:
        ``basis`` transposed, C-contiguous (J, n), for the compiled kernel.
    powers:
        The exponents ``0 .. J-1`` as floats, shape (J,).
    basis_with_slope:
        (n, 2J): ``basis`` and, in column J + j, ``(j + 1)`` times its column j + 1, so
        one product gives the coefficients of S(x) and S'(x) on ``x^j``.
    signs:
        ``(-1)^j`` over the 2J columns of ``basis_with_slope`` (J is even).
    c, reach, terms, trust, max_iter, log_factorial:
        The series constants of the general path: the centre ``A/2``, the trust radius
        ``trust / c`` in ζ, the number of Taylor terms J, the trust region in
        ``|d| A/2``, the Newton iteration cap and ``ln J!``.
    """

    grid: AgeGrid
    kernel: FloatArray
    head: FloatArray
    tail: FloatArray
    offset: int
    stencil: FloatArray
    shift: int
    basis: FloatArray
    basis_t: FloatArray
    powers: FloatArray
    basis_with_slope: FloatArray
    signs: FloatArray
    c: float
    reach: float
    terms: int
    trust: float
    max_iter: int
    log_factorial: float
    rounding: float

    @classmethod
    def build(
        cls, grid: AgeGrid, basis: FloatArray, *, trust: float, max_iter: int,
        log_factorial: float,
    ) -> SmallBatchGrid:
        p = grid.order
        nb, nt = grid.head.shape[0], grid.tail.shape[0]
        constants = {
            "kernel": -grid.interior,
            "head": -grid.head.T,
            "tail": -grid.tail.T,
            "stencil": -np.concatenate(
                [grid.head, np.tile(grid.interior, (grid.n - 1 - nb - nt, 1)), grid.tail]
            ),
            "basis_t": np.ascontiguousarray(basis.T),
            "powers": np.arange(basis.shape[1], dtype=np.float64),
            "basis_with_slope": _with_slope(basis),
            "signs": np.where(np.arange(2 * basis.shape[1]) % 2 == 0, 1.0, -1.0),
        }
        for value in constants.values():
            value.setflags(write=False)
        c = grid.A / 2
        return cls(
            grid=grid, offset=p - 2 - nb, shift=nb, basis=basis, c=c, reach=trust / c,
            terms=basis.shape[1], trust=trust, max_iter=max_iter,
            log_factorial=log_factorial, rounding=4 * basis.shape[1] * _EPS, **constants,
        )


def needs_serial_blas(rows: int, const: SmallBatchGrid) -> bool:
    """Whether the moments product of ``rows`` samples would start BLAS threads.

    The caller then limits BLAS to one thread, as the general path does: a second BLAS
    thread waiting for a busy core stalls a product of this size by milliseconds, and
    with one thread the product is the general path's own, to the last bit.
    """
    return rows * const.basis_with_slope.size > SERIAL_GEMM


def _with_slope(basis: FloatArray) -> FloatArray:
    """``[V, V']`` (n, 2J) with ``V'[:, j] = (j + 1) V[:, j + 1]`` and ``V'[:, J-1] = 0``."""
    terms = basis.shape[1]
    out = np.zeros((basis.shape[0], 2 * terms))
    out[:, :terms] = basis
    out[:, terms : 2 * terms - 1] = basis[:, 1:] * np.arange(1, terms)
    return out


def supported(grid: AgeGrid) -> bool:
    """Whether the grid has interior cells between the one-sided ones at both ends."""
    return grid.order >= 2 and grid.n >= 2 * grid.order + 2


def moments(
    k: FloatArray, mu: FloatArray, const: SmallBatchGrid, basis: FloatArray
) -> FloatArray | None:
    """Taylor moments ``ν_j = sum_i w_i k_i Π_i u_i^j / j!`` (B, J), or None if suspect.

    ``basis`` is ``const.basis`` or ``const.basis_with_slope`` (then (B, 2J)).

    The general path's ``_maternity_moments`` in about ten numpy calls for any B. None
    when some k or μ is negative or NaN or ``int μ`` is not finite; the caller checks
    the moments' finiteness (inf in k) and runs the general path to word the error.
    """
    # NaN fails both comparisons, so these two reductions also catch NaN.
    if not (k.min() >= 0 and mu.min() >= 0):
        return None
    n = const.grid.n
    rows = k.shape[0]
    # One correlation over the flattened batch: the value for cell j of sample r lands at
    # offset + r n + j + 1, and the only places where neighbouring rows mix (node 0, the
    # one-sided cells) are overwritten below.
    full = np.correlate(mu.reshape(-1), const.kernel, "full")
    log_survival = full[const.offset : const.offset + rows * n].reshape(rows, n)
    p, nb = const.head.shape
    nt = const.tail.shape[1]
    log_survival[:, 0] = 0.0
    np.matmul(mu[:, :p], const.head, out=log_survival[:, 1 : 1 + nb])
    np.matmul(mu[:, n - p :], const.tail, out=log_survival[:, n - nt :])
    # ufunc.accumulate, not np.cumsum: the same sum, without the wrapper's cost.
    np.add.accumulate(log_survival, axis=1, out=log_survival)
    # A non-finite partial sum stays non-finite, so the last one decides for the row.
    if not _finite(log_survival[:, -1]):
        return None
    np.exp(log_survival, out=log_survival)
    log_survival *= k
    return np.asarray(log_survival @ basis, dtype=np.float64)


def _finite(values: FloatArray) -> bool:
    """Whether all of the (B,) values are finite; for B <= 2 without a numpy call."""
    if values.shape[0] <= 2:
        return all(math.isfinite(v) for v in values.tolist())
    return bool(np.isfinite(values).all())


def _start(nu0: float, nu1: float, nu2: float, c: float) -> float:
    """The general path's ``_second_order_start`` for one sample, in Python floats."""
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


def _scalar_root(
    both: list[float], alternating: FloatArray, plain: FloatArray, const: SmallBatchGrid,
    tol: float,
) -> tuple[float, float] | None:
    """Root d and the rigorous bound for one sample, as the general ``_series_root``.

    ``both`` holds ``[ν_j ; (j+1) ν_{j+1}]`` (2J values), ``plain`` the same as (2, J),
    and ``alternating`` it times ``(-1)^j``. None when the moments are not finite, R0 or
    ``int a k Π`` is not positive, the series is not positive, or the root is not
    accepted in the first expansion: the general path words the error or re-expands.
    """
    c, reach, exponents = const.c, const.reach, const.powers
    nu0, nu1, nu2 = both[0], both[1], both[2]
    if not (math.isfinite(sum(both)) and nu0 > 0 and nu1 + c * nu0 > 0):
        return None
    d = min(max(_start(nu0, nu1, nu2, c), -reach), reach)
    target = 0.25 * tol
    log_f = 0.0
    for _ in range(const.max_iter):
        # S(x) and S'(x) at x = -d in one product. pow() of a negative base costs five
        # times more, so x^j = (-1)^j d^j goes into the coefficients; the trust region
        # keeps every term below ν_0 e^2, so plain powers lose nothing against Horner.
        if d >= 0:
            series, slope = (alternating @ (d**exponents)).tolist()
        else:
            series, slope = (plain @ ((-d) ** exponents)).tolist()
        if not series > 0:
            return None
        log_f = math.log(series) - d * c
        if abs(math.expm1(log_f)) <= target:
            break
        d = min(max(d + log_f / (c + slope / series), -reach), reach)
    y = abs(d) * c
    if not y < const.trust:
        return None
    scale = math.exp(-d * c) * nu0
    tail = scale * math.exp(const.terms * math.log(y) - const.log_factorial) if y > 0 else 0.0
    tail /= 1 - y / (const.terms + 1)
    rounding = const.rounding * scale * math.exp(y)
    bound = abs(math.expm1(log_f)) + tail + rounding
    if not bound <= tol:
        return None
    return d, bound


def _vector_root(
    nu: FloatArray, const: SmallBatchGrid, tol: float, start: FloatArray
) -> tuple[FloatArray, FloatArray] | None:
    """Roots d and bounds (B,): the general ``_series_root``, its arithmetic unchanged,
    with the powers formed in place; None unless every root is accepted."""
    c, reach, terms = const.c, const.reach, const.terms
    d = np.clip(start, -reach, reach)
    log_f = np.zeros_like(d)
    scaled = nu[:, 1:] * const.powers[1:]
    x_powers = np.ones((nu.shape[0], terms))
    target = 0.25 * tol
    for _ in range(const.max_iter):
        # np.vander's products, without its per-call checks.
        x_powers[:, 1:] = -d[:, None]
        np.multiply.accumulate(x_powers[:, 1:], axis=1, out=x_powers[:, 1:])
        series = np.einsum("bj,bj->b", nu, x_powers)
        slope = np.einsum("bj,bj->b", scaled, x_powers[:, :-1])
        log_f = np.log(series) - d * c
        done = np.abs(np.expm1(log_f)) <= target
        if done.all():
            break
        step = log_f / (c + slope / series)
        d = np.clip(np.where(done, d, d + step), -reach, reach)
    y = np.abs(d) * c
    scale = np.exp(-d * c) * nu[:, 0]
    with np.errstate(divide="ignore"):
        tail = scale * np.exp(terms * np.log(y) - const.log_factorial)
    tail /= 1 - y / (terms + 1)
    bound = np.abs(np.expm1(log_f)) + tail + const.rounding * scale * np.exp(y)
    if not ((bound <= tol) & (y < const.trust)).all():
        return None
    return d, bound


def solve(
    k: FloatArray, mu: FloatArray, const: SmallBatchGrid, tol: float,
    start: Callable[[FloatArray, AgeGrid], FloatArray],
) -> tuple[FloatArray, FloatArray, FloatArray] | None:
    """ζ, R0 and the bound on ``|F(ζ) - 1|`` (each (B,)) for k, mu (B, n); None to defer.

    ``start`` is the general path's ``_second_order_start``, used for B above
    :data:`SCALAR_NEWTON_MAX`, so both paths start Newton from the same point.
    """
    if k.shape[0] <= SCALAR_NEWTON_MAX:
        return _solve_few(k, mu, const, tol)
    nu = moments(k, mu, const, const.basis)
    if nu is None:
        return None
    r0 = nu[:, 0].copy()
    # Finite moments, R0 > 0 and int a k Π > 0, else the general path words the error.
    if not (_finite(nu.sum(axis=1)) and (np.minimum(r0, nu[:, 1] + const.c * r0) > 0).all()):
        return None
    found = _vector_root(nu, const, tol, start(nu, const.grid))
    if found is None:
        return None
    return found[0], r0, found[1]


def _solve_few(
    k: FloatArray, mu: FloatArray, const: SmallBatchGrid, tol: float
) -> tuple[FloatArray, FloatArray, FloatArray] | None:
    """:func:`solve` for B <= :data:`SCALAR_NEWTON_MAX`, Newton in Python floats."""
    both = moments(k, mu, const, const.basis_with_slope)
    if both is None:
        return None
    terms = const.terms
    alternating = (both * const.signs).reshape(-1, 2, terms)
    plain = both.reshape(-1, 2, terms)
    zeta = []
    bound = []
    for i, row in enumerate(both.tolist()):
        root = _scalar_root(row, alternating[i], plain[i], const, tol)
        if root is None:
            return None
        zeta.append(root[0])
        bound.append(root[1])
    return np.array(zeta), both[:, 0].copy(), np.array(bound)
