"""Run closed loops end to end and score them, recording every failure instead of raising.

:func:`run_closed_loop` runs one (plant, setpoint, ζ̂, initial condition, model) case;
:func:`compare_with_exact` runs a list of cases with an approximator's ζ̂ and with the
exact ζ and returns one :class:`~lsbench.control.metrics.Comparison` per case. An
infeasible setpoint, a NaN/infinite ζ̂, a ζ̂ that makes κ̂ or γ̂ ≤ 0, an approximator that
raises, and a plant that blows up are each a failed case with its reason.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike, NDArray

from lsbench.control.controller import (
    DEFAULT_BETA,
    DEFAULT_EPSILON,
    ControlLaw,
    approximate_controller,
)
from lsbench.control.equilibrium import Equilibrium
from lsbench.control.metrics import (
    DEFAULT_TOL,
    ClosedLoopMetrics,
    Comparison,
    failed_metrics,
    score,
)
from lsbench.control.pde import simulate_pde_batch
from lsbench.control.plant import Plant
from lsbench.control.reduced import simulate_reduced
from lsbench.control.scenarios import initial_condition
from lsbench.control.stability import stability_constants
from lsbench.control.trajectory import Actuation, Trajectory
from lsbench.errors import InputError, LsbenchError

__all__ = [
    "ClosedLoopCase",
    "ClosedLoopRun",
    "ZetaHatFn",
    "compare_with_exact",
    "eta_of_state",
    "run_closed_loop",
]

FloatArray = NDArray[np.float64]
# (k (M, n), mu (M, n), a (n,)) -> zeta_hat (M,): any approximator's ``predict``.
ZetaHatFn = Callable[[FloatArray, FloatArray, FloatArray], ArrayLike]


@dataclass(frozen=True, eq=False)
class ClosedLoopCase:
    """One scenario: a plant, the setpoint ``x1*(0)`` and an initial condition name
    (:data:`~lsbench.control.scenarios.IC_NAMES` or an .npz path; ``eta0`` for
    ``"manifold"`` and for the reduced model)."""

    name: str
    plant: Plant
    x1star0: float
    ic: str = "figure5"
    eta0: tuple[float, float] | None = None


@dataclass(frozen=True, eq=False)
class ClosedLoopRun:
    """A run's trajectory (``None`` when it could not start) and its scores."""

    metrics: ClosedLoopMetrics
    trajectory: Trajectory | None = None
    equilibrium: Equilibrium | None = field(default=None, repr=False)
    law: ControlLaw | None = field(default=None, repr=False)


def eta_of_state(x: FloatArray, eq: Equilibrium, plant: Plant) -> FloatArray:
    """``η_i = ln(⟨π_{0,i}, x_i⟩ / (x_i*(0) κ_i))`` with the exact π0, κ; x (..., 2, n)."""
    w = plant.grid.weights
    p1 = (x[..., 0, :] * eq.pi01) @ w
    p2 = (x[..., 1, :] * eq.pi02) @ w
    return np.stack([np.log(p1 / (eq.x1star0 * eq.kappa1)),
                     np.log(p2 / (eq.x2star0 * eq.kappa2))], axis=-1)


def _zeta_hat_or_reason(
    fn: ZetaHatFn | None, plant: Plant, eq: Equilibrium
) -> tuple[FloatArray | None, str | None]:
    if fn is None:
        return np.array([eq.zeta1, eq.zeta2]), None
    try:
        values = np.asarray(fn(np.array(plant.k), np.array(plant.mu), plant.a),
                            dtype=np.float64).reshape(-1)
    except Exception as exc:  # an approximator is outside code: record, never crash
        return None, f"approximator failed: {type(exc).__name__}: {exc}"
    if values.shape != (2,):
        return None, f"approximator returned shape {values.shape} for 2 profiles"
    return values, None


def run_closed_loop(
    case: ClosedLoopCase,
    zeta_hat: ArrayLike | None = None,
    *,
    model: str = "pde",
    horizon: float = 25.0,
    beta: float = DEFAULT_BETA,
    epsilon: float = DEFAULT_EPSILON,
    actuation: Actuation = "raw",
    label: str = "exact",
    tol: float = DEFAULT_TOL,
    c_star: float | None = None,
) -> ClosedLoopRun:
    """Run and score one case with ``ζ̂`` (default: the exact ζ); ``model`` is ``"pde"`` or
    ``"reduced"``. Never raises :class:`~lsbench.errors.LsbenchError`: the failure is
    the record's ``failure``."""
    return _run_many(case, [None if zeta_hat is None else np.asarray(zeta_hat, float)],
                     [label], model=model, horizon=horizon, beta=beta, epsilon=epsilon,
                     actuation=actuation, tol=tol, c_star=c_star)[0]


