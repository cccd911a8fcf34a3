"""The adaptive task: the approximator queried online inside the adaptive loop (``sec-adaptive``).

The Figure 6 setting: the default plant (:func:`lsbench.control.default_plant`) starts
from the Figure 5 state with mismatched estimates (k̂(0), μ̂(0)) (two other members of
the paper's family, :func:`lsbench.control.scenarios.figure6_estimates`); the update
laws eq. ``eq:khat-update`` and eq. ``eq:uhat-update`` adapt them while the controller
uses ``ζ̂_i(t) = Ĝ_LS(k̂_i(t), μ̂_i(t))`` from the approximator at every step.

Metrics (split ``figure6``): ``final_u_error`` ``|u(T) − u*|`` and ``final_eta``
``max_i |η_i(T)|`` (how close the loop ends to the target dilution and equilibrium),
``final_zeta_error`` ``max_i |ζ̂_i(T) − ζ_i|``, ``min_u``, ``u_violations``, ``passed``
(completed, û ≥ 0 throughout, and both final errors ≤ ``tol``) and
``seconds_per_step`` (wall time of the loop over its steps, the approximator included),
split into ``predict_time_per_step`` (inside ``predict``) and ``harness_time_per_step``
(lsbench's own code: plant, update laws, controller gains).
"""

from __future__ import annotations

from typing import Annotated, ClassVar

import numpy as np
from numpy.typing import NDArray
from pydantic import Field

from lsbench.approximator import Approximator
from lsbench.components import Metric
from lsbench.control import DEFAULT_X1STAR0, default_plant, figure5_ic, simulate_adaptive
from lsbench.control.scenarios import figure6_estimates
from lsbench.grid import age_grid
from lsbench.tasks import (
    LABEL_RTOL,
    LEARNED_RTOL,
    NOT_JUDGED,
    ZETA_ATOL,
    MetricSpec,
    TaskBase,
    TaskContext,
    TaskOptions,
    Tolerance,
    checked_predict,
)
from lsbench.tasks.timing import loop_time_metrics

__all__ = ["AdaptiveOptions", "AdaptiveTask"]

FloatArray = NDArray[np.float64]

# Reproduction tolerances (lsbench.tasks.Tolerance). Shifting ζ̂ by δ moves the loop's
# final errors and min u by G δ with G <= 1 (measured on the Figure 6 loop: final ζ̂ error
# 1, |η(T)| 0.37, min u 0.40, |u(T) − u*| 0.25). Label-grade: G ZETA_ATOL and the loop's
# own sums (2e-14 with the JIT on and off), doubled: 1e-12. Learned: ζ̂ moves by
# LEARNED_RTOL of its error, which final_zeta_error measures at the end: 1e-2 of it.
_LOOP = Tolerance(rtol=LABEL_RTOL, atol=2 * ZETA_ATOL, learned_rtol=5 * LEARNED_RTOL,
                  scale="figure6/final_zeta_error",
                  why="G δζ̂ with G <= 1: 1e-12 for label-grade ζ̂; learned: 1e-2 of its own "
                      "final ζ̂ error")
_PASSED = Tolerance(atol=1e-12, why="one loop's pass (0/1): exact; its final errors and min u "
                                    "behind it are judged")
_U_SAMPLES = Tolerance(rtol=1e-3, atol=2.0, why="samples with u < 0: a sample near 0 may "
                                                 "cross it; 2 samples and 0.1 % of the count")


class AdaptiveOptions(TaskOptions):
    """Options of :class:`AdaptiveTask` (``n``, ``A``: the suite's grid when unset)."""

    n: Annotated[int, Field(ge=7)] | None = Field(None, description="grid points "
                                                  "(default: the suite's)")
    A: Annotated[float, Field(gt=0.0)] | None = Field(None, description="largest age "
                                                      "(default: the suite's)")
    horizon: float = Field(25.0, gt=0.0, description="simulated time")
    tol: float = Field(1e-2, gt=0.0, description="bound on the tail of r(η) for a pass")


