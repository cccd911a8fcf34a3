"""Run closed loops end to end and score them, recording every failure instead of raising.

:func:`run_closed_loop` runs one (plant, setpoint, ζ̂, initial condition, model) case;
:func:`run_cases` runs many cases, one ζ̂ each, as one batch (the PDE by
characteristics, :func:`~lsbench.control.pde.simulate_pde_batch`; the reduced model by
fixed-step RK4, :func:`~lsbench.control.reduced.simulate_reduced_steps`, over one horizon
or one per case); :func:`settle_horizons` finds how long each case must run for its tail
to be read at steady state; :func:`compare_with_exact` runs a list of cases with an
approximator's ζ̂ (one batched ``predict`` call for all of them) and with the exact ζ and
returns one :class:`~lsbench.control.metrics.Comparison` per case. An
infeasible setpoint, a NaN/infinite ζ̂, a ζ̂ that makes κ̂ or γ̂ ≤ 0, an approximator that
raises, and a plant that blows up are each a failed case with its reason.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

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
    StateBound,
    failed_metrics,
    score,
)
from lsbench.control.pde import simulate_pde_batch
from lsbench.control.plant import Plant
from lsbench.control.reduced import (
    DEFAULT_STEP,
    settle_steps,
    simulate_reduced,
    simulate_reduced_batch,
    simulate_reduced_steps,
)
from lsbench.control.scenarios import initial_condition
from lsbench.control.stability import StabilityConstants, stability_constants
from lsbench.control.trajectory import Actuation, Trajectory
from lsbench.errors import InputError, LsbenchError

__all__ = [
    "ClosedLoopCase",
    "ClosedLoopRun",
    "ZetaHatFn",
    "compare_with_exact",
    "eta_of_state",
    "predict_cases",
    "run_cases",
    "run_closed_loop",
    "settle_horizons",
]

FloatArray = NDArray[np.float64]
# (k (M, n), mu (M, n), a (n,)) -> zeta_hat (M,): any approximator's ``predict``.
ZetaHatFn = Callable[[FloatArray, FloatArray, FloatArray], ArrayLike]


@dataclass(frozen=True, eq=False)
class ClosedLoopCase:
    """One scenario: a plant, the setpoint ``x1*(0)`` and an initial condition name
    (:data:`~lsbench.control.scenarios.IC_NAMES` or an .npz path; ``eta0`` for
    ``"manifold"`` and ``"random"`` and for the reduced model, ``shape`` for
    ``"random"``)."""

    name: str
    plant: Plant
    x1star0: float
    ic: str = "figure5"
    eta0: tuple[float, float] | None = None
    shape: tuple[float, float, float, float] | None = None

    def initial_state(self, eq: Equilibrium) -> FloatArray:
        """The case's PDE start (2, n) at equilibrium ``eq``."""
        return initial_condition(self.ic, eq, self.plant.grid, eta0=self.eta0,
                                 shape=self.shape)

    def reduced_start(self, eq: Equilibrium) -> FloatArray:
        """``η(0)`` (2,): the given ``eta0`` on the manifold, else η of the PDE start."""
        if self.eta0 is not None and self.ic != "random":
            return np.asarray(self.eta0, dtype=np.float64)
        return eta_of_state(self.initial_state(eq), eq, self.plant)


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
    """Run and score one case with ``ζ̂`` (2,) (default: the exact ζ); ``model`` is
    ``"pde"`` or ``"reduced"``. Never raises :class:`~lsbench.errors.LsbenchError`: the
    failure is the record's ``failure``."""
    given = None if zeta_hat is None else np.asarray(zeta_hat, float)
    if model not in ("pde", "reduced"):
        raise InputError(f"model must be 'pde' or 'reduced', got {model!r} (the adaptive "
                         "loop is lsbench.control.simulate_adaptive)", argument="model",
                         value=model)
    try:
        eq = case.plant.steady_state(case.x1star0)
        constants = stability_constants(eq, beta, epsilon)
        x0 = case.initial_state(eq)
        z = np.array([eq.zeta1, eq.zeta2]) if given is None else given
        law = approximate_controller(case.plant, case.x1star0, z, beta=beta, epsilon=epsilon)
        if model == "pde":
            traj = simulate_pde_batch([case.plant], [eq], [law], [x0], horizon,
                                      actuation=actuation)[0]
        else:
            traj = simulate_reduced(eq, law.reduced(eq), case.reduced_start(eq), horizon,
                                    actuation=actuation)
    except LsbenchError as exc:
        return ClosedLoopRun(failed_metrics(label, model, actuation, case.ic, str(exc), tol))
    metrics = score(traj, eq, constants, label=label, ic=case.ic,
                    zeta_hat=(float(z[0]), float(z[1])), grid=case.plant.grid, tol=tol,
                    c_star=c_star)
    return ClosedLoopRun(metrics, traj, eq, law)


