"""The shared parts of the learned approximators: exact torch features, training, checkpoints."""

from __future__ import annotations

import json
import math
import pickle
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import torch

from lsbench.data.datasets import BUILTIN_SPLITS, load_split
from lsbench.errors import InputError
from lsbench.grid import age_grid
from lsbench.learned.checkpoints import MANIFEST, WEIGHTS, load_checkpoint, save_checkpoint
from lsbench.learned.features import (
    cumulative_matrix,
    euler_lotka_estimate,
    log_laplace,
    net_maternity,
)
from lsbench.learned.training import TrainBudget, TrainConfig, train_model
from lsbench.operators import survival

DATA = load_split("train", size=16, cache=False, splits=BUILTIN_SPLITS)


def _t(x: np.ndarray) -> torch.Tensor:
    return torch.from_numpy(np.array(x, dtype=np.float64))


# -- exact features ----------------------------------------------------------------------

def test_cumulative_matrix_is_the_grid_quadrature() -> None:
    grid = age_grid(2.0, 37)
    f = np.random.default_rng(0).random((3, 37))
    np.testing.assert_allclose((_t(f) @ cumulative_matrix(grid)).numpy(), grid.cumulative(f),
                               rtol=1e-13, atol=1e-15)


def test_log_laplace_vanishes_at_the_label() -> None:
    grid = DATA.grid
    values = torch.stack([log_laplace(_t(DATA.k[i:i + 1]), _t(DATA.mu[i:i + 1]), grid,
                                      _t(DATA.zeta[i:i + 1])) for i in range(len(DATA))])
    assert float(values.abs().max()) < 1e-12
    maternity = net_maternity(_t(DATA.k), _t(DATA.mu), grid).numpy()
    np.testing.assert_allclose(maternity, DATA.k * survival(DATA.mu, DATA.a), rtol=1e-12)


def test_euler_lotka_estimate_matches_its_definition() -> None:
    grid = DATA.grid
    m = DATA.k * survival(DATA.mu, DATA.a)
    R0, T = grid.integrate(m), grid.integrate(m * grid.a) / grid.integrate(m)
    np.testing.assert_allclose(euler_lotka_estimate(_t(DATA.k), _t(DATA.mu), grid).numpy(),
                               np.log(R0) / T, rtol=1e-12)


# -- the training loop ---------------------------------------------------------------------

def _problem(seed: int = 0) -> tuple[torch.nn.Module, torch.Tensor, torch.Tensor]:
    torch.manual_seed(seed)
    x = torch.linspace(-1, 1, 64, dtype=torch.float64)[:, None]
    model = torch.nn.Sequential(torch.nn.Linear(1, 16), torch.nn.Tanh(),
                                torch.nn.Linear(16, 1)).double()
    return model, x, torch.sin(3 * x).squeeze(-1)


class _Squeeze(torch.nn.Module):
    def __init__(self, inner: torch.nn.Module) -> None:
        super().__init__()
        self.inner = inner

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        out: torch.Tensor = self.inner(x).squeeze(-1)
        return out


def test_training_is_deterministic_and_lowers_the_loss() -> None:
    config = TrainConfig(epochs=60, batch_size=16, lr=1e-2, seed=3)
    runs = []
    for _ in range(2):
        model, x, y = _problem()
        result = train_model(_Squeeze(model), (x,), y, config)
        runs.append((result.train_loss, [p.detach().clone() for p in model.parameters()]))
    assert runs[0][0] == runs[1][0]
    assert all(torch.equal(a, b) for a, b in zip(runs[0][1], runs[1][1], strict=True))
    assert runs[0][0][-1] < 0.5 * runs[0][0][0]


def test_early_stopping_restores_the_best_validation_weights() -> None:
    model, x, y = _problem()
    net = _Squeeze(model)
    # A validation target the model cannot follow: its loss bottoms out early.
    val = ((x,), -y)
    result = train_model(net, (x,), y, TrainConfig(epochs=200, batch_size=16, lr=1e-2,
                                                   patience=5), val=val)
    assert result.stopped_early and len(result.val_loss) < 200
    best = min(result.val_loss)
    assert result.val_loss[result.best_epoch] == best
    with torch.no_grad():
        now = float(torch.mean((net(x) + y) ** 2))
    assert math.isclose(now, best, rel_tol=1e-12)


def test_cosine_schedule_decays_to_zero(monkeypatch: pytest.MonkeyPatch) -> None:
    model, x, y = _problem()
    net = _Squeeze(model)
    seen: list[float] = []
    original = torch.optim.AdamW.step

    def spy(self: torch.optim.AdamW, *args: Any, **kwargs: Any) -> Any:
        seen.append(self.param_groups[0]["lr"])
        return original(self, *args, **kwargs)

    monkeypatch.setattr(torch.optim.AdamW, "step", spy)
    train_model(net, (x,), y, TrainConfig(epochs=4, batch_size=16, lr=0.1))
    total = len(seen)
    expected = [0.1 * 0.5 * (1 + math.cos(math.pi * s / total)) for s in range(total)]
    np.testing.assert_allclose(seen, expected, rtol=1e-12)


def test_lbfgs_polish_lowers_the_training_error() -> None:
    base = TrainConfig(epochs=20, batch_size=16, lr=1e-2)
    plain = train_model(_Squeeze(_problem()[0]), (_problem()[1],), _problem()[2], base)
    model, x, y = _problem()
    polished = train_model(_Squeeze(model), (x,), y,
                           TrainConfig(epochs=20, batch_size=16, lr=1e-2, lbfgs_steps=200))
    assert polished.train_loss[-1] < 0.1 * plain.train_loss[-1]


