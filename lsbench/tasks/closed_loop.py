"""The closed-loop task: what ζ̂'s error does to the predator–prey loop, on Theorem
``thm-spas``'s own terms.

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
cases per model (the first ``max_cases`` of them when the suite caps the approximator),
on the suite's dataset grid (the grid the learned models were trained on) unless the
options set ``n`` and ``A``.

Steady state. Each case's reduced loops run until the exact loop's tail is at most
``settle_tol`` (1e-12 by default; :func:`lsbench.control.closed_loop.settle_horizons`),
at least ``horizon`` and at most ``max_horizon`` time units, and both loops of the case,
exact and approximate, are read at that one horizon. The offsets compared reach down to
~1e-8 (a bisection-sized error of one sign on both species, whose r(η∞) nearly cancels),
so the exact loop's residue must be far below that: at 25 time units it is 3.6e-5 at the
median and 0.025 at worst on the quick cases, and a read at 1e-8 still leaves one plant's
offset 85 % off r(η∞); at 1e-12 (median 71, at most 148 time units on quick) every
plant's offset meets r(η∞) to 1e-4 of itself. The closed form r(η∞) is not the primary:
it is one equilibrium's distance, blind to what the simulation sees (a start outside the
basin, a loop whose input saturates at the unforced centre and circles, a blow-up); it
is reported beside the offset as its check. The RK4 steps are compiled
(:mod:`lsbench.control._compiled`, numpy under ``LSBENCH_NO_JIT=1``) and a plant's law is
built once, so the longer reads cost no more than the 25-unit ones did. The PDE check and
the Figure 5 trajectory run ``horizon`` time units, the check against reduced runs as
long. ``exact_tail_max``/``_median``, ``read_horizon_median``/``_max`` and
``unsettled_cases`` say where the offsets were read (the task's note on the board).

The unit of evidence is the plant: the cases of one plant share one error
``e = (e1, e2) = ζ − ζ̂``. Every case runs once on the reduced η-model (the corrected eq.
``eq-eta-sys``), the plant receiving the physical input max(û, 0) (``actuation``
``"saturated"``; ``"raw"`` applies û as computed, for diagnosis). The board's metrics
(split "", per_case one value per plant, the default plant first) are
:mod:`lsbench.tasks.closed_loop_scores`'s:

- ``offset`` (primary): per plant the median over its cases of tail_approx − tail_exact,
  the tail being max r(η) over the last fifth of the case's horizon, read at steady
  state (below); ranked by a paired Wilcoxon test over plants. ``predicted_offset``:
  r(η∞) of the closed-loop equilibrium the plant's (e1, e2) give
  (:func:`lsbench.control.certificate.closed_loop_offset`), the offset's check.
- ``agreement``: per plant the share of the cases the exact controller passes (tail
  <= ``tol``) on which the approximate one's tail stays within
  ``max(2 tail_exact, agreement_rtol r(η(0)))``.
- ``coverage``: per plant the share of its cases the theorem covers at the
  approximator's own errors, ``V1(η0) < c*_{δ_i}`` (eq. ``eq:cdelta-star``) with
  ``δ_i = |e1| + |e2|`` and the proof's lower bound on ``c`` (the ball
  ``r <= c_ε C_{R(c)} δ_i / λ*``, outside which the proof has ``V̇1 < 0``, lies inside
  ``Ω_c``; so ``c > V1(η∞)``), i.e. δ_i below the case's certified δ
  (:func:`lsbench.control.certificate.certified_delta`, computed once per case set).
  On covered cases, with ``c = V1(η0)``: ``theorem_held`` (û ≥ 0 and
  ``r(η(t)) <= β_c(r(η0), t) + μ_c(δ_i)`` at every sample, β_c and μ_c of the proof)
  and ``invariance_held`` (η stays in Ω_c); each covered case failing one is listed
  (``theorem_violation``, ``invariance_violation``, split = the case's name).
- whether those checks could fail (:func:`~lsbench.tasks.closed_loop_scores.
  theorem_metrics`): on Ω_c already ``r <= R(c) = max_{Ω_c} r``, so a bound that never
  drops below R(c) cannot fail while Ω_c is kept. ``theorem_informative``: per plant the
  share of covered cases whose bound drops below R(c) within the run;
  ``mu_c_informative``: the share with ``μ_c(δ_i) < R(c)``; ``theorem_bound_ratio``,
  ``mu_c_ratio``: per plant the least (β_c + μ_c at the run's end) / R(c) and
  μ_c / R(c) over its covered cases (above 1: vacuous). For the exact controller
  (δ = 0), over the cases it is covered on: ``exact_theorem_held``,
  ``exact_invariance_held``, ``theorem_informative_exact``, ``theorem_bound_ratio_exact``
  (the least β_c(r0, T) / R(c)).
- the uncovered cases: ``outside_converged``, ``outside_saturated_time``,
  ``outside_offset``; and ``newly_negative``, ``min_u_gap``,
  ``ultimate_bound_ratio_median``/``_p95`` (per case tail_approx / tail_exact),
  ``plants``, ``cases_per_plant``.

Splits ``grid-<n>`` (option ``transfer_grids``, never the default): the same cases built
on an n-point grid, scored as the main split (offset, agreement, predicted offset, without
the certificates): grid transfer in the loop, apart from the approximation on the grid
the learned models were trained on.

Split "pde": the PDE (eq. ``eq:pred-prey-model``) re-runs the cases of the first
``pde_check_plants`` plants as the check of the reduction (``pde_agreement``,
``pde_tail_gap``, ``pde_cases``). Split "delta": the per-plant offset against δ_i and
against |e1 − e2| (slopes through 0, Spearman correlations with bootstrap intervals
over plants, the delta_effect series), how loose μ_c(δ_i) is against the measured
offset (``mu_c_looseness``), and the theorem's μ_c(δ) beside the predicted worst offset
on a δ grid on the default plant (``mu_c_curve``), and per plant at its own (e1, e2)
the smallest invariant level set found, ``invariant_level_multiple`` (the least m on a
ladder 1.25 ... 100 whose Ω_c, c = m V1(η∞), no start on ∂Ω_c leaves, V̇1 <= 0 there:
:func:`lsbench.control.certificate.invariant_level`; ``invariant_level_unfound``
counts the plants with none). The exact-ζ controller's runs and
every case's certified δ depend on the cases only: they are computed once per case set
and process and reused by every approximator. ``predict_time_per_step`` and
``harness_time_per_step`` (:mod:`lsbench.tasks.timing`, splits "reduced" and "pde")
time the approximate controller's loops.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, fields
from functools import lru_cache, partial
from typing import Annotated, Any, ClassVar, Literal

import numpy as np
from numpy.typing import NDArray
from pydantic import Field

from lsbench.approximator import Approximator
from lsbench.components import Metric
from lsbench.control import (
    DEFAULT_BETA,
    DEFAULT_EPSILON,
    DEFAULT_X1STAR0,
    ClosedLoopCase,
    Equilibrium,
    Plant,
    default_plant,
    lyapunov_v1,
    run_closed_loop,
    stability_constants,
)
from lsbench.control.closed_loop import predict_cases, run_cases, settle_horizons
from lsbench.control.metrics import ClosedLoopMetrics, StateBound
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
from lsbench.tasks.closed_loop_scores import (
    DELTA_FLOOR,
    CaseTable,
    delta_metrics,
    exact_theorem_metrics,
    invariant_level_metrics,
    outside_metrics,
    pde_metrics,
    plant_groups,
    plant_metrics,
    saturation_metrics,
    violation_metrics,
)
from lsbench.tasks.timing import LoopClock

__all__ = ["ClosedLoopOptions", "ClosedLoopTask", "certified_deltas", "closed_loop_cases"]

FloatArray = NDArray[np.float64]
RATE = "1/time"

# Reproduction tolerances (lsbench.tasks.Tolerance). Shifting ζ̂ by δ moves the loops'
# continuous outcomes by G δ with G <= 3 (measured on the quick suite's cases). A
# label-grade ζ moves by ZETA_ATOL (G δ = 1.5e-12) and the loops' own sums by 5e-14 (JIT
# on and off): 2e-12 per tail, twice that for a difference of two. A learned ζ̂ moves by
# LEARNED_RTOL of its error, which max_delta bounds: G times that is 6e-3 of max_delta,
# 1e-2 with margin.
_LOOP_ATOL = 2e-12
_LOOP_LEARNED = 5 * LEARNED_RTOL
_LOOP = Tolerance(rtol=LABEL_RTOL, atol=_LOOP_ATOL, learned_rtol=_LOOP_LEARNED,
                  scale="max_delta",
                  why="G δζ̂ with G <= 3: 2e-12 for label-grade ζ; learned: 1e-2 of its own "
                      "largest error on these plants (max_delta)")
_OFFSET = Tolerance(rtol=LABEL_RTOL, atol=2 * _LOOP_ATOL, learned_rtol=_LOOP_LEARNED,
                    scale="max_delta",
                    why="a difference of two tails, each G δζ̂ (2e-12 label-grade); learned: "
                        "1e-2 of max_delta")
_EXACT_LOOP = Tolerance(rtol=LABEL_RTOL, atol=_LOOP_ATOL,
                        why="the exact-ζ controller's: G ZETA_ATOL and the loops' rounding")
# A case whose tail (or δ_i, or trajectory) lies within its tolerance of a threshold may
# flip its 0/1 outcome, moving its plant's share: 5 % of the plants may.
_SHARE = Tolerance(atol=1e-12, flips=0.05,
                   why="a case within its tolerance of its threshold may flip: it moves its "
                       "plant's share; 5 % of the plants (rounded down)")
_CASE_SHARE = Tolerance(atol=0.02, why="a share of cases: a case near its threshold may "
                                       "flip, 2 % of them")
_COUNT = Tolerance(why="a count of the case set: exact")
_NEGATIVE = Tolerance(atol=2.0, why="a case whose min û lies within its tolerance of 0 may "
                                    "cross it: two")
# The exact controller's tail where it is read is <= settle_tol (1e-12): the RK4 noise
# near η = 0 (~1e-15) is 1e-3 of it, and the read may move by one step (0.3 % of that
# tail) between the JIT and numpy paths: 1e-2.
_RATIO = Tolerance(rtol=1e-2, learned_rtol=1e-2,
                   why="tails over the exact tail (<= 1e-12 at the read, known to 1e-3 of "
                       "itself, one step apart between paths: 1e-2); learned 1e-2")
# Where the offsets are read: the settle step may move by one RK4 step between paths.
_READ_TAIL = Tolerance(rtol=0.05, atol=1e-15,
                       why="the exact tail at the read (<= settle_tol): a step's decay and "
                           "the RK4 noise near η = 0")
_READ_HORIZON = Tolerance(atol=0.02, why="the read may move by a step (0.01): two")
_UNSETTLED = Tolerance(atol=1.0, why="a case settling within a step of max_horizon may "
                                     "flip: one")
_SATURATED = Tolerance(rtol=LABEL_RTOL, atol=0.02,
                       why="a zero crossing of û moves by a time sample (0.01): two")
_DELTA = Tolerance(rtol=LABEL_RTOL, atol=2 * ZETA_ATOL, learned_rtol=2 * LEARNED_RTOL,
                   why="|e1| + |e2|: twice ζ̂'s tolerance (learned: 2 x 2e-3 of itself)")
# Slopes and ratios over plants with δ_i > DELTA_FLOOR = 1e-7: δ known to 1e-12 / 1e-7 and
# the offsets to 4e-12 / 2e-7 of themselves: 1e-4; learned: their 2e-3 and 6e-3.
_SLOPE = Tolerance(rtol=1e-4, learned_rtol=2e-2,
                   why="offsets over δ, δ > 1e-7: each known to 2e-5 of itself (learned 6e-3)")
_RANK = Tolerance(atol=0.05, why="two plants with near-equal values may swap ranks")
_SERIES = Tolerance(why="the number of points: exact; the curves are not compared")
# V1(η∞) ≈ c δ² near e = 0 (c <= 10 on the suites' plants), so it moves by 2 c δ Δδ. A
# label-grade δ moves by 2 ZETA_ATOL: 40 ZETA_ATOL of max_delta, 100 with margin. A
# learned δ moves by 2 LEARNED_RTOL of itself: 4 c LEARNED_RTOL δ² <= 1e-2 max_delta for
# δ <= 0.125.
_LEVEL = Tolerance(rtol=100 * ZETA_ATOL, atol=1e-20, learned_rtol=1e-2, scale="max_delta",
                   why="V1(η∞) ≈ c δ², c <= 10: 2 c δ Δδ, with Δδ = 2 ZETA_ATOL (learned: "
                       "2e-3 of δ), over max_delta")
_COVERED_LEVEL = Tolerance(rtol=LABEL_RTOL, atol=1e-15,
                           why="V1(η0) depends on the cases alone; the covered set changes "
                               "only when a δ_i lies within its tolerance of a certified δ")
_FLIP_COUNT = Tolerance(atol=1.0, why="a case whose level lies within its tolerance of its "
                                      "plant's V1(η∞), or of being covered, may cross: one")
_LISTED = Tolerance(why="a listed case: whether it is listed is compared")
_TRAJECTORY = Tolerance(atol=1e-12, why="the Figure 5 case's pass (0/1); its curves are "
                                        "not compared")
# (β_c + μ_c) / R(c) and μ_c / R(c): R(c), β_c depend on the cases alone; μ_c ∝ δ_i moves
# with δ_i: label-grade by 2 ZETA_ATOL, which leaves μ_c / R(c) < 1e-8 (μ_c <= 1e4 δ, R(c)
# >= 1e-3 here); learned by 2e-3 of itself, 1e-2 with margin.
# β_c is read at the run's end, and the read horizon may move by a step (0.01) between
# code paths: β_c's decay time (1e3 time units and more) moves it by < 1e-5 of itself.
_THEOREM_RATIO = Tolerance(rtol=1e-4, atol=1e-8, learned_rtol=1e-2,
                           why="μ_c moves with δ_i (label-grade: < 1e-8 of R(c)); learned: "
                               "2e-3 of itself; β_c is read where the run ends, which may "
                               "move by a step (< 1e-5 of β_c)")
_EXACT_RATIO = Tolerance(rtol=1e-4, why="β_c(r(η0), T) / R(c) at the run's end T, which "
                                        "may move by a step (< 1e-5 of β_c)")
# A plant whose leaving arc closes near a rung may move one rung of the ladder (x1.5 at
# most), and the median over plants with it.
_LADDER = Tolerance(rtol=0.5, why="a plant near a rung may move one rung (x1.5 at most)")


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
    horizon: float = Field(25.0, gt=0.0, description="simulated time of the PDE check "
                           "and the trajectory, and the shortest reduced run")
    settle_tol: Annotated[float, Field(gt=0.0)] | None = Field(
        1e-12, description="each case's reduced loops run until the exact loop's tail is "
        "<= settle_tol (1/time), and their offset is read there (None: at the horizon)")
    max_horizon: float = Field(400.0, gt=0.0, description="the longest a reduced loop runs "
                               "to settle")
    actuation: Literal["saturated", "raw"] = Field(
        "saturated", description="the plant receives max(û, 0) (saturated) or û (raw, "
        "for diagnosis)")
    pde_check_plants: Annotated[int, Field(ge=0)] | None = Field(
        None, description="plants whose cases the PDE re-runs as the check of the "
        "reduction (default: all; 0: none)")
    tol: float = Field(1e-2, gt=0.0, description="bound on the tail of r(η) for a pass")
    agreement_rtol: float = Field(0.01, gt=0.0, description="agreement's floor on the "
                                  "tail, relative to r(η(0))")
    trajectory_points: int = Field(200, ge=2, description="points of the stored trajectory")
    certificate: bool = Field(True, description="certify every case (coverage and the "
                              "theorem's check)")
    transfer_grids: tuple[Annotated[int, Field(ge=7)], ...] = Field(
        (), description="grid sizes on which the closed loop also runs as its own split "
        "grid-<n>: grid transfer in the loop (never the default)")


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
_EXACT_CODE_VERSION = "4"
# The δ grid of the mu_c_curve series (1/time) and the directions on its ℓ1 spheres.
_CURVE_DELTAS = np.geomspace(1e-5, 1e-2, 13)
_CURVE_DIRECTIONS = 64
_BETA, _EPSILON = DEFAULT_BETA, DEFAULT_EPSILON


def _certificate_module() -> Any:
    """:mod:`lsbench.control.certificate` (imported on first use: the task's import
    stays light)."""
    from lsbench.control import certificate

    return certificate


@dataclass(frozen=True, eq=False)
class _Start:
    """A case's equilibrium (None: infeasible setpoint), exact ζ and level c = V1(η(0))."""

    eq: Equilibrium | None
    zeta: tuple[float, float]
    level: float


