"""Isolation: a hostile plugin fails its own cells, with the reason; the rest complete."""

from __future__ import annotations

import json
import os
import textwrap
from pathlib import Path
from typing import Any

import pytest
from storeutil import count_attempts

from lsbench.cli import main
from lsbench.errors import InputError
from lsbench.execution.isolation import Lost, run_isolated
from lsbench.execution.runner import ProcessExecutor
from lsbench.storage.records import FailureRecord, MetricRecord
from lsbench.storage.store import Store

N = 41
TIMEOUT = 3.0

HOSTILE = textwrap.dedent('''
    import ctypes
    import os
    import time
    from pathlib import Path

    import numpy as np
    from lsbench.approximator import Approximator
    from lsbench.hookspecs import hookimpl
    from lsbench.operators import lotka_sharpe

    STATE = Path({state!r})

    class Exact(Approximator):
        name = "good"
        def predict(self, k, mu, a):
            return lotka_sharpe(k, mu, a)

    class Raises(Approximator):
        name = "raises"
        def predict(self, k, mu, a):
            raise ZeroDivisionError("no luck")

    class NaN(Approximator):
        name = "nan"
        def predict(self, k, mu, a):
            return np.full(np.shape(k)[0], np.nan)

    class Inf(Approximator):
        name = "inf"
        def predict(self, k, mu, a):
            return np.full(np.shape(k)[0], np.inf)

    class Shape(Approximator):
        name = "shape"
        def predict(self, k, mu, a):
            return np.zeros((np.shape(k)[0], 2))

    class Dtype(Approximator):
        name = "dtype"
        def predict(self, k, mu, a):
            return lotka_sharpe(k, mu, a).astype(np.float32)

    class Hangs(Approximator):
        name = "hangs"
        def predict(self, k, mu, a):
            time.sleep(600)

    class Exits(Approximator):
        name = "exits"
        def predict(self, k, mu, a):
            os._exit(7)

    class Segfaults(Approximator):
        name = "segfaults"
        def predict(self, k, mu, a):
            ctypes.string_at(0)

    class CrashOnce(Approximator):
        """Learned: logs each fit; its first predict ever kills its process."""
        name = "crash-once"
        kind = "learned"
        fitted = False
        def fit(self, train, *, val=None, **kw):
            with open(STATE / "fits", "a") as log:
                log.write("fit\\n")
            self.fitted = True
            return self
        @property
        def is_fitted(self):
            return self.fitted
        def predict(self, k, mu, a):
            marker = STATE / "crashed"
            if not marker.exists():
                marker.touch()
                os._exit(3)
            return lotka_sharpe(k, mu, a)

    @hookimpl
    def register_approximators(register):
        for cls in (Exact, Raises, NaN, Inf, Shape, Dtype, Hangs, Exits, Segfaults, CrashOnce):
            register(cls)
''')

EXPECTED_REASONS = {
    "raises": "ZeroDivisionError: no luck",
    "nan": "non-finite values, e.g. nan",
    "inf": "non-finite values, e.g. inf",
    "shape": "returned shape (12, 2), expected (12,)",
    "dtype": "returned dtype float32, expected float64",
    "hangs": f"timed out: ran past the time limit of {TIMEOUT:g} s",
    "exits": "the worker process exited with code 7 while running this cell",
    "segfaults": "the worker process was killed by signal SIGSEGV while running this cell",
}


