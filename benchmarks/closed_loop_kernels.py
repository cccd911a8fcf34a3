"""The closed-loop and adaptive loops: compiled kernels against the numpy path, one run.

In one process, on the quick suite's closed-loop case set (n = 501, T = 25) with one
approximator (newton):

- PDE cases per second: the per-case loop on the numpy path (the baseline), the batched
  loop on the numpy path, and the batched loop with the compiled kernel (both batched
  figures reuse the exact-ζ runs, as every approximator after the first does); the
  per-case loop with the kernel too, for reference;
- reduced-model cases per second: the per-case loop (LSODA) and the batched RK4;
- the adaptive loop with the exact solver (default plant, T = 2): total, predict and
  harness time per step on both paths;
- the quick suite's closed-loop cell for the approximator (exact runs reused) on both
  paths.

The numpy path is forced by hiding the kernels (as ``LSBENCH_NO_JIT=1`` would).
Usage, from the repository root (the per-case loop is the tests' oracle,
:mod:`tests.oracles`): ``python -m benchmarks.closed_loop_kernels [--baseline-cases 8]``.
"""

from __future__ import annotations

import argparse
import time
from collections.abc import Callable
from contextlib import AbstractContextManager
from typing import Any

from lsbench_plugins.newton import Newton

from lsbench import jit
from lsbench.control import default_plant, figure5_ic, pde
from lsbench.control.adaptive import simulate_adaptive_batch
from lsbench.control.closed_loop import compare_with_exact
from lsbench.control.scenarios import BUILTIN_SCENARIO_MAP
from lsbench.data.families import sample_paper_family
from lsbench.suites import load_suite
from lsbench.tasks import TaskContext, checked_predict
from lsbench.tasks.closed_loop import ClosedLoopOptions, ClosedLoopTask
from tests.oracles import compare_with_exact_per_case


def numpy_path() -> AbstractContextManager[None]:
    return jit.hidden("lsbench.control._compiled")


def rate(count: int, work: Callable[[], Any]) -> float:
    start = time.perf_counter()
    work()
    return count / (time.perf_counter() - start)


def adaptive_figures() -> tuple[float, float]:
    """(total, harness) seconds per step of the adaptive loop with the exact solver."""
    plant = default_plant()
    eq = plant.steady_state(8.45)
    start = sample_paper_family(2, 0, plant.grid)
    run = simulate_adaptive_batch([plant], [eq], [figure5_ic(eq, plant.grid)], [start.k],
                                  [start.mu], None, 2.0)[0]
    steps = run.trajectory.t.size
    return run.seconds / steps, (run.seconds - run.predict_seconds) / steps


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--baseline-cases", type=int, default=8)
    args = parser.parse_args()
    if pde.compiled_kernels() is None:
        raise SystemExit(f"the compiled kernels are unavailable: {jit.unavailable(pde.KERNELS)}")
    suite = load_suite("quick")
    spec = next(t for t in suite.tasks if t.name == "closed-loop")
    context = TaskContext(suite=suite, task=spec, approximator=suite.approximator("newton"),
                          splits={}, scenarios=BUILTIN_SCENARIO_MAP)
    task = ClosedLoopTask(ClosedLoopOptions(**spec.options))
    cases = task.cases(context)
    approximator = Newton()

    def fn(k, mu, a):  # type: ignore[no-untyped-def]
        return checked_predict(approximator, k, mu, a)

    options = dict(label="newton", horizon=task.options.horizon, tol=task.options.tol)
    few = cases[:args.baseline_cases]
    print(f"quick suite closed loop: {len(cases)} cases per model, n = {suite.dataset.n}, "
          f"T = {task.options.horizon}; per-case loops on {len(few)} cases")
    for model in ("pde", "reduced"):
        exact = [c.exact for c in compare_with_exact(cases, fn, model=model, **options)]

        def batched(model: str = model, exact: Any = exact) -> Any:
            return compare_with_exact(cases, fn, model=model, exact=exact, **options)

        def per_case(model: str = model) -> Any:
            return compare_with_exact_per_case(few, fn, model=model, **options)

        with numpy_path():
            loop = rate(len(few), per_case)
            old = rate(len(cases), batched)
        new = rate(len(cases), batched)
        loop_new = rate(len(few), per_case) if model == "pde" else float("nan")
        print(f"{model:8s} cases/s: per-case loop {loop:7.2f} | batched, numpy {old:7.2f} "
              f"({old / loop:5.1f}x) | batched, kernel {new:7.2f} ({new / loop:5.1f}x "
              f"the per-case loop, {new / old:4.1f}x batched numpy) | per-case loop with "
              f"the kernel {loop_new:7.2f}")
    with numpy_path():
        adaptive_figures()
        old_total, old_harness = adaptive_figures()
    adaptive_figures()
    new_total, new_harness = adaptive_figures()
    print(f"adaptive step (exact solver, batch 2): numpy total {old_total * 1e6:6.1f} us, "
          f"harness {old_harness * 1e6:6.1f} us | kernels total {new_total * 1e6:6.1f} us, "
          f"harness {new_harness * 1e6:6.1f} us ({old_harness / new_harness:4.1f}x)")
    task.run(approximator, context, 0)  # the exact runs, computed once per case set
    with numpy_path():
        start = time.perf_counter()
        task.run(approximator, context, 0)
        old_cell = time.perf_counter() - start
    start = time.perf_counter()
    task.run(approximator, context, 0)
    new_cell = time.perf_counter() - start
    print(f"closed-loop cell (exact runs reused): numpy {old_cell:5.1f} s | kernels "
          f"{new_cell:5.1f} s ({old_cell / new_cell:4.1f}x)")


if __name__ == "__main__":
    main()
