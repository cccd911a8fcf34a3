"""The adaptive design of Section ``sec-adaptive``: k and μ unknown, estimated online, and the
approximator queried every step with the estimates ``(k̂, μ̂)``.

Update laws (``subsec-adaptive-design``), for each species i, integrated with explicit
Euler at ``dt = da = h`` alongside the PDE plant of :mod:`lsbench.control.pde`:

- ``∂t k̂ = Γ_k x / (1 + ∫ x²) (x(0) - ∫ k̂ x)`` (eq. ``eq:khat-update``);
- filters ``∂t σ = -α σ + x``, ``∂t ρ = -α ρ + r`` with ``r = -∂a x - (u + ℓ_i) x``
  (``∂a x`` by second-order finite differences), regressor
  ``Y = ρ - x + α σ + e^{-α t} x0 = μ σ``, and
  ``∂t μ̂ = Γ_μ σ / (1 + σ²) (Y - μ̂ σ)`` (eq. ``eq:uhat-update``).

Both estimates are projected onto ``≥ 0`` after each step. (The paper prints ``r_1``,
``r_2`` with the loss terms not multiplied by ``x``; the regression ``Y = μ σ`` holds with
the product, which is what the PDE gives.) ``g`` is known. The controller is û
(eq. ``eq-eta-cont-PDE``) with ``ζ̂ = zeta_hat_fn(k̂, μ̂)`` and κ̂, γ̂, π̂0 evaluated at
``(k̂, μ̂, ζ̂)`` through :func:`~lsbench.control.controller.controller_gains`.
"""

from __future__ import annotations

import math
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from lsbench.control.closed_loop import ZetaHatFn
from lsbench.control.controller import (
    DEFAULT_BETA,
    DEFAULT_EPSILON,
    check_beta_epsilon,
    controller_gains,
)
from lsbench.control.equilibrium import Equilibrium
from lsbench.control.pde import compiled_kernels
from lsbench.control.plant import Plant
from lsbench.control.scenarios import figure5_ic
from lsbench.control.trajectory import Trajectory
from lsbench.data.families import profiles_from_params, sample_paper_family
from lsbench.errors import InfeasibleSetpointError, InputError, LsbenchError
from lsbench.grid import AgeGrid, age_grid, as_grid
from lsbench.operators import gamma, lotka_sharpe

# exp overflows past ~709 (as in lsbench.operators): n(a) is not representable beyond.
_EXP_LIMIT = 700.0
# One-sided second-order first derivative at a = 0 (times h).
_EDGE = np.array([-1.5, 2.0, -0.5])

__all__ = [
    "AdaptiveDataset",
    "AdaptiveGains",
    "AdaptiveRun",
    "adaptive_dataset",
    "simulate_adaptive",
    "simulate_adaptive_batch",
]

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class AdaptiveGains:
    """Gains of the update laws: ``Γ_k``, ``Γ_μ`` (1/time) and the filter rate ``α``."""

    gamma_k: float = 20.0
    gamma_mu: float = 20.0
    alpha: float = 1.0

    def __post_init__(self) -> None:
        for name in ("gamma_k", "gamma_mu", "alpha"):
            value = getattr(self, name)
            if not (np.isfinite(value) and value > 0):
                raise InputError(f"{name} must be a finite number > 0, got {value}",
                                 argument=name, value=value)


@dataclass(frozen=True, eq=False)
class AdaptiveRun:
    """One adaptive closed loop: its trajectory (with ``zeta_hat``), the final estimates
    ``k_hat``, ``mu_hat`` (2, n), and the estimates at the requested ``record_steps``
    (``recorded_k``, ``recorded_mu`` (R, 2, n), ``recorded_t`` (R,))."""

    trajectory: Trajectory
    k_hat: FloatArray
    mu_hat: FloatArray
    recorded_t: FloatArray
    recorded_k: FloatArray
    recorded_mu: FloatArray
    seconds: float = field(default=0.0)
    predict_seconds: float = field(default=0.0)


