"""The Lipschitz task: the approximator's sensitivity against the exact operator's, at
several scales.

Each base member ``(k, μ)`` of the paper's family gets one partner ``(k̃, μ̃)`` per
radius ``r`` of ``radii`` (default 1e-4, 1e-3, 1e-2, 1e-1: three decades): its 13 parameters
moved along one random direction of the member, by at most ``r`` of each parameter's
range (clipped to the ranges), so the pairs of one member differ only in scale. For a
map P the quotient of a pair is

    q = |P(k̃, μ̃) − P(k, μ)| / D,   D = ||k̃ − k||∞ + K A ||μ̃ − μ||∞,

the distance of Theorem ``thm-LS-Lip`` with ``K = ||k_max||∞`` of the split's declared
envelopes (ζ in 1/time, D in 1/time, q dimensionless). A split evaluates 2·``n_pairs``
profiles, as version 3 did: ``2 n_pairs // (len(radii) + 1)`` members and their
partners. Two splits:

- ``"in-distribution"``: the base members are drawn from the paper's family on the
  paper's ranges (those of the train split, :func:`lsbench.data.families.sample_paper_family`),
  so the pairs are perturbations of members of the training distribution. There the
  theorem's hypothesis ``H > 1`` (eq. ``eq-int>1``) fails on the paper's ranges as a
  whole (``paper_hypothesis_value``, H ≈ 0.36), but it holds on each pair's own
  envelopes (:func:`lsbench.theory.local_constants`) for every pair of the suites' pair
  sets (``local_hypothesis_share`` = 1 up to radius 0.1: a local H is close to the base
  member's R0 > 1.2); the pair's own ``L1`` and ``L`` apply to it.
- ``"out-of-distribution"``: the widened domain on which the hypothesis holds globally
  (base fertility raised until ``H = hypothesis_value``,
  :func:`lsbench.theory.raised_fertility_domain`); ζ there runs far above the training
  maximum, so this split measures extrapolation as well.

Per pair the score is ``ρ = q̂ / q``, the approximator's quotient over the exact
operator's on the same pair (the distance cancels): 1 when the approximator is exactly
as sensitive as G_LS, 0 for a constant map; NaN where ``q = 0`` (not measured).

The ranked headline is the worst-case sensitivity, ``worst_sensitivity``: per member the
largest over the radii of the sensitivity factor ``s = exp|log ρ|`` = ``max(ρ, 1/ρ)``
(ρ clipped to ``[1e-6, 1e6]``), and the column its 95th percentile over members (kind
``"p95"``); the board's rank groups come from a paired Wilcoxon test on the per-member
values (the same members for every row of a seed), and rows within a group are ordered
by the P95. It is 1 for G_LS and 1.1 for 1.1 ζ at every radius. It is two-sided
because a one-sided P95 of ρ would rank a constant map (ρ = 0), and any map less
sensitive than G_LS, above G_LS itself; it is read at every radius because a map whose
error is small but rough looks exact at a large radius and is far off at a small one,
where a smooth map's ρ tends to the ratio of its directional derivative to G_LS's; and
it is not the adversarial quotient, which exists for differentiable rows only (shown
beside it, over the sharp constant: ``adversarial_over_sharp``).

Beside it: ``sensitivity_ratio``, the median ρ over all pairs (kind ``"median"``),
``sensitivity_ratio_p5`` / ``_p95`` its percentiles, ``log_sensitivity_error`` the median
of ``|log ρ|`` (ρ clipped as above; version 3's ranked column, now secondary: across
rows it follows the MAE),
and ``radius_profile``, whose series give per radius the median, P5 and P95 of ρ and
the P95 of ``s`` (its value: the largest of those P95 of ``s``).

What the theory says is reported beside it, not ranked: ``sharp_constant``, the largest
over the base members of the norm of G_LS's Fréchet derivative in the distance D
(:func:`lsbench.theory.sharp_constant`), Theorem 1's ``L1`` (eq. ``eq:L1``) and ``L``
(eq. ``eq-Lip-const``), and one estimator of each over the sharp constant,
``L1_over_sharp`` and ``L_over_sharp``: in distribution the median over the pairs of the
largest radius (the widest local domains the task draws) of the pair's local constant
over the sharp constant at its base member, like against like; out of distribution the
domain's constant over the domain's sharp constant. ``L1`` and ``L`` are the medians of
the same pairs' local constants in distribution. Differentiable approximators are also
attacked: projected sign-gradient ascent on the quotient from the worst random pairs,
each within its own radius and inside the split's envelopes; ``adversarial_quotient`` is
the largest quotient it finds. ``max_quotient`` and ``exact_max_quotient`` carry the
per-pair quotients (kinds ``"quotient"``, ``"exact_quotient"``).
"""

