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

__all__ = ["DEFAULT_STEP", "STIFF_METHODS", "eta_rhs", "plant_coefficients", "settle_steps",
           "simulate_reduced", "simulate_reduced_batch", "simulate_reduced_steps"]

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]
STIFF_METHODS = ("Radau", "BDF", "LSODA")
# The fixed RK4 step (time) of the batched reduced loops: on the default 25-unit horizon
# it agrees with the LSODA path to about 1e-10 in η (see the tests).
DEFAULT_STEP = 0.01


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


def _coefficients(equilibria: Sequence[Equilibrium], laws: Sequence[ReducedLaw]
                  ) -> FloatArray:
    """(B, 7): each case's ``d0, d1, d2`` of its law, ``a, b`` and ``ζ1, ζ2`` (1/time),
    the rows of :func:`lsbench.control._compiled.run_reduced`."""
    size = len(equilibria)
    if not size or size != len(laws):
        raise InputError("equilibria and laws must be non-empty and of equal length",
                         argument="laws", value=len(laws))
    d = _law_coefficients(laws)
    ab = np.array([plant_coefficients(eq) for eq in equilibria]).T
    zeta = np.array([[eq.zeta1, eq.zeta2] for eq in equilibria]).T
    return np.ascontiguousarray(np.concatenate([d, ab, zeta]).T)


def _starts(eta0s: ArrayLike, size: int) -> FloatArray:
    y = np.array(eta0s, dtype=np.float64)
    if y.shape != (size, 2) or not np.isfinite(y).all():
        raise InputError(f"eta0s must be finite of shape ({size}, 2), got {y.shape}",
                         argument="eta0s", value=y.shape)
    return np.ascontiguousarray(y)


def _check_step(step: float) -> float:
    if not (np.isfinite(step) and step > 0):
        raise InputError(f"step must be a finite number > 0, got {step}", argument="step",
                         value=step)
    return float(step)


def _kernels() -> Any:
    """:mod:`lsbench.control._compiled` or None (``LSBENCH_NO_JIT``, no numba)."""
    from lsbench.control.pde import compiled_kernels

    return compiled_kernels()


def _rk4_numpy(coef: FloatArray, saturate: bool, h: float, y: FloatArray) -> FloatArray:
    """One RK4 step of every row of ``y`` (B, 2): the numpy oracle of the kernels' step,
    in their order of operations."""
    d0, d1, d2, a, b, z1, z2 = coef.T

    def rate(state: FloatArray) -> FloatArray:
        p, q = np.exp(-state[:, 0]), np.exp(state[:, 1])
        u = d0 - d1 * p + d2 * q
        if saturate:
            u = np.maximum(u, 0.0)
        return np.stack([z1 - b * q - u, z2 - a * p - u], axis=1)

    k1 = rate(y)
    k2 = rate(y + 0.5 * h * k1)
    k3 = rate(y + 0.5 * h * k2)
    k4 = rate(y + h * k3)
    return np.asarray(y + (h / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4))


def _escaped_numpy(y: FloatArray, blowup: float) -> NDArray[np.bool_]:
    return np.asarray(~(np.isfinite(y).all(axis=1) & (np.abs(y).max(axis=1) <= blowup)))


