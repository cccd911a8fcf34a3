"""The tiny board that the reproduce tests re-run: a suite of two numeric approximators and
a learned one (krr-laplace, fitted by the runner and saved as checkpoints), every built-in
task at small sizes, published with `lsbench export` and shipped with the checkpoint of
seed 0 only. A test module uses its fixtures by assigning them to names of its own."""

from __future__ import annotations

import json
import shutil
from collections.abc import Callable
from pathlib import Path
from typing import Any

import pytest

from lsbench.cli import main
from lsbench.storage.records import ResultsFile

SUITE_NAME = "tiny-repro"
SUITE = {
    "name": SUITE_NAME, "reference": "newton",
    "dataset": {"seed": 3, "n": 101, "A": 1.0,
                "splits": {"train": {"size": 48}, "val": {"size": 16}, "test": {"size": 24}},
                "train_split": "train", "val_split": "val"},
    "approximators": [{"name": "newton"}, {"name": "chebyshev"},
                      {"name": "krr-laplace",
                       "options": {"length_scales": [2.0], "alphas": [1e-8]}}],
    "tasks": [
        {"name": "accuracy", "splits": ["test"]},
        {"name": "cost", "splits": ["test"],
         "options": {"warmup": 0, "repeats": 2, "throughput_batch": 16,
                     "throughput_repeats": 1, "time_budget_s": 0.05, "probe_batch": 4}},
        {"name": "lipschitz", "options": {"n_pairs": 16, "adversarial_pairs": 0}},
        {"name": "closed-loop", "options": {"plants": 0, "n": 21, "horizon": 2.0}},
        {"name": "adaptive", "options": {"n": 21, "horizon": 2.0}},
    ],
    "seeds": [0, 1], "budget": {"preset": "test"},
}


@pytest.fixture(scope="module")
def data_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return tmp_path_factory.mktemp("data")


@pytest.fixture(autouse=True)
def _data(monkeypatch: pytest.MonkeyPatch, data_dir: Path) -> None:
    monkeypatch.setenv("LSBENCH_DATA", str(data_dir))


@pytest.fixture(scope="module")
def board(tmp_path_factory: pytest.TempPathFactory, data_dir: Path) -> Path:
    """The tiny board: results.json, suite.json and krr-laplace's seed-0 checkpoint."""
    from lsbench.api import run_suite

    root = tmp_path_factory.mktemp("made")
    suite = root / "suite.json"
    suite.write_text(json.dumps(SUITE))
    with pytest.MonkeyPatch.context() as patch:
        patch.setenv("LSBENCH_DATA", str(data_dir))
        summary = run_suite(suite, store=root / "made.sqlite", in_process=True,
                            reuse_checkpoints=root / "fitted")
        assert summary.exit_code == 0, summary.failures
        folder = root / "board"
        folder.mkdir()
        assert main(["export", "--suite", SUITE_NAME, "--store", str(root / "made.sqlite"),
                     "--out", str(folder / "results.json")]) == 0
    shutil.copy(suite, folder / "suite.json")
    shutil.copytree(root / "fitted" / "krr-laplace" / "seed-0",
                    folder / "checkpoints" / "krr-laplace" / "seed-0")
    return folder


@pytest.fixture
def copy_board(board: Path, tmp_path: Path) -> Callable[..., Path]:
    """A copy of the board, its records passed through ``edit(record) -> record``."""
    def make(edit: Callable[[Any], Any] | None = None) -> Path:
        folder = tmp_path / "board"
        shutil.copytree(board, folder)
        if edit is not None:
            results = ResultsFile.model_validate_json((folder / "results.json").read_text())
            edited = results.model_copy(update={"records": tuple(edit(r)
                                                                 for r in results.records)})
            (folder / "results.json").write_text(edited.model_dump_json(indent=2))
        return folder

    return make
