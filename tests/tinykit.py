"""The tutorial's tiny suite run and exported once: what the contribution tests check."""

from __future__ import annotations

from pathlib import Path

import lsbench
from lsbench.cli import main

ROOT = Path(__file__).resolve().parents[1]
TINY = ROOT / "docs" / "tutorial" / "tiny.json"


def export_tiny(folder: Path) -> dict[str, Path]:
    """Run the tiny suite into ``folder / "s.sqlite"`` and export it (its definition
    embedded) to ``folder / "tiny.json"``: the store and the file."""
    store = folder / "s.sqlite"
    assert lsbench.run_suite(TINY, store=store, in_process=True).exit_code == 0
    assert main(["export", "--suite", str(TINY), "--store", str(store), "--out",
                 str(folder / "tiny.json")]) == 0
    return {"store": store, "file": folder / "tiny.json"}
