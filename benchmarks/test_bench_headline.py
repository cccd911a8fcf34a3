"""The headline figures that ``make bench-compare BASE=<commit>`` compares between commits.

The exact solver at batch 1 and 10,000, the PDE closed loop (n = 501, T = 25), one
adaptive step with the exact solver (per step of a 250-step run) and the quick suite's
closed-loop cell (the reference approximator under the task's default options). Only
public names that every recent commit has are used, so the same file times BASE (on
its own import path) and the working tree.
"""

from __future__ import annotations

from typing import Any

import pytest

from lsbench.control import (
    default_plant,
    figure5_ic,
    nominal_controller,
    simulate_adaptive,
    simulate_pde,
)
from lsbench.data.families import sample_paper_family
from lsbench.grid import age_grid
from lsbench.operators import lotka_sharpe

GRID = age_grid()
SAMPLE = sample_paper_family(10_000, seed=0, a=GRID)


@pytest.fixture(scope="module")
def case() -> Any:
    plant = default_plant()
    eq = plant.steady_state(8.45)
    return plant, eq, nominal_controller(plant, eq), figure5_ic(eq, plant.grid)


@pytest.mark.parametrize("batch", [1, 10_000])
def test_exact_solver(benchmark: Any, batch: int) -> None:
    k, mu = SAMPLE.k[:batch], SAMPLE.mu[:batch]
    zeta = benchmark(lotka_sharpe, k, mu, GRID.a)
    assert zeta.shape == (batch,)


def test_pde_loop(benchmark: Any, case: Any) -> None:
    plant, eq, law, x0 = case
    traj = benchmark.pedantic(simulate_pde, args=(plant, eq, law, x0, 25.0), rounds=3,
                              iterations=1)
    assert traj.completed


def test_adaptive_step(benchmark: Any, case: Any) -> None:
    """250 steps; the figure is per run (divide by 250 for one step)."""
    plant, eq, _, x0 = case
    start = sample_paper_family(2, 0, plant.grid)
    run = benchmark.pedantic(simulate_adaptive,
                             args=(plant, eq, x0, start.k, start.mu, None, 0.5),
                             rounds=5, iterations=1)
    assert run.trajectory.t.size == 251


def test_quick_closed_loop_cell(benchmark: Any) -> None:
    from lsbench_plugins.newton import Newton

    from lsbench.control.scenarios import BUILTIN_SCENARIO_MAP
    from lsbench.suites import load_suite
    from lsbench.tasks import TaskContext
    from lsbench.tasks.closed_loop import ClosedLoopOptions, ClosedLoopTask

    suite = load_suite("quick")
    spec = next(t for t in suite.tasks if t.name == "closed-loop")
    context = TaskContext(suite=suite, task=spec, approximator=suite.approximator("newton"),
                          splits={}, scenarios=BUILTIN_SCENARIO_MAP)
    task = ClosedLoopTask(ClosedLoopOptions(**spec.options))
    metrics = benchmark.pedantic(task.run, args=(Newton(), context, 0), rounds=1,
                                 iterations=1)
    assert metrics
