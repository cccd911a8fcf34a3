"""The exact operators of the paper: G_LS, G_κ, G_γ, G_π, R0 and the survival Π.

All functions are batched and pure: profiles have shape (..., n) on a uniform
age grid ``a`` of shape (n,) from 0 to A, scalars have shape (...). Every
integral uses the one quadrature of :mod:`lsbench.grid` (6th order), so the
discrete identities hold: ``F(ζ) = 1`` to ``tol`` at the returned ζ, and
``<π0, n> = κ`` to rounding.

Units: ζ, μ and k are rates (1 / time); ages and A are times. Errors of ζ are
absolute, in 1 / time.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from lsbench.errors import ConvergenceError, InputError
from lsbench.grid import AgeGrid, as_grid
from lsbench.validation import as_profile, as_scalar_batch, broadcast_profiles

__all__ = [
    "LotkaSharpeSolution",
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

FloatArray = NDArray[np.float64]
RESIDUAL_TOL = 1e-13
_MAX_ITER = 100
# exp overflows past ~709; beyond this |ζ| A the characteristic function is not
# representable in float64.
_EXP_LIMIT = 700.0


def _profiles(grid: AgeGrid, **named: ArrayLike) -> tuple[FloatArray, ...]:
    checked = {
        name: as_profile(name, value, grid.n, nonzero=(name == "k"))
        for name, value in named.items()
    }
    return broadcast_profiles(**checked)


def _log_survival(mu: FloatArray, grid: AgeGrid) -> FloatArray:
    """``-int_0^a mu(s) ds``, shape (..., n)."""
    return -grid.cumulative(mu)


def survival(mu: ArrayLike, a: ArrayLike | AgeGrid) -> FloatArray:
    """Survival ``Π(a) = exp(-int_0^a μ(s) ds)`` (section ``sec-oper``); shape (..., n)."""
    grid = as_grid(a)
    (mu_,) = _profiles(grid, mu=mu)
    return np.exp(_log_survival(mu_, grid))


def net_reproduction(k: ArrayLike, mu: ArrayLike, a: ArrayLike | AgeGrid) -> FloatArray:
    """Net reproduction number ``R0 = int_0^A k Π da`` (section ``sec-sims``); shape (...)."""
    grid = as_grid(a)
    k_, mu_ = _profiles(grid, k=k, mu=mu)
    return grid.integrate(k_ * np.exp(_log_survival(mu_, grid)))


def _log_profile(mu: FloatArray, zeta: FloatArray, grid: AgeGrid) -> FloatArray:
    """``-int_0^a (ζ + μ(s)) ds``, shape (..., n)."""
    zeta = as_scalar_batch("zeta", zeta)
    log_n = _log_survival(mu, grid)
    try:
        return log_n - zeta[..., None] * grid.a
    except ValueError:
        raise InputError(
            f"zeta has shape {zeta.shape}, which does not match the profiles' batch shape "
            f"{mu.shape[:-1]}",
            argument="zeta", value=zeta.shape,
        ) from None


def _exp_checked(log_values: FloatArray, what: str) -> FloatArray:
    if log_values.size and np.max(log_values) > _EXP_LIMIT:
        raise InputError(
            f"{what} overflows float64: exp({np.max(log_values):.4g}); ζ is too negative "
            "for this grid",
            argument="zeta", value=float(np.max(log_values)),
        )
    return np.exp(log_values)


def stable_age_profile(
    mu: ArrayLike, zeta: ArrayLike, a: ArrayLike | AgeGrid
) -> FloatArray:
    """Stable age profile ``n(a) = exp(-int_0^a (ζ + μ(s)) ds)`` (eq. ``ss_profiles``).

    ``mu`` has shape (..., n), ``zeta`` shape (...); returns shape (..., n).
    """
    grid = as_grid(a)
    (mu_,) = _profiles(grid, mu=mu)
    return _exp_checked(_log_profile(mu_, np.asarray(zeta, dtype=np.float64), grid), "n(a)")


def characteristic(
    k: ArrayLike, mu: ArrayLike, zeta: ArrayLike, a: ArrayLike | AgeGrid
) -> FloatArray:
    """The characteristic function ``F(ζ) = int_0^A k(a) exp(-int_0^a (ζ + μ)) da``.

    The Lotka–Sharpe condition (eq. ``Lotkasharpe``) is ``F(ζ) = 1``, so
    ``|F(ζ̂) - 1|`` is a label-free residual of an estimate ζ̂. Shapes: k, mu
    (..., n), zeta (...); returns (...).
    """
    grid = as_grid(a)
    k_, mu_ = _profiles(grid, k=k, mu=mu)
    n_ = _exp_checked(_log_profile(mu_, np.asarray(zeta, dtype=np.float64), grid), "n(a)")
    return grid.integrate(k_ * n_)


def kappa(k: ArrayLike, mu: ArrayLike, zeta: ArrayLike, a: ArrayLike | AgeGrid) -> FloatArray:
    """``G_κ: κ = int_0^A a k(a) n(a) da`` (section ``sec-oper``, eq. ``eq-kappahat`` at ζ̂).

    Uses the moment weights of the grid, so ``<π0, n> = κ`` holds to rounding.
    Shapes: k, mu (..., n), zeta (...); returns (...).
    """
    grid = as_grid(a)
    k_, mu_ = _profiles(grid, k=k, mu=mu)
    n_ = _exp_checked(_log_profile(mu_, np.asarray(zeta, dtype=np.float64), grid), "n(a)")
    return np.asarray((k_ * n_) @ grid.moment_weights, dtype=np.float64)


def gamma(g: ArrayLike, zeta: ArrayLike, mu: ArrayLike, a: ArrayLike | AgeGrid) -> FloatArray:
    """``G_γ: γ = int_0^A g(a) n(a) da`` with n from (ζ, μ) (eqs. ``eq-gamma1hat``, ``eq-gamma2hat``).

    The argument order is the paper's ``G_γ(g, ζ, μ)``: ``γ1 = gamma(g1, ζ2, μ2)``.
    Shapes: g, mu (..., n), zeta (...); returns (...).
    """
    grid = as_grid(a)
    g_, mu_ = _profiles(grid, g=g, mu=mu)
    n_ = _exp_checked(_log_profile(mu_, np.asarray(zeta, dtype=np.float64), grid), "n(a)")
    return grid.integrate(g_ * n_)


def pi0(k: ArrayLike, mu: ArrayLike, zeta: ArrayLike, a: ArrayLike | AgeGrid) -> FloatArray:
    """``G_π: π0(a) = int_a^A k(s) exp(-int_a^s (ζ + μ)) ds`` (eq. ``eq-pihat`` at ζ̂).

    Computed in O(n) per sample as ``π0 = (int_a^A k n) / n(a)``.
    Shapes: k, mu (..., n), zeta (...); returns (..., n).
    """
    grid = as_grid(a)
    k_, mu_ = _profiles(grid, k=k, mu=mu)
    log_n = _log_profile(mu_, np.asarray(zeta, dtype=np.float64), grid)
    n_ = _exp_checked(log_n, "n(a)")
    cumulative = grid.cumulative(k_ * n_)
    tail = cumulative[..., -1:] - cumulative
    with np.errstate(over="ignore", invalid="ignore"):
        out = tail * np.exp(-log_n)
    if not np.isfinite(out).all():
        raise InputError(
            "pi0 is not representable: n(a) underflows on this grid (ζ + μ too large)",
            argument="zeta", value=None,
        )
    return out


@dataclass(frozen=True)
class LotkaSharpeSolution:
    """Result of :func:`solve_lotka_sharpe`.

    Attributes
    ----------
    zeta:
        The root ζ, shape (...).
    R0:
        Net reproduction number, shape (...); ζ > 0 iff R0 > 1.
    residual:
        ``|F(ζ) - 1|`` at the returned ζ, shape (...).
    iterations:
        Newton iterations taken by the slowest element.
    """

    zeta: FloatArray
    R0: FloatArray
    residual: FloatArray
    iterations: int


class _Laplace:
    """Evaluates ``F(ζ) = sum_i m_i e^{-ζ a_i}`` and ``M1(ζ) = sum_i m_i a_i e^{-ζ a_i}``.

    On a uniform grid ``e^{-ζ a_i} = e^{-ζ h Q p} e^{-ζ h q}`` with ``i = Q p + q``, so
    each evaluation needs ``P + Q ≈ 2 sqrt(n)`` exponentials per sample instead of n:
    the (B, n) exponential pass of a plain Newton step becomes two small tables and
    one contraction over the weighted maternity.
    """

    def __init__(self, m: FloatArray, grid: AgeGrid) -> None:
        n = grid.n
        self.q = int(np.ceil(np.sqrt(n)))
        self.p = -(-n // self.q)
        batch = m.shape[0]
        stacked = np.zeros((batch, 2, self.p * self.q))
        stacked[:, 0, :n] = m
        np.multiply(m, grid.a, out=stacked[:, 1, :n])
        self.moments = stacked.reshape(batch, 2, self.p, self.q)
        self.fine = np.arange(self.q) * grid.h
        self.coarse = np.arange(self.p) * (grid.h * self.q)

    def __call__(self, zeta: FloatArray) -> tuple[FloatArray, FloatArray]:
        fine = np.exp(-zeta[:, None] * self.fine)
        coarse = np.exp(-zeta[:, None] * self.coarse)
        partial = np.einsum("bkpq,bq->bkp", self.moments, fine)
        both = np.einsum("bkp,bp->bk", partial, coarse)
        return both[:, 0], both[:, 1]


def _net_maternity(k: FloatArray, mu: FloatArray, grid: AgeGrid) -> FloatArray:
    """Quadrature-weighted net maternity ``w_i k_i Π_i``, shape (B, n)."""
    m = _log_survival(mu, grid)
    np.exp(m, out=m)
    m *= k
    m *= grid.weights
    return m


def _check_concentrated(R0: FloatArray, M1: FloatArray, shape: tuple[int, ...]) -> None:
    bad = np.flatnonzero(~(M1 > 0))
    if bad.size:
        i = int(bad[0])
        where = f" in sample {np.unravel_index(i, shape) if len(shape) > 1 else i}" if shape else ""
        raise InputError(
            f"k·Π vanishes at every age a > 0{where}: F(ζ) is constant, so the "
            "Lotka–Sharpe condition has no unique root",
            argument="k", value=float(R0.ravel()[i]), where=where.strip(),
        )


def solve_lotka_sharpe(
    k: ArrayLike, mu: ArrayLike, a: ArrayLike | AgeGrid, *, tol: float = RESIDUAL_TOL
) -> LotkaSharpeSolution:
    """Solve the Lotka–Sharpe condition (eq. ``Lotkasharpe``) for the whole batch at once.

    Newton's method on ``g(ζ) = ln F(ζ)``, started at the first-order Euler–Lotka value
    ``ζ0 = ln R0 / T`` (T the mean age of net maternity). ``ln F`` is a cumulant
    generating function, hence convex and decreasing, and Jensen's inequality gives
    ``F(ζ0) >= 1``: every iterate stays left of the root and increases monotonically,
    so no bracket is needed and the unique real root is found for any R0 > 0
    (ζ < 0 when R0 < 1). Iteration stops when ``|F(ζ) - 1| <= tol`` for every element.

    Shapes: k, mu (..., n) on ``a`` (n,); returns arrays of shape (...).
    """
    grid = as_grid(a)
    k_, mu_ = _profiles(grid, k=k, mu=mu)
    shape = k_.shape[:-1]
    flat_k = k_.reshape(-1, grid.n)
    flat_mu = mu_.reshape(-1, grid.n)
    m = _net_maternity(flat_k, flat_mu, grid)
    R0 = m.sum(axis=-1)
    M1 = m @ grid.a
    _check_concentrated(R0, M1, shape)
    laplace = _Laplace(m, grid)
    del m
    zeta = np.log(R0) * R0 / M1
    for iteration in range(1, _MAX_ITER + 1):
        F, M1 = laplace(zeta)
        residual = np.abs(F - 1.0)
        active = ~(residual <= tol)
        if not active.any():
            break
        if not (np.isfinite(F[active]).all() and (F[active] > 0).all()):
            i = int(np.flatnonzero(active & ~(np.isfinite(F) & (F > 0)))[0])
            raise ConvergenceError(
                f"F(ζ) left float64 range at ζ = {zeta[i]:.6g} in sample {i}: "
                f"|ζ| A must stay below {_EXP_LIMIT}"
            )
        zeta[active] += np.log(F[active]) * F[active] / M1[active]
    else:
        i = int(np.flatnonzero(active)[0])
        raise ConvergenceError(
            f"Newton did not reach |F(ζ) - 1| <= {tol:g} in {_MAX_ITER} iterations: "
            f"{int(active.sum())} samples left, e.g. sample {i} with residual {residual[i]:.3g}"
        )
    return LotkaSharpeSolution(
        zeta=zeta.reshape(shape),
        R0=R0.reshape(shape),
        residual=residual.reshape(shape),
        iterations=iteration,
    )


def lotka_sharpe(
    k: ArrayLike, mu: ArrayLike, a: ArrayLike | AgeGrid, *, tol: float = RESIDUAL_TOL
) -> FloatArray:
    """The Lotka–Sharpe operator ``G_LS: (k, μ) ↦ ζ`` (eq. ``Lotkasharpe``).

    Returns the unique real root of ``int_0^A k(a) exp(-int_0^a (ζ + μ)) da = 1``: ζ > 0
    when R0 > 1, ζ = 0 when R0 = 1, ζ < 0 when R0 < 1. Shapes: k, mu (..., n) on the
    uniform grid ``a`` (n,); returns (...). Error against the continuous operator is
    O(h^6) in absolute units of 1 / time (below 1e-9 for smooth inputs at n = 501).
    """
    return solve_lotka_sharpe(k, mu, a, tol=tol).zeta
