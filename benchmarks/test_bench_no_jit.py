"""The exact solver's numpy path (as under ``LSBENCH_NO_JIT=1``) at batch 1, 100 and 10,000.

``make bench-compare BASE=<commit> BENCH=benchmarks/test_bench_no_jit.py`` times it for
BASE and the working tree in one run. The kernels are hidden in-process with
:func:`lsbench.jit.hidden`, so ``lotka_sharpe`` takes the path that ``LSBENCH_NO_JIT=1``
gives; only public names are used, so the same file times older commits.
"""

from __future__ import annotations

from collections.abc import Iterator
from typing import Any

import pytest

from lsbench import jit
from lsbench.data.families import sample_paper_family
from lsbench.grid import age_grid
from lsbench.operators import lotka_sharpe

GRID = age_grid()
SAMPLE = sample_paper_family(10_000, seed=0, a=GRID)


@pytest.fixture(autouse=True)
def numpy_path() -> Iterator[None]:
    with jit.hidden("lsbench._compiled"):
        yield


@pytest.mark.parametrize("batch", [1, 100, 10_000])
def test_numpy_path(benchmark: Any, batch: int) -> None:
    k, mu = SAMPLE.k[:batch], SAMPLE.mu[:batch]
    zeta = benchmark(lotka_sharpe, k, mu, GRID.a)
    assert zeta.shape == (batch,)
