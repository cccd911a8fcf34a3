"""``deeponet``: a DeepONet (Lu et al. 2021) for G_LS, with the level y as trunk input.

Branch: the values of k and μ at ``sensors`` equispaced ages on [0, A] (linear
interpolation from the input grid, so any n is accepted), standardised per sensor on the
training split, through an MLP to ``basis`` coefficients b_p(k, μ).

Trunk: G_LS is scalar-valued, so a constant trunk input would make the trunk a bias.
Instead the trunk takes the *level* y of the characteristic equation ``F(ζ) = y``
(eq. ``Lotkasharpe`` is y = 1): its root is ``ζ_y = G_LS(k / y, μ)``, a decreasing curve
in y determined by the whole Laplace transform F = L{kΠ}. The trunk input is ln y and the
output ``ζ̂_y = Σ_p b_p(k, μ) t_p(ln y) + b_0``: the branch encodes the profile, the trunk
a basis of level-crossing curves, which is the operator-learning reading of Figure 1's
inversion step. Training draws ``levels - 1`` extra levels per sample, log-uniform on
[1 / y_span, y_span], labelled by the exact operator at fit time; prediction (and early
stopping) is at y = 1. The ``quick`` budget ends with a full-batch L-BFGS polish.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, Any, ClassVar, Literal

import numpy as np
from pydantic import Field

from lsbench.approximator import LabelledSet
from lsbench.grid import AgeGrid
from lsbench.hookspecs import hookimpl
from lsbench.learned.base import LearnedOptions, TorchApproximator
from lsbench.learned.budgets import TrainBudget

if TYPE_CHECKING:
    import torch

    from lsbench.learned.features import Tensors

__all__ = ["DeepONet", "DeepONetOptions", "register_approximators"]


class DeepONetOptions(LearnedOptions):
    """Options of :class:`DeepONet`."""

    dtype: Literal["float32", "float64"] = Field(default="float64",
        description=LearnedOptions.model_fields["dtype"].description)
    sensors: int = Field(default=64, ge=2, description=(
        "equispaced ages on [0, A] at which the branch reads k and μ"))
    hidden: int = Field(default=128, gt=0, description="units of each hidden layer of the branch")
    depth: int = Field(default=3, gt=0, le=64, description="hidden layers of the branch MLP")
    trunk_hidden: int = Field(default=64, gt=0, description="hidden units of the trunk MLP")
    basis: int = Field(default=64, gt=0, description=(
        "branch coefficients and trunk basis functions"))
    levels: int = Field(default=4, ge=1, description=(
        "levels y of F(ζ) = y per training sample: y = 1 and levels - 1 random ones"))
    y_span: float = Field(default=2.0, gt=1.0, description=(
        "the random levels are log-uniform on [1 / y_span, y_span]"))


class DeepONet(TorchApproximator):
    """DeepONet with the level y of ``F(ζ) = y`` as trunk input (see the module docstring)."""

    name: ClassVar[str] = "deeponet"
    version: ClassVar[str] = "1"
    tags: ClassVar[frozenset[str]] = frozenset({"differentiable", "resolution-independent"})
    Options: ClassVar[type[DeepONetOptions]] = DeepONetOptions
    budgets: ClassVar[dict[str, TrainBudget]] = {
        "test": TrainBudget(train_size=64, epochs=3, batch_size=32),
        "quick": TrainBudget(train_size=1000, epochs=120, batch_size=64, patience=60,
                             lbfgs_steps=500),
        # The paper's 100 epochs at batch 32, with the quick budget's patience and
        # L-BFGS polish: more budget must never give a worse model.
        "paper": TrainBudget(train_size=1000, epochs=100, batch_size=32, patience=60,
                             lbfgs_steps=500),
    }
    test_options: ClassVar[dict[str, Any]] = {"budget": "test", "sensors": 8, "hidden": 16,
                                              "depth": 2, "trunk_hidden": 8, "basis": 8,
                                              "levels": 2}

    options: DeepONetOptions

    def _sensors(self, k: torch.Tensor, mu: torch.Tensor, grid: AgeGrid) -> torch.Tensor:
        import torch

        from ._deeponet_net import _interpolation

        s = _interpolation(grid.A, grid.n, self.options.sensors)
        return torch.cat([k @ s, mu @ s], dim=-1)

    def _encode(self, k: torch.Tensor, mu: torch.Tensor, grid: AgeGrid
                ) -> tuple[Tensors, torch.Tensor]:
        import torch

        zeros = torch.zeros(k.shape[0], dtype=torch.float64)
        return (self._sensors(k, mu, grid), zeros[:, None]), zeros

    def _training_data(self, data: LabelledSet, grid: AgeGrid) -> tuple[Tensors, torch.Tensor]:
        """Each sample at y = 1 (its label) and at ``levels - 1`` random levels."""

        import torch

        from lsbench.learned.features import as_tensor
        from lsbench.operators import lotka_sharpe

        k = np.asarray(data.k, dtype=np.float64)
        mu = np.asarray(data.mu, dtype=np.float64)
        zeta = np.asarray(data.zeta, dtype=np.float64)
        extra = self.options.levels - 1
        rng = np.random.default_rng(np.random.SeedSequence([self.options.seed, 7]))
        log_y = np.concatenate([
            np.zeros(len(zeta)),
            rng.uniform(-1.0, 1.0, extra * len(zeta)) * math.log(self.options.y_span)])
        rows = np.tile(np.arange(len(zeta)), extra + 1)
        labels = zeta[rows].copy()
        if extra:
            tail = slice(len(zeta), None)
            labels[tail] = lotka_sharpe(k[rows[tail]] * np.exp(-log_y[tail])[:, None],
                                        mu[rows[tail]], grid)
        sensors = self._sensors(as_tensor(k), as_tensor(mu), grid)
        return ((sensors[torch.from_numpy(rows)], as_tensor(log_y)[:, None]),
                as_tensor(labels))

    def _make_core(self, grid: AgeGrid, inputs: Tensors | None) -> torch.nn.Module:
        from lsbench.learned.features import standardise_inputs

        from ._deeponet_net import DeepONetNet

        o = self.options
        net = DeepONetNet(sensors=o.sensors, hidden=o.hidden, depth=o.depth,
                          trunk_hidden=o.trunk_hidden, basis=o.basis)
        if inputs is not None:
            standardise_inputs(net, inputs[0])
        return net


@hookimpl
def register_approximators(register: Any) -> None:
    """Register :class:`DeepONet` under the name ``deeponet``."""
    register(DeepONet)
