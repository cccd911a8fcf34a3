"""The one check of a pool's size and of a cell's time and memory limits, shared by every
executor."""

from __future__ import annotations

import math
import re
from typing import TYPE_CHECKING

from lsbench.errors import InputError

if TYPE_CHECKING:
    from lsbench.plugins import Registry

__all__ = ["MAX_CELL_MEMORY", "MAX_CELL_TIMEOUT_S", "MIN_CELL_MEMORY", "MIN_CELL_TIMEOUT_S",
           "check_cell_memory", "check_cell_timeout", "check_workers", "describe_memory",
           "out_of_memory", "parse_memory", "refuse_starved"]

# Below this a worker cannot even report a cell's start and end in time: every cell would
# fail, and a timer this short fires before the code that handles it is reached.
MIN_CELL_TIMEOUT_S = 0.1
# 30 days: past it the timers and waits of the platform overflow (time_t, poll's int ms);
# leaving the limit out means no limit.
MAX_CELL_TIMEOUT_S = 30 * 86_400.0
# A worker process maps about 600 MiB once it has imported NumPy and lsbench, before its
# first cell: below this much address space it cannot even start (a number of bytes or KiB
# given for MiB). The cap is far past any machine (and fits RLIMIT_AS).
MIN_CELL_MEMORY = 256 << 20
MAX_CELL_MEMORY = 1 << 60
# How an allocation that failed reads (lower case), beyond a MemoryError's type.
_OUT_OF_MEMORY = ("memoryerror", "can't allocate memory", "cannot allocate memory",
                  "bad_alloc", "out of memory", "failed to map segment")
_UNITS = {"": 1 << 20, "k": 1 << 10, "m": 1 << 20, "g": 1 << 30, "t": 1 << 40}
_MEMORY = re.compile(r"\s*(\d+(?:\.\d*)?|\.\d+)\s*([kmgt]?)(?:i?b)?\s*", re.IGNORECASE)


def check_workers(workers: int, argument: str = "workers") -> int:
    """``workers`` if it is at least 1, else an :class:`InputError` naming ``argument``."""
    if workers < 1:
        raise InputError(f"{argument} must be at least 1, got {workers}", argument=argument,
                         value=workers)
    return workers


def check_cell_timeout(timeout: float | None, argument: str = "cell_timeout") -> float | None:
    """``timeout`` (seconds) if it is ``None`` or between :data:`MIN_CELL_TIMEOUT_S` and
    :data:`MAX_CELL_TIMEOUT_S`, else an :class:`InputError` naming ``argument``."""
    if timeout is not None and not (math.isfinite(timeout)
                                    and MIN_CELL_TIMEOUT_S <= timeout <= MAX_CELL_TIMEOUT_S):
        raise InputError(f"{argument} must be a positive number of seconds from "
                         f"{MIN_CELL_TIMEOUT_S:g} to {MAX_CELL_TIMEOUT_S:.0f} (30 days; leave "
                         f"it out for no limit), got {timeout}", argument=argument,
                         value=timeout)
    return timeout


def describe_memory(size: int) -> str:
    """``size`` bytes as the largest whole-ish binary unit: ``512 MiB``, ``1.5 GiB``."""
    for unit, scale in (("EiB", 1 << 60), ("PiB", 1 << 50), ("TiB", 1 << 40), ("GiB", 1 << 30),
                        ("MiB", 1 << 20), ("KiB", 1 << 10)):
        if size >= scale:
            return f"{size / scale:.4g} {unit}"
    return f"{size} B"


def parse_memory(text: str, argument: str = "--cell-memory") -> int:
    """``text`` as a number of bytes: a number of MiB (``512``), or one with a binary unit,
    ``K``, ``M``, ``G`` or ``T`` (``512M``, ``2G``, ``1.5GiB``; case does not matter).
    Checked by :func:`check_cell_memory`; an :class:`InputError` names ``argument``."""
    match = _MEMORY.fullmatch(text)
    if match is None:
        raise InputError(f"{argument} is a size in MiB or with a unit (512, 512M, 2G, 1.5GiB), "
                         f"got {text!r}", argument=argument, value=text)
    size = float(match.group(1)) * _UNITS[match.group(2).lower()]
    if not math.isfinite(size) or size > MAX_CELL_MEMORY:  # as a float: int() may round
        raise _bad_size(argument, text)
    checked = check_cell_memory(int(size), argument, shown=text)
    assert checked is not None
    return checked


def _bad_size(argument: str, value: str) -> InputError:
    return InputError(f"{argument} must be from {describe_memory(MIN_CELL_MEMORY)} to "
                      f"{describe_memory(MAX_CELL_MEMORY)} (leave it out for no limit), "
                      f"got {value}", argument=argument, value=value)


def check_cell_memory(size: int | None, argument: str = "cell_memory", *,
                      shown: str | None = None) -> int | None:
    """``size`` (bytes of address space per worker process, RLIMIT_AS) if it is ``None``
    or between :data:`MIN_CELL_MEMORY` and :data:`MAX_CELL_MEMORY`, else an
    :class:`InputError` naming ``argument`` (and the value as given, ``shown``)."""
    if size is None:
        return None
    if isinstance(size, bool) or not isinstance(size, int) or not (
            MIN_CELL_MEMORY <= size <= MAX_CELL_MEMORY):
        raise _bad_size(argument, shown if shown is not None else repr(size))
    return size


def refuse_starved(registry: Registry) -> None:
    """Collect ``registry``'s components, as a worker process starts. A plugin that failed
    to load for want of memory (the worker's ``--cell-memory``) fails the worker's start
    with a :class:`MemoryError` saying so, instead of being skipped as a broken plugin is:
    every cell would then fail on a name it could not find."""
    registry.load_components()
    for failure in registry.failures:
        if out_of_memory(failure.error):
            raise MemoryError(f"{failure.provider.describe()} failed to load: {failure.error}")


def out_of_memory(text: str) -> bool:
    """Whether an error's text says an allocation failed: Python's and NumPy's
    MemoryError, a C library's, PyTorch's, or the loader's for a shared library."""
    lowered = text.lower()
    return any(sign in lowered for sign in _OUT_OF_MEMORY)
