"""What Theorem ``thm-spas`` says of one closed-loop case, computed fast enough for every case.

- :func:`certified_delta` / :func:`certified_delta_many`: the largest δ with
  ``V1(η0) < c*_δ`` (eq. ``eq:cdelta-star``) for a start of level ``V1(η0)``, and with
  the proof's lower bound on ``c`` (below): one level set, a root search on δ, no nested
  search on ``c`` as in :func:`~lsbench.control.stability.c_star`.
- :func:`theorem_bounds`: ``R(c)``, ``C_{R(c)}``, ``M_c``, ``m_c``, ``β_c`` and ``μ_c(δ)`` of
  the proof of Theorem ``thm-spas`` for ``c = V1(η0)``, and the ball of the lower bound.
- :func:`closed_loop_offset`: the equilibrium ``η∞`` of the corrected eq. ``eq-eta-sys``
  under ``û(η; e)`` and its ``r(η∞)``, in closed form.
- :func:`invariant_level`: the smallest ``Ω_c``, ``c = m V1(η∞)`` on a ladder of ``m``,
  that the loop at one error keeps (no start on ``∂Ω_c`` leaves it).

The proof's lower bound on ``c``. The proof concludes "``V̇1 < 0`` whenever
``r > ρ_δ = c_ε Δ̄ / λ*``, so ``Ω_c`` is forward-invariant"; with ``Δ̄ <= C_{R(c)} δ``
(Lemma ``lem-Delta_u``) the ball is ``B_δ = {r <= ρ_δ}``, ``ρ_δ = c_ε C_{R(c)} δ / λ*``
(``= μ_c(δ) / sqrt(M_c/m_c)``). The conclusion needs ``V̇1 < 0`` on all of ``∂Ω_c``, i.e.
``B_δ`` inside ``Ω_c``: ``ρ_δ < min_{∂Ω_c} r`` (:func:`~lsbench.control.stability.
level_radii`), equivalently ``c > max_{B_δ} V1``, the level the ball reaches. The
equilibrium ``η∞`` of the perturbed loop has ``V̇1 = 0``, so it lies in ``B_δ``: the bound
implies ``c > V1(η∞)``, without which no ``Ω_c`` can be invariant. ``eq:cdelta-star``
states no such bound; the certificate requires it.

Three facts make the certificate cheap and exact up to the sampling of the errors.
(1) The law is separable in the errors:
``û(η; e) = α(e1) - d1(e1) e^{-η1} + s(e2) + d2(e2) e^{η2}``, because ``κ̂1``, ``γ̂2``,
``π̂01`` and ``â`` depend on ``ζ̂1`` alone, ``κ̂2``, ``γ̂1``, ``π̂02`` on ``ζ̂2`` alone, and
``d0`` is affine in ``ζ̂2`` (Appendix ``app-functions+constants``). Each of the four
scalar functions is analytic in its error, so a Chebyshev interpolant on a few nodes
evaluated by :func:`~lsbench.control.stability.reduced_laws` reproduces it to rounding.
(2) In ``p = e^{-η1}``, ``q = e^{η2}`` the set ``Ω_c`` is strictly convex
(``p - log p`` is) and ``û = d0 - d1 p + d2 q`` is affine with ``d1, d2 > 0``; so its
minimum over ``Ω_c`` is the one KKT point ``a(1 - 1/p) = s d1``,
``(1+ε) b (1 - 1/q) = -s d2`` on ``V1 = c``, a scalar equation in ``s``, solved to
rounding (the sampled boundary of :func:`~lsbench.control.stability.c_star` gives a
minimum larger by O(h²)). (3) ``Ω_c ⊂ D*`` exactly when ``c`` is below the minimum of
``V1`` on the circle ``r = min(a, b)``: one number per equilibrium.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.polynomial import chebyshev
from numpy.typing import ArrayLike, NDArray

from lsbench.control.controller import DEFAULT_BETA, DEFAULT_EPSILON
from lsbench.control.equilibrium import Equilibrium
from lsbench.control.plant import Plant
from lsbench.control.reduced import plant_coefficients
from lsbench.control.stability import (
    StabilityConstants,
    ell1_ball_samples,
    lemma_errors,
    lemma_ratio,
    level_radii,
    level_scales,
    lyapunov_v1,
    omega_c_boundary,
    r_eta,
    reduced_laws,
    stability_constants,
    ultimate_bound,
    v1_rate,
)
from lsbench.control.trajectory import Actuation
from lsbench.errors import InputError

__all__ = [
    "INVARIANCE_LADDER",
    "InvariantLevel",
    "TheoremBounds",
    "certified_delta",
    "certified_delta_many",
    "closed_loop_offset",
    "invariant_level",
    "theorem_bounds",
]

FloatArray = NDArray[np.float64]
# Chebyshev nodes per scalar law function: the interpolant of degree 19 matches
# reduced_laws to rounding on the paper's plants for |e_i| up to min(ζ1, ζ2) / 2.
_NODES = 20
# Levels whose (levels x errors) arrays are built at once: bounds the memory.
_LEVEL_CHUNK = 64
_MAX_STEPS = 200
# The smallest δ the ball search tries, relative to its largest: below a label-grade error.
_BALL_FLOOR = 2.0**-50
# The multiples m of V1(η∞) whose level sets invariant_level tries, smallest first.
INVARIANCE_LADDER: tuple[float, ...] = (1.25, 1.5, 1.75, 2.0, 2.5, 3.0, 3.5, 4.0, 5.0, 6.0,
                                        7.0, 8.0, 10.0, 12.0, 15.0, 20.0, 30.0, 50.0, 100.0)
# V̇1 > this times the scale of its two terms counts as leaving: the terms' rounding
# (1e-16 of each) must not decide a start where V̇1 touches 0.
_RATE_RTOL = 1e-9


@dataclass(frozen=True, eq=False)
class _SeparableLaw:
    """``û(η; e) = α(e1) - d1(e1) e^{-η1} + s(e2) + d2(e2) e^{η2}`` as Chebyshev series in
    ``e_i / scale`` on ``[-scale, scale]`` (fact (1) of the module doc)."""

    scale: float
    alpha: FloatArray
    shift: FloatArray
    d1: FloatArray
    d2: FloatArray

    def coefficients(self, errors: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray]:
        """``(d0, d1, d2)`` of ``û`` for errors (..., 2); each (...)."""
        x1, x2 = errors[..., 0] / self.scale, errors[..., 1] / self.scale
        d0 = chebyshev.chebval(x1, self.alpha) + chebyshev.chebval(x2, self.shift)
        return (np.asarray(d0), np.asarray(chebyshev.chebval(x1, self.d1)),
                np.asarray(chebyshev.chebval(x2, self.d2)))


def _separable_law(plant: Plant, eq: Equilibrium, scale: float, beta: float,
                   epsilon: float) -> _SeparableLaw:
    """Interpolate the law's four scalar functions from one :func:`reduced_laws` call at
    the errors ``(t_j, 0)``, ``(0, t_j)`` and ``(0, 0)``."""
    nodes = chebyshev.chebpts1(_NODES)
    t, zero = scale * nodes, np.zeros(_NODES)
    errors = np.concatenate([np.stack([t, zero], 1), np.stack([zero, t], 1), np.zeros((1, 2))])
    laws = reduced_laws(plant, eq, errors, beta=beta, epsilon=epsilon)
    d0, d1, d2 = (np.asarray(v, dtype=np.float64) for v in (laws.d0, laws.d1, laws.d2))
    first, second = slice(0, _NODES), slice(_NODES, 2 * _NODES)

    def fit(values: FloatArray) -> FloatArray:
        return np.asarray(chebyshev.chebfit(nodes, values, _NODES - 1))

    return _SeparableLaw(scale=scale, alpha=fit(d0[first]), shift=fit(d0[second] - d0[-1]),
                         d1=fit(d1[first]), d2=fit(d2[second]))


def _check_level(level: float, where: str) -> float:
    value = float(level)
    if not (np.isfinite(value) and value >= 0):
        raise InputError(f"level must be a finite number >= 0 (V1 of a start), got {level} "
                         f"{where}", argument="level", value=level, where=where)
    return value


def _domain_level(k: StabilityConstants, samples: int = 4096) -> float:
    """``c_domain = sup{c : Ω_c ⊂ D*} = min of V1 on the circle r(η) = min(a, b)``,
    parametrised as ``φ1 = ρ cos θ``, ``φ2 = ρ sin θ`` (``p = 1 - φ1/a``, ``q = 1 + φ2/b``),
    sampled and then refined around the best sample."""
    rho = k.radius

    def v1(theta: FloatArray) -> FloatArray:
        p = 1.0 - rho * np.cos(theta) / k.a
        q = 1.0 + rho * np.sin(theta) / k.b
        with np.errstate(divide="ignore", invalid="ignore"):
            value = (k.a * (p - np.log(p) - 1.0)
                     + (1.0 + k.epsilon) * k.b * (q - np.log(q) - 1.0))
        return np.asarray(np.where(np.isfinite(value), value, np.inf))

    theta = np.linspace(0.0, 2.0 * np.pi, samples, endpoint=False)
    best = float(theta[int(np.argmin(v1(theta)))])
    step = 2.0 * np.pi / samples
    fine = np.linspace(best - step, best + step, 2049)
    return float(v1(fine).min())


def _min_over_level(d0: FloatArray, d1: FloatArray, d2: FloatArray, level: FloatArray,
                    k: StabilityConstants) -> FloatArray:
    """``min_{Ω_level} û`` for ``û = d0 - d1 p + d2 q`` (broadcasting arrays), exactly
    (fact (2) of the module doc): the KKT point is ``p = 1/(1 - t)``,
    ``q = 1/(1 + κ t)`` with ``κ = a d2 / ((1+ε) b d1)`` and ``t ∈ [0, 1)`` solving
    ``V1 = level``; found by Newton's method kept inside a bracket."""
    scale = (1.0 + k.epsilon) * k.b
    kappa = k.a * d2 / (scale * d1)
    c = np.broadcast_to(level, kappa.shape)
    lo, hi = np.zeros(kappa.shape), np.ones(kappa.shape)
    t = np.minimum(np.sqrt(2.0 * c / (k.a + scale * kappa**2)), 0.5)
    for _ in range(_MAX_STEPS):
        y = kappa * t
        f = (k.a * (t / (1.0 - t) + np.log1p(-t))
             + scale * (np.log1p(y) - y / (1.0 + y)) - c)
        slope = k.a * t / (1.0 - t) ** 2 + scale * kappa * y / (1.0 + y) ** 2
        lo, hi = np.where(f < 0, t, lo), np.where(f >= 0, t, hi)
        with np.errstate(divide="ignore", invalid="ignore"):
            step = t - f / slope
        inside = np.isfinite(step) & (step >= lo) & (step <= hi)
        new = np.where(c == 0, 0.0, np.where(inside, step, 0.5 * (lo + hi)))
        if np.all(np.abs(new - t) <= 1e-15 + 1e-13 * t):
            t = new
            break
        t = new
    return np.asarray(d0 - d1 / (1.0 - t) + d2 / (1.0 + kappa * t))


