"""The ``adaptive`` split: (k̂, μ̂) estimates along adaptive closed loops (``sec-adaptive``).

Registered by lsbench's core plugin through the ``register_splits`` hook, next to the
closed loop that generates it, so that :mod:`lsbench.data` never imports the control
code. Paper-family plants run the adaptive closed loop of ``sec-adaptive`` (mismatched
initial estimates, exact ζ̂ in the loop); (k̂, μ̂) is recorded at 200 random times per
triple, with ``2 ceil(size / 400)`` triples (at most 100: ``size=20000`` is the paper's
set of 20,000 pairs), and ``size`` of the pairs are kept (a seeded random subset).
Labels come from the exact operator, as for every split.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from lsbench.components import SplitInfo
from lsbench.data.datasets import (
    Dataset,
    DatasetSpec,
    labelled,
    spec_grid,
    split_meta,
    split_stream,
)
from lsbench.grid import AgeGrid

__all__ = ["ADAPTIVE_SPLIT", "closed_loop_estimates"]

FloatArray = NDArray[np.float64]


def closed_loop_estimates(size: int, seed: int, grid: AgeGrid) -> dict[str, FloatArray]:
    """``size`` (k̂, μ̂) pairs, each (size, n), drawn along adaptive closed loops
    (:func:`lsbench.control.adaptive.adaptive_dataset`) on ``grid``."""
    from lsbench.control.adaptive import adaptive_dataset

    triples = min(100, max(2, 2 * math.ceil(size / 400)))
    run = adaptive_dataset(triples, math.ceil(size / triples), seed=seed, a=grid)
    keep = np.random.default_rng(seed).permutation(run.k.shape[0])[:size]
    keep.sort()
    return {"k": run.k[keep], "mu": run.mu[keep]}


def build_adaptive(spec: DatasetSpec) -> Dataset:
    """The labelled ``adaptive`` dataset of ``spec`` (the split's builder)."""
    grid = spec_grid(spec)
    arrays = closed_loop_estimates(spec.size, split_stream(spec.seed, "adaptive"), grid)
    k, mu = arrays["k"], arrays["mu"]
    meta = {**split_meta(spec, "adaptive"), "param_names": [],
            "provider": "closed_loop_estimates"}
    return labelled(grid.a, k, mu, np.zeros_like(k), np.zeros((k.shape[0], 0)), meta)


# The provider's name is part of the split's identity since record schema 3; it keeps the
# value it had when the builder lived in lsbench.data.datasets, so cell keys and
# published boards are unchanged by the move.
ADAPTIVE_SPLIT = SplitInfo(
    2000, build_adaptive, description="adaptive closed-loop (k̂, μ̂), sec-adaptive",
    options={"family": "adaptive",
             "provider": "lsbench.data.datasets.closed_loop_estimates"})
