"""Closed-loop costs: the PDE loop (n = 501, dt = da, T = 25: 12,500 steps, target ≤ 2 s),
the reduced η-ODE (target ≤ 50 ms), and the adaptive loop per step with the exact solver
against an FNO in the loop. A bare numpy step loop of the same length is the baseline
measured in the same run, so the PDE loop's overhead reads as a ratio.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
import pytest

from lsbench.control import (
    approximate_controller,
    default_plant,
    figure5_ic,
    nominal_controller,
    simulate_adaptive,
    simulate_pde,
    simulate_pde_batch,
    simulate_reduced,
)
from lsbench.data.families import sample_paper_family
from lsbench.operators import lotka_sharpe

HORIZON = 25.0
ADAPTIVE_HORIZON = 0.5  # 250 steps: enough for a per-step cost


@pytest.fixture(scope="module")
def case() -> Any:
    plant = default_plant()
    eq = plant.steady_state(8.45)
    return plant, eq, nominal_controller(plant, eq), figure5_ic(eq, plant.grid)


def test_baseline_numpy_shift_loop(benchmark: Any, case: Any) -> None:
    """12,500 iterations of one shift-and-scale of a (2, 501) array: the floor."""
    _, _, _, x0 = case
    decay = np.full((2, 500), 0.999)

    def loop() -> None:
        x, y = x0.copy(), np.empty_like(x0)
        for _ in range(12_500):
            np.multiply(x[:, :-1], decay, out=y[:, 1:])
            x, y = y, x

    benchmark.extra_info["role"] = "baseline"
    benchmark.pedantic(loop, rounds=3, iterations=1)


def test_pde_closed_loop(benchmark: Any, case: Any) -> None:
    plant, eq, law, x0 = case
    traj = benchmark.pedantic(simulate_pde, args=(plant, eq, law, x0, HORIZON), rounds=3,
                              iterations=1)
    assert traj.completed and traj.t.size == 12_501
    benchmark.extra_info["role"] = "pde"


def test_pde_closed_loop_batch_of_8(benchmark: Any, case: Any) -> None:
    """Eight closed loops (eight ζ̂ on the plant) in one batch: compare per case with the
    single loop above."""
    plant, eq, _, x0 = case
    laws = [approximate_controller(plant, eq.x1star0, [eq.zeta1 - e, eq.zeta2 + e])
            for e in np.linspace(-4e-3, 4e-3, 8)]
    trajs = benchmark.pedantic(simulate_pde_batch, args=([plant] * 8, [eq] * 8, laws,
                                                          [x0] * 8, HORIZON),
                               rounds=2, iterations=1)
    assert all(t.completed for t in trajs)
    benchmark.extra_info["role"] = "pde-batch"
    benchmark.extra_info["batch"] = 8


def test_reduced_closed_loop(benchmark: Any, case: Any) -> None:
    _, eq, law, _ = case
    reduced = law.reduced(eq)
    traj = benchmark.pedantic(simulate_reduced, args=(eq, reduced, [0.85, -0.88], HORIZON),
                              rounds=5, iterations=1)
    assert traj.completed
    benchmark.extra_info["role"] = "reduced"


@dataclass(frozen=True)
class _Tiny:
    a: np.ndarray
    k: np.ndarray
    mu: np.ndarray
    zeta: np.ndarray
    content_hash: str = "bench"


def _fno_predict(grid: Any) -> Any:
    """An FNO with the paper's architecture, briefly fitted (its cost, not its accuracy,
    is measured)."""
    from lsbench_plugins.fno import FNO

    sample = sample_paper_family(32, 0, grid)
    data = _Tiny(grid.a, sample.k, sample.mu, lotka_sharpe(sample.k, sample.mu, grid))
    return FNO(budget="test").fit(data).predict


@pytest.mark.parametrize("solver", ["exact", "fno"])
def test_adaptive_per_step(benchmark: Any, case: Any, solver: str) -> None:
    plant, eq, _, x0 = case
    start = sample_paper_family(2, 0, plant.grid)
    fn = None if solver == "exact" else _fno_predict(plant.grid)
    run = benchmark.pedantic(
        simulate_adaptive, args=(plant, eq, x0, start.k, start.mu, fn, ADAPTIVE_HORIZON),
        rounds=2, iterations=1)
    assert run.trajectory.t.size == 251
    benchmark.extra_info["role"] = f"adaptive-{solver}"
    benchmark.extra_info["steps"] = 250