def _min_u(law: _SeparableLaw, unit: FloatArray, delta: FloatArray, level: FloatArray,
           k: StabilityConstants) -> FloatArray:
    """``min û`` over ``Ω_level`` and the sampled ℓ1 ball of radius ``delta``, per level
    (L,); non-finite values count as negative."""
    d0, d1, d2 = law.coefficients(delta[:, None, None] * unit[None])
    low = _min_over_level(d0, d1, d2, level[:, None], k).min(axis=1)
    return np.asarray(np.where(np.isfinite(low), low, -np.inf))


def _largest_delta(law: _SeparableLaw, unit: FloatArray, level: FloatArray,
                   k: StabilityConstants, delta_max: float, rtol: float) -> FloatArray:
    """The largest δ in ``[0, delta_max]`` with ``min û >= 0`` per level, to relative
    tolerance ``rtol``: regula falsi (Illinois) on the decreasing ``min û(δ)``, kept
    bracketed, with a bisection whenever two steps fail to halve the bracket and every
    step at least ``0.4 rtol δ`` inside it. 0 where ``min û < 0`` already at δ = 0."""
    size = level.shape[0]
    lo, hi = np.zeros(size), np.full(size, delta_max)
    g_lo, g_hi = _min_u(law, unit, lo, level, k), _min_u(law, unit, hi, level, k)
    out = np.where(g_lo < 0, 0.0, np.where(g_hi >= 0, delta_max, np.nan))
    active = np.isnan(out)
    side = np.zeros(size)
    widths = [np.full(size, np.inf), np.full(size, np.inf)]
    for _ in range(_MAX_STEPS):
        active &= hi - lo > rtol * hi
        if not active.any():
            break
        with np.errstate(all="ignore"):
            x = (lo * g_hi - hi * g_lo) / (g_hi - g_lo)
        stalled = (hi - lo) > 0.5 * widths[-2]
        bad = ~np.isfinite(x) | (x <= lo) | (x >= hi) | stalled
        # A step at least half the tolerance from either end: once one end sits on the
        # root, the next step closes the bracket from the other side.
        margin = 0.4 * rtol * hi
        x = np.clip(np.where(bad, 0.5 * (lo + hi), x), lo + margin, hi - margin)
        g = _min_u(law, unit, np.where(active, x, lo), level, k)
        ok, fail = active & (g >= 0), active & (g < 0)
        # Illinois: halve the value kept at the end that did not move twice in a row.
        g_hi = np.where(ok & (side > 0), 0.5 * g_hi, g_hi)
        g_lo = np.where(fail & (side < 0), 0.5 * g_lo, g_lo)
        lo, g_lo = np.where(ok, x, lo), np.where(ok, g, g_lo)
        hi, g_hi = np.where(fail, x, hi), np.where(fail, g, g_hi)
        side = np.where(ok, 1.0, np.where(fail, -1.0, side))
        widths = [widths[-1], hi - lo]
    return np.asarray(np.where(np.isnan(out), lo, out))


