"""``chebyshev``: a Chebyshev proxy of F(ζ) on the Theorem 1 bracket, colleague-matrix roots.

``F(ζ) = int_0^A k(a) Π(a) e^{-ζ a} da`` (eq. ``Lotkasharpe``) is the Laplace transform
of the net maternity kΠ, an entire, decreasing function of ζ. Per sample:

1. bracket the root with the bounds of the proof of Theorem 1 (``thm-LS-Lip``): for
   R0 > 1, ``ln(R0) / A <= ζ`` (eq. ``zeta_estimate1``) and
   ``ζ <= 2 ||k||_∞ ln(2 R0)`` (the middle line of eq. ``zeta_estimate2``). For
   R0 <= 1 (ζ <= 0, outside the theorem) the same argument reversed gives
   ``ζ <= ln(R0) / A``, and Jensen's inequality ``ζ >= ln(R0) / T``;
2. interpolate F at the d + 1 Chebyshev points of that bracket to a degree-d
   Chebyshev series p (F at all nodes of the batch by one batched matrix product);
3. take the root of p - 1 in the bracket from the eigenvalues of its colleague
   matrix (numpy.polynomial.chebyshev's companion form), all samples at once with
   batched eigenvalues of the stacked (B, d, d) matrices.

The error is the interpolation error of F, which falls geometrically with the
degree d at a rate set by the bracket width; the cost is O(d n + d³) per sample,
with O(d sqrt(n)) exponentials. The Theorem 1 bracket is about 2 ||k||_∞ ln(2 R0)
wide, so spiky fertility (large ||k||_∞) needs a degree that grows with A times the
bracket's half-width; below it the estimate (the eigenvalue nearest the bracket)
can be far off. On the paper's families, degree 16 errs by about 1e-12 and the
default 24 is at rounding level.
"""

from __future__ import annotations

from functools import lru_cache
from typing import Any

import numpy as np
from numpy.polynomial import chebyshev as C
from numpy.typing import ArrayLike, NDArray
from pydantic import Field

from lsbench.approximator import Approximator, ApproximatorOptions
from lsbench.hookspecs import hookimpl

from ._maternity import NetMaternity, net_maternity

__all__ = ["Chebyshev", "ChebyshevOptions", "theorem1_bracket"]

FloatArray = NDArray[np.float64]
# Widening of the bracket, relative to its width, so that a root on a bound (to
# quadrature rounding) stays inside, and a floor for R0 = 1 where both bounds are 0.
_PAD = 1e-3
_MIN_HALF_WIDTH = 1e-6
# Chebyshev coefficients below this fraction of the largest are rounding noise.
_CHOP = 4.0 * np.finfo(np.float64).eps


def theorem1_bracket(m: NetMaternity) -> tuple[FloatArray, FloatArray]:
    """Per-sample bounds (lo, hi), each (B,), that contain the root ζ (1 / time)."""
    A = m.grid.A
    log_r0 = np.log(m.R0)
    growing = m.R0 > 1.0
    lo = np.where(growing, log_r0 / A, log_r0 / m.T)
    hi = np.where(growing, 2.0 * m.k_max * np.log(2.0 * m.R0), log_r0 / A)
    return lo, hi


class ChebyshevOptions(ApproximatorOptions):
    """Options of :class:`Chebyshev`."""

    degree: int = Field(24, ge=2, le=200, description="degree d of the Chebyshev proxy of F")


@lru_cache(maxsize=16)
def _nodes_and_transform(degree: int) -> tuple[FloatArray, FloatArray]:
    """Chebyshev points of the first kind x_j (d + 1,) and the (d + 1, d + 1) matrix
    taking values at them to Chebyshev coefficients (discrete orthogonality)."""
    j = np.arange(degree + 1)
    theta = np.pi * (j + 0.5) / (degree + 1)
    x = np.cos(theta)
    transform = (2.0 / (degree + 1)) * np.cos(np.outer(j, theta))
    transform[0] *= 0.5
    return x, transform


@lru_cache(maxsize=16)
def _colleague_base(degree: int) -> tuple[FloatArray, FloatArray]:
    """The coefficient-free part of the scaled colleague matrix (d, d) and the column scale.

    Same scaling as ``numpy.polynomial.chebyshev.chebcompanion``, which keeps the
    matrix symmetric apart from its last column.
    """
    base = C.chebcompanion(np.r_[np.zeros(degree), 1.0])
    scale = np.r_[1.0, np.full(degree - 1, np.sqrt(0.5))]
    return base, 0.5 * scale / scale[-1]


