"""laplace-mlp: exact Laplace features, the quadratic crossing, and a fit to 1e-4 in seconds."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch
from lsbench_plugins._laplace_net import quadratic_crossing
from lsbench_plugins.laplace_mlp import LaplaceMLP

from lsbench.cli import main
from lsbench.data.datasets import BUILTIN_SPLITS, load_dataset, load_split
from lsbench.learned.features import log_laplace

TRAIN = load_split("train", size=200, n=201, cache=False, splits=BUILTIN_SPLITS)
TEST = load_split("test", size=100, n=201, cache=False, splits=BUILTIN_SPLITS)


def test_quadratic_crossing_is_exact_for_a_parabola() -> None:
    zeta_q = torch.linspace(-1.0, 4.0, 11, dtype=torch.float64)
    roots = torch.tensor([-0.3, 0.55, 1.234, 3.9], dtype=torch.float64)
    # Convex, decreasing through each root: c (r - ζ) + d (r - ζ)^2 with c, d > 0.
    features = 0.8 * (roots[:, None] - zeta_q) + 0.1 * (roots[:, None] - zeta_q) ** 2
    np.testing.assert_allclose(quadratic_crossing(features, zeta_q).numpy(), roots.numpy(),
                               rtol=1e-12)


def test_quadratic_crossing_of_exact_features_is_close_to_the_label() -> None:
    zeta_q = torch.linspace(-1.0, 4.0, 24, dtype=torch.float64)
    features = log_laplace(torch.from_numpy(TEST.k.copy()), torch.from_numpy(TEST.mu.copy()),
                           TEST.grid, zeta_q)
    error = np.abs(quadratic_crossing(features, zeta_q).numpy() - TEST.zeta)
    # Interpolation error O(h^3 (ln F)'''): below 1e-4 at spacing 5 / 23.
    assert error.max() < 1e-4


def test_a_short_fit_inverts_the_features() -> None:
    model = LaplaceMLP(epochs=60, lbfgs_steps=300, hidden=32, depth=2).fit(TRAIN, val=TEST)
    error = np.abs(model.predict(TEST.k, TEST.mu, TEST.a) - TEST.zeta)
    baseline = np.abs(TEST.zeta - TRAIN.zeta.mean()).mean()
    assert error.mean() < 1e-2 * baseline
    # Features are integrals: the same functions on a finer grid predict the same.
    fine = load_split("test", size=100, n=801, cache=False, splits=BUILTIN_SPLITS)
    np.testing.assert_allclose(model.predict(fine.k, fine.mu, fine.a),
                               model.predict(TEST.k, TEST.mu, TEST.a), atol=1e-6)


def test_cli_fit_saves_a_checkpoint_that_evaluate_scores(tmp_path: Path) -> None:
    out = tmp_path / "ck"
    assert main(["fit", "laplace-mlp", "--budget", "test", "--data", str(tmp_path),
                 "--out", str(out), "--quiet", "--json"]) == 0
    # The layout `lsbench run --reuse-checkpoints` reads.
    assert (out / "laplace-mlp" / "seed-0").is_dir()
    out = out / "laplace-mlp" / "seed-0"
    loaded = LaplaceMLP.load(out)
    train = load_split("train", size=LaplaceMLP.budgets["test"].train_size, directory=tmp_path,
                       splits=BUILTIN_SPLITS)
    assert loaded.train_hash == train.content_hash
    assert loaded.train_spec_hash == train.spec_hash
    assert main(["dataset", "build", "near-critical", "--size", "20", "--data", str(tmp_path),
                 "--out", str(tmp_path / "nc.npz")]) == 0
    assert load_dataset(tmp_path / "nc.npz").content_hash
    assert main(["evaluate", "laplace-mlp", "--checkpoint", str(out), "--data",
                 str(tmp_path / "nc.npz"), "--json"]) == 0


def test_cli_fit_refuses_a_numeric_approximator(tmp_path: Path,
                                               capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["fit", "newton", "--out", str(tmp_path / "x"), "--data", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert "numeric approximator" in err and len(err.strip().splitlines()) == 1
