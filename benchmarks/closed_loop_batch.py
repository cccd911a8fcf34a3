"""Closed-loop cell of the quick suite: the batched loop against the per-case loop.

Runs, in one process and one run, the quick suite's closed-loop task options for one
approximator (newton) on the suite's grid:

- ``per-case``: today's loop (:func:`lsbench.control.closed_loop.compare_with_exact_per_case`,
  one predict and one simulation per case, the exact controller rerun every cell, the
  reduced model by LSODA) on the first ``--baseline-cases`` cases (the loop is slow);
- ``batched``: :func:`lsbench.control.closed_loop.compare_with_exact` on every case, the
  exact runs computed once (cold) and then reused (warm, what every further
  approximator of the suite pays);
- the whole task cell (``ClosedLoopTask.run``, certificate and trajectory included).

Prints cases per second for both models and the ratios. Usage:
``python benchmarks/closed_loop_batch.py [--baseline-cases 12]``.
"""

from __future__ import annotations

import argparse
import time

from lsbench_plugins.newton import Newton

from lsbench.control.closed_loop import compare_with_exact, compare_with_exact_per_case
from lsbench.suites import load_suite
from lsbench.tasks import TaskContext, checked_predict
from lsbench.tasks.closed_loop import ClosedLoopOptions, ClosedLoopTask


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--baseline-cases", type=int, default=12)
    args = parser.parse_args()
    suite = load_suite("quick")
    spec = next(t for t in suite.tasks if t.name == "closed-loop")
    context = TaskContext(suite=suite, task=spec, approximator=suite.approximator("newton"),
                          splits={})
    task = ClosedLoopTask(ClosedLoopOptions(**spec.options))
    cases = task.cases(context)
    approximator = Newton()

    def fn(k, mu, a):  # type: ignore[no-untyped-def]
        return checked_predict(approximator, k, mu, a)

    horizon, tol = task.options.horizon, task.options.tol
    print(f"quick suite closed loop: {len(cases)} cases per model, n = {suite.dataset.n}")
    for model in ("reduced", "pde"):
        few = cases[:args.baseline_cases]
        start = time.perf_counter()
        compare_with_exact_per_case(few, fn, label="newton", model=model, horizon=horizon,
                                    tol=tol)
        loop = len(few) / (time.perf_counter() - start)
        start = time.perf_counter()
        cold = compare_with_exact(cases, fn, label="newton", model=model, horizon=horizon,
                                  tol=tol)
        batch_cold = len(cases) / (time.perf_counter() - start)
        exact = [c.exact for c in cold]
        start = time.perf_counter()
        compare_with_exact(cases, fn, label="newton", model=model, horizon=horizon, tol=tol,
                           exact=exact)
        batch_warm = len(cases) / (time.perf_counter() - start)
        print(f"{model:8s} per-case loop {loop:8.2f} cases/s | batched, exact computed "
              f"{batch_cold:8.2f} cases/s ({batch_cold / loop:5.1f}x) | batched, exact "
              f"reused {batch_warm:8.2f} cases/s ({batch_warm / loop:5.1f}x)")
    for label in ("first cell (exact runs computed)", "next cell (exact runs reused)"):
        start = time.perf_counter()
        task.run(approximator, context, 0)
        print(f"closed-loop cell, {label}: {time.perf_counter() - start:.1f} s")


if __name__ == "__main__":
    main()
