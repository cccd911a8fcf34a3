"""The closed loops' steps as compiled kernels (numba): the PDE closed loop
(eq. ``eq:pred-prey-model``, :func:`run_pde`) and the adaptive loop around the
approximator's call (Section ``sec-adaptive``: :func:`adaptive_log_survival`,
:func:`adaptive_gains`, :func:`adaptive_control`, :func:`adaptive_advance`, and the
event trigger that picks the rows to ask afresh, :func:`adaptive_moved`).

PDE loop
--------

The same scheme as :func:`lsbench.control.pde.simulate_pde_batch`'s numpy path, on the same
precomputed constants, looped over cases outside and steps inside: one case's state,
decay factors and weighted kernels (about 50 kB at n = 501) stay in cache for its whole
run, where the numpy path streams the whole batch's weights through memory every step.
Each species' functionals touch only that species' half of the state; the other half's
zero weights are kept as a ``0 · x`` sum, so that a non-finite density poisons every
functional exactly as the numpy product does (and the case stops at the same step).

Results differ from the numpy path's only by the order of the weighted sums (rounding,
about 1e-15 relative); another CPU may vectorise those sums otherwise, so bits hold on
one machine and one path only. A case's result depends on its own inputs alone.

Shapes (B cases, n ages, S snapshot steps, T = steps + 1 samples): see :func:`run_pde`.
Failure codes: 0 none, 1 the state is no longer finite, 2 or 3 ``|η_1|`` or ``|η_2|``
exceeds the blow-up bound.

Reduced loop
------------
The corrected η-ODE (eq. ``eq-eta-sys``) by classical RK4 at a fixed step, one case at a
time (:func:`reduced_settle`, :func:`run_reduced`), in the same order of operations as
:func:`lsbench.control.reduced._rk4_numpy`, its oracle: two states per case, so the
numpy path's cost is the interpreter's, and the kernels run each case only as long as it
needs. Failure code 1: ``|η_i|`` exceeds the blow-up bound or η stops being finite.

Adaptive loop
-------------
The numpy steps of the adaptive loop, per case and species, in the same order of
operations (sums aside); the caller keeps the failure bookkeeping, which runs only when
a kernel reports an unusable or escaped case.

Importing this module imports numba and compiles each kernel for one signature, or
loads it from numba's on-disk cache; :func:`lsbench.control.pde.compiled_kernels`
imports it lazily and the loops fall back to the numpy path if that fails (or when
``LSBENCH_NO_JIT=1``).
"""

from __future__ import annotations

import math
from typing import Any

import numba
import numpy as np
from numba import types
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]

_IN_1D = types.Array(types.float64, 1, "C", readonly=True)
_IN_2D = types.Array(types.float64, 2, "C", readonly=True)
_IN_3D = types.Array(types.float64, 3, "C", readonly=True)
_IN_4D = types.Array(types.float64, 4, "C", readonly=True)
_OUT_1D = types.float64[::1]
_OUT_2D = types.float64[:, ::1]
_OUT_3D = types.float64[:, :, ::1]
_OUT_4D = types.float64[:, :, :, ::1]
_OUT_INT = types.int64[::1]
# Functionals per species, rows of ``kernels`` (B, 2, 4, n): the boundary condition
# ⟨k_i, x_i⟩, the loss ⟨g_j, x_i⟩ it feeds (g2 for the prey, g1 for the predator), π̂0
# and π0 (eq. ``eq-eta-cont-PDE``).
_BC, _LOSS, _PIHAT, _PI = range(4)
_CHECK_EVERY = 25
# Reassociation lets the weighted sums run in vector lanes, as a BLAS product does.
_LANES = {"reassoc", "contract"}
# The numpy path's column of each (species, functional): its order of the 8 functionals.
_COLUMNS = np.array([[0, 3, 4, 6], [1, 2, 5, 7]], dtype=np.int64)


def _kernel(signature: Any, lanes: bool = False) -> Any:
    """``numba.njit`` for one signature, cached on disk, releasing the GIL; with
    error_model="numpy" a division by zero gives inf or NaN, which the checks catch."""
    return numba.njit(signature, cache=True, nogil=True, error_model="numpy",
                      fastmath=_LANES if lanes else False)


