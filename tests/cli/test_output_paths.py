"""No output path can clobber an input: the store, a data file, a checkpoint folder read,
or a device, FIFO or socket (which an atomic rename would replace with a regular file)."""

from __future__ import annotations

import os
import socket
import sqlite3
from pathlib import Path

import numpy as np
import pytest

import lsbench
from lsbench.atomic import write_atomic
from lsbench.cli import main
from lsbench.cli.outputs import check_output_file, check_output_folder
from lsbench.errors import InputError
from lsbench.grid import age_grid

ROOT = Path(__file__).resolve().parents[2]
TINY = ROOT / "docs" / "tutorial" / "tiny.json"


def one_line_error(code: int, err: str, *words: str) -> None:
    assert code == 2, err
    assert "Traceback" not in err and len(err.strip().splitlines()) == 1, err
    for word in words:
        assert word in err, err


@pytest.fixture(scope="module")
def tiny_store(tmp_path_factory: pytest.TempPathFactory) -> Path:
    path = tmp_path_factory.mktemp("outputs") / "s.sqlite"
    assert lsbench.run_suite(TINY, store=path, in_process=True).exit_code == 0
    return path


def _is_store(path: Path) -> bool:
    with sqlite3.connect(f"file:{path}?mode=ro", uri=True) as db:
        return int(db.execute("SELECT COUNT(*) FROM cells").fetchone()[0]) > 0


def _fifo(path: Path) -> Path:
    os.mkfifo(path)
    return path


def _assert_fifo(path: Path) -> None:
    import stat

    assert stat.S_ISFIFO(os.lstat(path).st_mode), "the FIFO was replaced"


# -- export ---------------------------------------------------------------------------

@pytest.mark.parametrize("via", ["same", "symlink", "dotdot"])
def test_export_refuses_to_write_over_its_store(tiny_store: Path, tmp_path: Path, via: str,
                                                capsys: pytest.CaptureFixture[str]) -> None:
    store = tmp_path / "s.sqlite"
    store.write_bytes(tiny_store.read_bytes())
    out = {"same": store, "symlink": tmp_path / "link.json",
           "dotdot": tmp_path / "sub" / ".." / "s.sqlite"}[via]
    if via == "symlink":
        out.symlink_to(store)
    (tmp_path / "sub").mkdir()
    before = store.read_bytes()
    code = main(["export", "--suite", "tiny", "--store", str(store), "--out", str(out)])
    one_line_error(code, capsys.readouterr().err, "--out", "--store")
    assert store.read_bytes() == before and _is_store(store)


def test_export_refuses_a_fifo_and_a_link_to_a_device(tiny_store: Path, tmp_path: Path,
                                                      capsys: pytest.CaptureFixture[str]
                                                      ) -> None:
    fifo = _fifo(tmp_path / "out.json")
    code = main(["export", "--suite", "tiny", "--store", str(tiny_store), "--out", str(fifo)])
    one_line_error(code, capsys.readouterr().err, "--out", "a FIFO")
    _assert_fifo(fifo)
    device = tmp_path / "null.json"
    device.symlink_to(os.devnull)
    code = main(["export", "--suite", "tiny", "--store", str(tiny_store), "--out",
                 str(device)])
    one_line_error(code, capsys.readouterr().err, "--out", "a device node")
    assert device.is_symlink()


def test_a_socket_is_not_an_output(tmp_path: Path) -> None:
    path = tmp_path / "s.sock"
    with socket.socket(socket.AF_UNIX) as server:
        server.bind(str(path))
        with pytest.raises(InputError, match="a socket"):
            check_output_file(path, "--out")


def test_atomic_writes_never_replace_a_fifo(tmp_path: Path) -> None:
    fifo = _fifo(tmp_path / "f")
    with pytest.raises(OSError, match="not a regular file"):
        write_atomic(fifo, "x")
    _assert_fifo(fifo)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["f"]  # no temporary left


# -- publish --------------------------------------------------------------------------

