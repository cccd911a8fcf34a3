"""Crash safety: a runner killed with SIGKILL mid-run loses no finished cell.

The test runs ``lsbench run`` for real in a subprocess. A gate approximator blocks
(first run only) in the middle of the suite, after signalling that it did; the test
then SIGKILLs the runner, checks the store, reruns, and checks that the finished
cells were kept as they were and that only the others ran.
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
from storeutil import count_attempts

from lsbench.storage.store import Store

N = 41

GATE = textwrap.dedent('''
    import time
    from pathlib import Path

    from lsbench.approximator import Approximator
    from lsbench.hookspecs import hookimpl
    from lsbench.operators import lotka_sharpe

    STATE = Path({state!r})

    class Exact(Approximator):
        name = "good"
        def predict(self, k, mu, a):
            return lotka_sharpe(k, mu, a)

    class Gate(Approximator):
        """Blocks on its first predict ever, after saying so; exact afterwards."""
        name = "gate"
        def predict(self, k, mu, a):
            entered = STATE / "entered"
            if not entered.exists():
                entered.touch()
                time.sleep(600)
            return lotka_sharpe(k, mu, a)

    class Late(Exact):
        name = "late"

    @hookimpl
    def register_approximators(register):
        register(Exact)
        register(Gate)
        register(Late)
''')


def rows(path: Path) -> list[tuple[int, str, str]]:
    """Every stored attempt as (id, key, status), then every record as (cell id,
    "record", payload): the raw rows, read without lsbench."""
    with sqlite3.connect(path) as db:
        cells = db.execute("SELECT id, key, status FROM cells ORDER BY id").fetchall()
        records = db.execute("SELECT cell_id, payload FROM records ORDER BY id").fetchall()
    return [(int(i), str(k), str(s)) for i, k, s in cells] + [
        (int(c), "record", str(p)) for c, p in records]


def integrity(path: Path) -> str:
    with sqlite3.connect(path) as db:
        return str(db.execute("PRAGMA integrity_check").fetchone()[0])


@pytest.mark.slow  # a whole subprocess run: `make test-slow`, in CI
def test_sigkill_mid_run_loses_and_recomputes_no_finished_cell(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    state = tmp_path / "state"
    state.mkdir()
    plugin = tmp_path / "gate.py"
    plugin.write_text(GATE.format(state=str(state)))
    suite = tmp_path / "suite.json"
    suite.write_text(json.dumps({
        "name": "crash", "reference": "good",
        "dataset": {"n": N, "splits": {"test": {"size": 12}}, "train_split": None,
                    "val_split": None},
        "approximators": [{"name": "good"}, {"name": "gate"}, {"name": "late"}],
        # Two tasks, not two seeds: numeric approximators run once per suite.
        "tasks": [{"name": "accuracy"},
                  {"name": "lipschitz", "options": {"n_pairs": 4, "adversarial_pairs": 0}}],
        "seeds": [0],
    }))
    store = tmp_path / "r.sqlite"
    env = {**os.environ, "LSBENCH_PLUGINS": "", "LSBENCH_DATA": str(tmp_path / "data")}
    command = [sys.executable, "-m", "lsbench.cli", "run", "--suite", str(suite),
               "--plugin", str(plugin), "--store", str(store), "--no-progress"]

    runner = subprocess.Popen(command, env=env, stdout=subprocess.DEVNULL,
                              stderr=subprocess.DEVNULL)
    try:
        deadline = time.monotonic() + 120
        while not (state / "entered").exists():
            assert runner.poll() is None, "the runner ended before reaching the gate"
            assert time.monotonic() < deadline, "the runner never reached the gate"
            time.sleep(0.05)
    finally:
        runner.send_signal(signal.SIGKILL)
        runner.wait(timeout=30)
    assert runner.returncode == -signal.SIGKILL

    # Cells run good×{accuracy, lipschitz}, gate×…, late×…: the two good cells had finished.
    assert integrity(store) == "ok"
    before = rows(store)
    with Store(store) as s:
        finished = s.completed_keys()
        assert len(finished) == 2 and count_attempts(s) == 2
        assert {r.cell.approximator for r in s.records()} == {"good"}

    rerun = subprocess.run([*command, "--cell-timeout", "60"], env=env, capture_output=True,
                           text=True, timeout=300)
    assert rerun.returncode == 0, rerun.stderr
    assert "6 cells: 4 ran, 2 already stored, 0 failed" in rerun.stdout
    assert integrity(store) == "ok"
    after = rows(store)
    # Append-only and nothing recomputed: the killed run's rows are untouched, first.
    assert [r for r in after if r[1] != "record"][:2] == [r for r in before if r[1] != "record"]
    assert set(before) <= set(after)
    with Store(store) as s:
        assert count_attempts(s) == 6
        keys = [k for _, k, status in after if k != "record"]
        assert len(keys) == len(set(keys)) == 6
        assert finished < s.completed_keys()
        assert {r.cell.approximator for r in s.records()} == {"good", "gate", "late"}