@_kernel(types.void(_IN_2D, _IN_3D, _OUT_2D), lanes=True)
def _initial(x: FloatArray, kernels: FloatArray, f: FloatArray) -> None:
    """``f[i, q] = Σ_j kernels[i, q, j] x[i, j] + Σ_j 0 · x[1 - i, j]`` (the numpy
    product, whose zero weights on the other species make a non-finite density poison
    every functional)."""
    n = x.shape[1]
    for i in range(2):
        s0 = s1 = s2 = s3 = zero = 0.0
        for j in range(n):
            v = x[i, j]
            s0 += kernels[i, 0, j] * v
            s1 += kernels[i, 1, j] * v
            s2 += kernels[i, 2, j] * v
            s3 += kernels[i, 3, j] * v
            zero += 0.0 * v
        f[i, 0], f[i, 1], f[i, 2], f[i, 3] = s0, s1, s2, s3
        f[1 - i, 4] = zero
    for i in range(2):
        for q in range(4):
            f[i, q] += f[i, 4]


@_kernel(types.void(_IN_2D, _OUT_2D, _IN_2D, _IN_3D, _IN_1D, _OUT_2D), lanes=True)
def _advance(x: FloatArray, out: FloatArray, decay: FloatArray, kernels: FloatArray,
             loss: FloatArray, f: FloatArray) -> None:
    """One transport step ``out[i, j + 1] = x[i, j] decay[i, j] loss[i]`` (``out[i, 0]``
    = 0) and the functionals of ``out`` as in :func:`_initial`, in one pass."""
    n = x.shape[1]
    for i in range(2):
        s0 = s1 = s2 = s3 = zero = 0.0
        factor = loss[i]
        for j in range(1, n):
            v = x[i, j - 1] * decay[i, j - 1] * factor
            out[i, j] = v
            s0 += kernels[i, 0, j] * v
            s1 += kernels[i, 1, j] * v
            s2 += kernels[i, 2, j] * v
            s3 += kernels[i, 3, j] * v
            zero += 0.0 * v
        out[i, 0] = 0.0
        f[i, 0], f[i, 1], f[i, 2], f[i, 3] = s0, s1, s2, s3
        f[1 - i, 4] = zero


