"""The accuracy task: errors of ζ̂ against the exact labels, and the label-free residual.

For each split the task reports, with ``e = ζ̂ − ζ`` in 1/time:

- ``mae``, ``rmse``, ``max_abs``, ``p95_abs`` and ``mean_error`` (the bias);
- ``mean_rel_error``, ``max_rel_error``: ``|e| / max(|ζ|, relative_floor)``;
- ``mean_residual``, ``max_residual``: ``|F(ζ̂) − 1|`` with F the characteristic
  function of eq. ``Lotkasharpe`` (:func:`lsbench.tasks.evaluate.residuals`), which
  needs no label;
- ``ecdf_abs_error``: COCO-style, the fraction of cases solved to precision ε,
  ``#{|e| <= ε} / B``, for ε on a log grid from 1e-12 to 1e-1. The curve is the
  metric's series (``eps``, ``fraction``); its value is the mean fraction over the
  grid, the normalised area under the ECDF on a log-ε axis (1 means every case
  within 1e-12).

``mae`` carries the per-case ``|e|`` of its split (:class:`~lsbench.storage.records.PerCase`,
kind ``"abs_error"``, in the split's case order), from which the boards recompute MAE,
RMSE, P95, P99 and max |e| with their intervals.
"""

from __future__ import annotations

from typing import ClassVar

import numpy as np
from numpy.typing import NDArray
from pydantic import Field

from lsbench.approximator import Approximator
from lsbench.components import Metric, PerCase
from lsbench.tasks import (
    LABEL_RTOL,
    LEARNED_RTOL,
    ZETA_ATOL,
    MetricSpec,
    TaskBase,
    TaskContext,
    TaskOptions,
    Tolerance,
    batches,
    checked_predict,
)
from lsbench.tasks.evaluate import error_scores, residuals

__all__ = ["AccuracyOptions", "AccuracyTask", "ecdf_grid", "solved_fraction"]

FloatArray = NDArray[np.float64]
ZETA_UNIT = "1/time"

# Reproduction tolerances (lsbench.tasks.Tolerance). An error |e| = |ζ̂ − ζ| of a numeric
# approximator is label-grade: ZETA_ATOL absolute, LABEL_RTOL relative; a learned one's
# moves with its kernels: LEARNED_RTOL of its own max |e| on the split.
_ERROR = Tolerance(rtol=LABEL_RTOL, atol=ZETA_ATOL, learned_rtol=LEARNED_RTOL,
                   scale="{split}/max_abs",
                   why="|e| in 1/time: labels are roots to 1e-13/κ <= 5e-13 (seen 1e-13); "
                       "learned: 2e-3 of its own max |e| (ISA: krr-laplace 5.9e-4, fno 4e-5)")
# |e| / max(|ζ|, 1e-8): the |e| tolerance over the smallest |ζ| of the shipped splits
# (3.8e-4, near-critical), rounded down to 1e-4.
_RELATIVE = Tolerance(rtol=LABEL_RTOL, atol=ZETA_ATOL / 1e-4, learned_rtol=LEARNED_RTOL,
                      scale="{split}/max_rel_error",
                      why="|e| / |ζ|: the |e| tolerance over |ζ| >= 1e-4 (near-critical's "
                          "smallest is 3.8e-4); learned: 2e-3 of its own max")
# |F(ζ̂) − 1| moves by |F′| δζ̂ with |F′| = κ <= 0.46 at the root, plus the sum's own
# rounding (~1e-15); a learned model's residual is its error times κ: relative to its own.
_RESIDUAL = Tolerance(rtol=LABEL_RTOL, atol=ZETA_ATOL, learned_rtol=LEARNED_RTOL,
                      scale="{split}/max_residual",
                      why="|F(ζ̂)−1| moves by κ δζ̂ (κ < 1): the |e| tolerance; learned: "
                          "2e-3 of its own max residual")
# The mean fraction over 45 ε of the cases with |e| <= ε: a case within its tolerance of a
# grid ε may cross it (1/(45 B) of area each); 1e-3 lets 4.5 % of the cases cross one ε.
_ECDF = Tolerance(atol=1e-3, why="cases within their |e| tolerance of a grid ε may cross it: "
                                 "1e-3 of area is 4.5 % of the cases crossing one ε")
_COUNT = Tolerance(why="a count of the suite's cases: exact")


class AccuracyOptions(TaskOptions):
    """Options of :class:`AccuracyTask`."""

    batch_size: int = Field(1000, ge=1, description="cases per predict call")
    relative_floor: float = Field(1e-8, gt=0.0, description="floor of |ζ| in the relative "
                                  "error |e| / max(|ζ|, floor)")
    eps_min: float = Field(1e-12, gt=0.0, description="smallest ε of the ECDF grid (1/time)")
    eps_max: float = Field(1e-1, gt=0.0, description="largest ε of the ECDF grid (1/time)")
    points_per_decade: int = Field(4, ge=1, description="ECDF grid points per decade of ε")


def ecdf_grid(eps_min: float = 1e-12, eps_max: float = 1e-1,
              points_per_decade: int = 4) -> FloatArray:
    """Precisions ε, log-spaced from ``eps_min`` to ``eps_max`` inclusive."""
    decades = np.log10(eps_max) - np.log10(eps_min)
    count = round(float(decades) * points_per_decade) + 1
    return np.logspace(np.log10(eps_min), np.log10(eps_max), count)


