"""Training budgets, apart from the training loop so that reading them imports no torch.

Budgets (:class:`TrainBudget`) name the epochs and batch size of a fit: ``test`` (a
second or two, for the conformance kit), ``quick`` (at most 2 minutes on 2 CPU cores)
and ``paper`` (section ``sec-sims``: 1,000 samples, 100 epochs).
"""

from __future__ import annotations

from typing import Literal

from pydantic import BaseModel, ConfigDict, Field

__all__ = ["BUDGET_NAMES", "DEFAULT_BUDGETS", "BudgetName", "TrainBudget"]

BudgetName = Literal["test", "quick", "paper"]
BUDGET_NAMES: tuple[BudgetName, ...] = ("test", "quick", "paper")


class TrainBudget(BaseModel):
    """Size of a fit: training samples the CLI draws, epochs, batch size, patience.

    ``grid_stride`` > 1 trains on every ``grid_stride``-th age only (a coarser uniform
    grid, when it divides n - 1): a resolution-independent network then costs that many
    times less per step, and is still evaluated on the full grid.
    """

    model_config = ConfigDict(extra="forbid", frozen=True)

    train_size: int = Field(gt=0)
    epochs: int = Field(gt=0)
    batch_size: int = Field(gt=0)
    patience: int | None = Field(default=None, gt=0)
    grid_stride: int = Field(default=1, gt=0)
    lbfgs_steps: int = Field(default=0, ge=0)


DEFAULT_BUDGETS: dict[str, TrainBudget] = {
    "test": TrainBudget(train_size=64, epochs=3, batch_size=32),
    "quick": TrainBudget(train_size=1000, epochs=50, batch_size=32, patience=20),
    "paper": TrainBudget(train_size=1000, epochs=100, batch_size=32),
}