def _ball_radius(law: _SeparableLaw, k: StabilityConstants, errors: FloatArray,
                 R: FloatArray, delta: FloatArray) -> FloatArray:
    """``ρ_δ = c_ε C_{R(c)} δ / λ*`` (module doc) per level (L,), for radii ``R`` (L,) and
    error sizes ``delta`` (L,); ``errors``: :func:`~lsbench.control.stability.
    lemma_errors` (E, 2), the samples of ``C_R``."""
    sampled = delta[:, None, None] * errors[None]
    d0, d1, d2 = law.coefficients(sampled)
    b0, b1, b2 = law.coefficients(np.zeros((1, 1, 2)))
    c_r = lemma_ratio(d0 - b0, d1 - b1, d2 - b2, sampled, R, k)
    return np.asarray(k.c_eps * c_r * delta / k.lambda_min)


def _largest_ball_delta(law: _SeparableLaw, k: StabilityConstants, R: FloatArray,
                        inner: FloatArray, delta_max: float, rtol: float) -> FloatArray:
    """The largest δ in ``[0, delta_max]`` whose ball ``r <= ρ_δ`` lies inside ``Ω_c``
    (``ρ_δ < min_{∂Ω_c} r = inner``) per level (L,), to relative tolerance ``rtol``; 0
    where even ``2^-50 delta_max`` fails.

    ``ρ_δ = c_ε C_R(δ) δ / λ*`` with ``C_R`` nearly constant in δ, so
    ``h(x) = log ρ_{e^x} - log inner`` is nearly linear with slope 1: regula falsi
    (Illinois) on it, kept bracketed, every step at least ``0.4 log(1 + rtol)`` inside
    the bracket (as in :func:`_largest_delta`), takes a few steps where a bisection on
    log δ takes thirty."""
    errors = lemma_errors()
    size = R.shape[0]
    with np.errstate(divide="ignore"):
        target = np.log(inner)

    def h(x: FloatArray) -> FloatArray:
        rho = _ball_radius(law, k, errors, R, np.exp(x))
        with np.errstate(divide="ignore"):
            return np.asarray(np.log(rho) - target)

    lo = np.full(size, np.log(_BALL_FLOOR * delta_max))
    hi = np.full(size, np.log(float(delta_max)))
    h_lo, h_hi = h(lo), h(hi)
    out = np.where(h_hi < 0, float(delta_max), np.where(h_lo < 0, np.nan, 0.0))
    active = np.isnan(out)
    tol = np.log1p(rtol)
    side = np.zeros(size)
    for _ in range(_MAX_STEPS):
        active &= hi - lo > tol
        if not active.any():
            break
        with np.errstate(all="ignore"):
            x = (lo * h_hi - hi * h_lo) / (h_hi - h_lo)
        margin = 0.4 * tol
        x = np.clip(np.where(np.isfinite(x), x, 0.5 * (lo + hi)), lo + margin, hi - margin)
        g = h(np.where(active, x, lo))
        ok, fail = active & (g < 0), active & (g >= 0)
        # Illinois: halve the value kept at the end that did not move twice in a row.
        h_hi = np.where(ok & (side > 0), 0.5 * h_hi, h_hi)
        h_lo = np.where(fail & (side < 0), 0.5 * h_lo, h_lo)
        lo, h_lo = np.where(ok, x, lo), np.where(ok, g, h_lo)
        hi, h_hi = np.where(fail, x, hi), np.where(fail, g, h_hi)
        side = np.where(ok, 1.0, np.where(fail, -1.0, side))
    return np.asarray(np.where(np.isnan(out), np.exp(lo), out))