def solved_fraction(abs_error: FloatArray, eps: FloatArray) -> FloatArray:
    """ECDF of ``abs_error`` (B,) at each ``eps`` (m,): the fraction with ``|e| <= ε``."""
    ordered = np.sort(abs_error)
    return np.searchsorted(ordered, eps, side="right") / ordered.size


class AccuracyTask(TaskBase[AccuracyOptions]):
    """Errors of ``predict`` on each split of the task spec (see the module docstring)."""

    name: ClassVar[str] = "accuracy"
    version: ClassVar[str] = "3"
    Options: ClassVar[type[TaskOptions]] = AccuracyOptions
    metrics: ClassVar[tuple[MetricSpec, ...]] = (
        MetricSpec("max_abs", "max |e|", ZETA_UNIT, primary=True, split="test",
                   other_splits=True, headline=10, tolerance=_ERROR,
                   help="largest |e| = |ζ̂ − ζ| over the {split} split"),
        MetricSpec("mae", "MAE", ZETA_UNIT, split="test", headline=11, tolerance=_ERROR,
                   help="mean |e| over the {split} split"),
        MetricSpec("rmse", "RMSE", ZETA_UNIT, split="test", tolerance=_ERROR,
                   help="root mean square of e over the {split} split"),
        MetricSpec("p95_abs", "P95 |e|", ZETA_UNIT, split="test", tolerance=_ERROR,
                   help="95th percentile of |e| over the {split} split"),
        # Recomputed from the per-case |e| on the boards, not returned by run.
        MetricSpec("p99_abs", "P99 |e|", ZETA_UNIT, split="test", tolerance=_ERROR,
                   help="99th percentile of |e| over the {split} split"),
        MetricSpec("max_rel_error", "max rel. e", split="test", tolerance=_RELATIVE,
                   help="largest |e| / max(|ζ|, floor) over the {split} split"),
        MetricSpec("max_residual", "max |F(ζ̂)−1|", split="test", tolerance=_RESIDUAL,
                   help="largest |F(ζ̂) − 1| of the characteristic equation: needs no label"),
        MetricSpec("ecdf_abs_error", "ECDF area", better="higher", split="test",
                   style="fraction", tolerance=_ECDF,
                   help="mean fraction of cases with |e| ≤ ε over ε from 1e-12 to 1e-1 "
                        "(the normalised area under the ECDF; 1: all within 1e-12)"),
        MetricSpec("n_cases", "cases", better="none", board=False, tolerance=_COUNT),
        MetricSpec("mean_error", "mean e", ZETA_UNIT, better="none", board=False,
                   tolerance=_ERROR),
        MetricSpec("mean_rel_error", "mean rel. e", board=False, tolerance=_RELATIVE),
        MetricSpec("mean_residual", "mean |F(ζ̂)−1|", board=False, tolerance=_RESIDUAL),
    )


    def run(self, approximator: Approximator, context: TaskContext, seed: int) -> list[Metric]:
        metrics: list[Metric] = []
        for split in context.task.splits:
            a, k, mu, zeta = context.cases(split)
            zeta_hat = np.concatenate([
                checked_predict(approximator, k[part], mu[part], a)
                for part in batches(zeta.shape[0], self.options.batch_size)
            ])
            # An estimate so negative that F(ζ̂) overflows gets the largest finite residual,
            # so that the case counts as unsolved instead of failing the whole cell.
            residual = np.minimum(residuals(k, mu, zeta_hat, a), np.finfo(np.float64).max)
            metrics += self.split_metrics(split, zeta_hat, zeta, residual)
        return metrics

    def split_metrics(self, split: str, zeta_hat: FloatArray, zeta: FloatArray,
                      residual: FloatArray) -> list[Metric]:
        """The metrics of one split from estimates, labels and residuals, each (B,)."""
        e = zeta_hat - zeta
        abs_e = np.abs(e)
        scores = error_scores(zeta_hat, zeta)
        rel = abs_e / np.maximum(np.abs(zeta), self.options.relative_floor)
        eps = ecdf_grid(self.options.eps_min, self.options.eps_max,
                        self.options.points_per_decade)
        fraction = solved_fraction(abs_e, eps)

        def m(name: str, value: float, unit: str = ZETA_UNIT, better: str = "lower",
              series: dict[str, tuple[float, ...]] | None = None) -> Metric:
            return Metric(name=name, value=float(value), unit=unit, split=split,
                          better=better, series=series)  # type: ignore[arg-type]

        return [
            m("n_cases", zeta.shape[0], unit="1", better="none"),
            Metric(name="mae", value=float(scores["mae"]), unit=ZETA_UNIT, split=split,
                   per_case=PerCase.encode("abs_error", abs_e)),
            m("rmse", scores["rmse"]),
            m("max_abs", scores["max_abs"]),
            m("p95_abs", scores["p95_abs"]),
            m("mean_error", e.mean(), better="none"),
            m("mean_rel_error", rel.mean(), unit="1"),
            m("max_rel_error", rel.max(), unit="1"),
            m("mean_residual", residual.mean(), unit="1"),
            m("max_residual", residual.max(), unit="1"),
            m("ecdf_abs_error", fraction.mean(), unit="1", better="higher",
              series={"eps": tuple(eps.tolist()), "fraction": tuple(fraction.tolist())}),
        ]
