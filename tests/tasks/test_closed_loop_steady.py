"""The closed-loop task reads its offsets at steady state (issue 30 §1).

On the quick suite's cases the exact loop has not settled in 25 time units (its tail
r(η) is 3.6e-5 at the median, 0.025 at worst), so an offset read there is the leftover
transient; read once the exact loop's tail is below 1e-12, a ζ̂ off by a constant gives
the closed-form equilibrium offset r(η∞) of every plant.
"""

from __future__ import annotations

from contextlib import nullcontext
from functools import cache
from typing import ClassVar

import numpy as np
import pytest
from lsbench_plugins.newton import Newton
from numpy.typing import ArrayLike, NDArray

from lsbench import jit
from lsbench.approximator import Approximator
from lsbench.control import Equilibrium, Plant, approximate_controller, default_plant
from lsbench.control.closed_loop import ClosedLoopCase, run_cases, settle_horizons
from lsbench.control.controller import ReducedLaw
from lsbench.control.metrics import score
from lsbench.control.pde import KERNELS
from lsbench.control.reduced import DEFAULT_STEP, settle_steps, simulate_reduced_steps
from lsbench.control.stability import stability_constants
from lsbench.control.trajectory import Trajectory
from lsbench.grid import age_grid
from lsbench.operators import lotka_sharpe
from lsbench.storage.records import Metric
from lsbench.suites import load_suite
from lsbench.tasks import TaskContext
from lsbench.tasks.closed_loop import ClosedLoopOptions, ClosedLoopTask, closed_loop_cases

FloatArray = NDArray[np.float64]


class Shifted(Approximator):
    """The exact ζ plus ``shift`` on both species (e1 = e2 = -shift)."""

    name: ClassVar[str] = "shifted"
    shift: ClassVar[float] = 0.0

    def predict(self, k: ArrayLike, mu: ArrayLike, a: ArrayLike) -> NDArray[np.float64]:
        return np.asarray(lotka_sharpe(k, mu, a) + self.shift, dtype=np.float64)


def shifted(c: float) -> Approximator:
    return type(f"Shifted{c:g}", (Shifted,), {"shift": c})()


@cache
def quick() -> tuple[TaskContext, ClosedLoopOptions]:
    """The quick suite's closed-loop task, without the PDE check and the certificates
    (neither is read here)."""
    suite = load_suite("quick")
    spec = next(t for t in suite.tasks if t.name == "closed-loop")
    newton = next(a for a in suite.approximators if a.name == "newton")
    context = TaskContext(suite=suite, task=spec, approximator=newton, splits={},
                          scenarios={})
    options = ClosedLoopOptions.model_validate({**spec.options, "pde_check_plants": 0,
                                                "certificate": False})
    return context, options


@cache
def quick_run(c: float) -> dict[str, Metric]:
    context, options = quick()
    model = Newton() if c == 0 else shifted(c)
    return {f"{m.split}:{m.name}": m
            for m in ClosedLoopTask(options).run(model, context, 0)}


def per_plant(metrics: dict[str, Metric], name: str) -> FloatArray:
    per_case = metrics[f"None:{name}"].per_case
    assert per_case is not None
    return np.asarray(per_case.values(), dtype=np.float64)


def quick_cases() -> tuple[ClosedLoopCase, ...]:
    context, o = quick()
    return closed_loop_cases(o.plants, o.plant_seed, context.suite.dataset.n,
                             context.suite.dataset.A, o.random_starts, o.start_radius,
                             o.start_amplitude)


