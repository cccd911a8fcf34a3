"""The quantities of Theorem ``thm-spas`` and Lemma ``lem-Delta_u``, computed numerically.

- :func:`stability_constants`: ``a``, ``b``, ``Q``, ``λ_min(Q)``, ``c_ε``.
- :func:`phi1`, :func:`phi2`, :func:`r_eta`, :func:`lyapunov_v1`, :func:`in_d_star`,
  :func:`omega_c_boundary`: the functions and sets of the theorem.
- :func:`c_star`: ``c*_δ`` of eq. ``eq:cdelta-star``, by bisection on ``c``.
- :func:`ultimate_bound`: ``C_R`` of Lemma ``lem-Delta_u`` by sampling the errors, and
  the ultimate-bound estimates of the theorem's proof; :func:`level_scales`: ``M_c``, ``m_c``.
- :func:`level_radii`: the least and largest ``r`` on ``∂Ω_c`` (the ball ``r <= ρ`` lies
  inside ``Ω_c`` exactly when ``ρ`` is below the first); :func:`v1_rate`: ``V̇1`` along
  the corrected eq. ``eq-eta-sys`` under a law ``û``.

Two facts make the sampling sound. (1) ``û(η; e) = d0 - d1 e^{-η1} + d2 e^{η2}`` with
``d1, d2 > 0`` has a nowhere-vanishing gradient in η, and ``r`` has its only critical
point at η = 0; so the minimum of ``û`` and the maximum of ``r`` over the compact
``Ω_c`` lie on its boundary ``V1 = c``, which is parametrised exactly (Lambert W).
(2) In ``p = e^{-η1}``, ``q = e^{η2}`` the set ``T_R = {r ≤ R}`` is the ellipse
``a²(1-p)² + b²(q-1)² ≤ R²`` and ``Δ_u`` is affine, so ``sup_{T_R} |Δ_u|`` has a closed
form. The dependence on ``e`` is not assumed to be monotone or convex: the ℓ1 ball is
sampled at its vertices, along its edges and on an interior lattice, and the kind of
sample where the minimum sits is reported.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.special import lambertw

from lsbench.control.controller import (
    DEFAULT_BETA,
    DEFAULT_EPSILON,
    ReducedLaw,
    approximate_controller,
    check_beta_epsilon,
)
from lsbench.control.equilibrium import Equilibrium
from lsbench.control.plant import Plant
from lsbench.control.reduced import plant_coefficients
from lsbench.errors import InputError

__all__ = [
    "CStar",
    "StabilityConstants",
    "UltimateBound",
    "c_star",
    "delta_u",
    "ell1_ball_samples",
    "in_d_star",
    "lemma_errors",
    "lemma_ratio",
    "level_radii",
    "level_scales",
    "lyapunov_v1",
    "omega_c_boundary",
    "phi1",
    "phi2",
    "r_eta",
    "reduced_laws",
    "stability_constants",
    "ultimate_bound",
    "v1_rate",
]

FloatArray = NDArray[np.float64]
SampleKind = Literal["vertex", "edge", "interior", "origin"]
_KINDS: tuple[SampleKind, ...] = ("vertex", "edge", "interior", "origin")


@dataclass(frozen=True)
class StabilityConstants:
    """``a = 1/(x1*(0) γ2)``, ``b = γ1 x2*(0)``, ``Q`` (2, 2), ``λ_* = λ_min(Q)`` and
    ``c_ε = sqrt(1 + (1+ε)²)`` of Theorem ``thm-spas`` and its proof (all 1/time except
    the dimensionless ``Q``, ``λ_*``, ``c_ε``)."""

    a: float
    b: float
    beta: float
    epsilon: float
    Q: FloatArray
    lambda_min: float
    c_eps: float

    @property
    def radius(self) -> float:
        """``min(a, b)``: ``D* = {r(η) < min(a, b)}``."""
        return min(self.a, self.b)


def stability_constants(
    eq: Equilibrium, beta: float = DEFAULT_BETA, epsilon: float = DEFAULT_EPSILON
) -> StabilityConstants:
    """The constants of Theorem ``thm-spas`` for the equilibrium ``eq``."""
    check_beta_epsilon(beta, epsilon)
    a, b = plant_coefficients(eq)
    off = (epsilon - 2.0 * beta * (1.0 + epsilon)) / 2.0
    q = np.array([[beta, off], [off, beta * (1.0 + epsilon) ** 2]])
    return StabilityConstants(
        a=a, b=b, beta=float(beta), epsilon=float(epsilon), Q=q,
        lambda_min=float(np.linalg.eigvalsh(q)[0]),
        c_eps=float(np.sqrt(1.0 + (1.0 + epsilon) ** 2)),
    )


def phi1(eta1: ArrayLike, a: float) -> FloatArray:
    """``φ1(η1) = a (1 - e^{-η1})``."""
    return np.asarray(a * (1.0 - np.exp(-np.asarray(eta1, dtype=np.float64))))


def phi2(eta2: ArrayLike, b: float) -> FloatArray:
    """``φ2(η2) = b (e^{η2} - 1)``."""
    return np.asarray(b * np.expm1(np.asarray(eta2, dtype=np.float64)))


def r_eta(eta: ArrayLike, k: StabilityConstants) -> FloatArray:
    """``r(η) = sqrt(φ1² + φ2²)`` for η of shape (..., 2); returns (...)."""
    e = np.asarray(eta, dtype=np.float64)
    return np.asarray(np.hypot(phi1(e[..., 0], k.a), phi2(e[..., 1], k.b)))


def lyapunov_v1(eta: ArrayLike, k: StabilityConstants) -> FloatArray:
    """``V1(η) = a (e^{-η1} + η1 - 1) + (1+ε) b (e^{η2} - η2 - 1)``; returns (...)."""
    e = np.asarray(eta, dtype=np.float64)
    e1, e2 = e[..., 0], e[..., 1]
    return np.asarray(k.a * (np.expm1(-e1) + e1)
                      + (1.0 + k.epsilon) * k.b * (np.expm1(e2) - e2))


def in_d_star(eta: ArrayLike, k: StabilityConstants) -> NDArray[np.bool_]:
    """Membership of ``D* = {r(η) < min(a, b)}``."""
    return np.asarray(r_eta(eta, k) < k.radius)


def _inverse_branch(y: FloatArray, positive: NDArray[np.bool_]) -> FloatArray:
    """The root s of ``f(s) = e^{-s} + s - 1 = y`` (y >= 0): s >= 0 where ``positive``, else
    s <= 0.

    ``s = 1 + y + W_k(-e^{-1-y})`` with branch k = 0 (s >= 0) or k = -1 (s <= 0), polished by
    Newton; near the branch point (y < 1e-8) the series ``s² (1/2 - s/6) ≈ y`` is used
    instead, since W loses half the digits there.
    """
    sign = np.where(positive, 1.0, -1.0)
    small = y < 1e-8
    arg = np.maximum(-np.exp(-1.0 - y), np.nextafter(-np.exp(-1.0), 0.0))
    # Each branch only where it is used: W_{-1} costs four times W_0.
    w = np.empty_like(arg)
    w[positive] = lambertw(arg[positive], 0).real
    w[~positive] = lambertw(arg[~positive], -1).real
    s = np.where(small, 0.0, 1.0 + y + w)
    for _ in range(2):
        slope = -np.expm1(-s)
        step = np.divide(np.expm1(-s) + s - y, slope, out=np.zeros_like(s), where=slope != 0)
        s = np.where(small, s, s - step)
    root = sign * np.sqrt(2.0 * y)
    root = sign * np.sqrt(2.0 * y / (1.0 - root / 3.0))
    return np.asarray(np.where(small, root, s))


def _boundary_at(c: float, k: StabilityConstants, theta: FloatArray) -> FloatArray:
    """The points of ``∂Ω_c`` at angles ``theta`` (...), shape (..., 2) (the
    parametrisation of :func:`omega_c_boundary`)."""
    cos, sin = np.cos(theta), np.sin(theta)
    eta1 = _inverse_branch(c * cos**2 / k.a, cos >= 0)
    eta2 = -_inverse_branch(c * sin**2 / ((1.0 + k.epsilon) * k.b), sin < 0)
    return np.stack([eta1, eta2], axis=-1)


def omega_c_boundary(c: float, k: StabilityConstants, samples: int = 2048) -> FloatArray:
    """``samples`` points of ``∂Ω_c = {V1(η) = c}``, shape (samples, 2), by angle θ:
    ``a f(η1) = c cos²θ``, ``(1+ε) b f(-η2) = c sin²θ`` with ``f(s) = e^{-s} + s - 1``."""
    if not (np.isfinite(c) and c > 0):
        raise InputError(f"c must be a finite number > 0, got {c}", argument="c", value=c)
    return _boundary_at(c, k, np.linspace(0.0, 2.0 * np.pi, samples, endpoint=False))


def level_radii(c: float, k: StabilityConstants, samples: int = 2048) -> tuple[float, float]:
    """``(min, max)`` of ``r`` on ``∂Ω_c`` (1/time): the largest ball ``{r <= ρ}`` inside
    ``Ω_c`` has ``ρ`` = the first (``{r <= ρ}`` is connected and holds η = 0, so it
    leaves ``Ω_c`` only across ``∂Ω_c``), and ``R(c) = max_{Ω_c} r`` is the second, as in
    the proof of Theorem ``thm-spas``. The maximum is the sampled one of
    :func:`omega_c_boundary` (``samples`` angles); the minimum is refined around its best
    sample on a grid 1/256 as fine, since a ball test against it must not be optimistic
    by the sampling's O(h²)."""
    theta = np.linspace(0.0, 2.0 * np.pi, samples, endpoint=False)
    r = r_eta(omega_c_boundary(c, k, samples), k)
    step = 2.0 * np.pi / samples
    best = float(theta[int(np.argmin(r))])
    fine = np.linspace(best - step, best + step, 513)
    inner = min(float(r.min()), float(r_eta(_boundary_at(c, k, fine), k).min()))
    return inner, float(r.max())