from __future__ import annotations

from dataclasses import dataclass
from itertools import pairwise
from typing import Annotated, Any, ClassVar

import numpy as np
from numpy.typing import NDArray
from pydantic import Field, field_validator

from lsbench.approximator import Approximator
from lsbench.components import Metric, PerCase
from lsbench.data.families import PARAM_NAMES, profiles_from_params, sample_paper_family
from lsbench.errors import HypothesisError
from lsbench.grid import AgeGrid, age_grid
from lsbench.operators import lotka_sharpe
from lsbench.ranges import PAPER_RANGES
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
from lsbench.theory import (
    Envelopes,
    lipschitz_constants,
    local_constants,
    paper_envelopes,
    raised_fertility_domain,
    sharp_constant,
)

__all__ = ["IN_DISTRIBUTION", "OUT_OF_DISTRIBUTION", "RADII", "RATIO_FLOOR",
           "LipschitzOptions", "LipschitzTask", "quotients", "sensitivity_factors",
           "sensitivity_ratios", "theorem_distance", "worst_over_radii"]

FloatArray = NDArray[np.float64]
IN_DISTRIBUTION = "in-distribution"
OUT_OF_DISTRIBUTION = "out-of-distribution"
# Three decades of scale. At 1e-4 of each range the exact |Δζ| is still >= 5.8e-8 on
# every suite pair (median 8e-5), far above the 5e-13 of label-grade maps, and an error
# of 1e-4 that is rough shows; at 1e-1 the partners reach the ranges' edges for a few
# members, but every pair's local H stays above 1.
RADII: tuple[float, ...] = (1e-4, 1e-3, 1e-2, 1e-1)
# A ratio below this (or above its inverse) counts as this: a constant map (ratio 0) then
# scores |log 1e-6| = 13.8 and a factor of 1e6, finite, and ranks below every map with
# any sensitivity.
RATIO_FLOOR = 1e-6
_QUANTILES = np.linspace(0.0, 1.0, 21)
_HUGE = 1e308  # an infinite L (past float64) is stored as this: a Metric is finite

# Reproduction tolerances (lsbench.tasks.Tolerance). A ratio |Δζ̂| / |Δζ| of label-grade
# maps moves by at most (1 + ratio) 2 δζ / |Δζ|, and so does the factor max(ρ, 1/ρ) near
# ρ = 1: with δζ = ZETA_ATOL and |Δζ| >= 5.8e-8 over the suites' pairs at the radii
# 1e-4 to 1e-1 (40, 80 and 400 members, both splits, seeds 0-2, n = 501; rounded down
# to 5e-8), 4e-5 for a ratio near 1, relative beyond. A learned model's ζ̂ moves by
# 2e-3 of its error, so its ratios by 2e-3 of its largest one.
_DZ_FLOOR = 5e-8
_R_ATOL = 4 * ZETA_ATOL / _DZ_FLOOR
_RATIO = Tolerance(rtol=_R_ATOL, atol=_R_ATOL, learned_rtol=LEARNED_RTOL,
                   why="(1 + r) 2 δζ / |Δζ| with |Δζ| >= 5e-8: 4e-5; learned: 2e-3 of its "
                       "own largest ratio")
_LOG_ERROR = Tolerance(atol=2 * _R_ATOL, learned_rtol=LEARNED_RTOL,
                       why="|log r| moves by δr / r: the ratio's tolerance with r >= 0.5 on "
                           "label-grade maps; learned: 2e-3 of its own value")
# A quotient |Δζ| / D moves by at most 2 δζ / D: with D >= 4.57e-5 over the same pairs
# (rounded down to 4e-5), 2.5e-8. A learned model's quotients by 2e-3 of its largest one.
_Q_ATOL = 2 * ZETA_ATOL / 4e-5
_QUOTIENT = Tolerance(rtol=LABEL_RTOL, atol=_Q_ATOL, learned_rtol=LEARNED_RTOL,
                      scale="{split}/max_quotient",
                      why="2 δζ / D with D >= 4e-5: 2.5e-8; learned: 2e-3 of its own max q")
_EXACT_QUOTIENT = Tolerance(rtol=LABEL_RTOL, atol=_Q_ATOL,
                            why="the exact operator's quotients: 2 δζ / D with D >= 4e-5, "
                                "whatever the approximator")
_RATIO_L1 = Tolerance(rtol=LABEL_RTOL, atol=_Q_ATOL / 2.4, learned_rtol=LEARNED_RTOL,
                      why="max q / L1: the quotient's tolerance over L1 (>= 2.47 on every "
                          "suite pair); learned: 2e-3 of its own value")
