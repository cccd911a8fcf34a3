"""``neuralop-fno``: the paper's FNO as its released code builds it, on neuraloperator.

The network (:class:`~lsbench_plugins._neuralop_net.PaperFNO`) is neuraloperator's
``FNO`` with 2 input channels (μ, k) on the age grid, 4 layers of hidden width 64 keeping
16 modes (the paper's text; its training entry point keeps 32: configuration
``paper-code`` below) and 32 output channels, with the library's defaults for lifting
and projection (ratio 2), a grid positional embedding, channel-MLP soft-gating skips and
linear FNO skips; then the mean over ages and a head Linear(32, 64), GELU, Linear(64, 1).

Training, as the code does it: inputs standardised per channel over samples and ages,
the target with the training split's mean and standard deviation (the base class), AdamW
at lr 4e-3 with weight decay 1e-6, a cosine schedule over the epochs, MSE on the
standardised target, and the epoch with the best validation MAE kept
(:attr:`NeuralopFNO.select_on`).

Install: ``pip install 'lsbench[neuralop]'`` (neuraloperator 2.0, which declares no
torch requirement: torch stays at the ``learned`` extra's build). Without it the plugin
still registers; building its network says which extra to install.

Configurations: the defaults are the paper's text; :data:`CONFIGURATIONS` holds the
code's (``paper-code``: 32 modes, batch 64), for a suite's approximator entry
``{"name": "neuralop-fno", "label": "neuralop-fno-paper-code", "options": {...}}``, and
the paper's protocol (``paper-protocol``: 100 epochs at batch 64, validation on 100
cases); :data:`PAPER_PROTOCOL_ENTRY` is that protocol's whole suite entry, which adds
``train_size: 800``: the paper splits its 1,000 families 80/10/10, trains on 800,
keeps the epoch of best MAE on 100 and runs every epoch (no early stopping), with AdamW
at lr 4e-3 and weight decay 1e-6 under a cosine schedule over the 100 epochs (lsbench's
is per step, to zero at the last one).

Option ``val_size`` validates on the first ``val_size`` cases of the validation set a
fit is given (the suite's ``val_split``, shared by every row of a suite, 200 cases on
the paper board), so that one configuration can validate on the paper's 100.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, ClassVar, Self

import numpy as np
from numpy.typing import NDArray
from pydantic import Field

from lsbench.approximator import LabelledSet, data_identity
from lsbench.errors import InputError
from lsbench.grid import AgeGrid
from lsbench.hookspecs import hookimpl
from lsbench.learned.base import LearnedOptions, TorchApproximator
from lsbench.learned.budgets import TrainBudget

if TYPE_CHECKING:
    import torch

    from lsbench.learned.features import Tensors

__all__ = ["CONFIGURATIONS", "PAPER_PROTOCOL_ENTRY", "NeuralopFNO", "NeuralopFNOOptions",
           "first_cases", "register_approximators"]

CONFIGURATIONS: dict[str, dict[str, Any]] = {
    # The paper code's training entry point: 32 modes, batch 64 (the paper's text: 16).
    "paper-code": {"modes": 32, "batch_size": 64},
    # The paper's protocol: 100 epochs (the paper budget: every epoch, no patience) at
    # batch 64, the best-validation-MAE epoch on 100 validation cases.
    "paper-protocol": {"budget": "paper", "batch_size": 64, "val_size": 100},
}

# The suite entry of the paper's protocol: trained on the first 800 cases of the train
# split (the paper's 80 % of 1,000 families).
PAPER_PROTOCOL_ENTRY: dict[str, Any] = {
    "name": "neuralop-fno", "label": "neuralop-fno-paper-protocol",
    "options": CONFIGURATIONS["paper-protocol"], "train_size": 800,
}


class NeuralopFNOOptions(LearnedOptions):
    """Options of :class:`NeuralopFNO`; the defaults are the paper's text.

    The architecture's sizes are bounded so that a checkpoint's edited manifest cannot
    ask for a network too large to build.
    """

    lr: float = Field(default=4e-3, gt=0, description=LearnedOptions.model_fields["lr"].description)
    weight_decay: float = Field(default=1e-6, ge=0,
        description=LearnedOptions.model_fields["weight_decay"].description)
    modes: int = Field(default=16, gt=0, le=1024, description="Fourier modes kept")
    hidden: int = Field(default=64, gt=0, le=1024, description="FNO hidden channels")
    layers: int = Field(default=4, gt=0, le=64, description="Fourier layers")
    out_channels: int = Field(default=32, gt=0, le=1024,
                              description="FNO output channels, averaged over ages")
    head: int = Field(default=64, gt=0, le=4096, description="hidden units of the head")
    val_size: int | None = Field(
        default=None, gt=0, description="validate on the first val_size cases of the "
        "validation set only (default: all of it); the paper's protocol: 100")


@dataclass(frozen=True)
class _First:
    """The first cases of a labelled set (the validation cases a fit keeps)."""

    a: NDArray[np.float64]
    k: NDArray[np.float64]
    mu: NDArray[np.float64]
    zeta: NDArray[np.float64]
    content_hash: str
    spec_hash: str


def first_cases(data: LabelledSet, size: int, argument: str = "val_size") -> LabelledSet:
    """The first ``size`` cases of ``data``; an :class:`InputError` naming ``argument``
    when it has fewer."""
    zeta = np.asarray(data.zeta)
    if zeta.ndim != 1 or zeta.shape[0] < size:
        have = zeta.shape[0] if zeta.ndim else 0
        raise InputError(f"{argument} is {size} but the validation set has {have} cases",
                         argument=argument, value=size)
    subset = getattr(data, "subset", None)
    if callable(subset):
        picked: LabelledSet = subset(slice(0, size))
        return picked
    return _First(a=np.asarray(data.a), k=np.asarray(data.k)[:size],
                  mu=np.asarray(data.mu)[:size], zeta=zeta[:size],
                  content_hash=f"{data.content_hash}|first-{size}",
                  spec_hash=f"{data_identity(data)}|first-{size}")


class NeuralopFNO(TorchApproximator):
    """The paper code's FNO on neuraloperator (see the module docstring)."""

    name: ClassVar[str] = "neuralop-fno"
    version: ClassVar[str] = "1"
    tags: ClassVar[frozenset[str]] = frozenset({"differentiable", "resolution-independent"})
    Options: ClassVar[type[NeuralopFNOOptions]] = NeuralopFNOOptions
    select_on = "mae"
    predict_chunk: ClassVar[int] = 64
    budgets: ClassVar[dict[str, TrainBudget]] = {
        "test": TrainBudget(train_size=32, epochs=2, batch_size=16),
        "quick": TrainBudget(train_size=1000, epochs=30, batch_size=32, patience=10),
        # The paper's text: 100 epochs (batch 64 is configuration paper-code's).
        "paper": TrainBudget(train_size=1000, epochs=100, batch_size=32),
    }
    # float64: the kit's batch-invariance check is tighter than float32 matrix products
    # of different batch sizes agree.
    test_options: ClassVar[dict[str, Any]] = {"budget": "test", "modes": 4, "hidden": 8,
                                              "layers": 2, "out_channels": 4, "head": 8,
                                              "dtype": "float64"}

    options: NeuralopFNOOptions

    def fit(self, train: LabelledSet, *, val: LabelledSet | None = None,
            **kwargs: Any) -> Self:
        """The base class's fit (:meth:`TorchApproximator.fit`), validating on the first
        ``val_size`` cases of ``val`` when that option is set."""
        size = self.options.val_size
        if size is not None:
            if val is None:
                raise InputError(f"val_size is {size}, but fit was given no validation set",
                                 argument="val_size", value=size)
            val = first_cases(val, size)
        return super().fit(train, val=val, **kwargs)

    def _encode(self, k: torch.Tensor, mu: torch.Tensor, grid: AgeGrid
                ) -> tuple[Tensors, torch.Tensor]:
        """Inputs ((B, 2, n) = (μ, k) per age) and a zero offset (B,): ζ is learned whole."""
        import torch

        return (torch.stack([mu, k], dim=1),), torch.zeros(k.shape[0], dtype=torch.float64)

    def _make_core(self, grid: AgeGrid, inputs: Tensors | None) -> torch.nn.Module:
        """The network, with each channel's mean and std over samples and ages from
        ``inputs`` (the training set's), or placeholders a checkpoint overwrites."""
        from lsbench.learned.features import standardise_inputs

        from ._neuralop_net import PaperFNO

        o = self.options
        net = PaperFNO(modes=o.modes, hidden=o.hidden, layers=o.layers,
                       out_channels=o.out_channels, head=o.head)
        if inputs is not None:
            standardise_inputs(net, inputs[0], dim=(0, 2))
        return net


@hookimpl
def register_approximators(register: Any) -> None:
    """Register :class:`NeuralopFNO` under the name ``neuralop-fno``."""
    register(NeuralopFNO)
