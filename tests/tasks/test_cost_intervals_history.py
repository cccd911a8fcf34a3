"""The cost task reports intervals over its repeats, and a learned approximator's
per-epoch loss history, which the pandas API reads back."""

from __future__ import annotations

import itertools
import json
from collections.abc import Callable
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest
from runnerkit import Exact, context

import lsbench.tasks.cost as cost
from lsbench.tasks.cost import CostOptions, CostTask

OPTIONS = CostOptions(warmup=0, repeats=8, throughput_batch=16, throughput_repeats=3,
                      time_budget_s=1e3, probe_batch=4)


def test_latency_and_speedups_come_with_an_interval(monkeypatch: pytest.MonkeyPatch) -> None:
    # A fake clock: the approximator's calls take 1, 2, 3, 4, 1, 2, ... s, the exact
    # solver's 6 s, so the per-pair speed-ups are 6, 3, 2, 1.5, ...
    approximator_times = itertools.cycle([1.0, 2.0, 3.0, 4.0])
    calls = itertools.count()

    def timed(call: Callable[[], object]) -> float:
        call()
        return next(approximator_times) if next(calls) % 2 == 0 else 6.0

    monkeypatch.setattr(cost, "_timed", timed)
    metrics = {m.name: m for m in CostTask(OPTIONS).run(Exact(), context(), 0)}
    latency = metrics["latency_batch1_s"]
    times = np.array(latency.series["latency_s"])
    assert len(times) == 8 and metrics["latency_repeats"].value == 8
    assert metrics["latency_batch1_low_s"].value == pytest.approx(np.quantile(times, 0.25))
    assert metrics["latency_batch1_high_s"].value == pytest.approx(np.quantile(times, 0.75))
    assert (metrics["latency_batch1_low_s"].value < latency.value
            < metrics["latency_batch1_high_s"].value)
    ratios = np.array(latency.series["exact_latency_s"]) / times
    assert metrics["speedup_batch1_low"].value == pytest.approx(np.quantile(ratios, 0.25))
    assert metrics["speedup_batch1_high"].value == pytest.approx(np.quantile(ratios, 0.75))
    assert (metrics["speedup_large_low"].value <= metrics["speedup_large"].value
            <= metrics["speedup_large_high"].value)
    assert metrics["speedup_large_low"].value < metrics["speedup_large_high"].value


class _Trained(Exact):
    history = SimpleNamespace(train_loss=[0.5, 0.2, 0.1], val_loss=[0.6, 0.3, 0.35],
                              best_epoch=1)


def test_a_training_history_is_a_series_of_the_cost_record() -> None:
    options = CostOptions(warmup=0, repeats=2, throughput_batch=8, throughput_repeats=1)
    metrics = {m.name: m for m in CostTask(options).run(_Trained(), context(), 0)}
    train = metrics["train_loss"]
    assert train.value == 0.2 and metrics["val_loss"].value == 0.3
    assert train.series == {"epoch": (1.0, 2.0, 3.0), "train_loss": (0.5, 0.2, 0.1),
                            "val_loss": (0.6, 0.3, 0.35)}
    assert "train_loss" not in {m.name for m in CostTask(options).run(Exact(), context(), 0)}
    assert "train_loss_raw" not in metrics  # no target_std: no raw loss


class _Scaled(_Trained):
    target_std = 0.05


def test_the_raw_train_loss_undoes_the_target_normalisation() -> None:
    options = CostOptions(warmup=0, repeats=2, throughput_batch=8, throughput_repeats=1)
    metrics = {m.name: m for m in CostTask(options).run(_Scaled(), context(), 0)}
    assert metrics["target_std"].value == 0.05
    assert metrics["train_loss_raw"].value == pytest.approx(0.2 * 0.05**2)


def test_the_loss_history_of_a_run_reads_back_as_a_dataframe(tmp_path: Path) -> None:
    pytest.importorskip("torch", reason="the learned extra (torch) is not installed")
    import lsbench.api

    suite = {
        "name": "history", "description": "fno's loss history", "reference": "newton",
        "dataset": {"seed": 0, "n": 51, "splits": {"train": {"size": 32}, "val": {"size": 16},
                                                   "test": {"size": 8}},
                    "train_split": "train", "val_split": "val"},
        "approximators": [{"name": "newton"}, {"name": "fno", "options": {
            "budget": "test", "epochs": 4, "width": 4, "modes": 2, "layers": 1, "head": 4}}],
        "tasks": [{"name": "cost", "splits": ["test"], "options": {
            "repeats": 2, "warmup": 0, "throughput_batch": 8, "throughput_repeats": 1}}],
        "seeds": [0]}
    path = tmp_path / "history.json"
    path.write_text(json.dumps(suite))
    store = tmp_path / "s.sqlite"
    assert lsbench.api.run_suite(path, store=store, in_process=True).exit_code == 0
    frame = lsbench.api.series(store)
    assert set(frame.approximator) == {"fno"}  # newton has no training history
    assert list(frame.epoch) == [1.0, 2.0, 3.0, 4.0]
    assert list(frame.seed) == [0] * 4
    assert frame.train_loss.notna().all() and frame.val_loss.notna().all()
    assert lsbench.api.series(store, metric="no-such-metric").empty
