"""``laplace-mlp``: an MLP on exact Laplace features, following the paper's Figure 1.

Section ``sec-oper`` writes ``G_LS(k, μ) = (L{kΠ})^{-1}(1)``: form the survival Π and
the net maternity kΠ (explicit), take its Laplace transform ``F(ζ) = L{kΠ}(ζ)``
(explicit and linear), then find the level-1 crossing (the one nonlinear step). Here
the explicit steps are computed exactly, with the grid's quadrature, at Q fixed query
points ``ζ_q`` (equispaced on ``[zeta_min, zeta_max]``), and only the inversion
``(ln F(ζ_1), ..., ln F(ζ_Q)) ↦ ζ`` is learned by a small MLP. ``ln F`` is convex and
decreasing in ζ (a cumulant generating function), so these Q numbers pin its zero down
smoothly; they are integrals, so the features, and the model, do not depend on n.

Features are standardised on the training split; the network runs in float64 by
default (the target accuracy, 1e-4 and below, sits near float32's resolution of the
normalised output). The ``quick`` budget ends with a full-batch L-BFGS polish.

Option ``offset="quadratic"`` is a hybrid, not a pure learned inversion: the MLP then
corrects the zero of the parabola through ``ln F`` at the three query points around its
crossing (:func:`quadratic_crossing`), a classical estimate from the same features.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any, ClassVar, Literal

from pydantic import Field, model_validator

from lsbench.grid import AgeGrid
from lsbench.hookspecs import hookimpl
from lsbench.learned.base import LearnedOptions, TorchApproximator
from lsbench.learned.budgets import TrainBudget

if TYPE_CHECKING:
    import torch

    from lsbench.learned.features import Tensors

__all__ = ["LaplaceMLP", "LaplaceMLPOptions", "register_approximators"]


class LaplaceMLPOptions(LearnedOptions):
    """Options of :class:`LaplaceMLP`."""

    lr: float = Field(default=2e-3, gt=0, description=LearnedOptions.model_fields["lr"].description)
    weight_decay: float = Field(default=0.0, ge=0,
        description=LearnedOptions.model_fields["weight_decay"].description)
    dtype: Literal["float32", "float64"] = Field(default="float64",
        description=LearnedOptions.model_fields["dtype"].description)
    queries: int = Field(default=24, ge=2, description=(
        "query points ζ_q at which the features ln F(ζ_q) are computed"))
    zeta_min: float = Field(default=-1.0, description="the first query point ζ_1 (1/time)")
    zeta_max: float = Field(default=4.0, description="the last query point ζ_Q (1/time)")
    hidden: int = Field(default=128, gt=0, description="hidden units of the MLP")
    depth: int = Field(default=3, gt=0, le=64, description="layers of the MLP")
    offset: Literal["none", "quadratic"] = Field(default="none", description=(
        "none: the MLP inverts the features; quadratic: it corrects the zero of the "
        "parabola through ln F at the three query points around its crossing"))

    @model_validator(mode="after")
    def _ordered(self) -> LaplaceMLPOptions:
        if not self.zeta_min < self.zeta_max:
            raise ValueError(f"zeta_min {self.zeta_min} must be below zeta_max {self.zeta_max}")
        return self


class LaplaceMLP(TorchApproximator):
    """MLP inversion of exact Laplace features ``ln F(ζ_q)`` (see the module docstring)."""

    name: ClassVar[str] = "laplace-mlp"
    version: ClassVar[str] = "1"
    tags: ClassVar[frozenset[str]] = frozenset({"differentiable", "resolution-independent"})
    Options: ClassVar[type[LaplaceMLPOptions]] = LaplaceMLPOptions
    budgets: ClassVar[dict[str, TrainBudget]] = {
        "test": TrainBudget(train_size=64, epochs=5, batch_size=32),
        "quick": TrainBudget(train_size=1000, epochs=600, batch_size=32, patience=200,
                             lbfgs_steps=1500),
        # The quick schedule on the paper's data: 100 epochs without the L-BFGS polish
        # gave a worse model than the quick budget, and more budget must never do that.
        "paper": TrainBudget(train_size=1000, epochs=600, batch_size=32, patience=200,
                             lbfgs_steps=1500),
    }
    test_options: ClassVar[dict[str, Any]] = {"budget": "test", "queries": 8, "hidden": 16,
                                              "depth": 2}

    options: LaplaceMLPOptions

    def query_points(self) -> torch.Tensor:
        """The fixed ζ_q (Q,), float64."""
        import torch

        o = self.options
        return torch.linspace(o.zeta_min, o.zeta_max, o.queries, dtype=torch.float64)

    def _encode(self, k: torch.Tensor, mu: torch.Tensor, grid: AgeGrid
                ) -> tuple[Tensors, torch.Tensor]:
        import torch

        from lsbench.learned.features import log_laplace

        from ._laplace_net import quadratic_crossing

        zeta_q = self.query_points()
        features = log_laplace(k, mu, grid, zeta_q)
        if self.options.offset == "quadratic":
            return (features,), quadratic_crossing(features, zeta_q)
        return (features,), torch.zeros(k.shape[0], dtype=torch.float64)

    def _make_core(self, grid: AgeGrid, inputs: Tensors | None) -> torch.nn.Module:
        from lsbench.learned.features import standardise_inputs

        from ._laplace_net import LaplaceNet

        o = self.options
        net = LaplaceNet(queries=o.queries, hidden=o.hidden, depth=o.depth)
        if inputs is not None:
            standardise_inputs(net, inputs[0])
        return net


@hookimpl
def register_approximators(register: Any) -> None:
    """Register :class:`LaplaceMLP` under the name ``laplace-mlp``."""
    register(LaplaceMLP)
