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
    "PluginError",
    "__version__",
    "age_grid",
    "characteristic",
    "gamma",
    "kappa",
    "lipschitz_bound",
    "lipschitz_constants",
    "lotka_sharpe",
    "net_reproduction",
    "paper_envelopes",
    "pi0",
    "raised_fertility_domain",
    "solve_lotka_sharpe",
    "stable_age_profile",
    "steady_state",
    "survival",
]
