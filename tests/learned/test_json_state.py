"""JsonStateMixin: one JSON file per checkpoint, read without code, refused when damaged."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from collections.abc import Mapping
from pathlib import Path
from typing import Any, Self

import numpy as np
import pytest
from lsbench_plugins.kernel_ridge import KernelRidgeLaplace
from numpy.typing import ArrayLike, NDArray
from pydantic import Field

from lsbench.approximator import (
    Approximator,
    ApproximatorOptions,
    LabelledSet,
    NotFittedError,
)
from lsbench.errors import InputError
from lsbench.learned.json_state import JSON_STATE_FORMAT, JsonStateMixin
from lsbench.testing import tiny_labelled_set

ROOT = Path(__file__).resolve().parents[2]
KRR_CHECKPOINT = ROOT / "leaderboards" / "paper" / "checkpoints" / "krr-laplace" / "seed-0"


class MeanOptions(ApproximatorOptions):
    shift: float = Field(0.0, description="added to the mean")


class Mean(JsonStateMixin, Approximator):
    """ζ̂ = the training mean of ζ plus ``shift``: the smallest JSON-state model."""

    name = "mean-zeta"
    version = "2"
    kind = "learned"
    Options = MeanOptions
    options: MeanOptions
    state_file = "mean.json"

    def __init__(self, options: ApproximatorOptions | None = None, **kwargs: Any) -> None:
        super().__init__(options, **kwargs)
        self.mean: float | None = None

    @property
    def is_fitted(self) -> bool:
        return self.mean is not None

    def fit(self, train: LabelledSet, *, val: LabelledSet | None = None,
            **kwargs: Any) -> Self:
        self.mean = float(np.mean(train.zeta)) + self.options.shift
        return self

    def predict(self, k: ArrayLike, mu: ArrayLike, a: ArrayLike) -> NDArray[np.float64]:
        if self.mean is None:
            raise NotFittedError("not fitted")
        return np.full(np.shape(k)[0], self.mean)

    def json_state(self) -> dict[str, Any]:
        return {"mean": self.mean}

    def restore_json_state(self, state: Mapping[str, Any]) -> None:
        self.mean = float(state["mean"])


@pytest.fixture
def saved(tmp_path: Path) -> Path:
    Mean(shift=0.1).fit(tiny_labelled_set(16)).save(tmp_path / "ckpt")
    return tmp_path / "ckpt"


def test_importing_the_mixin_imports_no_torch() -> None:
    code = "import lsbench.learned.json_state, sys; assert 'torch' not in sys.modules"
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          timeout=120)
    assert done.returncode == 0, done.stderr


def test_round_trip_predicts_the_same_and_writes_one_json_file(saved: Path) -> None:
    data = tiny_labelled_set(16)
    model = Mean(shift=0.1).fit(data)
    loaded = Mean.load(saved)
    assert loaded.options == model.options and loaded.is_fitted
    np.testing.assert_array_equal(loaded.predict(data.k, data.mu, data.a),
                                  model.predict(data.k, data.mu, data.a))
    assert [p.name for p in saved.iterdir()] == ["mean.json"]
    record = json.loads((saved / "mean.json").read_text())
    assert record == {"format": JSON_STATE_FORMAT, "name": "mean-zeta", "version": "2",
                      "options": {"seed": 0, "shift": 0.1}, "mean": model.mean}
    assert (saved / "mean.json").stat().st_mode & 0o777 == 0o644


def test_saving_an_unfitted_model_is_not_fitted_error(tmp_path: Path) -> None:
    with pytest.raises(NotFittedError, match="mean-zeta is not fitted"):
        Mean().save(tmp_path / "x")
    assert not (tmp_path / "x").exists()


def test_a_failed_replace_keeps_the_previous_file(saved: Path,
                                                  monkeypatch: pytest.MonkeyPatch) -> None:
    before = (saved / "mean.json").read_bytes()

    def refuse(*args: Any) -> None:
        raise OSError("disk full")

    monkeypatch.setattr(os, "replace", refuse)
    with pytest.raises(OSError, match="disk full"):
        Mean(shift=5.0).fit(tiny_labelled_set(16)).save(saved)
    monkeypatch.undo()
    assert (saved / "mean.json").read_bytes() == before
    assert [p.name for p in saved.iterdir()] == ["mean.json"]  # no temporary left


def _rewrite(path: Path, **changes: Any) -> None:
    record = json.loads(path.read_text())
    for key, value in changes.items():
        if value is None:
            del record[key]
        else:
            record[key] = value
    path.write_text(json.dumps(record))


@pytest.mark.parametrize(("damage", "message"), [
    (lambda p: p.unlink(), "no such file"),
    (lambda p: p.write_text('{"name": "mean-'), "Unterminated string"),
    (lambda p: p.write_bytes(b"\xff\xfe"), "codec can't decode"),
    (lambda p: p.write_text("[1, 2]"), "a JSON list, not an object"),
    (lambda p: _rewrite(p, name="other"), "it holds a 'other' approximator"),
    (lambda p: _rewrite(p, version="1"), "it holds version '1' of mean-zeta, this is "
                                         "version '2'"),
    (lambda p: _rewrite(p, format=JSON_STATE_FORMAT + 1), "state format 2; this lsbench "
                                                          "reads formats 1 to 1"),
    (lambda p: _rewrite(p, options=None), "it lacks options"),
    (lambda p: _rewrite(p, mean=None), "it lacks the key 'mean'"),
    (lambda p: _rewrite(p, mean="high"), "could not convert string to float"),
])
def test_a_damaged_checkpoint_is_an_input_error_naming_the_file(
        saved: Path, damage: Any, message: str) -> None:
    damage(saved / "mean.json")
    with pytest.raises(InputError, match=message) as info:
        Mean.load(saved)
    assert str(saved / "mean.json") in str(info.value)
    assert info.value.argument == "checkpoint" and info.value.value == str(saved)


def test_invalid_options_name_the_field(saved: Path) -> None:
    _rewrite(saved / "mean.json", options={"seed": 0, "shift": "far"})
    with pytest.raises(InputError, match="has invalid options: shift") as info:
        Mean.load(saved)
    assert info.value.where == "shift"


def test_a_missing_directory_names_it(tmp_path: Path) -> None:
    with pytest.raises(InputError, match=f"{tmp_path / 'none' / 'mean.json'} is not a "
                                         "readable mean-zeta checkpoint: no such file"):
        Mean.load(tmp_path / "none")


def test_state_keys_may_not_shadow_the_envelope(tmp_path: Path,
                                                monkeypatch: pytest.MonkeyPatch) -> None:
    model = Mean().fit(tiny_labelled_set(16))
    monkeypatch.setattr(model, "json_state", lambda: {"name": "x", "mean": 1.0})
    with pytest.raises(ValueError, match=r"reserved keys \['name'\]"):
        model.save(tmp_path / "c")


def test_a_committed_krr_checkpoint_without_format_loads_and_resaves_its_state(
        tmp_path: Path) -> None:
    original = json.loads((KRR_CHECKPOINT / KernelRidgeLaplace.state_file).read_text())
    assert "format" not in original  # written before the format was recorded
    KernelRidgeLaplace.load(KRR_CHECKPOINT).save(tmp_path)
    again = json.loads((tmp_path / KernelRidgeLaplace.state_file).read_text())
    assert again.pop("format") == 1 and again == original
