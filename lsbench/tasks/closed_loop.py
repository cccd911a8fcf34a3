"""The closed-loop task: practical stability of the predator–prey controller under ζ̂.

Each cell runs the approximate controller û (eq. ``eq-eta-cont-PDE``), fed with the
approximator's ζ̂ for both species, on a fixed set of cases (:func:`closed_loop_cases`):
the documented default plant with the paper's Figure 5 start and a smoothly perturbed
equilibrium (named cases ``default-figure5`` and ``default-perturbed``), then
``plants`` predator–prey pairs drawn from the paper's families (seed ``plant_seed``),
each at the setpoint with ``u* = ½ min(ζ1, ζ2)`` and started from the perturbed
equilibrium, the Figure 5 start, and ``random_starts`` random starts
(:func:`lsbench.control.scenarios.random_ic`): ``η0`` uniform in the square
``|η_i| <= start_radius`` and a profile ripple of amplitude uniform in
``[0, start_amplitude)`` and uniform phase. That is ``2 + plants (2 + random_starts)``
cases per model (the first ``max_cases`` of them when the suite caps the
approximator). Both the reduced η-model (the corrected eq. ``eq-eta-sys``) and the
PDE (eq. ``eq:pred-prey-model``) run all cases as one batch, on the suite's grid
unless the options set ``n`` and ``A``. The exact-ζ controller's runs depend on the
cases only: they are computed once per case set and process and reused by every
approximator.

Metrics per model (split ``reduced`` or ``pde``) and over both (no split), with the
pass rule of :mod:`lsbench.control.metrics` (completed, û ≥ 0 throughout, ultimate
bound ≤ tol): ``pass_rate``, ``exact_pass_rate``, ``min_u`` (min over cases, 1/time),
``u_violations``, ``ultimate_bound`` (max over cases of max r(η) on the last fifth of
the horizon), ``ultimate_bound_ratio`` (against the exact controller),
``settling_time`` (max; the horizon when a case never settles), ``final_rel_l2`` (PDE),
``ise`` and ``failed_cases``; ``predict_time_per_step`` and ``harness_time_per_step``
(:mod:`lsbench.tasks.timing`; steps of dt = da of the approximate controller, whose runs
are the ones timed: the exact controller's are computed once per case set).
``pass_rate`` carries the per-case pass/fail (0/1), ``ultimate_bound`` and ``min_u``
their per-case values (NaN where a case failed first), in case order, for the board's
intervals and paired tests.

The δ certificate (split ``certificate``): ``measured_delta`` is the largest
``|e1| + |e2|`` of the approximator on these plants. For each case, its certified δ is
the largest δ for which ``c*_δ`` (eq. ``eq:cdelta-star``) still exceeds ``V1(η(0))``,
0 when the start lies outside even ``Ω_{c*_0}`` (as the paper's Figure 5 start does).
Certifying one case is a bisection on ``c*_δ``, each step a nonlinear programme, so the
certificate covers the first ``certificate_cases`` cases (the named ones first).
``certifiable_cases`` counts the cases with a positive certified δ,
``certified_delta`` is the smallest of those, and ``certified_fraction`` is the share
of all cases whose certified δ exceeds the measured error.
"""

from __future__ import annotations

from collections.abc import Sequence
from functools import lru_cache
from typing import Annotated, ClassVar, Literal

import numpy as np
from numpy.typing import NDArray
from pydantic import Field

from lsbench.approximator import Approximator
from lsbench.components import Metric, PerCase
from lsbench.control import (
    DEFAULT_X1STAR0,
    ClosedLoopCase,
    Plant,
    c_star,
    compare_with_exact,
    default_plant,
    eta_of_state,
    initial_condition,
    lyapunov_v1,
    run_closed_loop,
    stability_constants,
)
from lsbench.control.closed_loop import run_cases
from lsbench.control.metrics import ClosedLoopMetrics, Comparison
from lsbench.data.families import sample_paper_family
from lsbench.errors import LsbenchError
from lsbench.grid import age_grid
from lsbench.operators import gamma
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
from lsbench.tasks.timing import LoopClock

