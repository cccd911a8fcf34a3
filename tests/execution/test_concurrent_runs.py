"""Concurrent runs of one suite on one store all finish, with the real worker pool.

Each run claims its cells (leases) right before they run; a run whose remaining cells
are held elsewhere waits for them and runs them itself once the holder's lease lapses
(a stopped or killed runner), so every run ends with every cell stored. The lease TTL
is cut to a few seconds here (``$LSBENCH_LEASE_TTL_S``) so that lapses come quickly.
"""

from __future__ import annotations

import json
import os
import signal
import sqlite3
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest
from runnerkit import GATE_PLUGIN, GATE_SUITE

from lsbench.execution.plan import expand
from lsbench.plugins import get_registry
from lsbench.storage.store import Store
from lsbench.suites import load_suite

# How long a whole run may take here before the test calls it hung.
RUN_LIMIT_S = 120


@pytest.fixture
def env(tmp_path: Path) -> dict[str, Path]:
    (tmp_path / "gate.py").write_text(GATE_PLUGIN)
    (tmp_path / "cc.json").write_text(json.dumps(GATE_SUITE))
    (tmp_path / "gate").mkdir()
    return {"tmp": tmp_path, "plugin": tmp_path / "gate.py", "suite": tmp_path / "cc.json",
            "store": tmp_path / "r.sqlite", "gate": tmp_path / "gate"}


def _environ(env: dict[str, Path], **extra: str) -> dict[str, str]:
    return {**os.environ, "LSBENCH_PLUGINS": "", "LSBENCH_DATA": str(env["tmp"] / "data"),
            **extra}


def _run(env: dict[str, Path], *more: str, **extra: str) -> subprocess.Popen[str]:
    """`lsbench run` of the suite with the default executor (worker processes)."""
    args = [sys.executable, "-m", "lsbench.cli", "run", "--suite", str(env["suite"]),
            "--plugin", str(env["plugin"]), "--store", str(env["store"]), "--format", "md",
            *more]
    return subprocess.Popen(args, env=_environ(env, **extra), stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, start_new_session=True)


def _finish(process: subprocess.Popen[str], limit: float = RUN_LIMIT_S) -> tuple[int, str]:
    try:
        _, err = process.communicate(timeout=limit)
    except subprocess.TimeoutExpired:
        os.killpg(process.pid, signal.SIGKILL)
        process.communicate()
        pytest.fail(f"lsbench run did not exit within {limit} s")
    return process.returncode, err


def _keys(env: dict[str, Path], monkeypatch: pytest.MonkeyPatch) -> dict[str, str]:
    """The suite's cell keys by approximator, expanded as the runs expand them."""
    monkeypatch.setenv("LSBENCH_PLUGINS", "")
    monkeypatch.setenv("LSBENCH_DATA", str(env["tmp"] / "data"))
    cells = expand(load_suite(env["suite"]), registry=get_registry([env["plugin"]]))
    return {cell.info.approximator: cell.key for cell in cells}


def _completed(env: dict[str, Path]) -> frozenset[str]:
    with Store(env["store"]) as store:
        return store.completed_keys()


def _wait_for(predicate: object, what: str, limit: float = 60.0) -> None:
    deadline = time.monotonic() + limit
    while not predicate():  # type: ignore[operator]
        if time.monotonic() > deadline:
            pytest.fail(f"gave up waiting for {what}")
        time.sleep(0.05)


def _lease(env: dict[str, Path], key: str, *, host: str, pid: int, ahead: float) -> None:
    Store(env["store"]).close()
    with sqlite3.connect(env["store"]) as db:
        db.execute("INSERT OR REPLACE INTO leases (key, holder, host, pid, expires) "
                   "VALUES (?, ?, ?, ?, ?)", (key, f"{host}:{pid}:x", host, pid,
                                             time.time() + ahead))


# -- the pool ends when nothing is in flight ------------------------------------------------

POOL_SCRIPT = textwrap.dedent('''
    import sys
    from {module} import run_isolated
    which = sys.argv[1]
    if which == "withheld":  # claim withholds the second group: nothing runs it
        out = run_isolated(abs, [[-1], [-2]], claim=lambda g: g if g == [-1] else [])
    else:  # the second group cannot be sent to the (idle) worker; the third still runs
        out = run_isolated(abs, [[-1], [lambda: 0], [-3]])
    print(sorted(r for _, r in out if isinstance(r, int)))
''')


@pytest.mark.parametrize(("which", "expected"), [("withheld", "[1]"), ("unpicklable", "[1, 3]")])
def test_the_pool_ends_when_no_worker_has_work(which: str, expected: str) -> None:
    script = POOL_SCRIPT.format(module="lsbench.execution.isolation")
    done = subprocess.run([sys.executable, "-c", script, which], capture_output=True,
                          text=True, timeout=60)
    assert done.returncode == 0, done.stderr
    assert done.stdout.strip() == expected


# -- whole runs -----------------------------------------------------------------------------


