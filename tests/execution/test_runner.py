"""The runner: failures recorded, resume, shared fits, checkpoints, executors."""

from __future__ import annotations

import pickle
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from runnerkit import (
    SPLITS,
    Exact,
    FitFails,
    Mean,
    NaNs,
    Offset,
    suite,
)
from storeutil import count_attempts

from lsbench.execution.cells import run_cell
from lsbench.execution.fitting import FIT_CACHE
from lsbench.execution.plan import expand
from lsbench.execution.runner import run_suite
from lsbench.plugins import get_registry
from lsbench.storage.records import FailureRecord, MetricRecord
from lsbench.storage.store import Store

# -- running -----------------------------------------------------------------------------


def test_failures_are_recorded_and_other_cells_survive(tmp_path: Path) -> None:
    s = suite(approximators=[{"name": "exact"}, {"name": "nans"}, {"name": "fit-fails"}])
    cells = expand(s, approximators=[Exact, NaNs, FitFails], splits=SPLITS, seeds=[0],
                   registry=get_registry())
    with Store(tmp_path / "r.sqlite") as store:
        summary = run_suite(cells, store)
        records = store.records()
    assert summary.exit_code == 1 and summary.failed == 4 and summary.ran == 6
    failures = [r for r in records if isinstance(r, FailureRecord)]
    assert {(f.cell.approximator, f.cell.task) for f in failures} == {
        ("nans", "accuracy"), ("nans", "cost"), ("fit-fails", "accuracy"), ("fit-fails", "cost")}
    assert all("fit failed: RuntimeError: diverged" in f.reason
               for f in failures if f.cell.approximator == "fit-fails")
    assert any("non-finite" in f.reason for f in failures)
    assert all(f.traceback for f in failures)
    exact = [r for r in records if isinstance(r, MetricRecord)]
    assert {r.cell.task for r in exact} == {"accuracy", "cost"}


def test_resume_skips_stored_cells_and_force_recomputes(tmp_path: Path) -> None:
    cells = expand(suite(), approximators=[Exact, Offset, Mean], splits=SPLITS,
                   registry=get_registry())
    with Store(tmp_path / "r.sqlite") as store:
        first = run_suite(cells, store)
        assert (first.ran, first.skipped, first.exit_code) == (8, 0, 0)
        second = run_suite(cells, store)
        assert (second.ran, second.skipped) == (0, 8)
        assert count_attempts(store) == 8
        forced = run_suite(cells[:2], store, force=True)
        assert (forced.ran, forced.skipped) == (2, 0)
        assert count_attempts(store) == 10
        assert len({r.cell.key() for r in store.records()}) == 8


def test_a_fit_is_shared_by_the_tasks_of_one_seed(tmp_path: Path) -> None:
    cells = expand(suite(), approximators=[Exact, Mean], splits=SPLITS, registry=get_registry())
    with Store(tmp_path / "r.sqlite") as store:
        run_suite(cells, store)
    # Two seeds, two tasks each: two fits, each on the train split with the val split.
    assert Mean.fits == [(16, 8), (16, 8)]


def test_checkpoints_are_saved_then_reused(tmp_path: Path) -> None:
    checkpoints = tmp_path / "checkpoints"
    cells = expand(suite(), approximators=[Exact, Mean], splits=SPLITS, seeds=[0],
                   checkpoint_dir=checkpoints, registry=get_registry())
    with Store(tmp_path / "r.sqlite") as store:
        run_suite(cells, store)
        assert (checkpoints / "mean" / "seed-0" / "state.json").is_file()
        assert len(Mean.fits) == 1
        FIT_CACHE.clear()
        run_suite(cells, store, force=True)
        assert len(Mean.fits) == 1  # loaded, not refitted
        latest = [r for r in store.records() if isinstance(r, MetricRecord)
                  and r.cell.approximator == "mean"]
    names = {r.metric.name for r in latest if r.cell.task == "cost"}
    assert "fit_time_s" not in names and "latency_batch1_s" in names
    # The records say the model came from the checkpoint.
    assert {r.provenance.checkpoint for r in latest} == {str(checkpoints / "mean" / "seed-0")}
    accuracy = {r.metric.column: r.metric.value for r in latest if r.cell.task == "accuracy"}
    expected = np.abs(SPLITS["test"].zeta - SPLITS["train"].zeta.mean()).max()
    assert accuracy["test/max_abs"] == pytest.approx(expected, rel=1e-12)