__all__ = ["ClosedLoopOptions", "ClosedLoopTask", "certified_deltas", "closed_loop_cases"]

FloatArray = NDArray[np.float64]
RATE = "1/time"

# Reproduction tolerances (lsbench.tasks.Tolerance). Shifting ζ̂ by δ moves the loops'
# continuous outcomes by G δ with G <= 3 (measured on the quick suite's 204 cases: min u
# 0.79, the ultimate bound 0.69, ISE 2.3, final rel. L2 2.7). A label-grade ζ moves by
# ZETA_ATOL (G δ = 1.5e-12) and the loops' own sums by 5e-14 (JIT on and off): 2e-12. A
# learned ζ̂ moves by LEARNED_RTOL of its error, which measured_delta bounds: G times that
# is 6e-3 of measured_delta, 1e-2 with margin.
_LOOP_ATOL = 2e-12
_LOOP_LEARNED = 5 * LEARNED_RTOL
_LOOP = Tolerance(rtol=LABEL_RTOL, atol=_LOOP_ATOL, learned_rtol=_LOOP_LEARNED,
                  scale="certificate/measured_delta",
                  why="G δζ̂ with G <= 3: 2e-12 for label-grade ζ; learned: 1e-2 of its own "
                      "error on these plants (measured_delta)")
_EXACT_LOOP = Tolerance(rtol=LABEL_RTOL, atol=_LOOP_ATOL,
                        why="the exact-ζ controller's: G ZETA_ATOL and the loops' rounding")
# The worst bound over the exact controller's (~0.02 on the suites' cases): the bound's
# tolerance over 0.02.
_BOUND_RATIO = Tolerance(rtol=LABEL_RTOL, atol=_LOOP_ATOL / 0.02,
                         learned_rtol=_LOOP_LEARNED / 0.02, scale="certificate/measured_delta",
                         why="the bound's tolerance over the exact controller's bound (~0.02)")
# Pass/fail of a case (its ultimate bound against tol, u >= 0): a case within its
# tolerance of the threshold may flip. A 3e-7 tremor of ζ̂ flips 0.03 of the paper's
# 2,004 cases on average; 1 % (one in a hundred, rounded down) are allowed to.
_PASS = Tolerance(atol=1e-12, flips=0.01,
                  why="a case near the threshold may flip: 1 % of the cases (rounded down)")
_EXACT_PASS = Tolerance(atol=0.01, why="the exact controller's pass rate: 1 % of the cases "
                                       "may flip, as for pass_rate")
# Samples with u < 0: a sample within its tolerance of 0 may cross it.
_U_SAMPLES = Tolerance(rtol=1e-3, atol=2.0, why="samples with u < 0: a sample near 0 may "
                                                 "cross it; 2 samples and 0.1 % of the count")
# The first time after which r(η) <= tol for good: a crossing moves by a time sample
# (dt = da <= 1/200 on the suites' grids); 0.05 is ten samples.
_SETTLING = Tolerance(rtol=LABEL_RTOL, atol=0.05,
                      why="a threshold crossing moves by a time sample (dt <= 1/200): ten")
_CASES = Tolerance(why="loops that failed (diverged or stopped): a count, exact")
# The largest |e1| + |e2|: twice a ζ̂'s tolerance.
_DELTA = Tolerance(rtol=LABEL_RTOL, atol=2 * ZETA_ATOL, learned_rtol=2 * LEARNED_RTOL,
                   why="|e1| + |e2|: twice ζ̂'s tolerance (learned: 2 x 2e-3 of itself)")
# The certificate's δ: a bisection of c*_δ on the cases alone; a decision within its
# tolerance of the level moves δ by a last bisection step (a bracket <= 0.1 over 2^12).
_CERTIFIED = Tolerance(rtol=LABEL_RTOL, atol=0.1 / 2**12,
                       why="a bisection on the cases alone: one last step (0.1 / 2^12)")
_CERTIFIED_COUNT = Tolerance(why="cases with a positive certified δ: exact (cases only)")
_CERTIFIED_SHARE = Tolerance(atol=1e-12, why="share of the cases whose certified δ exceeds "
                                             "the measured error: a flip needs the error "
                                             "within its tolerance of a δ")