def _nearest_eigenvalue(coef: FloatArray) -> FloatArray:
    """For series (B, d + 1) with d >= 1 and nonzero leading coefficients, the eigenvalue
    of each colleague matrix nearest the real segment [-1, 1]; returns (B,)."""
    degree = coef.shape[-1] - 1
    if degree == 1:
        return np.asarray(-coef[:, 0] / coef[:, 1])
    base, scale = _colleague_base(degree)
    matrices = np.repeat(base[None], coef.shape[0], axis=0)
    matrices[:, :, -1] -= (coef[:, :-1] / coef[:, -1:]) * scale
    eigenvalues = np.linalg.eigvals(matrices)
    distance = np.abs(eigenvalues.imag) + np.maximum(np.abs(eigenvalues.real) - 1.0, 0.0)
    best = np.argmin(distance, axis=-1)
    return np.asarray(np.take_along_axis(eigenvalues.real, best[:, None], axis=-1)[:, 0])


def _roots_in_bracket(coef: FloatArray) -> FloatArray:
    """For coefficients (B, d + 1) of p(x) - 1 on [-1, 1], the root closest to [-1, 1].

    p - 1 has exactly one root in the bracket when the proxy is accurate (F is
    monotone there); the eigenvalue nearest the real segment [-1, 1] is taken, so a
    degree too low for the bracket still gives a finite, nearby estimate.

    Each series is first chopped after its last coefficient above rounding
    (``_CHOP`` times the largest), which changes p by a rounding-level amount, keeps
    the colleague matrix finite, and makes the eigenvalue problem only as large as
    the sample needs. Samples are grouped by chopped degree, so each result depends
    on its own sample alone.
    """
    size = np.abs(coef)
    significant = size > _CHOP * size.max(axis=-1, keepdims=True)
    last = coef.shape[-1] - 1 - np.argmax(significant[:, ::-1], axis=-1)
    degrees = np.maximum(last, 1)
    out = np.empty(coef.shape[0])
    for degree in np.unique(degrees):
        rows = degrees == degree
        out[rows] = _nearest_eigenvalue(coef[rows, : degree + 1])
    return out


def _laplace(m: NetMaternity, zeta: FloatArray) -> FloatArray:
    """``F(ζ_bj) = sum_i m_bi e^{-ζ_bj a_i}`` for nodes ζ (B, J); returns (B, J).

    With ``a_i = h (Q p + q)``, ``e^{-ζ a_i} = e^{-ζ h Q p} e^{-ζ h q}``: two tables of
    about sqrt(n) exponentials per node instead of n, and one batched matrix product
    (B, P, Q) @ (B, Q, J) for the whole batch.
    """
    grid = m.grid
    q = int(np.ceil(np.sqrt(grid.n)))
    p = -(-grid.n // q)
    padded = np.zeros((m.weighted.shape[0], p * q))
    padded[:, : grid.n] = m.weighted
    fine = np.exp(-(np.arange(q) * grid.h)[None, :, None] * zeta[:, None, :])  # (B, Q, J)
    coarse = np.exp(-(np.arange(p) * grid.h * q)[None, :, None] * zeta[:, None, :])  # (B, P, J)
    partial = padded.reshape(-1, p, q) @ fine  # (B, P, J)
    return np.asarray(np.einsum("bpj,bpj->bj", partial, coarse), dtype=np.float64)


class Chebyshev(Approximator):
    """A degree-d Chebyshev proxy of F on the Theorem 1 bracket, rooted by eigenvalues."""

    name = "chebyshev"
    version = "1"
    kind = "numeric"
    tags = frozenset({"resolution-independent"})
    Options = ChebyshevOptions
    options: ChebyshevOptions

    def predict(self, k: ArrayLike, mu: ArrayLike, a: ArrayLike) -> FloatArray:
        """ζ̂ for k, mu (B, n) on ``a`` (n,); float64 (B,)."""
        m = net_maternity(k, mu, a)
        lo, hi = theorem1_bracket(m)
        center = 0.5 * (lo + hi)
        half = np.maximum(0.5 * (hi - lo) * (1.0 + 2.0 * _PAD), _MIN_HALF_WIDTH / m.grid.A)
        x, transform = _nodes_and_transform(self.options.degree)
        zeta_nodes = center[:, None] + half[:, None] * x  # (B, d + 1)
        coef = (_laplace(m, zeta_nodes) - 1.0) @ transform.T
        return (center + half * _roots_in_bracket(coef)).reshape(m.shape)


@hookimpl
def register_approximators(register: Any) -> None:
    register(Chebyshev)