def v1_rate(eta: ArrayLike, law: ReducedLaw, eq: Equilibrium, k: StabilityConstants, *,
            saturated: bool = False) -> tuple[FloatArray, FloatArray]:
    """``V̇1 = φ1 η̇1 + (1+ε) φ2 η̇2`` (1/time²) at η (..., 2) along the corrected
    eq. ``eq-eta-sys`` (``η̇1 = ζ1 - b e^{η2} - u``, ``η̇2 = ζ2 - a e^{-η1} - u``) under
    ``u = û(η)`` of one scalar ``law`` (``max(û, 0)`` when ``saturated``), and the sum of
    the two terms' magnitudes, the scale of its rounding. Shapes (...)."""
    e = np.asarray(eta, dtype=np.float64)
    p, q = np.exp(-e[..., 0]), np.exp(e[..., 1])
    u = np.asarray(law.d0) - np.asarray(law.d1) * p + np.asarray(law.d2) * q
    if saturated:
        u = np.maximum(u, 0.0)
    first = k.a * (1.0 - p) * (eq.zeta1 - k.b * q - u)
    second = (1.0 + k.epsilon) * k.b * (q - 1.0) * (eq.zeta2 - k.a * p - u)
    return np.asarray(first + second), np.asarray(np.abs(first) + np.abs(second))


