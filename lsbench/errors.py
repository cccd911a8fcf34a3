"""One exception hierarchy for lsbench.

Every error that reports bad input names the argument, the offending value and
where it sits (index, sample, field), so that a user can act on the message
without reading a traceback. The CLI maps :class:`PluginError` (a plugin failed) to
exit code 3 and every other :class:`LsbenchError` (bad input) to exit code 2.
"""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from pydantic import ValidationError

__all__ = [
    "ConvergenceError",
    "GridError",
    "HypothesisError",
    "InfeasibleSetpointError",
    "InputError",
    "LsbenchError",
    "MissingExtraError",
    "PluginError",
    "PluginFault",
    "ValidationProblem",
    "plugin_call",
    "validation_problem",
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


class MissingExtraError(InputError):
    """A feature needs a package of an optional extra that is not installed.

    ``module`` is the missing top-level import (``"torch"``), ``extra`` the extra that
    installs it (``"learned"``); :mod:`lsbench.extras` builds the message.
    """

    def __init__(self, message: str, *, module: str, extra: str, where: str = "") -> None:
        super().__init__(message, argument="extra", value=extra, where=where)
        self.module = module
        self.extra = extra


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


@dataclass(frozen=True)
class ValidationProblem:
    """The first problem of a pydantic ``ValidationError``, in the words of our messages.

    ``where`` is the dotted location (``fallback`` at the top level), ``message`` pydantic's
    text on one line, ``value`` the offending input, ``count`` how many problems there were.
    """

    where: str
    message: str
    value: Any
    count: int
    kind: str

    def describe(self) -> str:
        """``"degree: Input should be greater than 0"``."""
        return f"{self.where}: {self.message}"


def validation_problem(exc: ValidationError, fallback: str = "(top level)") -> ValidationProblem:
    """The one conversion of a pydantic error into the parts of an :class:`InputError`."""
    errors = exc.errors()
    first = errors[0]
    return ValidationProblem(
        where=".".join(str(part) for part in first["loc"]) or fallback,
        message=" ".join(str(first["msg"]).split()),
        value=first.get("input"),
        count=len(errors),
        kind=str(first["type"]),
    )
class PluginFault(PluginError):
    """Plugin code raised: ``"krr-laplace.fit raised TypeError: ..."`` (the cause chained).

    Attributes
    ----------
    plugin, method:
        The registry name and the method (``fit``, ``predict``, ``save``, ...).
    """

    def __init__(self, plugin: str, method: str, exc: BaseException) -> None:
        super().__init__(f"{plugin}.{method} raised {type(exc).__name__}: {exc}")
        self.plugin = plugin
        self.method = method


@contextmanager
def plugin_call(plugin: str, method: str) -> Iterator[None]:
    """Turn an exception of plugin code into one :class:`PluginFault` line.

    lsbench's own errors (an :class:`InputError` the plugin raised on bad input, on
    purpose) pass through unchanged.
    """
    try:
        yield
    except LsbenchError:
        raise
    except Exception as exc:
        raise PluginFault(plugin, method, exc) from exc
