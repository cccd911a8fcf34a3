"""The paper's theory, as numbers: the constants of Theorem 1 and Lemma ``lem-Lip-other``.

(The equilibrium of Proposition ``prop:steady`` lives with the plant, in
:mod:`lsbench.control.equilibrium`.)

- :class:`Envelopes`, :func:`paper_envelopes`, :func:`raised_fertility_domain`: declared
  domains ``S`` (eq. ``eq:set_S``) of Theorem ``thm-LS-Lip``.
- :func:`lipschitz_constants`, :func:`lipschitz_bound`, :func:`check_in_domain`: the
  theorem's hypothesis (eq. ``eq-int>1``), ``ζ_min``, ``ζ_max`` (eq. ``eq-LS-map-1-2``),
  ``L`` (eq. ``eq-Lip-const``), the sharper ``L1`` (eq. ``eq:L1``) and the bound itself.
- :func:`local_constants`: the theorem on each pair's own envelopes (``H``, ``L``, ``L1``
  per pair), for domains where the hypothesis holds only locally.
- :func:`zeta_gradient`, :func:`sharp_constant`: the Fréchet derivative of ``G_LS`` (implicit
  function theorem on ``F(ζ; k, μ) = 1``) and its norm, the operator's sharp local
  Lipschitz constant in the theorem's distance.
- :func:`zeta_lower_bound`, :func:`zeta_upper_bound`: the a-priori bounds of the proof
  (eqs. ``eq:zeta_estimate1``, ``eq:zeta_estimate2``).
- :func:`operator_lipschitz_constants`: ``L_γ``, ``L_κ``, ``L_π`` of Lemma ``lem-Lip-other``.

Everything is float64 on the uniform grid of :mod:`lsbench.grid`; sup norms are maxima
over the grid nodes and integrals use the grid's quadrature, so the constants are those
of the discretised operator :func:`lsbench.operators.lotka_sharpe`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache

import numpy as np
from numpy.typing import ArrayLike, NDArray

from lsbench.errors import HypothesisError, InputError
from lsbench.grid import AgeGrid, as_grid
from lsbench.operators import (
    lotka_sharpe,
    net_reproduction,
    survival,
)
from lsbench.ranges import merged_ranges
from lsbench.validation import as_profile, as_scalar_batch, broadcast_profiles, locate

__all__ = [
    "HYPOTHESIS_QUANTITY",
    "Envelopes",
    "LipschitzConstants",
    "LocalConstants",
    "OperatorLipschitzConstants",
    "RaisedDomain",
    "check_in_domain",
    "lipschitz_bound",
    "lipschitz_constants",
    "local_constants",
    "operator_lipschitz_constants",
    "paper_envelopes",
    "raised_fertility_domain",
    "sharp_constant",
    "zeta_gradient",
    "zeta_lower_bound",
    "zeta_upper_bound",
]

FloatArray = NDArray[np.float64]


# ---------------------------------------------------------------------------------------
# Theorem 1: the declared domain S and its constants
# ---------------------------------------------------------------------------------------

HYPOTHESIS_QUANTITY = "int_0^A k_min(a) exp(-int_0^a mu_max(s) ds) da"


def _envelope(name: str, values: ArrayLike, grid: AgeGrid) -> FloatArray:
    """An envelope as a read-only (n,) array; a scalar means a constant envelope."""
    arr = np.asarray(values, dtype=np.float64)
    if arr.ndim == 0:
        arr = np.full(grid.n, float(arr))
    arr = as_profile(name, arr, grid.n).copy()
    if arr.ndim != 1:
        raise InputError(
            f"{name} must be a scalar or one profile of shape ({grid.n},), got {arr.shape}",
            argument=name, value=arr.shape,
        )
    arr.setflags(write=False)
    return arr


def _check_ordered(lower_name: str, lower: FloatArray, upper_name: str,
                   upper: FloatArray) -> None:
    bad = np.flatnonzero(lower > upper)
    if bad.size:
        i = int(bad[0])
        raise InputError(
            f"{lower_name} exceeds {upper_name} at index {i}: {lower[i]:.6g} > {upper[i]:.6g}",
            argument=lower_name, value=float(lower[i]), where=f"index {i}",
        )


@dataclass(frozen=True, eq=False)
class Envelopes:
    """A declared domain ``S`` of Theorem ``thm-LS-Lip`` (eqs. ``eq-k1k2``, ``eq:set_S``).

    ``S`` holds the pairs with ``k_min <= k <= k_max`` and ``mu_min <= mu <= mu_max`` at
    every node of the grid ``a``. All arrays have shape (n,) and are read-only. Build one
    with :meth:`from_profiles`, :func:`paper_envelopes` or :func:`raised_fertility_domain`.
    """

    a: FloatArray
    k_min: FloatArray
    k_max: FloatArray
    mu_min: FloatArray
    mu_max: FloatArray

    @classmethod
    def from_profiles(cls, k_min: ArrayLike, k_max: ArrayLike, mu_min: ArrayLike,
                      mu_max: ArrayLike, a: ArrayLike | AgeGrid) -> Envelopes:
        """Checked envelopes: each (n,) or a scalar (constant envelope), nonnegative,
        with ``k_min <= k_max`` and ``mu_min <= mu_max`` everywhere (InputError naming the
        first index where not)."""
        grid = as_grid(a)
        env = {name: _envelope(name, value, grid) for name, value in
               (("k_min", k_min), ("k_max", k_max), ("mu_min", mu_min), ("mu_max", mu_max))}
        _check_ordered("k_min", env["k_min"], "k_max", env["k_max"])
        _check_ordered("mu_min", env["mu_min"], "mu_max", env["mu_max"])
        return cls(a=grid.a, **env)

    @property
    def grid(self) -> AgeGrid:
        return as_grid(self.a)

    def constant(self) -> Envelopes:
        """The constant envelopes ``[min k_min, max k_max] x [min mu_min, max mu_max]``:
        a larger domain than ``self``, hence a smaller hypothesis value."""
        return Envelopes.from_profiles(self.k_min.min(), self.k_max.max(), self.mu_min.min(),
                                       self.mu_max.max(), self.grid)


@dataclass(frozen=True, eq=False)
class LipschitzConstants:
    """The constants of Theorem ``thm-LS-Lip`` for one declared domain.

    Attributes
    ----------
    envelopes:
        The domain ``S``.
    hypothesis_value:
        ``H = int k_min exp(-int mu_max)`` (eq. ``eq-int>1``); above 1 by construction.
    zeta_min, zeta_max:
        Roots for ``(k_min, mu_max)`` and ``(k_max, mu_min)`` (eq. ``eq-LS-map-1-2``):
        every ζ of ``S`` lies in ``[zeta_min, zeta_max]`` (1 / time).
    L:
        The theorem's constant (eq. ``eq-Lip-const``); ``inf`` when it exceeds float64.
    L1:
        The sharper constant of the proof (eq. ``eq:L1``); ``inf`` likewise. ``L1 < L``
        always holds, though the proof's chain (eqs. ``eq:zeta_estimate1``,
        ``eq:zeta_estimate2``) only gives ``L1 <= 2AK L``: ``F(ζ) <= K (1 - e^{-ζA}) / ζ``
        puts ``ζ_max A`` below ``AK``, and ``e^c - 1 < (2c)^(2c-1)`` for ``c >= 1``.
    k_max_sup:
        ``||k_max||_inf`` over the grid nodes.
    A:
        The maximum age.
    moment:
        ``int_0^A a k_min(a) I(a) da`` with ``I = exp(-int mu_max)``.
    """

    envelopes: Envelopes
    hypothesis_value: float
    zeta_min: float
    zeta_max: float
    L: float
    L1: float
    k_max_sup: float
    A: float
    moment: float


def _exp_or_inf(log_value: float) -> float:
    """``exp(log_value)``, or ``inf`` (silently) past the float64 range."""
    try:
        return math.exp(log_value)
    except OverflowError:
        return math.inf


def lipschitz_constants(envelopes: Envelopes) -> LipschitzConstants:
    """Theorem ``thm-LS-Lip`` on the domain ``envelopes``: ``H``, ``ζ_min``, ``ζ_max``, L, L1.

    ``L = A (2AK)^(2AK - 1) / (M ln H)`` (eq. ``eq-Lip-const``) and
    ``L1 = (e^(ζ_max A) - 1) / (ζ_min M)`` (eq. ``eq:L1``), where ``K = ||k_max||_inf``,
    ``M = int a k_min I`` and ``H`` is the hypothesis value. Both are computed in logs:
    ``(2AK)^(2AK - 1)`` passes the float64 maximum (1.8e308) once ``AK`` is about 72, and
    then ``L = inf`` is returned, with no warning. (``L1`` would overflow only past
    ``ζ_max A ≈ 709``, where :func:`~lsbench.operators.lotka_sharpe` already stops with
    :class:`~lsbench.errors.ConvergenceError`.)

    Raises
    ------
    HypothesisError
        When ``H <= 1`` (eq. ``eq-int>1``); ``quantity`` is :data:`HYPOTHESIS_QUANTITY`,
        ``value`` is H and the message gives H to 4 decimals.
    """
    grid = envelopes.grid
    survival_max = survival(envelopes.mu_max, grid)
    H = float(grid.integrate(envelopes.k_min * survival_max))
    if not H > 1:
        raise HypothesisError(
            f"Theorem 1 (thm-LS-Lip) does not apply: its hypothesis (eq. eq-int>1) needs "
            f"{HYPOTHESIS_QUANTITY} > 1, and these envelopes give {H:.4f}; raise k_min or "
            "lower mu_max (see raised_fertility_domain)",
            quantity=HYPOTHESIS_QUANTITY, value=H,
        )
    zeta_min, zeta_max = (float(z) for z in lotka_sharpe(
        np.stack([envelopes.k_min, envelopes.k_max]),
        np.stack([envelopes.mu_max, envelopes.mu_min]), grid))
    A = grid.A
    K = float(envelopes.k_max.max())
    M = float(grid.integrate(grid.a * envelopes.k_min * survival_max))
    # H > 1 forces A K > 1, so 2AK > 2 and every logarithm below is of a positive number.
    c = 2.0 * A * K
    log_L = math.log(A) + (c - 1.0) * math.log(c) - math.log(M) - math.log(math.log(H))
    x = zeta_max * A
    log_L1 = x + math.log(-math.expm1(-x)) - math.log(zeta_min) - math.log(M)
    return LipschitzConstants(
        envelopes=envelopes, hypothesis_value=H, zeta_min=zeta_min, zeta_max=zeta_max,
        L=_exp_or_inf(log_L), L1=_exp_or_inf(log_L1), k_max_sup=K, A=A, moment=M,
    )


def check_in_domain(
    envelopes: Envelopes, k: ArrayLike, mu: ArrayLike, *, names: tuple[str, str] = ("k", "mu"),
    rtol: float = 1e-12,
) -> tuple[FloatArray, FloatArray]:
    """Check that every pair ``(k, mu)`` (each (..., n)) lies in ``S`` (eq. ``eq:set_S``).

    A value may pass an envelope by ``rtol`` times the envelope's sup norm (rounding of
    profiles built from the envelopes). Returns the checked float64 arrays; raises
    :class:`InputError` naming the argument (``names``), the value, the envelope's value
    and the index and sample, e.g. "k is outside S: 3.9 > k_max = 3.8 at index 17 of
    sample 3".
    """
    grid = envelopes.grid
    k_name, mu_name = names
    k_ = as_profile(k_name, k, grid.n)
    mu_ = as_profile(mu_name, mu, grid.n)
    for name, arr, low, high in ((k_name, k_, envelopes.k_min, envelopes.k_max),
                                 (mu_name, mu_, envelopes.mu_min, envelopes.mu_max)):
        slack = rtol * float(high.max())
        for sign, bound, word in ((1.0, high, "max"), (-1.0, low, "min")):
            outside = sign * (arr - bound) > slack
            if outside.any():
                i = int(np.flatnonzero(outside)[0])
                where = locate(i, arr.shape)
                env_name = f"{'k' if name == k_name else 'mu'}_{word}"
                relation = ">" if sign > 0 else "<"
                raise InputError(
                    f"{name} is outside the domain S: {arr.flat[i]:.6g} {relation} "
                    f"{env_name} = {bound[i % grid.n]:.6g} at {where}",
                    argument=name, value=float(arr.flat[i]), where=where,
                )
    return k_, mu_


def lipschitz_bound(
    constants: LipschitzConstants, k: ArrayLike, mu: ArrayLike, k_tilde: ArrayLike,
    mu_tilde: ArrayLike, *, sharp: bool = True,
) -> FloatArray:
    """The bound of Theorem ``thm-LS-Lip`` on ``|G_LS(k̃, μ̃) - G_LS(k, μ)|``, per pair.

    ``C ||k̃ - k||_inf + C ||k_max||_inf A ||μ̃ - μ||_inf`` with ``C = L1`` (eq. ``eq:L1``,
    ``sharp=True``) or ``C = L`` (eq. ``eq-Lip-const``). Profiles (..., n) broadcast
    together; returns (...), in 1 / time. Every profile must lie in ``S``
    (:func:`check_in_domain`).
    """
    k_, mu_ = check_in_domain(constants.envelopes, k, mu)
    kt_, mut_ = check_in_domain(constants.envelopes, k_tilde, mu_tilde,
                                names=("k_tilde", "mu_tilde"))
    k_, mu_, kt_, mut_ = broadcast_profiles(k=k_, mu=mu_, k_tilde=kt_, mu_tilde=mut_)
    C = constants.L1 if sharp else constants.L
    distance = (np.max(np.abs(kt_ - k_), axis=-1)
                + constants.k_max_sup * constants.A * np.max(np.abs(mut_ - mu_), axis=-1))
    with np.errstate(invalid="ignore"):
        # An infinite constant bounds an identical pair by 0, not by inf * 0 = NaN.
        return np.where(distance == 0, 0.0, C * distance)


# ---------------------------------------------------------------------------------------
# Declared domains from the paper's families
# ---------------------------------------------------------------------------------------


def _product_range(amp: tuple[float, float], low: FloatArray,
                   high: FloatArray) -> tuple[FloatArray, FloatArray]:
    """Pointwise range of ``amp * f`` for ``amp`` in an interval and ``low <= f <= high``."""
    corners = np.stack([amp[0] * low, amp[0] * high, amp[1] * low, amp[1] * high])
    return corners.min(axis=0), corners.max(axis=0)


def _bump_range(ages: FloatArray, center: tuple[float, float],
                sigma: tuple[float, float]) -> tuple[FloatArray, FloatArray]:
    """Pointwise range of ``exp(-(a - c)^2 / (2 σ^2))`` over the box of (c, σ).

    Not a corner of the box: the largest value is at the centre nearest to ``a`` (1 when
    ``a`` lies between the centres) with the widest σ, the smallest at the farthest
    centre with the narrowest σ.
    """
    near = np.maximum(np.maximum(center[0] - ages, ages - center[1]), 0.0)
    far = np.maximum(np.abs(ages - center[0]), np.abs(ages - center[1]))
    return (np.exp(-0.5 * (far / sigma[0]) ** 2), np.exp(-0.5 * (near / sigma[1]) ** 2))


def paper_envelopes(
    a: ArrayLike | AgeGrid, ranges: dict[str, tuple[float, float]] | None = None, *,
    constant: bool = False,
) -> Envelopes:
    """The smallest envelopes holding every k, μ of the paper's families (section ``sec-sims``).

    Pointwise on the grid, each envelope is the exact extreme over the box of parameters
    (:data:`lsbench.ranges.PAPER_RANGES`, with ``ranges`` overriding any of them): the
    terms of ``k`` and ``μ`` depend on disjoint parameters, each is monotone in its
    amplitude and rate (``a^s`` increases in ``s`` for ``a > 1`` and decreases for
    ``a < 1``), and the Gaussian bump is handled by :func:`_bump_range`. With
    ``constant=True`` the constant envelopes (the extremes over the ages as well) are
    returned: a larger domain, and a smaller hypothesis value. The R0 filter of the
    sampler is not a box and does not shrink the envelopes.
    """
    grid = as_grid(a)
    r = merged_ranges(ranges)
    ages = grid.a
    bump = _bump_range(ages, r["k_center"], r["k_sigma"])
    k_low, k_high = _product_range(r["k_amp"], *bump)
    juvenile = _product_range(r["mu_juv_amp"], np.exp(-r["mu_juv"][1] * ages),
                              np.exp(-r["mu_juv"][0] * ages))
    powers = np.stack([ages ** r["mu_sen"][0], ages ** r["mu_sen"][1]])
    senescent = _product_range(r["mu_sen_amp"], powers.min(axis=0), powers.max(axis=0))
    env = Envelopes.from_profiles(
        k_min=r["k_base"][0] + k_low,
        k_max=r["k_base"][1] + k_high,
        mu_min=r["mu_base"][0] + juvenile[0] + senescent[0],
        mu_max=r["mu_base"][1] + juvenile[1] + senescent[1],
        a=grid,
    )
    return env.constant() if constant else env


@dataclass(frozen=True, eq=False)
class RaisedDomain:
    """A paper-family domain whose base fertility is raised until Theorem 1 applies.

    Attributes
    ----------
    ranges:
        All 13 parameter ranges; only ``k_base`` differs from the input ranges.
    shift:
        How much ``k_base`` (both ends) was raised.
    envelopes, constants:
        The domain and its Theorem 1 constants.
    """

    ranges: dict[str, tuple[float, float]]
    shift: float
    envelopes: Envelopes
    constants: LipschitzConstants


def raised_fertility_domain(
    a: ArrayLike | AgeGrid, ranges: dict[str, tuple[float, float]] | None = None, *,
    hypothesis_value: float = 1.25, constant: bool = False,
) -> RaisedDomain:
    """Shift the ``k_base`` range up until the hypothesis (eq. ``eq-int>1``) gives H = target.

    H is affine in the lower end of ``k_base`` with slope ``int exp(-int mu_max)``, so
    the shift is solved for in closed form (no shift when H already reaches the target).
    Profiles drawn by ``sample_paper_family(..., ranges=domain.ranges)`` lie in the
    domain. With the paper's ranges (where H = 0.3642 pointwise, 0.3472 constant), A = 1,
    n = 501 and the default target 1.25, the pointwise envelopes need ``k_base`` in
    (1.3834, 1.7834) (shift 0.9834; ζ in [0.483, 4.453], L1 ≈ 292, L ≈ 1.9e9) and the
    constant ones (1.4400, 1.8400) (L1 ≈ 399, L ≈ 2.7e9).
    """
    if not hypothesis_value > 1:
        raise InputError(f"hypothesis_value must exceed 1, got {hypothesis_value}",
                         argument="hypothesis_value", value=hypothesis_value)
    grid = as_grid(a)
    base = merged_ranges(ranges)
    env = paper_envelopes(grid, base, constant=constant)
    survival_max = survival(env.mu_max, grid)
    H = float(grid.integrate(env.k_min * survival_max))
    shift = max(0.0, (hypothesis_value - H) / float(grid.integrate(survival_max)))
    lo, hi = base["k_base"]
    raised = {**base, "k_base": (lo + shift, hi + shift)}
    env = paper_envelopes(grid, raised, constant=constant)
    return RaisedDomain(ranges=raised, shift=shift, envelopes=env,
                        constants=lipschitz_constants(env))


# ---------------------------------------------------------------------------------------
# Local envelopes: Theorem 1 pair by pair
# ---------------------------------------------------------------------------------------


@dataclass(frozen=True, eq=False)
class LocalConstants:
    """Theorem ``thm-LS-Lip`` on each pair's own envelopes, arrays of shape (B,).

    The envelopes of pair i are ``k_min = min(k, k̃)``, ``k_max = max(k, k̃)``,
    ``mu_min = min(μ, μ̃)``, ``mu_max = max(μ, μ̃)`` pointwise: the smallest domain ``S``
    holding both members. ``hypothesis_value`` is H of eq. ``eq-int>1`` on it, ``L`` and
    ``L1`` the constants of eqs. ``eq-Lip-const`` and ``eq:L1`` (NaN where ``H <= 1``:
    the theorem says nothing of that pair; ``inf`` past float64), ``k_max_sup`` the
    pair's ``||k_max||_inf`` (1 / time).
    """

    hypothesis_value: FloatArray
    L: FloatArray
    L1: FloatArray
    k_max_sup: FloatArray

    @property
    def holds(self) -> NDArray[np.bool_]:
        """Where the hypothesis ``H > 1`` holds, shape (B,)."""
        return np.asarray(self.hypothesis_value > 1.0)


def local_constants(k: ArrayLike, mu: ArrayLike, k_tilde: ArrayLike, mu_tilde: ArrayLike,
                    a: ArrayLike | AgeGrid) -> LocalConstants:
    """:class:`LocalConstants` of the pairs ``(k, μ), (k̃, μ̃)``, each (B, n) on grid ``a``.

    The same formulas as :func:`lipschitz_constants`, batched: one Lotka–Sharpe solve of
    the 2B corner profiles ``(k_min, μ_max)`` and ``(k_max, μ_min)``.
    """
    grid = as_grid(a)
    k_, mu_, kt_, mut_ = broadcast_profiles(
        k=as_profile("k", k, grid.n), mu=as_profile("mu", mu, grid.n),
        k_tilde=as_profile("k_tilde", k_tilde, grid.n),
        mu_tilde=as_profile("mu_tilde", mu_tilde, grid.n))
    k_min, k_max = np.minimum(k_, kt_), np.maximum(k_, kt_)
    mu_min, mu_max = np.minimum(mu_, mut_), np.maximum(mu_, mut_)
    survival_max = survival(mu_max, grid)
    H = np.asarray(grid.integrate(k_min * survival_max), dtype=np.float64)
    K = np.asarray(k_max.max(axis=-1), dtype=np.float64)
    nan = np.full(H.shape, np.nan)
    holds = H > 1.0
    if not holds.any():
        return LocalConstants(hypothesis_value=H, L=nan, L1=nan.copy(), k_max_sup=K)
    roots = lotka_sharpe(np.concatenate([k_min[holds], k_max[holds]]),
                         np.concatenate([mu_max[holds], mu_min[holds]]), grid)
    zeta_min, zeta_max = np.split(roots, 2)
    A = grid.A
    M = grid.integrate(grid.a * k_min[holds] * survival_max[holds])
    c = 2.0 * A * K[holds]
    log_L = np.log(A) + (c - 1.0) * np.log(c) - np.log(M) - np.log(np.log(H[holds]))
    x = zeta_max * A
    log_L1 = x + np.log(-np.expm1(-x)) - np.log(zeta_min) - np.log(M)
    L, L1 = nan.copy(), nan.copy()
    with np.errstate(over="ignore"):
        L[holds], L1[holds] = np.exp(log_L), np.exp(log_L1)
    return LocalConstants(hypothesis_value=H, L=L, L1=L1, k_max_sup=K)


# ---------------------------------------------------------------------------------------
# The Fréchet derivative of G_LS and the sharp local constant
# ---------------------------------------------------------------------------------------


@lru_cache(maxsize=8)
def _cumulative_matrix(grid: AgeGrid) -> FloatArray:
    """``C`` (n, n) with ``grid.cumulative(f) = f @ C``: row i is the cumulative of e_i."""
    matrix = grid.cumulative(np.eye(grid.n))
    matrix.setflags(write=False)
    return matrix


def zeta_gradient(k: ArrayLike, mu: ArrayLike, a: ArrayLike | AgeGrid, *,
                  zeta: ArrayLike | None = None) -> tuple[FloatArray, FloatArray]:
    """The gradient of the discretised ``G_LS`` at ``(k, μ)``: ``(∂ζ/∂k_i, ∂ζ/∂μ_i)``.

    From the implicit function theorem on ``F(ζ; k, μ) = int k e^{-ζa} Π = 1``
    (eq. ``Lotkasharpe``), with ``p = e^{-ζa} Π`` and ``M = -∂F/∂ζ = int a k p > 0``:

        Dζ · (h_k, h_μ) = ( int h_k p  -  int h_μ(s) T(s) ds ) / M,
        T(s) = int_s^A k p  (the net maternity beyond age s).

    On the grid both integrals are the grid's own quadrature (weights ``w``, the
    cumulative integral a linear map ``C``), so the gradients are exact for
    :func:`~lsbench.operators.lotka_sharpe`: ``∂ζ/∂k = w p / M`` and
    ``∂ζ/∂μ = -C (w k p) / M``. Shapes: k, mu (..., n); ``zeta`` (...) the roots, solved
    for when omitted; returns two (..., n) arrays, in units of ``1 / (time · rate)`` per
    node (``Dζ · h`` is the plain dot product with the nodal values of ``h``).
    """
    grid = as_grid(a)
    k_, mu_ = broadcast_profiles(k=as_profile("k", k, grid.n),
                                 mu=as_profile("mu", mu, grid.n))
    root = lotka_sharpe(k_, mu_, grid) if zeta is None else as_scalar_batch("zeta", zeta)
    p = survival(mu_, grid) * np.exp(-np.asarray(root)[..., None] * grid.a)
    weighted = grid.weights * p
    M = np.sum(weighted * grid.a * k_, axis=-1)[..., None]
    d_k = weighted / M
    d_mu = -((weighted * k_) @ _cumulative_matrix(grid).T) / M
    return np.asarray(d_k, dtype=np.float64), np.asarray(d_mu, dtype=np.float64)


def sharp_constant(k: ArrayLike, mu: ArrayLike, a: ArrayLike | AgeGrid,
                   k_max_sup: ArrayLike, *, zeta: ArrayLike | None = None) -> FloatArray:
    """The operator's sharp local Lipschitz constant at ``(k, μ)`` in Theorem 1's distance.

    The norm of the Fréchet derivative (:func:`zeta_gradient`) dual to the distance of
    Theorem ``thm-LS-Lip``, ``||h_k||_inf + K A ||h_μ||_inf`` with ``K = k_max_sup``: a
    linear map on that weighted sup-norm ball peaks at a vertex (all of the budget on
    h_k, or all on h_μ), so

        sup |Dζ · h| = max( ||∂ζ/∂k||_1 ,  ||∂ζ/∂μ||_1 / (K A) ),

    a weighted L1 norm of the derivative's densities. In the continuum
    ``||∂ζ/∂k||_1 = int e^{-ζa} Π / int a k e^{-ζa} Π`` and ``||∂ζ/∂μ||_1 = 1``. The
    quotient of a pair whose segment stays near ``(k, μ)`` is at most this; the
    theorem's L1 bounds the same quotient uniformly over S. Shapes: k, mu (..., n),
    ``k_max_sup`` broadcast to (...); returns (...), dimensionless.
    """
    grid = as_grid(a)
    d_k, d_mu = zeta_gradient(k, mu, grid, zeta=zeta)
    weight = np.asarray(k_max_sup, dtype=np.float64) * grid.A
    return np.asarray(np.maximum(np.abs(d_k).sum(axis=-1),
                                 np.abs(d_mu).sum(axis=-1) / weight), dtype=np.float64)


# ---------------------------------------------------------------------------------------
# The a-priori ζ bounds of the proof, and Lemma lem-Lip-other
# ---------------------------------------------------------------------------------------


def _growing(k: ArrayLike, mu: ArrayLike, a: ArrayLike | AgeGrid,
             what: str) -> tuple[FloatArray, FloatArray, AgeGrid]:
    """(k, R0) of pairs in the set B (eq. ``eq:set_B``, R0 > 1), where the bounds hold;
    k is broadcast to the batch shape of the pairs."""
    grid = as_grid(a)
    k_, mu_ = broadcast_profiles(k=as_profile("k", k, grid.n, nonzero=True),
                                 mu=as_profile("mu", mu, grid.n))
    R0 = net_reproduction(k_, mu_, grid)
    bad = ~(R0 > 1)
    if bad.any():
        i = int(np.flatnonzero(bad)[0])
        index = tuple(int(j) for j in np.unravel_index(i, R0.shape))
        where = f" in sample {index[0] if len(index) == 1 else index}" if index else ""
        raise HypothesisError(
            f"{what} holds on the set B (eq. eq:set_B, R0 > 1) only: R0 = "
            f"{float(R0.flat[i]):.6g}{where} ({int(bad.sum())} of {R0.size} pairs)",
            quantity="R0", value=float(R0.flat[i]),
        )
    return k_, R0, grid


def zeta_lower_bound(k: ArrayLike, mu: ArrayLike, a: ArrayLike | AgeGrid) -> FloatArray:
    """``ζ >= ln(R0) / A`` with ``R0 = int k Π`` (eq. ``eq:zeta_estimate1``).

    Shapes: k, mu (..., n); returns (...). Holds for R0 > 1 (HypothesisError otherwise).
    """
    _, R0, grid = _growing(k, mu, a, "the bound eq:zeta_estimate1")
    return np.asarray(np.log(R0) / grid.A, dtype=np.float64)


def zeta_upper_bound(
    k: ArrayLike, mu: ArrayLike, a: ArrayLike | AgeGrid, *, sharp: bool = False
) -> FloatArray:
    """``ζ <= 2 ||k||_inf ln(2 A ||k||_inf)`` (eq. ``eq:zeta_estimate2``).

    With ``sharp=True`` the middle form of the proof, ``2 ||k||_inf ln(2 R0)``, which
    is smaller because ``R0 <= A ||k||_inf``. Shapes: k, mu (..., n); returns (...).
    Holds for R0 > 1 (HypothesisError otherwise).
    """
    k_, R0, grid = _growing(k, mu, a, "the bound eq:zeta_estimate2")
    sup = k_.max(axis=-1)
    inner = 2.0 * R0 if sharp else 2.0 * grid.A * sup
    return np.asarray(2.0 * sup * np.log(inner), dtype=np.float64)


@dataclass(frozen=True, eq=False)
class OperatorLipschitzConstants:
    """Lipschitz constants in ζ of Lemma ``lem-Lip-other``, each of shape (...).

    ``L_gamma`` bounds ``|dγ/dζ|``, ``L_kappa`` bounds
    ``|dκ/dζ|`` and ``L_pi`` bounds ``||dπ0/dζ||_inf`` on ``ζ ∈ [0, zeta_max]``.
    """

    L_gamma: FloatArray
    L_kappa: FloatArray
    L_pi: FloatArray


def operator_lipschitz_constants(
    g: ArrayLike, k: ArrayLike, zeta_max: ArrayLike, a: ArrayLike | AgeGrid
) -> OperatorLipschitzConstants:
    """The constants of Lemma ``lem-Lip-other``, with ``E = e^(ζ_max A)``:
    ``L_γ = A ||g|| E``, ``L_κ = A² ||k|| E``, ``L_π = (A²/2) ||k|| E``.

    On any interval ``[ζ_min, ζ_max] ⊂ [0, inf)`` the maps
    ``ζ ↦ G_γ(g, ζ, μ)``, ``G_κ(k, μ, ζ)`` and ``G_π(k, μ, ζ)`` (sup norm) are Lipschitz with
    these constants, whatever μ >= 0. Shapes: g, k (..., n), zeta_max (...); returns (...).
    Raises InputError when ``zeta_max < 0`` (the lemma needs ζ >= 0).
    """
    grid = as_grid(a)
    g_ = as_profile("g", g, grid.n)
    k_ = as_profile("k", k, grid.n)
    zmax = as_scalar_batch("zeta_max", zeta_max)
    negative = zmax < 0
    if negative.any():
        i = int(np.flatnonzero(negative.ravel())[0])
        raise InputError(
            f"zeta_max must be nonnegative (Lemma lem-Lip-other needs ζ >= 0), got "
            f"{float(zmax.flat[i]):.6g}", argument="zeta_max", value=float(zmax.flat[i]),
        )
    A = grid.A
    with np.errstate(over="ignore"):
        growth = np.exp(zmax * A)
    g_sup = g_.max(axis=-1)
    k_sup = k_.max(axis=-1)
    return OperatorLipschitzConstants(
        L_gamma=np.asarray(A * g_sup * growth, dtype=np.float64),
        L_kappa=np.asarray(A**2 * k_sup * growth, dtype=np.float64),
        L_pi=np.asarray(0.5 * A**2 * k_sup * growth, dtype=np.float64),
    )
