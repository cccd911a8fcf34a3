"""The closed-loop task's scores from its per-case outcomes (:mod:`lsbench.tasks.closed_loop`).

One :class:`CaseTable` holds, per case, what the reduced runs of the approximate and of
the exact-ζ controller gave, the approximator's errors ``e = ζ − ζ̂`` (1/time) and the
certificate's verdict; :func:`plant_metrics`, :func:`outside_metrics`,
:func:`delta_metrics` and :func:`pde_metrics` turn it into the task's metrics. The unit of
evidence is the plant (the cases of one plant share one (e1, e2)): per-plant values are
one per plant, in plant order (the default plant first).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from lsbench.components import Metric, PerCase
from lsbench.control.metrics import ClosedLoopMetrics

__all__ = ["DELTA_FLOOR", "CaseTable", "delta_metrics", "exact_theorem_metrics",
           "invariant_level_metrics", "outside_metrics", "pde_metrics", "plant_groups",
           "plant_metrics", "saturation_metrics", "theorem_metrics", "violation_metrics"]

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]
RATE = "1/time"
# Below this δ (1/time) the errors are rounding (a label-grade ζ̂ is within 5e-13): the
# offsets are ~1e-14 of noise, so slopes and rank correlations against δ would be noise.
DELTA_FLOOR = 1e-7
# The cap on the violation metrics listed per cell (every violation counts in its share).
VIOLATIONS_LISTED = 50
BOOTSTRAP_RESAMPLES = 999
BOOTSTRAP_SEED = 20240521


def _value(run: ClosedLoopMetrics, name: str) -> float:
    value = getattr(run, name)
    return np.nan if value is None else float(value)


def plant_groups(plant_ids: Sequence[int]) -> list[list[int]]:
    """Case indices grouped by plant (``plant_ids[i]``: any key of case i's plant), in the
    order each plant first appears."""
    groups: dict[int, list[int]] = {}
    for i, key in enumerate(plant_ids):
        groups.setdefault(key, []).append(i)
    return list(groups.values())


@dataclass(frozen=True)
class CaseTable:
    """Per-case outcomes of one cell, shapes (N,) over the cases in case order.

    ``approx``, ``exact``: the reduced runs' scores; ``errors`` (N, 2): ``e = ζ − ζ̂``
    (NaN where ζ̂ was unusable); ``certified``: each case's certified δ (NaN: not
    certified); ``mu_c``: ``μ_c(δ_i)`` at the case's level for a covered case (NaN
    otherwise); ``groups``: the case indices of each plant; ``tol``: the pass rule's
    bound on the tail; ``agreement_rtol``: the agreement rule's floor relative to r(η(0)).
    """

    approx: Sequence[ClosedLoopMetrics]
    exact: Sequence[ClosedLoopMetrics]
    errors: FloatArray
    certified: FloatArray
    mu_c: FloatArray
    groups: Sequence[Sequence[int]]
    tol: float
    agreement_rtol: float

    def column(self, which: str, name: str) -> FloatArray:
        runs = self.approx if which == "approx" else self.exact
        return np.array([_value(r, name) for r in runs], dtype=np.float64)

    @property
    def delta(self) -> FloatArray:
        """δ_i = |e1| + |e2| per case (1/time; NaN where ζ̂ was unusable)."""
        return np.abs(self.errors).sum(axis=1)

    @property
    def covered(self) -> BoolArray:
        """Theorem ``thm-spas`` covers the case: V1(η0) < c*_{δ_i}, i.e. δ_i below its
        certified δ (eq. ``eq:cdelta-star``)."""
        with np.errstate(invalid="ignore"):
            return np.asarray(self.delta < self.certified)

    @property
    def offset(self) -> FloatArray:
        """tail_approx − tail_exact per case (1/time): the error's effect on the ultimate
        bound (NaN where either run did not complete)."""
        return self.column("approx", "ultimate_bound") - self.column("exact", "ultimate_bound")

    @property
    def exact_passes(self) -> BoolArray:
        """The exact controller completed and its tail is <= tol."""
        tail = self.column("exact", "ultimate_bound")
        done = np.array([r.completed for r in self.exact])
        with np.errstate(invalid="ignore"):
            return np.asarray(done & (tail <= self.tol))

    @property
    def agrees(self) -> BoolArray:
        """The approximate controller completed and its tail is within
        ``max(2 tail_exact, agreement_rtol · r(η(0)))``.

        Relative to the exact run's own tail, and not to an absolute 0.01, so that an
        offset the pass rule would hide counts; the floor at 1 % of the case's own
        starting distance is there because the exact tail of a converged case is ~1e-8
        (the transient's residue at the horizon): a ratio to it alone would demand a ζ̂
        of label grade, not one whose loop converges like the exact one's.
        """
        tail = self.column("approx", "ultimate_bound")
        exact_tail = self.column("exact", "ultimate_bound")
        r0 = self.column("exact", "r0")
        done = np.array([r.completed for r in self.approx])
        with np.errstate(invalid="ignore"):
            limit = np.maximum(2.0 * exact_tail, self.agreement_rtol * r0)
            return np.asarray(done & (tail <= limit))

    def per_plant(self, values: FloatArray, keep: BoolArray | None = None,
                  how: Callable[[FloatArray], float] = np.median) -> FloatArray:
        """One value per plant: ``how`` of the finite ``values`` of its cases where
        ``keep`` (NaN where there are none)."""
        out = np.full(len(self.groups), np.nan)
        for p, index in enumerate(self.groups):
            v = values[list(index)]
            if keep is not None:
                v = v[keep[list(index)]]
            v = v[np.isfinite(v)]
            if v.size:
                out[p] = float(how(v))
        return out

    def plant_errors(self) -> FloatArray:
        """(P, 2): each plant's (e1, e2), from its first case with a usable ζ̂."""
        out = np.full((len(self.groups), 2), np.nan)
        for p, index in enumerate(self.groups):
            for i in index:
                if np.isfinite(self.errors[i]).all():
                    out[p] = self.errors[i]
                    break
        return out


def _share(values: BoolArray) -> float:
    return float(np.mean(values)) if values.size else np.nan


def _metric(name: str, value: float, unit: str = "1", better: str = "none",
            split: str | None = None, per_case: PerCase | None = None) -> Metric:
    return Metric(name=name, value=float(value), unit=unit, split=split,
                  better=better, per_case=per_case)  # type: ignore[arg-type]


def _per_plant_metric(name: str, values: FloatArray, kind: str, unit: str,
                      better: str) -> list[Metric]:
    """The metric of per-plant ``values`` (value by ``kind``: median or mean of the finite
    ones), with the values as its per_case; none when no plant has a value."""
    finite = values[np.isfinite(values)]
    if not finite.size:
        return []
    value = float(np.median(finite)) if kind == "median" else float(np.mean(finite))
    return [_metric(name, value, unit, better, per_case=PerCase.encode(kind, values))]


def plant_metrics(table: CaseTable, predicted: FloatArray, certify: bool) -> list[Metric]:
    """Split "" (units: plants): offset, agreement, coverage, theorem_held,
    invariance_held, the :func:`theorem_metrics`, predicted_offset (``predicted``: r(η∞)
    per plant), newly_negative, min_u_gap, ultimate_bound_ratio_median/_p95, plants,
    cases_per_plant, max_delta and failed_cases."""
    passes = table.exact_passes
    agree = table.per_plant(table.agrees.astype(float), passes, how=np.mean)
    out = _per_plant_metric("offset", table.per_plant(table.offset), "median", RATE, "lower")
    out += _per_plant_metric("agreement", agree, "share", "1", "higher")
    if certify:
        covered = table.covered
        held = np.array([bool(r.theorem_held) for r in table.approx], dtype=float)
        kept = np.array([bool(r.stays_in_omega_c) for r in table.approx], dtype=float)
        out += _per_plant_metric("coverage", table.per_plant(covered.astype(float), how=np.mean),
                                 "share", "1", "higher")
        out += _per_plant_metric("theorem_held", table.per_plant(held, covered, np.mean),
                                 "share", "1", "higher")
        out += _per_plant_metric("invariance_held", table.per_plant(kept, covered, np.mean),
                                 "share", "1", "higher")
        out += theorem_metrics(table)
    out += _per_plant_metric("predicted_offset", predicted, "median", RATE, "none")
    min_u, exact_min_u = table.column("approx", "min_u"), table.column("exact", "min_u")
    with np.errstate(invalid="ignore"):
        newly = int(np.sum((min_u < 0) & (exact_min_u >= 0)))
    out.append(_metric("newly_negative", newly, better="lower"))
    gap = min_u - exact_min_u
    if np.isfinite(gap).any():
        out.append(_metric("min_u_gap", float(np.nanmin(gap)), RATE, "higher"))
    exact_tail = table.column("exact", "ultimate_bound")
    with np.errstate(invalid="ignore", divide="ignore"):
        ratio = table.column("approx", "ultimate_bound") / exact_tail
    ratio = ratio[np.isfinite(ratio) & (exact_tail > 0)]
    if ratio.size:
        out.append(_metric("ultimate_bound_ratio_median", float(np.median(ratio)),
                           better="lower"))
        out.append(_metric("ultimate_bound_ratio_p95", float(np.percentile(ratio, 95)),
                           better="lower"))
    delta = table.delta
    if np.isfinite(delta).any():
        out.append(_metric("max_delta", float(np.nanmax(delta)), RATE))
    out += [_metric("plants", len(table.groups)),
            _metric("cases_per_plant", max((len(g) for g in table.groups), default=0)),
            _metric("failed_cases", sum(not r.completed for r in table.approx),
                    better="lower")]
    return out


def _flag(run: ClosedLoopMetrics, name: str) -> float:
    value = getattr(run, name)
    return np.nan if value is None else float(bool(value))


def theorem_metrics(table: CaseTable) -> list[Metric]:
    """Split "" (units: plants): whether the theorem's check on the covered cases could
    have failed (:mod:`lsbench.control.metrics`, module doc). On ``Ω_c`` already
    ``r <= R(c)``, so a bound at or above ``R(c)`` says nothing the invariance does not.

    - ``theorem_informative``: per plant the share of its covered cases whose bound
      ``β_c(r(η0), t) + μ_c(δ_i)`` drops below ``R(c)`` within the run;
    - ``mu_c_informative``: the share with ``μ_c(δ_i) < R(c)`` (the ultimate bound alone);
    - ``theorem_bound_ratio``: per plant the least, over its covered cases, of the bound
      at its tightest (the run's end) over ``R(c)``: above 1, the check cannot fail there;
    - ``mu_c_ratio``: per plant the least ``μ_c(δ_i) / R(c)`` over its covered cases.

    Plants without a covered case have none (NaN per plant)."""
    covered = table.covered
    if not covered.any():
        return []
    region = table.column("approx", "theorem_region")
    informative = np.array([_flag(r, "theorem_informative") for r in table.approx])
    with np.errstate(invalid="ignore", divide="ignore"):
        mu_ratio = table.mu_c / region
        bound_ratio = table.column("approx", "bound_min") / region
    mu_informative = np.where(np.isfinite(mu_ratio), (mu_ratio < 1.0).astype(float), np.nan)
    # What the check can say, not how good the approximator is: no direction.
    out = _per_plant_metric("theorem_informative",
                            table.per_plant(informative, covered, np.mean), "share", "1",
                            "none")
    out += _per_plant_metric("mu_c_informative",
                             table.per_plant(mu_informative, covered, np.mean), "share", "1",
                             "none")
    out += _per_plant_metric("theorem_bound_ratio",
                             table.per_plant(bound_ratio, covered, np.min), "median", "1",
                             "none")
    out += _per_plant_metric("mu_c_ratio", table.per_plant(mu_ratio, covered, np.min),
                             "median", "1", "none")
    return out


def exact_theorem_metrics(runs: Sequence[ClosedLoopMetrics], certified: FloatArray
                          ) -> list[Metric]:
    """The exact controller's theorem check (δ = 0, μ_c = 0) on the cases it covers
    (``certified > 0``), over cases: ``exact_theorem_held``, ``exact_invariance_held``
    (both 1 unless the code or the theorem is wrong), ``theorem_informative_exact`` (the
    share whose bound ``β_c(r(η0), t)`` drops below ``R(c)`` within the run) and
    ``theorem_bound_ratio_exact`` (the least, over those cases, of the bound at its
    tightest over ``R(c)``: above 1, no covered case's check could fail)."""
    covered = [r for r, d in zip(runs, certified, strict=True) if d > 0]
    if not covered:
        return []
    out = [_metric(name, float(np.mean([bool(getattr(r, field)) for r in covered])))
           for name, field in (("exact_theorem_held", "theorem_held"),
                               ("exact_invariance_held", "stays_in_omega_c"))]
    flags = np.array([_flag(r, "theorem_informative") for r in covered])
    if np.isfinite(flags).any():
        out.append(_metric("theorem_informative_exact", float(np.nanmean(flags))))
    with np.errstate(invalid="ignore", divide="ignore"):
        ratio = np.array([_value(r, "bound_min") / _value(r, "theorem_region")
                          for r in covered])
    if np.isfinite(ratio).any():
        out.append(_metric("theorem_bound_ratio_exact", float(np.nanmin(ratio))))
    return out


def invariant_level_metrics(multiples: FloatArray, unfound: int) -> list[Metric]:
    """Split "delta" (units: plants): ``invariant_level_multiple``, per plant the smallest
    ``m`` on the ladder of :func:`lsbench.control.certificate.invariant_level` whose
    ``Ω_c``, ``c = m V1(η∞)`` at the plant's own (e1, e2), no sampled start on ``∂Ω_c``
    leaves (NaN: δ_i below :data:`DELTA_FLOOR`, or no rung invariant), the median over
    plants; ``invariant_level_unfound``: the plants tried with no invariant rung."""
    out = [m.model_copy(update={"split": "delta"}) for m in
           _per_plant_metric("invariant_level_multiple", multiples, "median", "1", "none")]
    if out or unfound:
        out.append(_metric("invariant_level_unfound", float(unfound), split="delta"))
    return out


def saturation_metrics(table: CaseTable, spans: float | FloatArray) -> list[Metric]:
    """``saturated_share``: per plant, the mean over its cases of the share of the read
    horizon ``spans`` (time; one per case, or one for all) with û < 0, where the plant
    receives max(û, 0) = 0 (the adaptive task's ``saturated_share``); none when no run
    says."""
    saturated = table.per_plant(table.column("approx", "negative_time") / spans, how=np.mean)
    if not np.isfinite(saturated).any():
        return []
    return [Metric(name="saturated_share", value=float(np.nanmean(saturated)), unit="1",
                   better="lower", per_case=PerCase.encode("mean", saturated))]


def outside_metrics(table: CaseTable) -> list[Metric]:
    """The cases the theorem does not cover at the approximator's errors: the share that
    converges (tail <= tol), the mean time û < 0 (the input saturated at 0 under the
    saturated actuation) and the median offset."""
    outside = ~table.covered
    if not outside.any():
        return []
    runs = [r for r, o in zip(table.approx, outside, strict=True) if o]
    converged = np.array([r.completed and r.ultimate_bound is not None
                          and r.ultimate_bound <= table.tol for r in runs])
    saturated = np.array([_value(r, "negative_time") for r in runs])
    out = [_metric("outside_converged", _share(converged), better="higher")]
    if np.isfinite(saturated).any():
        out.append(_metric("outside_saturated_time", float(np.nanmean(saturated)), "time",
                           "lower"))
    offset = table.offset[outside]
    if np.isfinite(offset).any():
        out.append(_metric("outside_offset", float(np.nanmedian(offset)), RATE, "lower"))
    return out


def violation_metrics(table: CaseTable, names: Sequence[str]) -> list[Metric]:
    """``theorem_violation`` and ``invariance_violation`` (value 1, split = the case's
    name) for the first :data:`VIOLATIONS_LISTED` covered cases that fail each check."""
    covered = table.covered
    out: list[Metric] = []
    for metric, field in (("theorem_violation", "theorem_held"),
                          ("invariance_violation", "stays_in_omega_c")):
        failing = [names[i] for i, r in enumerate(table.approx)
                   if covered[i] and not getattr(r, field)]
        out += [_metric(metric, 1.0, split=name) for name in failing[:VIOLATIONS_LISTED]]
    return out


def _slope(x: FloatArray, y: FloatArray) -> float:
    """Least-squares slope of y on x through the origin."""
    return float(np.dot(x, y) / np.dot(x, x))


def _spearman(x: FloatArray, y: FloatArray) -> float:
    from scipy import stats

    if np.ptp(x) == 0 or np.ptp(y) == 0:  # one error on every plant: no ranks to correlate
        return float("nan")
    with np.errstate(invalid="ignore", divide="ignore"):
        rho = stats.spearmanr(x, y).statistic
    return float(rho)


def _spearman_interval(x: FloatArray, y: FloatArray) -> tuple[float, float]:
    """95 % percentile bootstrap over plants (paired) of the rank correlation."""
    import warnings

    from scipy import stats

    with warnings.catch_warnings():
        # A resample of constant values has no rank correlation: scipy warns, NaN results
        # are dropped below.
        warnings.simplefilter("ignore")
        res = stats.bootstrap((x, y), _spearman, paired=True, vectorized=False,
                              n_resamples=BOOTSTRAP_RESAMPLES, method="percentile",
                              rng=np.random.default_rng(BOOTSTRAP_SEED))
    return float(res.confidence_interval.low), float(res.confidence_interval.high)


def delta_metrics(table: CaseTable, predicted: FloatArray,
                  min_plants: int = 5) -> list[Metric]:
    """Split "delta": what the theory says of δ, across plants. slope_delta and
    slope_ediff (least squares through 0 of the per-plant offset on δ_i = |e1| + |e2| and
    on |e1 − e2|), spearman_delta and spearman_ediff with their 95 % bootstrap intervals
    (``_lo``, ``_hi``; from ``min_plants`` plants), mu_c_looseness (median over plants
    with a covered case of μ_c(δ_i) at the first covered case's level over the offset),
    and the delta_effect series (per plant: delta, e_diff, offset, predicted). Only
    plants whose δ_i exceeds :data:`DELTA_FLOOR` enter."""
    errors = table.plant_errors()
    delta, ediff = np.abs(errors).sum(axis=1), np.abs(errors[:, 0] - errors[:, 1])
    offset = table.per_plant(table.offset)
    known = np.isfinite(delta) & np.isfinite(offset) & np.isfinite(predicted)
    ok = known & (np.nan_to_num(delta) > DELTA_FLOOR)
    out: list[Metric] = []
    if not ok.any():
        return out
    split = "delta"
    for name, measure in (("delta", delta), ("ediff", ediff)):
        # Each measure over the plants where it is above rounding: errors of one sign
        # on both species leave |e1 - e2| at ~1e-16, whose slope would be noise.
        keep = known & (np.nan_to_num(measure) > DELTA_FLOOR)
        if not keep.any():
            continue
        x, y = measure[keep], offset[keep]
        out.append(_metric(f"slope_{name}", _slope(x, y), split=split))
        if keep.sum() < min_plants:
            continue
        rho = _spearman(x, y)
        if not np.isfinite(rho):
            continue
        out.append(_metric(f"spearman_{name}", rho, split=split))
        lo, hi = _spearman_interval(x, y)
        if np.isfinite(lo) and np.isfinite(hi):
            out += [_metric(f"spearman_{name}_lo", lo, split=split),
                    _metric(f"spearman_{name}_hi", hi, split=split)]
    first_mu = table.per_plant(table.mu_c, table.covered, how=lambda v: float(v[0]))
    with np.errstate(invalid="ignore", divide="ignore"):
        loose = first_mu / offset
    loose = loose[ok & np.isfinite(loose) & (offset > 0)]
    if loose.size:
        out.append(_metric("mu_c_looseness", float(np.median(loose)), split=split))
    series = {"delta": tuple(delta[ok].tolist()), "e_diff": tuple(ediff[ok].tolist()),
              "offset": tuple(offset[ok].tolist()), "predicted": tuple(predicted[ok].tolist())}
    out.append(Metric(name="delta_effect", value=float(ok.sum()), unit="1", split=split,
                      better="none", series=series))
    return out


def pde_metrics(reduced: Sequence[ClosedLoopMetrics], pde: Sequence[ClosedLoopMetrics],
                tol: float, prefix: str = "") -> list[Metric]:
    """Split "pde", the check of the reduction on the cases the PDE re-ran: the share
    whose outcome (completed with tail <= tol) the two models agree on, their largest
    |tail_pde − tail_reduced| and the number of cases."""
    if not pde:
        return []

    def passes(r: ClosedLoopMetrics) -> bool:
        return bool(r.completed and r.ultimate_bound is not None and r.ultimate_bound <= tol)

    same = np.array([passes(a) == passes(b) for a, b in zip(reduced, pde, strict=False)])
    gaps = np.array([_value(b, "ultimate_bound") - _value(a, "ultimate_bound")
                     for a, b in zip(reduced, pde, strict=False)])
    out = [_metric(f"{prefix}pde_agreement", _share(same), better="higher", split="pde")]
    if np.isfinite(gaps).any():
        out.append(_metric(f"{prefix}pde_tail_gap", float(np.nanmax(np.abs(gaps))), RATE,
                           "lower", split="pde"))
    out.append(_metric(f"{prefix}pde_cases", len(pde), split="pde"))
    return out