# Pairs over L1, a count: a pair within its quotient tolerance of L1 may cross it (the
# suites' quotients lie far below L1, so none is near).
_OVER_L1 = Tolerance(atol=1.0, why="a count: one pair within its tolerance of L1 may cross it")
# Sign-gradient ascent: a gradient component whose sign a tremor flips is one near zero,
# so it moves the quotient only to second order; the attack then follows a nearby path.
_ADVERSARIAL = Tolerance(rtol=1e-9, atol=_Q_ATOL, learned_rtol=LEARNED_RTOL,
                         why="sign-gradient ascent from the random pairs: a flipped sign is "
                             "a near-zero component; learned: 2e-3 of its own value")
# Theorem 1's constants, the sharp constant and H: quadratures at label-grade roots.
_CONSTANT = Tolerance(rtol=1e-9,
                      why="quadratures of envelopes and profiles at label-grade roots: "
                          "relative, a few ulps of the summed terms plus δζ A")
_SHARE = Tolerance(atol=0.007, why="a share of pairs: one pair of 150 whose local H is "
                                   "within rounding of 1 may flip")

_RATIO_HELP = ("per pair q̂ / q, the approximator's difference quotient over the exact "
               "operator's on the same pair (1: as sensitive as G_LS; 0: a constant map)")
_WORST_HELP = ("per base member, the largest over the radii of max(q̂/q, q/q̂), the factor "
               "by which the approximator's difference quotient departs from G_LS's; its "
               "95th percentile over members (1: G_LS; 1.1: 1.1 ζ): the paired test ranks "
               "by it")


class LipschitzOptions(TaskOptions):
    """Options of :class:`LipschitzTask` (``n``, ``A``: the suite's grid when unset;
    ``n_pairs`` is capped by the approximator's ``max_cases``)."""

    n_pairs: int = Field(400, ge=2, description="half the profiles each split evaluates "
                         "(capped by the spec's max_cases): 2 n_pairs // (len(radii) + 1) "
                         "base members, each with one partner per radius")
    radii: tuple[Annotated[float, Field(gt=0.0, le=1.0)], ...] = Field(
        RADII, min_length=1, description="a pair's largest parameter offset at each scale, "
        "as a fraction of each parameter's range (increasing)")
    hypothesis_value: float = Field(1.25, gt=1.0, description="Theorem 1's hypothesis H "
                                    "that the out-of-distribution domain is built to meet")
    n: Annotated[int, Field(ge=3)] | None = Field(None, description="grid points "
                                                  "(default: the suite's)")
    A: Annotated[float, Field(gt=0.0)] | None = Field(None, description="largest age "
                                                      "(default: the suite's)")
    adversarial_pairs: int = Field(8, ge=0, description="worst random pairs per split the "
                                   "gradient search starts from (differentiable approximators)")
    adversarial_steps: int = Field(25, ge=0, description="sign-gradient ascent steps")
    batch_size: int = Field(1000, ge=1, description="cases per predict call")

    @field_validator("radii")
    @classmethod
    def _increasing(cls, radii: tuple[float, ...]) -> tuple[float, ...]:
        if any(b <= a for a, b in pairwise(radii)):
            raise ValueError(f"radii must increase strictly, got {list(radii)}")
        return radii


def theorem_distance(k: FloatArray, mu: FloatArray, k_t: FloatArray, mu_t: FloatArray,
                     k_max_sup: float, A: float) -> FloatArray:
    """``D = ||k̃ − k||∞ + ||k_max||∞ A ||μ̃ − μ||∞`` of Theorem 1, shape (...) from (..., n)."""
    return np.asarray(np.max(np.abs(k_t - k), axis=-1)
                      + k_max_sup * A * np.max(np.abs(mu_t - mu), axis=-1), dtype=np.float64)


def quotients(zeta: FloatArray, zeta_t: FloatArray, distance: FloatArray) -> FloatArray:
    """``|ζ̃ − ζ| / D`` for each pair, any shape."""
    return np.asarray(np.abs(zeta_t - zeta) / distance, dtype=np.float64)


def sensitivity_ratios(hat: FloatArray, exact: FloatArray) -> FloatArray:
    """Per pair ``q̂ / q`` (any shape, from two quotient arrays of it); NaN where ``q = 0``."""
    out = np.full(exact.shape, np.nan)
    np.divide(hat, exact, out=out, where=exact > 0)
    return out


def sensitivity_factors(ratios: FloatArray) -> FloatArray:
    """Per pair ``max(ρ, 1/ρ) = exp|log ρ|`` with ρ clipped to ``[RATIO_FLOOR, 1/RATIO_FLOOR]``
    (any shape; NaN stays NaN): how many times more, or less, sensitive than G_LS."""
    with np.errstate(invalid="ignore"):
        clipped = np.clip(ratios, RATIO_FLOOR, 1.0 / RATIO_FLOOR)
    return np.asarray(np.exp(np.abs(np.log(clipped))), dtype=np.float64)


