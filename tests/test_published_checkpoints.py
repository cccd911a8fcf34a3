"""The committed paper-budget checkpoints reproduce the committed paper board.

For each learned approximator and each seed of the paper suite, the checkpoint under
``leaderboards/paper/checkpoints/<name>/seed-<seed>`` is loaded (weights only, no code)
and scored on the paper suite's test split, rebuilt from its seed; its per-case |e|, MAE
and max |e| must equal what ``leaderboards/paper/results.json`` publishes, and the
training-set hash it carries must be that of the data the records name.
"""

from __future__ import annotations

from functools import lru_cache
from pathlib import Path

import numpy as np
import pytest

from lsbench.data.splits import build_splits, dataset_hash
from lsbench.plugins import get_registry
from lsbench.storage.records import MetricRecord, ResultsFile
from lsbench.suites import load_suite

ROOT = Path(__file__).resolve().parents[1]
BOARD = ROOT / "leaderboards" / "paper"
CHECKPOINTS = BOARD / "checkpoints"
SUITE = load_suite("paper")
LEARNED = tuple(sorted(spec.name for spec in SUITE.approximators
                       if get_registry().get(spec.name).kind == "learned"))
CASES = [(name, seed) for name in LEARNED for seed in SUITE.seeds]


@lru_cache(maxsize=1)
def results() -> ResultsFile:
    return ResultsFile.model_validate_json((BOARD / "results.json").read_text())


def published(name: str, seed: int) -> dict[str, MetricRecord]:
    """The published test-split accuracy records of one (approximator, seed)."""
    return {r.metric.name: r for r in results().records
            if isinstance(r, MetricRecord) and r.cell.task == "accuracy"
            and r.cell.approximator == name and r.cell.seed == seed
            and r.metric.split == "test"}


def test_every_learned_approximator_and_seed_has_a_committed_checkpoint() -> None:
    assert len(LEARNED) >= 3 and len(SUITE.seeds) >= 3
    for name, seed in CASES:
        folder = CHECKPOINTS / name / f"seed-{seed}"
        assert folder.is_dir() and any(folder.iterdir()), folder
        assert published(name, seed), (name, seed)  # and a published row of its own


@pytest.mark.parametrize(("name", "seed"), CASES)
def test_checkpoint_reproduces_the_published_accuracy(name: str, seed: int) -> None:
    test = build_splits(SUITE.dataset)["test"]
    approximator = get_registry().get(name).load(CHECKPOINTS / name / f"seed-{seed}")
    error = np.abs(approximator.predict(test.k, test.mu, test.a) - test.zeta)
    records = published(name, seed)
    per_case = records["mae"].metric.per_case
    assert per_case is not None
    np.testing.assert_array_equal(per_case.values(), error)
    assert float(error.mean()) == records["mae"].metric.value
    assert float(error.max()) == records["max_abs"].metric.value


@pytest.mark.parametrize(("name", "seed"), CASES)
def test_checkpoint_was_trained_on_the_data_the_records_name(name: str, seed: int) -> None:
    splits = build_splits(SUITE.dataset)
    assert SUITE.dataset.train_split is not None
    loaded = get_registry().get(name).load(CHECKPOINTS / name / f"seed-{seed}")
    # The checkpoint's training set is the paper suite's train split, rebuilt from its seed ...
    assert loaded.train_hash == splits[SUITE.dataset.train_split].content_hash
    # ... and that split belongs to the dataset every published record of it names.
    named = {r.cell.dataset_hash for r in results().records if r.cell.approximator == name}
    assert named == {dataset_hash(splits)}