def _settle_numpy(eta0: FloatArray, coef: FloatArray, h: float, first: IntArray,
                  last: IntArray, tol: float, saturate: bool, blowup: float
                  ) -> tuple[IntArray, IntArray]:
    """The oracle of :func:`lsbench.control._compiled.reduced_settle`, all cases in
    lockstep until the last one is settled."""
    size = eta0.shape[0]
    steps, code = last.copy(), np.full(size, 2, dtype=np.int64)
    above = np.full(size, -1, dtype=np.int64)
    running = np.ones(size, dtype=bool)
    y = eta0.copy()
    a, b = coef[:, 3], coef[:, 4]
    with np.errstate(all="ignore"):
        for s in range(int(last.max()) + 1):
            if s:
                y = _rk4_numpy(coef, saturate, h, y)
                bad = running & _escaped_numpy(y, blowup)
                steps[bad], code[bad] = first[bad], 1
                running &= ~bad
                y[~running] = 0.0  # parked at the equilibrium: the batch stays finite
            r = np.hypot(a * -np.expm1(-y[:, 0]), b * np.expm1(y[:, 1]))
            above[running & (r > tol)] = s
            done = running & (s >= first) & (above < s - s // 5 - 1)
            steps[done], code[done] = s, 0
            running &= ~done & (s < last)
            if not running.any():
                break
    return steps, code


def _run_numpy(eta0: FloatArray, coef: FloatArray, h: float, offsets: IntArray,
               saturate: bool, blowup: float) -> tuple[FloatArray, IntArray, IntArray]:
    """The oracle of :func:`lsbench.control._compiled.run_reduced`, all cases in lockstep."""
    size = eta0.shape[0]
    count = np.diff(offsets)
    eta_log = np.empty((int(offsets[-1]), 2))
    eta_log[offsets[:-1]] = eta0
    end, code = count - 1, np.zeros(size, dtype=np.int64)
    running = count > 1
    y = eta0.copy()
    with np.errstate(all="ignore"):
        for s in range(1, int(count.max())):
            y = _rk4_numpy(coef, saturate, h, y)
            bad = running & _escaped_numpy(y, blowup)
            end[bad], code[bad] = s - 1, 1
            running &= ~bad
            y[~running] = 0.0
            eta_log[offsets[:-1][running] + s] = y[running]
            running &= s < count - 1
            if not running.any():
                break
    return eta_log, end, code


def settle_steps(
    equilibria: Sequence[Equilibrium],
    laws: Sequence[ReducedLaw],
    eta0s: ArrayLike,
    first: ArrayLike,
    last: ArrayLike,
    tol: float,
    *,
    step: float = DEFAULT_STEP,
    actuation: Actuation = "raw",
    blowup: float = 30.0,
) -> tuple[IntArray, NDArray[np.bool_]]:
    """How long each loop must run to be read at steady state: per case the first number
    of RK4 steps ``s`` in ``[first, last]`` (B,) at which the tail ``max r(η)`` over the
    last fifth of ``[0, s step]`` is ``<= tol`` (1/time), and whether it reached that by
    ``last`` (False: it did not, and ``s = last``; or it blew up, and ``s = first``).

    The same RK4 steps as :func:`simulate_reduced_steps`, with nothing stored: the stop
    needs only the last sample above ``tol``. ``eta0s`` (B, 2); the tail window reaches one
    sample further back than :func:`lsbench.control.metrics.score`'s, so the tail a run of
    ``s`` steps scores is ``<= tol`` too.
    """
    coef = _coefficients(equilibria, laws)
    y = _starts(eta0s, len(equilibria))
    h = _check_step(step)
    lo = np.ascontiguousarray(np.broadcast_to(np.asarray(first, dtype=np.int64), (y.shape[0],)))
    hi = np.ascontiguousarray(np.broadcast_to(np.asarray(last, dtype=np.int64), (y.shape[0],)))
    if (lo < 1).any() or (hi < lo).any():
        raise InputError("need 1 <= first <= last for every case", argument="first",
                         value=int(lo.min()))
    if not tol > 0:
        raise InputError(f"tol must be > 0, got {tol}", argument="tol", value=tol)
    saturate = actuation == "saturated"
    kernels = _kernels()
    if kernels is None:
        steps, code = _settle_numpy(y, coef, h, lo, hi, float(tol), saturate, blowup)
    else:
        steps, code = np.empty_like(lo), np.empty_like(lo)
        kernels.reduced_settle(y, coef, h, lo, hi, float(tol), saturate, float(blowup),
                               steps, code)
    return steps, np.asarray(code == 0)


def simulate_reduced_steps(
    equilibria: Sequence[Equilibrium],
    laws: Sequence[ReducedLaw],
    eta0s: ArrayLike,
    steps: ArrayLike,
    *,
    step: float = DEFAULT_STEP,
    actuation: Actuation = "raw",
    blowup: float = 30.0,
) -> list[Trajectory]:
    """B corrected η-ODEs (eq. ``eq-eta-sys``) under their laws ``û(η)``, case i for
    ``steps[i]`` classical RK4 steps of ``step`` (time), sampled at every step: its
    trajectory's horizon is ``steps[i] step``. ``eta0s`` (B, 2).

    Compiled (:func:`lsbench.control._compiled.run_reduced`, one case at a time) unless
    ``LSBENCH_NO_JIT`` is set, else numpy across the batch; the two agree to rounding. A
    case whose ``|η_i|`` exceeds ``blowup`` or stops being finite ends there with a
    ``failure`` reason; the others run on.
    """
    coef = _coefficients(equilibria, laws)
    y = _starts(eta0s, len(equilibria))
    h = _check_step(step)
    count = np.broadcast_to(np.asarray(steps, dtype=np.int64), (y.shape[0],)) + 1
    if (count < 2).any():
        raise InputError("every case needs at least one step", argument="steps",
                         value=int(count.min()) - 1)
    offsets = np.ascontiguousarray(np.concatenate([[0], np.cumsum(count)]), dtype=np.int64)
    saturate = actuation == "saturated"
    kernels = _kernels()
    if kernels is None:
        eta_log, end, code = _run_numpy(y, coef, h, offsets, saturate, blowup)
    else:
        eta_log = np.empty((int(offsets[-1]), 2))
        end, code = np.empty(y.shape[0], dtype=np.int64), np.empty(y.shape[0], dtype=np.int64)
        kernels.run_reduced(y, coef, h, offsets, saturate, float(blowup), eta_log, end, code)
    d0, d1, d2 = coef[:, 0], coef[:, 1], coef[:, 2]
    out = []
    for j in range(y.shape[0]):
        horizon = float((count[j] - 1) * h)
        t = np.linspace(0.0, horizon, int(count[j]))
        stop = int(end[j]) + 1
        e = eta_log[offsets[j]:offsets[j] + stop].copy()
        u = np.asarray(d0[j] - d1[j] * np.exp(-e[:, 0]) + d2[j] * np.exp(e[:, 1]))
        failure = None if code[j] == 0 else (
            f"reduced plant blew up: |eta| reached {blowup:g} by t = {t[stop]:.6g}")
        out.append(Trajectory(model="reduced", actuation=actuation, horizon=horizon,
                              t=t[:stop].copy(), u=u, eta=e, failure=failure))
    return out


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
    classical fixed-step RK4 (:func:`simulate_reduced_steps`) over one horizon.

    ``eta0s`` has shape (B, 2). The state is recorded at ``samples`` uniform times on
    ``[0, horizon]`` (the grid of :func:`simulate_reduced`), with ``substeps`` RK4 steps
    between samples (step ``horizon / ((samples - 1) substeps)``; the default 0.01 on
    the default horizon agrees with the LSODA path to about 1e-10 in η, see the tests).
    A case whose ``|η_i|`` exceeds ``blowup`` or stops being finite ends there with a
    ``failure`` reason, as in :func:`simulate_reduced`; the others run on.
    """
    if not (np.isfinite(horizon) and horizon > 0):
        raise InputError(f"horizon must be a finite number > 0, got {horizon}",
                         argument="horizon", value=horizon)
    if samples < 2 or substeps < 1:
        raise InputError(f"samples must be at least 2 and substeps at least 1, got "
                         f"{samples}, {substeps}", argument="samples", value=samples)
    fine = simulate_reduced_steps(equilibria, laws, eta0s, (samples - 1) * substeps,
                                  step=horizon / ((samples - 1) * substeps),
                                  actuation=actuation, blowup=blowup)
    t = np.linspace(0.0, horizon, samples)
    out = []
    for traj in fine:
        keep = slice(0, traj.t.size, substeps)
        stop = (traj.t.size - 1) // substeps + 1 if traj.failure else samples
        failure = None if traj.failure is None else (
            f"reduced plant blew up: |eta| reached {blowup:g} by "
            f"t = {t[min(stop, samples - 1)]:.6g}")
        out.append(Trajectory(model="reduced", actuation=actuation, horizon=float(horizon),
                              t=t[:stop].copy(), u=traj.u[keep][:stop].copy(),
                              eta=traj.eta[keep][:stop].copy(), failure=failure))
    return out
