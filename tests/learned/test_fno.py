"""The FNO: its spectral layer is the truncated FFT, it runs on any grid, and it learns."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch
from lsbench_plugins._fno_net import SpectralConv1d
from lsbench_plugins.fno import FNO

from lsbench.data.datasets import BUILTIN_SPLITS, load_split
from lsbench.data.families import profiles_from_params
from lsbench.errors import InputError
from lsbench.grid import age_grid

TINY = {"width": 8, "modes": 4, "layers": 2, "head": 16}
TRAIN = load_split("train", size=48, n=101, cache=False, splits=BUILTIN_SPLITS)


def _reference(layer: SpectralConv1d, x: torch.Tensor) -> torch.Tensor:
    """The textbook layer: rfft, complex weights on the first modes, irfft."""
    points = x.shape[1]
    modes = min(layer.modes, points // 2 + 1)
    spectrum = torch.fft.rfft(x.transpose(1, 2), norm="forward")
    weight = torch.complex(layer.weight_re[:modes], layer.weight_im[:modes])
    out = torch.zeros_like(spectrum)
    out[..., :modes] = torch.einsum("bim,mio->bom", spectrum[..., :modes], weight)
    return torch.fft.irfft(out, n=points, norm="forward").transpose(1, 2)


@pytest.mark.parametrize("points", [3, 6, 7, 8, 101, 501])
def test_spectral_layer_equals_the_truncated_fft(points: int) -> None:
    torch.manual_seed(points)
    layer = SpectralConv1d(width=5, modes=4).double()
    with torch.no_grad():
        layer.weight_re.normal_()
        layer.weight_im.normal_()
    x = torch.randn(3, points, 5, dtype=torch.float64)
    np.testing.assert_allclose(layer(x).detach().numpy(), _reference(layer, x).detach().numpy(),
                               atol=1e-12)


def test_fit_learns_and_predicts_on_other_grids() -> None:
    model = FNO(epochs=30, batch_size=16, **TINY).fit(TRAIN)
    assert model.history is not None
    losses = model.history.train_loss
    assert losses[-1] < 0.5 * losses[0]
    params = TRAIN.params[:8]
    out = {}
    for n in (101, 251, 1001):
        grid = age_grid(1.0, n)
        k, mu, _ = profiles_from_params(params, grid)
        out[n] = model.predict(k, mu, grid.a)
        assert out[n].shape == (8,) and np.isfinite(out[n]).all()
    # The same functions on finer grids: the layer's Fourier coefficients converge, so the
    # predictions move far less than the spread of ζ.
    spread = float(np.ptp(TRAIN.zeta))
    assert np.max(np.abs(out[251] - out[1001])) < 0.05 * spread


def test_training_on_a_coarser_grid_still_predicts_on_the_full_one() -> None:
    model = FNO(epochs=2, grid_stride=4, **TINY).fit(TRAIN)
    assert model.train_grid == (1.0, 26)
    assert model.train_hash == TRAIN.content_hash
    assert model.train_spec_hash == TRAIN.spec_hash != TRAIN.content_hash
    assert model.predict(TRAIN.k, TRAIN.mu, TRAIN.a).shape == (len(TRAIN),)
    with pytest.raises(InputError, match="grid_stride 3"):
        FNO(epochs=1, grid_stride=3, **TINY).fit(TRAIN)


def test_variant_channels_and_residual_target_round_trip(tmp_path: Path) -> None:
    model = FNO(epochs=2, channels="laplace", target="residual", **TINY).fit(TRAIN)
    expected = model.predict(TRAIN.k, TRAIN.mu, TRAIN.a)
    loaded = FNO.load(model.save(tmp_path / "fno"))
    np.testing.assert_array_equal(loaded.predict(TRAIN.k, TRAIN.mu, TRAIN.a), expected)
    assert loaded.options == model.options


def test_quadrature_transform_is_the_same_operator_on_every_grid() -> None:
    torch.manual_seed(0)
    layer = SpectralConv1d(width=2, modes=5, transform="quadrature").double()
    dft = SpectralConv1d(width=2, modes=5).double()
    with torch.no_grad():
        layer.weight_re.normal_()
        layer.weight_im.normal_()
        dft.weight_re.copy_(layer.weight_re)
        dft.weight_im.copy_(layer.weight_im)

    def inputs(n: int) -> torch.Tensor:
        a = torch.linspace(0.0, 1.0, n, dtype=torch.float64)
        # Not periodic on [0, 1]: the DFT's implicit period n h then matters.
        return torch.stack([torch.exp(-a), a**2 + torch.cos(3 * a)], dim=-1)[None]

    coarse, fine = inputs(101), inputs(401)
    same = np.abs(layer(coarse)[0].detach().numpy() - layer(fine)[0, ::4].detach().numpy())
    moved = np.abs(dft(coarse)[0].detach().numpy() - dft(fine)[0, ::4].detach().numpy())
    # O(h^6) quadrature error for the transform, against O(h) for the DFT's.
    assert same.max() < 1e-5
    assert moved.max() > 100 * same.max()
