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
    from lsbench.components import Scenario, SplitInfo, Task

__all__ = [
    "PROJECT_NAME",
    "hookimpl",
    "hookspec",
    "register_approximators",
    "register_scenarios",
    "register_splits",
    "register_tasks",
]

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


@hookspec
def register_tasks(register: Callable[[type[Task]], None]) -> None:
    """Register benchmark tasks: what is measured about one approximator.

    Call ``register(cls)`` once per task class (:class:`lsbench.components.Task`: ``name``,
    ``version``, ``Options``, ``metrics`` and ``run(approximator, context, seed)``).
    The built-in tasks (accuracy, cost, lipschitz, closed-loop, adaptive) come
    through this hook too.

    :param register: Callback taking a task class (not an instance); a name another
        provider registers too is a conflict, refused only where it is used.
    """


@hookspec
def register_splits(register: Callable[[SplitInfo, str], None]) -> None:
    """Register dataset splits: families of (k, μ) and out-of-distribution shifts.

    Call ``register(info, name)`` with a :class:`lsbench.components.SplitInfo`
    (default size, forced grid size or ``None``, a deterministic
    ``build(DatasetSpec) -> Dataset``, a description). Suites name splits by ``name``.

    :param register: Callback taking ``(info, name)``.
    """


@hookspec
def register_scenarios(register: Callable[[Scenario], None]) -> None:
    """Register closed-loop scenarios: plants and initial-condition sets.

    Call ``register(scenario)`` with a :class:`lsbench.components.Scenario`:
    ``kind="plant"`` builds a :class:`~lsbench.control.plant.Plant` from an age grid,
    ``kind="initial-condition"`` builds the (2, n) initial densities from the
    equilibrium, the grid and an optional η0 (``lsbench simulate --ic NAME``).

    :param register: Callback taking a :class:`~lsbench.components.Scenario`.
    """