def worst_over_radii(factors: FloatArray) -> FloatArray:
    """Per member the largest factor over the radii, (B,) from (R, B); NaN only where
    no radius was measured."""
    finite = np.isfinite(factors)
    worst = np.max(np.where(finite, factors, -np.inf), axis=0)
    return np.asarray(np.where(finite.any(axis=0), worst, np.nan), dtype=np.float64)


@dataclass(frozen=True)
class _Pairs:
    """One split's pairs: base profiles (B, n), partners (R, B, n) at ``radii`` (R,), the
    split's envelopes and the distance's ``K``."""

    split: str
    k: FloatArray
    mu: FloatArray
    k_t: FloatArray
    mu_t: FloatArray
    radii: tuple[float, ...]
    envelopes: Envelopes
    k_max_sup: float
    A: float

    @property
    def distance(self) -> FloatArray:
        """``D`` of every pair, shape (R, B)."""
        return theorem_distance(self.k, self.mu, self.k_t, self.mu_t, self.k_max_sup, self.A)


def _draw(grid: AgeGrid, count: int, radii: tuple[float, ...], seed: int,
          ranges: dict[str, tuple[float, float]]
          ) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
    """``count`` family members on ``ranges`` (profiles (count, n)) and their partners
    (R, count, n): one direction per member, scaled to at most ``r`` of each range for
    each radius ``r`` (the partner clipped to the ranges)."""
    base = sample_paper_family(count, seed, grid, ranges=ranges).params
    lo = np.array([ranges[name][0] for name in PARAM_NAMES])
    hi = np.array([ranges[name][1] for name in PARAM_NAMES])
    # Version 3's stream: the first members' directions are its offsets, scaled.
    direction = np.random.default_rng([seed, 1]).uniform(-1.0, 1.0, base.shape)
    partners = np.clip(base + np.multiply.outer(np.asarray(radii), (hi - lo) * direction),
                       lo, hi)
    k, mu, _ = profiles_from_params(base, grid)
    k_t, mu_t, _ = profiles_from_params(partners.reshape(-1, base.shape[1]), grid)
    shape = (len(radii), count, grid.n)
    return k, mu, k_t.reshape(shape), mu_t.reshape(shape)


def _in_distribution_seed(seed: int) -> int:
    # Its own stream: the out-of-distribution split keeps version 2's draws for `seed`.
    return int(np.random.SeedSequence([seed, 2]).generate_state(1)[0])


