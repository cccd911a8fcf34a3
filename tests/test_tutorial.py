"""docs/tutorial.md runs: every command, in order, prints what the page shows."""

from __future__ import annotations

import importlib.util
import shutil
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
spec = importlib.util.spec_from_file_location("run_tutorial", ROOT / "scripts" / "run_tutorial.py")
assert spec is not None and spec.loader is not None
tutorial = importlib.util.module_from_spec(spec)
spec.loader.exec_module(tutorial)


@pytest.mark.skipif(shutil.which("bash") is None, reason="the tutorial's commands are bash")
def test_the_tutorial_prints_what_it_shows() -> None:
    results = tutorial.run_tutorial()
    assert len(results) >= 10
    for command, documented, actual in results:
        assert tutorial.normalise(actual) == tutorial.normalise(documented), command


def test_the_normalisation_keeps_values_and_drops_timings() -> None:
    a = "x  0.0959  251 µs  1.84e+05/s  (1.4 s)  0.07  378 KiB"
    b = "x 0.0959 92.4 µs 3.2e+05/s (0.2 s) 1.01 1.18 MiB"
    assert tutorial.normalise(a) == tutorial.normalise(b)
    assert tutorial.normalise("0.0959") != tutorial.normalise("0.0958")
