"""The adaptive task: the approximator queried online inside the adaptive loop (``sec-adaptive``).

The Figure 6 setting: the default plant (:func:`lsbench.control.default_plant`) starts
from the Figure 5 state with mismatched estimates (k̂(0), μ̂(0)) (two other members of
the paper's family, :func:`lsbench.control.scenarios.figure6_estimates`); the update
laws eq. ``eq:khat-update`` and eq. ``eq:uhat-update`` adapt them while the controller
uses ``ζ̂_i(t) = Ĝ_LS(k̂_i(t), μ̂_i(t))`` from the approximator at every step.

Actuation (``actuation``, task version 7): the plant receives the physical dilution
``max(û, 0)`` by default (``"saturated"``), as the closed-loop task's plants do; the update
laws see the same applied input (:mod:`lsbench.control.adaptive`). ``"raw"`` feeds û as
computed, negative values included, as the paper's loop (and task version 6) did: there
the exact-G_LS loop's û dips below 0 on many family plants (quick's 20 cases: 7 of them,
down to −1.8). Either way ``min_u`` is the commanded û's minimum and ``saturated_share``
the share of the loop's steps with û < 0: the time spent saturated at 0 (under the raw
actuation, the time the plant was fed a negative dilution).

Metrics (split ``figure6``): ``final_u_error`` ``|u(T) − u*|`` and ``final_eta``
``max_i |η_i(T)|`` (how close the loop ends to the target dilution and equilibrium),
``final_zeta_error`` ``max_i |ζ̂_i(T) − ζ_i|``, ``min_u``, ``u_violations``,
``saturated_share``, ``passed`` (completed and both final errors ≤ ``tol``; under the raw
actuation also û ≥ 0 throughout) and ``seconds_per_step`` (its share of the batch's
wall time per step, the approximator included: the batch's time over its loops), split
into ``predict_time_per_step`` (inside ``predict``) and ``harness_time_per_step``
(lsbench's own code: plant, update laws, controller gains).

The Figure 6 loop and the cases below run as one batch: one ``predict`` call per step
asks Figure 6's ζ̂ (afresh at every step, as the paper's loop does, by default) together
with the cases' rows that the trigger asks for (task version 6; version 5 ran Figure 6
apart, 12,500 calls of 2 rows, and timed it alone). ``figure6_query_tolerance`` > 0 puts
Figure 6 under the cases' trigger too (a suite's trade of fidelity for time: with fno at
1e-5 the batch makes 2,503 calls of 38,087 rows in all instead of 12,501 of 61,472, and
Figure 6's final |u(T) − u*| moves by 6e-9 with the exact operator); every species is
asked afresh at the last step, where the final errors are read.

Split ``cases``: ``plants × estimates`` adaptive loops drawn from the paper's family with
seed ``case_seed`` (:func:`lsbench.control.adaptive.adaptive_cases`: the closed-loop
task's plants at ``u* = ½ min(ζ1, ζ2)``, Figure 5 starts, mismatched estimates drawn
from the family), run in the batch above: one ``predict`` call per step covers the
cases' ``(k̂, μ̂)``. The unit of evidence is the plant, as in the closed loop: the
estimates of one plant share its dynamics (the intra-plant correlation of the per-case
values is 0.33 to 0.59 on the paper board), so every per-case metric below is stored one
value per plant (``per_case``, in plant order; task version 7; version 6 stored one per
case), the plant's median over its estimates for the medians, its mean for ``min_u``,
``passed`` and ``saturated_share``, and the board's intervals and paired tests resample
plants. A species' ζ̂ is asked afresh only when its estimates moved by more than
``query_tolerance`` (``sup |Δk̂| + sup |Δμ̂|``, default 1e-5) since its last query, and
held in between, for the approximator and the exact-G_LS loop alike: an event-triggered
sampled-data controller. Querying all 2 × 200 rows at each of the 12,500 steps would take
fno about 3 hours per seed on two cores; the trigger asks about 6 % of them (most during
the estimates' first transient), and the held ζ̂ lags the exact one by at most 1.5e-5 on
the default cases (about G_LS's Lipschitz constant times the tolerance), below every
learned approximator's error and the same in both loops of a pair. Every species is
asked afresh at the ``online_samples`` steps, where the online error is read. Per case,
then per plant as above:

- ``online_error_max`` (primary) and ``online_error_mean``: ``|Ĝ(k̂(t), μ̂(t)) −
  G_LS(k̂(t), μ̂(t))|`` over both species at ``online_samples`` evenly spaced steps of
  the case's own trajectory (the exact operator is evaluated there only, not at every
  step: a subsample keeps it cheap, and consecutive steps differ by ``dt`` only);
- ``final_u_error`` ``|u(T) − u*|`` and ``final_eta`` ``max_i |η_i(T)|`` (NaN where the
  case stopped early), beside ``exact_final_u_error`` and ``exact_final_eta`` of the
  exact-G_LS adaptive loop on the same case (computed once per case set, below);
- ``min_u`` (min of the commanded û over the run), ``saturated_share`` (the share of
  steps with û < 0, clipped to 0 under the default actuation) beside
  ``exact_saturated_share`` of the exact loop, ``passed`` (completed, both final errors
  ≤ ``tol``; û ≥ 0 is not asked: the exact loop's û dips below 0 on many family plants,
  which ``min_u`` and ``saturated_share`` report) and ``seconds_per_step`` (the batch's
  wall time per step and loop, the approximator included); ``plants`` and
  ``cases_per_plant`` (no split) say what the intervals rest on.

The exact-G_LS loop's finals and saturated share depend on the case set alone: they are
kept in the data cache (:func:`lsbench.data.datasets.data_dir`, keyed by the options, the
actuation and the source of the code that computes them), so that each approximator's
cell, in a process of its own, does not run them again.
"""

