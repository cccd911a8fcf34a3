"""The PDE closed loop's steps (eq. ``eq:pred-prey-model``) as a compiled kernel (numba).

The same scheme as :func:`lsbench.control.pde._simulate_pde_batch_numpy`, on the same
precomputed constants, looped over cases outside and steps inside: one case's state,
decay factors and weighted kernels (about 50 kB at n = 501) stay in cache for its whole
run, where the numpy path streams the whole batch's weights through memory every step.
Each species' functionals touch only that species' half of the state; the other half's
zero weights are kept as a ``0 · x`` sum, so that a non-finite density poisons every
functional exactly as the numpy product does (and the case stops at the same step).

Results differ from the numpy path's only by the order of the weighted sums (rounding,
about 1e-15 relative); a case's result depends on its own inputs alone.

Importing this module imports numba and compiles the kernel for one signature, or loads
it from numba's on-disk cache; :mod:`lsbench.control.pde` imports it lazily and falls
back to the numpy path if that fails (or when ``LSBENCH_NO_JIT=1``).

Shapes (B cases, n ages, S snapshot steps, T = steps + 1 samples): see :func:`run_pde`.
Failure codes: 0 none, 1 the state is no longer finite, 2 or 3 ``|η_1|`` or ``|η_2|``
exceeds the blow-up bound.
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
