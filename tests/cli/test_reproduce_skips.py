"""`lsbench reproduce`: says how many rows it checked and skipped, fails on a skip unless
--allow-skip, copies only a checkpoint's regular files and leaves no scratch folder,
SIGTERM included. Uses reprokit's tiny board (krr-laplace ships seed 0 only)."""

from __future__ import annotations

import os
import shutil
import signal
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path

import pytest
import reprokit

from lsbench.cli import main
from lsbench.errors import InputError
from lsbench.execution.reproduce import checkpoint_files

SEED0 = Path("checkpoints") / "krr-laplace" / "seed-0"
# The tiny board's fixtures (made once per module), copies of it, its data: reprokit's.
data_dir = reprokit.data_dir
_data = reprokit._data
board = reprokit.board
copy_board = reprokit.copy_board


def run(folder: Path, *flags: str) -> int:
    return main(["reproduce", str(folder), "--in-process", "--quiet", "--format", "md",
                 "--task", "accuracy", *flags])


def test_a_skipped_row_fails_unless_allowed_and_the_first_line_counts_them(
        copy_board: Callable[..., Path], capsys: pytest.CaptureFixture[str]) -> None:
    folder = copy_board()
    assert run(folder) == 1
    first = capsys.readouterr().out.splitlines()[0]
    assert first.startswith(f"reproduce {folder}: 3 rows checked, 1 skipped")
    assert "krr-laplace seed 1" in first and "--allow-skip" in first
    assert run(folder, "--allow-skip") == 0
    assert "accepted (--allow-skip)" in capsys.readouterr().out.splitlines()[0]


def test_nothing_skipped_exits_0_without_the_flag(
        copy_board: Callable[..., Path], capsys: pytest.CaptureFixture[str]) -> None:
    folder = copy_board()
    assert run(folder, "--approximator", "chebyshev", "--approximator", "newton") == 0
    assert capsys.readouterr().out.splitlines()[0] == (
        f"reproduce {folder}: 2 rows checked, 0 skipped")


def _one_line_refusal(folder: Path, capsys: pytest.CaptureFixture[str], what: str) -> None:
    assert run(folder, "--allow-skip") == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and what in err and "Traceback" not in err, err


def test_a_link_in_a_checkpoint_is_refused_not_followed(
        copy_board: Callable[..., Path], capsys: pytest.CaptureFixture[str],
        tmp_path: Path) -> None:
    outside = tmp_path / "outside.txt"
    outside.write_text("not a checkpoint")
    folder = copy_board()
    (folder / SEED0 / "x").symlink_to(outside)
    _one_line_refusal(folder, capsys, "is a symbolic link: refused")


def test_a_fifo_in_a_checkpoint_is_refused_in_one_line(
        copy_board: Callable[..., Path], capsys: pytest.CaptureFixture[str]) -> None:
    folder = copy_board()
    os.mkfifo(folder / SEED0 / "pipe")
    _one_line_refusal(folder, capsys, "is a FIFO: refused")


def test_a_checkpoint_folder_that_is_a_link_is_refused(
        copy_board: Callable[..., Path], capsys: pytest.CaptureFixture[str],
        tmp_path: Path) -> None:
    folder = copy_board()
    elsewhere = tmp_path / "elsewhere"
    shutil.move(folder / SEED0, elsewhere)
    (folder / SEED0).symlink_to(elsewhere, target_is_directory=True)
    _one_line_refusal(folder, capsys, "is a symbolic link: refused")


def test_of_a_manifest_checkpoint_only_the_files_it_names_are_copied(tmp_path: Path) -> None:
    from lsbench.learned.checkpoints import MANIFEST, WEIGHTS

    (tmp_path / MANIFEST).write_text("{}")
    (tmp_path / WEIGHTS).write_bytes(b"w")
    (tmp_path / ".lsbench-run").write_text("written by lsbench run")
    (tmp_path / "zero").symlink_to("/dev/zero")  # not named by the manifest: left alone
    assert checkpoint_files(tmp_path) == [MANIFEST, WEIGHTS]
    (tmp_path / WEIGHTS).unlink()
    (tmp_path / WEIGHTS).symlink_to("/dev/zero")
    with pytest.raises(InputError, match=r"weights\.pt is a symbolic link"):
        checkpoint_files(tmp_path)


def _scratch(root: Path) -> list[Path]:
    return sorted(root.glob("lsbench-reproduce-*"))


def test_sigterm_leaves_no_scratch_folder(copy_board: Callable[..., Path], tmp_path: Path,
                                          data_dir: Path) -> None:
    folder = copy_board()
    temporary = tmp_path / "tmp"
    temporary.mkdir()
    env = {**os.environ, "TMPDIR": str(temporary), "LSBENCH_DATA": str(data_dir)}
    process = subprocess.Popen(
        [sys.executable, "-m", "lsbench.cli", "reproduce", str(folder), "--in-process",
         "--quiet", "--allow-skip"], env=env, stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE, text=True)
    deadline = time.monotonic() + 60
    while not _scratch(temporary) and process.poll() is None and time.monotonic() < deadline:
        time.sleep(0.02)
    assert _scratch(temporary), "the reproduction ended before its scratch folder was seen"
    time.sleep(0.3)  # into the cells
    process.send_signal(signal.SIGTERM)
    _, err = process.communicate(timeout=60)
    assert process.returncode == 128 + signal.SIGTERM, err
    assert _scratch(temporary) == []
