"""``fno``: a 1D Fourier Neural Operator for G_LS (Li et al. 2021), as in section ``sec-sims``.

Architecture (the paper's): input channels (μ, k, a / A) on the age grid, a pointwise
lift to ``width`` = 64 channels, 4 Fourier layers keeping 16 modes (spectral
convolution plus a pointwise linear path, GELU between layers), mean pooling over age
and an MLP head to the scalar ζ̂. Trained with AdamW at lr 4e-3 and a cosine schedule;
inputs (per channel) and output are normalised with statistics of the training split.

Resolution: the Fourier layers act on the ``rfft(x, norm="forward")`` coefficients of the
first 16 modes over [0, A] and pooling is a mean, so the network is defined on any grid
and runs on the native one. The 16-mode transform pair is computed as two small matrix
products (:class:`SpectralConv1d`), whose cost does not depend on the factors of n.

Variants (options): ``channels="laplace"`` adds the exact log-survival ``-int_0^a μ`` and
the net maternity kΠ (Figure 1's explicit steps) as channels; ``target="residual"``
learns the correction to the first-order Euler–Lotka estimate ``ln R0 / T`` instead of ζ;
``transform="quadrature"`` replaces the DFT and the plain mean by Fourier coefficients
and a mean over exactly [0, A] with the grid's quadrature weights, so that the network is
the same operator on every grid (the DFT's period n h, and a mean that gives the end
points a weight 1 / n, change with n at first order in h).
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any, ClassVar, Literal

from pydantic import Field

from lsbench.grid import AgeGrid
from lsbench.hookspecs import hookimpl
from lsbench.learned.base import LearnedOptions, TorchApproximator
from lsbench.learned.budgets import TrainBudget

if TYPE_CHECKING:
    import torch

    from lsbench.learned.features import Tensors

__all__ = ["FNO", "FNOOptions", "register_approximators"]


class FNOOptions(LearnedOptions):
    """Options of :class:`FNO`; the defaults are the paper's settings."""

    lr: float = Field(default=4e-3, gt=0, description=LearnedOptions.model_fields["lr"].description)
    width: int = Field(default=64, gt=0, description="channels of the Fourier layers")
    modes: int = Field(default=16, gt=0, description="Fourier modes each layer keeps")
    layers: int = Field(default=4, gt=0, le=64, description="Fourier layers")
    head: int = Field(default=128, gt=0, description="hidden units of the MLP head")
    channels: Literal["paper", "laplace"] = Field(default="paper", description=(
        "input channels: paper (μ, k, a / A), or laplace (those, the log-survival and "
        "the net maternity kΠ)"))
    target: Literal["zeta", "residual"] = Field(default="zeta", description=(
        "what the network learns: zeta, or residual (the correction to the Euler–Lotka "
        "estimate ln R0 / T)"))
    transform: Literal["dft", "quadrature"] = Field(default="dft", description=(
        "Fourier coefficients and pooling: dft (the grid's DFT, a plain mean), or "
        "quadrature (over exactly [0, A] with the grid's quadrature weights)"))


class FNO(TorchApproximator):
    """The paper's Fourier Neural Operator (see the module docstring)."""

    name: ClassVar[str] = "fno"
    version: ClassVar[str] = "1"
    tags: ClassVar[frozenset[str]] = frozenset({"differentiable", "resolution-independent"})
    Options: ClassVar[type[FNOOptions]] = FNOOptions
    # The spectral layers' (B, width, n) activations fall out of cache past about 64 rows:
    # a forward pass of 400 rows took 0.83 s whole and 0.42 s in chunks of 64 (n = 501,
    # paper channels), and the adaptive loops ask hundreds of rows at a step.
    predict_chunk: ClassVar[int] = 64
    budgets: ClassVar[dict[str, TrainBudget]] = {
        "test": TrainBudget(train_size=32, epochs=2, batch_size=16),
        "quick": TrainBudget(train_size=1000, epochs=30, batch_size=32, patience=10),
        "paper": TrainBudget(train_size=1000, epochs=100, batch_size=32),
    }
    test_options: ClassVar[dict[str, Any]] = {"budget": "test", "width": 8, "modes": 4,
                                              "layers": 2, "head": 16}

    options: FNOOptions

    def _encode(self, k: torch.Tensor, mu: torch.Tensor, grid: AgeGrid
                ) -> tuple[Tensors, torch.Tensor]:
        import torch

        from lsbench.learned.features import cumulative_matrix, euler_lotka_estimate

        from ._fno_net import relative_ages

        ages = relative_ages(grid.A, grid.n).expand_as(k)
        channels = [mu, k, ages]
        if self.options.channels == "laplace":
            log_survival = -(mu @ cumulative_matrix(grid))
            channels += [log_survival, k * torch.exp(log_survival)]
        offset = (euler_lotka_estimate(k, mu, grid) if self.options.target == "residual"
                  else torch.zeros(k.shape[0], dtype=torch.float64))
        return (torch.stack(channels, dim=1),), offset

    def _make_core(self, grid: AgeGrid, inputs: Tensors | None) -> torch.nn.Module:
        from lsbench.learned.features import standardise_inputs

        from ._fno_net import FNONet

        o = self.options
        net = FNONet(5 if o.channels == "laplace" else 3, width=o.width, modes=o.modes,
                     layers=o.layers, head=o.head, transform=o.transform)
        if inputs is not None:
            standardise_inputs(net, inputs[0], dim=(0, 2))
        return net


@hookimpl
def register_approximators(register: Any) -> None:
    """Register :class:`FNO` under the name ``fno``."""
    register(FNO)
