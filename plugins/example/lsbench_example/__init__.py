"""An example lsbench plugin: an approximator, a task and a closed-loop scenario.

- ``example-ridge`` (``register_approximators``, in :mod:`lsbench_example.ridge`): ridge
  regression of ζ on Euler–Lotka features, saved as JSON. ``lsbench new approximator
  NAME --kind learned`` writes that module, renamed, as a new plugin's;
- ``sign-bias`` (``register_tasks``): the fraction of cases where ζ̂ overestimates ζ,
  and the mean signed error, on each split of the task spec;
- ``doubled-predator`` (``register_scenarios``): an initial condition with the prey at
  its equilibrium and the predator at twice it (``lsbench simulate --ic
  doubled-predator``).

The entry point names this module: pluggy finds the hooks among its attributes, the
imported ``register_approximators`` included.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray

from lsbench.approximator import Approximator
from lsbench.control.scenarios import Scenario
from lsbench.hookspecs import hookimpl
from lsbench.storage.records import Metric
from lsbench.tasks import MetricSpec, TaskBase, TaskContext, TaskOptions, checked_predict

from .ridge import ExampleRidge, ExampleRidgeOptions, features, register_approximators

__all__ = ["DOUBLED_PREDATOR", "ExampleRidge", "ExampleRidgeOptions", "SignBiasTask",
           "features", "register_approximators", "register_scenarios", "register_tasks"]

FloatArray = NDArray[np.float64]


class SignBiasOptions(TaskOptions):
    """Options of :class:`SignBiasTask`: none beyond the base."""


class SignBiasTask(TaskBase[SignBiasOptions]):
    """The share of overestimates and the mean signed error ζ̂ − ζ on each split."""

    name = "sign-bias"
    version = "1"
    Options = SignBiasOptions
    metrics = (MetricSpec("overestimate_fraction", "overestimates", unit="1", better="none"),
               MetricSpec("mean_error", "bias", unit="1/time", better="none", primary=True))

    def run(self, approximator: Approximator, context: TaskContext, seed: int) -> list[Metric]:
        out = []
        for split in context.task.splits:
            a, k, mu, zeta = context.cases(split)
            error = checked_predict(approximator, k, mu, a) - zeta
            out += [Metric(name="overestimate_fraction", value=float(np.mean(error > 0)),
                           split=split, better="none"),
                    Metric(name="mean_error", value=float(error.mean()), unit="1/time",
                           split=split, better="none")]
        return out


def _doubled_predator(eq: Any, grid: Any, eta0: Any) -> FloatArray:
    return np.stack([eq.x1star, 2.0 * eq.x2star])


DOUBLED_PREDATOR = Scenario("doubled-predator", "initial-condition", _doubled_predator,
                            "prey at equilibrium, predator at twice its equilibrium")


@hookimpl
def register_tasks(register: Any) -> None:
    register(SignBiasTask)


@hookimpl
def register_scenarios(register: Any) -> None:
    register(DOUBLED_PREDATOR)
