"""The ``adaptive-train`` split: the paper's adaptive training set, apart from ``adaptive``."""

from __future__ import annotations

import numpy as np
import pytest

from lsbench.control.adaptive_split import ADAPTIVE_SPLITS, adaptive_sizes, training_sizes
from lsbench.data.datasets import DatasetSpec
from lsbench.data.splits import build_splits
from lsbench.operators import lotka_sharpe
from lsbench.plugins import get_registry
from lsbench.suites import Suite

N = 31


def test_the_default_size_is_the_papers_training_set() -> None:
    assert ADAPTIVE_SPLITS["adaptive-train"].size == 20000
    assert adaptive_sizes(20000) == (100, 200)  # 100 triples x 200 random times
    assert adaptive_sizes(400) == (2, 200)
    assert ADAPTIVE_SPLITS["adaptive"].size == 2000


def test_a_smaller_training_split_keeps_many_trajectories() -> None:
    # 1,000 pairs from 6 trajectories (the test split's sizing) cannot cover the plants a
    # model meets; the training split keeps up to the paper's 100 at >= 20 times each.
    assert training_sizes(20000) == (100, 200)
    assert training_sizes(1000) == (50, 20)
    assert training_sizes(2000) == (100, 20)
    assert adaptive_sizes(1000)[0] == 6
    spec = DatasetSpec(split="adaptive-train", size=60, n=N, seed=0)
    train = ADAPTIVE_SPLITS["adaptive-train"].build(spec)
    # 4 triples at 15 times: at least 3 distinct plants' k among the pairs kept.
    assert len({tuple(np.round(row, 6)) for row in train.k[:, :1]}) >= 3


def test_the_training_split_shares_no_pair_with_the_test_split() -> None:
    spec = {"size": 8, "n": N, "seed": 0}
    test = ADAPTIVE_SPLITS["adaptive"].build(DatasetSpec(split="adaptive", **spec))
    train = ADAPTIVE_SPLITS["adaptive-train"].build(DatasetSpec(split="adaptive-train", **spec))
    assert train.k.shape == (8, N)
    np.testing.assert_allclose(train.zeta, lotka_sharpe(train.k, train.mu, train.a),
                               rtol=1e-12)
    shared = [(i, j) for i in range(8) for j in range(8)
              if np.array_equal(train.k[i], test.k[j])]
    assert shared == []


def test_a_suite_trains_on_it() -> None:
    suite = Suite.model_validate({
        "name": "adaptive-trained", "dataset": {
            "n": N, "splits": {"adaptive-train": {"size": 8}, "test": {"size": 4}},
            "train_split": "adaptive-train", "val_split": None},
        "approximators": [{"name": "newton"}], "tasks": [{"name": "accuracy"}]})
    splits = build_splits(suite.dataset, splits=get_registry().splits(), cache=False)
    assert np.asarray(splits["adaptive-train"].zeta).shape == (8,)
    with pytest.raises(ValueError, match="train_split 'adaptive-trian'"):
        Suite.model_validate({**suite.model_dump(), "dataset": {
            **suite.dataset.model_dump(), "train_split": "adaptive-trian"}})
