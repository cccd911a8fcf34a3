"""Atomic writes are durable: the new file's data are on the disk before its name
replaces the old one, and the folder's entry is flushed after the rename."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pytest

from lsbench.atomic import atomic_path, write_atomic


@pytest.fixture
def events(monkeypatch: pytest.MonkeyPatch) -> list[tuple[str, int]]:
    """fsyncs (the inode flushed) and renames (the inode renamed), in order."""
    seen: list[tuple[str, int]] = []
    fsync, replace = os.fsync, os.replace

    def record_fsync(fd: int) -> None:
        seen.append(("fsync", os.fstat(fd).st_ino))
        fsync(fd)

    def record_replace(src: str | os.PathLike[str], dst: str | os.PathLike[str]) -> None:
        seen.append(("replace", os.stat(src).st_ino))
        replace(src, dst)

    monkeypatch.setattr(os, "fsync", record_fsync)
    monkeypatch.setattr(os, "replace", record_replace)
    return seen


def test_write_atomic_flushes_the_file_then_renames_then_flushes_the_folder(
        tmp_path: Path, events: list[tuple[str, int]]) -> None:
    target = tmp_path / "board" / "README.md"
    write_atomic(target, "old")
    events.clear()
    write_atomic(target, "new board")
    assert target.read_text() == "new board"
    new, folder = target.stat().st_ino, target.parent.stat().st_ino
    assert events == [("fsync", new), ("replace", new), ("fsync", folder)]


def test_a_file_written_by_another_library_is_flushed_too(
        tmp_path: Path, events: list[tuple[str, int]]) -> None:
    target = tmp_path / "data.npz"
    with atomic_path(target, suffix=".npz") as tmp:
        np.savez(tmp, x=np.arange(3.0))
    assert [kind for kind, _ in events] == ["fsync", "replace", "fsync"]
    assert events[0][1] == target.stat().st_ino
    with np.load(target) as data:
        np.testing.assert_array_equal(data["x"], np.arange(3.0))


def test_a_failed_write_flushes_and_renames_nothing(
        tmp_path: Path, events: list[tuple[str, int]]) -> None:
    target = tmp_path / "x.txt"
    with pytest.raises(RuntimeError), atomic_path(target) as tmp:
        tmp.write_text("half")
        raise RuntimeError("boom")
    assert events == [] and not target.exists() and list(tmp_path.iterdir()) == []