from __future__ import annotations

import hashlib
import importlib.util
import json
from collections.abc import Sequence
from functools import lru_cache
from pathlib import Path
from typing import Annotated, ClassVar, Literal

import numpy as np
from numpy.typing import NDArray
from pydantic import Field

from lsbench._version import __version__
from lsbench.approximator import Approximator
from lsbench.atomic import write_atomic
from lsbench.components import Metric, PerCase
from lsbench.control import DEFAULT_X1STAR0, default_plant, figure5_ic
from lsbench.control.adaptive import (
    AdaptiveCase,
    AdaptiveRun,
    adaptive_cases,
    simulate_adaptive_cases,
)
from lsbench.control.equilibrium import Equilibrium
from lsbench.control.pde import compiled_kernels
from lsbench.control.scenarios import figure6_estimates
from lsbench.control.trajectory import Actuation
from lsbench.data.datasets import data_dir
from lsbench.grid import AgeGrid, age_grid
from lsbench.operators import lotka_sharpe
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
from lsbench.tasks.closed_loop_scores import plant_groups
from lsbench.tasks.timing import loop_time_metrics

__all__ = ["AdaptiveOptions", "AdaptiveTask"]

FloatArray = NDArray[np.float64]

# Reproduction tolerances (lsbench.tasks.Tolerance). Shifting ζ̂ by δ moves the loop's
# final errors and min u by G δ with G <= 1 (measured on the Figure 6 loop: final ζ̂ error
# 1, |η(T)| 0.37, min u 0.40, |u(T) − u*| 0.25). Label-grade: G ZETA_ATOL and the loop's
# own sums (2e-14 with the JIT on and off), doubled: 1e-12. Learned: ζ̂ moves by
# LEARNED_RTOL of its error, which final_zeta_error measures at the end: 1e-2 of it.
_LOOP = Tolerance(rtol=LABEL_RTOL, atol=2e-10, learned_rtol=5 * LEARNED_RTOL,
                  scale="figure6/final_zeta_error",
                  why="G δζ̂ with G <= 1 for a ζ̂ within a numeric solver's 1e-10, through "
                      "the kink of max(û, 0); learned: 1e-2 of its own final ζ̂ error")
_PASSED = Tolerance(atol=1e-12, why="one loop's pass (0/1): exact; its final errors and min u "
                                    "behind it are judged")
_U_SAMPLES = Tolerance(rtol=1e-3, atol=2.0, why="samples with u < 0: a sample near 0 may "
                                                 "cross it; 2 samples and 0.1 % of the count")