def test_budget_rejects_nonsense() -> None:
    with pytest.raises(ValueError):
        TrainBudget(train_size=0, epochs=1, batch_size=1)
    with pytest.raises(ValueError):
        TrainBudget(train_size=1, epochs=1, batch_size=1, surprise=1)  # type: ignore[call-arg]


# -- checkpoints -----------------------------------------------------------------------------

def _save(tmp_path: Path) -> Path:
    from lsbench.learned.base import LearnedOptions

    tensors = {"w": torch.arange(6.0).reshape(2, 3), "z": torch.zeros(2, dtype=torch.complex64)}
    return save_checkpoint(tmp_path / "ck", name="demo", version="1",
                           options=LearnedOptions(seed=4), tensors=tensors,
                           train_hash="abc123", train_spec_hash="spec456",
                           metadata={"note": [1, 2]})


def test_checkpoint_round_trip(tmp_path: Path) -> None:
    loaded = load_checkpoint(_save(tmp_path), name="demo")
    assert loaded.train_hash == "abc123" and loaded.options["seed"] == 4
    assert loaded.train_spec_hash == "spec456"
    assert torch.equal(loaded.tensors["w"], torch.arange(6.0).reshape(2, 3))
    assert loaded.metadata == {"note": [1, 2]}
    assert json.loads((tmp_path / "ck" / MANIFEST).read_text())["name"] == "demo"


def test_checkpoint_errors_name_the_directory(tmp_path: Path) -> None:
    directory = _save(tmp_path)
    with pytest.raises(InputError, match="holds a 'demo' approximator"):
        load_checkpoint(directory, name="other")
    (directory / WEIGHTS).write_bytes((directory / WEIGHTS).read_bytes()[:-10])
    with pytest.raises(InputError, match="corrupt"):
        load_checkpoint(directory)
    (directory / MANIFEST).unlink()
    with pytest.raises(InputError, match=r"has no checkpoint\.json"):
        load_checkpoint(directory)


class _Payload:
    def __reduce__(self) -> tuple[object, tuple[str]]:
        return (print, ("code ran",))


def test_loading_never_executes_code(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    directory = _save(tmp_path)
    (directory / WEIGHTS).write_bytes(pickle.dumps({"w": _Payload()}, protocol=2))
    manifest = json.loads((directory / MANIFEST).read_text())
    import hashlib

    manifest["weights_sha256"] = hashlib.sha256((directory / WEIGHTS).read_bytes()).hexdigest()
    (directory / MANIFEST).write_text(json.dumps(manifest))
    with pytest.raises(InputError, match="not a readable weights file"):
        load_checkpoint(directory)
    assert "code ran" not in capsys.readouterr().out


# -- grids an architecture cannot take -----------------------------------------------------

def test_a_fixed_grid_architecture_names_the_argument_and_both_sizes() -> None:
    from lsbench_plugins.laplace_mlp import LaplaceMLP

    class FixedGrid(LaplaceMLP):
        fixed_grid = True

    model = FixedGrid(budget="test", queries=4, hidden=8, depth=1).fit(DATA)
    assert model.predict(DATA.k, DATA.mu, DATA.a).shape == (len(DATA),)
    other = load_split("train", size=4, n=251, cache=False, splits=BUILTIN_SPLITS)
    with pytest.raises(InputError, match=r"a has 251 points .* trained on 501 points") as info:
        model.predict(other.k, other.mu, other.a)
    assert info.value.argument == "a"


_LOAD_PREDICT_DIFFERENTIATE = """
import sys, torch
from lsbench.plugins import get_registry
from lsbench.testing import tiny_labelled_set
train = tiny_labelled_set(size=16, n=41)
model = get_registry().get(sys.argv[1]).load(sys.argv[2])
model.predict(train.k[:2], train.mu[:2], train.a)
k = torch.tensor(train.k[:2], requires_grad=True)
model.torch_forward(k, torch.tensor(train.mu[:2]), train.a).sum().backward()
assert k.grad is not None and bool(torch.isfinite(k.grad).all())
"""


@pytest.mark.parametrize("name", ["fno", "deeponet", "laplace-mlp"])
def test_a_loaded_model_predicts_then_differentiates(name: str, tmp_path: Path) -> None:
    # What a run with --reuse-checkpoints does in a fresh worker: load, predict (the
    # accuracy task), then differentiate (the Lipschitz task's adversarial search). The
    # constants predict caches must not block autograd; a fresh process, so that no fit
    # has filled the caches first.
    import subprocess
    import sys

    from lsbench.plugins import get_registry
    from lsbench.testing import tiny_labelled_set

    cls = get_registry().get(name)
    cls(**cls.test_options).fit(tiny_labelled_set(size=16, n=41)).save(tmp_path / name)
    done = subprocess.run([sys.executable, "-c", _LOAD_PREDICT_DIFFERENTIATE, name,
                           str(tmp_path / name)], capture_output=True, text=True)
    assert done.returncode == 0, done.stderr[-2000:]


def test_target_std_is_the_training_labels_spread() -> None:
    # The losses are MSEs of the standardised ζ: target_std turns them back into (1/time)².
    from lsbench_plugins.laplace_mlp import LaplaceMLP

    model = LaplaceMLP(budget="test", queries=4, hidden=8, depth=1).fit(DATA)
    assert model.target_std == pytest.approx(float(np.std(DATA.zeta)), rel=0.05)
