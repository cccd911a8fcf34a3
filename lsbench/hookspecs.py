"""The hook specifications of lsbench: what a plugin may implement.

A plugin is any module (or object) with functions decorated by :data:`hookimpl`
whose names match a specification below. lsbench finds plugins through the
``lsbench`` entry-point group of installed distributions, through local files
passed as ``--plugin PATH``, and through the built-ins in ``lsbench_plugins``,
which register exactly the way an outside plugin does. See ``docs/plugins.md``.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import TYPE_CHECKING

import pluggy

if TYPE_CHECKING:
    from lsbench.approximator import Approximator

__all__ = ["PROJECT_NAME", "hookimpl", "hookspec", "register_approximators"]

# The pluggy project name, which is also the entry-point group.
PROJECT_NAME = "lsbench"

hookspec = pluggy.HookspecMarker(PROJECT_NAME)
hookimpl = pluggy.HookimplMarker(PROJECT_NAME)


@hookspec
def register_approximators(register: Callable[[type[Approximator]], None]) -> None:
    """Register approximators of the Lotka–Sharpe operator G_LS (eq. ``Lotkasharpe``).

    Call ``register`` once per approximator class. The class must subclass
    :class:`lsbench.approximator.Approximator` and carry a ``name`` that no other
    plugin registers; lsbench records which plugin (and distribution) provided it.

    :param register: Callback taking an :class:`~lsbench.approximator.Approximator`
        subclass (the class, not an instance: lsbench constructs instances with the
        user's options, or through the class's ``load`` for a checkpoint).
    """
