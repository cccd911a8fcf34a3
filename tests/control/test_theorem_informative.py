"""Known answers of a theorem check that can fail (Theorem thm-spas and its proof):

- the certificate requires the proof's lower bound on c (the ball r <= c_ε C_R δ / λ*,
  outside which V̇1 < 0, inside Ω_c), so a start below V1(η∞) is not covered;
- a check whose bound never drops below R(c) = max_{Ω_c} r is reported as not
  informative (the exact controller's on the default plant), one that does as
  informative;
- the smallest invariant Ω_c at an error e ≠ 0 is several times V1(η∞), which a
  simulation of starts on ∂Ω_c confirms.
"""

from __future__ import annotations

import numpy as np
import pytest

from lsbench.control import (
    DEFAULT_X1STAR0,
    closed_loop_offset,
    default_plant,
    lyapunov_v1,
    omega_c_boundary,
    r_eta,
    stability_constants,
)
from lsbench.control.certificate import (
    certified_delta,
    certified_delta_many,
    invariant_level,
    theorem_bounds,
)
from lsbench.control.closed_loop import run_cases
from lsbench.control.controller import ReducedLaw
from lsbench.control.metrics import score
from lsbench.control.reduced import simulate_reduced, simulate_reduced_batch
from lsbench.control.stability import level_radii, reduced_laws
from lsbench.grid import age_grid
from lsbench.tasks.closed_loop import _start, closed_loop_cases
from lsbench.tasks.closed_loop_scores import exact_theorem_metrics, plant_groups

# The example: the default plant, e = (0.005, -0.005), a start of level 6.46e-5.
ERROR = np.array([0.005, -0.005])
LEVEL = 6.46e-5


@pytest.fixture(scope="module")
def default():
    plant = default_plant(age_grid(n=501))
    eq = plant.steady_state(DEFAULT_X1STAR0)
    return plant, eq, stability_constants(eq)


def _one(plant, eq, error) -> ReducedLaw:
    law = reduced_laws(plant, eq, np.asarray(error, dtype=np.float64)[None])
    return ReducedLaw(d0=float(law.d0[0]), d1=float(law.d1[0]), d2=float(law.d2[0]))


def test_a_start_below_the_perturbed_equilibrium_level_is_not_covered(default) -> None:
    plant, eq, k = default
    eta_inf, _ = closed_loop_offset(plant, eq, ERROR[None])
    level_inf = float(lyapunov_v1(eta_inf[0], k))
    assert level_inf == pytest.approx(2.58e-4, rel=0.01) and level_inf > LEVEL
    delta = float(np.abs(ERROR).sum())
    # eq:cdelta-star alone covers it (the old answer, 0.466); the proof's bound does not.
    assert certified_delta(plant, eq, LEVEL, ball=False) == pytest.approx(0.466, rel=1e-2)
    certified = certified_delta(plant, eq, LEVEL)
    assert certified < delta
    assert certified == pytest.approx(1.77e-4, rel=0.02)
    # At the certified δ the ball just fits: theorem_bounds agrees on both sides.
    assert theorem_bounds(plant, eq, LEVEL, 0.99 * certified).ball_inside
    assert not theorem_bounds(plant, eq, LEVEL, 1.01 * certified).ball_inside
    # Every level the proof covers at this δ lies above V1(η∞) (η∞ is in the ball).
    for level in np.geomspace(1e-5, 0.15, 25):
        if certified_delta(plant, eq, float(level)) > delta:
            assert level > level_inf


def test_the_lower_bound_on_c_never_raises_a_certified_delta() -> None:
    cases = closed_loop_cases(2, 7, 101, 1.0, 2, 0.2, 0.2)
    starts = [_start(c) for c in cases]
    args = ([c.plant for c in cases], [s.eq for s in starts], [s.level for s in starts])
    with_ball, without = certified_delta_many(*args), certified_delta_many(*args, ball=False)
    assert (with_ball <= without * (1 + 1e-6)).all()
    assert (with_ball < 0.5 * without).sum() >= 3  # it binds on several starts
    assert (with_ball[without > 0] > 0).all()  # a level > 0 always fits a small ball


def test_the_exact_controllers_check_is_not_informative_on_the_default_plant() -> None:
    cases = [c for c in closed_loop_cases(0, 7, 501) if c.name == "default-perturbed"]
    start = _start(cases[0])
    bounds = theorem_bounds(cases[0].plant, start.eq, start.level, 0.0)
    # β_c(r0, t) >= 25 r0 for t <= 25, and r0 is at least min_{∂Ω_c} r: far above R(c).
    r0 = float(r_eta(cases[0].reduced_start(start.eq), stability_constants(start.eq)))
    assert float(bounds.bound(r0, 25.0)) >= 25 * r0 > bounds.R
    runs = run_cases(cases, [None], label="exact", model="reduced", horizon=25.0,
                     actuation="saturated", bounds=[bounds])
    run = runs[0]
    assert run.theorem_held and run.theorem_informative is False
    assert run.bound_min is not None and run.theorem_region is not None
    assert run.bound_min / run.theorem_region > 10
    metrics = {m.name: m.value for m in exact_theorem_metrics(runs, np.array([1.0]))}
    assert metrics["exact_theorem_held"] == 1.0
    assert metrics["theorem_informative_exact"] == 0.0
    assert metrics["theorem_bound_ratio_exact"] > 10