@_kernel(types.void(
    _IN_3D, _IN_3D, _IN_4D, _IN_3D, _IN_2D, _IN_1D, _IN_1D, _IN_1D, _IN_2D,
    types.float64, types.int64, types.int64, types.boolean, types.boolean, types.float64,
    _OUT_2D, _OUT_3D, _OUT_4D, _OUT_INT, _OUT_INT, _OUT_INT,
))
def run_pde(
    x0: FloatArray, decay: FloatArray, kernels: FloatArray, newborn: FloatArray,
    bc_denominator: FloatArray, c0: FloatArray, c1: FloatArray, c2: FloatArray,
    eta_norm: FloatArray, h: float, steps: int, every: int, saturate: bool, ab2: bool,
    limit: float, u_log: FloatArray, p_log: FloatArray, x_log: FloatArray,
    end: IntArray, failed_at: IntArray, code: IntArray,
) -> None:
    """B closed loops, one after the other, ``steps`` steps each.

    Inputs: ``x0`` (B, 2, n), ``decay`` (B, 2, n - 1), ``kernels`` (B, 2, 4, n) the
    weighted kernels, ``newborn`` (B, 2, 8) the numpy path's functionals per unit
    newborn (columns in its order), ``bc_denominator`` and ``eta_norm`` (B, 2), the law's
    ``c0, c1, c2`` (B,). Outputs: ``u_log`` (T, B), ``p_log`` (T, B, 2) the
    ``<π0_i, x_i>``, ``x_log`` (S, B, 2, n) every ``every``-th state, ``end`` (B,) the
    last kept step, ``failed_at`` the step a case stopped at (-1: none) and ``code`` why
    (module doc).
    """
    size, _, n = x0.shape
    snaps = x_log.shape[0]
    inv_limit = 1.0 / limit
    x = np.empty((2, n))
    spare = np.empty((2, n))
    f = np.empty((2, 5))
    rate = np.empty(2)
    previous = np.zeros(2)
    loss = np.empty(2)
    for b in range(size):
        x[:, :] = x0[b]
        _initial(x, kernels[b], f)
        end[b], failed_at[b], code[b] = steps, -1, 0
        snap = 0
        for step in range(steps + 1):
            # Prey: f[0] = (bc1, g2x1, pihat1, pi1); predator: f[1] = (bc2, g1x2, ...).
            u = c0[b] - c1[b] / f[0, _PIHAT] + c2[b] * f[1, _PIHAT]
            u_log[step, b] = u
            p_log[step, b, 0] = f[0, _PI]
            p_log[step, b, 1] = f[1, _PI]
            if step % every == 0 and snap < snaps:
                x_log[snap, b] = x
                snap += 1
            applied = 0.0 if (saturate and u < 0.0) else u
            rate[0] = applied + f[1, _LOSS]
            rate[1] = applied + 1.0 / f[0, _LOSS]
            if step % _CHECK_EVERY == 0 or not (math.isfinite(rate[0])
                                                and math.isfinite(rate[1])):
                r0 = f[0, _PI] / eta_norm[b, 0]
                r1 = f[1, _PI] / eta_norm[b, 1]
                finite = (math.isfinite(u) and math.isfinite(rate[0])
                          and math.isfinite(rate[1]) and math.isfinite(r0)
                          and math.isfinite(r1))
                inside = r0 < limit and r0 > inv_limit and r1 < limit and r1 > inv_limit
                if not finite or not inside:
                    if not finite or not f[0, _LOSS] > 0:
                        code[b] = 1
                    else:
                        code[b] = 3 if abs(math.log(r1)) > abs(math.log(r0)) else 2
                    end[b] = max(step - 1, 0)
                    failed_at[b] = step
                    break
            if step == steps:
                break
            for i in range(2):
                effective = (1.5 * rate[i] - 0.5 * previous[i]) if (ab2 and step) else rate[i]
                previous[i] = rate[i]
                loss[i] = math.exp(-h * effective)
            _advance(x, spare, decay[b], kernels[b], loss, f)
            x, spare = spare, x
            nb0 = f[0, _BC] / bc_denominator[b, 0]
            nb1 = f[1, _BC] / bc_denominator[b, 1]
            x[0, 0] = nb0
            x[1, 0] = nb1
            for i in range(2):
                for q in range(4):
                    col = _COLUMNS[i, q]
                    f[i, q] += f[i, 4]
                    f[i, q] += nb0 * newborn[b, 0, col] + nb1 * newborn[b, 1, col]



# The reduced loop: coefficient columns of ``coef`` (B, 7).
_D0, _D1, _D2, _A, _B, _Z1, _Z2 = range(7)


@numba.njit(cache=True, nogil=True, error_model="numpy")
def _eta_rate(c: FloatArray, saturate: bool, y0: float, y1: float) -> tuple[float, float]:
    """``(η̇1, η̇2)`` of the corrected eq. ``eq-eta-sys`` under ``û`` (max(û, 0) when
    ``saturate``) at η = (y0, y1); ``c`` one row of ``coef``."""
    p = math.exp(-y0)
    q = math.exp(y1)
    u = c[_D0] - c[_D1] * p + c[_D2] * q
    if saturate and u < 0.0:
        u = 0.0
    return c[_Z1] - c[_B] * q - u, c[_Z2] - c[_A] * p - u


@numba.njit(cache=True, nogil=True, error_model="numpy")
def _rk4(c: FloatArray, saturate: bool, h: float, y0: float, y1: float
         ) -> tuple[float, float]:
    """One classical RK4 step of length ``h`` from η = (y0, y1)."""
    k10, k11 = _eta_rate(c, saturate, y0, y1)
    k20, k21 = _eta_rate(c, saturate, y0 + 0.5 * h * k10, y1 + 0.5 * h * k11)
    k30, k31 = _eta_rate(c, saturate, y0 + 0.5 * h * k20, y1 + 0.5 * h * k21)
    k40, k41 = _eta_rate(c, saturate, y0 + h * k30, y1 + h * k31)
    return (y0 + (h / 6.0) * (k10 + 2.0 * k20 + 2.0 * k30 + k40),
            y1 + (h / 6.0) * (k11 + 2.0 * k21 + 2.0 * k31 + k41))