@dataclass
class _Ready:
    """A case whose setpoint, start and law could be built."""

    index: int
    case: ClosedLoopCase
    eq: Equilibrium
    constants: StabilityConstants
    law: ControlLaw
    zeta_hat: FloatArray


_Prepared = tuple[Equilibrium, StabilityConstants, ControlLaw, FloatArray]
# The (plant, setpoint, ζ̂) -> law cache of _prepare_case: the cases of one plant share
# their setpoint and ζ̂, and a cell runs them on the reduced model, then on the PDE, so
# a law (three operator evaluations) is built once per plant instead of per case and run.
# Keyed by the plant's id, the entry holding the plant so that the id stays its own.
_PREPARED: dict[tuple[int, float, bytes, float, float], tuple[Plant, _Prepared]] = {}
_EQUILIBRIA: dict[tuple[int, float], tuple[Plant, Equilibrium]] = {}
_PREPARED_MAX = 512


def _remember(cache: dict[Any, Any], key: Any, value: Any) -> None:
    if len(cache) >= _PREPARED_MAX:
        cache.pop(next(iter(cache)))
    cache[key] = value


def _equilibrium(case: ClosedLoopCase) -> Equilibrium:
    """``case.plant.steady_state(case.x1star0)``, once per plant and setpoint."""
    key = (id(case.plant), float(case.x1star0))
    hit = _EQUILIBRIA.get(key)
    if hit is not None and hit[0] is case.plant:
        return hit[1]
    eq = case.plant.steady_state(case.x1star0)
    _remember(_EQUILIBRIA, key, (case.plant, eq))
    return eq


def _prepare_case(case: ClosedLoopCase, zeta_hat: FloatArray | None, beta: float,
                  epsilon: float) -> _Prepared:
    """The case's equilibrium, stability constants, law at ``ζ̂`` (None: the exact ζ) and
    that ζ̂ (2,), shared by every case of the same plant, setpoint and ζ̂."""
    z_key = b"" if zeta_hat is None else np.asarray(zeta_hat, dtype=np.float64).tobytes()
    key = (id(case.plant), float(case.x1star0), z_key, float(beta), float(epsilon))
    hit = _PREPARED.get(key)
    if hit is not None and hit[0] is case.plant:
        return hit[1]
    eq = _equilibrium(case)
    constants = stability_constants(eq, beta, epsilon)
    z = np.array([eq.zeta1, eq.zeta2]) if zeta_hat is None else zeta_hat
    law = approximate_controller(case.plant, case.x1star0, z, beta=beta, epsilon=epsilon)
    _remember(_PREPARED, key, (case.plant, (eq, constants, law, z)))
    return eq, constants, law, z


def _steps(horizons: FloatArray) -> NDArray[np.int64]:
    """Whole RK4 steps of :data:`~lsbench.control.reduced.DEFAULT_STEP` in each horizon."""
    return np.maximum(1, np.round(horizons / DEFAULT_STEP)).astype(np.int64)


def _simulate(model: str, group: Sequence[_Ready], horizon: float, actuation: Actuation,
              snapshots: int, horizons: FloatArray | None) -> list[Trajectory]:
    if model == "pde":
        return simulate_pde_batch([r.case.plant for r in group], [r.eq for r in group],
                                  [r.law for r in group],
                                  [r.case.initial_state(r.eq) for r in group], horizon,
                                  actuation=actuation, snapshots=snapshots)
    eta0 = np.stack([r.case.reduced_start(r.eq) for r in group])
    laws = [r.law.reduced(r.eq) for r in group]
    if horizons is None:
        return simulate_reduced_batch([r.eq for r in group], laws, eta0, horizon,
                                      actuation=actuation)
    return simulate_reduced_steps([r.eq for r in group], laws, eta0,
                                  _steps(horizons[[r.index for r in group]]),
                                  actuation=actuation)