class _GainsWorkspace:
    """κ̂, γ̂, π̂0 of :func:`~lsbench.control.controller.controller_gains` for a fixed batch,
    with buffers allocated once: the adaptive loop evaluates them at every step.

    Rows are (case, species) flattened to ``M = 2 B``; ``k``, ``g`` (B, 2, n) are the
    plant's (known ``g``), ``k_hat``, ``mu_hat`` the current estimates. The values agree
    with ``controller_gains`` to rounding; a case whose values are unusable is handed to
    ``controller_gains`` alone, whose :class:`InputError` gives the reason.
    """

    def __init__(self, grid: AgeGrid, g: FloatArray) -> None:
        size = g.shape[0]
        self.grid = grid
        self.g = g
        self.log_n = np.empty((size, 2, grid.n))
        self.n_ = np.empty_like(self.log_n)
        self.kn = np.empty_like(self.log_n)
        self.tail = np.zeros_like(self.log_n)
        self.pi0 = np.empty_like(self.log_n)
        self.scratch = np.empty_like(self.log_n)

    def __call__(self, k_hat: FloatArray, mu_hat: FloatArray, zeta_hat: FloatArray
                 ) -> tuple[FloatArray, FloatArray, FloatArray, NDArray[np.bool_]]:
        """``(kappa_hat (B, 2), gamma_hat (B, 2), pi0_hat (B, 2, n), usable (B,))``."""
        grid, log_n, n_ = self.grid, self.log_n, self.n_
        size = k_hat.shape[0]
        flat = log_n.reshape(2 * size, grid.n)
        grid.cumulative_into(mu_hat.reshape(2 * size, grid.n), flat)
        np.multiply(zeta_hat[..., None], grid.a, out=self.scratch)
        np.add(log_n, self.scratch, out=log_n)
        np.negative(log_n, out=log_n)
        np.exp(log_n, out=n_)
        np.multiply(k_hat, n_, out=self.kn)
        kappa_hat = self.kn @ grid.moment_weights
        # γ̂1 = G_γ(g1, ζ̂2, μ̂2), γ̂2 = G_γ(g2, ζ̂1, μ̂1): the other species' n.
        np.multiply(self.g, n_[:, ::-1], out=self.scratch)
        gamma_hat = self.scratch @ grid.weights
        # π̂0 = (int_a^A k n) / n(a), the tail summed from a = A down (see operators.pi0).
        cells = grid.cell_integrals(self.kn.reshape(2 * size, grid.n))
        tail = self.tail.reshape(2 * size, grid.n)
        np.cumsum(cells[:, ::-1], axis=-1, out=tail[:, -2::-1])
        np.divide(self.tail, n_, out=self.pi0)
        # One scalar test per step; the per-case test only when it fails.
        if (log_n.max() <= _EXP_LIMIT and kappa_hat.min() > 0 and gamma_hat.min() > 0
                and math.isfinite(kappa_hat.max() + gamma_hat.max() + self.pi0.max())):
            return kappa_hat, gamma_hat, self.pi0, np.ones(size, dtype=bool)
        usable = ((log_n.max(axis=(1, 2)) <= _EXP_LIMIT)
                  & (kappa_hat > 0).all(1) & (gamma_hat > 0).all(1)
                  & np.isfinite(kappa_hat).all(1) & np.isfinite(gamma_hat).all(1)
                  & np.isfinite(self.pi0).all(axis=(1, 2)))
        return kappa_hat, gamma_hat, self.pi0, usable


def _exact(k: FloatArray, mu: FloatArray, a: FloatArray) -> FloatArray:
    return lotka_sharpe(k, mu, a)


def _gradient(x: FloatArray, h: float, out: FloatArray) -> FloatArray:
    """``∂a x`` by second-order differences, as ``np.gradient(x, h, axis=-1,
    edge_order=2)``, into ``out`` (written by hand: np.gradient allocates and costs as
    much as the rest of a step)."""
    np.subtract(x[..., 2:], x[..., :-2], out=out[..., 1:-1])
    out[..., 1:-1] *= 0.5 / h
    out[..., 0] = x[..., :3] @ (_EDGE / h)
    out[..., -1] = x[..., -3:] @ (-_EDGE[::-1] / h)
    return out