def ell1_ball_samples(
    delta: float, edge: int = 33, interior: int = 9
) -> tuple[FloatArray, NDArray[np.int64]]:
    """Errors ``(e1, e2)`` with ``|e1| + |e2| <= δ``: the 4 vertices, ``edge`` points per edge
    and an ``interior`` x ``interior`` lattice of the ball. Returns (E, 2) and the kind index
    of each sample (into ``("vertex", "edge", "interior", "origin")``)."""
    if not (np.isfinite(delta) and delta >= 0):
        raise InputError(f"delta must be a finite number >= 0, got {delta}", argument="delta",
                         value=delta)
    if delta == 0:
        return np.zeros((1, 2)), np.array([3])
    vertices = delta * np.array([[1.0, 0.0], [0.0, 1.0], [-1.0, 0.0], [0.0, -1.0]])
    s = np.linspace(0.0, 1.0, edge + 2)[1:-1, None]
    edges = np.concatenate([(1 - s) * vertices[i] + s * vertices[(i + 1) % 4] for i in range(4)])
    u = np.linspace(-1.0, 1.0, interior)
    lattice = delta * np.stack(np.meshgrid(u, u), axis=-1).reshape(-1, 2) / 2.0
    lattice = lattice[np.abs(lattice).sum(axis=1) < delta * (1 - 1e-12)]
    points = np.concatenate([vertices, edges, lattice])
    kinds = np.concatenate([np.zeros(4), np.ones(len(edges)), np.full(len(lattice), 2)])
    kinds[np.abs(points).sum(axis=1) == 0] = 3
    return points, kinds.astype(np.int64)


