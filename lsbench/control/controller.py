"""The predator–prey feedback laws: nominal (``eq:nominal-control-law``) and approximate
(``eq-eta-cont-PDE``), fed with the approximator's values ``ζ̂_i = ζ_i - e_i``.

This module is the one place where an error in ζ propagates: :func:`controller_gains`
evaluates ``κ̂_i``, ``γ̂_i`` and ``π̂_{0,i}`` at ``ζ̂`` (eqs. ``eq-kappahat`` to
``eq-pihat``) with the exact operators, and :class:`ControlLaw` assembles

    û = ζ̂2 - â + β [ (1+ε)(ζ̂2 - ζ̂1) - ε â - κ̂1 / (γ̂2 ⟨π̂01, x1⟩) + (1+ε) γ̂1 ⟨π̂02, x2⟩ / κ̂2 ],

``â = 1 / (x1*(0) γ̂2)``, in the affine form ``û = c0 - c1 / ⟨π̂01, x1⟩ + c2 ⟨π̂02, x2⟩``.
The nominal law is the same law at ``ζ̂ = ζ`` (``u_nom(η) = û(η, 0, 0)``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from lsbench.control.equilibrium import Equilibrium
from lsbench.control.plant import Plant
from lsbench.errors import InputError
from lsbench.grid import AgeGrid, as_grid
from lsbench.operators import gamma, kappa, pi0

__all__ = [
    "DEFAULT_BETA",
    "DEFAULT_EPSILON",
    "ControlLaw",
    "ControllerGains",
    "ReducedLaw",
    "approximate_controller",
    "check_beta_epsilon",
    "controller_gains",
    "nominal_controller",
    "zeta_hat_from_errors",
]

FloatArray = NDArray[np.float64]
DEFAULT_BETA = 1.0
DEFAULT_EPSILON = 0.1


def check_beta_epsilon(beta: float, epsilon: float) -> None:
    """Require ``ε > 0`` and ``β > ε / (4 (1 + ε))`` (``det Q > 0``, Theorem ``thm-spas``)."""
    if not (np.isfinite(epsilon) and epsilon > 0):
        raise InputError(f"epsilon must be a finite number > 0, got {epsilon}",
                         argument="epsilon", value=epsilon)
    bound = epsilon / (4.0 * (1.0 + epsilon))
    if not (np.isfinite(beta) and beta > bound):
        raise InputError(
            f"beta = {beta} must exceed epsilon / (4 (1 + epsilon)) = {bound:.6g} for "
            f"epsilon = {epsilon} (otherwise Q is not positive definite)",
            argument="beta", value=beta,
        )


@dataclass(frozen=True, eq=False)
class ControllerGains:
    """The operator values a controller uses, all evaluated at ``ζ̂`` (eqs. ``eq-kappahat``
    to ``eq-pihat``).

    Shapes (batch ``...``): ``zeta_hat``, ``kappa_hat``, ``gamma_hat`` (..., 2) indexed by
    species; ``pi0_hat`` (..., 2, n). ``gamma_hat[..., 0] = G_γ(g1, ζ̂2, μ2)`` and
    ``gamma_hat[..., 1] = G_γ(g2, ζ̂1, μ1)``.
    """

    zeta_hat: FloatArray
    kappa_hat: FloatArray
    gamma_hat: FloatArray
    pi0_hat: FloatArray


def _check_zeta_hat(zeta_hat: ArrayLike, batch: tuple[int, ...]) -> FloatArray:
    try:
        z = np.asarray(zeta_hat, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise InputError(f"zeta_hat is not numeric: {exc}", argument="zeta_hat") from None
    if z.shape != (*batch, 2):
        raise InputError(
            f"zeta_hat has shape {z.shape}, expected {(*batch, 2)} (one value per species)",
            argument="zeta_hat", value=z.shape,
        )
    bad = ~np.isfinite(z)
    if bad.any():
        i = np.unravel_index(int(np.flatnonzero(bad)[0]), z.shape)
        raise InputError(
            f"zeta_hat of species {int(i[-1]) + 1} is {z[i]}: the approximator returned a "
            "non-finite value" + (f" (case {tuple(int(j) for j in i[:-1])})" if batch else ""),
            argument="zeta_hat", value=float(z[i]), where=f"species {int(i[-1]) + 1}",
        )
    return z


def _check_positive(name: str, values: FloatArray, zeta_hat: FloatArray) -> None:
    bad = ~(np.isfinite(values) & (values > 0))
    if bad.any():
        i = np.unravel_index(int(np.flatnonzero(bad)[0]), values.shape)
        raise InputError(
            f"{name} of species {int(i[-1]) + 1} is {values[i]:.6g} <= 0 or not finite at "
            f"zeta_hat = {zeta_hat[i]:.6g}: the estimate is unusable by the controller",
            argument="zeta_hat", value=float(zeta_hat[i]), where=f"species {int(i[-1]) + 1}",
        )


def controller_gains(
    k: ArrayLike, mu: ArrayLike, g: ArrayLike, zeta_hat: ArrayLike, a: ArrayLike | AgeGrid
) -> ControllerGains:
    """``κ̂_i, γ̂_i, π̂_{0,i}`` at ``ζ̂`` (eqs. ``eq-kappahat``, ``eq-gamma1hat``,
    ``eq-gamma2hat``, ``eq-pihat``).

    ``k``, ``mu``, ``g`` have shape (..., 2, n) (species on axis -2), ``zeta_hat``
    shape (..., 2). Raises :class:`InputError` (argument ``"zeta_hat"``) when ζ̂ is NaN or
    infinite, or when it makes ``κ̂`` or ``γ̂`` non-positive or non-finite, or ``π̂0``
    unrepresentable.
    """
    grid = as_grid(a)
    k_ = np.asarray(k, dtype=np.float64)
    mu_ = np.asarray(mu, dtype=np.float64)
    g_ = np.asarray(g, dtype=np.float64)
    z = _check_zeta_hat(zeta_hat, k_.shape[:-2])
    try:
        kappa_hat = kappa(k_, mu_, z, grid)
        # γ̂1 = G_γ(g1, ζ̂2, μ2), γ̂2 = G_γ(g2, ζ̂1, μ1): the other species' profile.
        gamma_hat = gamma(g_, z[..., ::-1], mu_[..., ::-1, :], grid)
        pi0_hat = pi0(k_, mu_, z, grid)
    except InputError as exc:
        raise InputError(
            f"zeta_hat = {z.tolist()} is unusable by the controller: {exc}",
            argument="zeta_hat", value=z.tolist(),
        ) from None
    _check_positive("kappa_hat", kappa_hat, z)
    _check_positive("gamma_hat", gamma_hat, z[..., ::-1])
    return ControllerGains(zeta_hat=z, kappa_hat=kappa_hat, gamma_hat=gamma_hat,
                           pi0_hat=pi0_hat)


@dataclass(frozen=True, eq=False)
class ReducedLaw:
    """``û(η) = d0 - d1 e^{-η1} + d2 e^{η2}`` (eq. ``eq-eta-cont``), coefficients (...).

    ``d1 = β m̂1`` and ``d2 = β (1+ε) m̂2`` with ``m̂_i`` of Appendix
    ``app-functions+constants``.
    """

    d0: FloatArray
    d1: FloatArray
    d2: FloatArray

    def __call__(self, eta: ArrayLike) -> FloatArray:
        """``û`` at ``η`` of shape (..., 2); the coefficients broadcast against ``...``."""
        e = np.asarray(eta, dtype=np.float64)
        return np.asarray(
            self.d0 - self.d1 * np.exp(-e[..., 0]) + self.d2 * np.exp(e[..., 1]),
            dtype=np.float64,
        )


@dataclass(frozen=True, eq=False)
class ControlLaw:
    """The approximate feedback ``û = c0 - c1 / ⟨π̂01, x1⟩ + c2 ⟨π̂02, x2⟩``
    (eq. ``eq-eta-cont-PDE``); coefficients of shape (...) for a batch of laws.

    ``c0 = ζ̂2 - â + β ((1+ε)(ζ̂2 - ζ̂1) - ε â)``, ``c1 = β κ̂1 / γ̂2``,
    ``c2 = β (1+ε) γ̂1 / κ̂2``, ``â = 1 / (x1*(0) γ̂2)``.
    """

    gains: ControllerGains
    grid: AgeGrid
    x1star0: float
    beta: float
    epsilon: float
    c0: FloatArray
    c1: FloatArray
    c2: FloatArray

    @classmethod
    def from_gains(
        cls, gains: ControllerGains, grid: AgeGrid, x1star0: float,
        beta: float = DEFAULT_BETA, epsilon: float = DEFAULT_EPSILON,
    ) -> ControlLaw:
        check_beta_epsilon(beta, epsilon)
        if not (np.isfinite(x1star0) and x1star0 > 0):
            raise InputError(f"x1star0 must be a finite number > 0, got {x1star0}",
                             argument="x1star0", value=x1star0)
        z1, z2 = gains.zeta_hat[..., 0], gains.zeta_hat[..., 1]
        k1, k2 = gains.kappa_hat[..., 0], gains.kappa_hat[..., 1]
        g1, g2 = gains.gamma_hat[..., 0], gains.gamma_hat[..., 1]
        a_hat = 1.0 / (x1star0 * g2)
        c0 = z2 - a_hat + beta * ((1.0 + epsilon) * (z2 - z1) - epsilon * a_hat)
        return cls(gains=gains, grid=grid, x1star0=float(x1star0), beta=float(beta),
                   epsilon=float(epsilon), c0=np.asarray(c0), c1=np.asarray(beta * k1 / g2),
                   c2=np.asarray(beta * (1.0 + epsilon) * g1 / k2))

    @property
    def a_hat(self) -> FloatArray:
        """``â = 1 / (x1*(0) γ̂2)``."""
        return np.asarray(1.0 / (self.x1star0 * self.gains.gamma_hat[..., 1]))

    def __call__(self, pihat_x1: ArrayLike, pihat_x2: ArrayLike) -> FloatArray:
        """``û`` from ``⟨π̂01, x1⟩`` and ``⟨π̂02, x2⟩`` (shapes broadcasting with (...))."""
        p1 = np.asarray(pihat_x1, dtype=np.float64)
        p2 = np.asarray(pihat_x2, dtype=np.float64)
        return np.asarray(self.c0 - self.c1 / p1 + self.c2 * p2, dtype=np.float64)

    def reduced(self, eq: Equilibrium) -> ReducedLaw:
        """The law as a function of η on the manifold ``x_i = x_i*(0) e^{η_i} n_i``
        (eq. ``eq-eta-cont``): ``⟨π̂_{0,i}, x_i⟩ = ⟨π̂_{0,i}, n_i⟩ x_i*(0) e^{η_i}``."""
        pn1 = self.grid.integrate(self.gains.pi0_hat[..., 0, :] * eq.n1)
        pn2 = self.grid.integrate(self.gains.pi0_hat[..., 1, :] * eq.n2)
        return ReducedLaw(
            d0=self.c0,
            d1=np.asarray(self.c1 / (pn1 * eq.x1star0)),
            d2=np.asarray(self.c2 * pn2 * eq.x2star0),
        )


def zeta_hat_from_errors(eq: Equilibrium, e1: ArrayLike, e2: ArrayLike) -> FloatArray:
    """``ζ̂_i = ζ_i - e_i`` (the paper's error convention), shape (..., 2)."""
    e = np.stack(np.broadcast_arrays(np.asarray(e1, float), np.asarray(e2, float)), axis=-1)
    return np.asarray(np.array([eq.zeta1, eq.zeta2]) - e, dtype=np.float64)


def approximate_controller(
    plant: Plant, x1star0: float, zeta_hat: ArrayLike, *, beta: float = DEFAULT_BETA,
    epsilon: float = DEFAULT_EPSILON,
) -> ControlLaw:
    """The approximate law ``û`` (eq. ``eq-eta-cont-PDE``) for ``ζ̂`` of shape (..., 2).

    A batch of ``ζ̂`` values gives a batch of laws on the same plant.
    """
    z = np.asarray(zeta_hat, dtype=np.float64)
    batch = z.shape[:-1]
    shape = batch + plant.k.shape
    gains = controller_gains(np.broadcast_to(plant.k, shape), np.broadcast_to(plant.mu, shape),
                             np.broadcast_to(plant.g, shape), z, plant.grid)
    return ControlLaw.from_gains(gains, plant.grid, x1star0, beta, epsilon)


def nominal_controller(
    plant: Plant, eq: Equilibrium, *, beta: float = DEFAULT_BETA,
    epsilon: float = DEFAULT_EPSILON,
) -> ControlLaw:
    """The nominal law ``u_nom`` (eq. ``eq:nominal-control-law``): ``û`` at ``ζ̂ = ζ``."""
    return approximate_controller(plant, eq.x1star0, np.array([eq.zeta1, eq.zeta2]),
                                  beta=beta, epsilon=epsilon)