def _mark_failed(ok: NDArray[np.bool_], end: NDArray[np.int64], failure: list[str | None],
                 cases: NDArray[np.intp], step: int, reason: str) -> None:
    for b in (int(i) for i in cases):
        if ok[b]:
            ok[b] = False
            failure[b] = reason
            end[b] = max(step - 1, 0)


def _unusable(cases: NDArray[np.intp], k_hat: FloatArray, mu_hat: FloatArray,
              g: FloatArray, zeta_hat: FloatArray, grid: AgeGrid, t: float
              ) -> dict[int, str]:
    """Why ``controller_gains`` refuses each of ``cases`` (the fast path found them
    unusable; an empty reason would mean it disagrees, which the tests rule out)."""
    reasons = {}
    for b in (int(i) for i in cases):
        try:
            controller_gains(k_hat[b:b + 1], mu_hat[b:b + 1], g[b:b + 1],
                             zeta_hat[b:b + 1], grid)
        except InputError as exc:
            reasons[b] = f"at t = {t:.6g}: {exc}"
        else:
            reasons[b] = f"at t = {t:.6g}: the controller gains are not finite"
    return reasons


def simulate_adaptive_batch(
    plants: Sequence[Plant],
    equilibria: Sequence[Equilibrium],
    x0s: Sequence[ArrayLike],
    k_hat0s: Sequence[ArrayLike],
    mu_hat0s: Sequence[ArrayLike],
    zeta_hat_fn: ZetaHatFn | None = None,
    horizon: float = 25.0,
    *,
    beta: float = DEFAULT_BETA,
    epsilon: float = DEFAULT_EPSILON,
    gains: AdaptiveGains | None = None,
    record_steps: Sequence[ArrayLike] | None = None,
    blowup: float = 30.0,
) -> list[AdaptiveRun]:
    """Run B adaptive closed loops side by side (see module doc).

    ``zeta_hat_fn(k (M, n), mu (M, n), a) -> (M,)`` with ``M = 2 B`` (rows: case 0 prey,
    case 0 predator, case 1 prey, ...) is called once per step; default: the exact
    operator. ``record_steps[b]`` lists step indices at which case b's estimates are kept.
    A case stops with a ``failure`` reason when ζ̂ is unusable or the plant blows up.
    Each run's ``seconds`` is its share of the loop's wall time and ``predict_seconds``
    its share of the time spent inside ``zeta_hat_fn``.

    The steps around ``zeta_hat_fn`` run in compiled kernels
    (:mod:`lsbench.control._compiled`) when numba is available and ``LSBENCH_NO_JIT`` is
    not set, else in numpy; the two agree to rounding.
    """
    return _simulate(plants, equilibria, x0s, k_hat0s, mu_hat0s, zeta_hat_fn, horizon,
                     compiled=compiled_kernels() is not None, beta=beta, epsilon=epsilon,
                     gains=gains, record_steps=record_steps, blowup=blowup)