def test_a_checkpoint_of_another_version_or_training_set_is_refused(tmp_path: Path) -> None:
    import json

    from lsbench.errors import InputError
    from lsbench.execution.fitting import check_checkpoint

    checkpoints = tmp_path / "checkpoints"
    folder = checkpoints / "mean" / "seed-0"
    cells = expand(suite(), approximators=[Exact, Mean], splits=SPLITS, seeds=[0],
                   tasks=["accuracy"], checkpoint_dir=checkpoints, registry=get_registry())
    mean = next(c for c in cells if c.info.approximator == "mean")
    Mean(**mean.options).fit(SPLITS["train"]).save(folder)
    (folder / "checkpoint.json").write_text(json.dumps({"version": "999"}))
    FIT_CACHE.clear()
    records = run_cell(mean)
    assert isinstance(records[0], FailureRecord)
    assert 'does not match the cell: version is "999"' in records[0].reason
    assert "\n" not in records[0].reason
    (folder / "checkpoint.json").unlink()
    FIT_CACHE.clear()
    loaded = Mean.load(folder)
    loaded.train_spec_hash = "another"  # type: ignore[attr-defined]
    with pytest.raises(InputError, match='train_spec_hash is "another"'):
        check_checkpoint(folder, loaded, mean, SPLITS["train"].content_hash)


def test_a_checkpoint_with_other_options_is_refused(tmp_path: Path) -> None:
    checkpoints = tmp_path / "checkpoints"
    Mean(epochs=99, seed=0).fit(SPLITS["train"]).save(checkpoints / "mean" / "seed-0")
    cells = expand(suite(), approximators=[Exact, Mean], splits=SPLITS, seeds=[0],
                   tasks=["accuracy"], checkpoint_dir=checkpoints, registry=get_registry())
    records = run_cell(cells[-1])
    assert isinstance(records[0], FailureRecord)
    assert "does not match the cell: options is" in records[0].reason


def test_cells_are_picklable_data() -> None:
    cells = expand(suite(), approximators=[Exact, Offset], splits=SPLITS, seeds=[0],
                   registry=get_registry())
    for cell in cells:
        clone = pickle.loads(pickle.dumps(cell))
        assert clone.key == cell.key and clone.options == cell.options
    direct = run_cell(cells[2])
    cloned = run_cell(pickle.loads(pickle.dumps(cells[2])))
    values = [(r.metric.column, r.metric.value) for r in direct if isinstance(r, MetricRecord)]
    assert values == [(r.metric.column, r.metric.value) for r in cloned
                      if isinstance(r, MetricRecord)]


class ReversedExecutor:
    """Finishes cells in reverse order, as a pool may: the store must not care."""

    def map(self, fn: Any, cells: Any) -> Any:
        for cell in reversed(list(cells)):
            yield cell, fn(cell)


def test_any_executor_order_stores_the_same_results(tmp_path: Path) -> None:
    cells = expand(suite(), approximators=[Exact, Offset], splits=SPLITS, registry=get_registry())
    with Store(tmp_path / "a.sqlite") as a, Store(tmp_path / "b.sqlite") as b:
        run_suite(cells, a)
        summary = run_suite(cells, b, executor=ReversedExecutor())
        assert summary.ran == len(cells) and summary.exit_code == 0

        def accuracy(store: Store) -> dict[tuple[str, int, str], float]:
            return {(r.cell.approximator, r.cell.seed, r.metric.column): r.metric.value
                    for r in store.records(task="accuracy") if isinstance(r, MetricRecord)}

        assert accuracy(a) == accuracy(b) and len(accuracy(a)) == 2 * 1 * 13
        assert a.completed_keys() == b.completed_keys()


def test_progress_callback_sees_every_cell(tmp_path: Path) -> None:
    cells = expand(suite(), approximators=[Exact], splits=SPLITS, registry=get_registry())
    seen: list[str] = []
    with Store(tmp_path / "r.sqlite") as store:
        run_suite(cells, store, on_done=lambda cell, status: seen.append(status))
        run_suite(cells, store, on_done=lambda cell, status: seen.append(status))
    assert seen == ["ok"] * 2 + ["skipped"] * 2


def test_a_seed_chosen_adds_no_numeric_cell_the_suite_lacks() -> None:
    # Numeric rows run once, at the suite's first seed (0 here): choosing seed 1 runs the
    # learned row there, the reference at seed 0 only, and the other numeric row not at all.
    s = suite(approximators=[{"name": "exact"}, {"name": "offset", "options": {"offset": 1e-6}},
                             {"name": "mean"}], tasks=[{"name": "accuracy"}])
    seeds = {(c.info.approximator, c.seed)
             for c in expand(s, approximators=[Exact, Offset, Mean], splits=SPLITS,
                             seeds=[1], registry=get_registry())}
    assert seeds == {("exact", 0), ("mean", 1)}
    every = {(c.info.approximator, c.seed)
             for c in expand(s, approximators=[Exact, Offset, Mean], splits=SPLITS,
                             registry=get_registry())}
    assert every == {("exact", 0), ("offset", 0), ("mean", 0), ("mean", 1)}