_TRAJECTORY = Tolerance(atol=1e-12, why="the Figure 5 case's pass (0/1); its curves are "
                                        "not compared")


class ClosedLoopOptions(TaskOptions):
    """Options of :class:`ClosedLoopTask` (``n``, ``A``: the suite's grid when unset)."""

    plants: int = Field(20, ge=0, description="predator–prey pairs drawn from the "
                        "paper's families")
    plant_seed: int = Field(7, description="seed of those draws")
    random_starts: int = Field(3, ge=0, description="random initial conditions per plant")
    start_radius: float = Field(0.5, gt=0.0, description="a random start's η0 is uniform "
                                "in [-radius, radius]²")
    start_amplitude: float = Field(0.2, ge=0.0, lt=1.0, description="bound of a random "
                                   "start's age-profile perturbation")
    n: Annotated[int, Field(ge=7)] | None = Field(None, description="grid points "
                                                  "(default: the suite's)")
    A: Annotated[float, Field(gt=0.0)] | None = Field(None, description="largest age "
                                                      "(default: the suite's)")
    horizon: float = Field(25.0, gt=0.0, description="simulated time")
    models: tuple[Literal["reduced", "pde"], ...] = Field(
        ("reduced", "pde"), description="the closed loops run: reduced η-model, full PDE")
    tol: float = Field(1e-2, gt=0.0, description="bound on the tail of r(η) for a pass")
    trajectory_points: int = Field(200, ge=2, description="points of the stored trajectory")
    certificate: bool = Field(True, description="certify δ (c*_δ > V1(η(0))) on the first "
                              "cases")
    certificate_cases: int = Field(4, ge=1, description="cases the δ certificate covers")


def _setpoint(plant: Plant, fraction: float = 0.5) -> float:
    """``x1*(0)`` giving ``u* = fraction · min(ζ1, ζ2)`` (Proposition ``prop:steady``)."""
    z1, z2 = (float(v) for v in plant.zeta())
    u_star = fraction * min(z1, z2)
    return 1.0 / ((z2 - u_star) * float(gamma(plant.g[1], z1, plant.mu[0], plant.grid)))


def _pair_cases(i: int, plant: Plant, rng: np.random.Generator, random_starts: int,
                radius: float, amplitude: float) -> list[ClosedLoopCase]:
    x1star0 = _setpoint(plant)
    cases = [ClosedLoopCase(f"sampled-{i}", plant, x1star0, ic="perturbed"),
             ClosedLoopCase(f"sampled-{i}-figure5", plant, x1star0, ic="figure5")]
    for j in range(random_starts):
        eta0 = rng.uniform(-radius, radius, 2)
        shape = np.concatenate([rng.uniform(0.0, amplitude, 2), rng.uniform(0, 2 * np.pi, 2)])
        cases.append(ClosedLoopCase(
            f"sampled-{i}-random-{j}", plant, x1star0, ic="random",
            eta0=(float(eta0[0]), float(eta0[1])),
            shape=(float(shape[0]), float(shape[1]), float(shape[2]), float(shape[3]))))
    return cases


@lru_cache(maxsize=8)
def closed_loop_cases(plants: int, seed: int, n: int, A: float = 1.0, random_starts: int = 0,
                      radius: float = 0.5, amplitude: float = 0.2) -> tuple[ClosedLoopCase, ...]:
    """The fixed cases (module docstring): the default plant (Figure 5 start, perturbed
    equilibrium), then for each of ``plants`` sampled pairs (prey, predator) of the
    paper's families the perturbed equilibrium, the Figure 5 start and
    ``random_starts`` random starts; all drawn from ``seed``."""
    grid = age_grid(A, n)
    base = default_plant(grid)
    cases = [ClosedLoopCase("default-figure5", base, DEFAULT_X1STAR0, ic="figure5"),
             ClosedLoopCase("default-perturbed", base, DEFAULT_X1STAR0, ic="perturbed")]
    if plants:
        draw = sample_paper_family(2 * plants, seed, grid)
        rng = np.random.default_rng([seed, 2])
        for i in range(plants):
            j = slice(2 * i, 2 * i + 2)
            plant = Plant.from_profiles(grid, draw.k[j][0], draw.mu[j][0], draw.g[j][0],
                                        draw.k[j][1], draw.mu[j][1], draw.g[j][1])
            cases += _pair_cases(i, plant, rng, random_starts, radius, amplitude)
    return tuple(cases)