def _start(case: ClosedLoopCase) -> _Start:
    try:
        eq = case.plant.steady_state(case.x1star0)
        level = float(lyapunov_v1(case.reduced_start(eq), stability_constants(eq)))
    except LsbenchError:
        return _Start(None, (np.nan, np.nan), np.nan)
    return _Start(eq, (eq.zeta1, eq.zeta2), level)


def _certified(case: ClosedLoopCase, start: _Start) -> float:
    """The largest δ the proof covers the start at (``V1(η0) < c*_δ`` and the proof's
    lower bound on c: :func:`lsbench.control.certificate.certified_delta`; 0: outside
    even ``Ω_{c*_0}``)."""
    if start.eq is None or not np.isfinite(start.level):
        return 0.0
    try:
        return float(_certificate_module().certified_delta(
            case.plant, start.eq, start.level, beta=_BETA, epsilon=_EPSILON))
    except LsbenchError:
        return 0.0


def _bounds(case: ClosedLoopCase, start: _Start, delta: float) -> StateBound | None:
    """Theorem ``thm-spas``'s bounds on ``case`` at error size ``delta`` (None: none)."""
    if start.eq is None:
        return None
    try:
        bounds: StateBound = _certificate_module().theorem_bounds(
            case.plant, start.eq, start.level, delta, beta=_BETA, epsilon=_EPSILON)
    except LsbenchError:
        return None
    return bounds