def _simulate(
    plants: Sequence[Plant],
    equilibria: Sequence[Equilibrium],
    x0s: Sequence[ArrayLike],
    k_hat0s: Sequence[ArrayLike],
    mu_hat0s: Sequence[ArrayLike],
    zeta_hat_fn: ZetaHatFn | None = None,
    horizon: float = 25.0,
    *,
    beta: float = DEFAULT_BETA,
    epsilon: float = DEFAULT_EPSILON,
    gains: AdaptiveGains | None = None,
    record_steps: Sequence[ArrayLike] | None = None,
    blowup: float = 30.0,
    compiled: bool,
) -> list[AdaptiveRun]:
    check_beta_epsilon(beta, epsilon)
    opts = gains or AdaptiveGains()
    fn = zeta_hat_fn or _exact
    size = len(plants)
    grid = plants[0].grid
    n, h, w = grid.n, grid.h, grid.weights
    steps = max(1, round(horizon / h))
    k = np.stack([p.k for p in plants])
    g = np.stack([p.g for p in plants])
    decay = np.exp(-grid.cell_integrals(np.stack([p.mu for p in plants])))
    x = np.stack([np.asarray(v, dtype=np.float64) for v in x0s])
    x_init = x.copy()
    k_hat = np.stack([np.asarray(v, dtype=np.float64) for v in k_hat0s]).copy()
    mu_hat = np.stack([np.asarray(v, dtype=np.float64) for v in mu_hat0s]).copy()
    for name, arr in (("x0", x), ("k_hat0", k_hat), ("mu_hat0", mu_hat)):
        if arr.shape != (size, 2, n) or not np.isfinite(arr).all() or (arr < 0).any():
            raise InputError(f"{name} must hold finite, non-negative (2, {n}) profiles",
                             argument=name, value=arr.shape)
    workspace = _GainsWorkspace(grid, g)
    sigma, rho = np.zeros_like(x), np.zeros_like(x)
    x_next, grad, tmp, y = (np.empty_like(x) for _ in range(4))
    flat_k, flat_mu = k_hat.reshape(2 * size, n), mu_hat.reshape(2 * size, n)
    x_next[..., 0] = 0.0
    x1star0 = np.array([e.x1star0 for e in equilibria])
    pi = np.stack([np.stack([e.pi01, e.pi02]) for e in equilibria])
    norm = np.array([[e.x1star0 * e.kappa1, e.x2star0 * e.kappa2] for e in equilibria])
    bc = 1.0 - w[0] * k[:, :, 0]
    wanted = [set(np.asarray(s, dtype=np.int64).tolist()) for s in (record_steps or [[]] * size)]
    record_at = set().union(*wanted) if wanted else set()
    recorded: list[list[tuple[float, FloatArray, FloatArray]]] = [[] for _ in range(size)]
    u_log = np.full((steps + 1, size), np.nan)
    eta_log = np.full((steps + 1, size, 2), np.nan)
    z_log = np.full((steps + 1, size, 2), np.nan)
    ok = np.ones(size, dtype=bool)
    end = np.full(size, steps)
    failure: list[str | None] = [None] * size
    decay_filter = 1.0 - h * opts.alpha
    k_rate, mu_rate = h * opts.gamma_k, h * opts.gamma_mu
    beta_eps = beta * (1 + epsilon)
    all_ok = True
    kernels = compiled_kernels() if compiled else None
    # The compiled path's per-step buffers (the numpy path allocates its own).
    kappa_hat, gamma_hat = np.empty((size, 2)), np.empty((size, 2))
    pihat, usable = np.empty_like(x), np.ones(size, dtype=bool)
    log_n, survival = np.empty_like(x), np.empty_like(x)
    u, eta, escaped = np.empty(size), np.empty((size, 2)), np.zeros(size, dtype=bool)
    constants = np.array([h, k_rate, mu_rate, opts.alpha, decay_filter, 0.0])
    predict_seconds = 0.0
    clock = time.perf_counter
    start = clock()
    with np.errstate(all="ignore"):
        for step in range(steps + 1):
            t = step * h
            if step in record_at:
                for b in range(size):
                    if ok[b] and step in wanted[b]:
                        recorded[b].append((t, k_hat[b].copy(), mu_hat[b].copy()))
            called = clock()
            zeta_hat = np.ascontiguousarray(fn(flat_k, flat_mu, grid.a),
                                            dtype=np.float64).reshape(size, 2)
            predict_seconds += clock() - called
            if kernels is None:
                kappa_hat, gamma_hat, pihat, usable = workspace(k_hat, mu_hat, zeta_hat)
                good = bool(usable.all())
            else:
                # Whether every ζ̂ is finite and every case's gains representable.
                good = kernels.adaptive_log_survival(mu_hat, zeta_hat, grid.a, grid.interior,
                                                     grid.head, grid.tail, log_n, usable)
                np.exp(log_n, out=survival)
                good &= kernels.adaptive_gains(k_hat, survival, g, grid.interior, grid.head,
                                               grid.tail, grid.moment_weights, w, pihat,
                                               kappa_hat, gamma_hat, usable)
            if not (good and (kernels is not None or np.isfinite(zeta_hat).all())):
                finite = np.isfinite(zeta_hat).all(axis=1)
                for b in (int(i) for i in np.flatnonzero(ok & ~finite)):
                    _mark_failed(ok, end, failure, np.array([b]), step,
                                 f"at t = {t:.6g}: zeta_hat is {zeta_hat[b].tolist()}")
                for b, why in _unusable(np.flatnonzero(ok & ~usable), k_hat, mu_hat, g,
                                        zeta_hat, grid, t).items():
                    _mark_failed(ok, end, failure, np.array([b]), step, why)
                all_ok = bool(ok.all())
                dead = ~ok
                zeta_hat[dead], kappa_hat[dead], gamma_hat[dead] = 1.0, 1.0, 1.0
                pihat[dead] = 1.0
            if kernels is None:
                z1, z2 = zeta_hat[:, 0], zeta_hat[:, 1]
                a_hat = 1.0 / (x1star0 * gamma_hat[:, 1])
                c0 = z2 - a_hat + beta * ((1 + epsilon) * (z2 - z1) - epsilon * a_hat)
                np.multiply(x, pihat, out=tmp)
                p_hat = tmp @ w
                u = (c0 - beta * kappa_hat[:, 0] / gamma_hat[:, 1] / p_hat[:, 0]
                     + beta_eps * gamma_hat[:, 0] / kappa_hat[:, 1] * p_hat[:, 1])
                if not all_ok:
                    u[~ok] = 0.0
                np.multiply(x, pi, out=tmp)
                eta = np.log((tmp @ w) / norm)
                inside = bool(np.abs(eta).max() < blowup and np.isfinite(u).all())
            else:
                inside = kernels.adaptive_control(x, pihat, pi, w, zeta_hat, kappa_hat,
                                                  gamma_hat, x1star0, norm, beta, epsilon,
                                                  blowup, ok, u, eta, escaped)
            u_log[step], eta_log[step], z_log[step] = u, eta, zeta_hat
            if not inside:
                if kernels is None:
                    escaped = ~(np.isfinite(u) & (np.abs(eta) < blowup).all(1))
                _mark_failed(ok, end, failure, np.flatnonzero(ok & escaped), step,
                             f"plant blew up at t = {t:.6g}")
                all_ok = bool(ok.all())
            if step == steps or not ok.any():
                break
            if kernels is not None:
                constants[5] = math.exp(-opts.alpha * (t + h))
                kernels.adaptive_advance(x, x_next, k_hat, mu_hat, sigma, rho, x_init, k, g,
                                         decay, w, bc, u, ok, constants)
                x, x_next = x_next, x
                continue
            np.multiply(g, x[:, ::-1], out=tmp)
            loss = tmp @ w  # ∫ g1 x2, ∫ g2 x1
            loss[:, 1] = 1.0 / loss[:, 1]
            rate = u[:, None] + loss
            if not all_ok:
                u[~ok], rate[~ok] = 0.0, 0.0
            # Update laws, evaluated at the current state (explicit Euler).
            np.multiply(k_hat, x, out=tmp)
            excess = x[..., 0] - tmp @ w
            np.multiply(x, x, out=tmp)
            excess /= 1.0 + tmp @ w
            np.multiply(x, (k_rate * excess)[..., None], out=tmp)
            k_hat += tmp
            np.maximum(k_hat, 0.0, out=k_hat)
            _gradient(x, h, grad)
            np.multiply(rate[..., None], x, out=tmp)
            grad += tmp  # r = -(∂a x + rate x)
            sigma *= decay_filter
            np.multiply(x, h, out=tmp)
            sigma += tmp
            rho *= decay_filter
            grad *= h
            rho -= grad
            np.multiply(sigma, opts.alpha, out=y)
            y += rho
            y -= x
            np.multiply(x_init, math.exp(-opts.alpha * (t + h)), out=tmp)
            y += tmp
            np.multiply(mu_hat, sigma, out=tmp)
            y -= tmp  # y - μ̂ σ
            np.multiply(sigma, sigma, out=tmp)
            tmp += 1.0
            np.divide(sigma, tmp, out=tmp)
            tmp *= mu_rate
            tmp *= y
            mu_hat += tmp
            np.maximum(mu_hat, 0.0, out=mu_hat)
            # The plant: exact transport, exponential losses, implicit newborns.
            np.multiply(x[..., :-1], decay, out=x_next[..., 1:])
            x_next[..., 1:] *= np.exp(-h * rate)[..., None]
            x_next[..., 0] = 0.0
            np.multiply(k, x_next, out=tmp)
            x_next[..., 0] = (tmp @ w) / bc
            if not all_ok:
                x_next[~ok] = x[~ok]
            x, x_next = x_next, x
    seconds = clock() - start
    t_all = np.arange(steps + 1, dtype=np.float64) * h
    runs = []
    for b in range(size):
        stop = int(end[b]) + 1
        rec = recorded[b]
        traj = Trajectory(model="adaptive", actuation="raw", horizon=steps * h,
                          t=t_all[:stop], u=u_log[:stop, b].copy(), eta=eta_log[:stop, b].copy(),
                          zeta_hat=z_log[:stop, b].copy(), failure=failure[b])
        runs.append(AdaptiveRun(
            trajectory=traj, k_hat=k_hat[b].copy(), mu_hat=mu_hat[b].copy(),
            recorded_t=np.array([r[0] for r in rec]),
            recorded_k=np.array([r[1] for r in rec]).reshape(-1, 2, n),
            recorded_mu=np.array([r[2] for r in rec]).reshape(-1, 2, n),
            seconds=seconds / size, predict_seconds=predict_seconds / size,
        ))
    return runs


