"""A two-row suite (newton, and fno on the quick preset) whose preset can be resized.

A learned approximator's options name a budget preset (``budget="quick"``) and leave
its epochs unset; the preset's numbers are code. :func:`resized` installs fno's quick
preset at other epochs for a test, as an edit of ``lsbench/learned/budgets.py`` or of
the plugin would, and :func:`run` runs the suite in this process, so that the runner
and the boards see the preset as installed.
"""

from __future__ import annotations

import json
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import pytest

from lsbench.api import run_suite
from lsbench.execution.runner import RunSummary
from lsbench.learned.budgets import TrainBudget
from lsbench.plugins import get_registry

# fno small enough to fit in a second; its epochs come from the quick preset.
SMALL_FNO = {"width": 8, "modes": 4, "layers": 2, "head": 16}
SUITE: dict[str, Any] = {
    "name": "resized", "reference": "newton", "seeds": [0],
    "dataset": {"seed": 0, "n": 33, "splits": {"train": {"size": 48}, "val": {"size": 16},
                                               "test": {"size": 24}}},
    "approximators": [{"name": "newton"}, {"name": "fno", "options": SMALL_FNO}],
    "tasks": [{"name": "accuracy", "splits": ["test"]}],
    "budget": {"preset": "quick"},
}


def write_suite(folder: Path) -> Path:
    path = folder / "resized.json"
    path.write_text(json.dumps(SUITE), encoding="utf-8")
    return path


@contextmanager
def resized(epochs: int) -> Iterator[None]:
    """fno's quick preset at ``epochs`` (batch 16, no early stopping) while in the block."""
    fno = get_registry().get("fno")
    budgets = dict(fno.budgets)  # type: ignore[attr-defined]
    budgets["quick"] = TrainBudget(train_size=48, epochs=epochs, batch_size=16)
    with pytest.MonkeyPatch.context() as patch:
        patch.setattr(fno, "budgets", budgets)
        yield


def run(suite: Path, store: Path, epochs: int) -> RunSummary:
    """The suite run in this process into ``store``, fno's quick preset at ``epochs``."""
    with resized(epochs):
        return run_suite(suite, store=store, in_process=True)


def ran_cells(summary: RunSummary) -> dict[str, str]:
    """Each cell's status in ``summary`` by approximator (``ok``, ``cached``, ...)."""
    return {cell.info.approximator: status for cell, status, _ in summary.by_cell}