def _certified_all(cases: Sequence[ClosedLoopCase], starts: Sequence[_Start]) -> FloatArray:
    """:func:`_certified` of every case, the cases of one plant searched side by side
    (:func:`lsbench.control.certificate.certified_delta_many`); one at a time if that
    refuses them."""
    usable = [i for i, s in enumerate(starts) if s.eq is not None and np.isfinite(s.level)]
    out = np.zeros(len(cases))
    if not usable:
        return out
    try:
        out[usable] = _certificate_module().certified_delta_many(
            [cases[i].plant for i in usable], [starts[i].eq for i in usable],
            [starts[i].level for i in usable], beta=_BETA, epsilon=_EPSILON)
    except LsbenchError:
        out[usable] = [_certified(cases[i], starts[i]) for i in usable]
    return out


def certified_deltas(cases: Sequence[ClosedLoopCase]) -> list[float]:
    """The δ certified for each case (0 where even ``Ω_{c*_0}`` misses the start, or where
    no ball of the proof's lower bound on c fits in ``Ω_{V1(η0)}``), 1/time."""
    return [float(d) for d in _certified_all(cases, [_start(case) for case in cases])]


@dataclass(frozen=True, eq=False)
class _ExactSet:
    """What depends on the case set alone: the exact controller's reduced runs (all
    cases) and PDE runs (the checked ones), each case's start and certified δ, and the
    mu_c_curve series of the default plant."""

    starts: tuple[_Start, ...]
    certified: FloatArray
    reduced: tuple[ClosedLoopMetrics, ...]
    pde: tuple[ClosedLoopMetrics, ...]
    curve: dict[str, tuple[float, ...]] | None
    # Where each case is read (time): the exact loop settled there (settled), or it ran
    # to max_horizon; and the exact reduced runs at the PDE's horizon, the PDE's check.
    horizons: FloatArray | None = None
    settled: NDArray[np.bool_] | None = None
    at_pde_horizon: tuple[ClosedLoopMetrics, ...] = ()


