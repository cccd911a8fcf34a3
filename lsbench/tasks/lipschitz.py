"""The Lipschitz task: empirical quotients against Theorem ``thm-LS-Lip``'s bound.

The declared domain S is the paper's family with the base fertility raised until the
theorem's hypothesis ``H = int k_min e^{-int mu_max} > 1`` (eq. ``eq-int>1``) holds with
margin (``H = hypothesis_value``, see :func:`lsbench.theory.raised_fertility_domain`);
the paper's own ranges give ``H ≈ 0.36`` and so lie outside the theorem, which the task
reports as ``paper_hypothesis_value``.

Pairs ``(k, μ), (k̃, μ̃)`` are family members whose 13 parameters differ by at most
``radius`` of each range, so both lie in S. For a map P the quotient is

    q = |P(k̃, μ̃) − P(k, μ)| / D,   D = ||k̃ − k||∞ + ||k_max||∞ A ||μ̃ − μ||∞,

so the theorem states ``q <= L1 <= L`` for the exact operator (ζ in 1/time, D in
1/time, q dimensionless). Reported for the approximator and for the exact operator on
the same pairs: quotient quantiles, ``max_quotient / L1`` and ``/ L``, the number of
pairs whose approximator quotient exceeds L1 (``violations``), and ``quotient_gap``,
``|max q̂ − max q| / max q``, by which the board is ranked (0 for G_LS itself, 1 for a
constant map). ``max_quotient`` and ``exact_max_quotient`` carry the per-pair quotients
(kinds ``"quotient"``, ``"exact_quotient"``, with the seed that drew the pairs). Differentiable
approximators are also attacked: projected sign-gradient ascent on the quotient from
the worst random pairs, staying inside the envelopes of S.
"""

from __future__ import annotations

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
    RaisedDomain,
    lipschitz_constants,
    paper_envelopes,
    raised_fertility_domain,
)

__all__ = ["LipschitzOptions", "LipschitzTask", "quotients", "theorem_distance"]

FloatArray = NDArray[np.float64]
_QUANTILES = np.linspace(0.0, 1.0, 21)

# Reproduction tolerances (lsbench.tasks.Tolerance). A quotient |Δζ| / D moves by at most
# 2 δζ / D: with label-grade δζ = ZETA_ATOL and D >= 0.027 on the declared domain at
# radius 0.05 (the smallest of the suites' pairs, rounded down to 0.02), 5e-11. A learned
# model's ζ̂ moves by 2e-3 of its error, so its quotients by 2e-3 of its largest quotient.
_Q_ATOL = 2 * ZETA_ATOL / 0.02
_QUOTIENT = Tolerance(rtol=LABEL_RTOL, atol=_Q_ATOL, learned_rtol=LEARNED_RTOL,
                      scale="{split}/max_quotient",
                      why="2 δζ / D with D >= 0.027: 5e-11; learned: 2e-3 of its own max q")
_EXACT_QUOTIENT = Tolerance(rtol=LABEL_RTOL, atol=_Q_ATOL,
                            why="the exact operator's quotients: 2 δζ / D with D >= 0.027, "
                                "whatever the approximator")
# Over L1 = 292 (and L ~ 1.9e9) on the declared domain: the quotient's tolerance over it.
_RATIO_L1 = Tolerance(rtol=LABEL_RTOL, atol=_Q_ATOL / 100.0, learned_rtol=LEARNED_RTOL,
                      why="max q / L1: the quotient's tolerance over L1 (>= 100 on S); learned: "
                          "2e-3 of its own value")
_RATIO_L = Tolerance(rtol=LABEL_RTOL, atol=_Q_ATOL / 1e9, learned_rtol=LEARNED_RTOL,
                     why="max q / L: the quotient's tolerance over L (~1.9e9 on S); learned: "
                         "2e-3 of its own value")
# max q̂ / max q with max q = 0.87 (rounded down to 0.8): each maximum within _Q_ATOL, so
# _Q_ATOL / 0.8 (1 + ratio); the gap |max q̂ − max q| / max q the same with both maxima
# in the numerator; learned: 2e-3 of the ratio it is taken from.
_RATIO_EXACT = Tolerance(rtol=_Q_ATOL / 0.8, atol=_Q_ATOL / 0.8, learned_rtol=LEARNED_RTOL,
                         why="both maxima within 5e-11 over max q = 0.87; learned: 2e-3 of "
                             "its own value")