def test_a_small_error_on_a_long_run_is_informative(default) -> None:
    """Small error, large start: μ_c < R(c), and over a run longer than the bound's decay
    time (4 M_c / λ*) β_c + μ_c drops below R(c): the check could fail, and held."""
    plant, eq, k = default
    level, error = 0.1, np.array([1e-6, -1e-6])
    delta = float(np.abs(error).sum())
    assert certified_delta(plant, eq, level) > delta
    bounds = theorem_bounds(plant, eq, level, delta)
    assert bounds.ball_inside and bounds.mu_c < bounds.R
    horizon = 10.0 / bounds.decay
    eta0 = omega_c_boundary(level, k, 8)[1]
    run = simulate_reduced(eq, _one(plant, eq, error), eta0, horizon=horizon, samples=4001)
    zeta_hat = (eq.zeta1 - error[0], eq.zeta2 - error[1])
    metrics = score(run, eq, k, label="small", ic="boundary", zeta_hat=zeta_hat,
                    bounds=bounds)
    assert metrics.theorem_held and metrics.theorem_informative is True
    assert metrics.bound_min is not None and metrics.bound_min < bounds.R
    assert metrics.mu_c == pytest.approx(bounds.mu_c)
    # On the task's 25 time units the same case is not informative: β_c barely decays.
    short = simulate_reduced(eq, _one(plant, eq, error), eta0, horizon=25.0, samples=501)
    assert score(short, eq, k, label="small", ic="boundary", zeta_hat=zeta_hat,
                 bounds=bounds).theorem_informative is False


def test_the_smallest_invariant_level_is_several_times_v1_of_eta_inf(default) -> None:
    plant, eq, k = default
    found = invariant_level(plant, eq, ERROR)
    assert found.level_inf == pytest.approx(2.58e-4, rel=0.01)
    # Measured: 3.5 on the ladder (3.25 leaves, 3.5 is kept); c > V1(η∞) is not enough.
    assert found.multiple is not None and 3.0 < found.multiple <= 5.0
    leaving = dict(zip(found.multiples, found.leaving, strict=True))
    assert 0.01 < leaving[3.0] < 0.03  # 1.8 % of ∂Ω_c at 3 V1(η∞)
    assert leaving[1.25] > leaving[3.0]
    # A simulation of starts on the boundaries agrees: some leave Ω_c at 3 V1(η∞), none
    # at the multiple found.
    law = _one(plant, eq, ERROR)
    for multiple, leaves in ((3.0, True), (found.multiple, False)):
        c = multiple * found.level_inf
        starts = omega_c_boundary(c, k, 256)
        runs = simulate_reduced_batch([eq] * 256, [law] * 256, starts, horizon=10.0,
                                      samples=1001, actuation="saturated")
        peak = np.array([lyapunov_v1(r.eta, k).max() for r in runs]) / c
        assert bool((peak > 1 + 1e-9).any()) is leaves


def test_invariant_level_rejects_an_error_without_offset(default) -> None:
    plant, eq, _ = default
    from lsbench.errors import InputError

    with pytest.raises(InputError, match="error"):
        invariant_level(plant, eq, [0.0, 0.0])
    with pytest.raises(InputError, match="error"):
        invariant_level(plant, eq, [np.nan, 0.0])


def test_level_radii_bound_the_sampled_boundary(default) -> None:
    _, _, k = default
    for c in (1e-4, 0.01, 0.1):
        inner, outer = level_radii(c, k)
        r = r_eta(omega_c_boundary(c, k, 65536), k)
        assert inner <= r.min() * (1 + 1e-9) and inner >= r.min() * (1 - 1e-6)
        assert outer == pytest.approx(r.max(), rel=1e-5)


def test_theorem_metrics_per_plant_known_answer() -> None:
    from lsbench.control.metrics import ClosedLoopMetrics
    from lsbench.tasks.closed_loop_scores import CaseTable, theorem_metrics

    def run(region: float, lowest: float, informative: bool) -> ClosedLoopMetrics:
        return ClosedLoopMetrics(label="x", model="reduced", actuation="saturated",
                                 ic="random", completed=True, failure=None, passed=True,
                                 tol=1e-2, theorem_held=True, theorem_region=region,
                                 bound_min=lowest, theorem_informative=informative)

    approx = [run(0.1, 5.0, False), run(0.1, 0.05, True), run(0.2, 4.0, False),
              run(0.2, 0.3, False)]
    table = CaseTable(approx=approx, exact=approx, errors=np.full((4, 2), 1e-3),
                      certified=np.array([1.0, 1.0, 1.0, 0.0]),
                      mu_c=np.array([0.02, 0.01, 0.4, np.nan]),
                      groups=plant_groups([0, 0, 1, 1]), tol=1e-2, agreement_rtol=0.01)
    got = {m.name: m for m in theorem_metrics(table)}
    assert got["theorem_informative"].per_case is not None
    np.testing.assert_allclose(got["theorem_informative"].per_case.values(), [0.5, 0.0])
    np.testing.assert_allclose(got["mu_c_informative"].per_case.values(), [1.0, 0.0])
    np.testing.assert_allclose(got["theorem_bound_ratio"].per_case.values(), [0.5, 20.0])
    np.testing.assert_allclose(got["mu_c_ratio"].per_case.values(), [0.1, 2.0])
    assert got["theorem_informative"].value == 0.25