def test_every_exact_tail_is_settled_where_the_offset_is_read() -> None:
    metrics = quick_run(0.0)
    assert metrics["None:exact_tail_max"].value <= 1e-8
    assert metrics["None:unsettled_cases"].value == 0
    # At 25 time units the exact tail is up to 0.025: the read lies well beyond it.
    assert metrics["None:read_horizon_max"].value > 50
    # The same reading through the loops' own API, case by case.
    _, o = quick()
    cases = quick_cases()
    horizons, settled = settle_horizons(cases, [None] * len(cases), float(o.settle_tol or 0),
                                        horizon=o.horizon, max_horizon=o.max_horizon,
                                        actuation=o.actuation)
    runs = run_cases(cases, [None] * len(cases), label="exact", model="reduced",
                     actuation=o.actuation, horizons=horizons)
    tails = np.array([r.ultimate_bound for r in runs], dtype=np.float64)
    assert settled.all() and len(runs) == 102
    assert np.all(tails <= 1e-8)
    assert metrics["None:exact_tail_max"].value == pytest.approx(tails.max(), rel=1e-6)


# One shift on every plant: δ is the same on all of them, and the task's Spearman
# correlation against δ is undefined (scipy warns); nothing here reads it.
def test_a_bisection_sized_error_gives_the_closed_form_offset_on_every_plant() -> None:
    # ζ̂ = ζ - 5.7e-6 on both species; at 25 time units 15 of the 21 plants read negative.
    metrics = quick_run(-5.7e-6)
    offset, predicted = per_plant(metrics, "offset"), per_plant(metrics, "predicted_offset")
    assert offset.size == predicted.size == 21
    assert np.all(offset >= 0)
    assert np.all(np.abs(offset - predicted) <= 0.01 * predicted)


# One shift on every plant: δ is the same on all of them, and the task's Spearman
# correlation against δ is undefined (scipy warns); nothing here reads it.
def test_offsets_grow_with_the_error_and_meet_the_closed_form() -> None:
    offsets = []
    for c in (1e-4, 1e-3, 1e-2):
        metrics = quick_run(c)
        offset = per_plant(metrics, "offset")
        predicted = per_plant(metrics, "predicted_offset")
        # At 25 time units the 1e-4 offsets fall 15 % short of r(η∞) at the median.
        assert np.all(np.abs(offset - predicted) <= 0.01 * predicted), c
        offsets.append(offset)
    assert np.all(np.diff(np.stack(offsets), axis=0) > 0)


# One shift on every plant: δ is the same on all of them, and the task's Spearman
# correlation against δ is undefined (scipy warns); nothing here reads it.
def test_the_pde_check_compares_runs_of_one_horizon() -> None:
    """The PDE re-runs the cases over the option horizon (25) and is compared with
    reduced runs as long, not with the reduced runs read at steady state."""
    suite = load_suite("quick")
    spec = next(t for t in suite.tasks if t.name == "closed-loop")
    newton = next(a for a in suite.approximators if a.name == "newton")
    context = TaskContext(suite=suite, task=spec, approximator=newton, splits={},
                          scenarios={})
    options = ClosedLoopOptions.model_validate({"plants": 1, "random_starts": 0, "n": 101,
                                                "certificate": False})
    model = shifted(1e-3)
    metrics = {f"{m.split}:{m.name}": m for m in ClosedLoopTask(options).run(model, context, 0)}
    cases = closed_loop_cases(1, options.plant_seed, 101, 1.0, 0, options.start_radius,
                              options.start_amplitude)
    zetas = [np.asarray(model.predict(c.plant.k, c.plant.mu, c.plant.a)) for c in cases]
    run = {m: run_cases(cases, zetas, label="x", model=m, horizon=options.horizon,
                        actuation=options.actuation) for m in ("reduced", "pde")}
    gaps = [p.ultimate_bound - r.ultimate_bound  # type: ignore[operator]
            for r, p in zip(run["reduced"], run["pde"], strict=True)]
    assert metrics["pde:pde_cases"].value == len(cases) == 4
    assert metrics["pde:pde_tail_gap"].value == pytest.approx(max(map(abs, gaps)), rel=1e-9)
    # Against the runs read at steady state the gap would be that of the transient's
    # residue at 25 time units, the PDE's tail against the settled offset.
    settled = max(abs(p.ultimate_bound - metrics["None:offset"].value)  # type: ignore[operator]
                  for p in run["pde"])
    assert metrics["pde:pde_tail_gap"].value < 0.5 * settled


