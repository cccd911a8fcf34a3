"""Slow, plain references that the library's fast paths are tested and benchmarked against.

- :func:`solve_lotka_sharpe_numpy`: :func:`lsbench.operators.solve_lotka_sharpe` by its
  numpy path alone (eq. ``Lotkasharpe``), whether the compiled kernel is loaded or not.
- :func:`compare_with_exact_per_case`: the closed-loop comparison case by case (one
  ``zeta_hat_fn`` call and one simulation per case and ζ̂, the reduced model by LSODA),
  the reference of the batched :func:`lsbench.control.closed_loop.compare_with_exact`.
- :func:`law_from_state`: a control law's û from the densities themselves, by quadrature
  (eq. ``eq-eta-cont-PDE``), the reference of the loops' ⟨π̂0, x⟩ updates.

Benchmarks import this module as ``tests.oracles`` (run them from the repository root).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from numpy.typing import ArrayLike, NDArray

from lsbench import operators
from lsbench.control.closed_loop import ClosedLoopCase, ZetaHatFn, run_closed_loop
from lsbench.control.controller import ControlLaw
from lsbench.control.metrics import DEFAULT_TOL, ClosedLoopMetrics, Comparison, failed_metrics
from lsbench.control.plant import Plant
from lsbench.errors import LsbenchError
from lsbench.grid import AgeGrid, as_grid
from lsbench.operators import RESIDUAL_TOL, LotkaSharpeSolution
from lsbench.validation import as_profile, broadcast_profiles

FloatArray = NDArray[np.float64]


def solve_lotka_sharpe_numpy(
    k: ArrayLike, mu: ArrayLike, a: ArrayLike | AgeGrid, *, tol: float = RESIDUAL_TOL
) -> LotkaSharpeSolution:
    """The numpy path of :func:`~lsbench.operators.solve_lotka_sharpe` at any batch size;
    k, mu (..., n) on ``a`` (n,), results (...), the bound on ``|F(ζ) - 1|`` at most
    ``tol``."""
    grid = as_grid(a)
    # Values unchecked, as the solver's: its numpy path words the errors itself.
    k_, mu_ = broadcast_profiles(k=as_profile("k", k, grid.n, check_values=False),
                                 mu=as_profile("mu", mu, grid.n, check_values=False))
    flat_k = np.ascontiguousarray(k_.reshape(-1, grid.n))
    flat_mu = np.ascontiguousarray(mu_.reshape(-1, grid.n))
    return operators._solve_general(flat_k, flat_mu, grid, tol, (k_, mu_))


def _zeta_hat_or_reason(
    fn: ZetaHatFn, plant: Plant
) -> tuple[FloatArray | None, str | None]:
    """ζ̂ (2,) of one plant's two species, or why it cannot be used."""
    try:
        values = np.asarray(fn(np.array(plant.k), np.array(plant.mu), plant.a),
                            dtype=np.float64).reshape(-1)
    except Exception as exc:  # an approximator is outside code: record, never crash
        return None, f"approximator failed: {type(exc).__name__}: {exc}"
    if values.shape != (2,):
        return None, f"approximator returned shape {values.shape} for 2 profiles"
    return values, None


def _failed(label: str, model: str, case: ClosedLoopCase, reason: str,
            tol: float) -> ClosedLoopMetrics:
    return failed_metrics(label, model, "raw", case.ic, reason, tol)


def compare_with_exact_per_case(
    cases: Sequence[ClosedLoopCase],
    zeta_hat_fn: ZetaHatFn,
    *,
    label: str,
    model: str = "pde",
    horizon: float = 25.0,
    tol: float = DEFAULT_TOL,
) -> list[Comparison]:
    """One :class:`~lsbench.control.metrics.Comparison` per case, each case on its own."""
    out = []
    for case in cases:
        try:
            # An infeasible setpoint fails both runs, whatever the approximator does.
            case.plant.steady_state(case.x1star0)
        except LsbenchError as exc:
            out.append(Comparison(_failed(label, model, case, str(exc), tol),
                                  _failed("exact", model, case, str(exc), tol)))
            continue
        z, why = _zeta_hat_or_reason(zeta_hat_fn, case.plant)
        exact = run_closed_loop(case, model=model, horizon=horizon, tol=tol).metrics
        approx = (_failed(label, model, case, why, tol) if why is not None else
                  run_closed_loop(case, z, model=model, horizon=horizon, label=label,
                                  tol=tol).metrics)
        out.append(Comparison(approx, exact))
    return out


def law_from_state(law: ControlLaw, x1: ArrayLike, x2: ArrayLike) -> FloatArray:
    """``û`` of ``law`` from the densities ``x_i`` of shape (..., n) (eq.
    ``eq-eta-cont-PDE``): ``⟨π̂_{0,i}, x_i⟩`` by the grid's quadrature, then the law."""
    w = law.grid.weights
    p1 = (np.asarray(x1) * law.gains.pi0_hat[..., 0, :]) @ w
    p2 = (np.asarray(x2) * law.gains.pi0_hat[..., 1, :]) @ w
    return law(p1, p2)
