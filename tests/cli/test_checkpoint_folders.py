"""One checkpoint folder convention: ``lsbench evaluate NAME --checkpoint DIR`` reads the
folder ``lsbench fit NAME --out DIR`` wrote (``DIR/NAME/seed-<seed>/``,
``--checkpoint-seed`` choosing), as well as the checkpoint's own folder."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from lsbench.cli import main
from lsbench.errors import InputError
from lsbench.execution.fitting import checkpoint_leaf, checkpoint_path
from lsbench.plugins import clear_registry_cache
from lsbench.testing import tiny_labelled_set


@pytest.fixture(autouse=True)
def _isolated(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Any:
    monkeypatch.setenv("LSBENCH_DATA", str(tmp_path / "data"))
    monkeypatch.delenv("LSBENCH_PLUGINS", raising=False)
    clear_registry_cache()
    yield
    clear_registry_cache()


def _cases(tmp_path: Path) -> Path:
    data = tiny_labelled_set(8)
    path = tmp_path / "cases.npz"
    np.savez(path, a=data.a, k=data.k, mu=data.mu, zeta=data.zeta)
    return path


def _evaluate(capsys: pytest.CaptureFixture[str], *argv: str) -> tuple[int, Any, str]:
    code = main(["evaluate", "krr-laplace", *argv, "--json"])
    out = capsys.readouterr()
    return code, (json.loads(out.out) if code == 0 else None), out.err


def _fit(tmp_path: Path, out: Path, seed: int) -> None:
    assert main(["fit", "krr-laplace", "--budget", "test", "--data", str(tmp_path / "data"),
                 "--out", str(out), "--data-seed", str(seed), "--quiet", "--json"]) == 0


def test_evaluate_reads_the_folder_fit_out_wrote(tmp_path: Path,
                                                capsys: pytest.CaptureFixture[str]) -> None:
    out, cases = tmp_path / "ck", _cases(tmp_path)
    _fit(tmp_path, out, 0)
    _fit(tmp_path, out, 1)
    capsys.readouterr()
    code, from_folder, err = _evaluate(capsys, "--checkpoint", str(out), "--data", str(cases))
    assert code == 0, err
    leaf = checkpoint_path(out, "krr-laplace", 0)
    code, from_leaf, err = _evaluate(capsys, "--checkpoint", str(leaf), "--data", str(cases))
    assert code == 0, err
    assert from_folder == from_leaf and from_folder["count"] == 8
    code, seed_one, err = _evaluate(capsys, "--checkpoint", str(out), "--checkpoint-seed", "1",
                                    "--data", str(cases))
    assert code == 0, err
    code, seed_one_leaf, _ = _evaluate(capsys, "--checkpoint",
                                       str(checkpoint_path(out, "krr-laplace", 1)),
                                       "--data", str(cases))
    assert seed_one == seed_one_leaf


def test_a_missing_seed_names_the_seeds_there(tmp_path: Path,
                                              capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "ck"
    checkpoint_path(out, "krr-laplace", 0).mkdir(parents=True)
    code, _, err = _evaluate(capsys, "--checkpoint", str(out), "--checkpoint-seed", "3",
                             "--data", str(_cases(tmp_path)))
    assert code == 2 and len(err.strip().splitlines()) == 1
    assert "has no krr-laplace/seed-3 (seeds there: seed-0)" in err


def test_another_approximators_folder_is_named(tmp_path: Path) -> None:
    out = tmp_path / "ck"
    checkpoint_path(out, "fno", 0).mkdir(parents=True)
    with pytest.raises(InputError, match="holds checkpoints of fno, not of krr-laplace"):
        checkpoint_leaf(out, "krr-laplace")


def test_a_leaf_folder_is_used_as_it_is(tmp_path: Path) -> None:
    leaf = tmp_path / "my-checkpoint"
    leaf.mkdir()
    (leaf / "state.json").write_text("{}")
    assert checkpoint_leaf(leaf, "krr-laplace") == leaf
    assert checkpoint_leaf(tmp_path / "ck", "krr-laplace", None) == tmp_path / "ck"


def test_seed_without_a_checkpoint_is_refused(tmp_path: Path,
                                              capsys: pytest.CaptureFixture[str]) -> None:
    code = main(["evaluate", "newton", "--checkpoint-seed", "1", "--data",
                 str(_cases(tmp_path))])
    assert code == 2 and "--checkpoint-seed picks a checkpoint" in capsys.readouterr().err


def test_simulate_reads_the_folder_fit_out_wrote(tmp_path: Path,
                                                capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "ck"
    _fit(tmp_path, out, 1)
    capsys.readouterr()
    base = ["simulate", "--approximator", "krr-laplace", "--model", "reduced",
            "--horizon", "0.5", "--json"]
    assert main([*base, "--checkpoint", str(out), "--checkpoint-seed", "1"]) == 0
    from_folder = json.loads(capsys.readouterr().out)
    assert main([*base, "--checkpoint", str(checkpoint_path(out, "krr-laplace", 1))]) == 0
    assert json.loads(capsys.readouterr().out) == from_folder
    assert main([*base, "--checkpoint", str(out)]) == 2  # seed 0 was never fitted
    assert "seeds there: seed-1" in capsys.readouterr().err
