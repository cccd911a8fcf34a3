"""lsbench: a plugin-based benchmark suite for approximators of the Lotka–Sharpe operator.

Re-exported here: the exact operators (:mod:`lsbench.operators`), the theory constants
(:mod:`lsbench.theory`), the approximator contract and registry (:mod:`lsbench.approximator`,
:mod:`lsbench.plugins`), the closed loop (:mod:`lsbench.control`) and the suite runner,
store and publishing (:mod:`lsbench.runner`, :mod:`lsbench.store`, :mod:`lsbench.publish`).
Importing lsbench does not import torch; the learned approximators do, when loaded.
"""

from lsbench.approximator import Approximator, ApproximatorOptions, NotFittedError
from lsbench.control import (
    ClosedLoopMetrics,
    ControlLaw,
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
from lsbench.publish import publish
from lsbench.runner import expand, run_suite
from lsbench.store import Store
from lsbench.suites import Suite, load_suite
from lsbench.theory import (
    Envelopes,
    Equilibrium,
    LipschitzConstants,
    lipschitz_bound,
    lipschitz_constants,
    paper_envelopes,
    raised_fertility_domain,
    steady_state,
)

__version__ = "0.1.0"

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
    "pi0",
    "publish",
    "raised_fertility_domain",
    "run_suite",
    "simulate_adaptive",
    "simulate_pde",
    "simulate_reduced",
    "solve_lotka_sharpe",
    "stable_age_profile",
    "steady_state",
    "survival",
]
