"""The accuracy task: errors of ζ̂ against the exact labels, and the label-free residual.

For each split the task reports, with ``e = ζ̂ − ζ`` in 1/time:

- ``mae``, ``rmse``, ``max_abs``, ``p95_abs``;
- ``bias``: the mean signed error, mean of ``e`` (``mean_error``, its older name, is
  kept unshown); positive means ζ̂ overestimates ζ;
- ``frac_within_1e-3``: the share of cases with ``|e| <= 1e-3``, the paper's own
  statistic for its FNO ("the error of the FNO residuals remains concentrated between
  ±0.001", the section on learning G_LS of eq. ``Lotkasharpe``);
- ``mae_ratio`` on every split but ``test``: MAE of the split over MAE of the test
  split, how many times worse the approximator is out of distribution. It is left out
  when the test MAE is label-grade (below ``RATIO_FLOOR``): a ratio of two roundings
  says nothing of the approximator and would not reproduce;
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
RMSE, P95, P99 and max |e| with their intervals; ``bias`` carries the signed ``e`` (kind
``"mean"``) and ``frac_within_1e-3`` the 0/1 outcome of each case (kind ``"share"``), from
which they recompute those two with theirs. Every array is (B,) for a split of B cases.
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

__all__ = ["RATIO_FLOOR", "WITHIN", "AccuracyOptions", "AccuracyTask", "ecdf_grid", "mae_ratios",
           "solved_fraction"]

FloatArray = NDArray[np.float64]
ZETA_UNIT = "1/time"
# The paper's band of the FNO's errors, ±0.001 (1/time): a case is within it when |e| <= WITHIN.
WITHIN = 1e-3
# The in-distribution split that mae_ratio divides by.
REFERENCE_SPLIT = "test"
# A test MAE at most this (1/time) is label-grade, 100 x the labels' own tolerance: no
# mae_ratio is computed from it (and above it the labels move the ratio by < 1 %).
RATIO_FLOOR = 100 * ZETA_ATOL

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
# Mean signed e: each e moves as |e| does, so the mean by at most as much as max |e|'s.
_BIAS = Tolerance(rtol=LABEL_RTOL, atol=ZETA_ATOL, learned_rtol=LEARNED_RTOL,
                  scale="{split}/max_abs",
                  why="mean of e, each moving as |e| does: the |e| tolerance, as mean_error")
# A case whose |e| lies within its own tolerance of 1e-3 may cross it. A learned model's
# |e| moves by 2e-3 of its max |e| (fno: 2.6e-5 around 1e-3, where ~1 % of its test
# cases lie); 2 % of the cases (rounded down) may flip. The share's own rounding (1e-12)
# must not eat an allowed flip: 0.9 - 0.88 is 0.02 plus an ulp.
_WITHIN = Tolerance(atol=1e-12, flips=0.02,
                    why="a case within its |e| tolerance of 1e-3 may cross it: 2 % of the "
                        "cases (rounded down) may flip")
# MAE_s / MAE_t. Each MAE moves by at most r times its split's max |e| (the |e| tolerance),
# so the ratio by r S, S = (max_s + ratio max_t) / MAE_t (mae_ratio_scale); the labels' own
# 5e-13 moves it by less than 1 % of (1 + ratio) as MAE_t > RATIO_FLOOR.
_RATIO = Tolerance(rtol=1e-2, atol=1e-2, learned_rtol=LEARNED_RTOL,
                   scale="{split}/mae_ratio_scale",
                   why="each MAE moves by its |e| tolerance (scale: mae_ratio_scale); the "
                       "labels' 5e-13 is < 1 % of a test MAE above RATIO_FLOOR")
_RATIO_SCALE = Tolerance(judged=False, why="the scale of mae_ratio's tolerance, not a score")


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
    version: ClassVar[str] = "4"
    Options: ClassVar[type[TaskOptions]] = AccuracyOptions
    metrics: ClassVar[tuple[MetricSpec, ...]] = (
        MetricSpec("max_abs", "max |e|", ZETA_UNIT, primary=True, split="test",
                   other_splits=True, headline=10, tolerance=_ERROR,
                   help="largest |e| = |ζ̂ − ζ| over the {split} split"),
        MetricSpec("mae", "MAE", ZETA_UNIT, split="test", other_splits=True, headline=11,
                   tolerance=_ERROR, help="mean |e| over the {split} split"),
        MetricSpec("rmse", "RMSE", ZETA_UNIT, split="test", tolerance=_ERROR,
                   help="root mean square of e over the {split} split"),
        MetricSpec("p95_abs", "P95 |e|", ZETA_UNIT, split="test", tolerance=_ERROR,
                   help="95th percentile of |e| over the {split} split"),
        # Recomputed from the per-case |e| on the boards, not returned by run.
        MetricSpec("p99_abs", "P99 |e|", ZETA_UNIT, split="test", tolerance=_ERROR,
                   help="99th percentile of |e| over the {split} split"),
        MetricSpec("frac_within_1e-3", "share |e| ≤ 1e-3", better="higher", split="test",
                   style="fraction", other_splits=True, headline=12, tolerance=_WITHIN,
                   help="share of the {split} split's cases with |e| ≤ 1e-3, the paper's "
                        "band of the FNO's errors (±0.001)"),
        MetricSpec("bias", "bias", ZETA_UNIT, better="none", split="test", other_splits=True,
                   headline=13, tolerance=_BIAS,
                   help="mean signed error e = ζ̂ − ζ over the {split} split (> 0: ζ̂ "
                        "overestimates ζ)"),
        MetricSpec("mae_ratio", "MAE ratio", split=None, tolerance=_RATIO,
                   help="MAE of the {split} split over MAE of the test split (1: as accurate "
                        "as in distribution; absent when the test MAE is label-grade)"),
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
        MetricSpec("mae_ratio_scale", "MAE ratio scale", better="none", board=False,
                   tolerance=_RATIO_SCALE),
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
        return metrics + mae_ratios(metrics)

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
        within = (abs_e <= WITHIN).astype(np.float64)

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
            Metric(name="bias", value=float(e.mean()), unit=ZETA_UNIT, split=split,
                   better="none", per_case=PerCase.encode("mean", e)),
            Metric(name="frac_within_1e-3", value=float(np.mean(within)), unit="1",
                   split=split, better="higher", per_case=PerCase.encode("share", within)),
            m("mean_rel_error", rel.mean(), unit="1"),
            m("max_rel_error", rel.max(), unit="1"),
            m("mean_residual", residual.mean(), unit="1"),
            m("max_residual", residual.max(), unit="1"),
            m("ecdf_abs_error", fraction.mean(), unit="1", better="higher",
              series={"eps": tuple(eps.tolist()), "fraction": tuple(fraction.tolist())}),
        ]


def mae_ratios(metrics: list[Metric]) -> list[Metric]:
    """``mae_ratio`` (and its tolerance's ``mae_ratio_scale``) of every split but the test
    split, from the ``mae`` and ``max_abs`` of ``metrics``; none when there is no test
    split or its MAE is label-grade (at most :data:`RATIO_FLOOR`)."""
    value = {(m.split, m.name): m.value for m in metrics}
    mae_t = value.get((REFERENCE_SPLIT, "mae"), 0.0)
    if mae_t <= RATIO_FLOOR:
        return []
    max_t = value[(REFERENCE_SPLIT, "max_abs")]
    out: list[Metric] = []
    for split in dict.fromkeys(m.split for m in metrics):
        if split == REFERENCE_SPLIT or (split, "mae") not in value:
            continue
        ratio = value[(split, "mae")] / mae_t
        scale = (value[(split, "max_abs")] + ratio * max_t) / mae_t
        out += [Metric(name="mae_ratio", value=ratio, split=split),
                Metric(name="mae_ratio_scale", value=scale, split=split, better="none")]
    return out