_GAP = Tolerance(rtol=_Q_ATOL / 0.8, atol=2 * _Q_ATOL / 0.8, learned_rtol=LEARNED_RTOL,
                 scale="{split}/ratio_to_exact",
                 why="both maxima within 5e-11 over max q = 0.87; learned: 2e-3 of "
                     "max q̂ / max q")
# Pairs over L1, a count: a pair within its quotient tolerance of L1 may cross it (the
# suites' quotients lie 300 times below L1, so none is near).
_OVER_L1 = Tolerance(atol=1.0, why="a count: one pair within its tolerance of L1 may cross it")
# Sign-gradient ascent: a gradient component whose sign a tremor flips is one near zero,
# so it moves the quotient only to second order; the attack then follows a nearby path.
_ADVERSARIAL = Tolerance(rtol=1e-9, atol=_Q_ATOL, learned_rtol=LEARNED_RTOL,
                         why="sign-gradient ascent from the random pairs: a flipped sign is "
                             "a near-zero component; learned: 2e-3 of its own value")
_ADVERSARIAL_RATIO = Tolerance(rtol=1e-9, atol=_Q_ATOL / 100.0, learned_rtol=LEARNED_RTOL,
                               why="the adversarial quotient's tolerance over L1 (>= 100)")
# Theorem 1's constants and the raised domain: quadratures of the envelopes, no root.
_CONSTANT = Tolerance(rtol=LABEL_RTOL,
                      why="quadratures of the declared envelopes: label-grade, relative")


class LipschitzOptions(TaskOptions):
    """Options of :class:`LipschitzTask` (``n``, ``A``: the suite's grid when unset;
    ``n_pairs`` is capped by the approximator's ``max_cases``)."""

    n_pairs: int = Field(400, ge=2, description="random pairs of family members (capped "
                         "by the spec's max_cases)")
    radius: float = Field(0.05, gt=0.0, le=1.0, description="a pair's largest parameter "
                          "offset, as a fraction of each parameter's range")
    hypothesis_value: float = Field(1.25, gt=1.0, description="Theorem 1's hypothesis H "
                                    "that the widened domain is built to meet")
    n: Annotated[int, Field(ge=3)] | None = Field(None, description="grid points "
                                                  "(default: the suite's)")
    A: Annotated[float, Field(gt=0.0)] | None = Field(None, description="largest age "
                                                      "(default: the suite's)")
    adversarial_pairs: int = Field(8, ge=0, description="worst random pairs the gradient "
                                   "search starts from (differentiable approximators)")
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


def _pairs(domain: RaisedDomain, grid: AgeGrid, count: int, radius: float,
           seed: int) -> tuple[FloatArray, ...]:
    """``count`` pairs of family members in S whose parameters differ by <= radius·range."""
    base = sample_paper_family(count, seed, grid, ranges=domain.ranges).params
    lo = np.array([domain.ranges[name][0] for name in PARAM_NAMES])
    hi = np.array([domain.ranges[name][1] for name in PARAM_NAMES])
    rng = np.random.default_rng([seed, 1])
    step = radius * (hi - lo) * rng.uniform(-1.0, 1.0, base.shape)
    partner = np.clip(base + step, lo, hi)
    k, mu, _ = profiles_from_params(base, grid)
    k_t, mu_t, _ = profiles_from_params(partner, grid)
    return k, mu, k_t, mu_t