def simulate_adaptive(
    plant: Plant, eq: Equilibrium, x0: ArrayLike, k_hat0: ArrayLike, mu_hat0: ArrayLike,
    zeta_hat_fn: ZetaHatFn | None = None, horizon: float = 25.0, **kwargs: Any,
) -> AdaptiveRun:
    """One adaptive closed loop (see :func:`simulate_adaptive_batch`); profiles (2, n)."""
    return simulate_adaptive_batch([plant], [eq], [x0], [k_hat0], [mu_hat0], zeta_hat_fn,
                                   horizon, **kwargs)[0]


@dataclass(frozen=True, eq=False)
class AdaptiveDataset:
    """(k̂, μ̂) pairs met along adaptive trajectories, labelled by the exact operator.

    ``k``, ``mu`` (N, n) on ``a`` (n,); ``zeta`` (N,) = ``G_LS(k̂, μ̂)``; ``trajectory``,
    ``species`` (0 prey, 1 predator), ``t`` (N,) say where each pair was taken;
    ``params`` (triples, 13) are the true family parameters (row ``2 j + i`` is species
    i of trajectory j); ``metadata`` records sizes, seed, gains, failures and timing.
    """

    a: FloatArray
    k: FloatArray
    mu: FloatArray
    zeta: FloatArray
    trajectory: NDArray[np.int64]
    species: NDArray[np.int64]
    t: FloatArray
    params: FloatArray
    metadata: dict[str, Any]