# Split "cases". The online error is |ζ̂ − ζ| at the loop's estimates: label-grade ζ̂
# moves by ZETA_ATOL and the estimates it is asked at by G ZETA_ATOL, doubled: 1e-12;
# learned: ζ̂ moves by LEARNED_RTOL of its error, 5x that of the value itself.
_ONLINE = Tolerance(rtol=LABEL_RTOL, atol=2 * ZETA_ATOL, learned_rtol=5 * LEARNED_RTOL,
                    why="|ζ̂ − ζ| moves by ζ̂'s tolerance: 1e-12 label-grade; learned: 1e-2 "
                        "of itself")
# Shifting ζ̂ by δ moves the cases' final errors and min u by G δ with G <= 1.2
# (measured on the 20 default cases, n = 201: |u(T) − u*| 0.51, max |η(T)| 1.17, min u
# 0.63). Label-grade: G ZETA_ATOL and the loop's sums, doubled: 2e-12. Learned: ζ̂ moves
# by LEARNED_RTOL of its error, at most the worst case's online error (online_error_worst).
# Between code paths a numeric row's ζ̂ agrees to its solver's tolerance (bisection's
# 1e-10), not to the labels' 5e-13, and the plant's input max(û, 0) has a kink that a
# shifted zero crossing carries into the final state: 2e-10 for numeric rows.
_CASE_LOOP = Tolerance(rtol=LABEL_RTOL, atol=2e-10, learned_rtol=5 * LEARNED_RTOL,
                       scale="cases/online_error_worst",
                       why="G δζ̂ with G <= 1.2 for a ζ̂ within a numeric solver's 1e-10, "
                           "through the kink of max(û, 0); learned: 1e-2 of the worst "
                           "case's online error")
_EXACT_LOOP = Tolerance(rtol=LABEL_RTOL, atol=2 * ZETA_ATOL,
                        why="the exact-ζ loop's: G ZETA_ATOL and the loop's own rounding")
# Per plant (task version 7): a flipped case moves its plant's share by 1/estimates.
_CASE_PASSED = Tolerance(atol=1e-12, flips=0.2,
                         why="a case whose final error lies near tol may flip, moving its "
                             "plant's share: 20 % of the plants (rounded down; 1 of 5)")
# A step whose û lies within the loop's tolerance of 0 may cross it: 1 % of the steps.
_SATURATED = Tolerance(atol=1e-2, why="a step whose û lies near 0 may cross it: 1 % of the "
                                      "steps")
_COUNT = Tolerance(why="a count of the case set: exact")


class AdaptiveOptions(TaskOptions):
    """Options of :class:`AdaptiveTask` (``n``, ``A``: the suite's grid when unset)."""

    n: Annotated[int, Field(ge=7)] | None = Field(None, description="grid points "
                                                  "(default: the suite's)")
    A: Annotated[float, Field(gt=0.0)] | None = Field(None, description="largest age "
                                                      "(default: the suite's)")
    horizon: float = Field(25.0, gt=0.0, description="simulated time")
    tol: float = Field(1e-2, gt=0.0, description="bound on |u(T) − u*| and max |η(T)| "
                       "for a pass")
    plants: int = Field(5, ge=1, description="predator–prey pairs drawn from the paper's "
                        "families (split cases)")
    estimates: int = Field(4, ge=1, description="mismatched initial estimates drawn per "
                           "plant (split cases)")
    case_seed: int = Field(7, description="seed of the plants' and estimates' draws")
    online_samples: int = Field(50, ge=2, description="steps at which the online error "
                                "is evaluated against the exact operator")
    query_tolerance: float = Field(1e-5, ge=0.0, allow_inf_nan=False,
                                   description="split cases: a species' ζ̂ is asked afresh "
                                   "when its estimates moved by more than this (sup |Δk̂| "
                                   "+ sup |Δμ̂|) since its last query, and held in between "
                                   "(0: every step)")
    actuation: Literal["saturated", "raw"] = Field(
        "saturated", description="the plant (and the update laws) receive max(û, 0) "
        "(saturated, physical) or û as computed (raw, the paper's loop)")
    figure6_query_tolerance: float = Field(
        0.0, ge=0.0, allow_inf_nan=False,
        description="split figure6: the same trigger for the Figure 6 loop (0: ζ̂ asked at "
                    "every step, as in the paper; > 0: fewer predict calls, for a quick suite)")