class LipschitzTask(TaskBase[LipschitzOptions]):
    """Empirical Lipschitz quotients of the approximator and of G_LS on S (module docstring)."""

    name: ClassVar[str] = "lipschitz"
    version: ClassVar[str] = "2"
    Options: ClassVar[type[TaskOptions]] = LipschitzOptions
    metrics: ClassVar[tuple[MetricSpec, ...]] = (
        MetricSpec("quotient_gap", "|max q − exact max q| / exact", primary=True,
                   split="random", tolerance=_GAP,
                   help="|max q̂ − max q| / max q: how far the approximator's largest "
                        "Lipschitz quotient is from the exact operator's (0 for G_LS)"),
        MetricSpec("ratio_to_L1", "max q / L1", split="random", headline=20,
                   tolerance=_RATIO_L1,
                   headline_title="Lipschitz ratio (max q / L1)",
                   help="largest empirical quotient over Theorem 1's constant L1 "
                        "(≤ 1: no pair violates the bound)"),
        MetricSpec("ratio_to_L", "max q / L", split="random", tolerance=_RATIO_L,
                   help="largest empirical quotient over the cruder constant L"),
        MetricSpec("ratio_to_exact", "max q / exact max q", better="none", split="random",
                   tolerance=_RATIO_EXACT,
                   help="largest quotient over the exact operator's on the same pairs"),
        MetricSpec("max_quotient", "max q", split="random", tolerance=_QUOTIENT,
                   help="largest empirical quotient |ΔG| / distance over random pairs"),
        MetricSpec("violations", "pairs over L1", split="random", style="count",
                   tolerance=_OVER_L1,
                   help="pairs whose quotient exceeds L1"),
        MetricSpec("adversarial_ratio_to_L1", "adversarial max q / L1", split="adversarial",
                   tolerance=_ADVERSARIAL_RATIO,
                   help="largest quotient found by gradient ascent over L1 "
                        "(differentiable approximators only)"),
        MetricSpec("adversarial_violations", "adversarial pairs over L1", split="adversarial",
                   style="count", tolerance=_OVER_L1,
                   help="pairs found by gradient ascent that exceed L1"),
        MetricSpec("median_quotient", "median q", board=False, tolerance=_QUOTIENT),
        MetricSpec("exact_max_quotient", "exact max q", better="none", board=False,
                   tolerance=_EXACT_QUOTIENT),
        MetricSpec("exact_violations", "exact pairs over L1", board=False,
                   tolerance=_OVER_L1),
        MetricSpec("quotient_quantiles", "median q (quantiles)", better="none", board=False,
                   tolerance=_QUOTIENT),
        MetricSpec("adversarial_max_quotient", "adversarial max q", board=False,
                   tolerance=_ADVERSARIAL),
        MetricSpec("L", "L", better="none", board=False, tolerance=_CONSTANT),
        MetricSpec("L1", "L1", better="none", board=False, tolerance=_CONSTANT),
        MetricSpec("hypothesis_value", "hypothesis value", better="none", board=False,
                   tolerance=_CONSTANT),
        MetricSpec("paper_hypothesis_value", "paper's hypothesis value", better="none",
                   board=False, tolerance=_CONSTANT),
        MetricSpec("k_base_shift", "k base shift", better="none", board=False,
                   tolerance=_CONSTANT),
    )


    def run(self, approximator: Approximator, context: TaskContext, seed: int) -> list[Metric]:
        opts = self.options
        grid = age_grid(opts.A if opts.A is not None else context.suite.dataset.A,
                        opts.n if opts.n is not None else context.suite.dataset.n)
        domain = raised_fertility_domain(grid, hypothesis_value=opts.hypothesis_value)
        constants = domain.constants
        count = min(opts.n_pairs, context.approximator.max_cases or opts.n_pairs)
        k, mu, k_t, mu_t = _pairs(domain, grid, max(count, 2), opts.radius, seed)
        distance = theorem_distance(k, mu, k_t, mu_t, constants.k_max_sup, constants.A)
        exact = quotients(lotka_sharpe(k, mu, grid), lotka_sharpe(k_t, mu_t, grid), distance)
        hat = quotients(self._predict(approximator, k, mu, grid),
                        self._predict(approximator, k_t, mu_t, grid), distance)
        metrics = self._summary("random", hat, exact, constants.L, constants.L1, seed)
        metrics += self._domain_metrics(domain, grid)
        if "differentiable" in approximator.tags and opts.adversarial_pairs:
            worst = np.argsort(hat)[::-1][: opts.adversarial_pairs]
            attacked = _adversarial(approximator, domain, grid, (k[worst], mu[worst]),
                                    (k_t[worst], mu_t[worst]), opts.radius,
                                    opts.adversarial_steps)
            metrics += [
                _metric("adversarial_max_quotient", float(attacked.max()), "adversarial"),
                _metric("adversarial_ratio_to_L1", float(attacked.max() / constants.L1),
                        "adversarial"),
                _metric("adversarial_violations", float(np.sum(attacked > constants.L1)),
                        "adversarial", better="lower"),
            ]
        return metrics

    def _predict(self, approximator: Approximator, k: FloatArray, mu: FloatArray,
                 grid: AgeGrid) -> FloatArray:
        return np.concatenate([
            checked_predict(approximator, k[part], mu[part], grid.a)
            for part in batches(k.shape[0], self.options.batch_size)
        ])

    @staticmethod
    def _summary(split: str, hat: FloatArray, exact: FloatArray, L: float,
                 L1: float, seed: int | None = None) -> list[Metric]:
        levels = tuple(_QUANTILES.tolist())
        return [
            Metric(name="max_quotient", value=float(hat.max()), unit="1", split=split,
                   per_case=PerCase.encode("quotient", hat, seed)),
            _metric("median_quotient", float(np.median(hat)), split),
            Metric(name="exact_max_quotient", value=float(exact.max()), unit="1", split=split,
                   better="none", per_case=PerCase.encode("exact_quotient", exact, seed)),
            _metric("ratio_to_exact", float(hat.max() / exact.max()), split, better="none"),
            # How faithfully the approximator reproduces the operator's sensitivity: 0 for
            # G_LS itself, 1 for a constant map, above 1 for a map steeper than G_LS.
            _metric("quotient_gap", float(abs(hat.max() - exact.max()) / exact.max()), split),
            _metric("ratio_to_L1", float(hat.max() / L1), split),
            _metric("ratio_to_L", float(hat.max() / L) if np.isfinite(L) else 0.0, split),
            _metric("violations", float(np.sum(hat > L1)), split),
            _metric("exact_violations", float(np.sum(exact > L1)), split),
            _metric("quotient_quantiles", float(np.median(hat)), split, better="none",
                    series={"q": levels, "quotient": tuple(np.quantile(hat, _QUANTILES)),
                            "exact": tuple(np.quantile(exact, _QUANTILES))}),
        ]

    def _domain_metrics(self, domain: RaisedDomain, grid: AgeGrid) -> list[Metric]:
        constants = domain.constants
        try:
            paper_h = lipschitz_constants(paper_envelopes(grid)).hypothesis_value
        except HypothesisError as exc:
            # The finding: the paper's ranges violate the hypothesis (H ≈ 0.36 < 1).
            paper_h = exc.value
        return [
            _metric("L", constants.L if np.isfinite(constants.L) else 1e308, "domain",
                    better="none"),
            _metric("L1", constants.L1, "domain", better="none"),
            _metric("hypothesis_value", constants.hypothesis_value, "domain", better="none"),
            _metric("paper_hypothesis_value", paper_h, "domain", better="none"),
            _metric("k_base_shift", domain.shift, "domain", better="none"),
        ]


