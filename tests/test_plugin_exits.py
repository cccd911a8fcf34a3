"""Plugin code that calls ``sys.exit`` or raises ``KeyboardInterrupt`` is a failed plugin:
it neither ends lsbench with its own exit code nor passes a check; the user's Ctrl-C
(a SIGINT) still stops lsbench."""

from __future__ import annotations

import json
import signal
import textwrap
import threading
from collections.abc import Iterator
from pathlib import Path

import pytest

from lsbench.cli import main
from lsbench.errors import PluginFault, plugin_call
from lsbench.plugins import clear_registry_cache, load_registry

N = 41
EXITING = textwrap.dedent('''
    import sys
    from lsbench.approximator import Approximator
    from lsbench.hookspecs import hookimpl
    from lsbench.operators import lotka_sharpe

    class Exact(Approximator):
        name = "ok-exact"
        def predict(self, k, mu, a):
            return lotka_sharpe(k, mu, a)

    class Quitter(Approximator):
        name = "quitter"
        def predict(self, k, mu, a):
            {predict}

    @hookimpl
    def register_approximators(register):
        register(Exact)
        register(Quitter)
''')
HOOK_EXITS = textwrap.dedent('''
    import sys
    from lsbench.hookspecs import hookimpl

    @hookimpl
    def {hookname}(register):
        {hook}
''')


@pytest.fixture(autouse=True)
def _registry(monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> None:
    monkeypatch.setenv("LSBENCH_PLUGINS", "")
    monkeypatch.setenv("LSBENCH_DATA", str(tmp_path / "data"))
    clear_registry_cache()


def _plugin(tmp_path: Path, predict: str) -> Path:
    path = tmp_path / "quitting.py"
    path.write_text(EXITING.format(predict=predict))
    return path


@pytest.mark.parametrize("raised", ["sys.exit(0)", "sys.exit(7)", "raise SystemExit",
                                    "raise KeyboardInterrupt"])
def test_check_fails_on_a_plugin_that_exits(tmp_path: Path, raised: str,
                                            capsys: pytest.CaptureFixture[str]) -> None:
    code = main(["check", "quitter", "--plugin", str(_plugin(tmp_path, raised)),
                 "--format", "json"])
    out, _ = capsys.readouterr()
    assert code == 1  # a failed check, as `lsbench check --help` documents
    failed = [r for r in json.loads(out) if not r["passed"]]
    assert failed and all("quitter raised" in r["error"] for r in failed)


def test_check_exits_3_when_the_plugin_exits_outside_a_check(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    path = _plugin(tmp_path, "return 0")
    path.write_text(path.read_text().replace(
        'name = "quitter"', 'name = "quitter"\n    @classmethod\n'
        '    def for_tests(cls):\n        sys.exit(0)'))
    assert main(["check", "quitter", "--plugin", str(path)]) == 3
    err = capsys.readouterr().err.strip().splitlines()
    assert err == ["lsbench check: error: quitter.for_tests raised SystemExit: 0"]


def _suite(tmp_path: Path) -> Path:
    definition = {
        "name": "quits", "reference": "ok-exact",
        "dataset": {"n": N, "splits": {"test": {"size": 8}}, "train_split": None,
                    "val_split": None},
        "approximators": [{"name": "quitter"}, {"name": "ok-exact"}],
        "tasks": [{"name": "accuracy"}],
    }
    path = tmp_path / "quits.json"
    path.write_text(json.dumps(definition))
    return path


@pytest.mark.parametrize("raised", ["sys.exit(0)", "raise KeyboardInterrupt"])
def test_in_process_run_records_the_cell_and_runs_the_rest(
        tmp_path: Path, raised: str, capsys: pytest.CaptureFixture[str]) -> None:
    from lsbench.storage.records import FailureRecord, MetricRecord
    from lsbench.storage.store import Store

    store = tmp_path / "r.sqlite"
    code = main(["run", "--suite", str(_suite(tmp_path)), "--plugin",
                 str(_plugin(tmp_path, raised)), "--store", str(store), "--no-progress",
                 "--in-process"])
    assert code == 1
    with Store(store) as opened:
        records = opened.records()
    failed = {r.cell.approximator: r for r in records if isinstance(r, FailureRecord)}
    assert set(failed) == {"quitter"}
    assert failed["quitter"].error_type in {"SystemExit", "KeyboardInterrupt"}
    assert {r.cell.approximator for r in records if isinstance(r, MetricRecord)} == {
        "ok-exact"}


@pytest.mark.parametrize("hook", ["sys.exit(0)", "raise KeyboardInterrupt"])
@pytest.mark.parametrize("hookname", ["register_approximators", "register_tasks"])
def test_a_hook_that_exits_is_a_recorded_failure_and_list_lists_the_rest(
        tmp_path: Path, hook: str, hookname: str, capsys: pytest.CaptureFixture[str]) -> None:
    bad = tmp_path / "bad_hook.py"
    bad.write_text(HOOK_EXITS.format(hook=hook, hookname=hookname))
    good = _plugin(tmp_path, "return 0")
    registry = load_registry(plugin_paths=[bad, good], warn=False)
    registry.load_components()
    assert [f.provider.path for f in registry.failures] == [str(bad.resolve())]
    assert "quitter" in registry and "accuracy" in registry.components["task"]
    flag = ["--tasks"] if hookname == "register_tasks" else []
    code = main(["list", *flag, "--plugin", str(bad), "--plugin", str(good),
                 "--format", "json"])
    out, _ = capsys.readouterr()
    assert code == 0
    listed = {row["name"]: row for row in json.loads(out)}
    assert ("accuracy" if flag else "quitter") in listed
    failed = [row for row in listed.values() if row["status"] == "failed"]
    assert len(failed) == 1 and "bad_hook.py" in json.dumps(failed)


def test_an_import_that_exits_is_a_recorded_failure(tmp_path: Path) -> None:
    bad = tmp_path / "exits_on_import.py"
    bad.write_text("import sys\nsys.exit(0)\n")
    registry = load_registry(plugin_paths=[bad, _plugin(tmp_path, "return 0")],
                             entry_points=False, warn=False)
    assert len(registry.failures) == 1 and "SystemExit" in registry.failures[0].error
    assert "quitter" in registry


def test_systemexit_escaping_a_handler_is_exit_3_not_its_code(
        monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]) -> None:
    import lsbench.cli.list as listing

    def exits(args: object) -> int:
        raise SystemExit(0)

    monkeypatch.setattr(listing, "run", exits)
    monkeypatch.setattr("lsbench.cli._call", lambda args: exits(args))
    assert main(["list"]) == 3
    assert "raised SystemExit(0)" in capsys.readouterr().err


def test_plugin_call_turns_exits_into_faults() -> None:
    for exc in (SystemExit(0), SystemExit(None), KeyboardInterrupt()):
        expected = rf"toy\.predict raised {type(exc).__name__}"
        with pytest.raises(PluginFault, match=expected), plugin_call("toy", "predict"):
            raise exc


@pytest.fixture
def python_sigint() -> Iterator[None]:
    """Python's own SIGINT handler for the test, the previous one restored after: a test
    of Ctrl-C tests lsbench, not a handler an earlier test in this process left (one
    leaves SIGINT ignored in a pytest-xdist worker)."""
    previous = signal.signal(signal.SIGINT, signal.default_int_handler)
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, previous)


