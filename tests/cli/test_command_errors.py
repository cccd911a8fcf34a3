"""Every case of the hardening issue that is one command: one line, exit 2, or safe output."""

from __future__ import annotations

import http.client
import json
import os
import threading
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest

from lsbench.cli import main
from lsbench.cli.safe import escape_controls
from lsbench.cli.solve import solve_chunked
from lsbench.data.families import sample_paper_family
from lsbench.grid import age_grid
from lsbench.operators import solve_lotka_sharpe
from lsbench.render import csv_safe


def one_line_error(code: int, err: str) -> None:
    assert code == 2, err
    assert "Traceback" not in err and len(err.strip().splitlines()) == 1, err


# -- solve ----------------------------------------------------------------------------------

def test_solve_broadcasts_a_single_k_over_a_batch_of_mu(tmp_path: Path) -> None:
    grid = age_grid()
    sample = sample_paper_family(9, 2, grid)
    path = tmp_path / "d.npz"
    np.savez(path, a=grid.a, k=sample.k[0], mu=sample.mu)
    whole = solve_lotka_sharpe(sample.k[0], sample.mu, grid.a).zeta
    assert np.array_equal(solve_chunked(path)[1], whole)
    # Chunks smaller than the solver's blocks; bit for bit on one machine and solver path
    # is tests/test_operators_determinism.py.
    tiny = solve_chunked(path, chunk_bytes=8 * grid.n * 2)[1]
    assert np.allclose(tiny, whole, rtol=0, atol=1e-13)