def _case_spec(name: str, title: str, unit: str = "1",
               better: Literal["lower", "higher", "none"] = "lower",
               tolerance: Tolerance = _CASE_LOOP, *, primary: bool = False,
               rank_test: Literal["wilcoxon"] | None = None,
               style: Literal["sci", "time", "fraction", "count"] = "sci", help: str = "",
               board: bool = True, split: str = "cases") -> MetricSpec:
    """A metric of the split ``cases`` (``split=""``: the case set's sizes)."""
    return MetricSpec(name, title, unit, better=better, split=split, tolerance=tolerance,
                      primary=primary, rank_test=rank_test, style=style, help=help,
                      board=board)


_PLANTS = ", per plant (bootstrap over plants)"
# Per-case metrics stored one value per plant: the plant's median, or its mean.
_PLANT_MEANS = ("min_u", "passed", "saturated_share", "exact_saturated_share")


_CASE_SPECS: tuple[MetricSpec, ...] = (
    _case_spec("online_error_max", "online |ζ̂ − ζ| max", "1/time", tolerance=_ONLINE,
               primary=True, rank_test="wilcoxon",
               help="median over plants of the plant's median over its cases of the largest "
                    "|Ĝ(k̂, μ̂) − G_LS(k̂, μ̂)| along the case's adaptive trajectory" + _PLANTS),
    _case_spec("online_error_worst", "worst online |ζ̂ − ζ|", "1/time", tolerance=_ONLINE,
               board=False, help="largest online error over the cases and their trajectories"),
    _case_spec("online_error_mean", "online |ζ̂ − ζ| mean", "1/time", tolerance=_ONLINE,
               help="median over plants of the plant's median of the mean online error "
                    "along the trajectory" + _PLANTS),
    _case_spec("final_u_error", "|u(T) − u*|", "1/time",
               help="median over plants of the plant's median |u(T) − u*| at the end of "
                    "the adaptive loop" + _PLANTS),
    _case_spec("final_eta", "max |η(T)|",
               help="median over plants of the plant's median max_i |η_i(T)| at the end of "
                    "the adaptive loop" + _PLANTS),
    _case_spec("exact_final_u_error", "exact |u(T) − u*|", "1/time", better="none",
               tolerance=_EXACT_LOOP,
               help="the same for the exact-G_LS adaptive loop on the same cases"),
    _case_spec("exact_final_eta", "exact max |η(T)|", better="none", tolerance=_EXACT_LOOP,
               help="the same for the exact-G_LS adaptive loop on the same cases"),
    _case_spec("min_u", "mean min û", "1/time", better="higher",
               help="mean over cases of the smallest commanded dilution û during the loop "
                    "(the plant receives max(û, 0) under the default actuation)" + _PLANTS),
    _case_spec("saturated_share", "time saturated", better="lower", tolerance=_SATURATED,
               style="fraction",
               help="share of the loop's steps with û < 0, where the input is clipped to 0 "
                    "(under the raw actuation: fed negative), mean over cases" + _PLANTS),
    _case_spec("exact_saturated_share", "exact: time saturated", better="none",
               tolerance=_SATURATED, style="fraction", board=False,
               help="the same for the exact-G_LS adaptive loop on the same cases"),
    _case_spec("passed", "passed", better="higher", tolerance=_CASE_PASSED, style="fraction",
               help="share of the cases completed with both final errors within tolerance"
                    + _PLANTS),
    _case_spec("plants", "plants", better="none", tolerance=_COUNT, style="count", split="",
               board=False, help="plants (the unit of the intervals and paired tests)"),
    _case_spec("cases_per_plant", "cases per plant", better="none", tolerance=_COUNT,
               style="count", split="", board=False,
               help="mismatched estimates per plant"),
    _case_spec("seconds_per_step", "time per step", "s", tolerance=NOT_JUDGED, style="time",
               help="wall time of the batched loop per step and case, the approximator "
                    "included"),
)

