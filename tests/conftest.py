"""Fixtures shared by the task tests."""

from __future__ import annotations

import pytest

from lsbench.control.scenarios import BUILTIN_SCENARIO_MAP
from lsbench.suites import Suite
from lsbench.tasks import TaskContext


@pytest.fixture
def task_context() -> TaskContext:
    """A context for tasks that build their own cases and read no split."""
    suite = Suite.model_validate({
        "name": "tasks",
        "dataset": {"splits": {"test": {"size": 8}}, "train_split": None, "val_split": None},
        "approximators": [{"name": "newton"}], "tasks": [{"name": "accuracy"}],
    })
    return TaskContext(suite=suite, task=suite.tasks[0], approximator=suite.approximators[0],
                       splits={}, scenarios=BUILTIN_SCENARIO_MAP)


@pytest.fixture(autouse=True)
def _fresh_fits() -> None:
    """No fit is shared between tests: each starts with an empty fit cache."""
    from runnerkit import Mean

    from lsbench.execution.fitting import FIT_CACHE

    FIT_CACHE.clear()
    Mean.fits.clear()
