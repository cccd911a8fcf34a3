"""DeepONet: sensors interpolate exactly, and the trunk's levels are exact roots of F(ζ) = y."""

from __future__ import annotations

import numpy as np
import torch
from lsbench_plugins._deeponet_net import _interpolation
from lsbench_plugins.deeponet import DeepONet

from lsbench.data.datasets import BUILTIN_SPLITS, load_split
from lsbench.grid import age_grid
from lsbench.operators import characteristic

TINY = {"sensors": 16, "hidden": 16, "depth": 2, "trunk_hidden": 8, "basis": 8}
TRAIN = load_split("train", size=32, n=101, cache=False, splits=BUILTIN_SPLITS)


def test_sensors_interpolate_linear_functions_exactly() -> None:
    for n in (101, 251):
        grid = age_grid(2.0, n)
        f = 3.0 - 0.5 * grid.a
        at = np.linspace(0.0, 2.0, 16)
        got = (torch.from_numpy(f.copy()) @ _interpolation(2.0, n, 16)).numpy()
        np.testing.assert_allclose(got, 3.0 - 0.5 * at, rtol=1e-13)


def test_training_levels_are_roots_of_the_level_equation() -> None:
    model = DeepONet(levels=3, **TINY)
    (sensors, log_y), labels = model._training_data(TRAIN, TRAIN.grid)
    assert sensors.shape == (3 * len(TRAIN), 32) and log_y.shape == (3 * len(TRAIN), 1)
    rows = np.tile(np.arange(len(TRAIN)), 3)
    y = np.exp(log_y.numpy()[:, 0])
    F = characteristic(TRAIN.k[rows], TRAIN.mu[rows], labels.numpy(), TRAIN.a)
    np.testing.assert_allclose(F, y, rtol=1e-12)
    # The first block is the dataset itself, at y = 1.
    np.testing.assert_array_equal(labels.numpy()[: len(TRAIN)], TRAIN.zeta)
    assert np.all(np.abs(log_y.numpy()) <= np.log(model.options.y_span))


def test_fit_learns_and_accepts_other_grids() -> None:
    model = DeepONet(epochs=40, batch_size=16, **TINY).fit(TRAIN)
    assert model.history is not None
    assert model.history.train_loss[-1] < 0.5 * model.history.train_loss[0]
    fine = load_split("train", size=32, n=1001, cache=False, splits=BUILTIN_SPLITS)
    out = model.predict(fine.k, fine.mu, fine.a)
    np.testing.assert_allclose(out, model.predict(TRAIN.k, TRAIN.mu, TRAIN.a), atol=1e-3)
