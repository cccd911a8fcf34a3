"""Training budgets, apart from the training loop so that reading them imports no torch.

Budgets (:class:`TrainBudget`) name the epochs and batch size of a fit: ``test`` (a
second or two, for the conformance kit), ``quick`` (at most 2 minutes on 2 CPU cores)
and ``paper`` (section ``sec-sims``). Each learned approximator sets its own numbers
for each (its ``budgets``; :data:`DEFAULT_BUDGETS` where it sets none):
:func:`budget_text` words one, and ``lsbench list --options NAME`` lists NAME's.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any, Literal

from pydantic import BaseModel, ConfigDict, Field

__all__ = ["BUDGET_NAMES", "DEFAULT_BUDGETS", "BudgetName", "TrainBudget", "budget_rows",
           "budget_text"]

BudgetName = Literal["test", "quick", "paper"]
BUDGET_NAMES: tuple[BudgetName, ...] = ("test", "quick", "paper")


class TrainBudget(BaseModel):
    """Size of a fit: training samples the CLI draws, epochs, batch size, patience.

    ``grid_stride`` > 1 trains on every ``grid_stride``-th age only (a coarser uniform
    grid, when it divides n - 1): a resolution-independent network then costs that many
    times less per step, and is still evaluated on the full grid.
    """

    model_config = ConfigDict(extra="forbid", frozen=True)

    train_size: int = Field(gt=0, description=(
        "training samples lsbench fit draws (a suite trains on its train split instead)"))
    epochs: int = Field(gt=0, description="AdamW epochs")
    batch_size: int = Field(gt=0, description="training mini-batch size")
    patience: int | None = Field(default=None, gt=0, description=(
        "early stopping: epochs without a better validation score before training stops "
        "(null: every epoch runs)"))
    grid_stride: int = Field(default=1, gt=0, description=(
        "train on every grid_stride-th age only, when it divides n - 1"))
    lbfgs_steps: int = Field(default=0, ge=0, description=(
        "full-batch L-BFGS iterations after the AdamW epochs (0: none)"))


DEFAULT_BUDGETS: dict[str, TrainBudget] = {
    "test": TrainBudget(train_size=64, epochs=3, batch_size=32),
    "quick": TrainBudget(train_size=1000, epochs=50, batch_size=32, patience=20),
    "paper": TrainBudget(train_size=1000, epochs=100, batch_size=32),
}


def budget_text(budget: TrainBudget, *, samples: bool = True) -> str:
    """``1,000 samples, 100 epochs, batch 32, patience 10, 1,500 L-BFGS steps``: what a
    budget trains, in words (a grid stride, patience and L-BFGS steps only when set;
    ``samples=False`` leaves out the training size, which a suite's train split sets)."""
    parts = [f"{budget.train_size:,} samples"] if samples else []
    parts += [f"{budget.epochs:,} epochs", f"batch {budget.batch_size}"]
    if budget.patience is not None:
        parts.append(f"patience {budget.patience}")
    if budget.grid_stride != 1:
        parts.append(f"grid stride {budget.grid_stride}")
    if budget.lbfgs_steps:
        parts.append(f"{budget.lbfgs_steps:,} L-BFGS steps")
    return ", ".join(parts)


def budget_rows(budgets: Mapping[str, TrainBudget]) -> list[dict[str, Any]]:
    """One object per preset of ``budgets`` (an approximator's ``budgets``): its name
    (``preset``) and every :class:`TrainBudget` field, in the order the budgets list them."""
    return [{"preset": name, **budget.model_dump(mode="json")}
            for name, budget in budgets.items()]