def certified_delta_many(
    plants: Sequence[Plant], eqs: Sequence[Equilibrium], levels: ArrayLike, *,
    beta: float = DEFAULT_BETA, epsilon: float = DEFAULT_EPSILON,
    delta_max: float | None = None, rtol: float = 1e-6, edge_samples: int = 33,
    interior_samples: int = 9, ball: bool = True,
) -> FloatArray:
    """:func:`certified_delta` for C starts at once: ``plants[i]``, ``eqs[i]`` and
    ``levels[i] = V1(η0)``; returns (C,) in 1/time.

    Starts on the same plant object and the same equilibrium (the same ``x1*(0)``) share
    one interpolant of the law and are searched side by side.
    """
    values = np.atleast_1d(np.asarray(levels, dtype=np.float64))
    if not (len(plants) == len(eqs) == values.shape[0]) or values.ndim != 1:
        raise InputError(f"plants, eqs and levels must have one entry per start, got "
                         f"{len(plants)}, {len(eqs)} and shape {values.shape}",
                         argument="levels", value=values.shape)
    if not (np.isfinite(rtol) and 0 < rtol < 1):
        raise InputError(f"rtol must lie in (0, 1), got {rtol}", argument="rtol", value=rtol)
    for i, level in enumerate(values):
        _check_level(level, f"at start {i}")
    unit, _ = ell1_ball_samples(1.0, edge_samples, interior_samples)
    groups: dict[tuple[int, float, float, float], list[int]] = {}
    for i, eq in enumerate(eqs):
        groups.setdefault((id(plants[i]), eq.x1star0, eq.zeta1, eq.zeta2), []).append(i)
    out = np.zeros(values.shape[0])
    for members in groups.values():
        plant, eq = plants[members[0]], eqs[members[0]]
        top = 0.5 * min(eq.zeta1, eq.zeta2) if delta_max is None else float(delta_max)
        if not (np.isfinite(top) and top > 0):
            raise InputError(f"delta_max must be a finite number > 0, got {delta_max}",
                             argument="delta_max", value=delta_max)
        k = stability_constants(eq, beta, epsilon)
        inside = [i for i in members if values[i] < _domain_level(k)]
        if not inside:
            continue
        law = _separable_law(plant, eq, top, beta, epsilon)
        for start in range(0, len(inside), _LEVEL_CHUNK):
            chunk = inside[start:start + _LEVEL_CHUNK]
            out[chunk] = _largest_delta(law, unit, values[chunk], k, top, rtol)
            if not ball:
                continue
            radii = np.array([level_radii(values[i], k) if values[i] > 0 else (0.0, 0.0)
                              for i in chunk])
            out[chunk] = np.minimum(out[chunk], _largest_ball_delta(
                law, k, radii[:, 1], radii[:, 0], top, rtol))
    return out


