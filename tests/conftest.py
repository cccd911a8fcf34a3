"""Fixtures shared by the task tests, and the hypothesis profiles of the whole suite."""

from __future__ import annotations

import os

import pytest
from hypothesis import settings
from runnerkit import bare_context

from lsbench.tasks import TaskContext

# `ci` (the default: CI and `make test`) draws the same examples every run and keeps no
# example database, so that a run's verdict depends on the code alone; no deadline, since
# two shared cores make timings no part of a test. `dev` (HYPOTHESIS_PROFILE=dev) draws new
# examples each run and replays past failures from .hypothesis/.
settings.register_profile("ci", derandomize=True, database=None, deadline=None,
                          print_blob=True)
settings.register_profile("dev", derandomize=False, deadline=None, print_blob=True)
settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE", "ci"))


@pytest.fixture
def task_context() -> TaskContext:
    """A context for tasks that build their own cases and read no split."""
    return bare_context()


@pytest.fixture(autouse=True)
def _fresh_fits() -> None:
    """No fit is shared between tests: each starts with an empty fit cache."""
    from runnerkit import Mean

    from lsbench.execution.fitting import FIT_CACHE

    FIT_CACHE.clear()
    Mean.fits.clear()
