"""The options in force of an approximator with training budgets (torch-free).

A learned approximator's stored options leave ``epochs``, ``batch_size``, ``patience``,
``grid_stride`` and ``lbfgs_steps`` ``None`` unless a suite sets them: its ``budget``
option names a preset of its ``budgets`` (:class:`~lsbench.learned.budgets.TrainBudget`
per preset), whose numbers fill them when it fits (its own ``budget()``, as
:meth:`lsbench.learned.base.TorchApproximator.budget`). Those numbers live in code and
may change between two runs of one suite, so the options alone do not say what ran.

:func:`resolved_budget` is the budget a cell runs with, which the runner adds to the
cell's key (:func:`lsbench.execution.plan.key_inputs`) and records in its provenance
with :func:`options_in_force`; the boards show that (``lsbench.report.configuration``).
Duck-typed (a class with a ``budgets`` mapping and a ``budget()`` method), so that any
plugin's torch approximator is covered; here, below the runner and the boards, so that
both derive it one way.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

__all__ = ["has_budgets", "options_in_force", "resolved_budget"]

# A budget's field that a suite run does not use: its training set is the suite's split
# (or the configuration's train_size, which the cell's key covers on its own).
_NOT_IN_A_SUITE = ("train_size",)
_SEED_FREE = ("seed",)


def has_budgets(cls: Any) -> bool:
    """Whether approximator class ``cls`` trains by a budget preset (``budgets`` and
    ``budget()``, as :class:`~lsbench.learned.base.TorchApproximator`)."""
    return isinstance(getattr(cls, "budgets", None), Mapping) and callable(
        getattr(cls, "budget", None))


def resolved_budget(cls: Any, options: Mapping[str, Any]) -> dict[str, Any] | None:
    """The training budget approximator class ``cls`` runs with under ``options`` (its
    preset's numbers with the options' overrides applied; ``train_size`` aside, which a
    suite's split sets), as JSON values; ``None`` for a class without budgets, or when
    the options do not validate or the plugin's ``budget()`` raises (its fit then fails
    and says why)."""
    if not has_budgets(cls):
        return None
    try:
        budget = cls(options=cls.Options(**dict(options))).budget()
        dumped: dict[str, Any] = budget.model_dump(mode="json")
    except Exception:  # plugin code: a budget it cannot resolve leaves nothing to add
        return None
    return {k: v for k, v in dumped.items() if k not in _NOT_IN_A_SUITE}


def options_in_force(options: Mapping[str, Any],
                     budget: Mapping[str, Any] | None) -> dict[str, Any]:
    """The options that ran: ``options`` (validated, as a cell stores them) with
    ``budget`` (:func:`resolved_budget`) filled in, the seed aside."""
    out = {k: v for k, v in options.items() if k not in _SEED_FREE}
    out.update(budget or {})
    return out
