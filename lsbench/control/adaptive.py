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
from lsbench.control.plant import Plant
from lsbench.control.scenarios import figure5_ic
from lsbench.control.trajectory import Trajectory
from lsbench.data.families import profiles_from_params, sample_paper_family
from lsbench.errors import InfeasibleSetpointError, InputError, LsbenchError
from lsbench.grid import AgeGrid, age_grid, as_grid
from lsbench.operators import gamma, lotka_sharpe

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


def _exact(k: FloatArray, mu: FloatArray, a: FloatArray) -> FloatArray:
    return lotka_sharpe(k, mu, a)


def _laws(k_hat: FloatArray, mu_hat: FloatArray, g: FloatArray, zeta_hat: FloatArray,
          grid: AgeGrid, x1star0: FloatArray, beta: float, eps: float,
          ok: NDArray[np.bool_], failure: list[str | None], t: float
          ) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
    """Coefficients (c0, c1, c2) of û and π̂0 (B, 2, n); cases whose ζ̂ is unusable are
    marked failed in ``ok``/``failure`` and get inert coefficients."""
    size = zeta_hat.shape[0]
    c = np.zeros((3, size))
    pihat = np.ones_like(k_hat)
    live = np.flatnonzero(ok)
    try:
        found = [(live, controller_gains(k_hat[live], mu_hat[live], g[live], zeta_hat[live],
                                         grid))]
    except InputError:
        found = []
        for b in (int(i) for i in live):
            try:
                found.append((np.array([b]), controller_gains(
                    k_hat[b:b + 1], mu_hat[b:b + 1], g[b:b + 1], zeta_hat[b:b + 1], grid)))
            except InputError as exc:
                ok[b] = False
                failure[b] = f"at t = {t:.6g}: {exc}"
    for idx, gains in found:
        z1, z2 = gains.zeta_hat[:, 0], gains.zeta_hat[:, 1]
        a_hat = 1.0 / (x1star0[idx] * gains.gamma_hat[:, 1])
        c[0, idx] = z2 - a_hat + beta * ((1 + eps) * (z2 - z1) - eps * a_hat)
        c[1, idx] = beta * gains.kappa_hat[:, 0] / gains.gamma_hat[:, 1]
        c[2, idx] = beta * (1 + eps) * gains.gamma_hat[:, 0] / gains.kappa_hat[:, 1]
        pihat[idx] = gains.pi0_hat
    return c[0], c[1], c[2], pihat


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
    """
    check_beta_epsilon(beta, epsilon)
    opts = gains or AdaptiveGains()
    fn = zeta_hat_fn or _exact
    size = len(plants)
    grid = plants[0].grid
    n, h, w = grid.n, grid.h, grid.weights
    steps = max(1, round(horizon / h))
    k = np.stack([p.k for p in plants])
    mu = np.stack([p.mu for p in plants])
    g = np.stack([p.g for p in plants])
    decay = np.exp(-grid.cell_integrals(mu))
    x = np.stack([np.asarray(v, dtype=np.float64) for v in x0s])
    x_init = x.copy()
    k_hat = np.stack([np.asarray(v, dtype=np.float64) for v in k_hat0s]).copy()
    mu_hat = np.stack([np.asarray(v, dtype=np.float64) for v in mu_hat0s]).copy()
    for name, arr in (("x0", x), ("k_hat0", k_hat), ("mu_hat0", mu_hat)):
        if arr.shape != (size, 2, n) or not np.isfinite(arr).all() or (arr < 0).any():
            raise InputError(f"{name} must hold finite, non-negative (2, {n}) profiles",
                             argument=name, value=arr.shape)
    sigma = np.zeros_like(x)
    rho = np.zeros_like(x)
    x1star0 = np.array([e.x1star0 for e in equilibria])
    pi = np.stack([np.stack([e.pi01, e.pi02]) for e in equilibria])
    norm = np.array([[e.x1star0 * e.kappa1, e.x2star0 * e.kappa2] for e in equilibria])
    bc = 1.0 - w[0] * k[:, :, 0]
    wanted = [set(np.asarray(s, dtype=np.int64).tolist()) for s in (record_steps or [[]] * size)]
    recorded: list[list[tuple[float, FloatArray, FloatArray]]] = [[] for _ in range(size)]
    u_log = np.full((steps + 1, size), np.nan)
    eta_log = np.full((steps + 1, size, 2), np.nan)
    z_log = np.full((steps + 1, size, 2), np.nan)
    ok = np.ones(size, dtype=bool)
    end = np.full(size, steps)
    failure: list[str | None] = [None] * size
    limit = float(np.exp(blowup))
    decay_filter = 1.0 - h * opts.alpha
    start = time.perf_counter()
    with np.errstate(all="ignore"):
        for step in range(steps + 1):
            t = step * h
            for b in range(size):
                if ok[b] and step in wanted[b]:
                    recorded[b].append((t, k_hat[b].copy(), mu_hat[b].copy()))
            zeta_hat = np.asarray(fn(k_hat.reshape(2 * size, n), mu_hat.reshape(2 * size, n),
                                     grid.a), dtype=np.float64).reshape(size, 2)
            bad = ok & ~np.isfinite(zeta_hat).all(axis=1)
            for b in (int(i) for i in np.flatnonzero(bad)):
                ok[b] = False
                failure[b] = f"at t = {t:.6g}: zeta_hat is {zeta_hat[b].tolist()}"
                end[b] = max(step - 1, 0)
            zeta_hat = np.where(ok[:, None], zeta_hat, 1.0)
            c0, c1, c2, pihat = _laws(k_hat, mu_hat, g, zeta_hat, grid, x1star0, beta,
                                      epsilon, ok, failure, t)
            end[~ok & (end == steps)] = max(step - 1, 0)
            p_hat = (x * pihat) @ w
            u = c0 - c1 / p_hat[:, 0] + c2 * p_hat[:, 1]
            loss = np.stack([(g[:, 0] * x[:, 1]) @ w, 1.0 / ((g[:, 1] * x[:, 0]) @ w)], axis=1)
            ratio = ((x * pi) @ w) / norm
            u_log[step], eta_log[step], z_log[step] = u, np.log(ratio), zeta_hat
            escaped = ok & ~(np.isfinite(u) & (ratio < limit).all(1) & (ratio > 1 / limit).all(1))
            for b in (int(i) for i in np.flatnonzero(escaped)):
                ok[b] = False
                failure[b] = f"plant blew up at t = {t:.6g}"
                end[b] = max(step - 1, 0)
            if step == steps or not ok.any():
                break
            u = np.where(ok, u, 0.0)
            rate = np.where(ok[:, None], u[:, None] + loss, 0.0)
            # Update laws, evaluated at the current state (explicit Euler).
            excess = x[..., 0] - (k_hat * x) @ w
            k_hat += (h * opts.gamma_k) * x * (excess / (1.0 + (x * x) @ w))[..., None]
            np.maximum(k_hat, 0.0, out=k_hat)
            r = -np.gradient(x, h, axis=-1, edge_order=2) - rate[..., None] * x
            sigma = decay_filter * sigma + h * x
            rho = decay_filter * rho + h * r
            y = rho - x + opts.alpha * sigma + np.exp(-opts.alpha * (t + h)) * x_init
            mu_hat += (h * opts.gamma_mu) * sigma / (1.0 + sigma**2) * (y - mu_hat * sigma)
            np.maximum(mu_hat, 0.0, out=mu_hat)
            # The plant: exact transport, exponential losses, implicit newborns.
            x_next = np.empty_like(x)
            x_next[..., 1:] = x[..., :-1] * decay * np.exp(-h * rate)[..., None]
            x_next[..., 0] = 0.0
            x_next[..., 0] = ((k * x_next) @ w) / bc
            x_next[~ok] = x[~ok]
            x = x_next
    seconds = time.perf_counter() - start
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
            seconds=seconds / size,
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
    runs = simulate_adaptive_batch(plants, eqs, x0s, kh, mh, zeta_hat_fn, horizon,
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
