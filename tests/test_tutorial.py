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


@pytest.mark.slow  # a whole subprocess run: `make test-slow`, in CI
@pytest.mark.skipif(shutil.which("bash") is None, reason="the tutorial's commands are bash")
def test_the_tutorial_prints_what_it_shows() -> None:
    results = tutorial.run_tutorial()
    assert len(results) >= 14  # the sweep and its compare included
    for command, documented, actual in results:
        assert tutorial.matches(documented, actual), (
            command, tutorial.normalise(documented), tutorial.normalise(actual))


def test_the_tutorial_sweeps_an_option_and_compares_two_configurations() -> None:
    import json

    text = tutorial.TUTORIAL.read_text(encoding="utf-8")
    commands = [m["command"] for m in tutorial.BLOCK.finditer(text)]
    outputs = {m["command"]: m["output"] for m in tutorial.BLOCK.finditer(text)}
    sweep = json.loads((ROOT / "docs" / "tutorial" / "sweep.json").read_text())
    grid = next(a["grid"] for a in sweep["approximators"] if "grid" in a)
    assert grid == {"degree": [8, 16]}
    assert "lsbench run --suite docs/tutorial/sweep.json --quiet" in commands
    compare = next(c for c in commands if c.startswith("lsbench compare --a"))
    assert "'chebyshev[degree=8]'" in compare and "'chebyshev[degree=16]'" in compare
    # Each configuration is a row of its own, and the compare pairs their cases.
    run = outputs["lsbench run --suite docs/tutorial/sweep.json --quiet"]
    assert "chebyshev[degree=8] " in run and "chebyshev[degree=16] " in run
    assert "test/mae" in outputs[compare] and "B better" in outputs[compare]


def test_the_normalisation_keeps_values_and_drops_timings() -> None:
    a = "x  0.0959  251 µs  1.84e+05/s  (1.4 s)  0.07  378 KiB"
    b = "x 0.0959 92.4 µs 3.2e+05/s (0.2 s) 1.01 1.18 MiB"
    assert tutorial.normalise(a) == tutorial.normalise(b)
    assert tutorial.normalise("0.0959") != tutorial.normalise("0.0958")


def test_printed_numbers_match_within_their_rounding_and_not_beyond() -> None:
    # One unit in the last digit is a rounding boundary crossed on another machine.
    assert tutorial.matches("mae 0.0959 [0.0139, 0.0215]", "mae 0.0960 [0.0139, 0.0214]")
    assert not tutorial.matches("mae 0.0959", "mae 0.0962")
    # Rounding-level errors of the label-grade approximators vary with the path.
    assert tutorial.matches("chebyshev 5.80e-14 6.93e-15", "chebyshev 7.12e-14 6.01e-15")
    assert not tutorial.matches("chebyshev 5.80e-14", "chebyshev 5.80e-09")
    # Counts are exact, and so is the text around the numbers.
    assert not tutorial.matches("6 cells: 6 ran", "6 cells: 5 ran")
    assert not tutorial.matches("grid-251 0.0959", "grid-1001 0.0959")
    assert not tutorial.matches("0.0959 ok", "0.0959 failed")
    assert not tutorial.matches("0.0959", "0.0959 0.1")
