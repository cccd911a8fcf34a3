"""Limits bind plugin code: a split builder that ignores SIGALRM is stopped, a plugin's
daemon dies with its worker, what a plugin prints stays out of the command's output, and
``--cell-memory`` fails the cell that allocates past it, saying so."""

from __future__ import annotations

import json
import os
import textwrap
import time
from collections.abc import Iterator
from pathlib import Path

import pytest

from lsbench.cli import main
from lsbench.execution.isolation import Lost, run_isolated
from lsbench.plugins import clear_registry_cache
from lsbench.storage.records import FailureRecord, MetricRecord
from lsbench.storage.store import Store

N = 41

PLUGIN = textwrap.dedent('''
    import os
    import signal
    import sys
    import time
    from pathlib import Path

    import numpy as np
    from lsbench.approximator import Approximator
    from lsbench.components import SplitInfo
    from lsbench.data.datasets import BUILTIN_SPLITS
    from lsbench.hookspecs import hookimpl
    from lsbench.operators import lotka_sharpe

    STATE = Path({state!r})

    def daemon():
        """Double-fork a setsid daemon that records its pid and sleeps."""
        pid = os.fork()
        if pid == 0:
            os.setsid()
            if os.fork() == 0:
                (STATE / f"daemon-{{os.getpid()}}").touch()
                time.sleep(300)
            os._exit(0)
        os.waitpid(pid, 0)
        while not list(STATE.glob("daemon-*")):
            time.sleep(0.01)

    def stubborn(spec):
        """Ignores SIGALRM and swallows whatever interrupts it, for a minute."""
        signal.signal(signal.SIGALRM, signal.SIG_IGN)
        end = time.monotonic() + 60
        while time.monotonic() < end:
            try:
                time.sleep(0.05)
            except BaseException:
                pass
        return BUILTIN_SPLITS["test"].build(spec)

    class Exact(Approximator):
        name = "exact"
        def predict(self, k, mu, a):
            return lotka_sharpe(k, mu, a)

    class Daemon(Approximator):
        name = "daemon"
        def predict(self, k, mu, a):
            daemon()
            return lotka_sharpe(k, mu, a)

    class DaemonHangs(Approximator):
        name = "daemon-hangs"
        def predict(self, k, mu, a):
            daemon()
            time.sleep(300)

    class Loud(Approximator):
        name = "loud"
        def predict(self, k, mu, a):
            print("print from predict")
            os.write(1, b"fd 1 from predict\\n")
            os.write(2, b"fd 2 from predict\\n")
            return lotka_sharpe(k, mu, a)

    class Flood(Approximator):
        name = "flood"
        def predict(self, k, mu, a):
            chunk = b"x" * (1 << 20)
            for _ in range(64):
                os.write(1, chunk)
            print("the last words")
            raise RuntimeError("failed after printing 64 MiB")

    class Hog(Approximator):
        name = "hog"
        def predict(self, k, mu, a):
            hoard = np.ones(4 << 30, dtype=np.uint8)
            return lotka_sharpe(k, mu, a) + hoard[0] - 1

    @hookimpl
    def register_approximators(register):
        for cls in (Exact, Daemon, DaemonHangs, Loud, Flood, Hog):
            register(cls)

    def copy(spec):
        print("building a copy of the test split")
        return BUILTIN_SPLITS["test"].build(spec)

    @hookimpl
    def register_splits(register):
        register(SplitInfo(8, stubborn), "stubborn")
        register(SplitInfo(8, copy, options={{"of": "test"}}), "copy")
''')


