"""`lsbench run`: failures and exit codes, worker processes and Dask against an in-process run."""

from __future__ import annotations

import json
from collections.abc import Iterator
from pathlib import Path

import pytest
from runnerkit import (
    N,
    exact_and_broken_plugin,
)
from storeutil import count_attempts

from lsbench.cli import main
from lsbench.storage.store import Store

# -- the command line ----------------------------------------------------------------------

PLUGIN = exact_and_broken_plugin("tiny")


@pytest.fixture(scope="module")
def data_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """One dataset cache for the module: Dask workers, started once, must read it too."""
    return tmp_path_factory.mktemp("data")


@pytest.fixture
def cli_env(tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
            data_dir: Path) -> dict[str, Path]:
    monkeypatch.setenv("LSBENCH_PLUGINS", "")  # only the local plugin file loads
    monkeypatch.setenv("LSBENCH_DATA", str(data_dir))
    plugin = tmp_path / "tiny.py"
    plugin.write_text(PLUGIN)
    definition = {
        "name": "tiny", "reference": "tiny-exact",
        "dataset": {"n": N, "splits": {"test": {"size": 12}}, "train_split": None,
                    "val_split": None},
        "approximators": [{"name": "tiny-exact"}, {"name": "tiny-broken"}],
        "tasks": [{"name": "accuracy"}, {"name": "cost", "options": {"repeats": 2,
                                                                     "throughput_batch": 20}}],
    }
    path = tmp_path / "tiny.json"
    path.write_text(json.dumps(definition))
    return {"plugin": plugin, "suite": path, "store": tmp_path / "r.sqlite"}


def test_cli_run_stores_failures_and_exits_nonzero(cli_env: dict[str, Path],
                                                   capsys: pytest.CaptureFixture[str]) -> None:
    args = ["run", "--suite", str(cli_env["suite"]), "--plugin", str(cli_env["plugin"]),
            "--store", str(cli_env["store"]), "--no-progress", "--in-process"]
    assert main(args) == 1
    out, err = capsys.readouterr()
    assert "ZeroDivisionError: no luck" in err and "4 cells" in out
    assert main([*args, "--approximator", "tiny-exact"]) == 0  # stored: skipped
    assert "already stored" in capsys.readouterr().out
    with Store(cli_env["store"]) as store:
        assert count_attempts(store) == 4


def test_cli_run_rejects_bad_input_with_exit_2(cli_env: dict[str, Path],
                                               capsys: pytest.CaptureFixture[str]) -> None:
    base = ["run", "--plugin", str(cli_env["plugin"]), "--store", str(cli_env["store"])]
    assert main([*base, "--suite", "no-such-suite"]) == 2
    assert "no suite 'no-such-suite'" in capsys.readouterr().err
    assert main([*base, "--suite", str(cli_env["suite"]), "--approximator", "nope"]) == 2
    assert "unknown approximator 'nope'" in capsys.readouterr().err
    assert main([*base, "--suite", str(cli_env["suite"]), "--workers", "0"]) == 2
    assert not cli_env["store"].exists()


def store_contents(path: Path) -> list[tuple[str, ...]]:
    """A store's records without their timing: keys, statuses, metrics and reasons."""
    with Store(path) as store:
        return sorted(
            (r.cell.key(), r.status, getattr(r, "metric", None) and r.metric.name,
             repr(getattr(r, "metric", None) and r.metric.value),
             getattr(r, "reason", ""))
            for r in store.records())


def _in_process_baseline(cli_env: dict[str, Path], base: list[str]) -> list[tuple[str, ...]]:
    """What a truly in-process run (no worker, no isolation) stores for ``base``."""
    assert main([*base, "--store", str(cli_env["store"]), "--in-process"]) == 1
    return store_contents(cli_env["store"])


@pytest.fixture(scope="module")
def dask_scheduler(data_dir: Path) -> Iterator[str]:
    """One real LocalCluster on loopback (a scheduler, two worker processes) per module.

    Its workers inherit the environment now, before any test's own: so it names the
    module's dataset cache and plugin selection itself.
    """
    from distributed import LocalCluster

    with pytest.MonkeyPatch.context() as patch:
        patch.setenv("LSBENCH_DATA", str(data_dir))
        patch.setenv("LSBENCH_PLUGINS", "")
        cluster = LocalCluster(n_workers=2, threads_per_worker=1, processes=True, host="127.0.0.1",
                      dashboard_address=":0")
    with cluster:
        yield cluster.scheduler_address


def _accuracy_args(cli_env: dict[str, Path]) -> list[str]:
    return ["run", "--suite", str(cli_env["suite"]), "--plugin", str(cli_env["plugin"]),
            "--no-progress", "--task", "accuracy"]


def test_cli_run_with_worker_processes_stores_what_in_process_stores(
        cli_env: dict[str, Path], tmp_path: Path) -> None:
    base = _accuracy_args(cli_env)
    pooled = tmp_path / "pooled.sqlite"
    assert main([*base, "--store", str(pooled), "--workers", "2"]) == 1
    assert store_contents(pooled) == _in_process_baseline(cli_env, base)


@pytest.mark.slow  # whole runs in worker processes: `make test-slow`, in CI
def test_cli_run_on_its_own_dask_local_cluster_stores_what_in_process_stores(
        cli_env: dict[str, Path], tmp_path: Path) -> None:
    # Without --scheduler, lsbench starts (and closes) a LocalCluster of its own.
    base = _accuracy_args(cli_env)
    on_dask = tmp_path / "dask.sqlite"
    assert main([*base, "--store", str(on_dask), "--executor", "dask", "--workers", "2"]) == 1
    assert store_contents(on_dask) == _in_process_baseline(cli_env, base)


def test_cli_run_on_an_existing_dask_scheduler_stores_what_in_process_stores(
        cli_env: dict[str, Path], tmp_path: Path, dask_scheduler: str) -> None:
    base = _accuracy_args(cli_env)
    on_dask = tmp_path / "s.sqlite"
    assert main([*base, "--store", str(on_dask), "--executor", "dask",
                 "--scheduler", dask_scheduler]) == 1
    assert store_contents(on_dask) == _in_process_baseline(cli_env, base)


def test_cli_run_rejects_a_scheduler_without_dask(cli_env: dict[str, Path],
                                                  capsys: pytest.CaptureFixture[str]) -> None:
    args = [*_accuracy_args(cli_env), "--store", str(cli_env["store"]),
            "--scheduler", "tcp://127.0.0.1:1"]
    assert main(args) == 2
    assert "--scheduler needs --executor dask" in capsys.readouterr().err


def test_cli_run_refuses_a_cell_timeout_on_a_live_dask_scheduler(
        cli_env: dict[str, Path], dask_scheduler: str,
        capsys: pytest.CaptureFixture[str]) -> None:
    # A reachable scheduler, so the refusal cannot come from a connection failure.
    args = [*_accuracy_args(cli_env), "--store", str(cli_env["store"]), "--executor", "dask",
            "--scheduler", dask_scheduler, "--cell-timeout", "5"]
    assert main(args) == 2
    assert "--cell-timeout is for the local executor" in capsys.readouterr().err
    assert not cli_env["store"].exists()