def _mu_c_curve(case: ClosedLoopCase, start: _Start) -> dict[str, tuple[float, ...]] | None:
    """μ_c(δ) at the case's level beside the worst r(η∞) over the ℓ1 sphere of radius δ,
    on :data:`_CURVE_DELTAS` (points where either is undefined are left out)."""
    if start.eq is None:
        return None
    angle = np.linspace(0.0, 2 * np.pi, _CURVE_DIRECTIONS, endpoint=False)
    unit = np.stack([np.cos(angle), np.sin(angle)], axis=1)
    unit /= np.abs(unit).sum(axis=1, keepdims=True)
    points: list[tuple[float, float, float]] = []
    for delta in _CURVE_DELTAS:
        bounds = _bounds(case, start, float(delta))
        try:
            _, r_inf = _certificate_module().closed_loop_offset(case.plant, start.eq,
                                                                delta * unit)
        except LsbenchError:
            continue
        mu_c = getattr(bounds, "mu_c", np.nan)
        worst = float(np.max(r_inf))
        if np.isfinite(mu_c) and np.isfinite(worst):
            points.append((float(delta), float(mu_c), worst))
    if not points:
        return None
    cols = list(zip(*points, strict=True))
    return {"delta": cols[0], "mu_c": cols[1], "offset": cols[2]}


@lru_cache(maxsize=8)
def _exact_set(key: tuple[object, ...], cases: tuple[ClosedLoopCase, ...], horizon: float,
               tol: float, actuation: str, checked: int, certify: bool,
               settle: tuple[float, float] | None = None) -> _ExactSet:
    """The exact-ζ controller's runs and the certificates of ``cases`` (``key``: the case
    set's options and :data:`_EXACT_CODE_VERSION`), computed once per process. The exact
    runs are checked against the theorem with δ = 0 (μ_c = 0) on the cases it covers.
    ``settle = (settle_tol, max_horizon)``: each case's reduced runs last until the exact
    loop's tail is <= settle_tol (:func:`~lsbench.control.closed_loop.settle_horizons`);
    None: ``horizon``. The PDE runs last ``horizon``, checked against reduced runs as long."""
    starts = tuple(_start(case) for case in cases)
    certified = _certified_all(cases, starts) if certify else np.full(len(cases), np.nan)
    bounds = [_bounds(c, s, 0.0) if d > 0 else None
              for c, s, d in zip(cases, starts, certified, strict=True)]
    options: dict[str, Any] = dict(label="exact", horizon=horizon, tol=tol,
                                   actuation=actuation)
    horizons, settled = (None, None) if settle is None else settle_horizons(
        cases, [None] * len(cases), settle[0], horizon=horizon, max_horizon=settle[1],
        actuation=actuation)  # type: ignore[arg-type]
    reduced = tuple(run_cases(cases, [None] * len(cases), model="reduced", bounds=bounds,
                              horizons=horizons, **options))
    pde = tuple(run_cases(cases[:checked], [None] * checked, model="pde", **options)) \
        if checked else ()
    at_pde = reduced[:checked] if settle is None else tuple(
        run_cases(cases[:checked], [None] * checked, model="reduced", **options))
    default = next((i for i, c in enumerate(cases) if c.name == "default-perturbed"), None)
    curve = None if default is None or not certify else _mu_c_curve(cases[default],
                                                                      starts[default])
    return _ExactSet(starts, certified, reduced, pde, curve, horizons, settled, at_pde)


def _errors(zetas: Sequence[FloatArray | None], exact: _ExactSet) -> FloatArray:
    """e_i = ζ_i − ζ̂_i (cases, 2) of each case's prediction (NaN where it has none)."""
    return np.array([[np.nan, np.nan] if z is None else [s.zeta[0] - z[0], s.zeta[1] - z[1]]
                     for z, s in zip(zetas, exact.starts, strict=True)])


def _loop_steps(cases: Sequence[ClosedLoopCase], horizon: float,
                horizons: FloatArray | None = None) -> int:
    """Steps of dt = da over ``horizon`` (or case i's ``horizons[i]``) for each case under
    the approximate controller: the denominator of the per-step times (nominal for the
    reduced model)."""
    own = np.full(len(cases), horizon) if horizons is None else horizons
    return sum(max(1, round(float(t) / case.plant.grid.h))
               for case, t in zip(cases, own, strict=True))


def _reading_metrics(exact: _ExactSet) -> list[Metric]:
    """Where the offsets are read (split ""; the same for every approximator): the exact
    loop's largest tail there (``exact_tail_max``, 1/time; its median
    ``exact_tail_median``), the median and largest horizon (``read_horizon_median``,
    ``read_horizon_max``, time) and the cases whose exact loop had not settled by
    ``max_horizon`` (``unsettled_cases``)."""
    tails = np.array([np.nan if r.ultimate_bound is None else r.ultimate_bound
                      for r in exact.reduced], dtype=np.float64)
    out = []
    if np.isfinite(tails).any():
        out += [Metric(name="exact_tail_max", value=float(np.nanmax(tails)), unit=RATE,
                       better="none"),
                Metric(name="exact_tail_median", value=float(np.nanmedian(tails)),
                       unit=RATE, better="none")]
    if exact.horizons is not None and exact.settled is not None:
        out += [Metric(name="read_horizon_median", value=float(np.median(exact.horizons)),
                       unit="time", better="none"),
                Metric(name="read_horizon_max", value=float(np.max(exact.horizons)),
                       unit="time", better="none"),
                Metric(name="unsettled_cases", value=float(np.sum(~exact.settled)),
                       unit="1", better="none")]
    return out


