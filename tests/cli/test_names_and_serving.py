"""Small holes, each one command: a plugin's initial conditions in simulate, a scaffold
name validated before anything is written, a store path with a ``~user`` that has no
home, and a server that neither blocks on a FIFO nor waits for ever on a silent client."""

from __future__ import annotations

import contextlib
import http.client
import json
import os
import socket
import textwrap
import threading
import time
from collections.abc import Iterator
from pathlib import Path

import pytest

from lsbench.cli import main

SCENARIOS = textwrap.dedent('''
    import numpy as np
    from lsbench.components import Scenario
    from lsbench.hookspecs import hookimpl

    def _half_prey(eq, grid, eta0):
        return np.stack([0.5 * eq.x1star, eq.x2star])

    def _wrong_shape(eq, grid, eta0):
        return np.ones(3)

    def _nan(eq, grid, eta0):
        return np.full((2, grid.n), np.nan)

    def _raises(eq, grid, eta0):
        raise RuntimeError("boom")

    @hookimpl
    def register_scenarios(register):
        register(Scenario("half-prey", "initial-condition", _half_prey, "prey at half"))
        register(Scenario("wrong-shape", "initial-condition", _wrong_shape, ""))
        register(Scenario("nan-start", "initial-condition", _nan, ""))
        register(Scenario("raising-start", "initial-condition", _raises, ""))
''')


def one_line_error(code: int, err: str, *words: str) -> None:
    assert code == 2, err
    assert "Traceback" not in err and len(err.strip().splitlines()) == 1, err
    for word in words:
        assert word in err, err


@pytest.fixture
def scenario_plugin(tmp_path: Path) -> Path:
    path = tmp_path / "starts.py"
    path.write_text(SCENARIOS)
    return path


# -- simulate --plugin P --ic NAME ----------------------------------------------------

def test_simulate_uses_the_plugin_files_initial_condition(
        scenario_plugin: Path, capsys: pytest.CaptureFixture[str]) -> None:
    argv = ["simulate", "--model", "reduced", "--horizon", "1", "--json"]
    assert main([*argv, "--plugin", str(scenario_plugin), "--ic", "half-prey"]) == 0
    report = json.loads(capsys.readouterr().out)
    assert main([*argv]) == 0
    default = json.loads(capsys.readouterr().out)
    assert report["ic"] == "half-prey" and report["completed"]
    # The prey started at half its equilibrium: not the default start's trajectory.
    assert report["omega_c"] != pytest.approx(default["omega_c"])


@pytest.mark.parametrize("name, reason", [("wrong-shape", "shape (3,)"),
                                          ("nan-start", "non-finite"),
                                          ("raising-start", "RuntimeError: boom")])
def test_a_garbage_initial_condition_is_one_line_naming_the_plugin(
        scenario_plugin: Path, name: str, reason: str,
        capsys: pytest.CaptureFixture[str]) -> None:
    code = main(["simulate", "--plugin", str(scenario_plugin), "--ic", name, "--horizon", "1"])
    one_line_error(code, capsys.readouterr().err, repr(name), str(scenario_plugin), reason)


# -- lsbench new ----------------------------------------------------------------------

@pytest.mark.parametrize("name", ["a" * 300, "a" * 65])
def test_a_too_long_scaffold_name_writes_nothing(tmp_path: Path, name: str,
                                                 capsys: pytest.CaptureFixture[str]) -> None:
    target = tmp_path / "plugin"
    code = main(["new", "approximator", name, "--dir", str(target)])
    one_line_error(code, capsys.readouterr().err, "characters", "64")
    assert not target.exists()


def test_a_scaffold_that_cannot_be_written_leaves_nothing(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
        capsys: pytest.CaptureFixture[str]) -> None:
    real_write = Path.write_text

    def fail_on_tests(self: Path, *args: object, **kwargs: object) -> int:
        if self.parent.name == "tests":
            raise OSError(28, "No space left on device", str(self))
        return real_write(self, *args, **kwargs)

    monkeypatch.setattr(Path, "write_text", fail_on_tests)
    target = tmp_path / "plugin"
    target.mkdir()  # an empty folder is accepted, and stays as it was
    code = main(["new", "approximator", "full-disk", "--dir", str(target)])
    one_line_error(code, capsys.readouterr().err, "No space left")
    assert list(target.iterdir()) == []


# -- LSBENCH_STORE with a ~user that has no home --------------------------------------

def test_a_store_under_an_unknown_users_home_is_one_line(
        monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]) -> None:
    monkeypatch.setenv("LSBENCH_STORE", "~no-such-user-lsbench/x.sqlite")
    one_line_error(main(["leaderboard"]), capsys.readouterr().err, "$LSBENCH_STORE",
                   "~no-such-user-lsbench")
    monkeypatch.delenv("LSBENCH_STORE")
    code = main(["export", "--suite", "tiny", "--out", "x.json", "--store",
                 "~no-such-user-lsbench/x.sqlite"])
    one_line_error(code, capsys.readouterr().err, "--store", "~no-such-user-lsbench")


# -- serve ----------------------------------------------------------------------------

@pytest.fixture
def fifo_folder(tmp_path: Path, request: pytest.FixtureRequest) -> Iterator[tuple[int, Path]]:
    """A served folder holding FIFOs; ``timeout`` (indirect parameter) for its connections."""
    from lsbench.cli.serve import make_server

    root = tmp_path / "boards"
    (root / "sub").mkdir(parents=True)
    (root / "index.html").write_text("hello")
    os.mkfifo(root / "pipe.html")
    os.mkfifo(root / "sub" / "index.html")
    timeout = getattr(request, "param", None)
    server = make_server(root, 0, quiet=True,
                         **({} if timeout is None else {"timeout": timeout}))
    thread = threading.Thread(target=server.serve_forever, daemon=True)
    thread.start()
    try:
        yield server.server_address[1], root
    finally:
        for fifo in (root / "pipe.html", root / "sub" / "index.html"):
            # Unblock a request thread a regression left waiting on the FIFO.
            with contextlib.suppress(OSError):
                os.close(os.open(fifo, os.O_WRONLY | os.O_NONBLOCK))
        server.shutdown()
        server.server_close()


def _get(port: int, path: str) -> int:
    conn = http.client.HTTPConnection("127.0.0.1", port, timeout=5)
    conn.request("GET", path, headers={"Host": "localhost"})
    return conn.getresponse().status


@pytest.mark.parametrize("path", ["/pipe.html", "/sub/"])
def test_serve_answers_404_for_a_fifo_instead_of_blocking(fifo_folder: tuple[int, Path],
                                                          path: str) -> None:
    assert _get(fifo_folder[0], path) == 404
    assert _get(fifo_folder[0], "/index.html") == 200  # and the server still answers


@pytest.mark.parametrize("fifo_folder", [0.5], indirect=True)
def test_serve_closes_a_silent_connection(fifo_folder: tuple[int, Path]) -> None:
    with socket.create_connection(("127.0.0.1", fifo_folder[0]), timeout=10) as silent:
        start = time.monotonic()
        assert silent.recv(1) == b""  # closed by the server, not by this timeout
        assert time.monotonic() - start < 5


def test_serve_has_a_connection_timeout_by_default() -> None:
    import inspect

    from lsbench.cli.serve import CONNECTION_TIMEOUT, make_server

    default = inspect.signature(make_server).parameters["timeout"].default
    assert default == CONNECTION_TIMEOUT and 0 < CONNECTION_TIMEOUT <= 120
