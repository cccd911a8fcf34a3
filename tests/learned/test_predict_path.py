"""The torch predict path: inference mode, one intra-op thread for small batches, and grid
constants that a later gradient can still use when predict built them first."""

from __future__ import annotations

from typing import Any, ClassVar

import numpy as np
import pytest

pytest.importorskip("torch", reason="the learned extra (torch) is not installed")

import torch

from lsbench.grid import AgeGrid
from lsbench.learned.base import SMALL_BATCH, TorchApproximator
from lsbench.learned.budgets import TrainBudget
from lsbench.learned.features import constant_cache
from lsbench.testing import tiny_labelled_set

TRAIN = tiny_labelled_set(size=16, n=41)


class _Recording(torch.nn.Module):
    """Mean of each profile times a weight; records the mode and threads of each call."""

    calls: ClassVar[list[tuple[bool, int]]] = []

    def __init__(self) -> None:
        super().__init__()
        self.weight = torch.nn.Parameter(torch.ones(2))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        self.calls.append((torch.is_inference_mode_enabled(), torch.get_num_threads()))
        return x.mean(dim=-1) @ self.weight


class Recording(TorchApproximator):
    name = "recording"
    version = "1"
    budgets: ClassVar[dict[str, TrainBudget]] = {
        "test": TrainBudget(train_size=16, epochs=1, batch_size=8)}

    def _encode(self, k: Any, mu: Any, grid: AgeGrid) -> Any:
        return (torch.stack([mu, k], dim=1),), torch.zeros(k.shape[0], dtype=torch.float64)

    def _make_core(self, grid: AgeGrid, inputs: Any) -> Any:
        return _Recording()


def _predict_calls(model: Recording, rows: int) -> list[tuple[bool, int]]:
    _Recording.calls.clear()
    k = np.repeat(TRAIN.k[:1], rows, axis=0)
    mu = np.repeat(TRAIN.mu[:1], rows, axis=0)
    assert model.predict(k, mu, TRAIN.a).shape == (rows,)
    return list(_Recording.calls)


def test_predict_runs_under_inference_mode() -> None:
    model = Recording(budget="test").fit(TRAIN)
    assert _predict_calls(model, 1) == [(True, 1)]
    assert not torch.is_inference_mode_enabled()


def test_small_batches_predict_on_one_thread(monkeypatch: pytest.MonkeyPatch) -> None:
    before = torch.get_num_threads()
    model = Recording(budget="test").fit(TRAIN)
    model.threads = 2
    assert _predict_calls(model, 1) == [(True, 1)]
    assert _predict_calls(model, SMALL_BATCH) == [(True, 1)]
    assert _predict_calls(model, SMALL_BATCH + 1) == [(True, 2)]
    assert torch.get_num_threads() == before


def test_constant_cache_builds_ordinary_tensors_in_inference_mode() -> None:
    @constant_cache(maxsize=4)
    def ramp(n: int) -> torch.Tensor:
        return torch.linspace(0.0, 1.0, n, dtype=torch.float64)

    with torch.inference_mode():
        first = ramp(5)
    assert not first.is_inference() and ramp(5) is first
    x = torch.ones(5, dtype=torch.float64, requires_grad=True)
    (x * ramp(5)).sum().backward()  # an inference tensor cannot be saved for backward
    assert x.grad is not None and torch.equal(x.grad, first)


@pytest.mark.parametrize("name", ["fno", "deeponet", "laplace-mlp"])
def test_a_grid_first_seen_by_predict_still_trains(name: str) -> None:
    # predict on a grid no fit has used fills the grid constants' caches in inference
    # mode; a fit on that grid afterwards must still differentiate through them.
    from lsbench.plugins import get_registry

    cls = get_registry().get(name)
    model = cls(**cls.test_options).fit(TRAIN)
    other = tiny_labelled_set(size=16, n=37, seed=3)
    model.predict(other.k[:1], other.mu[:1], other.a)
    refit = cls(**cls.test_options).fit(other)
    assert np.isfinite(refit.predict(other.k, other.mu, other.a)).all()


@pytest.mark.parametrize("rows", [None, 1, 3])
def test_a_zero_fertility_profile_is_still_refused(rows: int | None) -> None:
    # as_profile skips the zero-row pass for one profile with a positive maximum only.
    from lsbench.errors import InputError
    from lsbench.validation import as_profile

    k = np.zeros(41) if rows is None else np.repeat(TRAIN.k[:1], rows, axis=0)
    if rows is not None:
        k[-1] = 0.0
    with pytest.raises(InputError, match="k is identically zero"):
        as_profile("k", k, 41, nonzero=True)
    assert as_profile("k", TRAIN.k[0], 41, nonzero=True).shape == (41,)
    model = Recording(budget="test").fit(TRAIN)
    mu = TRAIN.mu[0] if rows is None else np.repeat(TRAIN.mu[:1], rows, axis=0)
    with pytest.raises(InputError, match="k is identically zero"):
        model.predict(k, mu, TRAIN.a)


def test_standardise_inputs_sets_the_buffers_per_layout_and_floors_a_constant() -> None:
    import torch

    from lsbench.learned.features import standardise_inputs

    net = torch.nn.Module()
    net.register_buffer("in_mean", torch.zeros(1, 2, 1, dtype=torch.float64))
    net.register_buffer("in_std", torch.ones(1, 2, 1, dtype=torch.float64))
    x = torch.stack([torch.arange(12.0, dtype=torch.float64).reshape(3, 4),
                     torch.full((3, 4), 5.0, dtype=torch.float64)], dim=1)  # (B, C, n)
    standardise_inputs(net, x, dim=(0, 2))
    assert net.in_mean.flatten().tolist() == [5.5, 5.0]
    assert net.in_std[0, 0, 0].item() == float(x[:, 0].std())
    assert net.in_std[0, 1, 0].item() == 1e-12  # a constant channel: floored, never 0
    flat = torch.nn.Module()
    flat.register_buffer("in_mean", torch.zeros(4, dtype=torch.float64))
    flat.register_buffer("in_std", torch.ones(4, dtype=torch.float64))
    standardise_inputs(flat, x[:, 0])
    assert flat.in_mean.tolist() == x[:, 0].mean(dim=0).tolist()