@numba.njit(cache=True, nogil=True, error_model="numpy")
def _escaped(y0: float, y1: float, blowup: float) -> bool:
    return not (math.isfinite(y0) and math.isfinite(y1) and abs(y0) <= blowup
                and abs(y1) <= blowup)


_IN_INT = types.Array(types.int64, 1, "C", readonly=True)


@_kernel(types.void(_IN_2D, _IN_2D, types.float64, _IN_INT, _IN_INT, types.float64,
                    types.boolean, types.float64, _OUT_INT, _OUT_INT))
def reduced_settle(eta0: FloatArray, coef: FloatArray, h: float, first: IntArray,
                   last: IntArray, tol: float, saturate: bool, blowup: float,
                   steps: IntArray, code: IntArray) -> None:
    """Per case b the first step s in ``[first[b], last[b]]`` at which its loop's tail,
    ``max r(η)`` over the samples ``j >= s - s // 5 - 1`` (the last fifth of ``s h`` and
    one sample more), is ``<= tol`` (``code[b] = 0``); ``last[b]`` with ``code[b] = 2``
    when none is; ``first[b]`` with ``code[b] = 1`` for a case that blows up.
    ``r(η) = hypot(a (1 - e^{-η1}), b (e^{η2} - 1))``
    (:func:`lsbench.control.stability.r_eta`). The last sample above ``tol`` is all the
    check needs: one number per case, no stored history."""
    for b in range(eta0.shape[0]):
        c = coef[b]
        y0, y1 = eta0[b, 0], eta0[b, 1]
        above = -1
        steps[b], code[b] = last[b], 2
        for s in range(last[b] + 1):
            if s:
                y0, y1 = _rk4(c, saturate, h, y0, y1)
                if _escaped(y0, y1, blowup):
                    steps[b], code[b] = first[b], 1
                    break
            if math.hypot(c[_A] * -math.expm1(-y0), c[_B] * math.expm1(y1)) > tol:
                above = s
            if s >= first[b] and above < s - s // 5 - 1:
                steps[b], code[b] = s, 0
                break


@_kernel(types.void(_IN_2D, _IN_2D, types.float64, _IN_INT, types.boolean, types.float64,
                    _OUT_2D, _OUT_INT, _OUT_INT))
def run_reduced(eta0: FloatArray, coef: FloatArray, h: float, offsets: IntArray,
                saturate: bool, blowup: float, eta_log: FloatArray, end: IntArray,
                code: IntArray) -> None:
    """B loops, case b for ``offsets[b + 1] - offsets[b] - 1`` RK4 steps of ``h``, its
    samples into ``eta_log[offsets[b]:offsets[b + 1]]`` (N, 2); ``end[b]`` its last kept
    sample and ``code[b]`` 1 where it blew up (the samples end before the escape)."""
    for b in range(eta0.shape[0]):
        c = coef[b]
        start, count = offsets[b], offsets[b + 1] - offsets[b]
        y0, y1 = eta0[b, 0], eta0[b, 1]
        eta_log[start, 0], eta_log[start, 1] = y0, y1
        end[b], code[b] = count - 1, 0
        for s in range(1, count):
            y0, y1 = _rk4(c, saturate, h, y0, y1)
            if _escaped(y0, y1, blowup):
                end[b], code[b] = s - 1, 1
                break
            eta_log[start + s, 0], eta_log[start + s, 1] = y0, y1

# The adaptive loop (Section ``sec-adaptive``): the numpy steps of
# :func:`lsbench.control.adaptive.simulate_adaptive_batch`'s numpy path per case and species,
# in the same order of operations; profiles (B, 2, n), per-species values (B, 2).
_FLAGS = types.boolean[::1]
_IN_FLAGS = types.Array(types.boolean, 1, "C", readonly=True)
# n(a) beyond exp(700) is not representable (as in lsbench.operators).
_EXP_LIMIT = 700.0