def test_publish_refuses_a_store_inside_the_folders_it_writes(
        tiny_store: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    store = tmp_path / "board" / "tiny" / "results.json"
    store.parent.mkdir(parents=True)
    store.write_bytes(tiny_store.read_bytes())
    code = main(["publish", "--store", str(store), "--out", str(tmp_path / "board")])
    one_line_error(code, capsys.readouterr().err, "--out", "--store")
    assert _is_store(store)


def test_publish_refuses_its_store_as_out(tiny_store: Path,
                                          capsys: pytest.CaptureFixture[str]) -> None:
    code = main(["publish", "--store", str(tiny_store), "--out", str(tiny_store)])
    one_line_error(code, capsys.readouterr().err, "--out", "not a folder")
    assert _is_store(tiny_store)


# -- solve ----------------------------------------------------------------------------

def test_solve_refuses_to_write_over_its_data(tmp_path: Path,
                                              capsys: pytest.CaptureFixture[str]) -> None:
    grid = age_grid(41)
    data = tmp_path / "d.npz"
    np.savez(data, a=grid.a, k=np.ones(41), mu=np.ones(41))
    before = data.read_bytes()
    code = main(["solve", str(data), "--out", str(data)])
    one_line_error(code, capsys.readouterr().err, "--out", "DATA.npz")
    assert data.read_bytes() == before
    fifo = _fifo(tmp_path / "o.npz")
    code = main(["solve", str(data), "--out", str(fifo)])
    one_line_error(code, capsys.readouterr().err, "--out", "a FIFO")
    _assert_fifo(fifo)


# -- simulate -------------------------------------------------------------------------

def test_simulate_refuses_to_write_over_its_plant(tmp_path: Path,
                                                  capsys: pytest.CaptureFixture[str]) -> None:
    from lsbench.control import default_plant

    plant = default_plant().save(tmp_path / "plant.npz")
    before = Path(plant).read_bytes()
    code = main(["simulate", "--model", "reduced", "--plant", str(plant), "--horizon", "1",
                 "--out", str(plant)])
    one_line_error(code, capsys.readouterr().err, "--out", "--plant")
    assert Path(plant).read_bytes() == before


def test_simulate_refuses_one_path_for_out_and_plot(tmp_path: Path,
                                                    capsys: pytest.CaptureFixture[str]) -> None:
    path = tmp_path / "x.png"
    code = main(["simulate", "--model", "reduced", "--horizon", "1", "--out", str(path),
                 "--plot", str(path)])
    one_line_error(code, capsys.readouterr().err, "--plot", "--out")
    assert not path.exists()


def test_simulate_refuses_an_output_inside_the_checkpoint_it_reads(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    checkpoint = tmp_path / "ck"
    checkpoint.mkdir()
    code = main(["simulate", "--approximator", "krr-laplace", "--checkpoint", str(checkpoint),
                 "--out", str(checkpoint / "state.npz")])
    one_line_error(code, capsys.readouterr().err, "--out", "--checkpoint")


# -- fit and run's checkpoint folders -------------------------------------------------

@pytest.fixture
def no_training(monkeypatch: pytest.MonkeyPatch) -> None:
    """Fail the test if anything is trained: these paths are refused before."""
    import lsbench.approximator as approximator

    def refuse(*args: object, **kwargs: object) -> None:
        raise AssertionError("trained before the output path was checked")

    monkeypatch.setattr(approximator, "fit_approximator", refuse)


def test_fit_refuses_an_existing_file_as_out_before_training(
        tmp_path: Path, no_training: None, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "ck"
    out.write_text("keep me\n")
    code = main(["fit", "krr-laplace", "--budget", "test", "--data", str(tmp_path / "d"),
                 "--out", str(out)])
    one_line_error(code, capsys.readouterr().err, "--out", "not a folder")
    assert out.read_text() == "keep me\n"
    blocked = tmp_path / "ck2"
    blocked.mkdir()
    (blocked / "krr-laplace").write_text("keep me\n")
    code = main(["fit", "krr-laplace", "--budget", "test", "--data", str(tmp_path / "d"),
                 "--out", str(blocked)])
    one_line_error(code, capsys.readouterr().err, "--out", "not a folder")


def test_fit_refuses_a_train_file_inside_the_checkpoint_it_replaces(
        tmp_path: Path, no_training: None, capsys: pytest.CaptureFixture[str]) -> None:
    target = tmp_path / "ck" / "krr-laplace" / "seed-0"
    target.mkdir(parents=True)
    train = target / "train.npz"
    train.write_bytes(b"data")
    code = main(["fit", "krr-laplace", "--budget", "test", "--data", str(tmp_path / "d"),
                 "--train", str(train), "--out", str(tmp_path / "ck")])
    one_line_error(code, capsys.readouterr().err, "--out", "--train")
    assert train.read_bytes() == b"data"


def test_run_refuses_a_file_as_checkpoint_folder_before_any_cell(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    checkpoints = tmp_path / "ck"
    checkpoints.write_text("keep me\n")
    store = tmp_path / "s.sqlite"
    code = main(["run", "--suite", str(TINY), "--store", str(store), "--in-process",
                 "--quiet", "--reuse-checkpoints", str(checkpoints)])
    one_line_error(code, capsys.readouterr().err, "--reuse-checkpoints", "not a folder")
    assert not store.exists() and checkpoints.read_text() == "keep me\n"


def test_an_input_inside_a_written_folder_is_named(tmp_path: Path) -> None:
    (tmp_path / "out" / "tiny").mkdir(parents=True)
    store = tmp_path / "out" / "tiny" / "s.sqlite"
    store.write_bytes(b"")
    with pytest.raises(InputError, match="--store"):
        check_output_folder(tmp_path / "out", "--out", inputs=[("--store", store)],
                            written=[tmp_path / "out" / "tiny"])
    check_output_folder(tmp_path / "out", "--out", inputs=[("--store", store)],
                        written=[tmp_path / "out" / "other"])