# Bump when the simulation or the case draw changes: keys the cache of the exact runs
# (4: the actuation, and the exact runs' saturated share, kept beside their finals).
_EXACT_CODE_VERSION = "4"
# The modules whose code the exact runs' numbers come from: their source keys the cache
# on disk, so that an edit of any of them recomputes the runs without a version bump.
_EXACT_SOURCES = ("lsbench.control.adaptive", "lsbench.control._compiled",
                  "lsbench.control.controller", "lsbench.control.equilibrium",
                  "lsbench.control.plant", "lsbench.control.scenarios",
                  "lsbench.data.families", "lsbench.grid", "lsbench.operators",
                  "lsbench._compiled", "lsbench.tasks.adaptive")


# What the exact runs keep per case, in the data cache and in memory.
_EXACT_FIELDS = ("final_u_error", "final_eta", "saturated_share")
ExactRuns = dict[str, FloatArray]


def _exact_cache_file(key: tuple[object, ...], horizon: float, query_tolerance: float,
                      sampled: tuple[int, ...]) -> Path:
    """Where the exact runs of ``key`` are kept in the data cache (:func:`data_dir`):
    named by a digest of the key, the schedule, lsbench's version, whether the loop's
    kernels are compiled (the two paths agree to rounding, not to the bit) and the
    source of the modules that compute them (:data:`_EXACT_SOURCES`)."""
    digest = hashlib.sha256()
    digest.update(json.dumps([[str(k) for k in key], horizon, query_tolerance, list(sampled),
                              __version__, compiled_kernels() is not None]).encode())
    for name in _EXACT_SOURCES:
        spec = importlib.util.find_spec(name)
        if spec is not None and spec.origin is not None:
            digest.update(Path(spec.origin).read_bytes())
    return data_dir() / "adaptive-exact" / f"{digest.hexdigest()[:32]}.json"


def _read_exact(path: Path, count: int) -> ExactRuns | None:
    """The exact runs' values kept at ``path`` (:data:`_EXACT_FIELDS`, (count,) each), or
    None when absent, unreadable or not ``count`` each."""
    try:
        kept = json.loads(path.read_text(encoding="utf-8"))
        out = {name: np.array(kept[name], dtype=np.float64) for name in _EXACT_FIELDS}
    except (OSError, ValueError, KeyError, TypeError):
        return None
    return out if all(v.shape == (count,) for v in out.values()) else None


@lru_cache(maxsize=8)
def _exact_finals(key: tuple[object, ...], cases: tuple[AdaptiveCase, ...],
                  horizon: float, query_tolerance: float, sampled: tuple[int, ...],
                  actuation: Actuation = "saturated") -> ExactRuns:
    """The exact-ζ adaptive loop's final errors and saturated share on ``cases``
    (:data:`_EXACT_FIELDS`, (N,) each), ζ̂ asked as the approximator's is: under the same
    ``query_tolerance``, afresh at the same ``sampled`` steps, with the same
    ``actuation`` (``key``: the case set's options, the actuation and
    :data:`_EXACT_CODE_VERSION`). Computed once per process, and kept in the data cache:
    every approximator's cell runs in a process of its own, and the run is the same for
    all of them (about as long as the approximator's own loop with a fast solver)."""
    path = _exact_cache_file(key, horizon, query_tolerance, sampled)
    kept = _read_exact(path, len(cases))
    if kept is not None:
        return kept
    runs = simulate_adaptive_cases(cases, None, horizon, query_tolerance=query_tolerance,
                                   record_steps=[sampled] * len(cases), actuation=actuation)
    finals = [_finals(case, run) for case, run in zip(cases, runs, strict=True)]
    out = {"final_u_error": np.array([f[0] for f in finals]),
           "final_eta": np.array([f[1] for f in finals]),
           "saturated_share": np.array([r.saturated_share for r in runs])}
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        write_atomic(path, json.dumps({k: v.tolist() for k, v in out.items()}))
    except OSError:
        pass  # a read-only cache: the next process computes them again
    return out