@pytest.fixture
def hostile(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> dict[str, Path]:
    monkeypatch.setenv("LSBENCH_PLUGINS", "")  # only the local plugin file loads
    monkeypatch.setenv("LSBENCH_DATA", str(tmp_path / "data"))
    state = tmp_path / "state"
    state.mkdir()
    plugin = tmp_path / "hostile.py"
    plugin.write_text(HOSTILE.format(state=str(state)))
    return {"plugin": plugin, "state": state, "store": tmp_path / "r.sqlite",
            "tmp": tmp_path}


def write_suite(folder: Path, approximators: list[str], tasks: list[dict[str, object]],
                train: bool = False) -> Path:
    splits: dict[str, object] = {"test": {"size": 12}}
    if train:
        splits["train"] = {"size": 8}
    definition = {
        "name": "hostile", "reference": "good",
        "dataset": {"n": N, "splits": splits, "train_split": "train" if train else None,
                    "val_split": None},
        "approximators": [{"name": name} for name in approximators],
        "tasks": tasks,
    }
    path = folder / "suite.json"
    path.write_text(json.dumps(definition))
    return path


def stored(path: Path) -> dict[tuple[str, str], list[MetricRecord | FailureRecord]]:
    out: dict[tuple[str, str], list[MetricRecord | FailureRecord]] = {}
    with Store(path) as store:
        for record in store.records():
            out.setdefault((record.cell.approximator, record.cell.task), []).append(record)
    return out


# One worker meets every kind of fault; three workers meet one of each family (a hang,
# a crash, an exception) at once, which is what concurrency adds.
@pytest.mark.parametrize(("workers", "faults"), [
    (1, tuple(EXPECTED_REASONS)), (3, ("hangs", "segfaults", "raises"))])
@pytest.mark.slow  # whole runs in worker processes: `make test-slow`, in CI
def test_each_hostile_plugin_fails_only_its_own_cell(
        hostile: dict[str, Path], workers: int, faults: tuple[str, ...],
        capsys: pytest.CaptureFixture[str]) -> None:
    names = ["good", *faults]
    suite = write_suite(hostile["tmp"], names, [{"name": "accuracy"}])
    code = main(["run", "--suite", str(suite), "--plugin", str(hostile["plugin"]),
                 "--store", str(hostile["store"]), "--no-progress",
                 "--workers", str(workers), "--cell-timeout", str(TIMEOUT)])
    assert code == 1
    err = capsys.readouterr().err
    records = stored(hostile["store"])
    assert set(records) == {(name, "accuracy") for name in names}
    assert all(isinstance(r, MetricRecord) for r in records[("good", "accuracy")])
    for name in faults:
        reason = EXPECTED_REASONS[name]
        (failure,) = records[(name, "accuracy")]
        assert isinstance(failure, FailureRecord), name
        assert reason in failure.reason, (name, failure.reason)
        assert f"failed: {name} · accuracy · seed 0" in err
    (hung,) = records[("hangs", "accuracy")]
    assert isinstance(hung, FailureRecord)
    # A lower bound, and an upper one 10 s above it: generous for a loaded 2-core machine,
    # and still far below a hang that the timeout failed to stop.
    assert TIMEOUT <= hung.provenance.wall_time_s < TIMEOUT + 10
    assert hung.error_type == "TimeoutError"


@pytest.mark.slow  # whole runs in worker processes: `make test-slow`, in CI
def test_a_crash_fails_the_cell_in_flight_and_the_rest_of_its_group_runs_again(
        hostile: dict[str, Path]) -> None:
    suite = write_suite(hostile["tmp"], ["good", "crash-once"],
                        [{"name": "accuracy"},
                         {"name": "cost", "options": {"repeats": 1, "warmup": 0,
                                                      "throughput_batch": 4}}],
                        train=True)
    code = main(["run", "--suite", str(suite), "--plugin", str(hostile["plugin"]),
                 "--store", str(hostile["store"]), "--no-progress", "--cell-timeout", "60"])
    assert code == 1
    records = stored(hostile["store"])
    (failure,) = records[("crash-once", "accuracy")]
    assert isinstance(failure, FailureRecord) and failure.error_type == "WorkerCrash"
    assert "exited with code 3" in failure.reason
    assert all(isinstance(r, MetricRecord) for r in records[("crash-once", "cost")])
    # The child that crashed had fitted; the fresh one for the cost cell fitted again.
    assert (hostile["state"] / "fits").read_text().splitlines() == ["fit", "fit"]
    # The failed cell is retried on the next run and now succeeds; nothing else reruns.
    assert main(["run", "--suite", str(suite), "--plugin", str(hostile["plugin"]),
                 "--store", str(hostile["store"]), "--no-progress", "--workers", "2"]) == 0
    with Store(hostile["store"]) as store:
        assert count_attempts(store) == 5


def _square(x: int) -> int:
    return x * x


def _pid_and_square(x: int) -> tuple[int, int]:
    return os.getpid(), x * x


def test_run_isolated_keeps_groups_in_order() -> None:
    groups = [[1, 2, 3], [4], [5, 6]]
    results = list(run_isolated(_square, groups, workers=2))
    assert sorted(results) == [(x, x * x) for x in range(1, 7)]
    # Within one group, items finish in order.
    order = [x for x, _ in results]
    for group in groups:
        positions = [order.index(x) for x in group]
        assert positions == sorted(positions)


def test_one_child_serves_group_after_group() -> None:
    results: dict[int, tuple[int, int]] = {}
    for x, result in run_isolated(_pid_and_square, [[1, 2], [3], [4]], workers=1):
        assert not isinstance(result, Lost)
        results[x] = result
    assert {x: square for x, (_, square) in results.items()} == {1: 1, 2: 4, 3: 9, 4: 16}
    pids = {pid for pid, _ in results.values()}
    assert len(pids) == 1 and os.getpid() not in pids


def test_an_unpicklable_group_is_lost_with_the_reason() -> None:
    groups: list[list[Any]] = [[lambda: 1], [2]]
    results = list(run_isolated(_square, groups, workers=1))
    lost = [r for _, r in results if isinstance(r, Lost)]
    assert [r for _, r in results if not isinstance(r, Lost)] == [4]
    assert len(lost) == 1 and lost[0].cause == "unpicklable"
    assert "cannot be sent to a worker process" in lost[0].reason


@pytest.mark.parametrize("timeout", [0.0, -1.0, float("nan"), float("inf"), 1e-6, 1e300])
def test_bad_timeouts_are_refused(timeout: float) -> None:
    with pytest.raises(InputError, match="positive number of seconds"):
        ProcessExecutor(1, cell_timeout=timeout)
    with pytest.raises(InputError, match="positive number of seconds"):
        list(run_isolated(_square, [[1]], timeout=timeout))


def test_cli_refuses_a_bad_cell_timeout(hostile: dict[str, Path],
                                        capsys: pytest.CaptureFixture[str]) -> None:
    suite = write_suite(hostile["tmp"], ["good"], [{"name": "accuracy"}])
    assert main(["run", "--suite", str(suite), "--plugin", str(hostile["plugin"]),
                 "--store", str(hostile["store"]), "--cell-timeout", "0"]) == 2
    err = capsys.readouterr().err
    assert ("--cell-timeout must be a positive number of seconds from 0.1 to 2592000 (30 "
            "days; leave it out for no limit), got 0.0") in err
    assert len(err.strip().splitlines()) == 1
    assert not hostile["store"].exists()
