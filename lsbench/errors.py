"""One exception hierarchy for lsbench.

Every error that reports bad input names the argument, the offending value and
where it sits (index, sample, field), so that a user can act on the message
without reading a traceback. The CLI maps :class:`LsbenchError` to exit code 2.
"""

from __future__ import annotations

from typing import Any

__all__ = [
    "ConvergenceError",
    "GridError",
    "HypothesisError",
    "InfeasibleSetpointError",
    "InputError",
    "LsbenchError",
    "PluginError",
]


class LsbenchError(Exception):
    """Base class of every error lsbench raises on purpose."""


class InputError(LsbenchError, ValueError):
    """An argument has a value the operation cannot accept.

    Attributes
    ----------
    argument:
        Name of the offending argument (``"k"``, ``"mu"``, ``"a"``, ...).
    value:
        The offending value, or ``None`` when the problem is structural.
    where:
        Human-readable location, e.g. ``"index 17 of sample 3"``.
    """

    def __init__(
        self, message: str, *, argument: str, value: Any = None, where: str = ""
    ) -> None:
        super().__init__(message)
        self.argument = argument
        self.value = value
        self.where = where


class GridError(InputError):
    """The age grid is not a uniform, increasing grid from 0 with at least 3 points."""


class InfeasibleSetpointError(InputError):
    """A setpoint violates the feasibility conditions of Proposition 1 (``prop:steady``)."""


class HypothesisError(LsbenchError, ValueError):
    """A theorem's hypothesis does not hold, so its constants do not exist.

    Attributes
    ----------
    quantity:
        Name of the quantity tested (e.g. ``"int k_min exp(-int mu_max)"``).
    value:
        Its computed value.
    """

    def __init__(self, message: str, *, quantity: str, value: float) -> None:
        super().__init__(message)
        self.quantity = quantity
        self.value = value


class ConvergenceError(LsbenchError, ArithmeticError):
    """An iterative solver stopped before meeting its tolerance."""


class PluginError(LsbenchError):
    """A plugin could not be loaded, registered or used."""
