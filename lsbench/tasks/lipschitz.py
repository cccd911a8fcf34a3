"""The Lipschitz task: the approximator's sensitivity against the exact operator's.

Pairs ``(k, μ), (k̃, μ̃)`` are family members whose 13 parameters differ by at most
``radius`` of each parameter's range (clipped to the ranges). For a map P the quotient is

    q = |P(k̃, μ̃) − P(k, μ)| / D,   D = ||k̃ − k||∞ + K A ||μ̃ − μ||∞,

the distance of Theorem ``thm-LS-Lip`` with ``K = ||k_max||∞`` of the split's declared
envelopes (ζ in 1/time, D in 1/time, q dimensionless). Two splits:

- ``"in-distribution"``: the base members are drawn from the paper's family on the
  paper's ranges (those of the train split, :func:`lsbench.data.families.sample_paper_family`),
  so the pairs are small perturbations of members of the training distribution. There
  the theorem's hypothesis ``H > 1`` (eq. ``eq-int>1``) fails on the paper's ranges as
  a whole (``paper_hypothesis_value``, H ≈ 0.36), but it holds on each pair's own
  envelopes (:func:`lsbench.theory.local_constants`) for every pair of the suites'
  pair sets (``local_hypothesis_share`` = 1 at radius 0.05: a local H is close to the
  base member's R0 > 1.2); the pair's own ``L1`` and ``L`` apply to it, and ``L1``, ``L``
  report their medians over the pairs where the local hypothesis holds.
- ``"out-of-distribution"``: the widened domain on which the hypothesis holds globally
  (base fertility raised until ``H = hypothesis_value``,
  :func:`lsbench.theory.raised_fertility_domain`); ζ there runs far above the training
  maximum, so this split measures extrapolation as well.

The primary score is per pair ``q̂ / q``, the approximator's quotient over the exact
operator's on the same pair (the distance cancels): 1 when the approximator is exactly
as sensitive as G_LS, 0 for a constant map. ``sensitivity_ratio`` is its median (kind
``"median"``), ``sensitivity_ratio_p5`` / ``_p95`` its 5th and 95th percentiles, and
``log_sensitivity_error`` the median of ``|log max(q̂/q, 1e-6)|`` (a constant map gets
``|log 1e-6| = 13.8``): the board ranks by a paired Wilcoxon test on the latter. A pair
whose exact quotient is 0 is not measured (NaN).

What the theory says is reported beside it, not ranked: ``sharp_constant``, the largest
over the pairs' base members of the norm of G_LS's Fréchet derivative in the distance D
(:func:`lsbench.theory.sharp_constant`), Theorem 1's ``L1`` and ``L``, and
``L1_over_sharp`` (the out-of-distribution L1 over the sharp constant; in distribution
the median over pairs of each pair's local L1 over the sharp constant at its base). Differentiable
approximators are also attacked: projected sign-gradient ascent on the quotient from
the worst random pairs, inside the split's envelopes; ``adversarial_quotient`` is the
largest quotient it finds, to be read against ``sharp_constant``. ``max_quotient`` and
``exact_max_quotient`` carry the per-pair quotients (kinds ``"quotient"``,
``"exact_quotient"``), as in version 2.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Annotated, Any, ClassVar

import numpy as np
from numpy.typing import NDArray
from pydantic import Field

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

__all__ = ["IN_DISTRIBUTION", "OUT_OF_DISTRIBUTION", "RATIO_FLOOR", "LipschitzOptions",
           "LipschitzTask", "quotients", "sensitivity_ratios", "theorem_distance"]

FloatArray = NDArray[np.float64]
IN_DISTRIBUTION = "in-distribution"
OUT_OF_DISTRIBUTION = "out-of-distribution"
# A ratio below this counts as this in the log error: a constant map (ratio 0) then
# scores |log 1e-6| = 13.8, finite, and ranks below every map with any sensitivity.
RATIO_FLOOR = 1e-6
_QUANTILES = np.linspace(0.0, 1.0, 21)
_HUGE = 1e308  # an infinite L (past float64) is stored as this: a Metric is finite

# Reproduction tolerances (lsbench.tasks.Tolerance). A ratio |Δζ̂| / |Δζ| of label-grade
# maps moves by at most (1 + ratio) 2 δζ / |Δζ|: with δζ = ZETA_ATOL and |Δζ| >= 8.7e-6
# over the suites' pairs at radius 0.05 (200 and 1000 pairs, both splits, seeds 0-2;
# rounded down to 1e-6), 2e-6 for a ratio near 1, relative beyond. A learned model's ζ̂
# moves by 2e-3 of its error, so its ratios by 2e-3 of its largest one.
_DZ_FLOOR = 1e-6
_R_ATOL = 4 * ZETA_ATOL / _DZ_FLOOR
_RATIO = Tolerance(rtol=_R_ATOL, atol=_R_ATOL, learned_rtol=LEARNED_RTOL,
                   why="(1 + r) 2 δζ / |Δζ| with |Δζ| >= 1e-6: 2e-6; learned: 2e-3 of its "
                       "own largest ratio")
_LOG_ERROR = Tolerance(atol=2 * _R_ATOL, learned_rtol=LEARNED_RTOL,
                       why="|log r| moves by δr / r: the ratio's tolerance with r >= 0.5 on "
                           "label-grade maps; learned: 2e-3 of its own value")
# A quotient |Δζ| / D moves by at most 2 δζ / D: with D >= 0.0229 over the same pairs
# (rounded down to 0.02), 5e-11. A learned model's quotients by 2e-3 of its largest quotient.
_Q_ATOL = 2 * ZETA_ATOL / 0.02
_QUOTIENT = Tolerance(rtol=LABEL_RTOL, atol=_Q_ATOL, learned_rtol=LEARNED_RTOL,
                      scale="{split}/max_quotient",
                      why="2 δζ / D with D >= 0.02: 5e-11; learned: 2e-3 of its own max q")
_EXACT_QUOTIENT = Tolerance(rtol=LABEL_RTOL, atol=_Q_ATOL,
                            why="the exact operator's quotients: 2 δζ / D with D >= 0.02, "
                                "whatever the approximator")
_RATIO_L1 = Tolerance(rtol=LABEL_RTOL, atol=_Q_ATOL / 2.5, learned_rtol=LEARNED_RTOL,
                      why="max q / L1: the quotient's tolerance over L1 (>= 2.66 on every "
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
_SHARE = Tolerance(atol=0.005, why="a share of pairs: one pair of 200 whose local H is "
                                   "within rounding of 1 may flip")

_RATIO_HELP = ("per pair q̂ / q, the approximator's difference quotient over the exact "
               "operator's on the same pair (1: as sensitive as G_LS; 0: a constant map)")


class LipschitzOptions(TaskOptions):
    """Options of :class:`LipschitzTask` (``n``, ``A``: the suite's grid when unset;
    ``n_pairs`` is capped by the approximator's ``max_cases``)."""

    n_pairs: int = Field(400, ge=2, description="random pairs per split (capped by the "
                         "spec's max_cases)")
    radius: float = Field(0.05, gt=0.0, le=1.0, description="a pair's largest parameter "
                          "offset, as a fraction of each parameter's range")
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


def theorem_distance(k: FloatArray, mu: FloatArray, k_t: FloatArray, mu_t: FloatArray,
                     k_max_sup: float, A: float) -> FloatArray:
    """``D = ||k̃ − k||∞ + ||k_max||∞ A ||μ̃ − μ||∞`` of Theorem 1, shape (B,) from (B, n)."""
    return np.asarray(np.max(np.abs(k_t - k), axis=-1)
                      + k_max_sup * A * np.max(np.abs(mu_t - mu), axis=-1), dtype=np.float64)


def quotients(zeta: FloatArray, zeta_t: FloatArray, distance: FloatArray) -> FloatArray:
    """``|ζ̃ − ζ| / D`` for each pair, shape (B,)."""
    return np.asarray(np.abs(zeta_t - zeta) / distance, dtype=np.float64)


def sensitivity_ratios(hat: FloatArray, exact: FloatArray) -> FloatArray:
    """Per pair ``q̂ / q`` (shape (B,) from two (B,) quotient arrays); NaN where ``q = 0``."""
    out = np.full(exact.shape, np.nan)
    np.divide(hat, exact, out=out, where=exact > 0)
    return out


@dataclass(frozen=True)
class _Pairs:
    """One split's pairs (profiles (B, n)), its envelopes and the distance's ``K``."""

    split: str
    k: FloatArray
    mu: FloatArray
    k_t: FloatArray
    mu_t: FloatArray
    envelopes: Envelopes
    k_max_sup: float
    A: float

    @property
    def distance(self) -> FloatArray:
        return theorem_distance(self.k, self.mu, self.k_t, self.mu_t, self.k_max_sup, self.A)


def _draw(grid: AgeGrid, count: int, radius: float, seed: int,
          ranges: dict[str, tuple[float, float]]
          ) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
    """``count`` pairs of family members on ``ranges`` whose parameters differ by at most
    ``radius`` of each range (the partner clipped to the ranges)."""
    base = sample_paper_family(count, seed, grid, ranges=ranges).params
    lo = np.array([ranges[name][0] for name in PARAM_NAMES])
    hi = np.array([ranges[name][1] for name in PARAM_NAMES])
    rng = np.random.default_rng([seed, 1])
    step = radius * (hi - lo) * rng.uniform(-1.0, 1.0, base.shape)
    partner = np.clip(base + step, lo, hi)
    k, mu, _ = profiles_from_params(base, grid)
    k_t, mu_t, _ = profiles_from_params(partner, grid)
    return k, mu, k_t, mu_t


def _in_distribution_seed(seed: int) -> int:
    # Its own stream: the out-of-distribution split keeps version 2's draws for `seed`.
    return int(np.random.SeedSequence([seed, 2]).generate_state(1)[0])


def _splits(grid: AgeGrid, count: int, radius: float, seed: int,
            hypothesis_value: float) -> tuple[_Pairs, _Pairs, float]:
    """The in- and out-of-distribution pairs, and the raised domain's k_base shift."""
    paper = paper_envelopes(grid)
    ind = _Pairs(IN_DISTRIBUTION, *_draw(grid, count, radius, _in_distribution_seed(seed),
                                         dict(PAPER_RANGES)),
                 envelopes=paper, k_max_sup=float(paper.k_max.max()), A=grid.A)
    domain = raised_fertility_domain(grid, hypothesis_value=hypothesis_value)
    ood = _Pairs(OUT_OF_DISTRIBUTION, *_draw(grid, count, radius, seed, domain.ranges),
                 envelopes=domain.envelopes, k_max_sup=domain.constants.k_max_sup,
                 A=grid.A)
    return ind, ood, domain.shift


def _spec(name: str, title: str, help: str, tolerance: Tolerance, **kw: Any) -> MetricSpec:
    return MetricSpec(name, title, help=help, tolerance=tolerance, **kw)


def _declared() -> tuple[MetricSpec, ...]:
    ind, hidden, none = IN_DISTRIBUTION, {"board": False}, {"better": "none"}
    return (
        _spec("sensitivity_ratio", "median q̂/q", _RATIO_HELP + "; median over pairs", _RATIO,
              primary=True, split=ind, other_splits=True, headline=20,
              headline_title="Lipschitz sensitivity (median q̂/q)", rank_test="wilcoxon",
              rank_on="log_sensitivity_error", **none),
        _spec("log_sensitivity_error", "median |log q̂/q|",
              "median over pairs of |log max(q̂/q, 1e-6)| (0 for G_LS; 13.8 for a "
              "constant map): the paired test ranks by it", _LOG_ERROR, split=ind,
              other_splits=True, headline=21,
              headline_title="Lipschitz log sensitivity error"),
        _spec("sensitivity_ratio_p5", "P5 q̂/q", "5th percentile of the per-pair q̂/q",
              _RATIO, split=ind, **none),
        _spec("sensitivity_ratio_p95", "P95 q̂/q", "95th percentile of the per-pair q̂/q",
              _RATIO, split=ind, **none),
        _spec("adversarial_quotient", "adversarial max q̂",
              "largest quotient the gradient search finds (differentiable approximators); "
              "to be read against the operator's sharp constant", _ADVERSARIAL, split=ind,
              **none),
        _spec("sharp_constant", "sharp constant", "the operator's sharp local Lipschitz "
              "constant: max over the base members of its Fréchet derivative's norm",
              _CONSTANT, **none, **hidden),
        _spec("L1", "L1", "Theorem 1's L1 (in distribution: median of the pairs' local "
              "L1)", _CONSTANT, **none, **hidden),
        _spec("L", "L", "Theorem 1's L (in distribution: median of the pairs' local L)",
              _CONSTANT, **none, **hidden),
        _spec("L1_over_sharp", "L1 / sharp constant", "how far Theorem 1's L1 is above the "
              "sharp constant", _CONSTANT, **none, **hidden),
        _spec("paper_hypothesis_value", "paper's hypothesis value", "H of eq-int>1 on the "
              "paper's ranges", _CONSTANT, **none, **hidden),
        _spec("local_hypothesis_share", "pairs with local H > 1", "share of pairs whose "
              "own envelopes meet Theorem 1's hypothesis", _SHARE, style="fraction",
              **none, **hidden),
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
    """Sensitivity of the approximator against G_LS on nearby pairs (module docstring)."""

    name: ClassVar[str] = "lipschitz"
    version: ClassVar[str] = "3"
    Options: ClassVar[type[TaskOptions]] = LipschitzOptions
    metrics: ClassVar[tuple[MetricSpec, ...]] = _declared()
    notes: ClassVar[tuple[str, ...]] = (
        "Theorem 1's L1 is {in-distribution/L1_over_sharp:.0f}× the operator's sharp "
        "local constant on the in-distribution pairs (median over pairs) and "
        "{out-of-distribution/L1_over_sharp:.0f}× on the widened domain.",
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
        ind, ood, shift = _splits(grid, count, opts.radius, seed, opts.hypothesis_value)
        metrics = self._split(approximator, ind, grid, seed)
        metrics += self._split(approximator, ood, grid, seed)
        return [*metrics, _metric("k_base_shift", shift, OUT_OF_DISTRIBUTION),
                _metric("paper_hypothesis_value", _paper_h(grid), IN_DISTRIBUTION)]

    def _split(self, approximator: Approximator, pairs: _Pairs, grid: AgeGrid,
               seed: int) -> list[Metric]:
        distance = pairs.distance
        both_k, both_mu = np.concatenate([pairs.k, pairs.k_t]), np.concatenate([pairs.mu,
                                                                                pairs.mu_t])
        zeta, zeta_t = np.split(lotka_sharpe(both_k, both_mu, grid), 2)
        zeta_hat, zeta_hat_t = np.split(self._predict(approximator, both_k, both_mu, grid), 2)
        exact = quotients(zeta, zeta_t, distance)
        hat = quotients(zeta_hat, zeta_hat_t, distance)
        sharp = sharp_constant(pairs.k, pairs.mu, grid, pairs.k_max_sup, zeta=zeta)
        metrics = _sensitivity(pairs.split, hat, exact, seed)
        metrics += _quotient_metrics(pairs.split, hat, exact, seed)
        metrics += _theory(pairs, grid, hat, exact, sharp)
        opts = self.options
        if "differentiable" in approximator.tags and opts.adversarial_pairs:
            worst = np.argsort(hat)[::-1][: opts.adversarial_pairs]
            attacked = _adversarial(approximator, pairs, grid, worst, opts.radius,
                                    opts.adversarial_steps)
            metrics.append(_metric("adversarial_quotient", float(attacked.max()),
                                   pairs.split))
        return metrics

    def _predict(self, approximator: Approximator, k: FloatArray, mu: FloatArray,
                 grid: AgeGrid) -> FloatArray:
        return np.concatenate([
            checked_predict(approximator, k[part], mu[part], grid.a)
            for part in batches(k.shape[0], self.options.batch_size)
        ])


def _sensitivity(split: str, hat: FloatArray, exact: FloatArray, seed: int) -> list[Metric]:
    """The per-pair ratios q̂/q and their log error, each with its per-case values."""
    ratio = sensitivity_ratios(hat, exact)
    log_error = np.abs(np.log(np.maximum(ratio, RATIO_FLOOR)))  # NaN stays NaN
    measured = ratio[np.isfinite(ratio)]

    def per_pair(name: str, value: float, kind: str, values: FloatArray,
                 better: str = "none") -> Metric:
        return Metric(name=name, value=value, unit="1", split=split, better=better,  # type: ignore[arg-type]
                      per_case=PerCase.encode(kind, values, seed))

    return [
        per_pair("sensitivity_ratio", float(np.median(measured)), "median", ratio),
        per_pair("log_sensitivity_error", float(np.median(log_error[np.isfinite(ratio)])),
                 "median", log_error, better="lower"),
        per_pair("sensitivity_ratio_p5", float(np.percentile(measured, 5)), "p5", ratio),
        per_pair("sensitivity_ratio_p95", float(np.percentile(measured, 95)), "p95", ratio),
    ]


def _quotient_metrics(split: str, hat: FloatArray, exact: FloatArray,
                      seed: int) -> list[Metric]:
    """Version 2's quotients (per pair), for continuity and the quotient figure."""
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
    sharp constant, and the pairs over L1."""
    split = pairs.split
    if split == IN_DISTRIBUTION:
        local = local_constants(pairs.k, pairs.mu, pairs.k_t, pairs.mu_t, grid)
        held = local.holds
        L1, L = local.L1[held], local.L[held]
        over_sharp = float(np.median(L1 / sharp[held])) if held.any() else np.nan
        extra = [_metric("local_hypothesis_share", float(held.mean()), split)]
    else:
        constants = lipschitz_constants(pairs.envelopes)
        held = np.ones(hat.shape, dtype=bool)
        L1, L = np.full(hat.shape, constants.L1), np.full(hat.shape, constants.L)
        over_sharp = constants.L1 / float(sharp.max())
        extra = [_metric("hypothesis_value", constants.hypothesis_value, split)]
    if not held.any():
        return [*extra, _metric("sharp_constant", float(sharp.max()), split)]
    return [*extra,
        _metric("sharp_constant", float(sharp.max()), split),
        _metric("L1", _finite(float(np.median(L1))), split),
        _metric("L", _finite(float(np.median(L))), split),
        _metric("L1_over_sharp", _finite(over_sharp), split),
        _metric("ratio_to_L1", float(np.max(hat[held] / L1)), split, better="lower"),
        _metric("violations", float(np.sum(hat[held] > L1)), split, better="lower"),
        _metric("exact_violations", float(np.sum(exact[held] > L1)), split,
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
                 chosen: NDArray[np.intp], radius: float, steps: int) -> FloatArray:
    """Quotients after projected sign-gradient ascent on ``|ζ̂(x + δ) − ζ̂(x)| / D(δ)``.

    Starts from the ``chosen`` pairs' offsets ``δ = partner − base`` and keeps δ inside
    the split's envelopes and within ``radius`` times the envelope width at each age.
    Returns the best quotient seen for each pair, so the attack never reports less
    than its starting pair.
    """
    import torch

    env = pairs.envelopes

    def tensor(x: FloatArray) -> Any:
        return torch.tensor(np.array(x, dtype=np.float64))

    lo_k, hi_k, lo_m, hi_m = (tensor(x) for x in (env.k_min, env.k_max, env.mu_min, env.mu_max))
    k0, m0 = tensor(pairs.k[chosen]), tensor(pairs.mu[chosen])
    a = tensor(grid.a)
    reach_k, reach_m = radius * (hi_k - lo_k), radius * (hi_m - lo_m)
    dk, dm = tensor(pairs.k_t[chosen]) - k0, tensor(pairs.mu_t[chosen]) - m0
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
