"""Temporary stand-in for :mod:`lsbench.control.certificate` (same signatures), used only
while that module is absent; deleted once it exists."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from lsbench.control.controller import DEFAULT_BETA, DEFAULT_EPSILON
from lsbench.control.equilibrium import Equilibrium
from lsbench.control.plant import Plant
from lsbench.control.stability import (
    ell1_ball_samples,
    omega_c_boundary,
    r_eta,
    reduced_laws,
    stability_constants,
    ultimate_bound,
)
from lsbench.errors import InputError

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class TheoremBounds:
    R: float
    C_R: float
    M_c: float
    m_c: float
    decay: float
    gain: float
    mu_c: float

    def beta_c(self, r0: ArrayLike, t: ArrayLike) -> FloatArray:
        return np.asarray(self.gain * np.exp(-self.decay * np.asarray(t)) * np.asarray(r0))

    def bound(self, r0: ArrayLike, t: ArrayLike) -> FloatArray:
        return np.asarray(self.beta_c(r0, t) + self.mu_c)


def _admissible(plant: Plant, eq: Equilibrium, level: float, delta: float, beta: float,
                epsilon: float) -> bool:
    k = stability_constants(eq, beta, epsilon)
    eta = omega_c_boundary(level, k, 1024)
    if r_eta(eta, k).max() >= k.radius:
        return False
    errors, _ = ell1_ball_samples(delta, 9, 5)
    laws = reduced_laws(plant, eq, errors, beta=beta, epsilon=epsilon)
    d0, d1, d2 = (np.asarray(c)[:, None] for c in (laws.d0, laws.d1, laws.d2))
    u = d0 - d1 * np.exp(-eta[:, 0]) + d2 * np.exp(eta[:, 1])
    return bool(u.min() >= 0 and (d0 - d1 + d2).min() >= 0)


def certified_delta(plant: Plant, eq: Equilibrium, level: float, *,
                    beta: float = DEFAULT_BETA, epsilon: float = DEFAULT_EPSILON) -> float:
    if not _admissible(plant, eq, level, 0.0, beta, epsilon):
        return 0.0
    lo, hi = 0.0, 0.05
    while _admissible(plant, eq, level, hi, beta, epsilon) and hi < 10.0:
        lo, hi = hi, 2 * hi
    for _ in range(14):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if _admissible(plant, eq, level, mid, beta, epsilon) else (lo, mid)
    return lo


def theorem_bounds(plant: Plant, eq: Equilibrium, level: float, delta: float, *,
                   beta: float = DEFAULT_BETA, epsilon: float = DEFAULT_EPSILON
                   ) -> TheoremBounds:
    k = stability_constants(eq, beta, epsilon)
    R = float(r_eta(omega_c_boundary(level, k, 2048), k).max())
    if k.radius <= R:
        raise InputError("level outside D*", argument="level", value=level)
    ub = ultimate_bound(plant, eq, max(delta, 1e-9), R, c=level, beta=beta, epsilon=epsilon)
    assert ub.M_c is not None and ub.m_c is not None
    mu_c = 0.0 if delta == 0 else float(ub.mu_c or 0.0)
    return TheoremBounds(R=R, C_R=ub.C_R, M_c=ub.M_c, m_c=ub.m_c,
                         decay=k.lambda_min / (4 * ub.M_c), gain=float(np.sqrt(ub.M_c / ub.m_c)),
                         mu_c=mu_c)


def closed_loop_offset(plant: Plant, eq: Equilibrium, errors: ArrayLike
                       ) -> tuple[FloatArray, FloatArray]:
    e = np.atleast_2d(np.asarray(errors, dtype=np.float64))
    laws = reduced_laws(plant, eq, e)
    k = stability_constants(eq)
    a, b = k.a, k.b
    d0, d1, d2 = (np.asarray(c) for c in (laws.d0, laws.d1, laws.d2))
    # z1 - b q - d0 + d1 p - d2 q = 0 ; z2 - a p - d0 + d1 p - d2 q = 0
    m11, m12, r1 = d1, -(b + d2), d0 - eq.zeta1
    m21, m22, r2 = d1 - a, -d2, d0 - eq.zeta2
    det = m11 * m22 - m12 * m21
    p = (r1 * m22 - m12 * r2) / det
    q = (m11 * r2 - r1 * m21) / det
    eta = np.stack([-np.log(p), np.log(q)], axis=-1)
    r = np.hypot(a * (1 - p), b * (q - 1))
    return eta, np.asarray(r)
