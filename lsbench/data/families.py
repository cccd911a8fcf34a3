"""The paper's parametric families of fertility, mortality and interaction profiles.

Section ``sec-sims``: Gaussian fertility k, bathtub mortality μ, Gaussian
interaction g, with 13 parameters drawn independently and uniformly from
:data:`PAPER_RANGES`, keeping only samples with R0 > 1.2.

The ranges live in :mod:`lsbench.ranges` (re-exported here). Beyond the paper, for
out-of-distribution tests: :data:`SHIFTED_RANGES` (older, more spread-out reproduction
under heavier mortality), :func:`sample_near_critical` (k rescaled so that R0 is close
to 1, hence ζ close to 0) and :func:`noisy_profiles` (smooth multiplicative noise).
A new family reaches lsbench as a split, through the ``register_splits`` hook: there is
one registry of names, the plugin registry.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np
from numpy.typing import ArrayLike, NDArray

from lsbench.errors import InputError
from lsbench.grid import AgeGrid, as_grid
from lsbench.operators import net_reproduction
from lsbench.ranges import (
    PAPER_R0_MIN,
    PAPER_RANGES,
    PARAM_NAMES,
    SHIFTED_RANGES,
    merged_ranges,
)

__all__ = [
    "NEAR_CRITICAL_R0",
    "PAPER_R0_MIN",
    "PAPER_RANGES",
    "PARAM_NAMES",
    "SHIFTED_RANGES",
    "FamilySample",
    "fertility",
    "interaction",
    "merged_ranges",
    "mortality",
    "noisy_profiles",
    "profiles_from_params",
    "rescale_fertility",
    "sample_near_critical",
    "sample_paper_family",
    "sample_shifted_family",
]

FloatArray = NDArray[np.float64]

def _col(values: ArrayLike) -> FloatArray:
    """Parameters of shape (...) broadcast against ages (n,): shape (..., 1)."""
    return np.asarray(values, dtype=np.float64)[..., None]


def fertility(a: FloatArray, k_base: ArrayLike, k_amp: ArrayLike, k_center: ArrayLike,
              k_sigma: ArrayLike) -> FloatArray:
    """Gaussian fertility ``k(a) = k_base + k_amp exp(-(a - k_center)^2 / (2 k_sigma^2))``."""
    z = (a - _col(k_center)) / _col(k_sigma)
    return np.asarray(_col(k_base) + _col(k_amp) * np.exp(-0.5 * z * z), dtype=np.float64)


def mortality(a: FloatArray, mu_base: ArrayLike, mu_juv_amp: ArrayLike, mu_juv: ArrayLike,
              mu_sen_amp: ArrayLike, mu_sen: ArrayLike) -> FloatArray:
    """Bathtub mortality ``μ(a) = μ_base + μ_juv,amp e^{-μ_juv a} + μ_sen,amp a^{μ_sen}``."""
    juvenile = _col(mu_juv_amp) * np.exp(-_col(mu_juv) * a)
    senescent = _col(mu_sen_amp) * a ** _col(mu_sen)
    return np.asarray(_col(mu_base) + juvenile + senescent, dtype=np.float64)


def interaction(a: FloatArray, g_base: ArrayLike, g_amp: ArrayLike, g_center: ArrayLike,
                g_sigma: ArrayLike) -> FloatArray:
    """Gaussian interaction ``g(a) = g_base + g_amp exp(-(a - g_center)^2 / (2 g_sigma^2))``."""
    z = (a - _col(g_center)) / _col(g_sigma)
    return np.asarray(_col(g_base) + _col(g_amp) * np.exp(-0.5 * z * z), dtype=np.float64)


@dataclass(frozen=True)
class FamilySample:
    """Profiles of one draw: ``k``, ``mu``, ``g`` of shape (B, n), ``R0`` (B,), and the
    parameters as a (B, 13) array whose columns follow :data:`PARAM_NAMES`."""

    a: FloatArray
    k: FloatArray
    mu: FloatArray
    g: FloatArray
    R0: FloatArray
    params: FloatArray


def profiles_from_params(
    params: FloatArray, a: ArrayLike | AgeGrid
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """(k, μ, g), each (B, n), from a (B, 13) parameter array (columns :data:`PARAM_NAMES`)."""
    ages = as_grid(a).a
    p = {name: params[..., i] for i, name in enumerate(PARAM_NAMES)}
    k = fertility(ages, p["k_base"], p["k_amp"], p["k_center"], p["k_sigma"])
    mu = mortality(ages, p["mu_base"], p["mu_juv_amp"], p["mu_juv"], p["mu_sen_amp"],
                   p["mu_sen"])
    g = interaction(ages, p["g_base"], p["g_amp"], p["g_center"], p["g_sigma"])
    return k, mu, g


def sample_paper_family(
    size: int,
    seed: int,
    a: ArrayLike | AgeGrid,
    *,
    ranges: dict[str, tuple[float, float]] | None = None,
    r0_min: float = PAPER_R0_MIN,
) -> FamilySample:
    """Draw ``size`` families with R0 > ``r0_min`` (rejection sampling, as in ``sec-sims``).

    Deterministic given (size, seed, grid, ranges). ``ranges`` overrides any of the
    13 uniform ranges (unknown names are rejected).
    """
    if size < 1:
        raise InputError(f"size must be at least 1, got {size}", argument="size", value=size)
    grid = as_grid(a)
    bounds = merged_ranges(ranges)
    lo_arr = np.array([bounds[name][0] for name in PARAM_NAMES])
    hi_arr = np.array([bounds[name][1] for name in PARAM_NAMES])
    rng = np.random.default_rng(seed)
    kept: list[FloatArray] = []
    count = 0
    # Draw in rounds; a fixed round size keeps the stream (hence the data) independent
    # of how many samples a previous round happened to reject.
    for _ in range(1000):
        params = lo_arr + (hi_arr - lo_arr) * rng.random((max(size, 64), len(PARAM_NAMES)))
        k, mu, _ = profiles_from_params(params, grid)
        ok = net_reproduction(k, mu, grid) > r0_min
        kept.append(params[ok])
        count += int(ok.sum())
        if count >= size:
            break
    else:
        raise InputError(
            f"r0_min = {r0_min} rejects almost every draw from these ranges",
            argument="r0_min", value=r0_min,
        )
    params = np.concatenate(kept)[:size]
    k, mu, g = profiles_from_params(params, grid)
    return FamilySample(a=grid.a, k=k, mu=mu, g=g, R0=net_reproduction(k, mu, grid),
                        params=params)


# Target R0 range of the near-critical family.
NEAR_CRITICAL_R0: tuple[float, float] = (0.9, 1.1)
_K_LINEAR = (PARAM_NAMES.index("k_base"), PARAM_NAMES.index("k_amp"))


def sample_shifted_family(size: int, seed: int, a: ArrayLike | AgeGrid) -> FamilySample:
    """The paper's families with :data:`SHIFTED_RANGES` replacing five of the ranges."""
    return sample_paper_family(size, seed, a, ranges=SHIFTED_RANGES)


