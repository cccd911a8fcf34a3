"""The documented default plant and the named initial conditions.

Default plant
-------------
Two members of the paper's parametric families (section ``sec-sims``), every parameter
inside :data:`lsbench.data.families.PAPER_RANGES`: :data:`DEFAULT_PREY` (species 1) and
:data:`DEFAULT_PREDATOR` (species 2). They were found by a small search over 6,000
draws of the family for a prey/predator pair whose equilibrium at ``x1*(0) = 8.45``
matches the paper's Figure 5 (``u* = 0.83``, ``x2*(0) = 7.42``), then rounded to two
decimals, with the prey's ``g_base`` and the predator's ``g_amp`` re-fitted to three.
On the default grid (A = 1, n = 501) it gives ``ζ1 = 2.0640``, ``ζ2 = 1.5238``,
``u* = 0.8305`` and ``x2*(0) = 7.4194`` at ``x1*(0) = 8.45``.

Initial conditions (:data:`IC_NAMES`)
-------------------------------------
- ``"figure5"``: prey-dominated start (prey at twice, predator at half its equilibrium
  density, with age profiles that differ from the stable ones), the setting of Figure 5.
- ``"perturbed"``: the equilibrium profiles with a smooth multiplicative perturbation.
- ``"manifold"``: ``x_i = x_i* e^{η_i}`` for a given ``η0``, on which the PDE reduces
  exactly to the η-ODE.
- ``"random"``: :func:`random_ic`, a drawn start ``x_i = x_i* e^{η_i} (1 + ρ_i sin(2π a/A
  + φ_i))`` off the manifold (the closed-loop task draws ``η0``, ``ρ`` and ``φ``).

:func:`figure6_estimates` gives the mismatched initial estimates of the adaptive run.
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from types import MappingProxyType

import numpy as np
from numpy.typing import ArrayLike, NDArray

from lsbench.components import Scenario
from lsbench.control.equilibrium import Equilibrium
from lsbench.control.plant import Plant
from lsbench.data.families import PARAM_NAMES, profiles_from_params, sample_paper_family
from lsbench.errors import InputError
from lsbench.grid import AgeGrid, age_grid, as_grid
from lsbench.validation import as_profile

__all__ = [
    "BUILTIN_SCENARIOS",
    "BUILTIN_SCENARIO_MAP",
    "DEFAULT_PREDATOR",
    "DEFAULT_PREY",
    "DEFAULT_X1STAR0",
    "IC_NAMES",
    "Scenario",
    "default_plant",
    "figure5_ic",
    "figure6_estimates",
    "initial_condition",
    "load_initial_condition",
    "manifold_ic",
    "perturbed_ic",
    "plant",
    "random_ic",
    "scenario",
]

FloatArray = NDArray[np.float64]

DEFAULT_PREY: dict[str, float] = {
    "k_base": 0.75, "k_amp": 2.72, "k_center": 0.29, "k_sigma": 0.21,
    "mu_base": 0.04, "mu_juv_amp": 0.14, "mu_juv": 4.11, "mu_sen_amp": 0.04, "mu_sen": 1.85,
    "g_base": 0.118, "g_amp": 0.47, "g_center": 0.60, "g_sigma": 0.24,
}
DEFAULT_PREDATOR: dict[str, float] = {
    "k_base": 0.46, "k_amp": 2.80, "k_center": 0.33, "k_sigma": 0.20,
    "mu_base": 0.08, "mu_juv_amp": 0.10, "mu_juv": 3.57, "mu_sen_amp": 0.14, "mu_sen": 2.39,
    "g_base": 0.12, "g_amp": 0.464, "g_center": 0.46, "g_sigma": 0.28,
}
DEFAULT_X1STAR0 = 8.45
IC_NAMES: tuple[str, ...] = ("figure5", "perturbed", "manifold", "random")


def _params(values: dict[str, float]) -> FloatArray:
    return np.array([values[name] for name in PARAM_NAMES], dtype=np.float64)


def default_plant(a: ArrayLike | AgeGrid | None = None) -> Plant:
    """The documented default plant on ``a`` (default: A = 1, n = 501)."""
    grid = age_grid() if a is None else as_grid(a)
    k, mu, g = profiles_from_params(np.stack([_params(DEFAULT_PREY),
                                              _params(DEFAULT_PREDATOR)]), grid)
    return Plant.from_profiles(grid, k[0], mu[0], g[0], k[1], mu[1], g[1])


def manifold_ic(eq: Equilibrium, eta0: ArrayLike) -> FloatArray:
    """``x_i(a, 0) = x_i*(a) e^{η_{i,0}}``, shape (2, n): the PDE then stays on the
    manifold where it is the η-ODE, with ``η(0) = eta0`` exactly."""
    e = np.asarray(eta0, dtype=np.float64)
    if e.shape != (2,) or not np.isfinite(e).all():
        raise InputError(f"eta0 must be two finite numbers, got {e.tolist()}",
                         argument="eta0", value=e.tolist())
    return np.stack([eq.x1star * np.exp(e[0]), eq.x2star * np.exp(e[1])])


def perturbed_ic(
    eq: Equilibrium, grid: AgeGrid, *, scale: tuple[float, float] = (1.2, 0.8),
    amplitude: float = 0.2,
) -> FloatArray:
    """Equilibrium profiles scaled by ``scale`` with a smooth perturbation, shape (2, n):
    ``x1 = s1 x1* (1 + A_p sin(2π a / A))``, ``x2 = s2 x2* (1 - A_p cos(π a / A))``."""
    if not 0 <= amplitude < 1:
        raise InputError(f"amplitude must lie in [0, 1), got {amplitude}",
                         argument="amplitude", value=amplitude)
    s = grid.a / grid.A
    return np.stack([
        scale[0] * eq.x1star * (1.0 + amplitude * np.sin(2.0 * np.pi * s)),
        scale[1] * eq.x2star * (1.0 - amplitude * np.cos(np.pi * s)),
    ])


def random_ic(eq: Equilibrium, grid: AgeGrid, eta0: ArrayLike,
              shape: ArrayLike) -> FloatArray:
    """``x_i = x_i* e^{η_{0,i}} (1 + ρ_i sin(2π a / A + φ_i))``, shape (2, n), for
    ``shape = (ρ1, ρ2, φ1, φ2)`` with ``0 <= ρ_i < 1``: a start at distance ``η0`` from
    the equilibrium with an age profile off the stable one."""
    e = np.asarray(eta0, dtype=np.float64)
    p = np.asarray(shape, dtype=np.float64)
    if e.shape != (2,) or p.shape != (4,) or not (np.isfinite(e).all() and np.isfinite(p).all()):
        raise InputError(f"a random start needs eta0 (2,) and shape (4,), got {e.shape}, "
                         f"{p.shape}", argument="eta0", value=e.tolist())
    if not ((p[:2] >= 0).all() and (p[:2] < 1).all()):
        raise InputError(f"the profile amplitudes must lie in [0, 1), got {p[:2].tolist()}",
                         argument="shape", value=p[:2].tolist())
    s = 2.0 * np.pi * grid.a / grid.A
    return np.stack([eq.x1star * np.exp(e[0]) * (1.0 + p[0] * np.sin(s + p[2])),
                     eq.x2star * np.exp(e[1]) * (1.0 + p[1] * np.sin(s + p[3]))])


def figure5_ic(eq: Equilibrium, grid: AgeGrid) -> FloatArray:
    """Prey-dominated start of Figure 5, shape (2, n): the prey at twice and the predator at
    half their equilibrium densities, with age profiles tilted away from the stable ones
    (``1 ± 0.25 cos(π a / A)``), so that the PDE has a transient the η-ODE lacks."""
    tilt = 0.25 * np.cos(np.pi * grid.a / grid.A)
    return np.stack([2.0 * eq.x1star * (1.0 + tilt), 0.5 * eq.x2star * (1.0 - tilt)])


def figure6_estimates(grid: AgeGrid) -> tuple[FloatArray, FloatArray]:
    """Mismatched initial estimates ``(k̂(0), μ̂(0))``, each (2, n), for the adaptive loop of
    Figure 6: the first two draws of the paper's family with seed 0 (the paper starts
    from its samples zero and one)."""
    draw = sample_paper_family(2, 0, grid)
    return draw.k, draw.mu


def load_initial_condition(path: str | Path, grid: AgeGrid) -> FloatArray:
    """Read ``x1``, ``x2`` (each (n,), positive) from an .npz file; shape (2, n)."""
    source = Path(path)
    try:
        with np.load(source, allow_pickle=False) as data:
            arrays = {key: np.array(data[key]) for key in ("x1", "x2") if key in data.files}
    except (OSError, ValueError, TypeError, EOFError, KeyError) as exc:  # TypeError: an .npy
        raise InputError(f"cannot read initial condition {source}: {exc}", argument="ic",
                         value=str(source)) from None
    if len(arrays) != 2:
        raise InputError(f"initial condition {source} must hold arrays x1 and x2",
                         argument="ic", value=str(source))
    x = [as_profile(name, arrays[name], grid.n, nonzero=True) for name in ("x1", "x2")]
    return np.stack(x)


def _manifold(eq: Equilibrium, grid: AgeGrid, eta0: ArrayLike | None) -> FloatArray:
    if eta0 is None:
        raise InputError("the manifold initial condition needs eta0", argument="eta0")
    return manifold_ic(eq, eta0)


def _figure5(eq: Equilibrium, grid: AgeGrid, eta0: ArrayLike | None) -> FloatArray:
    return figure5_ic(eq, grid)


def _perturbed(eq: Equilibrium, grid: AgeGrid, eta0: ArrayLike | None) -> FloatArray:
    return perturbed_ic(eq, grid)


# Registered by lsbench's core plugin through the hook, like any outside scenario.
BUILTIN_SCENARIOS: tuple[Scenario, ...] = (
    Scenario("default", "plant", default_plant, "the documented default plant"),
    Scenario("figure5", "initial-condition", _figure5, "prey-dominated start of Figure 5"),
    Scenario("perturbed", "initial-condition", _perturbed,
             "scaled equilibrium with a smooth perturbation"),
    Scenario("manifold", "initial-condition", _manifold, "on the manifold, eta(0) = eta0"),
)
# The default of the functions below; a run passes its registry's (Registry.scenarios()).
BUILTIN_SCENARIO_MAP: Mapping[str, Scenario] = MappingProxyType(
    {s.name: s for s in BUILTIN_SCENARIOS})


def scenario(name: str, kind: str,
             scenarios: Mapping[str, Scenario] = BUILTIN_SCENARIO_MAP) -> Scenario:
    """The scenario ``name`` of ``kind`` among ``scenarios`` (:class:`InputError` if none)."""
    found = scenarios.get(name)
    if not isinstance(found, Scenario) or found.kind != kind:
        known = sorted(n for n, s in scenarios.items() if s.kind == kind)
        raise InputError(f"unknown {kind.replace('-', ' ')} {name!r}: use one of {', '.join(known)}"
                         + (" or a .npz file" if kind == "initial-condition" else ""),
                         argument="ic" if kind == "initial-condition" else "plant", value=name)
    return found


def plant(name: str, grid: AgeGrid,
          scenarios: Mapping[str, Scenario] = BUILTIN_SCENARIO_MAP) -> Plant:
    """The plant scenario ``name`` (among ``scenarios``) on ``grid``."""
    built: Plant = scenario(name, "plant", scenarios).build(grid)
    return built


def initial_condition(
    name: str, eq: Equilibrium, grid: AgeGrid, *, eta0: ArrayLike | None = None,
    shape: ArrayLike | None = None, scenarios: Mapping[str, Scenario] = BUILTIN_SCENARIO_MAP,
) -> FloatArray:
    """An initial condition of ``scenarios`` (e.g. :data:`IC_NAMES`; a run passes its
    registry's) or an .npz file; shape (2, n).

    ``"manifold"`` needs ``eta0``; ``"random"`` needs ``eta0`` and ``shape``.
    """
    if name == "random":
        # Parametrised by ``shape`` too, so not a registered scenario: the closed-loop
        # task draws these starts itself.
        if eta0 is None or shape is None:
            raise InputError("the random initial condition needs eta0 and shape",
                             argument="eta0")
        return random_ic(eq, grid, eta0, shape)
    if name.endswith(".npz"):
        return load_initial_condition(name, grid)
    x0 = np.asarray(scenario(name, "initial-condition", scenarios).build(eq, grid, eta0),
                    dtype=np.float64)
    if x0.shape != (2, grid.n) or not np.isfinite(x0).all():
        raise InputError(f"initial condition {name!r} built shape {x0.shape} (or non-finite "
                         f"values), expected finite (2, {grid.n})", argument="ic", value=name)
    return x0
