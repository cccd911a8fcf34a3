"""The reduced plant: the η-ODE the PDE obeys on its invariant manifold.

Eq. ``eq-eta-sys`` as printed is inconsistent with the paper's own closed loop: at η = 0
with u = u* it gives η̇2 = ζ1 - ζ2 ≠ 0. Deriving it from the PDE instead (with
``π0' = (ζ + μ) π0 - k``, ``π0(0) = 1``, ``π0(A) = 0``, one has
``d/dt ⟨π0, x⟩ = (ζ - u - loss) ⟨π0, x⟩``, and on ``x_i = x_i*(0) e^{η_i} n_i`` the
losses are ``⟨g1, x2⟩ = b e^{η2}`` and ``1 / ⟨g2, x1⟩ = a e^{-η1}``) gives

    η̇1 = ζ1 - b e^{η2} - u,        η̇2 = ζ2 - a e^{-η1} - u,

with ``a = 1 / (x1*(0) γ2)`` and ``b = γ1 x2*(0)`` of Theorem ``thm-spas``. With
``u = u_nom(η)`` this is exactly the nominal closed loop printed under "For exact
parameters"; this module simulates that corrected plant.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.integrate import solve_ivp

from lsbench.control.controller import ReducedLaw
from lsbench.control.equilibrium import Equilibrium
from lsbench.control.trajectory import Actuation, Trajectory
from lsbench.errors import InputError

__all__ = ["STIFF_METHODS", "eta_rhs", "plant_coefficients", "simulate_reduced",
           "simulate_reduced_batch"]

FloatArray = NDArray[np.float64]
STIFF_METHODS = ("Radau", "BDF", "LSODA")


def plant_coefficients(eq: Equilibrium) -> tuple[float, float]:
    """``a = 1 / (x1*(0) γ2)`` and ``b = γ1 x2*(0) = ζ1 - ζ2 + a`` (Theorem ``thm-spas``)."""
    return 1.0 / (eq.x1star0 * eq.gamma2), eq.gamma1 * eq.x2star0


def eta_rhs(eta: ArrayLike, u: ArrayLike, eq: Equilibrium) -> FloatArray:
    """The corrected reduced plant ``(η̇1, η̇2)`` for ``η`` (..., 2) and ``u`` (...)."""
    e = np.asarray(eta, dtype=np.float64)
    a, b = plant_coefficients(eq)
    u_ = np.asarray(u, dtype=np.float64)
    return np.stack(
        [eq.zeta1 - b * np.exp(e[..., 1]) - u_, eq.zeta2 - a * np.exp(-e[..., 0]) - u_],
        axis=-1,
    )


def _scalar_law(law: ReducedLaw) -> tuple[float, float, float]:
    coefficients = tuple(np.asarray(c, dtype=np.float64) for c in (law.d0, law.d1, law.d2))
    if any(c.shape != () for c in coefficients):
        raise InputError("simulate_reduced takes one law, not a batch of laws",
                         argument="law", value=coefficients[0].shape)
    d0, d1, d2 = (float(c) for c in coefficients)
    return d0, d1, d2


def simulate_reduced(
    eq: Equilibrium,
    law: ReducedLaw,
    eta0: ArrayLike,
    horizon: float = 25.0,
    *,
    actuation: Actuation = "raw",
    method: str = "LSODA",
    rtol: float = 1e-8,
    atol: float = 1e-10,
    samples: int = 2501,
    blowup: float = 30.0,
) -> Trajectory:
    """Integrate the corrected η-ODE under ``û(η)`` with :func:`scipy.integrate.solve_ivp`.

    ``method`` is one of the stiff-capable :data:`STIFF_METHODS` (the analytic Jacobian is
    supplied); ``rtol``/``atol`` are solve_ivp's tolerances. The trajectory is sampled at
    ``samples`` uniform times on ``[0, horizon]``. A run stops with a ``failure`` reason
    when ``|η_i|`` exceeds ``blowup`` (a species dying out or exploding) or the
    integrator fails.
    """
    if method not in STIFF_METHODS:
        raise InputError(f"method must be one of {', '.join(STIFF_METHODS)}, got {method!r}",
                         argument="method", value=method)
    if not (np.isfinite(horizon) and horizon > 0):
        raise InputError(f"horizon must be a finite number > 0, got {horizon}",
                         argument="horizon", value=horizon)
    if samples < 2:
        raise InputError(f"samples must be at least 2, got {samples}", argument="samples",
                         value=samples)
    y0 = np.asarray(eta0, dtype=np.float64)
    if y0.shape != (2,) or not np.isfinite(y0).all():
        raise InputError(f"eta0 must be two finite numbers, got {y0.tolist()}",
                         argument="eta0", value=y0.tolist())
    d0, d1, d2 = _scalar_law(law)
    a, b = plant_coefficients(eq)
    z1, z2 = eq.zeta1, eq.zeta2
    saturate = actuation == "saturated"

    def command(e1: Any, e2: Any) -> Any:
        return d0 - d1 * np.exp(-e1) + d2 * np.exp(e2)

    def rhs(_: float, y: FloatArray) -> list[float]:
        p, q = np.exp(-y[0]), np.exp(y[1])
        u = d0 - d1 * p + d2 * q
        if saturate and u < 0.0:
            u = 0.0
        return [z1 - b * q - u, z2 - a * p - u]

    def jac(_: float, y: FloatArray) -> FloatArray:
        p, q = np.exp(-y[0]), np.exp(y[1])
        du1, du2 = d1 * p, d2 * q
        if saturate and d0 - d1 * p + d2 * q < 0.0:
            du1 = du2 = 0.0
        return np.array([[-du1, -b * q - du2], [a * p - du1, -du2]])

    def escaped(_: float, y: FloatArray) -> float:
        return blowup - max(abs(y[0]), abs(y[1]))

    escaped.terminal = True  # type: ignore[attr-defined]
    t_eval = np.linspace(0.0, horizon, samples)
    sol = solve_ivp(rhs, (0.0, horizon), y0, method=method, t_eval=t_eval, rtol=rtol,
                    atol=atol, events=escaped, jac=jac)
    failure = None
    if sol.status == 1:
        failure = (f"reduced plant blew up: |eta| reached {blowup:g} at "
                   f"t = {float(sol.t_events[0][0]):.6g}")
    elif sol.status != 0:
        failure = f"reduced plant integration failed: {sol.message}"
    eta = np.ascontiguousarray(sol.y.T)
    u = np.asarray(command(eta[:, 0], eta[:, 1]), dtype=np.float64)
    return Trajectory(model="reduced", actuation=actuation, horizon=float(horizon),
                      t=np.asarray(sol.t, dtype=np.float64), u=u, eta=eta, failure=failure)


def _law_coefficients(laws: Sequence[ReducedLaw]) -> FloatArray:
    """(3, B): ``d0, d1, d2`` of B scalar laws."""
    return np.array([_scalar_law(law) for law in laws], dtype=np.float64).T


def simulate_reduced_batch(
    equilibria: Sequence[Equilibrium],
    laws: Sequence[ReducedLaw],
    eta0s: ArrayLike,
    horizon: float = 25.0,
    *,
    actuation: Actuation = "raw",
    samples: int = 2501,
    substeps: int = 1,
    blowup: float = 30.0,
) -> list[Trajectory]:
    """B corrected η-ODEs (eq. ``eq-eta-sys``) under their laws ``û(η)``, side by side, by
    classical fixed-step RK4 vectorised across cases.

    ``eta0s`` has shape (B, 2). The state is recorded at ``samples`` uniform times on
    ``[0, horizon]`` (the grid of :func:`simulate_reduced`), with ``substeps`` RK4 steps
    between samples (step ``horizon / ((samples - 1) substeps)``; the default 0.01 on
    the default horizon agrees with the LSODA path to about 1e-10 in η, see the tests).
    A case whose ``|η_i|`` exceeds ``blowup`` or stops being finite ends there with a
    ``failure`` reason, as in :func:`simulate_reduced`; the others run on.
    """
    size = len(equilibria)
    if not size or size != len(laws):
        raise InputError("equilibria and laws must be non-empty and of equal length",
                         argument="laws", value=len(laws))
    if not (np.isfinite(horizon) and horizon > 0):
        raise InputError(f"horizon must be a finite number > 0, got {horizon}",
                         argument="horizon", value=horizon)
    if samples < 2 or substeps < 1:
        raise InputError(f"samples must be at least 2 and substeps at least 1, got "
                         f"{samples}, {substeps}", argument="samples", value=samples)
    y = np.array(eta0s, dtype=np.float64)
    if y.shape != (size, 2) or not np.isfinite(y).all():
        raise InputError(f"eta0s must be finite of shape ({size}, 2), got {y.shape}",
                         argument="eta0s", value=y.shape)
    d0, d1, d2 = _law_coefficients(laws)
    ab = np.array([plant_coefficients(eq) for eq in equilibria])
    a, b = ab[:, 0], ab[:, 1]
    zeta = np.array([[eq.zeta1, eq.zeta2] for eq in equilibria])
    saturate = actuation == "saturated"

    def rhs(state: FloatArray) -> FloatArray:
        p, q = np.exp(-state[:, 0]), np.exp(state[:, 1])
        u = d0 - d1 * p + d2 * q
        if saturate:
            u = np.maximum(u, 0.0)
        return np.stack([zeta[:, 0] - b * q - u, zeta[:, 1] - a * p - u], axis=1)

    t = np.linspace(0.0, horizon, samples)
    h = horizon / ((samples - 1) * substeps)
    eta = np.empty((samples, size, 2))
    eta[0] = y
    end = np.full(size, samples - 1)
    alive = np.ones(size, dtype=bool)
    with np.errstate(all="ignore"):
        for i in range(1, samples):
            for _ in range(substeps):
                k1 = rhs(y)
                k2 = rhs(y + 0.5 * h * k1)
                k3 = rhs(y + 0.5 * h * k2)
                k4 = rhs(y + h * k3)
                y = y + (h / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
            eta[i] = y
            bad = alive & ~(np.isfinite(y).all(axis=1) & (np.abs(y).max(axis=1) <= blowup))
            if bad.any():
                end[bad] = i - 1
                alive &= ~bad
                y[bad] = 0.0  # parked at the equilibrium: the batch stays finite
    out = []
    for j in range(size):
        stop = int(end[j]) + 1
        e = np.ascontiguousarray(eta[:stop, j])
        u = np.asarray(d0[j] - d1[j] * np.exp(-e[:, 0]) + d2[j] * np.exp(e[:, 1]))
        failure = None if alive[j] else (
            f"reduced plant blew up: |eta| reached {blowup:g} by t = {t[stop]:.6g}")
        out.append(Trajectory(model="reduced", actuation=actuation, horizon=float(horizon),
                              t=t[:stop].copy(), u=u, eta=e, failure=failure))
    return out
