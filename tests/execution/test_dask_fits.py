"""Dask workers outlive runs: a second run fits again (``--force`` or not) and a reused
fit says so in its record; a worker lost during a run is said on the progress line."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import pytest

pytest.importorskip("distributed", reason="the dask extra (distributed) is not installed")

from lsbench.api import run_suite
from lsbench.execution.dask import DaskExecutor
from lsbench.storage.records import MetricRecord
from lsbench.storage.store import Store

SUITE = {
    "name": "dask-fits", "description": "a learned row with two tasks", "reference": "newton",
    "dataset": {"seed": 0, "n": 51, "splits": {"train": {"size": 48}, "val": {"size": 16},
                                               "test": {"size": 16}},
                "train_split": "train", "val_split": "val"},
    "approximators": [{"name": "newton"}, {"name": "krr-laplace"}],
    "tasks": [{"name": "accuracy", "splits": ["test"]},
              {"name": "cost", "splits": ["test"], "options": {
                  "repeats": 2, "warmup": 0, "throughput_batch": 8, "throughput_repeats": 1}}],
    "seeds": [0],
}


def _fits(store: Path) -> list[tuple[str, float | None, bool]]:
    """(task, fit_time_s, fit_reused) of krr-laplace's cells, one per cell."""
    with Store(store, readonly=True) as s:
        cells = {(r.cell.task, r.provenance.fit_time_s, r.provenance.fit_reused)
                 for r in s.records()
                 if isinstance(r, MetricRecord) and r.cell.approximator == "krr-laplace"}
    return sorted(cells, key=lambda c: c[0])


def test_two_forced_runs_on_one_cluster_fit_twice(tmp_path: Path) -> None:
    from distributed import LocalCluster

    suite = tmp_path / "suite.json"
    suite.write_text(json.dumps(SUITE))
    store = tmp_path / "r.sqlite"
    with LocalCluster(n_workers=1, threads_per_worker=1, processes=True,
                      dashboard_address=":0") as cluster:
        runs = []
        for _ in range(2):
            summary = run_suite(suite, store=store, executor="dask",
                                scheduler=cluster.scheduler_address, force=True)
            assert summary.exit_code == 0
            runs.append(_fits(store))
    for fits in runs:
        # One cell of the (approximator, seed) fitted and says how long; the other ran
        # on that fit and is marked as reusing it.
        assert len(fits) == 2
        fitted = [f for f in fits if f[1] is not None]
        reused = [f for f in fits if f[2]]
        assert len(fitted) == 1 and len(reused) == 1 and fitted[0] != reused[0]
    assert runs[0] != runs[1]  # the second run's own fit time, not the first's


class _Client:
    """What DaskExecutor._check_pool reads of a distributed Client."""

    status = "running"

    def __init__(self, polls: list[dict[str, Any]]) -> None:
        self.polls = polls

    def scheduler_info(self) -> dict[str, Any]:
        return {"workers": self.polls.pop(0)}


def test_a_lost_worker_is_said_once() -> None:
    said: list[str] = []
    executor = DaskExecutor("tcp://127.0.0.1:1", workers=2, on_notice=said.append)
    client = _Client([{"tcp://w1": {}, "tcp://w2": {}}, {"tcp://w1": {}, "tcp://w2": {}},
                      {"tcp://w1": {}}, {"tcp://w1": {}}])
    for _ in range(4):
        executor._check_pool(client, None)
    assert said == ["dask: lost worker tcp://w2; 1 worker left, its cells are retried on "
                    "the others"]
