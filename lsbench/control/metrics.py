"""Practical-stability scores of one closed loop (Theorem ``thm-spas``), and their comparison
with the exact-ζ controller on the same case.

Pass rule
---------
A run *passes* (practical stability with admissible control) iff

1. it reached the horizon (no infeasible setpoint, unusable ζ̂ or blow-up);
2. positivity: with ``actuation="raw"`` the commanded dilution never drops below
   ``-u_tol`` (default 0). With ``actuation="saturated"`` the plant never receives a
   negative input, so this clause is void, but the violations are still counted;
3. the ultimate bound ``max r(η(t))`` over the last fifth of the horizon is ``<= tol``.

Staying in ``Ω_c`` with ``c = V1(η(0))`` is reported but not required: the theorem
proves invariance only for ``c < c*_δ``, and the PDE's transient may leave a level set
the reduced model would keep.

The theorem's own check
-----------------------
Given the bounds of Theorem ``thm-spas`` for the case (``bounds``: ``β_c`` and ``μ_c(δ)``
of its proof at ``c = V1(η(0))``, for a start the theorem covers, ``c < c*_δ`` of eq.
``eq:cdelta-star``), :func:`score` also checks what the theorem promises along the
trajectory: ``theorem_held`` iff the commanded û ≥ 0 at every sample and
``r(η(t)) <= β_c(r(η(0)), t) + μ_c(δ)`` at every sample (up to a relative 1e-9 and an
absolute 1e-12 for the rounding of r); ``stays_in_omega_c`` is the invariance of
``Ω_c``, reported apart.

Whether that check could fail: on ``Ω_c`` one has ``r <= R(c) = max_{Ω_c} r`` already,
so a bound ``β_c + μ_c >= R(c)`` at every sample can only be broken by leaving ``Ω_c``,
which ``stays_in_omega_c`` reports. ``theorem_informative`` iff the bound drops below
``R(c)`` at some sample of the run (at the last one: ``β_c`` decreases in t), which
needs ``μ_c(δ) < R(c)`` as well; ``bound_min`` is that least bound (at the run's end).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import Any, Protocol

import numpy as np
from numpy.typing import ArrayLike, NDArray

from lsbench.control.equilibrium import Equilibrium
from lsbench.control.stability import StabilityConstants, lyapunov_v1, r_eta
from lsbench.control.trajectory import Trajectory
from lsbench.grid import AgeGrid

__all__ = ["DEFAULT_TOL", "ClosedLoopMetrics", "Comparison", "StateBound", "failed_metrics",
           "score"]

DEFAULT_TOL = 1e-2
# Relative slack on "η stays in Ω_c": V1 is recomputed from sampled η.
_OMEGA_RTOL = 1e-9
# Slack on "r(η(t)) <= β_c(r(η(0)), t) + μ_c": r and the bound are each rounded.
_BOUND_RTOL = 1e-9
_BOUND_ATOL = 1e-12


class StateBound(Protocol):
    """The bound of Theorem ``thm-spas`` on a case (``TheoremBounds`` of
    :mod:`lsbench.control.certificate`): ``bound(r0, t)`` (1/time) for times ``t`` (T,)."""

    def bound(self, r0: ArrayLike, t: ArrayLike) -> NDArray[np.float64]: ...


@dataclass(frozen=True)
class ClosedLoopMetrics:
    """Scores of one (approximator, plant, initial condition, model) run.

    Units: u, r and tolerances in 1/time; times in time units; ``e1``, ``e2`` = ζ - ζ̂.
    Fields are ``None`` where the run failed before they could be measured.

    ``min_u``: min over the samples of the commanded û. ``u_violations``: number of samples
    with û < 0; ``negative_time``: time spent with û < 0; ``first_violation``: the first
    time û < 0 (None: never). ``omega_c``: the level
    ``c = V1(η(0))``; ``stays_in_omega_c``: ``max_t V1(η(t)) <= c``. ``in_theorem_region``:
    ``c < c*_δ`` (given ``c_star``). ``ultimate_bound``: max r(η) over the last fifth of the
    horizon. ``settling_time``: first t after which r(η) <= ``tol`` for good (None: never).
    ``final_rel_l2``: PDE only, ``‖x_i(T) - x_i*‖ / ‖x_i*‖`` (L2 in age) per species.
    ``ise``: ``∫ |η|² dt``; ``ise_x``: PDE only, ``∫ Σ_i (‖x_i - x_i*‖ / ‖x_i*‖)² dt``
    over the snapshots. ``passed``: the module's pass rule. ``r0``: ``r(η(0))``.
    ``theorem_held``: the theorem's promise held along the run (the module's check;
    None: no bound given); ``bound_excess``: ``max_t r(η(t)) - bound(r(η(0)), t)``
    (negative when the bound held with room). ``theorem_region``: ``R(c)``, the largest
    r on ``Ω_c`` (from the bound; None: none given); ``mu_c``: the bound's ``μ_c(δ)``;
    ``bound_min``: the least ``β_c(r(η(0)), t) + μ_c`` over the samples (1/time);
    ``theorem_informative``: ``bound_min < theorem_region``, the check could fail
    without η leaving ``Ω_c`` (module doc).
    """

    label: str
    model: str
    actuation: str
    ic: str
    completed: bool
    failure: str | None
    passed: bool
    tol: float
    e1: float | None = None
    e2: float | None = None
    min_u: float | None = None
    u_violations: int | None = None
    negative_time: float | None = None
    first_violation: float | None = None
    omega_c: float | None = None
    stays_in_omega_c: bool | None = None
    in_theorem_region: bool | None = None
    ultimate_bound: float | None = None
    settling_time: float | None = None
    final_rel_l2: tuple[float, float] | None = None
    ise: float | None = None
    ise_x: float | None = None
    final_u: float | None = None
    r0: float | None = None
    theorem_held: bool | None = None
    bound_excess: float | None = None
    theorem_region: float | None = None
    mu_c: float | None = None
    bound_min: float | None = None
    theorem_informative: bool | None = None

    def to_dict(self) -> dict[str, Any]:
        """A JSON-ready dict (tuples become lists, non-finite floats ``None``)."""
        out = asdict(self)
        for key, value in out.items():
            if isinstance(value, tuple):
                out[key] = [float(v) for v in value]
            elif isinstance(value, float) and not np.isfinite(value):
                out[key] = None
        return out


def failed_metrics(label: str, model: str, actuation: str, ic: str, reason: str,
                   tol: float = DEFAULT_TOL) -> ClosedLoopMetrics:
    """The record of a case that could not be run at all (infeasible, bad ζ̂, ...)."""
    return ClosedLoopMetrics(label=label, model=model, actuation=actuation, ic=ic,
                             completed=False, failure=reason, passed=False, tol=tol)


def _trapezoid(y: np.ndarray, t: np.ndarray) -> float:
    return float(np.sum(0.5 * (y[1:] + y[:-1]) * np.diff(t))) if t.size > 1 else 0.0


def _settling_time(t: np.ndarray, r: np.ndarray, tol: float) -> float | None:
    above = np.flatnonzero(r > tol)
    if not above.size:
        return float(t[0])
    last = int(above[-1])
    return None if last == t.size - 1 else float(t[last + 1])


def _rel_l2(x: np.ndarray, target: np.ndarray, grid: AgeGrid) -> np.ndarray:
    return np.asarray(np.sqrt(grid.integrate((x - target) ** 2) / grid.integrate(target**2)))


def score(
    traj: Trajectory,
    eq: Equilibrium,
    constants: StabilityConstants,
    *,
    label: str,
    ic: str,
    zeta_hat: tuple[float, float] | None = None,
    grid: AgeGrid | None = None,
    tol: float = DEFAULT_TOL,
    u_tol: float = 0.0,
    c_star: float | None = None,
    bounds: StateBound | None = None,
) -> ClosedLoopMetrics:
    """Score a trajectory (see :class:`ClosedLoopMetrics` and the module's pass rule).

    ``grid`` is needed for the PDE's L2 distances; ``bounds``, the theorem's bound on
    this case, for ``theorem_held`` (the module's check).
    """
    t, u, eta = traj.t, traj.u, traj.eta
    r = r_eta(eta, constants)
    v1 = lyapunov_v1(eta, constants)
    c = float(v1[0])
    negative = u < 0
    dt = np.diff(t, append=t[-1])
    tail = t >= t[-1] - 0.2 * traj.horizon if traj.completed else np.zeros(t.size, bool)
    ultimate = float(r[tail].max()) if tail.any() else None
    final_rel = ise_x = None
    if traj.x1 is not None and traj.x2 is not None and traj.t_x is not None and grid is not None:
        target = np.stack([eq.x1star, eq.x2star])
        states = np.stack([traj.x1, traj.x2], axis=1)
        rel = _rel_l2(states, target, grid)
        final_rel = (float(rel[-1, 0]), float(rel[-1, 1]))
        ise_x = _trapezoid((rel**2).sum(axis=1), traj.t_x)
    errors = (None, None) if zeta_hat is None else (eq.zeta1 - zeta_hat[0],
                                                    eq.zeta2 - zeta_hat[1])
    min_u = float(u.min()) if u.size else None
    positive = traj.actuation == "saturated" or (min_u is not None and min_u >= -u_tol)
    passed = bool(traj.completed and positive and ultimate is not None and ultimate <= tol)
    held, excess, lowest = _theorem_check(t, u, r, bounds)
    region, mu_c = (_bound_attribute(bounds, name) for name in ("R", "mu_c"))
    informative = None if region is None or lowest is None else bool(lowest < region)
    return ClosedLoopMetrics(
        label=label, model=traj.model, actuation=traj.actuation, ic=ic,
        completed=traj.completed, failure=traj.failure, passed=passed, tol=tol,
        e1=errors[0], e2=errors[1], min_u=min_u, u_violations=int(negative.sum()),
        negative_time=float(dt[negative].sum()),
        first_violation=float(t[negative][0]) if negative.any() else None, omega_c=c,
        stays_in_omega_c=bool(v1.max() <= c * (1 + _OMEGA_RTOL) + 1e-15),
        in_theorem_region=None if c_star is None else bool(c < c_star),
        ultimate_bound=ultimate,
        settling_time=_settling_time(t, r, tol) if traj.completed else None,
        final_rel_l2=final_rel, ise=_trapezoid((eta**2).sum(axis=1), t), ise_x=ise_x,
        final_u=float(u[-1]) if u.size else None,
        r0=float(r[0]) if r.size else None, theorem_held=held, bound_excess=excess,
        theorem_region=region, mu_c=mu_c, bound_min=lowest,
        theorem_informative=informative,
    )


def _bound_attribute(bounds: StateBound | None, name: str) -> float | None:
    """``bounds.<name>`` as a finite float (``TheoremBounds.R``, ``.mu_c``), else None: a
    bound that gives only ``bound()`` cannot say how informative it is."""
    value = getattr(bounds, name, None)
    if value is None:
        return None
    number = float(value)
    return number if np.isfinite(number) else None


def _theorem_check(t: np.ndarray, u: np.ndarray, r: np.ndarray, bounds: StateBound | None
                   ) -> tuple[bool | None, float | None, float | None]:
    """``(theorem_held, bound_excess, bound_min)`` of the module's check; all None without
    bounds or samples."""
    if bounds is None or not r.size:
        return None, None, None
    limit = np.asarray(bounds.bound(float(r[0]), t), dtype=np.float64)
    within = bool(np.all(r <= limit * (1 + _BOUND_RTOL) + _BOUND_ATOL))
    return (bool(within and np.all(u >= 0)), float(np.max(r - limit)),
            float(np.min(limit)))


@dataclass(frozen=True)
class Comparison:
    """An approximator's scores beside the exact-ζ controller's on the same case."""

    approx: ClosedLoopMetrics
    exact: ClosedLoopMetrics

    def to_dict(self) -> dict[str, Any]:
        a, e = self.approx, self.exact
        ratio = None
        if a.ultimate_bound is not None and e.ultimate_bound:
            ratio = a.ultimate_bound / e.ultimate_bound
        return {
            "approx": a.to_dict(), "exact": e.to_dict(),
            "ultimate_bound_ratio": ratio,
            "min_u_difference": (None if a.min_u is None or e.min_u is None
                                 else a.min_u - e.min_u),
            "ise_difference": None if a.ise is None or e.ise is None else a.ise - e.ise,
        }
