"""The one switch for lsbench's compiled kernels: numba modules imported on first use.

:func:`kernels` imports a kernel module (numba compiles it, or loads it from its on-disk
cache) the first time a caller asks, and remembers the answer; it returns ``None``, with
the reason in :func:`unavailable`, when ``LSBENCH_NO_JIT`` is set to anything but ``0``
or numba cannot be imported or compile the kernels. Callers then run their numpy path,
which stays the fallback and the oracle the kernels are tested against.
"""

from __future__ import annotations

import importlib
import os
from collections.abc import Iterator
from contextlib import contextmanager
from types import ModuleType

__all__ = ["asked", "hidden", "jit_disabled", "kernels", "unavailable"]

_LOADED: dict[str, ModuleType | None] = {}
_WHY: dict[str, str] = {}


def jit_disabled() -> bool:
    """Whether ``LSBENCH_NO_JIT`` asks for the numpy paths."""
    return os.environ.get("LSBENCH_NO_JIT", "0") not in ("", "0")


def kernels(module: str) -> ModuleType | None:
    """The kernel module ``module`` (e.g. ``"lsbench._compiled"``), or None."""
    if module not in _LOADED:
        _LOADED[module] = _load(module)
    return _LOADED[module]


def unavailable(module: str) -> str | None:
    """Why :func:`kernels` returned None for ``module`` (None when it did not)."""
    return _WHY.get(module)


def asked() -> dict[str, bool]:
    """The kernel modules asked for in this process, each with whether its kernels are in
    use (what a record's provenance says of the JIT); empty before the first ask."""
    return {name: module is not None for name, module in _LOADED.items()}


def _load(module: str) -> ModuleType | None:
    if jit_disabled():
        _WHY[module] = "LSBENCH_NO_JIT is set"
        return None
    try:
        return importlib.import_module(module)
    # A missing or broken numba, or a failed compile, leaves the numpy path in charge.
    except Exception as error:
        _WHY[module] = f"{type(error).__name__}: {error}"
        return None


@contextmanager
def hidden(module: str) -> Iterator[None]:
    """A block in which :func:`kernels` answers None for ``module``: its callers take
    their numpy path, as with ``LSBENCH_NO_JIT`` (benchmarks compare the two in one run)."""
    before = kernels(module)
    _LOADED[module] = None
    try:
        yield
    finally:
        _LOADED[module] = before
