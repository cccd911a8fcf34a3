"""Closed-loop control of the age-structured predator–prey system (sections
``sec-controllers``, ``sec-stabilization``, ``sec-sims``, ``sec-adaptive``).

A controller takes an approximator's ζ̂ values, never the approximator itself:
:func:`controller_gains` is the one place where ζ̂ enters κ̂, γ̂ and π̂0. Errors follow
the paper: ``e_i = ζ_i - ζ̂_i``.
"""

from lsbench.control.adaptive import (
    AdaptiveDataset,
    AdaptiveGains,
    AdaptiveRun,
    adaptive_dataset,
    simulate_adaptive,
    simulate_adaptive_batch,
)
from lsbench.control.closed_loop import (
    ClosedLoopCase,
    ClosedLoopRun,
    compare_with_exact,
    eta_of_state,
    run_closed_loop,
)
from lsbench.control.controller import (
    DEFAULT_BETA,
    DEFAULT_EPSILON,
    ControlLaw,
    ControllerGains,
    ReducedLaw,
    approximate_controller,
    check_beta_epsilon,
    controller_gains,
    nominal_controller,
    zeta_hat_from_errors,
)
from lsbench.control.equilibrium import Equilibrium, steady_state
from lsbench.control.metrics import DEFAULT_TOL, ClosedLoopMetrics, Comparison, score
from lsbench.control.pde import simulate_pde, simulate_pde_batch
from lsbench.control.plant import Plant, load_plant
from lsbench.control.reduced import eta_rhs, plant_coefficients, simulate_reduced
from lsbench.control.scenarios import (
    DEFAULT_PREDATOR,
    DEFAULT_PREY,
    DEFAULT_X1STAR0,
    IC_NAMES,
    default_plant,
    figure5_ic,
    figure6_estimates,
    initial_condition,
    manifold_ic,
    perturbed_ic,
)
from lsbench.control.stability import (
    CStar,
    StabilityConstants,
    UltimateBound,
    c_star,
    delta_u,
    in_d_star,
    lyapunov_v1,
    omega_c_boundary,
    phi1,
    phi2,
    r_eta,
    stability_constants,
    ultimate_bound,
)
from lsbench.control.trajectory import Trajectory

__all__ = [
    "DEFAULT_BETA",
    "DEFAULT_EPSILON",
    "DEFAULT_PREDATOR",
    "DEFAULT_PREY",
    "DEFAULT_TOL",
    "DEFAULT_X1STAR0",
    "IC_NAMES",
    "AdaptiveDataset",
    "AdaptiveGains",
    "AdaptiveRun",
    "CStar",
    "ClosedLoopCase",
    "ClosedLoopMetrics",
    "ClosedLoopRun",
    "Comparison",
    "ControlLaw",
    "ControllerGains",
    "Equilibrium",
    "Plant",
    "ReducedLaw",
    "StabilityConstants",
    "Trajectory",
    "UltimateBound",
    "adaptive_dataset",
    "approximate_controller",
    "c_star",
    "check_beta_epsilon",
    "compare_with_exact",
    "controller_gains",
    "default_plant",
    "delta_u",
    "eta_of_state",
    "eta_rhs",
    "figure5_ic",
    "figure6_estimates",
    "in_d_star",
    "initial_condition",
    "load_plant",
    "lyapunov_v1",
    "manifold_ic",
    "nominal_controller",
    "omega_c_boundary",
    "perturbed_ic",
    "phi1",
    "phi2",
    "plant_coefficients",
    "r_eta",
    "run_closed_loop",
    "score",
    "simulate_adaptive",
    "simulate_adaptive_batch",
    "simulate_pde",
    "simulate_pde_batch",
    "simulate_reduced",
    "stability_constants",
    "steady_state",
    "ultimate_bound",
    "zeta_hat_from_errors",
]