def _figure6_case(grid: AgeGrid) -> AdaptiveCase:
    """The Figure 6 loop as a case: the default plant at its default setpoint, from the
    Figure 5 state, with the Figure 6 estimates."""
    plant = default_plant(grid)
    eq = plant.steady_state(DEFAULT_X1STAR0)
    k_hat0, mu_hat0 = figure6_estimates(grid)
    return AdaptiveCase("figure6", plant, eq, figure5_ic(eq, grid), np.asarray(k_hat0),
                        np.asarray(mu_hat0))


def _finals(case: AdaptiveCase, run: AdaptiveRun) -> tuple[float, float]:
    """``|u(T) − u*|`` and ``max_i |η_i(T)|`` of ``run`` (NaN when it stopped early)."""
    traj = run.trajectory
    if not traj.completed:
        return float("nan"), float("nan")
    return (abs(float(traj.u[-1]) - case.equilibrium.u_star),
            float(np.max(np.abs(traj.eta[-1]))))


def _sample_steps(steps: int, samples: int) -> NDArray[np.int64]:
    """``samples`` evenly spaced step indices in ``[0, steps]`` (both ends included)."""
    return np.unique(np.rint(np.linspace(0, steps, samples))).astype(np.int64)


def online_errors(runs: Sequence[AdaptiveRun], grid: AgeGrid) -> list[FloatArray]:
    """Per run, ``|ζ̂_i(t) − G_LS(k̂_i(t), μ̂_i(t))|`` (R, 2) at its recorded steps (the
    steps it was still running at): ζ̂ the approximator's answer there, asked at those
    very estimates (``recorded_zeta_hat``), the exact operator evaluated on every run's
    recorded estimates in one call."""
    used = [run.recorded_zeta_hat for run in runs]
    k = np.concatenate([r.recorded_k for r in runs]).reshape(-1, grid.n)
    mu = np.concatenate([r.recorded_mu for r in runs]).reshape(-1, grid.n)
    exact = lotka_sharpe(k, mu, grid).reshape(-1, 2) if k.shape[0] else np.zeros((0, 2))
    out, at = [], 0
    for zeta_hat in used:
        out.append(np.abs(zeta_hat - exact[at:at + zeta_hat.shape[0]]))
        at += zeta_hat.shape[0]
    return out


def _median(values: FloatArray) -> float:
    finite = values[np.isfinite(values)]
    return float(np.median(finite)) if finite.size else float("nan")


def _min(values: FloatArray) -> float:
    finite = values[np.isfinite(values)]
    return float(np.min(finite)) if finite.size else float("nan")


def _mean(values: FloatArray) -> float:
    finite = values[np.isfinite(values)]
    return float(np.mean(finite)) if finite.size else float("nan")


def _per_plant(values: FloatArray, groups: Sequence[Sequence[int]], mean: bool) -> FloatArray:
    """One value per plant (P,) from per-case ``values`` (N,): the median (or, with
    ``mean``, the mean) of the finite values of the plant's cases ``groups[p]``; NaN where
    a plant has none. The plant is the unit: its cases share its dynamics."""
    out = np.full(len(groups), np.nan)
    for p, index in enumerate(groups):
        v = values[list(index)]
        v = v[np.isfinite(v)]
        if v.size:
            out[p] = float(np.mean(v)) if mean else float(np.median(v))
    return out