def certified_delta(
    plant: Plant, eq: Equilibrium, level: float, *, beta: float = DEFAULT_BETA,
    epsilon: float = DEFAULT_EPSILON, delta_max: float | None = None, rtol: float = 1e-6,
    edge_samples: int = 33, interior_samples: int = 9, ball: bool = True,
) -> float:
    """The largest δ for which Theorem ``thm-spas``'s proof covers a start of level
    ``level = V1(η0)`` (1/time), to relative tolerance ``rtol``:

    1. ``V1(η0) < c*_δ`` (eq. ``eq:cdelta-star``): ``Ω_level ⊂ D*`` and
       ``min_{Ω_level} û(η; e) >= 0`` for e in the sampled ℓ1 ball of radius δ (the
       samples of :func:`~lsbench.control.stability.c_star`; the minimum over
       ``Ω_level`` is exact, module doc);
    2. (``ball``, the default) the proof's lower bound on ``c``: the ball
       ``r <= ρ_δ = c_ε C_{R(c)} δ / λ*``, outside which the proof shows ``V̇1 < 0``,
       lies inside ``Ω_level`` (``ρ_δ < min_{∂Ω_level} r``; module doc), so
       ``level > max_{r <= ρ_δ} V1 >= V1(η∞)``. ``C_{R(c)}`` is sampled as
       :func:`~lsbench.control.stability.ultimate_bound` samples it.

    Returns 0.0 when ``Ω_level ⊄ D*``, when ``û < 0`` somewhere on ``Ω_level`` already
    at e = 0 (the start lies outside even ``Ω_{c*_0}``) or when ``level = 0`` (no ball
    fits), and ``delta_max`` (default ``min(ζ1, ζ2) / 2``) when the whole range is
    certified. A case is covered by an approximator whose error ``|e1| + |e2|`` on the
    case's plant is below the result. ``ball=False`` gives condition 1 alone.
    """
    return float(certified_delta_many(
        [plant], [eq], [level], beta=beta, epsilon=epsilon, delta_max=delta_max, rtol=rtol,
        edge_samples=edge_samples, interior_samples=interior_samples, ball=ball)[0])


