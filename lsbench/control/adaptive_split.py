"""The ``adaptive`` splits: (k̂, μ̂) estimates along adaptive closed loops (``sec-adaptive``).

Registered by lsbench's core plugin through the ``register_splits`` hook, next to the
closed loop that generates them, so that :mod:`lsbench.data` never imports the control
code. Paper-family plants run the adaptive closed loop of ``sec-adaptive`` (mismatched
initial estimates, exact ζ̂ in the loop: a machine-precision solver, as the paper's);
(k̂, μ̂) is recorded at random times along each triple's trajectory
(:func:`adaptive_sizes`: ``2 ceil(size / 400)`` triples, at most 100, and
``ceil(size / triples)`` times each), and ``size`` of the pairs are kept (a seeded
random subset). Labels come from the exact operator, as for every split.

Two splits, on streams of their own (no pair is shared):

- ``adaptive`` (2,000 pairs by default): an out-of-distribution test split of the
  accuracy task;
- ``adaptive-train`` (20,000 pairs by default: the paper's training set, 200 random
  times of 100 triples' trajectories; a smaller one keeps up to 100 trajectories at
  fewer times, :func:`training_sizes`): for a suite's ``dataset.train_split`` or an
  approximator configuration's own ``train_split`` (an operator trained on adaptive
  trajectories, as the paper's adaptive FNO). Kept apart from ``adaptive`` so that the
  accuracy task never scores a model on the pairs it was fitted to.
"""

from __future__ import annotations

import math
from collections.abc import Callable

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

__all__ = ["ADAPTIVE_SPLIT", "ADAPTIVE_SPLITS", "ADAPTIVE_TRAIN_SPLIT", "adaptive_sizes",
           "closed_loop_estimates", "training_sizes"]

FloatArray = NDArray[np.float64]


def adaptive_sizes(size: int) -> tuple[int, int]:
    """``(triples, times_per_triple)`` of a split of ``size`` pairs: ``20000`` gives the
    paper's 100 triples at 200 random times each."""
    triples = min(100, max(2, 2 * math.ceil(size / 400)))
    return triples, math.ceil(size / triples)


def training_sizes(size: int) -> tuple[int, int]:
    """``(triples, times_per_triple)`` of a training split of ``size`` pairs: as many
    trajectories as the paper's 100 allow at 20 times or more each, so that a smaller
    training set keeps the paper's diversity of plants rather than its density in time
    (1,000 pairs: 50 triples at 20 times; ``20000``: the paper's 100 at 200)."""
    triples = min(100, max(2, 2 * math.ceil(size / 40)))  # an even number (pairs)
    return triples, math.ceil(size / triples)


def closed_loop_estimates(size: int, seed: int, grid: AgeGrid,
                          sizes: Callable[[int], tuple[int, int]] = adaptive_sizes
                          ) -> dict[str, FloatArray]:
    """``size`` (k̂, μ̂) pairs, each (size, n), drawn along adaptive closed loops
    (:func:`lsbench.control.adaptive.adaptive_dataset`) on ``grid``, ``sizes(size)``
    giving the number of triples and of times per triple."""
    from lsbench.control.adaptive import adaptive_dataset

    triples, times = sizes(size)
    run = adaptive_dataset(triples, times, seed=seed, a=grid)
    keep = np.random.default_rng(seed).permutation(run.k.shape[0])[:size]
    keep.sort()
    return {"k": run.k[keep], "mu": run.mu[keep]}


def _builder(stream: str, sizes: Callable[[int], tuple[int, int]] = adaptive_sizes
             ) -> Callable[[DatasetSpec], Dataset]:
    """The builder of the split drawn on ``stream`` (its name), sized by ``sizes``."""

    def build(spec: DatasetSpec) -> Dataset:
        grid = spec_grid(spec)
        arrays = closed_loop_estimates(spec.size, split_stream(spec.seed, stream), grid,
                                       sizes)
        k, mu = arrays["k"], arrays["mu"]
        meta = {**split_meta(spec, "adaptive"), "param_names": [],
                "provider": "closed_loop_estimates"}
        return labelled(grid.a, k, mu, np.zeros_like(k), np.zeros((k.shape[0], 0)), meta)

    build.__name__ = build.__qualname__ = f"build_{stream.replace('-', '_')}"
    return build


build_adaptive = _builder("adaptive")
build_adaptive_train = _builder("adaptive-train", training_sizes)

# The provider's name is part of the split's identity since record schema 3; it keeps the
# value it had when the builder lived in lsbench.data.datasets, so cell keys and
# published boards are unchanged by the move.
ADAPTIVE_SPLIT = SplitInfo(
    2000, build_adaptive, description="adaptive closed-loop (k̂, μ̂), sec-adaptive",
    options={"family": "adaptive",
             "provider": "lsbench.data.datasets.closed_loop_estimates"})
ADAPTIVE_TRAIN_SPLIT = SplitInfo(
    20000, build_adaptive_train,
    description="adaptive closed-loop (k̂, μ̂) to train on (the paper's 20,000 pairs), "
                "sec-adaptive",
    options={"family": "adaptive", "provider": "lsbench.control.adaptive_split.adaptive-train",
             "sizes": "training_sizes"})
# Both, by the names the core plugin registers them under.
ADAPTIVE_SPLITS: dict[str, SplitInfo] = {"adaptive": ADAPTIVE_SPLIT,
                                         "adaptive-train": ADAPTIVE_TRAIN_SPLIT}
