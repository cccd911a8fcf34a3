"""lsbench: a plugin-based benchmark suite for approximators of the Lotka–Sharpe operator.

The exact operators of the paper are re-exported here; see :mod:`lsbench.operators`.
"""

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

__version__ = "0.1.0"

__all__ = [
    "AgeGrid",
    "ConvergenceError",
    "GridError",
    "HypothesisError",
    "InfeasibleSetpointError",
    "InputError",
    "LotkaSharpeSolution",
    "LsbenchError",
    "PluginError",
    "__version__",
    "age_grid",
    "characteristic",
    "gamma",
    "kappa",
    "lotka_sharpe",
    "net_reproduction",
    "pi0",
    "solve_lotka_sharpe",
    "stable_age_profile",
    "survival",
]
