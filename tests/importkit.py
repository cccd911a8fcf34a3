"""Shared by the import tests: a published file tampered with, and its import refused."""

from __future__ import annotations

import json
from collections.abc import Callable
from pathlib import Path
from typing import Any

import pytest

from lsbench.cli import main
from lsbench.storage.store import Store


def tampered(source: Path, target: Path, change: Callable[[Any], Any]) -> Path:
    """``source``'s JSON passed through ``change`` (which edits it in place), at ``target``."""
    data = json.loads(source.read_text())
    change(data)
    target.write_text(json.dumps(data))
    return target


def refused(path: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> str:
    """The one-line error of an import of ``path`` refused (exit 2, nothing stored)."""
    store = tmp_path / "target.sqlite"
    assert main(["import", str(path), "--store", str(store)]) == 2
    err = capsys.readouterr().err
    assert "Traceback" not in err and len(err.strip().splitlines()) == 1, err
    if store.exists():
        with Store(store, readonly=True) as s:
            assert s.count_cells() == 0
    return err