def reduced_laws(
    plant: Plant, eq: Equilibrium, errors: ArrayLike, *, beta: float = DEFAULT_BETA,
    epsilon: float = DEFAULT_EPSILON,
) -> ReducedLaw:
    """``û(·; e)`` (eq. ``eq-eta-cont``) for a batch of errors (E, 2): coefficients (E,)."""
    e = np.atleast_2d(np.asarray(errors, dtype=np.float64))
    zeta_hat = np.array([eq.zeta1, eq.zeta2]) - e
    return approximate_controller(plant, eq.x1star0, zeta_hat, beta=beta,
                                  epsilon=epsilon).reduced(eq)


def delta_u(
    plant: Plant, eq: Equilibrium, eta: ArrayLike, errors: ArrayLike, *,
    beta: float = DEFAULT_BETA, epsilon: float = DEFAULT_EPSILON,
) -> FloatArray:
    """``Δ_u(η, e) = û(η, e) - û(η, 0, 0)`` for η (M, 2) and errors (E, 2); returns (E, M)."""
    e = np.atleast_2d(np.asarray(errors, dtype=np.float64))
    laws = reduced_laws(plant, eq, np.concatenate([np.zeros((1, 2)), e]), beta=beta,
                        epsilon=epsilon)
    x = np.atleast_2d(np.asarray(eta, dtype=np.float64))
    p, q = np.exp(-x[:, 0]), np.exp(x[:, 1])
    values = laws.d0[:, None] - laws.d1[:, None] * p + laws.d2[:, None] * q
    return np.asarray(values[1:] - values[:1])


@dataclass(frozen=True)
class CStar:
    """Result of :func:`c_star`.

    ``c_star`` is ``c*_δ``; ``c_domain`` the sup of c with ``Ω_c ⊂ D*`` alone;
    ``limited_by`` says which condition binds (``"domain"`` or ``"positivity"``);
    ``r_max`` is ``R(c*) = max_{Ω_c*} r``; ``min_u`` the sampled ``min û`` over
    ``Ω_{c*}`` and the ℓ1 ball, attained at error ``e_argmin``, a sample of kind
    ``argmin_kind`` (vertex / edge / interior / origin of the ball).
    """

    delta: float
    c_star: float
    c_domain: float
    limited_by: Literal["domain", "positivity"]
    r_max: float
    min_u: float
    e_argmin: tuple[float, float]
    argmin_kind: SampleKind


def _bisect(ok_at: Callable[[float], bool], hi: float, rtol: float) -> float:
    """Largest c in (0, hi) with ``ok_at(c)`` for a predicate true below it, false above."""
    lo = 0.0
    while hi - lo > rtol * hi:
        mid = 0.5 * (lo + hi)
        if ok_at(mid):
            lo = mid
        else:
            hi = mid
    return lo