# Bump when the simulation or scoring changes: keys the cache of the exact runs.
_EXACT_CODE_VERSION = "2"


@lru_cache(maxsize=16)
def _exact_runs(key: tuple[object, ...], cases: tuple[ClosedLoopCase, ...], model: str,
                horizon: float, tol: float) -> tuple[ClosedLoopMetrics, ...]:
    """The exact-ζ controller's scores on ``cases`` (``key``: the case set's options and
    :data:`_EXACT_CODE_VERSION`), computed once per process."""
    return tuple(run_cases(cases, [None] * len(cases), label="exact", model=model,
                           horizon=horizon, tol=tol))


@lru_cache(maxsize=64)
def _case_certificate(case: ClosedLoopCase, iterations: int = 12) -> float:
    """Largest δ with ``c*_δ > V1(η(0))`` for ``case`` (bisection; c*_δ decreases in δ)."""
    eq = case.plant.steady_state(case.x1star0)
    constants = stability_constants(eq)
    x0 = initial_condition(case.ic, eq, case.plant.grid, eta0=case.eta0)
    level = float(lyapunov_v1(eta_of_state(x0, eq, case.plant), constants))

    def covered(delta: float) -> bool:
        return c_star(case.plant, eq, delta).c_star > level

    if not covered(0.0):
        return 0.0
    lo, hi = 0.0, 0.05
    while covered(hi) and hi < 10.0:
        lo, hi = hi, 2 * hi
    for _ in range(iterations):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if covered(mid) else (lo, mid)
    return lo


def certified_deltas(cases: Sequence[ClosedLoopCase]) -> list[float]:
    """The δ certified for each case (0 where even ``Ω_{c*_0}`` misses the start), 1/time."""
    out = []
    for case in cases:
        try:
            out.append(_case_certificate(case))
        except LsbenchError:
            out.append(0.0)
    return out


def _finite(values: Sequence[float | None]) -> list[float]:
    return [float(v) for v in values if v is not None and np.isfinite(v)]


def _summary(split: str | None, runs: Sequence[Comparison], horizon: float) -> list[Metric]:
    approx = [c.approx for c in runs]
    exact = [c.exact for c in runs]

    def m(name: str, value: float, unit: str = "1", better: str = "lower") -> Metric:
        return Metric(name=name, value=float(value), unit=unit, split=split,
                      better=better)  # type: ignore[arg-type]

    def per_case(kind: str, values: Sequence[float | None]) -> PerCase:
        return PerCase.encode(kind, [np.nan if v is None else v for v in values])

    out = [
        Metric(name="pass_rate", value=float(np.mean([r.passed for r in approx])), unit="1",
               split=split, better="higher",
               per_case=per_case("passed", [float(r.passed) for r in approx])),
        m("exact_pass_rate", float(np.mean([r.passed for r in exact])), better="none"),
        m("failed_cases", sum(not r.completed for r in approx)),
        m("u_violations", sum(r.u_violations or 0 for r in approx)),
    ]
    if min_u := _finite([r.min_u for r in approx]):
        out.append(Metric(name="min_u", value=min(min_u), unit=RATE, split=split,
                          better="higher", per_case=per_case("min_u", [r.min_u for r in approx])))
    bounds, exact_bounds = (_finite([r.ultimate_bound for r in rs]) for rs in (approx, exact))
    if bounds:
        out.append(Metric(name="ultimate_bound", value=max(bounds), unit=RATE, split=split,
                          better="lower",
                          per_case=per_case("ultimate_bound",
                                            [r.ultimate_bound for r in approx])))
    if exact_bounds:
        out.append(m("exact_ultimate_bound", max(exact_bounds), RATE, better="none"))
    if bounds and exact_bounds and max(exact_bounds) > 0:
        out.append(m("ultimate_bound_ratio", max(bounds) / max(exact_bounds)))
    completed = [r for r in approx if r.completed]
    if completed:
        settle = [horizon if r.settling_time is None else r.settling_time for r in completed]
        out.append(m("settling_time", max(settle), "time"))
        out.append(m("ise", float(np.mean(_finite([r.ise for r in completed]) or [0.0]))))
    if l2 := _finite([max(r.final_rel_l2) for r in approx if r.final_rel_l2 is not None]):
        out.append(m("final_rel_l2", max(l2)))
    return out