def run_cases(
    cases: Sequence[ClosedLoopCase],
    zeta_hats: Sequence[FloatArray | None],
    *,
    label: str,
    model: str = "pde",
    horizon: float = 25.0,
    beta: float = DEFAULT_BETA,
    epsilon: float = DEFAULT_EPSILON,
    actuation: Actuation = "raw",
    tol: float = DEFAULT_TOL,
    reasons: Sequence[str | None] | None = None,
    batch: int = 256,
    snapshots: int = 26,
    bounds: Sequence[StateBound | None] | None = None,
    horizons: ArrayLike | None = None,
) -> list[ClosedLoopMetrics]:
    """Score one ζ̂ (2,) per case (``None``: the exact ζ) on every case, simulated in
    batches of at most ``batch`` cases that share a grid; one
    :class:`~lsbench.control.metrics.ClosedLoopMetrics` per case, in order. A case
    that cannot start (``reasons[i]`` set, an infeasible setpoint, an unusable ζ̂) or
    that blows up is a failed record; the others are unaffected. ``snapshots`` PDE
    states are kept per case (for the final L2 distance and ``ise_x``). ``bounds[i]``:
    Theorem ``thm-spas``'s bound on case i, checked along its run (``theorem_held``,
    :func:`~lsbench.control.metrics.score`); None: not checked. ``horizons`` (reduced
    model only): case i's own horizon (time, rounded to whole steps of
    :data:`~lsbench.control.reduced.DEFAULT_STEP`), e.g. :func:`settle_horizons`'s; its
    tail is then read over the last fifth of that horizon."""
    if model not in ("pde", "reduced"):
        raise InputError(f"model must be 'pde' or 'reduced', got {model!r}",
                         argument="model", value=model)
    own = None if horizons is None else np.asarray(horizons, dtype=np.float64)
    if own is not None and (model != "reduced" or own.shape != (len(cases),)
                            or not (np.isfinite(own) & (own > 0)).all()):
        raise InputError("horizons must be one finite horizon > 0 per case, for the "
                         "reduced model", argument="horizons",
                         value=None if own is None else own.shape)
    out: list[ClosedLoopMetrics | None] = [None] * len(cases)
    groups: dict[tuple[int, float], list[_Ready]] = {}
    for i, (case, z) in enumerate(zip(cases, zeta_hats, strict=True)):
        given = reasons[i] if reasons is not None else None
        try:
            # An infeasible setpoint is the case's failure whatever the approximator did.
            _equilibrium(case)
            why = given
            if why is None:
                eq, constants, law, z_ = _prepare_case(case, z, beta, epsilon)
        except LsbenchError as exc:
            why = str(exc)
        if why is not None:
            out[i] = failed_metrics(label, model, actuation, case.ic, why, tol)
            continue
        grid = case.plant.grid
        groups.setdefault((grid.n, grid.A), []).append(
            _Ready(i, case, eq, constants, law, z_))
    for ready in groups.values():
        for start in range(0, len(ready), batch):
            part = ready[start:start + batch]
            try:
                trajectories = _simulate(model, part, horizon, actuation, snapshots, own)
            except LsbenchError as exc:
                for r in part:
                    out[r.index] = failed_metrics(label, model, actuation, r.case.ic,
                                                  str(exc), tol)
                continue
            for r, traj in zip(part, trajectories, strict=True):
                out[r.index] = score(traj, r.eq, r.constants, label=label, ic=r.case.ic,
                                     zeta_hat=(float(r.zeta_hat[0]), float(r.zeta_hat[1])),
                                     grid=r.case.plant.grid, tol=tol,
                                     bounds=None if bounds is None else bounds[r.index])
    return [m for m in out if m is not None]


