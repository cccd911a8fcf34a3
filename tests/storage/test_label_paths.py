"""Checkpoint folders named from configuration labels: a plain name keeps its folder, any
other label gets a safe slug and a hash, and no option value becomes a path component."""

from __future__ import annotations

import os
from pathlib import Path

import pytest
from runnerkit import SPLITS, Exact, Mean, suite

from lsbench.execution.fitting import checkpoint_path
from lsbench.execution.plan import Cell, expand
from lsbench.execution.runner import run_suite
from lsbench.plugins import get_registry
from lsbench.storage.store import Store

ROOT = Path(__file__).resolve().parents[2]
PAPER = ROOT / "leaderboards" / "paper" / "checkpoints"


def test_a_plain_name_keeps_the_committed_layout(tmp_path: Path) -> None:
    assert checkpoint_path(tmp_path, "krr-laplace", 3) == tmp_path / "krr-laplace" / "seed-3"
    for folder in PAPER.iterdir():
        assert checkpoint_path(PAPER, folder.name, 0).parent == folder


@pytest.mark.parametrize("label", [
    "mean[budget=../../../escaped]", "mean[tag=/etc/passwd]", "..", ".", "a/b", "a\\b",
    "mean[x=\x00]", "Mean", "x" * 300, "mean[tag=..]", "-rf", "",
])
def test_a_label_is_one_safe_component_inside_the_folder(tmp_path: Path, label: str) -> None:
    path = checkpoint_path(tmp_path / "ck", label, 0)
    folder = path.parent
    assert folder.parent == tmp_path / "ck"
    assert folder.name not in ("", ".", "..") and len(folder.name) <= 100
    assert all(c.isalnum() or c in "._-" for c in folder.name) and folder.name[0].isalnum()
    assert os.path.realpath(path).startswith(os.path.realpath(tmp_path / "ck") + os.sep)


def test_labels_that_slug_alike_get_different_folders(tmp_path: Path) -> None:
    labels = ["mean[tag=/]", "mean[tag=\\]", "mean[tag=?]", "MEAN[tag=/]"]
    folders = {checkpoint_path(tmp_path, label, 0) for label in labels}
    assert len(folders) == len(labels)
    assert checkpoint_path(tmp_path, labels[0], 0) == checkpoint_path(tmp_path, labels[0], 0)


def _escaping_cells(checkpoints: Path) -> list[Cell]:
    grid = suite(approximators=[{"name": "exact"},
                                {"name": "mean", "grid": {"budget": ["../../../escaped"]}}])
    return expand(grid, approximators=[Exact, Mean], splits=SPLITS, seeds=[0],
                  tasks=["accuracy"], checkpoint_dir=checkpoints, registry=get_registry())


def test_a_grid_value_cannot_write_a_checkpoint_outside_the_folder(tmp_path: Path) -> None:
    checkpoints = tmp_path / "ck" / "inner"
    cells = _escaping_cells(checkpoints)
    assert any("../../../escaped" in c.info.row_name for c in cells)
    with Store(tmp_path / "r.sqlite") as store:
        assert run_suite(cells, store).exit_code == 0
    written = sorted(p for p in tmp_path.rglob("state.json"))
    assert len(written) == 1 and checkpoints in written[0].parents, written
    assert not (tmp_path / "escaped]").exists()


def test_a_checkpoint_that_resolves_outside_the_folder_is_refused(tmp_path: Path) -> None:
    outside = tmp_path / "outside"
    # Options the suite asks for: without the refusal, it would be loaded as is.
    Mean(budget="quick", epochs=7, seed=0).fit(SPLITS["train"]).save(outside)
    checkpoints = tmp_path / "ck"
    cells = expand(suite(), approximators=[Exact, Mean], splits=SPLITS, seeds=[0],
                   tasks=["accuracy"], checkpoint_dir=checkpoints, registry=get_registry())
    link = checkpoint_path(checkpoints, "mean", 0)
    link.parent.mkdir(parents=True)
    link.symlink_to(outside)
    Mean.fits.clear()
    with Store(tmp_path / "r.sqlite") as store:
        summary = run_suite(cells, store)
    reasons = [reason for cell, reason in summary.failures if cell.info.approximator == "mean"]
    assert reasons and all("outside" in reason for reason in reasons), summary.failures
    assert Mean.fits == []  # refused, not refitted over the link