def c_star(
    plant: Plant, eq: Equilibrium, delta: float, *, beta: float = DEFAULT_BETA,
    epsilon: float = DEFAULT_EPSILON, boundary_samples: int = 2048, edge_samples: int = 33,
    interior_samples: int = 9, rtol: float = 1e-9,
) -> CStar:
    """``c*_δ`` (eq. ``eq:cdelta-star``): the sup of c with ``Ω_c ⊂ D*`` and ``û ≥ 0`` on
    ``Ω_c`` for every ``|e1| + |e2| <= δ`` (sampled as in the module doc), by bisection
    to relative tolerance ``rtol``. Raises :class:`InputError` (argument ``"delta"``) when
    even ``η = 0`` has ``û < 0`` for some error in the ball (``c*_δ`` does not exist)."""
    k = stability_constants(eq, beta, epsilon)
    errors, kinds = ell1_ball_samples(delta, edge_samples, interior_samples)
    laws = reduced_laws(plant, eq, errors, beta=beta, epsilon=epsilon)
    d0, d1, d2 = (np.asarray(c)[:, None] for c in (laws.d0, laws.d1, laws.d2))
    at_origin = (d0 - d1 + d2)[:, 0]
    if not at_origin.min() >= 0:
        i = int(np.argmin(at_origin))
        raise InputError(
            f"delta = {delta:g} is too large: at eta = 0 the error e = {errors[i].tolist()} "
            f"already gives u = {at_origin[i]:.6g} < 0, so no c satisfies eq:cdelta-star",
            argument="delta", value=delta,
        )

    def r_max(c: float) -> float:
        return float(r_eta(omega_c_boundary(c, k, boundary_samples), k).max())

    def u_min(c: float) -> tuple[float, int]:
        eta = omega_c_boundary(c, k, boundary_samples)
        u = d0 - d1 * np.exp(-eta[:, 0]) + d2 * np.exp(eta[:, 1])
        flat = int(np.argmin(u))
        return float(u.flat[flat]), flat // u.shape[1]

    def in_domain(c: float) -> bool:
        return r_max(c) < k.radius

    def admissible(c: float) -> bool:
        return in_domain(c) and u_min(c)[0] >= 0.0

    hi = k.radius
    while in_domain(hi):
        hi *= 2.0
    c_domain = _bisect(in_domain, hi, rtol)
    c_value = _bisect(admissible, c_domain, rtol) if not admissible(c_domain) else c_domain
    u_value, i = u_min(c_value)
    return CStar(
        delta=float(delta), c_star=c_value, c_domain=c_domain,
        limited_by="domain" if c_value >= c_domain * (1 - 10 * rtol) else "positivity",
        r_max=r_max(c_value), min_u=u_value,
        e_argmin=(float(errors[i, 0]), float(errors[i, 1])), argmin_kind=_KINDS[kinds[i]],
    )


@dataclass(frozen=True)
class UltimateBound:
    """Lemma ``lem-Delta_u`` and the bounds of the proof of Theorem ``thm-spas``.

    ``C_R``: sampled ``sup |Δ_u| / (|e1| + |e2|)`` over ``T_R`` and the ℓ1 ball of radius
    δ; ``radius``: ``c_ε C_R δ / λ_*``, outside which ``V̇1 < 0`` (the practical ultimate
    bound on r); ``mu_c``: the theorem's gain ``μ_c(δ) = (c_ε/λ_*) sqrt(M_c/m_c) C_R δ``
    for level ``c`` (``None`` when no ``c`` is given).
    """

    R: float
    delta: float
    C_R: float
    radius: float
    c: float | None
    M_c: float | None
    m_c: float | None
    mu_c: float | None


def level_scales(c: float, k: StabilityConstants) -> tuple[float, float]:
    """``(M_c, m_c)`` of the proof of Theorem ``thm-spas`` for the level ``c``:
    ``M_c = ½ max{e^{3B1}/a, (1+ε) e^{3B2}/b}``, ``m_c = ½ min{e^{-3B1}/a, (1+ε) e^{-3B2}/b}``
    with ``B1 = 1 + c/a``, ``B2 = 1 + c/((1+ε) b)`` (time)."""
    b1, b2 = 1.0 + c / k.a, 1.0 + c / ((1.0 + k.epsilon) * k.b)
    m_c = 0.5 * min(np.exp(-3 * b1) / k.a, (1 + k.epsilon) * np.exp(-3 * b2) / k.b)
    big_m = 0.5 * max(np.exp(3 * b1) / k.a, (1 + k.epsilon) * np.exp(3 * b2) / k.b)
    return float(big_m), float(m_c)


