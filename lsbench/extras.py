"""The optional dependencies of lsbench, and the one message that names the missing one.

``pip install lsbench`` gives the numeric core (the exact solver, the numeric
approximators, the tasks, the store). Four groups of features need a heavy package
that is an extra of the distribution (``[project.optional-dependencies]``):

- ``learned`` (torch): the learned approximators, ``torch_forward`` and the gradient
  attack of the Lipschitz task;
- ``dask`` (distributed): ``lsbench run --executor dask``;
- ``publish`` (matplotlib): the figures of ``lsbench publish`` and ``simulate --plot``;
- ``neuralop`` (neuraloperator): the ``neuralop-fno`` approximator.

Those packages are imported inside the functions that use them, so a missing one
surfaces as a :class:`ModuleNotFoundError` when a feature is used, not on
``import lsbench``. :func:`missing_extra` turns that error (raised directly, or chained
under a :class:`~lsbench.errors.PluginFault`) into one
:class:`~lsbench.errors.MissingExtraError` line, which the CLI prints with exit code 2;
:func:`describe_missing` gives the same hint as text, for a failure record's reason.
"""

from __future__ import annotations

import sys
from collections.abc import Iterator, Mapping
from types import MappingProxyType

from lsbench.errors import MissingExtraError, PluginFault

__all__ = ["EXTRAS", "describe_missing", "install_hint", "missing_extra", "missing_module"]

# Top-level import name -> the extra of lsbench that installs it.
EXTRAS: Mapping[str, str] = MappingProxyType({
    "torch": "learned",
    "distributed": "dask",
    "dask": "dask",
    "matplotlib": "publish",
    "neuralop": "neuralop",
})
DISTRIBUTION = "lsbench"


def install_hint(module: str) -> str:
    """``"needs torch: pip install 'lsbench[learned]'"`` for a module of :data:`EXTRAS`."""
    top = module.partition(".")[0]
    return f"needs {top}: pip install '{DISTRIBUTION}[{EXTRAS[top]}]'"


def _chain(exc: BaseException) -> Iterator[BaseException]:
    """``exc`` and the exceptions it was raised from or during, outermost first."""
    seen: set[int] = set()
    current: BaseException | None = exc
    while current is not None and id(current) not in seen:
        seen.add(id(current))
        yield current
        current = current.__cause__ or (
            None if current.__suppress_context__ else current.__context__)


def _is_absent(name: str) -> bool:
    """Whether the module ``name`` failed because its extra is not installed.

    A missing submodule of a package that did import (``torch._C`` of a broken build)
    is a broken install, not a missing extra.
    """
    top = name.partition(".")[0]
    return top in EXTRAS and (name == top or sys.modules.get(top) is None)


def missing_module(exc: BaseException) -> str | None:
    """The top-level name of the extra's module whose absence raised ``exc``, else None.

    Looks through ``exc``'s chain (``raise ... from``, and errors raised while handling
    another), so a plugin's :class:`~lsbench.errors.PluginFault` over a
    ``ModuleNotFoundError: No module named 'torch'`` answers ``"torch"``.
    """
    for error in _chain(exc):
        if isinstance(error, ModuleNotFoundError) and error.name and _is_absent(error.name):
            return error.name.partition(".")[0]
    return None


def describe_missing(exc: BaseException) -> str | None:
    """``"needs torch: pip install 'lsbench[learned]'"`` when ``exc`` comes from a missing
    extra (see :func:`missing_module`), else None: the hint a failure record appends."""
    module = missing_module(exc)
    return None if module is None else install_hint(module)


def _what(exc: BaseException) -> str:
    for error in _chain(exc):
        if isinstance(error, PluginFault):
            return f"{error.plugin}.{error.method}"
    return "this command"


def missing_extra(exc: BaseException, what: str | None = None) -> MissingExtraError | None:
    """The one-line error for ``exc`` when a missing extra caused it, else None.

    ``what`` names the feature (``"--executor dask"``); by default the plugin method of
    a :class:`~lsbench.errors.PluginFault` in the chain (``"fno.fit"``), else
    ``"this command"``. The message reads
    ``"fno.fit needs torch: pip install 'lsbench[learned]'"``.
    """
    module = missing_module(exc)
    if module is None:
        return None
    where = what if what is not None else _what(exc)
    return MissingExtraError(f"{where} {install_hint(module)}", module=module,
                             extra=EXTRAS[module], where=where)
