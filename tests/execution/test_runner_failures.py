"""Workers die with their runner, runs share cells, lost clusters and corrupt checkpoints."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import textwrap
import threading
import time
from pathlib import Path
from typing import Any

import pytest
from runnerkit import SPLITS, Exact, Mean, suite

from lsbench.cli import main
from lsbench.execution.cells import run_cell
from lsbench.execution.fitting import FIT_CACHE
from lsbench.execution.plan import Cell, expand
from lsbench.execution.runner import InfrastructureError, run_suite
from lsbench.plugins import get_registry
from lsbench.storage.records import FailureRecord
from lsbench.storage.store import Holder, Store

SLOW_PLUGIN = textwrap.dedent('''
    import os, time
    from pathlib import Path
    import numpy as np
    from lsbench.approximator import Approximator
    from lsbench.hookspecs import hookimpl
    from lsbench.operators import lotka_sharpe

    class Exact(Approximator):
        name = "slow-exact"
        def predict(self, k, mu, a):
            return lotka_sharpe(k, mu, a)

    class SlowFit(Approximator):
        name = "slow-fit"
        kind = "learned"
        value = None
        def fit(self, train, *, val=None, **kwargs):
            marker = os.environ.get("SLOW_FIT_MARKER")
            if marker:  # announce the fit, then take far longer than the test waits
                Path(marker, str(os.getpid())).write_text("fitting")
                time.sleep(120)
            self.value = float(np.mean(train.zeta))
            return self
        @property
        def is_fitted(self):
            return self.value is not None
        def predict(self, k, mu, a):
            return np.full(np.shape(k)[0], self.value)

    @hookimpl
    def register_approximators(register):
        register(Exact)
        register(SlowFit)
''')


@pytest.fixture
def slow_env(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> dict[str, Path]:
    monkeypatch.setenv("LSBENCH_PLUGINS", "")
    monkeypatch.setenv("LSBENCH_DATA", str(tmp_path / "data"))
    plugin = tmp_path / "slow.py"
    plugin.write_text(SLOW_PLUGIN)
    definition = {
        "name": "slow", "reference": "slow-exact",
        "dataset": {"n": 41, "splits": {"train": {"size": 8}, "test": {"size": 8}},
                    "val_split": None},
        "approximators": [{"name": "slow-exact"}, {"name": "slow-fit"}],
        "tasks": [{"name": "accuracy"}], "seeds": [0, 1],
    }
    path = tmp_path / "slow.json"
    path.write_text(json.dumps(definition))
    return {"plugin": plugin, "suite": path, "store": tmp_path / "r.sqlite", "tmp": tmp_path}


def _children(pid: int) -> set[int]:
    found = set()
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit():
            try:
                stat = (entry / "stat").read_text()
            except OSError:
                continue
            if int(stat.rsplit(")", 1)[1].split()[1]) == pid:
                found.add(int(entry.name))
    return found


def _alive(pid: int) -> bool:
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except OSError:
        return False
    return state != "Z"


@pytest.mark.slow  # a whole subprocess run: `make test-slow`, in CI
@pytest.mark.skipif(not Path("/proc").is_dir(), reason="reads /proc")
@pytest.mark.parametrize("how", [signal.SIGKILL, signal.SIGTERM])
def test_workers_die_with_a_runner_killed_during_a_fit(slow_env: dict[str, Path],
                                                       how: signal.Signals) -> None:
    markers = slow_env["tmp"] / "markers"
    markers.mkdir()
    args = [sys.executable, "-m", "lsbench.cli", "run", "--suite", str(slow_env["suite"]),
            "--plugin", str(slow_env["plugin"]), "--store", str(slow_env["store"]),
            "--no-progress", "--workers", "2"]
    env = {**os.environ, "SLOW_FIT_MARKER": str(markers)}
    runner = subprocess.Popen(args, env=env, stdout=subprocess.DEVNULL,
                              stderr=subprocess.DEVNULL)
    deadline = time.monotonic() + 90
    while not list(markers.iterdir()) and time.monotonic() < deadline:
        time.sleep(0.1)
    fitting = {int(p.name) for p in markers.iterdir()}
    assert fitting, "no worker started the fit"
    workers = _children(runner.pid)
    assert fitting <= workers
    runner.send_signal(how)
    runner.wait()
    time.sleep(2.0)
    survivors = [pid for pid in workers if _alive(pid)]
    assert survivors == [], f"workers {survivors} outlived the runner"
    # The rerun (fast fits) completes every cell: the dead runner's leases lapse.
    assert main(args[3:]) == 0
    with Store(slow_env["store"]) as store:
        assert len(store.completed_keys()) == 3  # numeric: one seed; learned: two


@pytest.mark.slow  # a whole subprocess run: `make test-slow`, in CI
def test_two_runners_on_one_store_split_the_cells(tmp_path: Path) -> None:
    cells = expand(suite(), approximators=[Exact, Mean], splits=SPLITS, tasks=["accuracy"],
                   registry=get_registry())
    path = tmp_path / "r.sqlite"
    Store(path).close()
    rival = Holder(tag="rival")
    with Store(path) as store:
        # Another run holds the leases of the first group (live: its process is us), and
        # stores them while this run waits for them.
        first = [c for c in cells if c.info.approximator == cells[0].info.approximator
                 and c.seed == cells[0].seed]
        assert store.claim([c.key for c in first], rival) == [c.key for c in first]

        def rival_stores(message: str) -> None:
            with Store(path) as other:
                for cell in first:
                    other.write_cell(run_cell(cell))

        summary = run_suite(cells, store, on_wait=rival_stores)
        assert summary.elsewhere == len(first) and summary.ran == len(cells) - len(first)
        assert summary.exit_code == 0
        assert {c.key for c in cells} <= store.completed_keys()
        again = run_suite(cells, store)
    assert again.ran == 0 and again.skipped == len(cells)


@pytest.mark.slow  # a whole subprocess run: `make test-slow`, in CI
def test_concurrent_runs_compute_each_cell_once(tmp_path: Path) -> None:
    cells = expand(suite(), approximators=[Exact, Mean], splits=SPLITS, tasks=["accuracy"],
                   registry=get_registry())
    path = tmp_path / "r.sqlite"
    Store(path).close()
    summaries: list[Any] = []

    def run() -> None:
        with Store(path) as store:
            summaries.append(run_suite(cells, store))

    threads = [threading.Thread(target=run) for _ in range(2)]
    for thread in threads:
        thread.start()
    for thread in threads:
        thread.join()
    with Store(path) as store:
        assert store.count_cells() == len(cells)  # nothing computed twice
    assert sum(s.ran for s in summaries) == len(cells)


def test_a_dead_holders_lease_is_taken_over(tmp_path: Path) -> None:
    dead = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"],
                          capture_output=True, text=True, check=True)
    holder = Holder(pid=int(dead.stdout))
    with Store(tmp_path / "r.sqlite") as store:
        assert store.claim(["k"], holder) == ["k"]
        assert store.claim(["k"], Holder()) == ["k"]  # its process is gone
        assert store.claim(["k"], Holder(tag="late")) == []  # ours is live


def test_a_lost_dask_scheduler_is_not_stored_as_failed_cells(tmp_path: Path) -> None:
    from distributed import LocalCluster

    from lsbench.execution.dask import DaskExecutor

    cells: list[Cell] = expand(suite(), approximators=[Exact, Mean], splits=SPLITS,
                               registry=get_registry())
    cluster = LocalCluster(n_workers=1, threads_per_worker=1, processes=False,
                           dashboard_address=":0")
    executor = DaskExecutor(cluster.scheduler_address, workers=1)
    results = executor.map(run_cell, cells)
    first = next(results)
    cluster.close()
    with pytest.raises(InfrastructureError, match="lost the Dask scheduler"):
        for _ in results:
            pass
    assert not isinstance(first[1][0], FailureRecord)


@pytest.mark.slow  # a whole subprocess run: `make test-slow`, in CI
def test_cli_run_exits_3_naming_the_lost_scheduler(tmp_path: Path,
                                                   monkeypatch: pytest.MonkeyPatch,
                                                   capsys: pytest.CaptureFixture[str]) -> None:
    from lsbench.execution import dask as dask_module

    def lost(self: Any, *args: Any, **kwargs: Any) -> Any:
        raise InfrastructureError("lost the Dask scheduler tcp://127.0.0.1:1 (test)")
        yield  # pragma: no cover

    monkeypatch.setattr(dask_module.DaskExecutor, "map", lost)
    monkeypatch.setenv("LSBENCH_DATA", str(tmp_path / "data"))
    store = tmp_path / "r.sqlite"
    assert main(["run", "--suite", "quick", "--approximator", "newton", "--task", "accuracy",
                 "--store", str(store), "--executor", "dask", "--no-progress"]) == 3
    assert "lost the Dask scheduler" in capsys.readouterr().err
    with Store(store) as s:
        assert s.count_cells() == 0


def test_the_scheduler_address_is_checked(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["run", "--suite", "quick", "--executor", "dask", "--scheduler", "notaurl",
                 "--store", "/nonexistent/r.sqlite"]) == 2
    err = capsys.readouterr().err
    assert "--scheduler" in err or "scheduler" in err
    assert "Traceback" not in err


def test_huge_seeds_are_refused_before_any_work(capsys: pytest.CaptureFixture[str],
                                                tmp_path: Path) -> None:
    assert main(["run", "--suite", "quick", "--seed", str(2**70), "--store",
                 str(tmp_path / "r.sqlite")]) == 2
    assert "a seed is between 0 and" in capsys.readouterr().err


# -- checkpoints ----------------------------------------------------------------------------

def _mean_cells(checkpoints: Path) -> list[Cell]:
    return expand(suite(), approximators=[Exact, Mean], splits=SPLITS, seeds=[0],
                  tasks=["accuracy"], checkpoint_dir=checkpoints, registry=get_registry())


def test_a_corrupt_checkpoint_the_runner_wrote_is_refitted(tmp_path: Path) -> None:
    checkpoints = tmp_path / "checkpoints"
    cells = _mean_cells(checkpoints)
    with Store(tmp_path / "r.sqlite") as store:
        assert run_suite(cells, store).exit_code == 0
        (checkpoints / "mean" / "seed-0" / "state.json").write_text("{trunc")
        FIT_CACHE.clear()
        Mean.fits.clear()
        assert run_suite(cells, store, force=True).exit_code == 0
    assert len(Mean.fits) == 1  # refitted
    assert json.loads((checkpoints / "mean" / "seed-0" / "state.json").read_text())


def test_a_corrupt_checkpoint_from_elsewhere_is_one_line_with_the_remedy(
        tmp_path: Path) -> None:
    checkpoints = tmp_path / "checkpoints"
    folder = checkpoints / "mean" / "seed-0"
    folder.mkdir(parents=True)
    (folder / "state.json").write_text("{trunc")
    records = run_cell(_mean_cells(checkpoints)[-1])
    assert isinstance(records[0], FailureRecord)
    reason = records[0].reason
    assert str(folder) in reason and "delete that folder to refit" in reason
    assert "\n" not in reason


def test_checkpoint_writes_are_atomic(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    torch = pytest.importorskip("torch")
    from pydantic import BaseModel

    from lsbench.learned import checkpoints as ck

    class Options(BaseModel):
        width: int = 3

    target = tmp_path / "ck"
    ck.save_checkpoint(target, name="net", version="1", options=Options(),
                       tensors={"w": torch.ones(3)}, train_hash="h", train_spec_hash="s")
    before = ck.load_checkpoint(target, name="net")

    def fail(*args: Any, **kwargs: Any) -> None:
        raise OSError("disk full")

    monkeypatch.setattr(torch, "save", fail)
    with pytest.raises(OSError, match="disk full"):
        ck.save_checkpoint(target, name="net", version="2", options=Options(width=4),
                           tensors={"w": torch.zeros(3)}, train_hash="h",
                           train_spec_hash="s")
    after = ck.load_checkpoint(target, name="net")  # the old checkpoint, whole
    assert after.version == before.version == "1"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["ck"]  # no staging left behind