@dataclass(frozen=True)
class TheoremBounds:
    """The functions of the proof of Theorem ``thm-spas`` for ``c = level`` and
    ``|e1| + |e2| <= delta`` (rates in 1/time, ``M_c``, ``m_c`` in time).

    ``R = R(c) = max_{Ω_c} r``; ``C_R = C_{R(c)}`` of Lemma ``lem-Delta_u``
    (``|Δ_u| <= C_R (|e1| + |e2|)`` on ``T_{R(c)} ⊃ Ω_c``); ``M_c``, ``m_c`` with
    ``B1(c) = 1 + c/a``, ``B2(c) = 1 + c/((1+ε) b)``; ``decay = λ*/(4 M_c)`` and
    ``gain = sqrt(M_c/m_c)`` of ``β_c(s, t) = gain e^{-decay t} s``; ``mu_c = μ_c(δ) =
    (c_ε/λ*) gain C_R δ``. The theorem: ``r(η(t)) <= β_c(r(η(0)), t) + μ_c(δ)``.
    ``r_inner = min_{∂Ω_c} r`` and ``ball_radius = ρ_δ = c_ε C_R δ / λ* = μ_c / gain``:
    the proof's lower bound on ``c`` holds iff ``ball_radius < r_inner``
    (:attr:`ball_inside`; module doc). The bound says more than ``r <= R`` (what staying
    in ``Ω_c`` gives) only where ``β_c + μ_c < R``: never when ``μ_c >= R``.
    """

    level: float
    delta: float
    R: float
    C_R: float
    M_c: float
    m_c: float
    lambda_min: float
    c_eps: float
    decay: float
    gain: float
    mu_c: float
    r_inner: float = float("nan")
    ball_radius: float = float("nan")

    @property
    def ball_inside(self) -> bool:
        """The proof's lower bound on ``c``: the ball ``r <= ρ_δ`` lies inside ``Ω_c``."""
        return bool(self.ball_radius < self.r_inner)

    def beta_c(self, r0: ArrayLike, t: ArrayLike) -> FloatArray:
        """``β_c(r0, t) = sqrt(M_c/m_c) e^{-λ* t/(4 M_c)} r0``, broadcasting ``r0`` and ``t``."""
        return np.asarray(self.gain * np.exp(-self.decay * np.asarray(t, dtype=np.float64))
                          * np.asarray(r0, dtype=np.float64))

    def bound(self, r0: ArrayLike, t: ArrayLike) -> FloatArray:
        """``β_c(r0, t) + μ_c(δ)``: the theorem's bound on ``r(η(t))``."""
        return np.asarray(self.beta_c(r0, t) + self.mu_c)