def _members(count: int, radii: tuple[float, ...]) -> int:
    """Base members for ``count`` pairs' worth of profiles (2 count): at least 2."""
    return max(2 * count // (len(radii) + 1), 2)


def _splits(grid: AgeGrid, members: int, radii: tuple[float, ...], seed: int,
            hypothesis_value: float) -> tuple[_Pairs, _Pairs, float]:
    """The in- and out-of-distribution pairs of ``members`` base members, and the raised
    domain's k_base shift."""
    paper = paper_envelopes(grid)
    ind = _Pairs(IN_DISTRIBUTION, *_draw(grid, members, radii, _in_distribution_seed(seed),
                                         dict(PAPER_RANGES)),
                 radii=radii, envelopes=paper, k_max_sup=float(paper.k_max.max()), A=grid.A)
    domain = raised_fertility_domain(grid, hypothesis_value=hypothesis_value)
    ood = _Pairs(OUT_OF_DISTRIBUTION, *_draw(grid, members, radii, seed, domain.ranges),
                 radii=radii, envelopes=domain.envelopes,
                 k_max_sup=domain.constants.k_max_sup, A=grid.A)
    return ind, ood, domain.shift


def _spec(name: str, title: str, help: str, tolerance: Tolerance, **kw: Any) -> MetricSpec:
    return MetricSpec(name, title, help=help, tolerance=tolerance, **kw)


def _declared() -> tuple[MetricSpec, ...]:
    ind, hidden, none = IN_DISTRIBUTION, {"board": False}, {"better": "none"}
    return (
        _spec("worst_sensitivity", "worst q̂/q factor (P95)", _WORST_HELP, _RATIO,
              primary=True, split=ind, other_splits=True, headline=20,
              headline_title="Lipschitz worst-case sensitivity (P95 over members of "
                             "max(q̂/q, q/q̂) at the worst radius)",
              rank_test="wilcoxon"),
        _spec("sensitivity_ratio", "median q̂/q", _RATIO_HELP + "; median over the pairs "
              "of every radius", _RATIO, split=ind, other_splits=True, headline=21,
              headline_title="Lipschitz sensitivity (median q̂/q)", **none),
        _spec("adversarial_over_sharp", "adversarial max q̂ / sharp",
              "largest quotient the gradient search finds (differentiable approximators), "
              "over the operator's sharp constant: above 1, more sensitive than G_LS can "
              "be near the members", _ADVERSARIAL, split=ind, **none),
        _spec("log_sensitivity_error", "median |log q̂/q|",
              "median over the pairs of every radius of |log q̂/q|, q̂/q clipped to "
              "[1e-6, 1e6] (0 for G_LS; 13.8 for a constant map); version 3's ranked "
              "column, which follows the MAE",
              _LOG_ERROR, split=ind),
        _spec("sensitivity_ratio_p5", "P5 q̂/q", "5th percentile of the per-pair q̂/q "
              "(every radius)", _RATIO, split=ind, **none),
        _spec("sensitivity_ratio_p95", "P95 q̂/q", "95th percentile of the per-pair q̂/q "
              "(every radius)", _RATIO, split=ind, **none),
        _spec("radius_profile", "largest P95 factor over radii", "per radius (series "
              "'radius'): the median, P5 and P95 of q̂/q and the P95 of max(q̂/q, q/q̂); "
              "the value is the largest of the last", _RATIO, **none, **hidden),
        _spec("adversarial_quotient", "adversarial max q̂",
              "largest quotient the gradient search finds (differentiable approximators); "
              "to be read against the operator's sharp constant", _ADVERSARIAL, split=ind,
              **none, **hidden),
        _spec("sharp_constant", "sharp constant", "the operator's sharp local Lipschitz "
              "constant: max over the base members of its Fréchet derivative's norm",
              _CONSTANT, **none, **hidden),
        _spec("L1", "L1", "Theorem 1's L1 (eq:L1; in distribution: median of the local L1 "
              "of the pairs at the largest radius)", _CONSTANT, **none, **hidden),
        _spec("L", "L", "Theorem 1's L (eq-Lip-const; in distribution: median of the local "
              "L of the pairs at the largest radius)", _CONSTANT, **none, **hidden),
        _spec("L1_over_sharp", "L1 / sharp constant", "how far Theorem 1's L1 is above the "
              "operator's sharp constant, the one estimator of it: in distribution the "
              "median over the pairs at the largest radius of the pair's local L1 over the "
              "sharp constant at its base member; out of distribution the domain's L1 over "
              "its sharp constant", _CONSTANT, **none, **hidden),
        _spec("L_over_sharp", "L / sharp constant", "how far Theorem 1's L is above the "
              "operator's sharp constant, estimated as L1_over_sharp is", _CONSTANT,
              **none, **hidden),
        _spec("paper_hypothesis_value", "paper's hypothesis value", "H of eq-int>1 on the "
              "paper's ranges", _CONSTANT, **none, **hidden),
        _spec("local_hypothesis_share", "pairs with local H > 1", "share of pairs (every "
              "radius) whose own envelopes meet Theorem 1's hypothesis", _SHARE,
              style="fraction", **none, **hidden),
        _spec("hypothesis_value", "hypothesis value", "H of the widened domain", _CONSTANT,
              **none, **hidden),
        _spec("k_base_shift", "k base shift", "how far the widened domain raises k_base",
              _CONSTANT, **none, **hidden),
        _spec("max_quotient", "max q̂", "largest approximator quotient", _QUOTIENT,
              **hidden),
        _spec("exact_max_quotient", "exact max q", "largest exact quotient",
              _EXACT_QUOTIENT, **none, **hidden),
        _spec("ratio_to_L1", "max q̂ / L1", "largest quotient over the (pair's) L1",
              _RATIO_L1, **hidden),
        _spec("violations", "pairs over L1", "pairs whose approximator quotient exceeds "
              "the (pair's) L1", _OVER_L1, style="count", **hidden),
        _spec("exact_violations", "exact pairs over L1", "pairs whose exact quotient "
              "exceeds the (pair's) L1", _OVER_L1, style="count", **hidden),
        _spec("quotient_quantiles", "median q̂ (quantiles)", "quantiles of q̂ and q",
              _QUOTIENT, **none, **hidden),
    )


class LipschitzTask(TaskBase[LipschitzOptions]):
    """Sensitivity of the approximator against G_LS on nearby pairs at several radii
    (module docstring)."""

    name: ClassVar[str] = "lipschitz"
    version: ClassVar[str] = "4"
    Options: ClassVar[type[TaskOptions]] = LipschitzOptions
    metrics: ClassVar[tuple[MetricSpec, ...]] = _declared()
    notes: ClassVar[tuple[str, ...]] = (
        "Ranked by the worst-case sensitivity: per base member, the largest over the "
        "radii (by default 1e-4, 1e-3, 1e-2 and 1e-1 of each parameter's range) of "
        "max(q̂/q, q/q̂); the column is its 95th percentile over members (1 for G_LS, "
        "whose own is {in-distribution/worst_sensitivity:.3g} here; 1.1 for 1.1 ζ at "
        "every radius), the rank groups come from a paired Wilcoxon test on the "
        "per-member values, and rows in one group are ordered by the column. Two-sided, "
        "so that a map less sensitive than G_LS (a constant map at the extreme) does not "
        "rank above it; over radii, so that an error that is small but rough, invisible "
        "at the largest radius, counts at the smallest; and on random pairs, so that "
        "every row is ranked (the adversarial quotient exists for differentiable rows "
        "only: it is shown over the sharp constant). The median q̂/q is beside it.",
        "Theorem 1's L1 is {in-distribution/L1_over_sharp:.2f}× the operator's sharp "
        "local constant on the in-distribution pairs and "
        "{out-of-distribution/L1_over_sharp:.0f}× on the widened domain (L1_over_sharp: "
        "in distribution the median over the pairs at the largest radius of the pair's "
        "local L1 over the sharp constant at its member); its L (eq-Lip-const) is "
        "{in-distribution/L:.3g} in distribution, {in-distribution/L_over_sharp:.3g}× "
        "the sharp constant by the same estimator.",
        "The sharp constant (norm of G_LS's Fréchet derivative) is "
        "{in-distribution/sharp_constant:.2f} in distribution and "
        "{out-of-distribution/sharp_constant:.2f} out of it: read the adversarial "
        "quotient against it.",
        "On the paper's ranges H = {in-distribution/paper_hypothesis_value:.2f} < 1: the "
        "paper's own data fall outside its theorem's hypothesis; each in-distribution "
        "pair's own envelopes meet it for {in-distribution/local_hypothesis_share:.0%} of "
        "the pairs, and their local constants apply.",
    )

    def run(self, approximator: Approximator, context: TaskContext, seed: int) -> list[Metric]:
        opts = self.options
        grid = age_grid(opts.A if opts.A is not None else context.suite.dataset.A,
                        opts.n if opts.n is not None else context.suite.dataset.n)
        count = max(min(opts.n_pairs, context.approximator.max_cases or opts.n_pairs), 2)
        ind, ood, shift = _splits(grid, _members(count, opts.radii), opts.radii, seed,
                                  opts.hypothesis_value)
        metrics = self._split(approximator, ind, grid, seed)
        metrics += self._split(approximator, ood, grid, seed)
        return [*metrics, _metric("k_base_shift", shift, OUT_OF_DISTRIBUTION),
                _metric("paper_hypothesis_value", _paper_h(grid), IN_DISTRIBUTION)]

    def _split(self, approximator: Approximator, pairs: _Pairs, grid: AgeGrid,
               seed: int) -> list[Metric]:
        distance = pairs.distance
        n = grid.n
        every_k = np.concatenate([pairs.k, pairs.k_t.reshape(-1, n)])
        every_mu = np.concatenate([pairs.mu, pairs.mu_t.reshape(-1, n)])
        members = pairs.k.shape[0]
        exact_all = lotka_sharpe(every_k, every_mu, grid)
        hat_all = self._predict(approximator, every_k, every_mu, grid)
        zeta = exact_all[:members]

        def per_pair(values: FloatArray) -> FloatArray:
            # (R, B): each partner's value against its member's.
            return quotients(values[:members], values[members:].reshape(distance.shape),
                             distance)

        exact, hat = per_pair(exact_all), per_pair(hat_all)
        sharp = sharp_constant(pairs.k, pairs.mu, grid, pairs.k_max_sup, zeta=zeta)
        metrics = _sensitivity(pairs, hat, exact, seed)
        metrics += _quotient_metrics(pairs.split, hat.ravel(), exact.ravel(), seed)
        metrics += _theory(pairs, grid, hat, exact, sharp)
        opts = self.options
        if "differentiable" in approximator.tags and opts.adversarial_pairs:
            worst = np.argsort(hat.ravel())[::-1][: opts.adversarial_pairs]
            at_radius, member = np.unravel_index(worst, hat.shape)
            attacked = _adversarial(approximator, pairs, grid, at_radius, member,
                                    opts.adversarial_steps)
            best = float(attacked.max())
            metrics += [_metric("adversarial_quotient", best, pairs.split),
                        _metric("adversarial_over_sharp", best / float(sharp.max()),
                                pairs.split)]
        return metrics

    def _predict(self, approximator: Approximator, k: FloatArray, mu: FloatArray,
                 grid: AgeGrid) -> FloatArray:
        return np.concatenate([
            checked_predict(approximator, k[part], mu[part], grid.a)
            for part in batches(k.shape[0], self.options.batch_size)
        ])


def _sensitivity(pairs: _Pairs, hat: FloatArray, exact: FloatArray,
                 seed: int) -> list[Metric]:
    """The per-pair ratios q̂/q ((R, B) in, pooled radius by radius), their log error, the
    per-member worst factor over the radii and the per-radius profile."""
    split = pairs.split
    ratio = sensitivity_ratios(hat, exact)
    factor = sensitivity_factors(ratio)
    worst = worst_over_radii(factor)
    log_error = np.log(factor)  # |log ρ| with ρ clipped; NaN stays NaN
    flat = ratio.ravel()
    measured = flat[np.isfinite(flat)]

    def per_case(name: str, value: float, kind: str, values: FloatArray,
                 better: str = "none") -> Metric:
        return Metric(name=name, value=value, unit="1", split=split, better=better,  # type: ignore[arg-type]
                      per_case=PerCase.encode(kind, values, seed))

    # A series is finite: a radius without one measured pair (every q = 0) is left out.
    seen = [i for i, row in enumerate(ratio) if np.isfinite(row).any()]
    profile = {"radius": tuple(float(pairs.radii[i]) for i in seen),
               "median": _each(ratio[seen], 50.0), "p5": _each(ratio[seen], 5.0),
               "p95": _each(ratio[seen], 95.0), "factor_p95": _each(factor[seen], 95.0),
               "pairs": tuple(float(np.isfinite(ratio[i]).sum()) for i in seen)}
    return [
        per_case("worst_sensitivity", float(np.percentile(worst[np.isfinite(worst)], 95)),
                 "p95", worst, better="lower"),
        per_case("sensitivity_ratio", float(np.median(measured)), "median", flat),
        per_case("log_sensitivity_error",
                 float(np.median(log_error.ravel()[np.isfinite(flat)])), "median",
                 log_error.ravel(), better="lower"),
        per_case("sensitivity_ratio_p5", float(np.percentile(measured, 5)), "p5", flat),
        per_case("sensitivity_ratio_p95", float(np.percentile(measured, 95)), "p95", flat),
        _metric("radius_profile", max(profile["factor_p95"]), split, series=profile),
    ]


def _each(values: FloatArray, percent: float) -> tuple[float, ...]:
    """The ``percent`` percentile of each row's finite values ((R, B) in, R floats; every
    row has one)."""
    return tuple(float(np.percentile(row[np.isfinite(row)], percent)) for row in values)


def _quotient_metrics(split: str, hat: FloatArray, exact: FloatArray,
                      seed: int) -> list[Metric]:
    """Version 2's quotients (per pair, (R B,)), for continuity and the quotient figure."""
    return [
        Metric(name="max_quotient", value=float(hat.max()), unit="1", split=split,
               per_case=PerCase.encode("quotient", hat, seed)),
        Metric(name="exact_max_quotient", value=float(exact.max()), unit="1", split=split,
               better="none", per_case=PerCase.encode("exact_quotient", exact, seed)),
        _metric("quotient_quantiles", float(np.median(hat)), split,
                series={"q": tuple(_QUANTILES.tolist()),
                        "quotient": tuple(np.quantile(hat, _QUANTILES)),
                        "exact": tuple(np.quantile(exact, _QUANTILES))}),
    ]


def _theory(pairs: _Pairs, grid: AgeGrid, hat: FloatArray, exact: FloatArray,
            sharp: FloatArray) -> list[Metric]:
    """Theorem 1's constants (local in distribution, global out of it) against the
    sharp constant, and the pairs over L1. ``hat``, ``exact``: (R, B); ``sharp``: (B,)."""
    split = pairs.split
    radii, members = hat.shape
    if split == IN_DISTRIBUTION:
        local = local_constants(np.broadcast_to(pairs.k, pairs.k_t.shape).reshape(
                                    radii * members, -1),
                                np.broadcast_to(pairs.mu, pairs.mu_t.shape).reshape(
                                    radii * members, -1),
                                pairs.k_t.reshape(radii * members, -1),
                                pairs.mu_t.reshape(radii * members, -1), grid)
        held = local.holds.reshape(hat.shape)
        L1, L = local.L1.reshape(hat.shape), local.L.reshape(hat.shape)
        # The one estimator of L1 / sharp (and L / sharp): like against like, each pair
        # of the widest local domains its own constant over the sharp constant at its
        # member, then the median.
        widest = held[-1]
        L1_widest, L_widest = L1[-1, widest], L[-1, widest]
        L1_value = float(np.median(L1_widest)) if widest.any() else np.nan
        L_value = float(np.median(L_widest)) if widest.any() else np.nan
        with np.errstate(over="ignore"):
            L1_over = float(np.median(L1_widest / sharp[widest])) if widest.any() else np.nan
            L_over = float(np.median(L_widest / sharp[widest])) if widest.any() else np.nan
        extra = [_metric("local_hypothesis_share", float(held.mean()), split)]
    else:
        constants = lipschitz_constants(pairs.envelopes)
        held = np.ones(hat.shape, dtype=bool)
        L1, L = np.full(hat.shape, constants.L1), np.full(hat.shape, constants.L)
        L1_value, L_value = constants.L1, constants.L
        L1_over = constants.L1 / float(sharp.max())
        L_over = constants.L / float(sharp.max())
        extra = [_metric("hypothesis_value", constants.hypothesis_value, split)]
    extra.append(_metric("sharp_constant", float(sharp.max()), split))
    if not held.any():
        return extra
    constants_shown = [
        _metric(name, _finite(value), split)
        for name, value in (("L1", L1_value), ("L", L_value), ("L1_over_sharp", L1_over),
                            ("L_over_sharp", L_over)) if not np.isnan(value)]
    return [*extra, *constants_shown,
        _metric("ratio_to_L1", float(np.max(hat[held] / L1[held])), split, better="lower"),
        _metric("violations", float(np.sum(hat[held] > L1[held])), split, better="lower"),
        _metric("exact_violations", float(np.sum(exact[held] > L1[held])), split,
                better="lower"),
    ]


def _finite(value: float) -> float:
    return value if np.isfinite(value) else _HUGE


def _paper_h(grid: AgeGrid) -> float:
    try:
        return lipschitz_constants(paper_envelopes(grid)).hypothesis_value
    except HypothesisError as exc:
        # The finding: the paper's ranges violate the hypothesis (H ≈ 0.36 < 1).
        return float(exc.value)


def _metric(name: str, value: float, split: str, *, better: str = "none",
            series: dict[str, tuple[float, ...]] | None = None) -> Metric:
    return Metric(name=name, value=value, unit="1", split=split, better=better,  # type: ignore[arg-type]
                  series=series)


def _adversarial(approximator: Approximator, pairs: _Pairs, grid: AgeGrid,
                 at_radius: NDArray[np.intp], member: NDArray[np.intp],
                 steps: int) -> FloatArray:
    """Quotients after projected sign-gradient ascent on ``|ζ̂(x + δ) − ζ̂(x)| / D(δ)``.

    Starts from the chosen pairs' offsets ``δ = partner − base`` (partner ``at_radius``
    of base ``member``, each (P,)) and keeps δ inside the split's envelopes and within
    the pair's own radius times the envelope width at each age. Returns the best
    quotient seen for each pair, (P,), so the attack never reports less than its
    starting pair.
    """
    import torch

    env = pairs.envelopes

    def tensor(x: FloatArray) -> Any:
        return torch.tensor(np.array(x, dtype=np.float64))

    lo_k, hi_k, lo_m, hi_m = (tensor(x) for x in (env.k_min, env.k_max, env.mu_min, env.mu_max))
    k0, m0 = tensor(pairs.k[member]), tensor(pairs.mu[member])
    a = tensor(grid.a)
    radius = tensor(np.asarray(pairs.radii)[at_radius])[:, None]
    reach_k, reach_m = radius * (hi_k - lo_k), radius * (hi_m - lo_m)
    dk = tensor(pairs.k_t[at_radius, member]) - k0
    dm = tensor(pairs.mu_t[at_radius, member]) - m0
    with torch.no_grad():
        base = approximator.torch_forward(k0, m0, a).reshape(-1)

    def project(dk: Any, dm: Any) -> tuple[Any, Any]:
        dk = torch.maximum(torch.minimum(dk, reach_k), -reach_k)
        dm = torch.maximum(torch.minimum(dm, reach_m), -reach_m)
        dk = torch.minimum(torch.maximum(k0 + dk, lo_k), hi_k) - k0
        dm = torch.minimum(torch.maximum(m0 + dm, lo_m), hi_m) - m0
        return dk, dm

    def distance(dk: Any, dm: Any) -> Any:
        return dk.abs().amax(-1) + pairs.k_max_sup * pairs.A * dm.abs().amax(-1)

    dk, dm = project(dk, dm)
    step_k, step_m = reach_k / max(steps, 1), reach_m / max(steps, 1)
    best = torch.zeros(k0.shape[0], dtype=torch.float64)
    for _ in range(steps + 1):
        dk = dk.detach().requires_grad_(True)
        dm = dm.detach().requires_grad_(True)
        moved = approximator.torch_forward(k0 + dk, m0 + dm, a).reshape(-1)
        quotient = (moved - base).abs() / distance(dk, dm)
        best = torch.maximum(best, quotient.detach())
        grad_k, grad_m = torch.autograd.grad(quotient.sum(), (dk, dm))
        with torch.no_grad():
            dk, dm = project(dk + step_k * grad_k.sign(), dm + step_m * grad_m.sign())
    return np.asarray(best.numpy(), dtype=np.float64)