def settle_horizons(
    cases: Sequence[ClosedLoopCase],
    zeta_hats: Sequence[FloatArray | None],
    tol: float,
    *,
    horizon: float = 25.0,
    max_horizon: float = 400.0,
    beta: float = DEFAULT_BETA,
    epsilon: float = DEFAULT_EPSILON,
    actuation: Actuation = "raw",
) -> tuple[FloatArray, NDArray[np.bool_]]:
    """Per case the horizon (time) at which its reduced loop is settled, and whether it
    settled: the shortest multiple of :data:`~lsbench.control.reduced.DEFAULT_STEP` in
    ``[horizon, max_horizon]`` whose tail, ``max r(η)`` over its last fifth (the tail
    :func:`~lsbench.control.metrics.score` reads), is ``<= tol`` (1/time). A case that
    has not settled by ``max_horizon`` gets ``max_horizon`` (False); one that cannot start
    or blows up gets ``horizon`` (False). ``zeta_hats[i]``: case i's ζ̂ (2,), None for the
    exact ζ. Runs the RK4 steps of :func:`run_cases` without storing them
    (:func:`~lsbench.control.reduced.settle_steps`)."""
    if not (np.isfinite(horizon) and 0 < horizon <= max_horizon and np.isfinite(max_horizon)):
        raise InputError(f"need 0 < horizon <= max_horizon, both finite, got {horizon} and "
                         f"{max_horizon}", argument="max_horizon", value=max_horizon)
    first, last = (int(v) for v in _steps(np.array([horizon, max_horizon])))
    out = np.full(len(cases), float(first * DEFAULT_STEP))
    settled = np.zeros(len(cases), dtype=bool)
    ready: list[tuple[int, Equilibrium, ControlLaw, ClosedLoopCase]] = []
    for i, (case, z) in enumerate(zip(cases, zeta_hats, strict=True)):
        try:
            eq, _, law, _ = _prepare_case(case, z, beta, epsilon)
            ready.append((i, eq, law, case))
        except LsbenchError:
            continue
    if not ready:
        return out, settled
    try:
        eta0 = np.stack([case.reduced_start(eq) for _, eq, _, case in ready])
        steps, ok = settle_steps([eq for _, eq, _, _ in ready],
                                 [law.reduced(eq) for _, eq, law, _ in ready], eta0, first,
                                 last, tol, actuation=actuation)
    except LsbenchError:
        return out, settled
    index = [i for i, _, _, _ in ready]
    out[index] = steps * DEFAULT_STEP
    settled[index] = ok
    return out, settled


def predict_cases(
    cases: Sequence[ClosedLoopCase], zeta_hat_fn: ZetaHatFn
) -> tuple[list[FloatArray | None], list[str | None]]:
    """ζ̂ (2,) of every case from one ``zeta_hat_fn`` call per grid (all cases' prey and
    predator profiles stacked), or the reason it is unusable."""
    values: list[FloatArray | None] = [None] * len(cases)
    reasons: list[str | None] = [None] * len(cases)
    by_grid: dict[tuple[int, float], list[int]] = {}
    for i, case in enumerate(cases):
        by_grid.setdefault((case.plant.grid.n, case.plant.grid.A), []).append(i)
    for index in by_grid.values():
        k = np.concatenate([cases[i].plant.k for i in index])
        mu = np.concatenate([cases[i].plant.mu for i in index])
        try:
            z = np.asarray(zeta_hat_fn(k, mu, cases[index[0]].plant.a),
                           dtype=np.float64).reshape(-1)
        except Exception as exc:  # an approximator is outside code: record, never crash
            for i in index:
                reasons[i] = f"approximator failed: {type(exc).__name__}: {exc}"
            continue
        if z.shape != (2 * len(index),):
            for i in index:
                reasons[i] = f"approximator returned shape {z.shape} for {2 * len(index)} profiles"
            continue
        for j, i in enumerate(index):
            values[i] = z[2 * j:2 * j + 2]
    return values, reasons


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
    exact: Sequence[ClosedLoopMetrics] | None = None,
) -> list[Comparison]:
    """Score ``zeta_hat_fn`` (e.g. an approximator's ``predict``) against the exact-ζ
    controller on every case, all cases as one batch; a failing case is recorded, the
    others run on. ``exact`` reuses the exact controller's scores of these cases (they
    do not depend on the approximator)."""
    options = dict(model=model, horizon=horizon, beta=beta, epsilon=epsilon,
                   actuation=actuation, tol=tol)
    zeta_hats, reasons = predict_cases(cases, zeta_hat_fn)
    approx = run_cases(cases, zeta_hats, label=label, reasons=reasons, **options)  # type: ignore[arg-type]
    if exact is None:
        exact = run_cases(cases, [None] * len(cases), label="exact", **options)  # type: ignore[arg-type]
    return [Comparison(a, e) for a, e in zip(approx, exact, strict=True)]
