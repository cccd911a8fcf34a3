"""The ``device`` option of the learned approximators (CPU-only checks)."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from lsbench_plugins.laplace_mlp import LaplaceMLP

from lsbench.data.families import sample_paper_family
from lsbench.errors import InputError
from lsbench.execution.plan import effective_options
from lsbench.grid import age_grid
from lsbench.learned.base import resolve_device
from lsbench.operators import lotka_sharpe
from lsbench.suites import load_suite


class _Split:
    def __init__(self, size: int, seed: int) -> None:
        grid = age_grid(1.0, 51)
        draw = sample_paper_family(size, seed, grid)
        self.a, self.k, self.mu = grid.a, draw.k, draw.mu
        self.zeta = lotka_sharpe(draw.k, draw.mu, grid)
        self.content_hash = f"device-{size}-{seed}"


SPLITS = {"train": _Split(32, 1), "test": _Split(8, 2)}

TINY = dict(LaplaceMLP.test_options)


def test_auto_is_the_cpu_without_cuda(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(torch.cuda, "is_available", lambda: False)
    assert resolve_device("auto") == torch.device("cpu")
    model = LaplaceMLP(**TINY, device="auto").fit(SPLITS["train"])
    assert model.device_name == "cpu"
    out = model.predict(SPLITS["test"].k[:2], SPLITS["test"].mu[:2], SPLITS["test"].a)
    assert out.dtype == np.float64 and out.shape == (2,)


def test_cuda_without_cuda_is_a_one_line_input_error(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(torch.cuda, "is_available", lambda: False)
    with pytest.raises(InputError, match="device 'cuda'") as info:
        LaplaceMLP(**TINY, device="cuda").fit(SPLITS["train"])
    assert "\n" not in str(info.value) and info.value.argument == "device"


def test_a_checkpoint_loads_onto_the_device_of_its_options(tmp_path) -> None:
    model = LaplaceMLP(**TINY, device="cpu").fit(SPLITS["train"])
    model.save(tmp_path / "m")
    loaded = LaplaceMLP.load(tmp_path / "m")
    assert loaded.device == torch.device("cpu")
    test = SPLITS["test"]
    np.testing.assert_array_equal(loaded.predict(test.k, test.mu, test.a),
                                  model.predict(test.k, test.mu, test.a))


def test_the_suite_fills_the_device_option() -> None:
    suite = load_suite("quick").model_copy(update={"budget": load_suite("quick").budget
                                                   .model_copy(update={"device": "auto"})})
    options = effective_options(LaplaceMLP, suite.approximator("laplace-mlp"), suite, 0)
    assert options["device"] == "auto"


def test_predict_sees_a_new_grid_and_rejects_a_bad_one() -> None:
    model = LaplaceMLP(**TINY).fit(SPLITS["train"])
    test = SPLITS["test"]
    first = model.predict(test.k[:1], test.mu[:1], test.a)
    again = model.predict(test.k[:1], test.mu[:1], np.array(test.a))  # same values, new array
    np.testing.assert_array_equal(first, again)
    bad = np.array(test.a)
    bad[3] += 1e-3
    with pytest.raises(InputError):
        model.predict(test.k[:1], test.mu[:1], bad)
