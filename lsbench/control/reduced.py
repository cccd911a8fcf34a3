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

from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.integrate import solve_ivp

from lsbench.control.controller import ReducedLaw
from lsbench.control.equilibrium import Equilibrium
from lsbench.control.trajectory import Actuation, Trajectory
from lsbench.errors import InputError

__all__ = ["STIFF_METHODS", "eta_rhs", "plant_coefficients", "simulate_reduced"]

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
