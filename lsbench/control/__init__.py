"""Closed-loop control of the age-structured predator–prey system (sections
``sec-controllers``, ``sec-stabilization``, ``sec-sims``, ``sec-adaptive``).

A controller takes an approximator's ζ̂ values, never the approximator itself:
:func:`controller_gains` is the one place where ζ̂ enters κ̂, γ̂ and π̂0. Errors follow
the paper: ``e_i = ζ_i - ζ̂_i``.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from lsbench._lazy import lazy_exports

# name -> the module that defines it, imported on first access: a caller of one
# submodule (the scenarios, the plant) does not load the integrators of the others.
_EXPORTS: dict[str, str] = {
    "AdaptiveDataset": "lsbench.control.adaptive",
    "AdaptiveGains": "lsbench.control.adaptive",
    "AdaptiveRun": "lsbench.control.adaptive",
    "TheoremBounds": "lsbench.control.certificate",
    "certified_delta": "lsbench.control.certificate",
    "certified_delta_many": "lsbench.control.certificate",
    "closed_loop_offset": "lsbench.control.certificate",
    "theorem_bounds": "lsbench.control.certificate",
    "adaptive_dataset": "lsbench.control.adaptive",
    "simulate_adaptive": "lsbench.control.adaptive",
    "simulate_adaptive_batch": "lsbench.control.adaptive",
    "ClosedLoopCase": "lsbench.control.closed_loop",
    "ClosedLoopRun": "lsbench.control.closed_loop",
    "compare_with_exact": "lsbench.control.closed_loop",
    "eta_of_state": "lsbench.control.closed_loop",
    "run_closed_loop": "lsbench.control.closed_loop",
    "DEFAULT_BETA": "lsbench.control.controller",
    "DEFAULT_EPSILON": "lsbench.control.controller",
    "ControlLaw": "lsbench.control.controller",
    "ControllerGains": "lsbench.control.controller",
    "ReducedLaw": "lsbench.control.controller",
    "approximate_controller": "lsbench.control.controller",
    "check_beta_epsilon": "lsbench.control.controller",
    "controller_gains": "lsbench.control.controller",
    "nominal_controller": "lsbench.control.controller",
    "zeta_hat_from_errors": "lsbench.control.controller",
    "Equilibrium": "lsbench.control.equilibrium",
    "steady_state": "lsbench.control.equilibrium",
    "DEFAULT_TOL": "lsbench.control.metrics",
    "ClosedLoopMetrics": "lsbench.control.metrics",
    "Comparison": "lsbench.control.metrics",
    "score": "lsbench.control.metrics",
    "simulate_pde": "lsbench.control.pde",
    "simulate_pde_batch": "lsbench.control.pde",
    "Plant": "lsbench.control.plant",
    "load_plant": "lsbench.control.plant",
    "eta_rhs": "lsbench.control.reduced",
    "plant_coefficients": "lsbench.control.reduced",
    "simulate_reduced": "lsbench.control.reduced",
    "DEFAULT_PREDATOR": "lsbench.control.scenarios",
    "DEFAULT_PREY": "lsbench.control.scenarios",
    "DEFAULT_X1STAR0": "lsbench.control.scenarios",
    "IC_NAMES": "lsbench.control.scenarios",
    "default_plant": "lsbench.control.scenarios",
    "figure5_ic": "lsbench.control.scenarios",
    "figure6_estimates": "lsbench.control.scenarios",
    "initial_condition": "lsbench.control.scenarios",
    "manifold_ic": "lsbench.control.scenarios",
    "perturbed_ic": "lsbench.control.scenarios",
    "CStar": "lsbench.control.stability",
    "StabilityConstants": "lsbench.control.stability",
    "UltimateBound": "lsbench.control.stability",
    "c_star": "lsbench.control.stability",
    "delta_u": "lsbench.control.stability",
    "in_d_star": "lsbench.control.stability",
    "lyapunov_v1": "lsbench.control.stability",
    "omega_c_boundary": "lsbench.control.stability",
    "phi1": "lsbench.control.stability",
    "phi2": "lsbench.control.stability",
    "r_eta": "lsbench.control.stability",
    "stability_constants": "lsbench.control.stability",
    "ultimate_bound": "lsbench.control.stability",
    "Trajectory": "lsbench.control.trajectory",
}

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
    "TheoremBounds",
    "Trajectory",
    "UltimateBound",
    "adaptive_dataset",
    "approximate_controller",
    "c_star",
    "certified_delta",
    "certified_delta_many",
    "check_beta_epsilon",
    "closed_loop_offset",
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
    "theorem_bounds",
    "ultimate_bound",
    "zeta_hat_from_errors",
]


__getattr__, __dir__ = lazy_exports(__name__, _EXPORTS, globals())


if TYPE_CHECKING:
    from lsbench.control.adaptive import (
        AdaptiveDataset,
        AdaptiveGains,
        AdaptiveRun,
        adaptive_dataset,
        simulate_adaptive,
        simulate_adaptive_batch,
    )
    from lsbench.control.certificate import (
        TheoremBounds,
        certified_delta,
        certified_delta_many,
        closed_loop_offset,
        theorem_bounds,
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
