"""A torch core with complex parameters and a non-tensor ``state_dict`` entry, as
neuraloperator's FNO has: the base class keeps it complex, trains, restores its best
epoch, saves, loads, and passes the conformance kit. Runs without neuraloperator."""

from __future__ import annotations

import warnings
from typing import Any, ClassVar

import numpy as np
import pytest

torch = pytest.importorskip("torch", reason="the learned extra (torch) is not installed")

from lsbench.grid import AgeGrid  # noqa: E402
from lsbench.learned.base import LearnedOptions, TorchApproximator  # noqa: E402
from lsbench.learned.budgets import TrainBudget  # noqa: E402
from lsbench.learned.model import NormalisedModel, cast_module  # noqa: E402
from lsbench.testing import check_approximator  # noqa: E402


class _SpectralCore(torch.nn.Module):
    """(B, 2, n) -> (B,): a complex mode mixing on the rfft, then a real head; its
    state_dict carries a dict ``_metadata`` at the top, as neuraloperator's does."""

    def __init__(self, modes: int = 4) -> None:
        super().__init__()
        self.modes = modes
        self.weight = torch.nn.Parameter(
            torch.complex(torch.rand(2, 2, modes), torch.rand(2, 2, modes)) / 4)
        self.head = torch.nn.Linear(2 * modes, 1)
        self.register_buffer("in_mean", torch.zeros(1, 2, 1, dtype=torch.float64))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        spectrum = torch.fft.rfft(x - self.in_mean, dim=-1)[..., : self.modes]
        # A matrix product, not an elementwise one: it refuses mixed dtypes, as torch's
        # einsum in neuraloperator's spectral convolution does.
        mixed = torch.matmul(spectrum.permute(2, 0, 1), self.weight.permute(2, 0, 1))
        features = torch.fft.irfft(mixed.permute(1, 2, 0), n=2 * self.modes, dim=-1)
        return self.head(features.mean(dim=1)).squeeze(-1)

    def state_dict(self, *args: Any, **kwargs: Any) -> dict[str, Any]:  # type: ignore[override]
        state = super().state_dict(*args, **kwargs)
        state["_metadata"] = {"modes": self.modes, "_name": "SpectralCore"}
        return state


class _Options(LearnedOptions):
    pass


class ComplexCore(TorchApproximator):
    name: ClassVar[str] = "complex-core"
    version: ClassVar[str] = "1"
    Options: ClassVar[type[_Options]] = _Options
    budgets: ClassVar[dict[str, TrainBudget]] = {
        "test": TrainBudget(train_size=32, epochs=3, batch_size=16, patience=2),
        "quick": TrainBudget(train_size=64, epochs=3, batch_size=16, patience=2),
        "paper": TrainBudget(train_size=64, epochs=3, batch_size=16, patience=2)}
    # float64: float32 matrix products may differ with the batch size by more than the
    # kit's batch-invariance tolerance.
    test_options: ClassVar[dict[str, Any]] = {"budget": "test", "dtype": "float64"}

    def _encode(self, k: Any, mu: Any, grid: AgeGrid) -> Any:
        return (torch.stack([mu, k], dim=1),), torch.zeros(k.shape[0], dtype=torch.float64)

    def _make_core(self, grid: AgeGrid, inputs: Any) -> Any:
        core = _SpectralCore()
        if inputs is not None:
            core.in_mean.copy_(inputs[0].mean(dim=(0, 2), keepdim=True))
        return core


def _data() -> Any:
    from types import SimpleNamespace

    from lsbench.data.datasets import load_split
    from lsbench.plugins import get_registry

    splits = get_registry().splits()
    return SimpleNamespace(train=load_split("test", size=24, seed=0, splits=splits),
                           val=load_split("test", size=12, seed=1, splits=splits))


@pytest.mark.parametrize(("dtype", "complex_dtype"),
                         [("float64", "complex128"), ("float32", "complex64")])
def test_cast_keeps_complex_parameters_complex(dtype: str, complex_dtype: str) -> None:
    real = getattr(torch, dtype)
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # torch's "Casting complex values to real" warning
        model = NormalisedModel(_SpectralCore(), None).cast(real)
    assert model.core.weight.dtype == getattr(torch, complex_dtype)
    assert model.core.head.weight.dtype == real
    assert model.core.weight.imag.abs().sum() > 0


def test_cast_module_leaves_integer_buffers() -> None:
    module = torch.nn.Module()
    module.register_buffer("count", torch.arange(3))
    cast_module(module, torch.float64)
    assert module.count.dtype == torch.int64


def test_state_dict_holds_tensors_only_and_loads_a_library_one() -> None:
    model = NormalisedModel(_SpectralCore(), None)
    state = model.state_dict()
    assert "_metadata" not in state
    assert all(isinstance(v, torch.Tensor) for v in state.values())
    raw = torch.nn.Module.state_dict(model)  # what the core itself adds
    assert isinstance(raw["_metadata"], dict)
    NormalisedModel(_SpectralCore(), None).load_state_dict(raw)  # no "Unexpected key(s)"


@pytest.mark.parametrize("dtype", ["float64", "float32"])
def test_fit_restore_save_load_with_a_complex_core(tmp_path: Any, dtype: str) -> None:
    data = _data()
    with warnings.catch_warnings():
        warnings.simplefilter("error", category=UserWarning)
        approx = ComplexCore(budget="test", dtype=dtype).fit(data.train, val=data.val)
    assert approx.history is not None and approx.history.val_loss
    test = data.val
    before = approx.predict(test.k, test.mu, test.a)
    assert before.dtype == np.float64 and np.isfinite(before).all()
    approx.save(tmp_path / "ckpt")
    loaded = ComplexCore.load(tmp_path / "ckpt")
    assert loaded._require_fitted().core.weight.is_complex()
    np.testing.assert_allclose(loaded.predict(test.k, test.mu, test.a), before, rtol=1e-6,
                               atol=1e-9)


def test_conformance_kit_passes_on_a_complex_core() -> None:
    failed = [(r.check, r.error) for r in check_approximator(ComplexCore) if not r.passed]
    assert failed == []


def test_check_table_prints_a_multiline_error_readably(monkeypatch: Any,
                                                        capsys: Any) -> None:
    from lsbench.cli import check as check_cli
    from lsbench.cli import main
    from lsbench.testing import CheckResult

    error = ('RuntimeError: Error(s) in loading state_dict for NormalisedModel:\n'
             '\tUnexpected key(s) in state_dict: "_metadata". ')
    monkeypatch.setattr(check_cli, "_results", lambda args: (
        "complex-core", [CheckResult("complex-core", "check_save_load", False, error, None)]))
    assert main(["check", "complex-core", "--format", "table"]) == 1
    out = capsys.readouterr().out
    assert "\\x0a" not in out and "\\x09" not in out
    assert 'Unexpected key(s) in state_dict: "_metadata"' in " ".join(out.split())