def rescale_fertility(sample: FamilySample, target_R0: ArrayLike) -> FamilySample:
    """Scale each k by ``target_R0 / R0`` so that its net reproduction becomes ``target_R0``.

    R0 is linear in k, and k is linear in (k_base, k_amp), so the scaled profiles are
    still members of the family: the parameters are scaled alike and stay consistent
    with :func:`profiles_from_params`.
    """
    target = np.broadcast_to(np.asarray(target_R0, dtype=np.float64), sample.R0.shape)
    if not (np.isfinite(target).all() and (target > 0).all()):
        raise InputError("target_R0 must be finite and positive", argument="target_R0")
    scale = target / sample.R0
    params = sample.params.copy()
    params[:, list(_K_LINEAR)] *= scale[:, None]
    return replace(sample, k=sample.k * scale[:, None], R0=target.copy(), params=params)


def sample_near_critical(size: int, seed: int, a: ArrayLike | AgeGrid) -> FamilySample:
    """Paper families rescaled to R0 ~ U(:data:`NEAR_CRITICAL_R0`), so that ζ is near 0.

    Both signs of ζ occur (R0 < 1 gives a declining population, ζ < 0).
    """
    base = sample_paper_family(size, seed, a)
    rng = np.random.default_rng(np.random.SeedSequence([seed, 1]))
    lo, hi = NEAR_CRITICAL_R0
    return rescale_fertility(base, lo + (hi - lo) * rng.random(size))


def _smooth_factor(shape: tuple[int, ...], ages: FloatArray, rng: np.random.Generator,
                   amplitude: float, modes: int) -> FloatArray:
    """``1 + amplitude * s(a)`` with s a random sine series of unit standard deviation."""
    span = ages[-1] if ages[-1] > 0 else 1.0
    j = np.arange(1, modes + 1, dtype=np.float64)
    # Coefficients decay like 1/j, so the noise is smooth and dominated by low modes.
    coef = rng.standard_normal((*shape, modes)) / j
    phase = rng.random((*shape, modes)) * 2 * np.pi
    waves = np.sin(np.pi * j[:, None] * ages / span + phase[..., None])
    series = np.einsum("...m,...mn->...n", coef, waves)
    series /= np.sqrt(0.5 * np.sum(1.0 / j**2))
    return np.asarray(1.0 + amplitude * series, dtype=np.float64)


def noisy_profiles(profiles: FloatArray, a: ArrayLike | AgeGrid, seed: int, *,
                   amplitude: float = 0.1, modes: int = 6) -> FloatArray:
    """Profiles (B, n) times smooth multiplicative noise, clipped at zero.

    The factor is ``1 + amplitude * s(a)``, where s is a random sine series over [0, A]
    with ``modes`` terms, coefficients ~ N(0, 1/j^2) and unit standard deviation; the
    result is clipped to be >= 0. Deterministic given the seed; the noise is a function
    of age, so the same seed gives the same noise on any grid of the same [0, A].
    """
    if not (np.isfinite(amplitude) and amplitude >= 0):
        raise InputError(f"amplitude must be >= 0, got {amplitude}", argument="amplitude",
                         value=amplitude)
    if modes < 1:
        raise InputError(f"modes must be at least 1, got {modes}", argument="modes",
                         value=modes)
    ages = as_grid(a).a
    values = np.asarray(profiles, dtype=np.float64)
    rng = np.random.default_rng(seed)
    factor = _smooth_factor(values.shape[:-1], ages, rng, amplitude, modes)
    return np.asarray(np.clip(values * factor, 0.0, None), dtype=np.float64)