def theorem_bounds(
    plant: Plant, eq: Equilibrium, level: float, delta: float, *, beta: float = DEFAULT_BETA,
    epsilon: float = DEFAULT_EPSILON, boundary_samples: int = 2048,
) -> TheoremBounds:
    """:class:`TheoremBounds` for ``c = level > 0`` and errors ``|e1| + |e2| <= delta``.

    ``R(c)`` and ``r_inner`` are the maximum and minimum of ``r`` on ``∂Ω_c``
    (:func:`~lsbench.control.stability.level_radii`; the maximum lies there: module doc of
    :mod:`lsbench.control.stability`); ``C_R``, ``M_c``, ``m_c`` and ``μ_c`` come from
    :func:`~lsbench.control.stability.ultimate_bound`; for ``delta == 0``, ``C_R = μ_c = 0``.
    Raises :class:`InputError` (argument ``"level"``) when ``level <= 0`` or
    ``Ω_level ⊄ D*`` (the theorem's ``c ∈ (0, c*_δ)`` fails), and (``"delta"``) when
    ``delta`` is negative or not finite.
    """
    c = _check_level(level, "for theorem_bounds")
    if not (np.isfinite(delta) and delta >= 0):
        raise InputError(f"delta must be a finite number >= 0, got {delta}",
                         argument="delta", value=delta)
    k = stability_constants(eq, beta, epsilon)
    if c == 0.0:
        raise InputError("level must be > 0: the theorem's c lies in (0, c*_delta)",
                         argument="level", value=level)
    r_inner, r_max = level_radii(c, k, boundary_samples)
    if not r_max < k.radius:
        raise InputError(
            f"level = {c:.6g} gives R(c) = {r_max:.6g} >= min(a, b) = {k.radius:.6g}: "
            "Omega_c is not inside D*", argument="level", value=level)
    big_m, m_c = level_scales(c, k)
    c_r = 0.0
    if delta > 0:
        c_r = ultimate_bound(plant, eq, float(delta), r_max, c=c, beta=beta,
                             epsilon=epsilon).C_R
    gain = float(np.sqrt(big_m / m_c))
    return TheoremBounds(
        level=c, delta=float(delta), R=r_max, C_R=c_r, M_c=big_m, m_c=m_c,
        lambda_min=k.lambda_min, c_eps=k.c_eps, decay=k.lambda_min / (4.0 * big_m),
        gain=gain, mu_c=k.c_eps / k.lambda_min * gain * c_r * float(delta),
        r_inner=r_inner, ball_radius=k.c_eps * c_r * float(delta) / k.lambda_min)


def closed_loop_offset(
    plant: Plant, eq: Equilibrium, errors: ArrayLike, *, beta: float = DEFAULT_BETA,
    epsilon: float = DEFAULT_EPSILON, actuation: Actuation = "raw",
) -> tuple[FloatArray, FloatArray]:
    """The equilibrium ``η∞`` of the corrected eq. ``eq-eta-sys`` under ``û(η; e)``
    (eq. ``eq-eta-cont``) for errors ``e = ζ - ζ̂`` of shape (E, 2), and ``r(η∞)`` (E,).

    In ``p = e^{-η1}``, ``q = e^{η2}`` the conditions ``η̇ = 0`` are linear:
    ``ζ1 - b q = ζ2 - a p`` gives ``p = 1 + (b/a)(q - 1)``, and ``ζ1 - b q = û`` then fixes
    ``q = (ζ1 - d0 + d1 (1 - b/a)) / (b + d2 - d1 b/a)``: one equilibrium at most, solved
    exactly (so ``r(η∞) = sqrt(2) b |q - 1|``). NaN where it does not exist (``p`` or
    ``q <= 0``). With ``actuation="saturated"`` (the plant receives ``max(û, 0)``), where
    ``û(η∞) < 0`` the equilibrium is the unforced one, ``p = ζ2/a``, ``q = ζ1/b``, if
    ``û <= 0`` there, else NaN; that one is a centre of the unforced (Lotka–Volterra)
    dynamics, so a saturated loop near it circles rather than settles. Shapes:
    ``eta_inf`` (E, 2), ``r_inf`` (E,); 1/time.
    """
    e = np.asarray(errors, dtype=np.float64)
    if e.ndim != 2 or e.shape[1] != 2 or not np.isfinite(e).all():
        raise InputError(f"errors must be finite of shape (E, 2), got shape {e.shape}",
                         argument="errors", value=e.shape)
    laws = reduced_laws(plant, eq, e, beta=beta, epsilon=epsilon)
    d0, d1, d2 = (np.asarray(v, dtype=np.float64).reshape(-1) for v in
                  (laws.d0, laws.d1, laws.d2))
    a, b = plant_coefficients(eq)
    with np.errstate(all="ignore"):
        q = (eq.zeta1 - d0 + d1 * (1.0 - b / a)) / (b + d2 - d1 * b / a)
        p = 1.0 + (b / a) * (q - 1.0)
        exists = np.isfinite(q) & (q > 0) & (p > 0)
        if actuation == "saturated":
            p0, q0 = eq.zeta2 / a, eq.zeta1 / b
            forced = exists & (d0 - d1 * p + d2 * q >= 0)
            unforced = ~forced & (d0 - d1 * p0 + d2 * q0 <= 0)
            p, q = np.where(forced, p, p0), np.where(forced, q, q0)
            exists = forced | unforced
        eta = np.stack([-np.log(p), np.log(q)], axis=1)
    eta[~exists] = np.nan
    k = stability_constants(eq, beta, epsilon)
    return eta, np.asarray(r_eta(eta, k))


