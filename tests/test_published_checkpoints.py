"""The committed paper-budget checkpoints reproduce the committed paper board.

For each learned approximator, the checkpoint under ``leaderboards/paper/checkpoints``
is loaded (weights only, no code) and scored on the paper suite's test split, rebuilt
from its seed; its MAE and max |e| must equal what ``leaderboards/paper/results.json``
publishes, and the training-set hash it carries must be the one the records name.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from lsbench.data.splits import build_splits, dataset_hash
from lsbench.plugins import get_registry
from lsbench.storage.records import ResultsFile
from lsbench.suites import load_suite

ROOT = Path(__file__).resolve().parents[1]
BOARD = ROOT / "leaderboards" / "paper"
CHECKPOINTS = BOARD / "checkpoints"
LEARNED = ("fno", "deeponet", "laplace-mlp")


def published() -> dict[tuple[str, str], float]:
    results = ResultsFile.model_validate_json((BOARD / "results.json").read_text())
    out = {}
    for record in results.records:
        if record.status == "ok" and record.cell.task == "accuracy" and record.cell.seed == 0:
            metric = record.metric
            if metric.split == "test" and metric.name in ("mae", "max_abs"):
                out[(record.cell.approximator, metric.name)] = metric.value
    return out


def test_every_learned_approximator_has_a_committed_checkpoint() -> None:
    for name in LEARNED:
        folder = CHECKPOINTS / name / "seed-0"
        assert (folder / "checkpoint.json").is_file(), folder
        metadata = json.loads((folder / "checkpoint.json").read_text())
        assert metadata  # options and the training-set hash live here


@pytest.mark.parametrize("name", LEARNED)
def test_checkpoint_reproduces_the_published_accuracy(name: str) -> None:
    suite = load_suite("paper")
    test = build_splits(suite.dataset)["test"]
    cls = get_registry().get(name)
    approximator = cls.load(CHECKPOINTS / name / "seed-0")
    zeta_hat = approximator.predict(test.k, test.mu, test.a)
    error = np.abs(zeta_hat - test.zeta)
    figures = published()
    assert float(error.mean()) == pytest.approx(figures[(name, "mae")], rel=1e-9, abs=1e-15)
    assert float(error.max()) == pytest.approx(figures[(name, "max_abs")], rel=1e-9,
                                               abs=1e-15)


@pytest.mark.parametrize("name", LEARNED)
def test_checkpoint_was_trained_on_the_data_the_records_name(name: str) -> None:
    suite = load_suite("paper")
    splits = build_splits(suite.dataset)
    assert suite.dataset.train_split is not None
    metadata = json.loads((CHECKPOINTS / name / "seed-0" / "checkpoint.json").read_text())
    # The checkpoint's training set is the paper suite's train split, rebuilt from its seed ...
    assert metadata["train_hash"] == splits[suite.dataset.train_split].content_hash
    # ... and that split belongs to the dataset every published record of it names.
    results = ResultsFile.model_validate_json((BOARD / "results.json").read_text())
    named = {r.cell.dataset_hash for r in results.records if r.cell.approximator == name}
    assert named == {dataset_hash(splits)}
