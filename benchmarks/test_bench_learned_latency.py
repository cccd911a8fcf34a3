"""Batch-1 and batch-2 latency of the learned approximators' ``predict`` (the closed loops
call it at these sizes every step). The paper's architectures (``paper``) and the
conformance kit's tiny ones (``tiny``, whose forward pass is nearly free, so the figure is
the per-call overhead around the network), briefly fitted: their cost, not their
accuracy, is measured. Compare commits with
``make bench-compare BASE=<commit> BENCH=benchmarks/test_bench_learned_latency.py``.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache
from typing import Any

import numpy as np
import pytest

from lsbench.data.families import sample_paper_family
from lsbench.grid import age_grid
from lsbench.operators import lotka_sharpe

GRID = age_grid()
SAMPLE = sample_paper_family(64, seed=0, a=GRID)


@dataclass(frozen=True)
class _Set:
    a: np.ndarray
    k: np.ndarray
    mu: np.ndarray
    zeta: np.ndarray
    content_hash: str = "latency"


@lru_cache(maxsize=8)
def _fitted(name: str, size: str) -> Any:
    from lsbench.plugins import get_registry

    registry = get_registry()
    options = dict(registry.get(name).test_options) if size == "tiny" else {}
    options.update(budget="test", epochs=1)
    model = registry.create(name, **options)
    return model.fit(_Set(GRID.a, SAMPLE.k, SAMPLE.mu, lotka_sharpe(SAMPLE.k, SAMPLE.mu, GRID)))


@pytest.mark.parametrize("batch", [1, 2])
@pytest.mark.parametrize("size", ["paper", "tiny"])
@pytest.mark.parametrize("name", ["fno", "deeponet", "laplace-mlp"])
def test_predict_latency(benchmark: Any, name: str, size: str, batch: int) -> None:
    model = _fitted(name, size)
    k, mu = SAMPLE.k[:batch], SAMPLE.mu[:batch]
    out = benchmark(model.predict, k, mu, GRID.a)
    assert out.shape == (batch,)