def _run_many(
    case: ClosedLoopCase, zeta_hats: Sequence[FloatArray | None], labels: Sequence[str], *,
    model: str, horizon: float, beta: float, epsilon: float, actuation: Actuation,
    tol: float, c_star: float | None, reasons: Sequence[str | None] | None = None,
) -> list[ClosedLoopRun]:
    """Several ζ̂ on one case; the PDE runs them as one batch."""
    if model not in ("pde", "reduced"):
        raise InputError(f"model must be 'pde' or 'reduced', got {model!r} (the adaptive "
                         "loop is lsbench.control.simulate_adaptive)", argument="model",
                         value=model)
    def failed(label: str, reason: str) -> ClosedLoopRun:
        return ClosedLoopRun(failed_metrics(label, model, actuation, case.ic, reason, tol))

    try:
        eq = case.plant.steady_state(case.x1star0)
        constants = stability_constants(eq, beta, epsilon)
        x0 = initial_condition(case.ic, eq, case.plant.grid, eta0=case.eta0)
    except LsbenchError as exc:
        return [failed(label, str(exc)) for label in labels]
    results: list[ClosedLoopRun | None] = [None] * len(labels)
    ready: list[tuple[int, ControlLaw, FloatArray]] = []
    for i, (z, label) in enumerate(zip(zeta_hats, labels, strict=True)):
        if reasons is not None and reasons[i] is not None:
            results[i] = failed(label, str(reasons[i]))
            continue
        z_ = np.array([eq.zeta1, eq.zeta2]) if z is None else z
        try:
            law = approximate_controller(case.plant, case.x1star0, z_, beta=beta,
                                         epsilon=epsilon)
        except LsbenchError as exc:
            results[i] = failed(label, str(exc))
            continue
        ready.append((i, law, z_))
    trajectories: list[Trajectory] = []
    try:
        if model == "pde" and ready:
            trajectories = simulate_pde_batch(
                [case.plant] * len(ready), [eq] * len(ready), [law for _, law, _ in ready],
                [x0] * len(ready), horizon, actuation=actuation)
        elif ready:
            eta0 = (np.asarray(case.eta0, float) if case.eta0 is not None
                    else eta_of_state(x0, eq, case.plant))
            trajectories = [simulate_reduced(eq, law.reduced(eq), eta0, horizon,
                                             actuation=actuation) for _, law, _ in ready]
    except LsbenchError as exc:
        for i, _, _ in ready:
            results[i] = failed(labels[i], str(exc))
        ready = []
    for (i, law, z_), traj in zip(ready, trajectories, strict=True):
        metrics = score(traj, eq, constants, label=labels[i], ic=case.ic,
                        zeta_hat=(float(z_[0]), float(z_[1])), grid=case.plant.grid,
                        tol=tol, c_star=c_star)
        results[i] = ClosedLoopRun(metrics, traj, eq, law)
    return [r for r in results if r is not None]


def compare_with_exact(
    cases: Sequence[ClosedLoopCase],
    zeta_hat_fn: ZetaHatFn,
    *,
    label: str,
    model: str = "pde",
    horizon: float = 25.0,
    beta: float = DEFAULT_BETA,
    epsilon: float = DEFAULT_EPSILON,
    actuation: Actuation = "raw",
    tol: float = DEFAULT_TOL,
) -> list[Comparison]:
    """Score ``zeta_hat_fn`` (e.g. an approximator's ``predict``) against the exact-ζ
    controller on every case; a failing case is recorded, the others run on."""
    out = []
    for case in cases:
        try:
            eq = case.plant.steady_state(case.x1star0)
        except LsbenchError as exc:
            reason = str(exc)
            out.append(Comparison(
                failed_metrics(label, model, actuation, case.ic, reason, tol),
                failed_metrics("exact", model, actuation, case.ic, reason, tol)))
            continue
        z, why = _zeta_hat_or_reason(zeta_hat_fn, case.plant, eq)
        approx, exact = _run_many(
            case, [z, None], [label, "exact"], model=model, horizon=horizon, beta=beta,
            epsilon=epsilon, actuation=actuation, tol=tol, c_star=None,
            reasons=[why, None])
        out.append(Comparison(approx.metrics, exact.metrics))
    return out
