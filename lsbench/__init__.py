"""lsbench: a plugin-based benchmark suite for approximators of the Lotka–Sharpe operator.

The public API is re-exported here lazily: the exact operators (:mod:`lsbench.operators`),
the theory constants (:mod:`lsbench.theory`), the approximator contract and registry
(:mod:`lsbench.approximator`, :mod:`lsbench.plugins`), the closed loop
(:mod:`lsbench.control`), and the suite runner, store and publishing
(:mod:`lsbench.execution`, :mod:`lsbench.storage`, :mod:`lsbench.report`), and the
results API on pandas (:mod:`lsbench.api`: ``run_suite``, ``results``, ``board``,
``per_case``). A name's
module is imported on first access, so ``import lsbench`` (and ``import
lsbench.approximator``, which a plugin needs) loads no scipy, torch or matplotlib.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from lsbench._lazy import lazy_exports
from lsbench._version import __version__

# name -> the module that defines it. One table instead of eager imports: every spawned
# worker and every CLI start pays only for what it touches.
_EXPORTS: dict[str, str] = {
    **dict.fromkeys(("Approximator", "ApproximatorOptions", "NotFittedError"),
                    "lsbench.approximator"),
    **dict.fromkeys(
        ("ClosedLoopMetrics", "ControlLaw", "Equilibrium", "Plant", "Trajectory",
         "adaptive_dataset", "approximate_controller", "c_star", "compare_with_exact",
         "controller_gains", "default_plant", "nominal_controller", "simulate_adaptive",
         "simulate_pde", "simulate_reduced", "steady_state"),
        "lsbench.control"),
    **dict.fromkeys(
        ("ConvergenceError", "GridError", "HypothesisError", "InfeasibleSetpointError",
         "InputError", "LsbenchError", "PluginError"),
        "lsbench.errors"),
    **dict.fromkeys(("AgeGrid", "age_grid"), "lsbench.grid"),
    "hookimpl": "lsbench.hookspecs",
    **dict.fromkeys(
        ("LotkaSharpeSolution", "characteristic", "gamma", "kappa", "lotka_sharpe",
         "net_reproduction", "pi0", "solve_lotka_sharpe", "stable_age_profile", "survival"),
        "lsbench.operators"),
    **dict.fromkeys(("get_approximator", "get_registry"), "lsbench.plugins"),
    "publish": "lsbench.report.publish",
    "expand": "lsbench.execution.plan",
    # The high-level API (pandas loads inside these functions, not here).
    **dict.fromkeys(("board", "per_case", "results", "run_suite"), "lsbench.api"),
    "Store": "lsbench.storage.store",
    **dict.fromkeys(("Suite", "load_suite"), "lsbench.suites"),
    **dict.fromkeys(
        ("Envelopes", "LipschitzConstants", "lipschitz_bound", "lipschitz_constants",
         "paper_envelopes", "raised_fertility_domain"),
        "lsbench.theory"),
}

__all__ = [
    "AgeGrid",
    "Approximator",
    "ApproximatorOptions",
    "ClosedLoopMetrics",
    "ControlLaw",
    "ConvergenceError",
    "Envelopes",
    "Equilibrium",
    "GridError",
    "HypothesisError",
    "InfeasibleSetpointError",
    "InputError",
    "LipschitzConstants",
    "LotkaSharpeSolution",
    "LsbenchError",
    "NotFittedError",
    "Plant",
    "PluginError",
    "Store",
    "Suite",
    "Trajectory",
    "__version__",
    "adaptive_dataset",
    "age_grid",
    "approximate_controller",
    "board",
    "c_star",
    "characteristic",
    "compare_with_exact",
    "controller_gains",
    "default_plant",
    "expand",
    "gamma",
    "get_approximator",
    "get_registry",
    "hookimpl",
    "kappa",
    "lipschitz_bound",
    "lipschitz_constants",
    "load_suite",
    "lotka_sharpe",
    "net_reproduction",
    "nominal_controller",
    "paper_envelopes",
    "per_case",
    "pi0",
    "publish",
    "raised_fertility_domain",
    "results",
    "run_suite",
    "simulate_adaptive",
    "simulate_pde",
    "simulate_reduced",
    "solve_lotka_sharpe",
    "stable_age_profile",
    "steady_state",
    "survival",
]


__getattr__, __dir__ = lazy_exports(__name__, _EXPORTS, globals())


if TYPE_CHECKING:
    from lsbench.api import board, per_case, results, run_suite
    from lsbench.approximator import Approximator, ApproximatorOptions, NotFittedError
    from lsbench.control import (
        ClosedLoopMetrics,
        ControlLaw,
        Equilibrium,
        Plant,
        Trajectory,
        adaptive_dataset,
        approximate_controller,
        c_star,
        compare_with_exact,
        controller_gains,
        default_plant,
        nominal_controller,
        simulate_adaptive,
        simulate_pde,
        simulate_reduced,
        steady_state,
    )
    from lsbench.errors import (
        ConvergenceError,
        GridError,
        HypothesisError,
        InfeasibleSetpointError,
        InputError,
        LsbenchError,
        PluginError,
    )
    from lsbench.execution.plan import expand
    from lsbench.grid import AgeGrid, age_grid
    from lsbench.hookspecs import hookimpl
    from lsbench.operators import (
        LotkaSharpeSolution,
        characteristic,
        gamma,
        kappa,
        lotka_sharpe,
        net_reproduction,
        pi0,
        solve_lotka_sharpe,
        stable_age_profile,
        survival,
    )
    from lsbench.plugins import get_approximator, get_registry
    from lsbench.report.publish import publish
    from lsbench.storage.store import Store
    from lsbench.suites import Suite, load_suite
    from lsbench.theory import (
        Envelopes,
        LipschitzConstants,
        lipschitz_bound,
        lipschitz_constants,
        paper_envelopes,
        raised_fertility_domain,
    )