class AdaptiveTask(TaskBase[AdaptiveOptions]):
    """The adaptive closed loop with the approximator in it (see the module docstring)."""

    name: ClassVar[str] = "adaptive"
    # 7: the physical actuation max(û, 0) by default, the saturated share, and the
    # split cases' per-case values one per plant.
    version: ClassVar[str] = "7"
    Options: ClassVar[type[TaskOptions]] = AdaptiveOptions
    metrics: ClassVar[tuple[MetricSpec, ...]] = (
        MetricSpec("final_u_error", "Fig. 6 |u(T) − u*|", "1/time", split="figure6",
                   tolerance=_LOOP,
                   help="|u(T) − u*| at the end of the adaptive loop"),
        MetricSpec("final_eta", "Fig. 6 max |η(T)|", split="figure6", tolerance=_LOOP,
                   help="largest |η_i(T)| at the end of the adaptive loop"),
        MetricSpec("final_zeta_error", "Fig. 6 max |ζ̂(T) − ζ|", "1/time",
                   split="figure6",
                   tolerance=_LOOP,
                   help="largest |ζ̂_i(T) − ζ_i| at the end of the adaptive loop"),
        MetricSpec("min_u", "Fig. 6 min u", "1/time", better="higher", split="figure6",
                   tolerance=_LOOP,
                   help="smallest dilution u during the adaptive loop"),
        MetricSpec("passed", "Fig. 6 passed", better="higher", split="figure6", style="fraction",
                   tolerance=_PASSED,
                   help="1 when the loop completed with both final errors within tolerance "
                        "(under the raw actuation, also with û ≥ 0 throughout)"),
        MetricSpec("saturated_share", "Fig. 6 time saturated", split="figure6",
                   style="fraction", tolerance=_SATURATED, board=False,
                   help="share of the loop's steps with û < 0 (clipped to 0 under the "
                        "default actuation)"),
        MetricSpec("seconds_per_step", "Fig. 6 time per step", "s", split="figure6", style="time",
                   tolerance=NOT_JUDGED,
                   help="the loop's share of its batch's wall time per step (the batch's "
                        "time over its loops), the approximator included"),
        *_CASE_SPECS,
        MetricSpec("u_violations", "u < 0 samples", board=False, tolerance=_U_SAMPLES),
        MetricSpec("predict_time_per_step", "predict time per step", "s", style="time",
                   board=False, tolerance=NOT_JUDGED),
        MetricSpec("harness_time_per_step", "harness time per step", "s", style="time",
                   board=False, tolerance=NOT_JUDGED),
    )
    notes: ClassVar[tuple[str, ...]] = (
        "The plant receives the physical dilution max(û, 0), as in the closed loop, unless "
        "a suite sets actuation = raw; min û is the commanded input's minimum and time "
        "saturated the share of the loop's steps with û < 0, clipped to 0 (the exact "
        "controller's: {cases/exact_saturated_share:.2%} of its steps, mean over plants).",
        "The unit of evidence is the plant ({plants:.0f} plants, {cases_per_plant:.0f} "
        "mismatched estimates each): a plant's estimates share its dynamics, so every "
        "per-case column is one value per plant and the intervals and paired tests "
        "resample plants.",
    )


    def run(self, approximator: Approximator, context: TaskContext, seed: int) -> list[Metric]:
        opts = self.options
        grid = age_grid(opts.A if opts.A is not None else context.suite.dataset.A,
                        opts.n if opts.n is not None else context.suite.dataset.n)

        def zeta_hat(k: FloatArray, mu: FloatArray, a: FloatArray) -> FloatArray:
            return checked_predict(approximator, k, mu, a)

        figure6 = _figure6_case(grid)
        cases = adaptive_cases(opts.plants, opts.estimates, opts.case_seed, grid.n, grid.A)
        steps = max(1, round(opts.horizon / grid.h))
        # One schedule of fresh queries for both loops of a pair: they must not drift apart.
        sampled = _sample_steps(steps, opts.online_samples)
        # The Figure 6 loop and the cases in one batch: one predict call per step asks
        # Figure 6's ζ̂ (every step, as the paper's loop does, unless its tolerance is set)
        # and the cases' moved rows. Its last step is recorded: ζ̂(T) asked afresh there.
        runs = simulate_adaptive_cases(
            (figure6, *cases), zeta_hat, opts.horizon,
            record_steps=[np.array([steps], dtype=np.int64), *[sampled] * len(cases)],
            query_tolerance=[opts.figure6_query_tolerance,
                             *[opts.query_tolerance] * len(cases)],
            actuation=opts.actuation)
        return [*self._figure6(runs[0], figure6.equilibrium),
                *self._cases(cases, runs[1:], grid, steps, sampled)]

    def _cases(self, cases: Sequence[AdaptiveCase], runs: Sequence[AdaptiveRun],
               grid: AgeGrid, steps: int, sampled: NDArray[np.int64]) -> list[Metric]:
        """The split ``cases`` (module docstring) from the batch's runs of the family cases."""
        opts = self.options
        tolerance = opts.query_tolerance
        key = (opts.plants, opts.estimates, opts.case_seed, grid.n, grid.A, opts.horizon,
               tolerance, opts.online_samples, opts.actuation, _EXACT_CODE_VERSION)
        exact = _exact_finals(key, tuple(cases), opts.horizon, tolerance,
                              tuple(sampled.tolist()), opts.actuation)
        errors = online_errors(runs, grid)
        finals = np.array([_finals(c, r) for c, r in zip(cases, runs, strict=True)])
        values = {
            "online_error_max": np.array([e.max() if e.size else np.nan for e in errors]),
            "online_error_mean": np.array([e.mean() if e.size else np.nan for e in errors]),
            "final_u_error": finals[:, 0], "final_eta": finals[:, 1],
            "exact_final_u_error": exact["final_u_error"],
            "exact_final_eta": exact["final_eta"],
            "min_u": np.array([_min(r.trajectory.u) for r in runs]),
            "saturated_share": np.array([r.saturated_share for r in runs]),
            "exact_saturated_share": exact["saturated_share"],
            "passed": np.array([float(bool(np.isfinite(f).all() and f.max() <= opts.tol))
                                for f in finals]),
        }
        groups = plant_groups([id(case.plant) for case in cases])
        metrics = [self._case_metric(name, v, groups) for name, v in values.items()]
        worst = values["online_error_max"]
        if np.isfinite(worst).any():
            metrics.append(Metric(name="online_error_worst", value=float(np.nanmax(worst)),
                                  unit="1/time", split="cases"))
        seconds = sum(r.seconds for r in runs)
        metrics.append(Metric(name="seconds_per_step", value=seconds / (steps * len(runs)),
                              unit="s", split="cases", better="lower"))
        metrics += [Metric(name="plants", value=float(len(groups)), better="none"),
                    Metric(name="cases_per_plant", value=float(max(len(g) for g in groups)),
                           better="none")]
        return [m for m in metrics if m is not None]

    def _case_metric(self, name: str, values: FloatArray,
                     groups: Sequence[Sequence[int]]) -> Metric | None:
        """``name`` over the plants by its declared kind, from per-case ``values`` (N,),
        with one value per plant (``groups``: each plant's case indices) as its per_case;
        None when no case measured it."""
        spec = next(m for m in _CASE_SPECS if m.name == name)
        mean = name in _PLANT_MEANS
        kind = "share" if name == "passed" else "mean" if mean else "median"
        plants = _per_plant(values, groups, mean)
        value = _mean(plants) if mean else _median(plants)
        if not np.isfinite(value):
            return None
        return Metric(name=name, value=value, unit=spec.unit, split="cases",
                      better=spec.better, per_case=PerCase.encode(kind, plants))

    def _figure6(self, run: AdaptiveRun, eq: Equilibrium) -> list[Metric]:
        """The split ``figure6`` (module docstring) from the batch's run of its one loop."""
        opts = self.options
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
        # Under the physical actuation the plant never receives û < 0: the pass asks only
        # the final errors, as the cases' does and the closed loop's saturated pass rule.
        positive = opts.actuation == "saturated" or bool(np.min(traj.u) >= 0)
        passed = positive and final_u <= opts.tol and final_eta <= opts.tol

        def m(name: str, value: float, unit: str = "1", better: str = "lower") -> Metric:
            return Metric(name=name, value=float(value), unit=unit, split="figure6",
                          better=better)  # type: ignore[arg-type]

        metrics = [
            m("final_u_error", final_u, "1/time"),
            m("final_eta", final_eta),
            m("min_u", float(np.min(traj.u)), "1/time", better="higher"),
            m("u_violations", float(np.sum(traj.u < 0))),
            m("saturated_share", run.saturated_share),
            m("passed", float(passed), better="higher"),
            m("seconds_per_step", run.seconds / steps, "s"),
            *loop_time_metrics(run.seconds, run.predict_seconds, steps, split="figure6"),
        ]
        if np.isfinite(final_zeta):
            metrics.append(m("final_zeta_error", final_zeta, "1/time"))
        return metrics