@pytest.fixture(scope="module")
def plant() -> Plant:
    return default_plant(age_grid(n=101))


def _one_case(plant: Plant, zeta_shift: float = 0.0, x1star0: float = 8.45
              ) -> tuple[Equilibrium, ReducedLaw]:
    """The default plant's loop at ζ̂ = (ζ1 + shift, ζ2 - shift)."""
    eq = plant.steady_state(x1star0)
    law = approximate_controller(plant, x1star0,
                                 [eq.zeta1 + zeta_shift, eq.zeta2 - zeta_shift]).reduced(eq)
    return eq, law


def _tail(traj: Trajectory, eq: Equilibrium, steps: int) -> float:
    """The tail score() reads from the first ``steps`` steps of ``traj``."""
    cut = Trajectory(model="reduced", actuation=traj.actuation, horizon=steps * DEFAULT_STEP,
                     t=traj.t[:steps + 1], u=traj.u[:steps + 1], eta=traj.eta[:steps + 1])
    value = score(cut, eq, stability_constants(eq), label="x", ic="x").ultimate_bound
    assert value is not None
    return value


@pytest.mark.parametrize("compiled", [True, False])
def test_settle_steps_stops_at_the_first_settled_step(plant: Plant, compiled: bool) -> None:
    eq, law = _one_case(plant)
    _, bad = _one_case(plant, -1.0)  # blows up by t = 12.55
    start = np.array([[0.3, -0.2], [0.3, -0.2]])
    with nullcontext() if compiled else jit.hidden(KERNELS):
        full = simulate_reduced_steps([eq], [law], start[:1], 30000)[0]
        steps, settled = settle_steps([eq, eq], [law, bad], start, 2500, 30000, 1e-10)
        short, short_ok = settle_steps([eq], [law], start[:1], 2500, 2600, 1e-10)
    s = int(steps[0])
    assert settled.tolist() == [True, False]
    assert 2500 < s < 30000
    # The tail score() reads at s is below tol; one step earlier it was not.
    assert _tail(full, eq, s) <= 1e-10 < _tail(full, eq, s - 1) * 1.05
    # A loop that blows up is given its first step; one not settled by last, last.
    assert int(steps[1]) == 2500
    assert not short_ok[0] and int(short[0]) == 2600


def test_the_compiled_reduced_loop_matches_its_numpy_oracle(plant: Plant) -> None:
    cases = [_one_case(plant, s) for s in (0.0, 0.01, -0.02, -1.0)]
    eqs, laws = [c[0] for c in cases], [c[1] for c in cases]
    start = np.array([[0.3, -0.2], [-0.1, 0.1], [0.05, 0.2], [0.3, -0.2]])
    steps = np.array([3000, 2000, 4000, 3000])
    for actuation in ("raw", "saturated"):
        compiled = simulate_reduced_steps(eqs, laws, start, steps, actuation=actuation)
        s_compiled, _ = settle_steps(eqs, laws, start, 100, 20000, 1e-9, actuation=actuation)
        with jit.hidden(KERNELS):
            oracle = simulate_reduced_steps(eqs, laws, start, steps, actuation=actuation)
            s_oracle, _ = settle_steps(eqs, laws, start, 100, 20000, 1e-9,
                                       actuation=actuation)
        for one, two, n in zip(compiled, oracle, steps, strict=True):
            assert (one.failure is None) == (two.failure is None)
            assert one.t.size == two.t.size
            assert np.allclose(one.eta, two.eta, rtol=0, atol=1e-12)
            if one.failure is None:
                assert one.t.size == n + 1 and one.horizon == pytest.approx(n * DEFAULT_STEP)
        assert np.all(np.abs(s_compiled - s_oracle) <= 1)
    assert compiled[3].failure is not None  # the -1.0 shift blows up, in both paths
