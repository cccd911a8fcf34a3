"""One exception hierarchy for lsbench.

Every error that reports bad input names the argument, the offending value and
where it sits (index, sample, field), so that a user can act on the message
without reading a traceback. The CLI maps :class:`PluginError` (a plugin failed) to
exit code 3 and every other :class:`LsbenchError` (bad input) to exit code 2.
"""

from __future__ import annotations

import os
import re
import signal
import stat
import threading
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
    "escape_text",
    "exception_text",
    "input_file_problem",
    "interrupt_mark",
    "is_plugin_exit",
    "plugin_call",
    "safe_text",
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


# C0 and C1 control characters but the tab and the newline, DEL, and the bidirectional
# overrides and isolates: free text (a failure's reason, a traceback) keeps its lines,
# and nothing in it reaches a terminal, a README or a web page as a command.
_UNSAFE_IN_TEXT = re.compile("[\x00-\x08\x0b-\x1f\x7f-\x9f\u202a-\u202e\u2066-\u2069]")


def _escaped(match: re.Match[str]) -> str:
    code = ord(match.group())
    return f"\\x{code:02x}" if code < 0x100 else f"\\u{code:04x}"


def escape_text(text: str) -> str:
    """``text`` with its unsafe characters (see ``_UNSAFE_IN_TEXT``) shown as ``\\xNN``
    (``\\uNNNN``), its length otherwise kept."""
    return _UNSAFE_IN_TEXT.sub(_escaped, text)


def safe_text(text: str, limit: int, *, tail: bool = False) -> str:
    """``text`` with its unsafe characters shown as ``\\xNN`` (``\\uNNNN``), cut to at most
    ``limit`` characters: its head, or (``tail``) its end, with a note of what was cut."""
    total = len(text)
    # Cut before escaping too, so that a message of megabytes is not escaped whole.
    escaped = escape_text(text[-limit:] if tail else text[:limit])
    if total <= limit and len(escaped) <= limit:
        return escaped
    note = f"[cut to {limit} of {total} characters]"
    keep = max(limit - len(note) - 1, 0)
    return f"{note} {escaped[-keep:]}" if tail else f"{escaped[:keep]} {note}"


def exception_text(exc: BaseException, limit: int = 2000) -> str:
    """``"Type: message"`` of ``exc``, safe to record and print (:func:`safe_text`): a
    plugin's exception whose ``__str__`` itself raises is described, not re-raised."""
    name = type(exc).__name__
    try:
        message = str(exc)
    except Exception as inner:  # plugin code: any failure of its __str__ is described
        message = f"<unprintable: its __str__ raised {type(inner).__name__}>"
    return safe_text(f"{name}: {message}" if message else name, limit)


def input_file_problem(path: str | os.PathLike[str]) -> str | None:
    """Why ``path`` cannot be read as an input file, in a few words (``"no such file"``,
    ``"a FIFO (named pipe), not a regular file"``, ...), or None for a regular file (links
    followed). Reading a FIFO would block, and a device may never end."""
    try:
        mode = os.stat(path).st_mode
    except FileNotFoundError:
        return "no such file"
    except (OSError, ValueError) as exc:
        return f"cannot be read ({getattr(exc, 'strerror', None) or exc})"
    for test, what in ((stat.S_ISREG, ""), (stat.S_ISDIR, "a folder"),
                       (stat.S_ISFIFO, "a FIFO (named pipe)"), (stat.S_ISSOCK, "a socket"),
                       (stat.S_ISCHR, "a device node"), (stat.S_ISBLK, "a device node")):
        if test(mode):
            return f"{what}, not a regular file" if what else None
    return "not a regular file"


class PluginFault(PluginError):
    """Plugin code raised: ``"krr-laplace.fit raised TypeError: ..."`` (the cause chained).

    Attributes
    ----------
    plugin, method:
        The registry name and the method (``fit``, ``predict``, ``save``, ...).
    """

    def __init__(self, plugin: str, method: str, exc: BaseException) -> None:
        super().__init__(f"{plugin}.{method} raised {exception_text(exc)}")
        self.plugin = plugin
        self.method = method


# Who owns a SystemExit or a KeyboardInterrupt raised while plugin code runs. A plugin
# that calls sys.exit() (or raises KeyboardInterrupt itself) has failed: lsbench must
# neither stop with the plugin's exit code nor pass a CI gate on it. The user's Ctrl-C
# must still stop lsbench. The rule: SystemExit from plugin code is always the plugin's;
# a KeyboardInterrupt is the user's only when SIGINT delivered it. In the main thread,
# Python's default SIGINT handler is replaced by one that raises the same
# KeyboardInterrupt and counts the signals; a KeyboardInterrupt met while the count has
# not moved since the plugin call began was raised synchronously by code, so it is the
# plugin's. Where SIGINT is ignored, or outside the main thread (signals reach only the
# main thread), no signal can raise it, so it is the plugin's too. Under a SIGINT
# handler of somebody else's, lsbench cannot tell and treats it as the user's.
_SIGINTS = 0


def _count_sigint(signum: int, frame: object) -> None:
    global _SIGINTS
    _SIGINTS += 1
    raise KeyboardInterrupt


def interrupt_mark() -> int | None:
    """The SIGINTs counted so far (installing the counting handler in place of Python's
    default one), or ``None`` when a KeyboardInterrupt cannot be attributed."""
    in_main = threading.current_thread() is threading.main_thread()
    handler = signal.getsignal(signal.SIGINT)
    if in_main and handler is signal.default_int_handler:
        signal.signal(signal.SIGINT, _count_sigint)
        handler = _count_sigint
    if not in_main or handler in (_count_sigint, signal.SIG_IGN, signal.SIG_DFL):
        return _SIGINTS
    return None


def is_plugin_exit(exc: BaseException, mark: int | None) -> bool:
    """Whether ``exc``, raised by plugin code called after :func:`interrupt_mark` gave
    ``mark``, is a failure of the plugin: any ``SystemExit`` (code 0 included), and a
    ``KeyboardInterrupt`` that no SIGINT of the user's delivered."""
    if isinstance(exc, SystemExit):
        return True
    if isinstance(exc, KeyboardInterrupt):
        in_main = threading.current_thread() is threading.main_thread()
        return mark is not None and (not in_main or mark == _SIGINTS)
    return False


@contextmanager
def plugin_call(plugin: str, method: str) -> Iterator[None]:
    """Turn an exception of plugin code into one :class:`PluginFault` line.

    lsbench's own errors (an :class:`InputError` the plugin raised on bad input, on
    purpose) pass through unchanged. ``SystemExit`` and a ``KeyboardInterrupt`` the
    plugin raised itself are faults of the plugin too; the user's Ctrl-C passes
    (:func:`is_plugin_exit`).
    """
    mark = interrupt_mark()
    try:
        yield
    except LsbenchError:
        raise
    except Exception as exc:
        raise PluginFault(plugin, method, exc) from exc
    except (SystemExit, KeyboardInterrupt) as exc:
        if not is_plugin_exit(exc, mark):
            raise
        raise PluginFault(plugin, method, exc) from exc
