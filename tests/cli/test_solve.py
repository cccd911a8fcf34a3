"""`lsbench solve`: output files, JSON summary, and one-line errors with exit code 2."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from lsbench import lotka_sharpe
from lsbench.cli import main
from lsbench.data.families import sample_paper_family
from lsbench.grid import age_grid


@pytest.fixture
def data(tmp_path: Path) -> Path:
    grid = age_grid()
    sample = sample_paper_family(20, 5, grid)
    path = tmp_path / "data.npz"
    np.savez(path, a=grid.a, k=sample.k, mu=sample.mu)
    return path


def test_solve_writes_zeta_and_prints_json(
    data: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "out.npz"
    assert main(["solve", str(data), "--out", str(out), "--json"]) == 0
    report = json.loads(capsys.readouterr().out)
    with np.load(data) as d, np.load(out) as o:
        expected = lotka_sharpe(d["k"], d["mu"], d["a"])
        assert np.array_equal(o["zeta"], expected)
        assert o["R0"].shape == (20,)
    assert report["count"] == 20 and report["n"] == 501
    assert report["zeta_min"] == pytest.approx(expected.min(), abs=0)
    assert report["residual_max"] <= 1e-13


def test_solve_accepts_a_single_profile(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    a = age_grid().a
    path = tmp_path / "one.npz"
    np.savez(path, a=a, k=np.full(a.size, 0.5), mu=np.full(a.size, 0.1))
    assert main(["solve", str(path)]) == 0
    text = capsys.readouterr().out
    assert "solved 1 profiles" in text and "1 declining" in text


@pytest.mark.parametrize(
    ("arrays", "words"),
    [
        ({"a": np.linspace(0, 1, 11), "k": -np.ones(11), "mu": np.ones(11)},
         ["k has a negative value", "index 0"]),
        ({"a": np.linspace(0, 1, 11), "k": np.ones(11)}, ["lacks mu"]),
        ({"a": np.linspace(0, 1, 11) ** 2, "k": np.ones(11), "mu": np.ones(11)},
         ["not uniform"]),
        ({"a": np.linspace(0, 1, 11), "k": np.ones((2, 2, 11)), "mu": np.ones(11)},
         ["(n,) or (B, n)"]),
    ],
)
def test_bad_data_is_one_line_and_exit_2(
    tmp_path: Path, arrays: dict[str, np.ndarray], words: list[str]
) -> None:
    path = tmp_path / "bad.npz"
    np.savez(path, **arrays)
    result = subprocess.run(
        [sys.executable, "-m", "lsbench.cli", "solve", str(path)],
        capture_output=True, text=True, check=False,
    )
    assert result.returncode == 2
    assert "Traceback" not in result.stderr
    assert len(result.stderr.strip().splitlines()) == 1
    for word in words:
        assert word in result.stderr


def test_missing_and_corrupt_files_exit_2(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    assert main(["solve", str(tmp_path / "nope.npz")]) == 2
    corrupt = tmp_path / "corrupt.npz"
    corrupt.write_bytes(b"not a zip file")
    assert main(["solve", str(corrupt)]) == 2
    err = capsys.readouterr().err
    assert "no such file" in err and "not a readable .npz" in err


def test_usage_errors_exit_2() -> None:
    with pytest.raises(SystemExit) as info:
        main(["solve"])
    assert info.value.code == 2