@_kernel(types.void(_IN_1D, _IN_1D, _IN_2D, _IN_2D, _OUT_1D), lanes=True)
def _cells(f: FloatArray, interior: FloatArray, head: FloatArray, tail: FloatArray,
           out: FloatArray) -> None:
    """The grid's cell integrals (:meth:`lsbench.grid.AgeGrid.cell_integrals`) of f (n,)
    into ``out`` (n - 1,): one stencil inside, small dense blocks at both ends."""
    n, p = f.shape[0], interior.shape[0]
    nb, nt = head.shape[0], tail.shape[0]
    for j in range(nb):
        s = 0.0
        for q in range(p):
            s += head[j, q] * f[q]
        out[j] = s
    for j in range(nb, n - 1 - nt):
        s = 0.0
        for q in range(p):
            s += interior[q] * f[j - nb + q]
        out[j] = s
    for r in range(nt):
        s = 0.0
        for q in range(p):
            s += tail[r, q] * f[n - p + q]
        out[n - 1 - nt + r] = s


@_kernel(types.boolean(_IN_3D, _IN_2D, _IN_1D, _IN_1D, _IN_2D, _IN_2D, _OUT_3D, _FLAGS),
         lanes=True)
def adaptive_log_survival(
    mu_hat: FloatArray, zeta_hat: FloatArray, a: FloatArray, interior: FloatArray,
    head: FloatArray, tail: FloatArray, log_n: FloatArray, usable: FloatArray,
) -> bool:
    """``ln n̂ = -(int_0^a μ̂ + ζ̂ a)`` (B, 2, n) into ``log_n``; ``usable`` (B,) is False
    where some value is above exp's range (or NaN); returns whether every ζ̂ is finite.
    The exp pass is left to numpy, as in :mod:`lsbench._compiled`."""
    size, _, n = mu_hat.shape
    cells = np.empty(n - 1)
    finite = True
    for b in range(size):
        ok = True
        for i in range(2):
            _cells(mu_hat[b, i], interior, head, tail, cells)
            z = zeta_hat[b, i]
            running = 0.0
            for j in range(n):
                if j:
                    running += cells[j - 1]
                value = -(running + z * a[j])
                log_n[b, i, j] = value
                if not value <= _EXP_LIMIT:
                    ok = False
            finite = finite and math.isfinite(z)
        usable[b] = ok
    return finite


@_kernel(types.boolean(
    _IN_3D, _IN_3D, _IN_3D, _IN_1D, _IN_2D, _IN_2D, _IN_1D, _IN_1D,
    _OUT_3D, _OUT_2D, _OUT_2D, _FLAGS,
), lanes=True)
def adaptive_gains(
    k_hat: FloatArray, survival: FloatArray, g: FloatArray, interior: FloatArray,
    head: FloatArray, tail: FloatArray, moment_weights: FloatArray, weights: FloatArray,
    pi0: FloatArray, kappa: FloatArray, gamma: FloatArray, usable: FloatArray,
) -> bool:
    """κ̂, γ̂ (B, 2) and π̂0 (B, 2, n) from k̂ and ``survival`` = n̂ = exp(``log_n``) of
    :func:`adaptive_log_survival` (eq. ``eq-eta-cont-PDE``), as
    :class:`lsbench.control.adaptive._GainsWorkspace`; ``usable`` (B,) (as that kernel
    left it) is cleared where a value is not representable; returns whether all are."""
    size, _, n = k_hat.shape
    kn = np.empty(n)
    cells = np.empty(n - 1)
    all_usable = True
    for b in range(size):
        ok = usable[b]
        for i in range(2):
            s = 0.0
            for j in range(n):
                kn[j] = k_hat[b, i, j] * survival[b, i, j]
                s += kn[j] * moment_weights[j]
            kappa[b, i] = s
            _cells(kn, interior, head, tail, cells)
            running = 0.0
            pi0[b, i, n - 1] = 0.0 / survival[b, i, n - 1]
            for j in range(n - 2, -1, -1):
                running += cells[j]
                pi0[b, i, j] = running / survival[b, i, j]
            for j in range(n):
                if not math.isfinite(pi0[b, i, j]):
                    ok = False
        for i in range(2):
            # γ̂1 = G_γ(g1, ζ̂2, μ̂2), γ̂2 = G_γ(g2, ζ̂1, μ̂1): the other species' n.
            s = 0.0
            for j in range(n):
                s += g[b, i, j] * survival[b, 1 - i, j] * weights[j]
            gamma[b, i] = s
            if not (kappa[b, i] > 0 and gamma[b, i] > 0 and math.isfinite(kappa[b, i])
                    and math.isfinite(gamma[b, i])):
                ok = False
        usable[b] = ok
        all_usable = all_usable and ok
    return all_usable


