"""The equilibrium of the predator–prey system (Proposition ``prop:steady``).

- :class:`Equilibrium`: ζ_i, γ_i, κ_i, λ_i, u* and the stable age profiles n_i.
- :func:`steady_state`: the equilibrium ``(x1*, x2*, u*)`` commanded by ``x1*(0)``.

Single-species float64 profiles of shape (n,) on the uniform grid of :mod:`lsbench.grid`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from lsbench.errors import InfeasibleSetpointError, InputError
from lsbench.grid import AgeGrid, as_grid
from lsbench.operators import gamma, kappa, lotka_sharpe, pi0, stable_age_profile
from lsbench.validation import as_profile

__all__ = ["Equilibrium", "steady_state"]

FloatArray = NDArray[np.float64]

@dataclass(frozen=True, eq=False)
class Equilibrium:
    """The equilibrium of the predator–prey system (Proposition ``prop:steady``).

    Scalars are floats; profiles have shape (n,) on the grid they were computed on.

    Attributes
    ----------
    zeta1, zeta2:
        Lotka–Sharpe roots ``ζ_i = G_LS(k_i, μ_i)`` (1 / time).
    gamma1, gamma2:
        ``γ1 = G_γ(g1, ζ2, μ2)``, ``γ2 = G_γ(g2, ζ1, μ1)`` (eq. ``eq:def_lambda``).
    kappa1, kappa2:
        ``κ_i = G_κ(k_i, μ_i, ζ_i)``.
    lambda1, lambda2:
        ``λ1 = x1*(0) γ2``, ``λ2 = x2*(0) γ1`` (eq. ``eq:def_lambda``).
    u_star:
        Equilibrium dilution ``u* = ζ1 - λ2 = ζ2 - 1 / λ1`` (eq. ``eq:u_star_constraint``).
    x1star0, x2star0:
        Newborn concentrations ``x_i*(0)`` (eq. ``eq:ic_constraint``).
    n1, n2:
        Stable age profiles ``n_i`` (eq. ``ss_profiles``), ``n_i(0) = 1``.
    x1star, x2star:
        Equilibrium densities ``x_i* = x_i*(0) n_i``.
    pi01, pi02:
        ``π_{0,i} = G_π(k_i, μ_i, ζ_i)``.
    """

    zeta1: float
    zeta2: float
    gamma1: float
    gamma2: float
    kappa1: float
    kappa2: float
    lambda1: float
    lambda2: float
    u_star: float
    x1star0: float
    x2star0: float
    n1: FloatArray
    n2: FloatArray
    x1star: FloatArray
    x2star: FloatArray
    pi01: FloatArray
    pi02: FloatArray


def _species(
    index: int, k: ArrayLike, mu: ArrayLike, grid: AgeGrid
) -> tuple[FloatArray, FloatArray, float]:
    """Checked (k_i, μ_i) of shape (n,) and their root ζ_i, which must be positive."""
    k_ = as_profile(f"k{index}", k, grid.n, nonzero=True)
    mu_ = as_profile(f"mu{index}", mu, grid.n)
    for name, arr in ((f"k{index}", k_), (f"mu{index}", mu_)):
        if arr.ndim != 1:
            raise InputError(
                f"{name} must be one profile of shape ({grid.n},), got shape {arr.shape}",
                argument=name, value=arr.shape,
            )
    zeta = float(lotka_sharpe(k_, mu_, grid))
    if not zeta > 0:
        raise InfeasibleSetpointError(
            f"species {index} declines on its own (ζ{index} = {zeta:.6g} <= 0): "
            f"no equilibrium with a positive dilution u* exists; raise k{index} or lower "
            f"mu{index}",
            argument=f"k{index}", value=zeta,
        )
    return k_, mu_, zeta


def _interaction(name: str, g: ArrayLike, grid: AgeGrid) -> FloatArray:
    g_ = as_profile(name, g, grid.n, nonzero=True)
    if g_.ndim != 1:
        raise InputError(
            f"{name} must be one profile of shape ({grid.n},), got shape {g_.shape}",
            argument=name, value=g_.shape,
        )
    return g_


def steady_state(
    k1: ArrayLike,
    mu1: ArrayLike,
    g1: ArrayLike,
    k2: ArrayLike,
    mu2: ArrayLike,
    g2: ArrayLike,
    a: ArrayLike | AgeGrid,
    x1star0: float,
) -> Equilibrium:
    """The equilibrium commanded by the prey birth concentration ``x1*(0)`` (``prop:steady``).

    ``ζ_i = G_LS(k_i, μ_i)``; ``γ2 = G_γ(g2, ζ1, μ1)``, ``γ1 = G_γ(g1, ζ2, μ2)``;
    ``u* = ζ2 - 1 / (x1*(0) γ2)``; ``x2*(0) = (ζ1 - u*) / γ1`` (eq. ``eq-x2star-zero``);
    ``x_i* = x_i*(0) n_i`` (eq. ``ss_profiles``). Profiles are single species, shape (n,).

    The setpoint is feasible iff ``u* ∈ (0, min(ζ1, ζ2))`` (eq. ``eq:u_star_constraint``):
    ``x1*(0) > 1 / (ζ2 γ2)`` and, when ζ2 > ζ1, ``x1*(0) < 1 / ((ζ2 - ζ1) γ2)``.

    Raises
    ------
    InfeasibleSetpointError
        (argument ``"x1star0"``) when ``x1*(0)`` breaks either bound, the message giving
        the value and the bound; (argument ``"k1"``/``"k2"``) when a ``ζ_i <= 0``.
    InputError
        When a profile is negative, non-finite, of the wrong shape, or ``g_i ≡ 0``.
    """
    grid = as_grid(a)
    x1 = float(x1star0)
    if not np.isfinite(x1):
        raise InfeasibleSetpointError(
            f"x1star0 must be finite, got {x1}", argument="x1star0", value=x1
        )
    k1_, mu1_, zeta1 = _species(1, k1, mu1, grid)
    k2_, mu2_, zeta2 = _species(2, k2, mu2, grid)
    g1_ = _interaction("g1", g1, grid)
    g2_ = _interaction("g2", g2, grid)
    gamma2 = float(gamma(g2_, zeta1, mu1_, grid))
    gamma1 = float(gamma(g1_, zeta2, mu2_, grid))
    threshold = 1.0 / (zeta2 * gamma2)
    if not x1 > threshold:
        raise InfeasibleSetpointError(
            f"x1star0 = {x1:.6g} is infeasible: it must exceed 1 / (ζ2 γ2) = {threshold:.6g} "
            "for the dilution u* to be positive",
            argument="x1star0", value=x1,
        )
    lambda1 = x1 * gamma2
    u_star = zeta2 - 1.0 / lambda1
    x2 = (zeta1 - u_star) / gamma1
    if not x2 > 0:
        upper = 1.0 / ((zeta2 - zeta1) * gamma2)
        raise InfeasibleSetpointError(
            f"x1star0 = {x1:.6g} is infeasible: with ζ2 = {zeta2:.6g} > ζ1 = {zeta1:.6g} it "
            f"must lie below 1 / ((ζ2 - ζ1) γ2) = {upper:.6g} (and above 1 / (ζ2 γ2) = "
            f"{threshold:.6g}) for the predator density x2*(0) = {x2:.6g} to be positive",
            argument="x1star0", value=x1,
        )
    n1 = stable_age_profile(mu1_, zeta1, grid)
    n2 = stable_age_profile(mu2_, zeta2, grid)
    return Equilibrium(
        zeta1=zeta1,
        zeta2=zeta2,
        gamma1=gamma1,
        gamma2=gamma2,
        kappa1=float(kappa(k1_, mu1_, zeta1, grid)),
        kappa2=float(kappa(k2_, mu2_, zeta2, grid)),
        lambda1=lambda1,
        lambda2=x2 * gamma1,
        u_star=u_star,
        x1star0=x1,
        x2star0=x2,
        n1=n1,
        n2=n2,
        x1star=x1 * n1,
        x2star=x2 * n2,
        pi01=pi0(k1_, mu1_, zeta1, grid),
        pi02=pi0(k2_, mu2_, zeta2, grid),
    )
