"""The parameter box of the paper's families (Section ``sec-sims``), and its shifted twin.

The 13 parameters of Gaussian fertility k, bathtub mortality μ and Gaussian interaction g
are drawn uniformly from :data:`PAPER_RANGES`, keeping only samples with R0 >
:data:`PAPER_R0_MIN`. The samplers (:mod:`lsbench.data.families`) draw from these ranges
and the theory (:mod:`lsbench.theory`) bounds profiles over them; this module holds them
so that neither imports the other.
"""

from __future__ import annotations

from lsbench.errors import InputError

__all__ = ["PAPER_R0_MIN", "PAPER_RANGES", "PARAM_NAMES", "SHIFTED_RANGES", "merged_ranges"]

# Uniform ranges of section `sec-sims`, in the order the paper lists them.
PAPER_RANGES: dict[str, tuple[float, float]] = {
    "k_base": (0.40, 0.80),
    "k_amp": (2.00, 3.00),
    "k_center": (0.11, 0.35),
    "k_sigma": (0.05, 0.23),
    "mu_base": (0.03, 0.10),
    "mu_juv_amp": (0.05, 0.19),
    "mu_juv": (3.5, 5.5),
    "mu_sen_amp": (0.03, 0.17),
    "mu_sen": (1.7, 2.9),
    "g_base": (0.05, 0.13),
    "g_amp": (0.20, 0.50),
    "g_center": (0.37, 0.63),
    "g_sigma": (0.05, 0.31),
}
PARAM_NAMES: tuple[str, ...] = tuple(PAPER_RANGES)
PAPER_R0_MIN = 1.2

# Out-of-distribution ranges: each shifted parameter moves past the paper's upper end
# (later and broader reproduction, heavier baseline and senescent mortality), the
# rest keep the paper's ranges. The R0 > 1.2 filter still applies; ζ then spans about
# (0.9, 2.5), against (0.45, 2.45) in the paper's distribution.
SHIFTED_RANGES: dict[str, tuple[float, float]] = {
    "k_center": (0.35, 0.45),
    "k_sigma": (0.23, 0.30),
    "mu_base": (0.10, 0.16),
    "mu_sen_amp": (0.17, 0.25),
}


def merged_ranges(
    ranges: dict[str, tuple[float, float]] | None,
) -> dict[str, tuple[float, float]]:
    """:data:`PAPER_RANGES` with ``ranges`` overriding some of them, checked.

    Raises :class:`InputError` for an unknown parameter, an empty range, or a width
    (``k_sigma``) or exponent (``mu_sen``) range that is not positive.
    """
    bounds = dict(PAPER_RANGES)
    for name, (lo, hi) in (ranges or {}).items():
        if name not in bounds:
            raise InputError(f"ranges has an unknown parameter {name!r}", argument="ranges",
                             value=name)
        if not lo <= hi:
            raise InputError(f"ranges[{name!r}] is empty: ({lo}, {hi})", argument="ranges",
                             value=(lo, hi), where=name)
        bounds[name] = (float(lo), float(hi))
    for name in ("k_sigma", "mu_sen"):
        if not bounds[name][0] > 0:
            raise InputError(f"ranges[{name!r}] must be positive, got {bounds[name]}",
                             argument="ranges", value=bounds[name], where=name)
    return bounds