@_kernel(types.boolean(
    _IN_3D, _IN_3D, _IN_3D, _IN_1D, _IN_2D, _IN_2D, _IN_2D, _IN_1D, _IN_2D,
    types.float64, types.float64, types.float64, _IN_FLAGS, _OUT_1D, _OUT_2D, _FLAGS,
), lanes=True)
def adaptive_control(
    x: FloatArray, pihat: FloatArray, pi: FloatArray, weights: FloatArray,
    zeta_hat: FloatArray, kappa: FloatArray, gamma: FloatArray, x1star0: FloatArray,
    norm: FloatArray, beta: float, epsilon: float, blowup: float, ok: FloatArray,
    u: FloatArray, eta: FloatArray, escaped: FloatArray,
) -> bool:
    """û (B,) of eq. ``eq-eta-cont-PDE`` at ζ̂, κ̂, γ̂, π̂0 (0 for a stopped case) and
    η (B, 2); ``escaped`` (B,) marks a non-finite û or an ``|η_i|`` not below
    ``blowup``; returns whether no case escaped."""
    size, _, n = x.shape
    all_finite = True
    for b in range(size):
        z1, z2 = zeta_hat[b, 0], zeta_hat[b, 1]
        a_hat = 1.0 / (x1star0[b] * gamma[b, 1])
        c0 = z2 - a_hat + beta * ((1 + epsilon) * (z2 - z1) - epsilon * a_hat)
        p0 = p1 = e0 = e1 = 0.0
        for j in range(n):
            p0 += x[b, 0, j] * pihat[b, 0, j] * weights[j]
            p1 += x[b, 1, j] * pihat[b, 1, j] * weights[j]
            e0 += x[b, 0, j] * pi[b, 0, j] * weights[j]
            e1 += x[b, 1, j] * pi[b, 1, j] * weights[j]
        value = (c0 - beta * kappa[b, 0] / gamma[b, 1] / p0
                 + beta * (1 + epsilon) * gamma[b, 0] / kappa[b, 1] * p1)
        u[b] = value if ok[b] else 0.0
        eta[b, 0] = math.log(e0 / norm[b, 0])
        eta[b, 1] = math.log(e1 / norm[b, 1])
        escaped[b] = not (math.isfinite(u[b]) and abs(eta[b, 0]) < blowup
                          and abs(eta[b, 1]) < blowup)
        all_finite = all_finite and not escaped[b]
    return all_finite