class AdaptiveTask(TaskBase[AdaptiveOptions]):
    """The adaptive closed loop with the approximator in it (see the module docstring)."""

    name: ClassVar[str] = "adaptive"
    version: ClassVar[str] = "2"
    Options: ClassVar[type[TaskOptions]] = AdaptiveOptions
    metrics: ClassVar[tuple[MetricSpec, ...]] = (
        MetricSpec("final_u_error", "|u(T) − u*|", "1/time", primary=True, split="figure6",
                   tolerance=_LOOP,
                   help="|u(T) − u*| at the end of the adaptive loop"),
        MetricSpec("final_eta", "max |η(T)|", split="figure6", tolerance=_LOOP,
                   help="largest |η_i(T)| at the end of the adaptive loop"),
        MetricSpec("final_zeta_error", "max |ζ̂(T) − ζ|", "1/time", split="figure6",
                   tolerance=_LOOP,
                   help="largest |ζ̂_i(T) − ζ_i| at the end of the adaptive loop"),
        MetricSpec("min_u", "min u", "1/time", better="higher", split="figure6",
                   tolerance=_LOOP,
                   help="smallest dilution u during the adaptive loop"),
        MetricSpec("passed", "passed", better="higher", split="figure6", style="fraction",
                   tolerance=_PASSED,
                   help="1 when the loop completed with u ≥ 0 and both final errors within "
                        "tolerance"),
        MetricSpec("seconds_per_step", "time per step", "s", split="figure6", style="time",
                   tolerance=NOT_JUDGED,
                   help="wall time of the loop per step, the approximator included"),
        MetricSpec("u_violations", "u < 0 samples", board=False, tolerance=_U_SAMPLES),
        MetricSpec("predict_time_per_step", "predict time per step", "s", style="time",
                   board=False, tolerance=NOT_JUDGED),
        MetricSpec("harness_time_per_step", "harness time per step", "s", style="time",
                   board=False, tolerance=NOT_JUDGED),
    )


    def run(self, approximator: Approximator, context: TaskContext, seed: int) -> list[Metric]:
        opts = self.options
        grid = age_grid(opts.A if opts.A is not None else context.suite.dataset.A,
                        opts.n if opts.n is not None else context.suite.dataset.n)
        plant = default_plant(grid)
        eq = plant.steady_state(DEFAULT_X1STAR0)
        k_hat0, mu_hat0 = figure6_estimates(grid)

        def zeta_hat(k: FloatArray, mu: FloatArray, a: FloatArray) -> FloatArray:
            return checked_predict(approximator, k, mu, a)

        run = simulate_adaptive(plant, eq, figure5_ic(eq, grid), k_hat0, mu_hat0, zeta_hat,
                                opts.horizon)
        traj = run.trajectory
        if not traj.completed:
            raise RuntimeError(f"the adaptive loop stopped at t = {traj.t[-1]:.4g}: "
                               f"{traj.failure}")
        zeta = np.array([eq.zeta1, eq.zeta2])
        final_u = abs(float(traj.u[-1]) - eq.u_star)
        final_eta = float(np.max(np.abs(traj.eta[-1])))
        steps = max(traj.t.size - 1, 1)
        final_zeta = (float(np.max(np.abs(traj.zeta_hat[-1] - zeta)))
                      if traj.zeta_hat is not None else float("nan"))
        passed = bool(np.min(traj.u) >= 0 and final_u <= opts.tol and final_eta <= opts.tol)

        def m(name: str, value: float, unit: str = "1", better: str = "lower") -> Metric:
            return Metric(name=name, value=float(value), unit=unit, split="figure6",
                          better=better)  # type: ignore[arg-type]

        metrics = [
            m("final_u_error", final_u, "1/time"),
            m("final_eta", final_eta),
            m("min_u", float(np.min(traj.u)), "1/time", better="higher"),
            m("u_violations", float(np.sum(traj.u < 0))),
            m("passed", float(passed), better="higher"),
            m("seconds_per_step", run.seconds / steps, "s"),
            *loop_time_metrics(run.seconds, run.predict_seconds, steps, split="figure6"),
        ]
        if np.isfinite(final_zeta):
            metrics.append(m("final_zeta_error", final_zeta, "1/time"))
        return metrics