def lemma_errors(directions: int = 64, radii: int = 12) -> FloatArray:
    """The errors at which :func:`ultimate_bound` samples ``C_R``, for δ = 1: ``directions``
    directions on the ℓ1 sphere at ``radii`` radii log-spaced from 1e-3 to 1, shape
    (radii x directions, 2)."""
    angle = np.linspace(0.0, 2.0 * np.pi, directions, endpoint=False)
    unit = np.stack([np.cos(angle), np.sin(angle)], axis=-1)
    unit /= np.abs(unit).sum(axis=1, keepdims=True)
    scale = np.geomspace(1e-3, 1.0, radii)
    return np.asarray((scale[:, None, None] * unit[None]).reshape(-1, 2))


def lemma_ratio(dd0: FloatArray, dd1: FloatArray, dd2: FloatArray, errors: FloatArray,
                R: ArrayLike, k: StabilityConstants) -> FloatArray:
    """``max_e sup_{T_R} |Δ_u(η, e)| / (|e1| + |e2|)`` over the last-but-one axis of the
    law's coefficient changes ``dd_i = d_i(e) - d_i(0)`` (..., E) at ``errors`` (..., E, 2),
    for radii ``R`` (...): ``C_R`` of Lemma ``lem-Delta_u`` as :func:`ultimate_bound`
    samples it. The sup over the ellipse ``T_R`` is exact (module doc, fact (2))."""
    radius = np.asarray(R, dtype=np.float64)[..., None]
    sup = np.abs(dd0 - dd1 + dd2) + radius * np.hypot(dd1 / k.a, dd2 / k.b)
    return np.asarray(np.max(sup / np.abs(errors).sum(axis=-1), axis=-1))


def ultimate_bound(
    plant: Plant, eq: Equilibrium, delta: float, R: float, *, c: float | None = None,
    beta: float = DEFAULT_BETA, epsilon: float = DEFAULT_EPSILON, directions: int = 64,
    radii: int = 12,
) -> UltimateBound:
    """``C_R`` of Lemma ``lem-Delta_u`` for ``R ∈ (0, min(a, b))``, sampled over ``directions``
    directions on the ℓ1 sphere and ``radii`` radii in ``(0, δ]`` (log-spaced down to
    1e-3 δ, so that the ratio's limit at e → 0 is seen); the sup over ``T_R`` is exact
    (module doc). With ``c``, also ``M_c``, ``m_c`` and ``μ_c(δ)`` as printed in the proof."""
    k = stability_constants(eq, beta, epsilon)
    if not (np.isfinite(R) and 0 < R < k.radius):
        raise InputError(f"R must lie in (0, min(a, b)) = (0, {k.radius:.6g}), got {R}",
                         argument="R", value=R)
    if not (np.isfinite(delta) and delta > 0):
        raise InputError(f"delta must be a finite number > 0, got {delta}", argument="delta",
                         value=delta)
    errors = delta * lemma_errors(directions, radii)
    laws = reduced_laws(plant, eq, np.concatenate([np.zeros((1, 2)), errors]), beta=beta,
                        epsilon=epsilon)
    d0, d1, d2 = (np.asarray(v) for v in (laws.d0, laws.d1, laws.d2))
    c_r = float(lemma_ratio(d0[1:] - d0[0], d1[1:] - d1[0], d2[1:] - d2[0], errors, R, k))
    radius = k.c_eps * c_r * delta / k.lambda_min
    if c is None:
        return UltimateBound(R=R, delta=delta, C_R=c_r, radius=radius, c=None, M_c=None,
                             m_c=None, mu_c=None)
    big_m, m_c = level_scales(c, k)
    mu_c = k.c_eps / k.lambda_min * np.sqrt(big_m / m_c) * c_r * delta
    return UltimateBound(R=R, delta=delta, C_R=c_r, radius=radius, c=c, M_c=float(big_m),
                         m_c=float(m_c), mu_c=float(mu_c))