def _metric(name: str, value: float, split: str, *, better: str = "lower",
            series: dict[str, tuple[float, ...]] | None = None) -> Metric:
    return Metric(name=name, value=value, unit="1", split=split, better=better,  # type: ignore[arg-type]
                  series=series)


def _adversarial(approximator: Approximator, domain: RaisedDomain, grid: AgeGrid,
                 start: tuple[FloatArray, FloatArray], partner: tuple[FloatArray, FloatArray],
                 radius: float, steps: int) -> FloatArray:
    """Quotients after projected sign-gradient ascent on ``|ζ̂(x + δ) − ζ̂(x)| / D(δ)``.

    Starts from the random partners' offsets ``δ = partner − start`` and keeps δ inside
    the envelopes of S and within ``radius`` times the envelope width at each age, so
    the attacked pairs stay in the theorem's domain. Returns the best quotient seen
    for each pair, so the attack never reports less than its starting pair.
    """
    import torch

    env = domain.envelopes
    constants = domain.constants
    def tensor(x: FloatArray) -> Any:
        return torch.tensor(np.array(x, dtype=np.float64))

    lo_k, hi_k, lo_m, hi_m = (tensor(x) for x in (env.k_min, env.k_max, env.mu_min, env.mu_max))
    k0, m0 = tensor(start[0]), tensor(start[1])
    a = tensor(grid.a)
    reach_k, reach_m = radius * (hi_k - lo_k), radius * (hi_m - lo_m)
    dk, dm = tensor(partner[0]) - k0, tensor(partner[1]) - m0
    with torch.no_grad():
        base = approximator.torch_forward(k0, m0, a).reshape(-1)

    def project(dk: Any, dm: Any) -> tuple[Any, Any]:
        dk = torch.maximum(torch.minimum(dk, reach_k), -reach_k)
        dm = torch.maximum(torch.minimum(dm, reach_m), -reach_m)
        dk = torch.minimum(torch.maximum(k0 + dk, lo_k), hi_k) - k0
        dm = torch.minimum(torch.maximum(m0 + dm, lo_m), hi_m) - m0
        return dk, dm

    def distance(dk: Any, dm: Any) -> Any:
        return dk.abs().amax(-1) + constants.k_max_sup * constants.A * dm.abs().amax(-1)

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
