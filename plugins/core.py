"""lsbench's core plugin: the built-in tasks, splits and scenarios, through the public hooks.

Registered as the entry point ``core`` of the ``lsbench`` distribution, which
``LSBENCH_PLUGINS`` never filters out (it registers no approximator). An outside
plugin adds tasks, splits and scenarios through the same three hooks.
"""

from __future__ import annotations

from typing import Any

from lsbench.hookspecs import hookimpl

__all__ = ["register_scenarios", "register_splits", "register_tasks"]


@hookimpl
def register_tasks(register: Any) -> None:
    from lsbench.tasks.accuracy import AccuracyTask
    from lsbench.tasks.adaptive import AdaptiveTask
    from lsbench.tasks.closed_loop import ClosedLoopTask
    from lsbench.tasks.cost import CostTask
    from lsbench.tasks.lipschitz import LipschitzTask

    for task in (AccuracyTask, CostTask, LipschitzTask, ClosedLoopTask, AdaptiveTask):
        register(task)


@hookimpl
def register_splits(register: Any) -> None:
    from lsbench.control.adaptive_split import ADAPTIVE_SPLITS
    from lsbench.data.datasets import BUILTIN_SPLITS

    for name, info in {**BUILTIN_SPLITS, **ADAPTIVE_SPLITS}.items():
        register(info, name)


@hookimpl
def register_scenarios(register: Any) -> None:
    from lsbench.control.scenarios import BUILTIN_SCENARIOS

    for scenario in BUILTIN_SCENARIOS:
        register(scenario)
