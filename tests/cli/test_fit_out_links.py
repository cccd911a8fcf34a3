"""``lsbench fit --out DIR`` never writes through a link out of DIR, as ``run`` refuses."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

from lsbench.cli import main


@pytest.fixture
def no_training(monkeypatch: pytest.MonkeyPatch) -> None:
    """Fail the test if anything is trained: the path is refused before."""
    import lsbench.approximator as approximator

    def refuse(*args: object, **kwargs: object) -> None:
        raise AssertionError("trained before the output path was checked")

    monkeypatch.setattr(approximator, "fit_approximator", refuse)


@pytest.mark.parametrize("link", ["krr-laplace", "krr-laplace/seed-0"])
def test_fit_refuses_a_checkpoint_folder_linking_out_of_out(
        tmp_path: Path, no_training: None, capsys: pytest.CaptureFixture[str],
        link: str) -> None:
    outside = tmp_path / "elsewhere"
    outside.mkdir()
    (outside / "keep.txt").write_text("keep me\n")
    out = tmp_path / "ck"
    (out / link).parent.mkdir(parents=True, exist_ok=True)
    os.symlink(outside, out / link)
    code = main(["fit", "krr-laplace", "--budget", "test", "--data", str(tmp_path / "d"),
                 "--out", str(out)])
    err = capsys.readouterr().err
    assert code == 2, err
    assert "Traceback" not in err and len(err.strip().splitlines()) == 1, err
    assert "--out" in err and "outside" in err and str(outside) in err
    assert sorted(p.name for p in outside.iterdir()) == ["keep.txt"]


def test_fit_accepts_a_link_that_stays_inside_out(tmp_path: Path, no_training: None,
                                                  capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "ck"
    (out / "real").mkdir(parents=True)
    os.symlink(out / "real", out / "krr-laplace")
    code = main(["fit", "krr-laplace", "--budget", "test", "--data", str(tmp_path / "d"),
                 "--out", str(out)])
    assert code == 3 and "trained before the output path was checked" in capsys.readouterr().err