def _feasible_setpoint(plant: Plant, fraction: float) -> float:
    """``x1*(0)`` giving ``u* = fraction · min(ζ1, ζ2)`` (always feasible for 0 < f < 1)."""
    z1, z2 = (float(v) for v in plant.zeta())
    if not (z1 > 0 and z2 > 0):
        raise InfeasibleSetpointError(f"a species declines on its own (ζ = {z1:.4g}, "
                                      f"{z2:.4g})", argument="plant", value=min(z1, z2))
    u_star = fraction * min(z1, z2)
    gamma2 = float(gamma(plant.g[1], z1, plant.mu[0], plant.grid))
    return 1.0 / ((z2 - u_star) * gamma2)


def adaptive_dataset(
    triples: int = 100,
    times_per_triple: int = 200,
    *,
    seed: int = 0,
    horizon: float = 25.0,
    a: ArrayLike | AgeGrid | None = None,
    u_star_fraction: float = 0.5,
    gains: AdaptiveGains | None = None,
    zeta_hat_fn: ZetaHatFn | None = None,
) -> AdaptiveDataset:
    """The adaptive-estimate dataset of Section ``sec-adaptive`` (``100 x 200 = 20,000`` pairs).

    ``triples`` true (k, μ, g) triples are drawn from the paper's family (seeded) and
    paired into ``triples / 2`` predator–prey plants; each plant's estimates start from
    another, independent draw (mismatched, as in Figure 6), its setpoint gives
    ``u* = u_star_fraction · min(ζ1, ζ2)``, and it starts from the prey-dominated
    initial condition. Each triple's ``(k̂, μ̂)`` is recorded at ``times_per_triple``
    random times in ``[0, horizon]``. The loop queries ``zeta_hat_fn`` (default: the
    exact operator) every step; labels are always the exact operator. A trajectory that
    fails contributes only the pairs recorded before it failed (see ``metadata``).
    """
    if triples < 2 or triples % 2:
        raise InputError(f"triples must be an even number >= 2, got {triples}",
                         argument="triples", value=triples)
    if times_per_triple < 1:
        raise InputError(f"times_per_triple must be >= 1, got {times_per_triple}",
                         argument="times_per_triple", value=times_per_triple)
    grid = age_grid() if a is None else as_grid(a)
    begin = time.perf_counter()
    draw = sample_paper_family(2 * triples, seed, grid)
    true_params, start_params = draw.params[:triples], draw.params[triples:]
    k0, mu0, _ = profiles_from_params(start_params, grid)
    rng = np.random.default_rng([seed, 5])
    steps = max(1, round(horizon / grid.h))
    plants, eqs, x0s, kh, mh, record, failures = [], [], [], [], [], [], {}
    for j in range(triples // 2):
        kk, mm, gg = profiles_from_params(true_params[2 * j: 2 * j + 2], grid)
        plant = Plant.from_profiles(grid, kk[0], mm[0], gg[0], kk[1], mm[1], gg[1])
        try:
            eq = plant.steady_state(_feasible_setpoint(plant, u_star_fraction))
        except LsbenchError as exc:
            failures[j] = str(exc)
            continue
        plants.append(plant)
        eqs.append(eq)
        x0s.append(figure5_ic(eq, grid))
        kh.append(k0[2 * j: 2 * j + 2])
        mh.append(mu0[2 * j: 2 * j + 2])
        record.append(np.rint(rng.uniform(0, horizon, (2, times_per_triple)) / grid.h)
                      .astype(np.int64).clip(0, steps))
    index = [j for j in range(triples // 2) if j not in failures]
    # The loop's numpy path, not its kernels: one arithmetic for the loop whether numba
    # is installed or not. The labels and exact estimates come from the solver, whose
    # kernel and numpy path agree within its bound (ζ to about 1e-13), not to the bit:
    # the split's bits hold on one machine and one solver path.
    runs = _simulate(plants, eqs, x0s, kh, mh, zeta_hat_fn, horizon, compiled=False,
                     gains=gains, record_steps=[r.ravel() for r in record])
    ks, mus, traj_id, species, times = [], [], [], [], []
    for j, run, steps_j in zip(index, runs, record, strict=True):
        if run.trajectory.failure:
            failures[j] = run.trajectory.failure
        lookup = {round(t / grid.h): i for i, t in enumerate(run.recorded_t)}
        for i in range(2):
            for s in steps_j[i]:
                if int(s) in lookup:
                    pos = lookup[int(s)]
                    ks.append(run.recorded_k[pos, i])
                    mus.append(run.recorded_mu[pos, i])
                    traj_id.append(j)
                    species.append(i)
                    times.append(s * grid.h)
    k_arr, mu_arr = np.array(ks).reshape(-1, grid.n), np.array(mus).reshape(-1, grid.n)
    zeta = lotka_sharpe(k_arr, mu_arr, grid) if len(ks) else np.zeros(0)
    return AdaptiveDataset(
        a=grid.a, k=k_arr, mu=mu_arr, zeta=zeta, trajectory=np.array(traj_id, np.int64),
        species=np.array(species, np.int64), t=np.array(times), params=true_params,
        metadata={
            "triples": triples, "times_per_triple": times_per_triple, "seed": seed,
            "horizon": horizon, "n": grid.n, "A": grid.A, "u_star_fraction": u_star_fraction,
            "gains": vars(gains or AdaptiveGains()), "failures": failures,
            "pairs": len(ks), "seconds": time.perf_counter() - begin,
        },
    )
