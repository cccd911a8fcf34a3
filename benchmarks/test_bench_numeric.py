"""Accuracy and per-sample cost of the numeric approximators on the paper's families.

Run with ``make bench`` (``pytest benchmarks --benchmark-only --benchmark-enable``).
Each case predicts a batch of the paper's families (section ``sec-sims``, n = 501)
and records, in ``extra_info``, its errors against the exact labels (1 / time) and
its cost per sample. ``test_numeric_table`` measures every case in one run and
reports cost as a ratio to the textbook ``bisection`` baseline measured beside it.
"""

from __future__ import annotations

import itertools
import time
from typing import Any

import numpy as np
import pytest

from lsbench.data.families import sample_paper_family
from lsbench.grid import age_grid
from lsbench.operators import lotka_sharpe
from lsbench.plugins import get_approximator

GRID = age_grid(1.0, 501)
SAMPLE = sample_paper_family(400, 2024, GRID)
ZETA = lotka_sharpe(SAMPLE.k, SAMPLE.mu, GRID)
# bisection loops in Python: a smaller batch keeps the run short; costs are per sample.
BATCH = {"bisection": 40}
CASES: list[tuple[str, dict[str, Any]]] = [
    ("bisection", {}),
    ("newton", {}),
    ("euler-lotka", {"order": 1}),
    ("euler-lotka", {"order": 2}),
    *[("chebyshev", {"degree": d}) for d in (4, 8, 12, 16, 20, 24, 32)],
]


def _label(name: str, options: dict[str, Any]) -> str:
    return name + "".join(f"[{k}={v}]" for k, v in options.items())


def _errors(zeta_hat: np.ndarray) -> dict[str, float]:
    error = np.abs(zeta_hat - ZETA[: zeta_hat.size])
    return {"mae": float(error.mean()), "max_abs": float(error.max())}


@pytest.mark.parametrize(("name", "options"), CASES,
                         ids=[_label(name, options) for name, options in CASES])
def test_numeric(benchmark: Any, name: str, options: dict[str, Any]) -> None:
    model = get_approximator(name, **options)
    size = BATCH.get(name, SAMPLE.k.shape[0])
    k, mu = SAMPLE.k[:size], SAMPLE.mu[:size]
    zeta_hat = benchmark(model.predict, k, mu, GRID.a)
    benchmark.extra_info.update(_errors(zeta_hat), batch=size,
                                seconds_per_sample=benchmark.stats.stats.mean / size)
    assert zeta_hat.shape == (size,) and np.isfinite(zeta_hat).all()


def _per_sample(model: Any, size: int, repeats: int = 3) -> tuple[float, np.ndarray]:
    k, mu = SAMPLE.k[:size], SAMPLE.mu[:size]
    best, out = np.inf, np.empty(0)
    for _ in range(repeats):
        start = time.perf_counter()
        out = model.predict(k, mu, GRID.a)
        best = min(best, time.perf_counter() - start)
    return best / size, out


def test_numeric_table(benchmark: Any) -> None:
    """Every case in one run: errors, cost per sample and cost relative to bisection."""

    def measure() -> list[dict[str, Any]]:
        rows = []
        for name, options in CASES:
            model = get_approximator(name, **options)
            cost, zeta_hat = _per_sample(model, BATCH.get(name, SAMPLE.k.shape[0]))
            rows.append({"case": _label(name, options), "seconds_per_sample": cost,
                         **_errors(zeta_hat)})
        baseline = rows[0]["seconds_per_sample"]
        for row in rows:
            row["cost_vs_bisection"] = row["seconds_per_sample"] / baseline
        return rows

    rows = benchmark.pedantic(measure, rounds=1, iterations=1)
    benchmark.extra_info["table"] = rows
    print(f"\n{'case':<24}{'mae':>10}{'max_abs':>10}{'s/sample':>11}{'vs bisection':>14}")
    for row in rows:
        print(f"{row['case']:<24}{row['mae']:>10.2e}{row['max_abs']:>10.2e}"
              f"{row['seconds_per_sample']:>11.2e}{row['cost_vs_bisection']:>14.4f}")
    by_case = {row["case"]: row for row in rows}
    # What the benchmark exists to show, independent of the machine's speed:
    chebyshev = [by_case[f"chebyshev[degree={d}]"]["max_abs"] for d in (4, 8, 12, 16)]
    assert all(a > b for a, b in itertools.pairwise(chebyshev))
    assert by_case["euler-lotka[order=2]"]["mae"] < by_case["euler-lotka[order=1]"]["mae"]
    assert by_case["newton"]["max_abs"] < 1e-12