@_kernel(types.void(
    _OUT_3D, _OUT_3D, _OUT_3D, _OUT_3D, _OUT_3D, _OUT_3D, _IN_3D, _IN_3D, _IN_3D, _IN_3D,
    _IN_1D, _IN_2D, _IN_1D, _IN_FLAGS, _IN_1D,
))
def adaptive_advance(
    x: FloatArray, x_next: FloatArray, k_hat: FloatArray, mu_hat: FloatArray,
    sigma: FloatArray, rho: FloatArray, x_init: FloatArray, k: FloatArray, g: FloatArray,
    decay: FloatArray, weights: FloatArray, bc: FloatArray, u: FloatArray, ok: FloatArray,
    constants: FloatArray,
) -> None:
    """One explicit-Euler step of the update laws (eqs. ``eq:khat-update``,
    ``eq:uhat-update``, estimates projected onto >= 0) and of the plant (exact
    transport, exponential losses, implicit newborns) into ``x_next``; a stopped case's
    state is held. ``constants``: h, Γ_k h, Γ_μ h, α, 1 - α h, exp(-α (t + h))."""
    size, _, n = x.shape
    h, k_rate, mu_rate, alpha, decay_filter, fading = (
        constants[0], constants[1], constants[2], constants[3], constants[4], constants[5])
    half = 0.5 / h
    e0, e1, e2 = -1.5 / h, 2.0 / h, -0.5 / h
    for b in range(size):
        for i in range(2):
            loss = 0.0
            for j in range(n):
                loss += g[b, i, j] * x[b, 1 - i, j] * weights[j]
            if i == 1:
                loss = 1.0 / loss
            rate = u[b] + loss if ok[b] else 0.0
            kx = xx = 0.0
            for j in range(n):
                kx += k_hat[b, i, j] * x[b, i, j] * weights[j]
                xx += x[b, i, j] * x[b, i, j] * weights[j]
            excess = (x[b, i, 0] - kx) / (1.0 + xx)
            step = k_rate * excess
            xs, ms = x[b, i], mu_hat[b, i]
            for j in range(n):
                value = k_hat[b, i, j] + xs[j] * step
                k_hat[b, i, j] = value if not value < 0.0 else 0.0
                if j == 0:
                    grad = xs[0] * e0 + xs[1] * e1 + xs[2] * e2
                elif j == n - 1:
                    grad = xs[n - 3] * -e2 + xs[n - 2] * -e1 + xs[n - 1] * -e0
                else:
                    grad = (xs[j + 1] - xs[j - 1]) * half
                grad += rate * xs[j]
                sig = sigma[b, i, j] * decay_filter + xs[j] * h
                sigma[b, i, j] = sig
                r = rho[b, i, j] * decay_filter - grad * h
                rho[b, i, j] = r
                y = sig * alpha + r - xs[j] + x_init[b, i, j] * fading - ms[j] * sig
                value = ms[j] + sig / (sig * sig + 1.0) * mu_rate * y
                ms[j] = value if not value < 0.0 else 0.0
            if ok[b]:
                factor = math.exp(-h * rate)
                births = 0.0
                x_next[b, i, 0] = 0.0
                for j in range(1, n):
                    value = x[b, i, j - 1] * decay[b, i, j - 1] * factor
                    x_next[b, i, j] = value
                    births += k[b, i, j] * value * weights[j]
                x_next[b, i, 0] = births / bc[b, i]
            else:
                x_next[b, i] = x[b, i]


@_kernel(types.int64(_IN_2D, _IN_2D, _IN_2D, _IN_2D, _IN_1D, _IN_FLAGS, _OUT_INT))
def adaptive_moved(
    k_hat: FloatArray, mu_hat: FloatArray, asked_k: FloatArray, asked_mu: FloatArray,
    tolerance: FloatArray, running: NDArray[np.bool_], rows: IntArray,
) -> int:
    """The event trigger of the adaptive loop: the rows r of the (2 B, n) estimates to ask
    ζ̂ for afresh, into ``rows[:count]`` (ascending; ``count`` returned). A row of a running
    case (``running`` (B,)) is asked when its ``tolerance[r]`` is 0, or when
    ``sup |k̂ - k̂_asked| + sup |μ̂ - μ̂_asked|`` exceeds it; a NaN difference never
    triggers, as numpy's ``max(...) > tolerance`` is False for it."""
    count = 0
    n = k_hat.shape[1]
    for r in range(k_hat.shape[0]):
        if not running[r // 2]:
            continue
        tol = tolerance[r]
        if not tol > 0.0:
            rows[count] = r
            count += 1
            continue
        dk, dmu, nan = 0.0, 0.0, False
        for j in range(n):
            d = abs(k_hat[r, j] - asked_k[r, j])
            if d > dk:
                dk = d
            elif d != d:
                nan = True
            e = abs(mu_hat[r, j] - asked_mu[r, j])
            if e > dmu:
                dmu = e
            elif e != e:
                nan = True
        if not nan and dk + dmu > tol:
            rows[count] = r
            count += 1
    return count