@dataclass(frozen=True)
class InvariantLevel:
    """Which level sets ``Ω_c``, ``c = m V1(η∞)``, the loop at one error ``e`` keeps
    (:func:`invariant_level`).

    ``level_inf``: ``V1(η∞)`` (1/time) of the closed-loop equilibrium under ``û(η; e)``;
    ``multiples``: the ``m`` tried, increasing (up to the first invariant one);
    ``leaving``: per ``m``, the share of the sampled ``∂Ω_c`` (uniform in the angle of
    :func:`~lsbench.control.stability.omega_c_boundary`) where ``V̇1 > 0``, the starts
    that leave ``Ω_c`` at once.
    """

    level_inf: float
    multiples: tuple[float, ...]
    leaving: tuple[float, ...]

    @property
    def multiple(self) -> float | None:
        """The smallest ``m`` whose ``Ω_c`` no sampled start leaves (None: none tried)."""
        return next((m for m, share in zip(self.multiples, self.leaving, strict=True)
                     if share == 0.0), None)


def invariant_level(
    plant: Plant, eq: Equilibrium, error: ArrayLike, *,
    multiples: Sequence[float] = INVARIANCE_LADDER, samples: int = 1024,
    beta: float = DEFAULT_BETA, epsilon: float = DEFAULT_EPSILON,
    actuation: Actuation = "saturated",
) -> InvariantLevel:
    """The level sets ``Ω_c``, ``c = m V1(η∞)`` for ``m`` in ``multiples``, that the
    corrected eq. ``eq-eta-sys`` under ``û(η; e)`` (``max(û, 0)`` when
    ``actuation="saturated"``) keeps, at one error ``e = (e1, e2)`` (1/time).

    Theorem ``thm-spas`` states that ``Ω_c`` is forward-invariant for every
    ``c ∈ (0, c*_δ)``; at ``e ≠ 0`` the loop settles at ``η∞ ≠ 0``, so no ``c <= V1(η∞)``
    can be, and ``c`` a little above it need not be either. A start on ``∂Ω_c`` leaves
    ``Ω_c`` at once iff ``V̇1 > 0`` there (:func:`~lsbench.control.stability.v1_rate`;
    counted above ``1e-9`` of the scale of its terms), and ``Ω_c`` is invariant iff
    ``V̇1 <= 0`` on all of ``∂Ω_c`` (a trajectory can leave only across a point where
    ``V̇1 >= 0``; ``∇V1 ≠ 0`` on ``∂Ω_c``): the test needs no simulation, and on
    ``samples`` angles per level it costs one evaluation of ``û`` per point. The
    multiples are tried in increasing order up to the first invariant one. Raises
    :class:`InputError` (argument ``"error"``) when ``e`` is not two finite numbers or
    is 0 or gives no equilibrium with ``V1(η∞) > 0``.
    """
    e = np.asarray(error, dtype=np.float64).reshape(-1)
    if e.shape != (2,) or not np.isfinite(e).all() or not np.abs(e).sum() > 0:
        raise InputError(f"error must be two finite numbers, not both 0 (e = 0 has η∞ = 0), "
                         f"got {np.asarray(error).tolist()}", argument="error",
                         value=np.asarray(error).tolist())
    eta_inf, _ = closed_loop_offset(plant, eq, e[None], beta=beta, epsilon=epsilon,
                                    actuation=actuation)
    k = stability_constants(eq, beta, epsilon)
    level_inf = float(lyapunov_v1(eta_inf[0], k))
    if not (np.isfinite(level_inf) and level_inf > 0):
        raise InputError(f"error {e.tolist()} gives no closed-loop equilibrium with "
                         f"V1(eta_inf) > 0 (got {level_inf})", argument="error",
                         value=e.tolist())
    law = reduced_laws(plant, eq, e[None], beta=beta, epsilon=epsilon)
    tried: list[float] = []
    shares: list[float] = []
    for m in sorted(float(m) for m in multiples):
        eta = omega_c_boundary(m * level_inf, k, samples)
        rate, scale = v1_rate(eta, law, eq, k, saturated=actuation == "saturated")
        tried.append(m)
        shares.append(float(np.mean(rate > _RATE_RTOL * scale)))
        if shares[-1] == 0.0:
            break
    return InvariantLevel(level_inf=level_inf, multiples=tuple(tried), leaving=tuple(shares))