@pytest.mark.slow
def test_a_lease_held_elsewhere_is_waited_for_then_run_here(
        env: dict[str, Path], monkeypatch: pytest.MonkeyPatch) -> None:
    # The repro: another host holds the last cell's lease, 100 s ahead. Leases
    # count as expiring at most 3 TTLs (here 3 × 2 s) ahead, so the run waits, says so,
    # then runs the cell itself.
    keys = _keys(env, monkeypatch)
    _lease(env, keys["fast-c"], host="otherhost", pid=4242, ahead=100)
    started = time.monotonic()
    code, err = _finish(_run(env, LSBENCH_LEASE_TTL_S="2"), limit=30)
    assert code == 0, err
    assert time.monotonic() - started < 30
    assert "waiting for 1 cell (fast-c · accuracy · seed 0) held by another run " \
           "(otherhost:4242)" in err
    assert set(keys.values()) <= _completed(env)


@pytest.mark.slow
@pytest.mark.parametrize("runs", [2, 3])
def test_concurrent_runs_all_finish_with_every_cell_stored(
        env: dict[str, Path], monkeypatch: pytest.MonkeyPatch, runs: int) -> None:
    keys = _keys(env, monkeypatch)
    processes = [_run(env, "--quiet", LSBENCH_LEASE_TTL_S="10") for _ in range(runs)]
    results = [_finish(p) for p in processes]
    assert [code for code, _ in results] == [0] * runs, [err for _, err in results]
    assert set(keys.values()) <= _completed(env)


def _hold_the_gate(env: dict[str, Path], ttl: str = "2", *more: str,
                   **extra: str) -> subprocess.Popen[str]:
    """A run that is computing the gate cell (and blocks in it) when this returns."""
    holder = _run(env, "--quiet", *more, LSBENCH_LEASE_TTL_S=ttl, GATE_DIR=str(env["gate"]),
                  **extra)
    _wait_for(lambda: any(env["gate"].glob("started-*")), "the gate cell to start")
    return holder


@pytest.mark.slow
@pytest.mark.parametrize("then", ["cont", "kill"])
def test_a_run_beside_a_stopped_one_finishes_every_cell(
        env: dict[str, Path], monkeypatch: pytest.MonkeyPatch, then: str) -> None:
    keys = _keys(env, monkeypatch)
    # Its lease outlives the other run's start-up: that one has to wait for it to lapse.
    holder = _hold_the_gate(env, ttl="12")
    os.killpg(holder.pid, signal.SIGSTOP)  # as Ctrl-Z would: the runner and its worker
    try:
        code, err = _finish(_run(env, LSBENCH_LEASE_TTL_S="2"))
        assert code == 0, err
        assert "waiting for 1 cell (gate · accuracy · seed 0)" in err
        assert set(keys.values()) <= _completed(env)
    finally:
        (env["gate"] / "open").write_text("")
        if then == "kill":
            os.killpg(holder.pid, signal.SIGKILL)
        os.killpg(holder.pid, signal.SIGCONT)
    code, err = _finish(holder)
    assert code == (0 if then == "cont" else -signal.SIGKILL), err


@pytest.mark.slow
@pytest.mark.parametrize("mode", [(), ("--in-process",)], ids=["pool", "in-process"])
def test_a_run_beside_a_killed_one_takes_its_cells_over(
        env: dict[str, Path], monkeypatch: pytest.MonkeyPatch, mode: tuple[str, ...]) -> None:
    keys = _keys(env, monkeypatch)
    holder = _hold_the_gate(env, "60", *mode)
    holder.kill()  # the runner alone: a worker follows it (PR_SET_PDEATHSIG)
    holder.communicate()
    # Its lease is live for a minute more by the clock, but its process is gone.
    code, err = _finish(_run(env, "--quiet", *mode))
    assert code == 0, err
    assert set(keys.values()) <= _completed(env)


@pytest.mark.slow
def test_a_store_locked_past_the_busy_timeout_is_exit_2_not_a_hang(
        env: dict[str, Path], monkeypatch: pytest.MonkeyPatch) -> None:
    holder = _hold_the_gate(env, LSBENCH_STORE_BUSY_TIMEOUT_S="1")
    locker = sqlite3.connect(env["store"], isolation_level=None)
    locker.execute("BEGIN IMMEDIATE")  # another program holds the write lock
    try:
        (env["gate"] / "open").write_text("")
        # Storing the gate cell, then claiming the next group, each give up after 1 s.
        code, err = _finish(holder, limit=60)
    finally:
        locker.execute("ROLLBACK")
        locker.close()
    assert code == 2, err
    assert "database is locked" in err and "Traceback" not in err
    assert "not stored: gate · accuracy · seed 0" in err


def test_a_bad_busy_timeout_setting_is_one_line(env: dict[str, Path]) -> None:
    Store(env["store"]).close()
    done = subprocess.run([sys.executable, "-m", "lsbench.cli", "store", "check", "--store",
                           str(env["store"])], capture_output=True, text=True,
                          env=_environ(env, LSBENCH_STORE_BUSY_TIMEOUT_S="soon"), timeout=60)
    assert done.returncode == 2
    assert "$LSBENCH_STORE_BUSY_TIMEOUT_S is seconds between 0 and 86400, got 'soon'" \
        in done.stderr
