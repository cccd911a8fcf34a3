"""The one check of a pool's size and of a cell's time limit, shared by every executor."""

from __future__ import annotations

import math

from lsbench.errors import InputError

__all__ = ["check_cell_timeout", "check_workers"]


def check_workers(workers: int, argument: str = "workers") -> int:
    """``workers`` if it is at least 1, else an :class:`InputError` naming ``argument``."""
    if workers < 1:
        raise InputError(f"{argument} must be at least 1, got {workers}", argument=argument,
                         value=workers)
    return workers


def check_cell_timeout(timeout: float | None, argument: str = "cell_timeout") -> float | None:
    """``timeout`` (seconds) if it is ``None`` or finite and positive, else an InputError."""
    if timeout is not None and not (math.isfinite(timeout) and timeout > 0):
        raise InputError(f"{argument} must be a positive number of seconds, got {timeout}",
                         argument=argument, value=timeout)
    return timeout