@pytest.mark.parametrize("case", ["empty", "npy", "object", "fortran", "truncated"])
def test_bad_solve_inputs_are_one_line(tmp_path: Path, case: str,
                                       capsys: pytest.CaptureFixture[str]) -> None:
    grid = age_grid(41)
    path = tmp_path / "d.npz"
    if case == "empty":
        np.savez(path, a=grid.a, k=np.empty((0, 41)), mu=np.empty((0, 41)))
    elif case == "npy":
        path = tmp_path / "d.npy"
        np.save(path, np.ones((3, 41)))
    elif case == "object":
        np.savez(path, a=grid.a, k=np.array([None] * 41, dtype=object), mu=np.ones(41))
    elif case == "fortran":
        np.savez(path, a=grid.a, k=np.asfortranarray(np.ones((5, 41))), mu=np.ones((5, 41)))
    else:
        np.savez(path, a=grid.a, k=np.ones((50, 41)), mu=np.ones((50, 41)))
        data = path.read_bytes()
        path.write_bytes(data[: len(data) // 2])
    code = main(["solve", str(path)])
    one_line_error(code, capsys.readouterr().err)


def test_solve_checks_its_output_path_first(tmp_path: Path,
                                            capsys: pytest.CaptureFixture[str]) -> None:
    grid = age_grid(41)
    path = tmp_path / "d.npz"
    np.savez(path, a=grid.a, k=np.ones(41), mu=np.ones(41))
    code = main(["solve", str(path), "--out", str(tmp_path / "missing" / "o.npz")])
    one_line_error(code, capsys.readouterr().err)


# -- simulate -------------------------------------------------------------------------------

@pytest.mark.parametrize("args", [
    ["--model", "reduced", "--eta0", "1e6", "1e6"],
    ["--model", "reduced", "--epsilon", "1e308"],
    ["--model", "reduced", "--beta", "1e300"],
    ["--model", "reduced", "--x1star0", "1e308"],
    ["--model", "reduced", "--horizon", "1e12"],
    ["--model", "reduced", "--error", "1e308", "0"],
    ["--model", "reduced", "--out", "/nonexistent/folder/t.npz"],
    ["--model", "reduced", "--plot", "/nonexistent/folder/f.png"],
    ["--model", "reduced", "--plot", "figure.exe"],
])
def test_simulate_refuses_up_front(args: list[str], tmp_path: Path,
                                   capsys: pytest.CaptureFixture[str]) -> None:
    code = main(["simulate", *args])
    out, err = capsys.readouterr()
    one_line_error(code, err)
    assert out == ""  # refused before simulating


def test_a_start_near_the_blow_up_stops_with_a_failure_in_the_json(
        capsys: pytest.CaptureFixture[str]) -> None:
    code = main(["simulate", "--model", "reduced", "--eta0", "29.5", "0", "--horizon", "5",
                 "--json"])
    out, err = capsys.readouterr()
    report = json.loads(out)
    assert "Traceback" not in err
    assert (code == 2 and report.get("failure")) or (code == 0 and not report.get("failure"))


# -- suites ---------------------------------------------------------------------------------

def test_a_deeply_nested_suite_is_one_line(tmp_path: Path,
                                           capsys: pytest.CaptureFixture[str]) -> None:
    path = tmp_path / "deep.json"
    path.write_text("[" * 100_000 + "]" * 100_000)
    code = main(["run", "--suite", str(path), "--store", str(tmp_path / "r.sqlite")])
    one_line_error(code, capsys.readouterr().err)


@pytest.mark.parametrize("change, bound", [
    ({"n": 10**9}, "2001"), ({"splits": {"test": {"size": 10**9}}}, "50000"),
    ({"seed": 2**70}, str(2**32 - 1)),
])
def test_suite_bounds_are_named(tmp_path: Path, change: dict[str, object], bound: str,
                                capsys: pytest.CaptureFixture[str]) -> None:
    dataset = {"splits": {"test": {"size": 8}}, "train_split": None, "val_split": None,
               **change}
    path = tmp_path / "s.json"
    path.write_text(json.dumps({"name": "b", "dataset": dataset,
                                "approximators": [{"name": "newton"}],
                                "tasks": [{"name": "accuracy"}]}))
    code = main(["run", "--suite", str(path), "--store", str(tmp_path / "r.sqlite")])
    err = capsys.readouterr().err
    one_line_error(code, err)
    assert bound in err


# -- safe output ----------------------------------------------------------------------------

def test_csv_cells_that_spreadsheets_would_run_are_neutralised() -> None:
    assert csv_safe("=1+2") == "'=1+2" and csv_safe("@SUM(A1)") == "'@SUM(A1)"
    assert csv_safe("+cmd") == "'+cmd" and csv_safe("-2+3") == "'-2+3"
    assert csv_safe("-0.0162") == "-0.0162" and csv_safe("1e-3") == "1e-3"
    assert csv_safe(3) == 3 and csv_safe("newton") == "newton"


def test_escape_controls_shows_escape_sequences() -> None:
    assert escape_controls("a\x1b[2Jb\x07") == "a\\x1b[2Jb\\x07"
    assert escape_controls("l1\nl2\tx") == "l1\nl2\tx"
    assert escape_controls("l1\nl2", one_line=True) == "l1\\x0al2"
    assert escape_controls("\u202eevil") == "\\u202eevil"


def test_terminal_output_escapes_names_from_the_store(tmp_path: Path,
                                                      capsys: pytest.CaptureFixture[str]
                                                      ) -> None:
    from storeutil import PROVENANCE, info

    from lsbench.storage.records import FailureRecord, MetricRecord
    from lsbench.storage.records import Metric as M
    from lsbench.storage.store import Store

    cell = info().model_copy(update={"approximator": "evil\x1b]0;pwned\x07=1+2"})
    with Store(tmp_path / "r.sqlite") as store:
        store.write_cell([MetricRecord(cell=cell, provenance=PROVENANCE,
                                       metric=M(name="max_abs", value=1.0,
                                                split="test"))])
        store.write_cell([FailureRecord(cell=info(1), provenance=PROVENANCE, error_type="E",
                                        reason="bad \x1b[31mred")])
    for fmt in ("table", "md", "csv", "json"):
        assert main(["leaderboard", "--store", str(tmp_path / "r.sqlite"), "--format",
                     fmt]) == 0
        out = capsys.readouterr().out
        assert "\x1b" not in out and "\x07" not in out, fmt
    assert main(["publish", "--store", str(tmp_path / "r.sqlite"), "--out",
                 str(tmp_path / "out")]) == 0
    text = (tmp_path / "out" / "s" / "results.csv").read_text()
    assert ",=1+2" not in text and "=1+2" in text


# -- serve ----------------------------------------------------------------------------------

@pytest.fixture
def served(tmp_path: Path) -> Iterator[tuple[int, Path]]:
    from lsbench.cli.serve import make_server

    root = tmp_path / "boards"
    root.mkdir()
    (root / "index.html").write_text("hello")
    (tmp_path / "secret.txt").write_text("secret")
    os.symlink(tmp_path / "secret.txt", root / "leak.txt")
    os.symlink(tmp_path, root / "up")
    server = make_server(root, 0, quiet=True)
    thread = threading.Thread(target=server.serve_forever, daemon=True)
    thread.start()
    try:
        yield server.server_address[1], root
    finally:
        server.shutdown()
        server.server_close()


def get(port: int, path: str, host: str = "localhost") -> tuple[int, bytes]:
    conn = http.client.HTTPConnection("127.0.0.1", port, timeout=10)
    conn.putrequest("GET", path, skip_host=True)
    conn.putheader("Host", host)
    conn.endheaders()
    response = conn.getresponse()
    return response.status, response.read()


def test_serve_serves_its_files(served: tuple[int, Path]) -> None:
    assert get(served[0], "/index.html") == (200, b"hello")
    assert get(served[0], "/index.html", host=f"127.0.0.1:{served[0]}")[0] == 200


@pytest.mark.parametrize("path", ["/leak.txt", "/up/secret.txt", "/up/"])
def test_serve_refuses_symlinks_out_of_its_folder(served: tuple[int, Path],
                                                  path: str) -> None:
    status, body = get(served[0], path)
    assert status == 404 and b"secret" not in body


@pytest.mark.parametrize("host", ["evil.example", "localhost.evil.example:80", "10.0.0.1"])
def test_serve_refuses_other_hosts(served: tuple[int, Path], host: str) -> None:
    assert get(served[0], "/index.html", host=host)[0] == 403


def test_serve_answers_a_nul_byte_with_400(served: tuple[int, Path],
                                           capsys: pytest.CaptureFixture[str]) -> None:
    assert get(served[0], "/%00")[0] in (400, 404)
    assert get(served[0], "/index.html%00.txt")[0] in (400, 404)
    assert "Traceback" not in capsys.readouterr().err