def test_a_real_sigint_still_stops_lsbench(python_sigint: None) -> None:
    """The user's Ctrl-C, delivered as SIGINT while plugin code runs, passes through."""
    from lsbench.errors import interrupt_mark, is_plugin_exit

    assert threading.current_thread() is threading.main_thread()
    with pytest.raises(KeyboardInterrupt), plugin_call("toy", "fit"):
        # To this thread: a process-directed kill() may land in another thread (one an
        # earlier test left), whose handler then trips the main thread only later.
        signal.raise_signal(signal.SIGINT)
        for _ in range(1000):  # the handler runs between bytecodes
            pass
    mark = interrupt_mark()
    assert not is_plugin_exit(KeyboardInterrupt(), None)
    assert is_plugin_exit(KeyboardInterrupt(), mark)
    assert is_plugin_exit(SystemExit(0), None)


def test_a_real_sigint_stops_a_run(tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
                                   capsys: pytest.CaptureFixture[str],
                                   python_sigint: None) -> None:
    path = _plugin(tmp_path, "import signal; signal.raise_signal(signal.SIGINT); "
                             "return lotka_sharpe(k, mu, a)")
    code = main(["run", "--suite", str(_suite(tmp_path)), "--plugin", str(path), "--store",
                 str(tmp_path / "r.sqlite"), "--no-progress", "--in-process"])
    assert code == 130
    assert "interrupted" in capsys.readouterr().err