def _spec(name: str, title: str, unit: str = "1", **kwargs: Any) -> MetricSpec:
    """A MetricSpec; the rank-test fields are passed only where MetricSpec has them."""
    known = {f.name for f in fields(MetricSpec)}
    return MetricSpec(name, title, unit, **{k: v for k, v in kwargs.items() if k in known})


_PLANTS = " (per plant, bootstrap over plants)"


class ClosedLoopTask(TaskBase[ClosedLoopOptions]):
    """The approximate controller's closed loops against the exact one's, on the reduced
    model with the PDE as its check (see the module docstring)."""

    name: ClassVar[str] = "closed-loop"
    version: ClassVar[str] = "5"
    Options: ClassVar[type[TaskOptions]] = ClosedLoopOptions
    notes: ClassVar[tuple[str, ...]] = (
        "Offsets are read at steady state: each case's reduced loops run until the exact "
        "loop's tail is at most settle_tol (1e-12 unless the suite sets it), "
        "{read_horizon_median:.0f} time units at the median and {read_horizon_max:.0f} at "
        "most; the largest exact tail there is {exact_tail_max:.1e} ({unsettled_cases:.0f} "
        "cases unsettled by max_horizon). At the former 25 time units the exact loop's own "
        "transient was left in the offset. The predicted offset, the closed-form r(η∞), is "
        "its check.",
        "The plant receives the physical input max(û, 0) (option actuation), as in the "
        "adaptive task; saturated_share is the share of a case's simulated time with û < 0, "
        "mean of a plant's cases.",
    )
    metrics: ClassVar[tuple[MetricSpec, ...]] = (
        _spec("offset", "offset", RATE, primary=True, split="", headline=30, other_splits=True,
              headline_title="closed-loop offset", tolerance=_OFFSET,
              rank_test="wilcoxon", rank_on=None,
              help="tail of r(η) under ζ̂ minus under the exact ζ, median of a plant's "
                   "cases" + _PLANTS),
        _spec("agreement", "agreement", better="higher", split="", style="fraction",
              other_splits=True,
              headline=31, headline_title="closed-loop agreement", tolerance=_SHARE,
              help="share of the cases the exact controller passes whose tail stays within "
                   "max(2 x exact, 1 % of r(η0))" + _PLANTS),
        _spec("coverage", "covered", better="higher", split="", style="fraction",
              tolerance=_SHARE,
              help="share of cases with V1(η0) < c*_δ at the plant's own δ = |e1| + |e2|"),
        _spec("theorem_held", "theorem held", better="higher", split="", style="fraction",
              tolerance=_SHARE,
              help="covered cases: û ≥ 0 and r(η(t)) ≤ β_c(r(η0), t) + μ_c(δ) throughout"),
        _spec("invariance_held", "Ω_c kept", better="higher", split="", style="fraction",
              tolerance=_SHARE, help="covered cases: η(t) stays in Ω_c, c = V1(η0)"),
        _spec("theorem_informative", "theorem informative", better="none", split="",
              style="fraction", tolerance=_SHARE,
              help="covered cases whose bound β_c(r(η0), t) + μ_c(δ) drops below R(c) = "
                   "max r on Ω_c within the run: elsewhere 'theorem held' cannot fail "
                   "while Ω_c is kept" + _PLANTS),
        _spec("mu_c_informative", "μ_c < R(c)", better="none", split="", style="fraction",
              board=False, tolerance=_SHARE,
              help="covered cases whose ultimate bound μ_c(δ) lies below R(c)" + _PLANTS),
        _spec("theorem_bound_ratio", "bound / R(c)", better="none", split="", board=False,
              tolerance=_THEOREM_RATIO,
              help="per plant the least over its covered cases of min_t (β_c + μ_c) / R(c) "
                   "(above 1: its theorem check cannot fail), median over plants"),
        _spec("mu_c_ratio", "μ_c / R(c)", better="none", split="", board=False,
              tolerance=_THEOREM_RATIO,
              help="per plant the least μ_c(δ) / R(c) over its covered cases, median over "
                   "plants"),
        _spec("predicted_offset", "predicted offset", RATE, better="none", split="",
              tolerance=_OFFSET,
              help="r(η∞) of the closed-loop equilibrium under the plant's (e1, e2)"),
        _spec("newly_negative", "new u < 0", better="lower", split="", style="count",
              tolerance=_NEGATIVE, help="cases with û < 0 where the exact u stays ≥ 0"),
        _spec("min_u_gap", "min u gap", RATE, better="higher", split="", tolerance=_LOOP,
              help="min over cases of (min û − min u of the exact controller)"),
        _spec("ultimate_bound_ratio_median", "tail ratio (median)", split="",
              tolerance=_RATIO, help="median over cases of tail under ζ̂ / under the exact ζ"),
        _spec("ultimate_bound_ratio_p95", "tail ratio (P95)", split="", tolerance=_RATIO,
              help="95th percentile over cases of tail under ζ̂ / under the exact ζ"),
        _spec("outside_converged", "outside: converged", better="higher", split="",
              style="fraction", tolerance=_CASE_SHARE,
              help="uncovered cases whose tail is ≤ tol (input saturated at 0)"),
        _spec("outside_saturated_time", "outside: time saturated", "time", split="",
              tolerance=_SATURATED, help="uncovered cases: mean time with û < 0"),
        _spec("saturated_share", "time saturated", split="", style="fraction",
              tolerance=_SATURATED,
              help="share of a case's simulated time with û < 0, where the plant receives "
                   "max(û, 0) = 0, mean of a plant's cases" + _PLANTS),
        _spec("outside_offset", "outside: offset", RATE, split="", tolerance=_OFFSET,
              help="uncovered cases: median offset"),
        _spec("plants", "plants", better="none", split="", style="count", tolerance=_COUNT,
              help="plants (the unit of the intervals and paired tests)"),
        _spec("cases_per_plant", "cases per plant", better="none", split="", style="count",
              tolerance=_COUNT, help="starts per plant (the most of any plant)"),
        _spec("pde_agreement", "PDE agrees", better="higher", split="pde", style="fraction",
              tolerance=_CASE_SHARE,
              help="cases the PDE re-ran whose outcome (tail ≤ tol) the reduced model shares"),
        _spec("pde_tail_gap", "PDE tail gap", RATE, split="pde", tolerance=_LOOP,
              help="largest |tail PDE − tail reduced| on those cases"),
        _spec("pde_cases", "PDE cases", better="none", split="pde", style="count",
              tolerance=_COUNT, help="cases the PDE re-ran"),
        _spec("slope_delta", "slope on δ", better="none", split="delta", tolerance=_SLOPE,
              help="least-squares slope through 0 of the per-plant offset on |e1| + |e2|"),
        _spec("slope_ediff", "slope on |e1 − e2|", better="none", split="delta",
              tolerance=_SLOPE,
              help="least-squares slope through 0 of the per-plant offset on |e1 − e2|"),
        *(_spec(f"spearman_{m}{end}", f"Spearman ({label}){title}", better="none",
                split="delta", tolerance=_RANK, board=not end,
                help=f"rank correlation of the per-plant offset with {label}{what}"
                     + ("" if end else " (its interval: a bootstrap over plants)"))
          for m, label in (("delta", "δ"), ("ediff", "|e1 − e2|"))
          for end, title, what in (("", "", ""), ("_lo", " lo", ": 95 % bootstrap low"),
                                   ("_hi", " hi", ": 95 % bootstrap high"))),
        _spec("mu_c_looseness", "μ_c / offset", better="none", split="delta",
              tolerance=_SLOPE,
              help="median over covered plants of the theorem's μ_c(δ) over the offset"),
        _spec("equilibrium_level_max", "max V1(η∞)", RATE, better="none", board=False,
              tolerance=_LEVEL,
              help="largest level V1 of the closed-loop equilibrium at a plant's own errors: "
                   "no Ω_c below it is invariant"),
        _spec("invariance_counterexamples", "cases below V1(η∞)", better="none",
              board=False, tolerance=_FLIP_COUNT,
              help="covered cases whose level V1(η0) lies below their plant's V1(η∞)"),
        _spec("min_covered_level", "least covered level", RATE, better="none", board=False,
              tolerance=_COVERED_LEVEL, help="the smallest V1(η0) of a covered case"),
        _spec("delta_effect", "offset vs δ", better="none", board=False, tolerance=_SERIES),
        _spec("mu_c_curve", "μ_c curve", better="none", board=False, tolerance=_SERIES),
        _spec("theorem_violation", "theorem violated", better="none", board=False,
              tolerance=_LISTED),
        _spec("invariance_violation", "Ω_c left", better="none", board=False,
              tolerance=_LISTED),
        _spec("exact_theorem_held", "exact: theorem held", better="none", board=False,
              tolerance=_SHARE),
        _spec("exact_invariance_held", "exact: Ω_c kept", better="none", board=False,
              tolerance=_SHARE),
        _spec("theorem_informative_exact", "exact: theorem informative", better="none",
              board=False, tolerance=_SHARE,
              help="cases the exact controller is covered on whose bound β_c(r(η0), t) "
                   "drops below R(c) within the run (0: exact_theorem_held cannot fail)"),
        _spec("theorem_bound_ratio_exact", "exact: bound / R(c)", better="none",
              board=False, tolerance=_EXACT_RATIO,
              help="least over those cases of min_t β_c(r(η0), t) / R(c)"),
        _spec("invariant_level_multiple", "invariant level / V1(η∞)", better="none",
              split="delta", board=False, tolerance=_LADDER,
              help="per plant at its (e1, e2) the smallest m on the ladder whose Ω_c, "
                   "c = m V1(η∞), no start on its boundary leaves; median over plants"),
        _spec("invariant_level_unfound", "no invariant level", better="none",
              split="delta", board=False, style="count", tolerance=_FLIP_COUNT,
              help="plants with no invariant level set on the ladder (up to 100 V1(η∞))"),
        _spec("exact_pde_agreement", "exact: PDE agrees", better="none", board=False,
              tolerance=_CASE_SHARE),
        _spec("exact_pde_tail_gap", "exact: PDE tail gap", RATE, better="none", board=False,
              tolerance=_EXACT_LOOP),
        _spec("exact_pde_cases", "exact: PDE cases", better="none", board=False,
              tolerance=_COUNT),
        _spec("max_delta", "max δ", RATE, better="none", board=False, tolerance=_DELTA),
        _spec("failed_cases", "failed cases", board=False, tolerance=_COUNT),
        _spec("exact_tail_max", "exact tail at the read", RATE, better="none", board=False,
              tolerance=_READ_TAIL,
              help="largest tail of the exact loop where the offsets are read: <= "
                   "settle_tol unless a case ran to max_horizon"),
        _spec("exact_tail_median", "exact tail at the read (median)", RATE, better="none",
              board=False, tolerance=_READ_TAIL),
        _spec("read_horizon_median", "read at (median)", "time", better="none",
              board=False, tolerance=_READ_HORIZON,
              help="median over cases of the horizon at which the offset is read"),
        _spec("read_horizon_max", "read at (max)", "time", better="none", board=False,
              tolerance=_READ_HORIZON),
        _spec("unsettled_cases", "unsettled cases", better="none", board=False,
              tolerance=_UNSETTLED,
              help="cases whose exact loop had not settled by max_horizon"),
        _spec("predict_time_per_step", "predict time per step", "s", style="time",
              board=False, tolerance=NOT_JUDGED),
        _spec("harness_time_per_step", "harness time per step", "s", style="time",
              board=False, tolerance=NOT_JUDGED),
        _spec("trajectory", "trajectory passed", better="none", board=False,
              tolerance=_TRAJECTORY),
    )

    @property
    def _settle(self) -> tuple[float, float] | None:
        """``(settle_tol, max_horizon)`` of the reading at steady state (None: off)."""
        opts = self.options
        if opts.settle_tol is None:
            return None
        return float(opts.settle_tol), max(float(opts.max_horizon), float(opts.horizon))

    def cases(self, context: TaskContext) -> tuple[ClosedLoopCase, ...]:
        """This cell's cases: the option's grid or the suite's, capped by ``max_cases``."""
        opts = self.options
        n = opts.n if opts.n is not None else context.suite.dataset.n
        A = opts.A if opts.A is not None else context.suite.dataset.A
        cases = closed_loop_cases(opts.plants, opts.plant_seed, n, A, opts.random_starts,
                                  opts.start_radius, opts.start_amplitude)
        return cases[:context.approximator.max_cases]

    def _checked(self, groups: Sequence[Sequence[int]]) -> int:
        """How many leading cases the PDE re-runs: those of the first pde_check_plants."""
        limit = self.options.pde_check_plants
        chosen = groups if limit is None else groups[:limit]
        return sum(len(g) for g in chosen)

    def run(self, approximator: Approximator, context: TaskContext, seed: int) -> list[Metric]:
        opts = self.options
        cases = self.cases(context)
        groups = plant_groups([id(case.plant) for case in cases])
        checked = self._checked(groups)
        key = (opts.plants, opts.plant_seed, cases[0].plant.grid.n, cases[0].plant.grid.A,
               opts.random_starts, opts.start_radius, opts.start_amplitude, len(cases),
               _EXACT_CODE_VERSION)
        exact = _exact_set(key, cases, opts.horizon, opts.tol, opts.actuation, checked,
                           opts.certificate, self._settle)

        clock = LoopClock(partial(checked_predict, approximator))
        with clock.loop():
            zetas, reasons = predict_cases(cases, clock)
        errors = _errors(zetas, exact)
        table_bounds, mu_c = self._bounds(cases, exact, errors)
        with clock.loop():
            runs = run_cases(cases, zetas, label=approximator.name, reasons=reasons,
                             model="reduced", horizon=opts.horizon, tol=opts.tol,
                             actuation=opts.actuation, bounds=table_bounds,
                             horizons=exact.horizons)
        metrics = clock.metrics(_loop_steps(cases, opts.horizon, exact.horizons),
                                split="reduced")
        metrics += _reading_metrics(exact)
        table = self._table(runs, exact, errors, mu_c, groups)
        predicted = self._predicted(cases, exact, table)
        metrics += plant_metrics(table, predicted, opts.certificate)
        metrics += saturation_metrics(
            table, opts.horizon if exact.horizons is None else exact.horizons)
        if opts.certificate:
            metrics += outside_metrics(table)
            metrics += violation_metrics(table, [c.name for c in cases])
            metrics += self._exact_checks(exact)
        metrics += delta_metrics(table, predicted)
        if opts.certificate:
            metrics += self._invariance_floor(cases, exact, table)
            metrics += self._invariant_levels(cases, exact, table)
        if exact.curve is not None:
            metrics.append(Metric(name="mu_c_curve", value=float(len(exact.curve["delta"])),
                                  unit="1", split="delta", better="none", series=exact.curve))
        metrics += self._pde_check(approximator, cases[:checked], runs[:checked], exact,
                                   zetas[:checked], reasons[:checked])
        metrics += self._trajectory(approximator, cases[0])
        for n in opts.transfer_grids:
            metrics += self._grid_transfer(approximator, context, n)
        return metrics

    def _grid_transfer(self, approximator: Approximator, context: TaskContext, n: int
                       ) -> list[Metric]:
        """Split ``grid-<n>``: offset and agreement (and the predicted offset) of the same
        cases built on an n-point grid: what a model trained on the dataset grid does to
        the loop on another one. Scored as the main split, without the certificates."""
        opts = self.options
        A = opts.A if opts.A is not None else context.suite.dataset.A
        cases = closed_loop_cases(opts.plants, opts.plant_seed, n, A, opts.random_starts,
                                  opts.start_radius, opts.start_amplitude
                                  )[:context.approximator.max_cases]
        groups = plant_groups([id(case.plant) for case in cases])
        key = (opts.plants, opts.plant_seed, n, A, opts.random_starts, opts.start_radius,
               opts.start_amplitude, len(cases), _EXACT_CODE_VERSION)
        exact = _exact_set(key, cases, opts.horizon, opts.tol, opts.actuation, 0, False,
                           self._settle)

        zetas, reasons = predict_cases(cases, partial(checked_predict, approximator))
        errors = _errors(zetas, exact)
        runs = run_cases(cases, zetas, label=approximator.name, reasons=reasons,
                         model="reduced", horizon=opts.horizon, tol=opts.tol,
                         actuation=opts.actuation, horizons=exact.horizons)
        table = self._table(runs, exact, errors, np.full(len(cases), np.nan), groups)
        kept = {"offset", "agreement", "predicted_offset", "max_delta", "plants",
                "cases_per_plant", "failed_cases"}
        return [m.model_copy(update={"split": f"grid-{n}"})
                for m in plant_metrics(table, self._predicted(cases, exact, table), False)
                if m.name in kept]

    def _table(self, runs: Sequence[ClosedLoopMetrics], exact: _ExactSet, errors: FloatArray,
               mu_c: FloatArray, groups: Sequence[Sequence[int]]) -> CaseTable:
        """The per-case table of ``runs`` against the exact runs, on the task's rules."""
        return CaseTable(approx=runs, exact=exact.reduced, errors=errors,
                         certified=exact.certified, mu_c=mu_c, groups=groups,
                         tol=self.options.tol, agreement_rtol=self.options.agreement_rtol)

    def _bounds(self, cases: Sequence[ClosedLoopCase], exact: _ExactSet, errors: FloatArray
                ) -> tuple[list[StateBound | None], FloatArray]:
        """Each covered case's theorem bounds at its own δ_i, and their μ_c (NaN: none)."""
        delta = np.abs(errors).sum(axis=1)
        bounds: list[StateBound | None] = [None] * len(cases)
        mu_c = np.full(len(cases), np.nan)
        if not self.options.certificate:
            return bounds, mu_c
        for i, case in enumerate(cases):
            if np.isfinite(delta[i]) and delta[i] < exact.certified[i]:
                bounds[i] = _bounds(case, exact.starts[i], float(delta[i]))
                mu_c[i] = float(getattr(bounds[i], "mu_c", np.nan))
        return bounds, mu_c

    def _equilibria(self, cases: Sequence[ClosedLoopCase], exact: _ExactSet,
                    table: CaseTable) -> tuple[FloatArray, FloatArray]:
        """Per plant at its (e1, e2): r(η∞) and V1(η∞) of the closed-loop equilibrium
        (NaN where undefined)."""
        errors = table.plant_errors()
        r, v1 = (np.full(len(table.groups), np.nan) for _ in range(2))
        for p, index in enumerate(table.groups):
            start = exact.starts[index[0]]
            if start.eq is None or not np.isfinite(errors[p]).all():
                continue
            try:
                eta_inf, r_inf = _certificate_module().closed_loop_offset(
                    cases[index[0]].plant, start.eq, errors[p][None])
            except LsbenchError:
                continue
            r[p] = float(np.asarray(r_inf).reshape(-1)[0])
            v1[p] = float(np.asarray(lyapunov_v1(np.asarray(eta_inf).reshape(-1, 2),
                                                 stability_constants(start.eq))).reshape(-1)[0])
        r[~np.isfinite(r)] = np.nan
        return r, v1

    def _predicted(self, cases: Sequence[ClosedLoopCase], exact: _ExactSet,
                   table: CaseTable) -> FloatArray:
        """r(η∞) per plant at its (e1, e2) (NaN where undefined)."""
        return self._equilibria(cases, exact, table)[0]

    def _invariance_floor(self, cases: Sequence[ClosedLoopCase], exact: _ExactSet,
                          table: CaseTable) -> list[Metric]:
        """Split "delta": with e ≠ 0 the loop settles at η∞ ≠ 0, so no level set Ω_c with
        c < V1(η∞) can be invariant, although Theorem ``thm-spas`` states invariance for
        every c ∈ (0, c*_δ). ``equilibrium_level_max``: the largest V1(η∞) over the plants
        at their own (e1, e2) (1/time; 0 for the exact ζ); ``invariance_counterexamples``:
        the covered cases whose level V1(η0) lies below their plant's V1(η∞);
        ``min_covered_level``: the smallest V1(η0) of a covered case."""
        per_plant = self._equilibria(cases, exact, table)[1]
        floor = np.full(len(cases), np.nan)
        for p, index in enumerate(table.groups):
            floor[list(index)] = per_plant[p]
        covered = table.covered
        levels = [exact.starts[i].level for i in np.flatnonzero(covered)]
        out = []
        if np.isfinite(floor).any():
            out.append(Metric(name="equilibrium_level_max", value=float(np.nanmax(floor)),
                              unit=RATE, split="delta", better="none"))
            below = [i for i in np.flatnonzero(covered)
                     if np.isfinite(floor[i]) and exact.starts[i].level < floor[i]]
            out.append(Metric(name="invariance_counterexamples", value=float(len(below)),
                              unit="1", split="delta", better="none"))
        if levels:
            out.append(Metric(name="min_covered_level", value=float(min(levels)), unit=RATE,
                              split="delta", better="none"))
        return out

    def _exact_checks(self, exact: _ExactSet) -> list[Metric]:
        """The theorem's check on the exact controller (δ = 0) over the cases it covers
        (:func:`~lsbench.tasks.closed_loop_scores.exact_theorem_metrics`): held and kept
        are 1 unless the code or the theorem is wrong; informative says whether they
        could have been anything else."""
        return exact_theorem_metrics(exact.reduced, exact.certified)

    def _invariant_levels(self, cases: Sequence[ClosedLoopCase], exact: _ExactSet,
                          table: CaseTable) -> list[Metric]:
        """Split "delta": per plant at its own (e1, e2), the smallest multiple m of
        V1(η∞) whose Ω_c the loop keeps (:func:`lsbench.control.certificate.
        invariant_level`, under the task's actuation); plants with δ_i <=
        DELTA_FLOOR have none (η∞ is rounding there)."""
        errors = table.plant_errors()
        multiples = np.full(len(table.groups), np.nan)
        unfound = 0
        for p, index in enumerate(table.groups):
            start = exact.starts[index[0]]
            if (start.eq is None or not np.isfinite(errors[p]).all()
                    or np.abs(errors[p]).sum() <= DELTA_FLOOR):
                continue
            try:
                found = _certificate_module().invariant_level(
                    cases[index[0]].plant, start.eq, errors[p], beta=_BETA,
                    epsilon=_EPSILON, actuation=self.options.actuation).multiple
            except LsbenchError:
                continue
            if found is None:
                unfound += 1
            else:
                multiples[p] = found
        return invariant_level_metrics(multiples, unfound)

    def _pde_check(self, approximator: Approximator, cases: Sequence[ClosedLoopCase],
                   reduced: Sequence[ClosedLoopMetrics], exact: _ExactSet,
                   zetas: Sequence[FloatArray | None], reasons: Sequence[str | None]
                   ) -> list[Metric]:
        """Split "pde": the approximate controller's PDE runs on the checked cases against
        its reduced runs (and the exact controller's, as ``exact_pde_*``), both over the
        option ``horizon``: the PDE's check of the reduction is a check of the transient,
        and the reduced runs read at steady state are re-run that long (``zetas``,
        ``reasons``: the reduced runs' ζ̂; the laws are cached, so that costs RK4 only)."""
        if not cases:
            return []
        opts = self.options
        if exact.horizons is not None:
            reduced = run_cases(cases, zetas, label=approximator.name, reasons=reasons,
                                model="reduced", horizon=opts.horizon, tol=opts.tol,
                                actuation=opts.actuation)

        def zeta_hat(k: FloatArray, mu: FloatArray, a: FloatArray) -> FloatArray:
            return checked_predict(approximator, k, mu, a)

        clock = LoopClock(zeta_hat)
        with clock.loop():
            zetas, reasons = predict_cases(cases, clock)
            pde = run_cases(cases, zetas, label=approximator.name, reasons=reasons,
                            model="pde", horizon=opts.horizon, tol=opts.tol,
                            actuation=opts.actuation)
        return (pde_metrics(reduced, pde, opts.tol)
                + pde_metrics(exact.at_pde_horizon[:len(cases)], exact.pde, opts.tol,
                              "exact_")
                + clock.metrics(_loop_steps(cases, opts.horizon), split="pde"))

    def _trajectory(self, approximator: Approximator, case: ClosedLoopCase) -> list[Metric]:
        """Total prey and predator populations and û over time on the Figure 5 case."""
        plant = case.plant
        try:
            z = checked_predict(approximator, plant.k, plant.mu, plant.grid.a)
            run = run_closed_loop(case, z, model="pde", horizon=self.options.horizon,
                                  label=approximator.name, tol=self.options.tol,
                                  actuation=self.options.actuation)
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