def _loop_steps(cases: Sequence[ClosedLoopCase], horizon: float) -> int:
    """Steps of dt = da over ``horizon`` for each case under the approximate controller:
    the denominator of the per-step times (nominal for the reduced model)."""
    return sum(max(1, round(horizon / case.plant.grid.h)) for case in cases)


class ClosedLoopTask(TaskBase[ClosedLoopOptions]):
    """Reduced and PDE closed loops under the approximator's ζ̂ (see the module docstring)."""

    name: ClassVar[str] = "closed-loop"
    version: ClassVar[str] = "2"
    Options: ClassVar[type[TaskOptions]] = ClosedLoopOptions
    metrics: ClassVar[tuple[MetricSpec, ...]] = (
        MetricSpec("pass_rate", "pass rate", better="higher", primary=True, split="",
                   style="fraction", headline=30, headline_title="closed-loop pass rate",
                   tolerance=_PASS,
                   help="fraction of plants and initial conditions that converge with u > 0"),
        MetricSpec("min_u", "min u", RATE, better="higher", split="", headline=31,
                   tolerance=_LOOP,
                   help="smallest dilution u over all cases and times"),
        MetricSpec("ultimate_bound", "ultimate bound", RATE, split="", headline=32,
                   tolerance=_LOOP,
                   help="worst ultimate bound of the state over the last fifth of the "
                        "horizon"),
        MetricSpec("ultimate_bound_ratio", "ultimate bound / exact", split="",
                   tolerance=_BOUND_RATIO,
                   help="ultimate bound over that of the exact-ζ controller"),
        MetricSpec("settling_time", "settling time", "time", split="", tolerance=_SETTLING,
                   help="worst settling time (the horizon when a case never settles)"),
        MetricSpec("final_rel_l2", "final rel. L2 (PDE)", split="pde", tolerance=_LOOP,
                   help="final relative L2 distance to the equilibrium of the PDE model"),
        MetricSpec("u_violations", "u < 0 samples", split="", style="count",
                   tolerance=_U_SAMPLES,
                   help="time samples with u < 0"),
        MetricSpec("measured_delta", "measured δ", RATE, split="certificate",
                   tolerance=_DELTA,
                   help="largest |e1| + |e2| of the approximator on these plants"),
        MetricSpec("certified_fraction", "cases certified", better="higher",
                   split="certificate", style="fraction", tolerance=_CERTIFIED_SHARE,
                   help="share of cases whose certified δ exceeds the measured error"),
        MetricSpec("exact_pass_rate", "exact pass rate", better="none", board=False,
                   tolerance=_EXACT_PASS),
        MetricSpec("failed_cases", "failed cases", board=False, tolerance=_CASES),
        MetricSpec("exact_ultimate_bound", "exact ultimate bound", RATE, better="none",
                   board=False, tolerance=_EXACT_LOOP),
        MetricSpec("ise", "ISE", board=False, tolerance=_LOOP),
        MetricSpec("certifiable_cases", "certifiable cases", better="none", board=False,
                   tolerance=_CERTIFIED_COUNT),
        MetricSpec("certified_delta", "certified δ", RATE, better="none", board=False,
                   tolerance=_CERTIFIED),
        MetricSpec("predict_time_per_step", "predict time per step", "s", style="time",
                   board=False, tolerance=NOT_JUDGED),
        MetricSpec("harness_time_per_step", "harness time per step", "s", style="time",
                   board=False, tolerance=NOT_JUDGED),
        MetricSpec("trajectory", "trajectory passed", better="none", board=False,
                   tolerance=_TRAJECTORY),
    )

    def cases(self, context: TaskContext) -> tuple[ClosedLoopCase, ...]:
        """This cell's cases: the option's grid or the suite's, capped by ``max_cases``."""
        opts = self.options
        n = opts.n if opts.n is not None else context.suite.dataset.n
        A = opts.A if opts.A is not None else context.suite.dataset.A
        cases = closed_loop_cases(opts.plants, opts.plant_seed, n, A, opts.random_starts,
                                  opts.start_radius, opts.start_amplitude)
        return cases[:context.approximator.max_cases]

    def run(self, approximator: Approximator, context: TaskContext, seed: int) -> list[Metric]:
        opts = self.options
        cases = self.cases(context)
        key = (opts.plants, opts.plant_seed, cases[0].plant.grid.n, cases[0].plant.grid.A,
               opts.random_starts, opts.start_radius, opts.start_amplitude, len(cases),
               _EXACT_CODE_VERSION)

        def zeta_hat(k: FloatArray, mu: FloatArray, a: FloatArray) -> FloatArray:
            return checked_predict(approximator, k, mu, a)

        metrics: list[Metric] = []
        everything: list[Comparison] = []
        for model in opts.models:
            exact = _exact_runs(key, cases, model, opts.horizon, opts.tol)
            clock = LoopClock(zeta_hat)
            with clock.loop():
                runs = compare_with_exact(cases, clock, label=approximator.name, model=model,
                                          horizon=opts.horizon, tol=opts.tol, exact=exact)
            everything += runs
            metrics += _summary(model, runs, opts.horizon)
            metrics += clock.metrics(_loop_steps(cases, opts.horizon), split=model)
        metrics += _summary(None, everything, opts.horizon)
        if opts.certificate:
            metrics += self._certificate(approximator, cases[:opts.certificate_cases],
                                         everything)
        if "pde" in opts.models:
            metrics += self._trajectory(approximator, cases[0])
        return metrics

    def _certificate(self, approximator: Approximator, cases: Sequence[ClosedLoopCase],
                     runs: Sequence[Comparison]) -> list[Metric]:
        errors = [abs(r.approx.e1) + abs(r.approx.e2) for r in runs
                  if r.approx.e1 is not None and r.approx.e2 is not None]
        if not errors:
            return []
        measured = max(errors)
        deltas = np.array(certified_deltas(cases))
        certifiable = deltas[deltas > 0]

        def m(name: str, value: float, unit: str = "1", better: str = "none") -> Metric:
            return Metric(name=name, value=float(value), unit=unit, split="certificate",
                          better=better)  # type: ignore[arg-type]

        return [
            m("measured_delta", measured, RATE, better="lower"),
            m("certifiable_cases", certifiable.size),
            m("certified_delta", certifiable.min() if certifiable.size else 0.0, RATE),
            # Cases whose start Theorem thm-spas covers at the measured error.
            m("certified_fraction", float(np.mean(measured < deltas)), better="higher"),
        ]

    def _trajectory(self, approximator: Approximator, case: ClosedLoopCase) -> list[Metric]:
        """Total prey and predator populations and û over time on the Figure 5 case."""
        plant = case.plant
        try:
            z = checked_predict(approximator, plant.k, plant.mu, plant.grid.a)
            run = run_closed_loop(case, z, model="pde", horizon=self.options.horizon,
                                  label=approximator.name, tol=self.options.tol)
        except LsbenchError:
            return []
        traj = run.trajectory
        if traj is None or traj.t_x is None or traj.x1 is None or traj.x2 is None:
            return []
        pick = np.unique(np.linspace(0, traj.t_x.size - 1, self.options.trajectory_points)
                         .round().astype(int))
        t = traj.t_x[pick]
        weights = plant.grid.weights
        series = {
            "t": tuple(t.tolist()),
            "x1": tuple((traj.x1[pick] @ weights).tolist()),
            "x2": tuple((traj.x2[pick] @ weights).tolist()),
            "u": tuple(np.interp(t, traj.t, traj.u).tolist()),
        }
        if not all(np.isfinite(v).all() for v in series.values()):
            return []
        return [Metric(name="trajectory", value=float(run.metrics.passed), unit="1",
                       split=case.name, better="none", series=series)]
