"""The PDE plant (eq. ``eq:pred-prey-model``) in closed loop, by the method of characteristics.

Scheme
------
With ``dt = da = h`` the transport is exact: every step shifts each age profile by one
cell, ``x_i(a_{j+1}, t+h) = x_i(a_j, t) exp(-∫_{a_j}^{a_{j+1}} μ_i - h (u + ℓ_i))``, where
the cell integrals of μ are the grid's quadrature (exact for the discrete survival) and
the scalar loss rates ``u + ℓ_i`` (``ℓ1 = ⟨g1, x2⟩``, ``ℓ2 = 1 / ⟨g2, x1⟩``) are
integrated exponentially with a second-order Adams–Bashforth extrapolation to the middle
of the step (``scheme="ab2"``; ``"euler"`` freezes them at the start). The newborns
solve the discrete boundary condition ``x_i(0) = Σ_j w_j k_i(a_j) x_i(a_j)`` (eq.
``eq:bc``) exactly for ``x_i(0)``. All inner products use the grid's weights.

Because the discrete stable profile satisfies ``n_{j+1} = n_j e^{-∫μ - ζ h}`` and
``⟨k, n⟩ = 1`` at the discrete root, the scheme keeps ``x_i ∝ n_i`` exactly: started on
that manifold it is the AB2 integrator of the reduced η-ODE.

Everything that does not change during a run (the decay factors, the weighted kernels,
``π̂0``, ``π0``) is precomputed. With numba, the steps run in a compiled kernel
(:mod:`lsbench.control._compiled`) one case at a time, its state in cache, each
species' functionals on its own half of the state; without it (or with
``LSBENCH_NO_JIT=1``) one step is a handful of numpy calls on (B, 2, n) arrays, for a
batch of B independent plants. Both give a case's result from its own inputs alone.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any, Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray

from lsbench.control.controller import ControlLaw
from lsbench.control.equilibrium import Equilibrium
from lsbench.control.plant import Plant
from lsbench.control.trajectory import Actuation, Trajectory
from lsbench.errors import InputError
from lsbench.grid import AgeGrid

__all__ = ["Scheme", "simulate_pde", "simulate_pde_batch"]

FloatArray = NDArray[np.float64]
Scheme = Literal["ab2", "euler"]
# Functionals evaluated each step, columns of the (2n, K) weight matrix.
_BC1, _BC2, _G1X2, _G2X1, _PIHAT1, _PIHAT2, _PI1, _PI2 = range(8)
_K = 8
_CHECK_EVERY = 25


@dataclass
class _Batch:
    """Precomputed constants of B closed loops on one grid."""

    grid: AgeGrid
    decay: FloatArray      # (B, 2, n-1): exp(-∫_cell μ_i)
    weights: FloatArray    # (B, 2n, K)
    newborn: FloatArray    # (B, 2, K): functionals per unit newborn density
    bc_denominator: FloatArray  # (B, 2): 1 - w_0 k_i(0)
    c0: FloatArray
    c1: FloatArray
    c2: FloatArray
    eta_norm: FloatArray   # (B, 2): x_i*(0) κ_i


def _scalar(name: str, value: FloatArray) -> float:
    arr = np.asarray(value)
    if arr.shape != ():
        raise InputError(f"each case needs one control law, got {name} of shape {arr.shape}",
                         argument="laws", value=arr.shape)
    return float(arr)


def _prepare(
    plants: Sequence[Plant], equilibria: Sequence[Equilibrium], laws: Sequence[ControlLaw]
) -> _Batch:
    grid = plants[0].grid
    for i, plant in enumerate(plants):
        if (plant.grid.n, plant.grid.A) != (grid.n, grid.A):
            raise InputError(f"plant {i} is on a grid of {plant.grid.n} points, plant 0 on "
                             f"{grid.n}: a batch shares one grid", argument="plants", value=i)
    n, w = grid.n, grid.weights
    k = np.stack([p.k for p in plants])
    mu = np.stack([p.mu for p in plants])
    g = np.stack([p.g for p in plants])
    pihat = np.stack([law.gains.pi0_hat for law in laws])
    pi = np.stack([np.stack([e.pi01, e.pi02]) for e in equilibria])
    weights = np.zeros((len(plants), 2 * n, _K))
    prey, pred = slice(0, n), slice(n, 2 * n)
    weights[:, prey, _BC1] = w * k[:, 0]
    weights[:, pred, _BC2] = w * k[:, 1]
    weights[:, pred, _G1X2] = w * g[:, 0]
    weights[:, prey, _G2X1] = w * g[:, 1]
    weights[:, prey, _PIHAT1] = w * pihat[:, 0]
    weights[:, pred, _PIHAT2] = w * pihat[:, 1]
    weights[:, prey, _PI1] = w * pi[:, 0]
    weights[:, pred, _PI2] = w * pi[:, 1]
    return _Batch(
        grid=grid,
        decay=np.exp(-grid.cell_integrals(mu)),
        weights=weights,
        newborn=weights[:, [0, n], :].copy(),
        bc_denominator=1.0 - w[0] * k[:, :, 0],
        c0=np.array([_scalar("c0", law.c0) for law in laws]),
        c1=np.array([_scalar("c1", law.c1) for law in laws]),
        c2=np.array([_scalar("c2", law.c2) for law in laws]),
        eta_norm=np.array([[e.x1star0 * e.kappa1, e.x2star0 * e.kappa2] for e in equilibria]),
    )


def _check_x0(x0s: Sequence[ArrayLike], n: int) -> FloatArray:
    x = np.stack([np.asarray(x0, dtype=np.float64) for x0 in x0s])
    if x.shape[1:] != (2, n):
        raise InputError(f"each initial condition must have shape (2, {n}), got {x.shape[1:]}",
                         argument="x0", value=x.shape[1:])
    bad = ~(np.isfinite(x) & (x >= 0))
    if bad.any():
        b, i, j = (int(v) for v in np.unravel_index(int(np.flatnonzero(bad)[0]), x.shape))
        raise InputError(
            f"x0 has an invalid density {x[b, i, j]} at index {j} of species {i + 1} "
            f"(case {b}): densities must be finite and >= 0",
            argument="x0", value=float(x[b, i, j]), where=f"index {j} of species {i + 1}",
        )
    return x


def simulate_pde_batch(
    plants: Sequence[Plant],
    equilibria: Sequence[Equilibrium],
    laws: Sequence[ControlLaw],
    x0s: Sequence[ArrayLike],
    horizon: float = 25.0,
    *,
    actuation: Actuation = "raw",
    scheme: Scheme = "ab2",
    snapshots: int = 251,
    blowup: float = 30.0,
) -> list[Trajectory]:
    """Run B closed loops ``(plant, equilibrium, law, x0)`` side by side (see module doc).

    ``x0s`` are (2, n) densities. The horizon is rounded to a whole number of steps
    ``h = A / (n - 1)``; ``u`` and ``η`` are recorded every step, the densities at about
    ``snapshots`` evenly spaced steps. A case whose state stops being finite, whose
    prey vanishes, or whose ``|η_i|`` exceeds ``blowup`` stops with a ``failure`` reason;
    the other cases run on, and each case's result depends on its own inputs alone.

    The steps run in a compiled kernel (:mod:`lsbench.control._compiled`, one case at a
    time with its state in cache) when numba is available and ``LSBENCH_NO_JIT`` is not
    set, else in numpy across the batch; the two agree to rounding (~1e-15 relative).
    """
    return _simulate(plants, equilibria, laws, x0s, horizon, actuation=actuation,
                     scheme=scheme, snapshots=snapshots, blowup=blowup,
                     compiled=_compiled_kernel() is not None)


def _compiled_kernel() -> Any:
    """:func:`lsbench.control._compiled.run_pde`, or None (see :func:`compiled_kernels`)."""
    kernels = compiled_kernels()
    return None if kernels is None else kernels.run_pde


# The closed loops' kernel module; ``lsbench.jit.unavailable(KERNELS)`` says why it is not
# in use.
KERNELS = "lsbench.control._compiled"


def compiled_kernels() -> Any:
    """The module :mod:`lsbench.control._compiled`, imported (compiled, or loaded from
    numba's cache) on the first closed-loop run; None when ``LSBENCH_NO_JIT`` is set to
    anything but 0 or numba cannot be imported or compile the kernels
    (``lsbench.jit.unavailable(KERNELS)`` says why)."""
    from lsbench import jit

    return jit.kernels(KERNELS)


@dataclass
class _Logs:
    """What a run records: ``u`` (T, B), ``p`` (T, B, 2) the ``<π0_i, x_i>``, the
    snapshots ``x`` (S, B, 2, n), the last kept step ``end`` (B,) and the reasons."""

    u: FloatArray
    p: FloatArray
    x: FloatArray
    end: NDArray[np.int64]
    failure: list[str | None]


def _simulate(
    plants: Sequence[Plant], equilibria: Sequence[Equilibrium], laws: Sequence[ControlLaw],
    x0s: Sequence[ArrayLike], horizon: float, *, actuation: Actuation, scheme: Scheme,
    snapshots: int, blowup: float, compiled: bool,
) -> list[Trajectory]:
    size = len(plants)
    if not size or len({size, len(equilibria), len(laws), len(x0s)}) != 1:
        raise InputError("plants, equilibria, laws and x0s must be non-empty and of equal "
                         "length", argument="plants", value=size)
    if scheme not in ("ab2", "euler"):
        raise InputError(f"scheme must be 'ab2' or 'euler', got {scheme!r}", argument="scheme",
                         value=scheme)
    if not (np.isfinite(horizon) and horizon > 0):
        raise InputError(f"horizon must be a finite number > 0, got {horizon}",
                         argument="horizon", value=horizon)
    c = _prepare(plants, equilibria, laws)
    h = c.grid.h
    steps = max(1, round(horizon / h))
    every = max(1, steps // max(1, snapshots - 1))
    snap_steps = list(range(0, steps + 1, every))
    x = _check_x0(x0s, c.grid.n)
    options = dict(steps=steps, every=every, snaps=len(snap_steps),
                   saturate=actuation == "saturated", ab2=scheme == "ab2", blowup=blowup)
    logs = (_run_compiled(c, x, **options) if compiled  # type: ignore[arg-type]
            else _run_numpy(c, x, equilibria, **options))  # type: ignore[arg-type]
    t = np.arange(steps + 1, dtype=np.float64) * h
    # A case that blew up logs a vanishing or non-finite p at its last step: its η is then
    # -inf or NaN there, which is the record of the failure, not an error.
    with np.errstate(divide="ignore", invalid="ignore"):
        eta = np.log(logs.p / c.eta_norm)
    out = []
    for b in range(size):
        stop = int(logs.end[b]) + 1
        kept = [i for i, s in enumerate(snap_steps) if s < stop]
        out.append(Trajectory(
            model="pde", actuation=actuation, horizon=float(steps * h), t=t[:stop],
            u=logs.u[:stop, b].copy(), eta=eta[:stop, b].copy(),
            t_x=np.asarray(t[np.array(snap_steps, dtype=np.int64)[kept]], dtype=np.float64),
            x1=logs.x[kept, b, 0].copy(), x2=logs.x[kept, b, 1].copy(),
            failure=logs.failure[b],
        ))
    return out


def _reason(code: int, t: float, blowup: float) -> str:
    """The failure reason of code 1 (not finite) or 2 + i (``|η_{i+1}|`` escaped)."""
    if code == 1:
        return f"PDE plant blew up at t = {t:.6g}: the state is no longer finite"
    return (f"PDE plant blew up at t = {t:.6g}: |eta_{code - 1}| exceeds {blowup:g} "
            "(a species dies out or explodes)")


def _blowup_limit(blowup: float) -> float:
    """The bound e^blowup on p_i / p_i* that ``|η_i| > blowup`` means; +inf (never) for a
    blowup past float64's range, where the overflow is the intended outcome."""
    with np.errstate(over="ignore"):
        return float(np.exp(blowup))


def _run_compiled(c: _Batch, x: FloatArray, *, steps: int, every: int, snaps: int,
                  saturate: bool, ab2: bool, blowup: float) -> _Logs:
    size, n = x.shape[0], c.grid.n
    # Each species' four functionals on its own half: (B, 2, 4, n), rows in the
    # kernel's order (boundary condition, loss, pihat, pi).
    columns = ((_BC1, _G2X1, _PIHAT1, _PI1), (_BC2, _G1X2, _PIHAT2, _PI2))
    kernels = np.empty((size, 2, 4, n))
    for i, cols in enumerate(columns):
        half = c.weights[:, i * n:(i + 1) * n, :]
        for q, col in enumerate(cols):
            kernels[:, i, q] = half[:, :, col]
    u_log = np.empty((steps + 1, size))
    p_log = np.empty((steps + 1, size, 2))
    x_log = np.empty((snaps, size, 2, n))
    end = np.empty(size, dtype=np.int64)
    failed_at = np.empty(size, dtype=np.int64)
    code = np.empty(size, dtype=np.int64)
    _compiled_kernel()(
        x, np.ascontiguousarray(c.decay), kernels, c.newborn, c.bc_denominator, c.c0, c.c1,
        c.c2, c.eta_norm, c.grid.h, steps, every, saturate, ab2, _blowup_limit(blowup),
        u_log, p_log, x_log, end, failed_at, code)
    failure = [None if code[b] == 0 else _reason(int(code[b]), int(failed_at[b]) * c.grid.h,
                                                 blowup) for b in range(size)]
    return _Logs(u_log, p_log, x_log, end, failure)


def _run_numpy(c: _Batch, x: FloatArray, equilibria: Sequence[Equilibrium], *, steps: int,
               every: int, snaps: int, saturate: bool, ab2: bool, blowup: float) -> _Logs:
    size = x.shape[0]
    n, h = c.grid.n, c.grid.h
    x_next = np.empty_like(x)
    flat_shape = (size, 1, 2 * n)
    f = np.matmul(x.reshape(flat_shape), c.weights)[:, 0, :]
    u_log = np.empty((steps + 1, size))
    p_log = np.empty((steps + 1, size, 2))
    x_log = np.empty((snaps, size, 2, n))
    rate = np.empty((size, 2))
    previous = np.empty((size, 2))
    end = np.full(size, steps, dtype=np.int64)
    failure: list[str | None] = [None] * size
    limit = _blowup_limit(blowup)
    snap = 0
    with np.errstate(all="ignore"):
        for step in range(steps + 1):
            u = c.c0 - c.c1 / f[:, _PIHAT1] + c.c2 * f[:, _PIHAT2]
            u_log[step] = u
            p_log[step] = f[:, _PI1:_PI2 + 1]
            if step % every == 0 and snap < snaps:
                x_log[snap] = x
                snap += 1
            applied = np.maximum(u, 0.0) if saturate else u
            np.add(applied, f[:, _G1X2], out=rate[:, 0])
            np.add(applied, 1.0 / f[:, _G2X1], out=rate[:, 1])
            if step % _CHECK_EVERY == 0:
                _check_cases(step, h, f, u, rate, c.eta_norm, limit, blowup, end, failure, x,
                             equilibria, None)
            elif not np.isfinite(rate).all():
                # Off the schedule only the cases whose rate broke are checked, so that a
                # case's stop step does not depend on the other cases of its batch.
                broken = np.asarray(~np.isfinite(rate).all(axis=1))
                _check_cases(step, h, f, u, rate, c.eta_norm, limit, blowup, end, failure, x,
                             equilibria, broken)
            if step == steps:
                break
            effective = 1.5 * rate - 0.5 * previous if (ab2 and step) else rate
            previous, rate = rate, previous
            np.multiply(x[..., :-1], c.decay, out=x_next[..., 1:])
            x_next[..., 1:] *= np.exp(-h * effective)[..., None]
            x_next[..., 0] = 0.0
            f = np.matmul(x_next.reshape(flat_shape), c.weights)[:, 0, :]
            newborn = f[:, _BC1:_BC2 + 1] / c.bc_denominator
            x_next[..., 0] = newborn
            f += np.matmul(newborn[:, None, :], c.newborn)[:, 0, :]
            x, x_next = x_next, x
    return _Logs(u_log, p_log, x_log, end, failure)


def _check_cases(
    step: int, h: float, f: FloatArray, u: FloatArray, rate: FloatArray, norm: FloatArray,
    limit: float, blowup: float, end: NDArray[np.int64], failure: list[str | None], x: FloatArray,
    equilibria: Sequence[Equilibrium], among: NDArray[np.bool_] | None,
) -> None:
    """Stop cases (of ``among``, default all) that blew up: their state is reset to the
    equilibrium (so the batch stays finite) and their samples end at ``step``."""
    ratio = f[:, _PI1:_PI2 + 1] / norm
    finite = np.isfinite(u) & np.isfinite(rate).all(axis=1) & np.isfinite(ratio).all(axis=1)
    escaped = ~((ratio < limit) & (ratio > 1.0 / limit)).all(axis=1)
    stop = (~finite | escaped) & np.array([r is None for r in failure])
    if among is not None:
        stop &= among
    for b in (int(i) for i in np.flatnonzero(stop)):
        t = step * h
        if not finite[b] or not f[b, _G2X1] > 0:
            failure[b] = _reason(1, t, blowup)
        else:
            i = int(np.argmax(np.abs(np.log(ratio[b]))))
            failure[b] = _reason(2 + i, t, blowup)
        end[b] = max(step - 1, 0)
        x[b, 0], x[b, 1] = equilibria[b].x1star, equilibria[b].x2star
        rate[b] = 0.0


def simulate_pde(
    plant: Plant,
    eq: Equilibrium,
    law: ControlLaw,
    x0: ArrayLike,
    horizon: float = 25.0,
    *,
    actuation: Actuation = "raw",
    scheme: Scheme = "ab2",
    snapshots: int = 251,
    blowup: float = 30.0,
) -> Trajectory:
    """One PDE closed loop (see :func:`simulate_pde_batch`); ``x0`` has shape (2, n)."""
    return simulate_pde_batch([plant], [eq], [law], [x0], horizon, actuation=actuation,
                              scheme=scheme, snapshots=snapshots, blowup=blowup)[0]