@pytest.fixture
def env(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Iterator[dict[str, Path]]:
    monkeypatch.setenv("LSBENCH_PLUGINS", "")  # only the local plugin file loads
    monkeypatch.setenv("LSBENCH_DATA", str(tmp_path / "data"))
    state = tmp_path / "state"
    state.mkdir()
    plugin = tmp_path / "limits.py"
    plugin.write_text(PLUGIN.format(state=str(state)))
    clear_registry_cache()
    yield {"plugin": plugin, "state": state, "store": tmp_path / "r.sqlite", "tmp": tmp_path}
    clear_registry_cache()
    for marker in state.glob("daemon-*"):  # the old code's daemons: not left behind
        pid = int(marker.name.split("-")[1])
        if _running(pid):
            os.kill(pid, 9)


def _running(pid: int) -> bool:
    """Whether process ``pid`` exists and is no zombie (one waiting to be reaped is dead)."""
    try:
        stat = Path(f"/proc/{pid}/stat").read_bytes()
    except FileNotFoundError:
        return False
    return stat.rpartition(b")")[2].split()[0] != b"Z"


def _wait_dead(pids: list[int], seconds: float = 5.0) -> list[int]:
    """The pids still running after up to ``seconds`` (init reaps the killed ones)."""
    end = time.monotonic() + seconds
    while (alive := [p for p in pids if _running(p)]) and time.monotonic() < end:
        time.sleep(0.05)
    return alive


def _suite(env: dict[str, Path], approximators: list[str], split: str = "test") -> Path:
    definition = {
        "name": "limits", "reference": "exact",
        "dataset": {"n": N, "splits": {"test": {"split": split, "size": 12}},
                    "train_split": None, "val_split": None},
        "approximators": [{"name": name} for name in approximators],
        "tasks": [{"name": "accuracy"}],
    }
    path = env["tmp"] / "suite.json"
    path.write_text(json.dumps(definition))
    return path


def _run(env: dict[str, Path], approximators: list[str], *flags: str,
         split: str = "test") -> int:
    return main(["run", "--suite", str(_suite(env, approximators, split)), "--plugin",
                 str(env["plugin"]), "--store", str(env["store"]), "--no-progress", *flags])


def _records(env: dict[str, Path]) -> dict[str, list[MetricRecord | FailureRecord]]:
    out: dict[str, list[MetricRecord | FailureRecord]] = {}
    with Store(env["store"]) as store:
        for record in store.records():
            out.setdefault(record.cell.approximator, []).append(record)
    return out


def _daemons(env: dict[str, Path]) -> list[int]:
    return [int(m.name.split("-")[1]) for m in env["state"].glob("daemon-*")]


# -- a split builder that ignores SIGALRM ----------------------------------------------


@pytest.mark.slow  # a whole run in worker processes: `make test-slow`
def test_a_split_builder_that_ignores_the_alarm_is_stopped_at_the_cell_timeout(
        env: dict[str, Path], capsys: pytest.CaptureFixture[str]) -> None:
    start = time.monotonic()
    code = _run(env, ["exact"], "--cell-timeout", "1", split="stubborn")
    assert time.monotonic() - start < 40  # the builder alone runs 60 s
    assert code == 3
    err = capsys.readouterr().err
    assert "split 'stubborn': building it took longer than 1 s (--cell-timeout" in err
    assert not env["store"].exists() or not _records(env)


def test_a_tiny_cell_timeout_is_refused_with_the_flag_and_value(
        env: dict[str, Path], capsys: pytest.CaptureFixture[str]) -> None:
    for value in ("1e-6", "1e300"):
        assert _run(env, ["exact"], "--cell-timeout", value) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and "--cell-timeout must be" in err[0]
        assert f"got {float(value)}" in err[0]


# -- daemons die with their worker ------------------------------------------------------


@pytest.mark.slow  # a whole run in worker processes: `make test-slow`
def test_a_plugins_setsid_daemon_does_not_outlive_the_run(env: dict[str, Path]) -> None:
    assert _run(env, ["exact", "daemon"]) == 0
    daemons = _daemons(env)
    assert len(daemons) == 1
    assert _wait_dead(daemons) == []


@pytest.mark.slow  # a whole run in worker processes: `make test-slow`
def test_a_daemon_of_a_cell_killed_at_its_timeout_does_not_outlive_the_run(
        env: dict[str, Path]) -> None:
    assert _run(env, ["exact", "daemon-hangs"], "--cell-timeout", "2") == 1
    (failure,) = _records(env)["daemon-hangs"]
    assert isinstance(failure, FailureRecord) and failure.error_type == "TimeoutError"
    daemons = _daemons(env)
    assert len(daemons) == 1
    assert _wait_dead(daemons) == []


def _spawn_daemon(state: str) -> int:
    """Runs in a worker of run_isolated: starts a setsid daemon, returns its pid."""
    import subprocess
    import sys

    child = subprocess.Popen([sys.executable, "-c", (
        "import os, sys, time\n"
        "os.setsid()\n"
        "if os.fork():\n    os._exit(0)\n"
        f"open({state!r} + f'/daemon-{{os.getpid()}}', 'w').close()\n"
        "time.sleep(300)\n")])
    child.wait()
    while not any(name.startswith("daemon-") for name in os.listdir(state)):
        time.sleep(0.01)
    return 0


def test_run_isolated_kills_what_its_worker_started(tmp_path: Path) -> None:
    state = tmp_path / "state"
    state.mkdir()
    results = list(run_isolated(_spawn_daemon, [[str(state)]]))
    assert [r for _, r in results] == [0]
    daemons = [int(p.name.split("-")[1]) for p in state.glob("daemon-*")]
    try:
        assert len(daemons) == 1
        assert _wait_dead(daemons) == []
    finally:
        for pid in daemons:
            if _running(pid):
                os.kill(pid, 9)


# -- output stays out of the command's own ------------------------------------------------


@pytest.mark.slow  # a whole run in worker processes: `make test-slow`
def test_what_a_plugin_prints_never_reaches_run_format_json(
        env: dict[str, Path], capfd: pytest.CaptureFixture[str]) -> None:
    assert _run(env, ["exact", "loud", "flood"], "--format", "json") == 1
    out, err = capfd.readouterr()
    payload = json.loads(out)  # the whole of stdout is the command's JSON
    assert payload["exit_code"] == 1
    for text in (out, err):
        assert "from predict" not in text and "xxxx" not in text
    assert len(err) < 10_000
    (failure,) = _records(env)["flood"]
    assert isinstance(failure, FailureRecord)
    assert failure.reason == "RuntimeError: failed after printing 64 MiB"
    # The end of what it printed is kept with the failure, bounded.
    assert failure.traceback.rstrip().endswith("the last words")
    assert "Traceback" in failure.traceback and len(failure.traceback) <= 4000


def _loud_crash(item: int) -> int:
    os.write(1, f"item {item} on fd 1\n".encode())
    if item == 2:
        os.write(2, b"dying now\n")
        os._exit(9)
    return item


def test_each_item_gets_what_it_printed_and_a_crash_its_last_words(
        capfd: pytest.CaptureFixture[str]) -> None:
    outputs: dict[int, str] = {}

    def annotate(result: int, output: str) -> int:
        outputs[result] = output
        return result

    results = dict(run_isolated(_loud_crash, [[0, 1, 2]], annotate=annotate))
    assert outputs == {0: "item 0 on fd 1\n", 1: "item 1 on fd 1\n"}
    lost = results[2]
    assert isinstance(lost, Lost) and lost.cause == "crash"
    assert lost.output == "item 2 on fd 1\ndying now\n"
    out, err = capfd.readouterr()
    assert "on fd 1" not in out and "dying" not in err


# -- --cell-memory ----------------------------------------------------------------------


@pytest.mark.slow  # a whole run in worker processes: `make test-slow`
def test_a_cell_past_cell_memory_fails_saying_so_and_the_others_run(
        env: dict[str, Path], capsys: pytest.CaptureFixture[str]) -> None:
    assert _run(env, ["exact", "hog"], "--cell-memory", "1.5G") == 1
    records = _records(env)
    assert all(isinstance(r, MetricRecord) for r in records["exact"])
    (failure,) = records["hog"]
    assert isinstance(failure, FailureRecord)
    assert failure.error_type == "MemoryError"
    assert "(past the memory limit of its worker process, 1.5 GiB, --cell-memory)" in (
        failure.reason)
    assert "failed: hog · accuracy · seed 0: MemoryError" in capsys.readouterr().err


@pytest.mark.parametrize(("flags", "message"), [
    (["--cell-memory", "12"], "--cell-memory must be from 256 MiB to 1 EiB (leave it out "
                              "for no limit), got 12"),
    (["--cell-memory", "lots"], "--cell-memory is a size in MiB or with a unit (512, 512M, "
                                "2G, 1.5GiB), got 'lots'"),
    (["--cell-memory", "9999999999T"], "--cell-memory must be from 256 MiB"),
    (["--cell-memory", "1G", "--in-process"], "drop --cell-memory"),
    (["--cell-memory", "1G", "--executor", "dask"], "--cell-memory is for the local executor"),
])
def test_bad_cell_memory_is_one_line_and_exit_2(
        env: dict[str, Path], capsys: pytest.CaptureFixture[str], flags: list[str],
        message: str) -> None:
    assert _run(env, ["exact"], *flags) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and message in err[0], err
    assert not env["store"].exists()


@pytest.mark.parametrize(("text", "size"), [
    ("512", 512 << 20), ("512M", 512 << 20), ("2G", 2 << 30), ("1.5GiB", 3 << 29),
    ("524288k", 512 << 20), ("1t", 1 << 40), (" 3 gb ", 3 << 30)])
def test_cell_memory_reads_mib_or_a_unit(text: str, size: int) -> None:
    from lsbench.execution.limits import parse_memory

    assert parse_memory(text) == size


# -- the same, at the library's level (fast) ---------------------------------------------


def _daemon_then_hang(state: str) -> int:
    _spawn_daemon(state)
    time.sleep(300)
    return 0


def test_run_isolated_kills_the_daemon_of_an_item_past_its_timeout(tmp_path: Path) -> None:
    state = tmp_path / "state"
    state.mkdir()
    ((_, lost),) = list(run_isolated(_daemon_then_hang, [[str(state)]], timeout=1.0))
    assert isinstance(lost, Lost) and lost.cause == "timeout"
    daemons = [int(p.name.split("-")[1]) for p in state.glob("daemon-*")]
    try:
        assert len(daemons) == 1
        assert _wait_dead(daemons) == []
    finally:
        for pid in daemons:
            if _running(pid):
                os.kill(pid, 9)


def _flood(mebibytes: int) -> str:
    chunk = b"y" * (1 << 20)
    for _ in range(mebibytes):
        os.write(1, chunk)
    os.write(2, b"the end\n")
    return "done"


def test_a_flood_of_output_is_dropped_but_for_its_end(
        capfd: pytest.CaptureFixture[str]) -> None:
    from lsbench.execution.isolation import OUTPUT_TAIL_BYTES

    kept: list[str] = []

    def annotate(result: str, output: str) -> str:
        kept.append(output)
        return result

    assert [r for _, r in run_isolated(_flood, [[64]], annotate=annotate)] == ["done"]
    (output,) = kept
    assert output.endswith("yyyythe end\n") and set(output[:-8]) == {"y"}
    assert len(output.encode()) == OUTPUT_TAIL_BYTES
    out, err = capfd.readouterr()
    assert "yyyy" not in out and "the end" not in err


def _allocate(gibibytes: int) -> str:
    import numpy as np

    try:  # np.empty maps the address space without touching it: no resident memory used
        hoard = np.empty(gibibytes << 30, dtype=np.uint8)
    except MemoryError as exc:
        return f"MemoryError: {exc}"
    return f"allocated {hoard.nbytes >> 30} GiB"


def test_run_isolated_caps_each_workers_address_space() -> None:
    results = dict(run_isolated(_allocate, [[4]], memory=1536 << 20))
    assert str(results[4]).startswith("MemoryError: Unable to allocate 4.00 GiB")
    # Under a cap above it, the allocation succeeds.
    assert dict(run_isolated(_allocate, [[1]], memory=4 << 30)) == {1: "allocated 1 GiB"}


def test_expand_builds_a_plugins_split_in_a_worker_killed_at_the_timeout(
        env: dict[str, Path]) -> None:
    from lsbench.errors import PluginError
    from lsbench.execution.plan import expand
    from lsbench.plugins import get_registry
    from lsbench.suites import load_suite

    suite = load_suite(_suite(env, ["exact"], split="stubborn"))
    start = time.monotonic()
    with pytest.raises(PluginError, match=r"split 'stubborn': building it took longer than "
                                          r"1 s \(--cell-timeout; its worker process was "
                                          r"killed\)"):
        expand(suite, registry=get_registry((str(env["plugin"]),)), split_timeout=1.0,
               isolate_splits=True)
    assert time.monotonic() - start < 40  # the builder alone runs 60 s


def test_a_tiny_split_timeout_is_a_plugin_error_not_a_raw_alarm() -> None:
    from lsbench.data.datasets import BUILTIN_SPLITS
    from lsbench.data.splits import build_splits
    from lsbench.errors import PluginError
    from lsbench.suites import SuiteData

    spec = SuiteData.model_validate({"n": 41, "splits": {"test": {"size": 8}},
                                     "train_split": None, "val_split": None})
    for _ in range(20):  # the alarm fires anywhere in or around the building
        with pytest.raises(PluginError, match=r"took longer than 1e-06 s \(--cell-timeout\)"):
            build_splits(spec, splits=BUILTIN_SPLITS, cache=False, timeout=1e-6)


def test_a_plugins_split_built_in_a_worker_keys_the_cells_as_built_here(
        env: dict[str, Path], capfd: pytest.CaptureFixture[str]) -> None:
    from lsbench.execution.plan import expand
    from lsbench.plugins import get_registry
    from lsbench.suites import load_suite

    suite = load_suite(_suite(env, ["exact"], split="copy"))
    registry = get_registry((str(env["plugin"]),))
    isolated = expand(suite, registry=registry, isolate_splits=True)
    assert "building a copy" not in capfd.readouterr().out  # built in the worker
    here = expand(suite, registry=registry)
    assert [c.key for c in isolated] == [c.key for c in here]


@pytest.mark.slow  # a whole run in a subprocess: `make test-slow`
def test_a_sigterm_to_run_kills_the_daemons_of_its_plugins(env: dict[str, Path]) -> None:
    import signal
    import subprocess
    import sys

    suite = _suite(env, ["exact", "daemon-hangs"])
    run = subprocess.Popen([sys.executable, "-m", "lsbench.cli", "run", "--suite", str(suite),
                            "--plugin", str(env["plugin"]), "--store", str(env["store"]),
                            "--no-progress"], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                           env={**os.environ, "LSBENCH_PLUGINS": ""})
    try:
        end = time.monotonic() + 60
        while not _daemons(env) and time.monotonic() < end:
            time.sleep(0.1)
        assert _daemons(env), "the plugin never started its daemon"
        run.send_signal(signal.SIGTERM)
        _, err = run.communicate(timeout=30)
    finally:
        run.kill()
    assert run.returncode == 143
    assert b"terminated (SIGTERM)" in err
    assert _wait_dead(_daemons(env)) == []


def _unsendable_then_loud(item: int) -> object:
    os.write(1, f"item {item}\n".encode())
    return (lambda: 0) if item == 0 else item


def test_a_result_that_cannot_be_sent_leaves_the_next_items_output_its_own() -> None:
    outputs: dict[int, str] = {}

    def annotate(result: int, output: str) -> int:
        outputs[result] = output
        return result

    results = dict(run_isolated(_unsendable_then_loud, [[0, 1, 2]], annotate=annotate))
    lost = results[0]
    assert isinstance(lost, Lost) and lost.cause == "unpicklable"
    assert lost.output == "item 0\n"
    assert outputs == {1: "item 1\n", 2: "item 2\n"}


@pytest.mark.slow  # a LocalCluster and a whole run: `make test-slow`
def test_what_a_plugin_prints_on_a_local_dask_cluster_stays_off_stdout(
        env: dict[str, Path], capfd: pytest.CaptureFixture[str]) -> None:
    assert _run(env, ["exact", "loud"], "--format", "json", "--executor", "dask",
                "--workers", "2") == 0
    out, err = capfd.readouterr()
    assert json.loads(out)["exit_code"] == 0  # the whole of stdout is the command's JSON
    assert "from predict" not in out
    assert "fd 1 from predict" in err  # a cluster's workers print to the command's stderr


def _daemons_then_crash(state: str) -> int:
    """Starts a forked setsid daemon (no exec) and an exec'd one, then dies at once."""
    _spawn_daemon(state)
    if os.fork() == 0:
        os.setsid()
        if os.fork() == 0:
            open(os.path.join(state, f"daemon-{os.getpid()}"), "w").close()
            time.sleep(300)
        os._exit(0)
    while len([n for n in os.listdir(state) if n.startswith("daemon-")]) < 2:
        time.sleep(0.01)
    os._exit(3)


def test_the_daemons_of_a_worker_that_crashed_do_not_outlive_the_pool(tmp_path: Path) -> None:
    import subprocess
    import sys

    state = tmp_path / "state"
    state.mkdir()
    # A process the caller starts meanwhile inherits the pool's mark too: it is spared.
    bystander = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(300)"])
    try:
        start = time.monotonic()
        ((_, lost),) = list(run_isolated(_daemons_then_crash, [[str(state)]]))
        # Its daemons hold its pipes open: its death is still seen at once, not when they
        # end (they sleep 300 s).
        assert time.monotonic() - start < 30
        assert isinstance(lost, Lost) and lost.cause == "crash"
        daemons = [int(p.name.split("-")[1]) for p in state.glob("daemon-*")]
        assert len(daemons) == 2
        assert _wait_dead(daemons) == []
        assert bystander.poll() is None
    finally:
        bystander.kill()
        bystander.wait()
        for pid in [int(p.name.split("-")[1]) for p in state.glob("daemon-*")]:
            if _running(pid):
                os.kill(pid, 9)
