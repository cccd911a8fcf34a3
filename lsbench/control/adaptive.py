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

Actuation: by default the plant receives the physical input ``max(û, 0)`` (a dilution
rate cannot be negative), as the closed-loop task's plants do (``actuation="saturated"``);
the update laws use the same applied input (the filter's ``r`` carries ``u + ℓ_i``, the
dilution the populations actually saw). ``actuation="raw"`` feeds û as computed, negative
values included (the paper's loop, and the ``adaptive-train`` data drawn from it). The
trajectory's ``u`` is always the commanded û; :attr:`AdaptiveRun.applied_u` is what the
plant received, and :attr:`AdaptiveRun.saturated_share` the share of steps at which û < 0
was clipped to 0.
"""

from __future__ import annotations

import math
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from functools import lru_cache
from typing import Any, NamedTuple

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
from lsbench.control.trajectory import Actuation, Trajectory
from lsbench.data.families import profiles_from_params, sample_paper_family
from lsbench.errors import InfeasibleSetpointError, InputError, LsbenchError
from lsbench.grid import AgeGrid, age_grid, as_grid
from lsbench.operators import gamma, lotka_sharpe

# exp overflows past ~709 (as in lsbench.operators): n(a) is not representable beyond.
_EXP_LIMIT = 700.0
# One-sided second-order first derivative at a = 0 (times h).
_EDGE = np.array([-1.5, 2.0, -0.5])

__all__ = [
    "AdaptiveCase",
    "AdaptiveDataset",
    "AdaptiveGains",
    "AdaptiveLoopConfig",
    "AdaptiveRun",
    "adaptive_cases",
    "adaptive_dataset",
    "simulate_adaptive",
    "simulate_adaptive_batch",
    "simulate_adaptive_cases",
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
    (``recorded_k``, ``recorded_mu`` (R, 2, n), ``recorded_t`` (R,)), with ``zeta_hat_fn``'s
    own answers there (``recorded_zeta_hat`` (R, 2): queried at those estimates, before
    a stopped case's are overwritten). ``applied_u`` (T,) is the dilution the plant
    received at each step (1/time): ``max(û, 0)`` under the saturated actuation, û under
    the raw one (the trajectory's ``u`` is the commanded û either way); its last entry,
    at the horizon, is the command there (no step follows it)."""

    trajectory: Trajectory
    k_hat: FloatArray
    mu_hat: FloatArray
    recorded_t: FloatArray
    recorded_k: FloatArray
    recorded_mu: FloatArray
    recorded_zeta_hat: FloatArray = field(default_factory=lambda: np.zeros((0, 2)))
    seconds: float = field(default=0.0)
    predict_seconds: float = field(default=0.0)
    applied_u: FloatArray = field(default_factory=lambda: np.zeros(0))

    @property
    def saturated_share(self) -> float:
        """The share of the run's steps (0 to 1) at which the commanded û was below 0:
        clipped to 0 under the saturated actuation, fed negative under the raw one. NaN
        for a run without steps."""
        u = self.trajectory.u
        return float(np.mean(u < 0.0)) if u.size else float("nan")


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
    edge_order=2)``, into ``out`` (written by hand: np.gradient allocates its result on
    every call, and the loop calls it every step)."""
    np.subtract(x[..., 2:], x[..., :-2], out=out[..., 1:-1])
    out[..., 1:-1] *= 0.5 / h
    out[..., 0] = x[..., :3] @ (_EDGE / h)
    out[..., -1] = x[..., -3:] @ (-_EDGE[::-1] / h)
    return out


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


@dataclass(frozen=True, eq=False)
class AdaptiveLoopConfig:
    """How B adaptive loops run (see :func:`simulate_adaptive_batch`, whose keywords
    these are): ``horizon`` (time), the controller's ``beta`` and ``epsilon``, the update
    laws' ``gains``, the steps ``record_steps[b]`` at which case b's estimates are kept,
    the ``blowup`` bound on ``|η|``, the event trigger's ``query_tolerance`` (one
    number, or one per case) and the ``actuation`` (``"saturated"``: the plant and the
    update laws receive ``max(û, 0)``; ``"raw"``: û). Checked when the loops start,
    against their count."""

    horizon: float = 25.0
    beta: float = DEFAULT_BETA
    epsilon: float = DEFAULT_EPSILON
    gains: AdaptiveGains = field(default_factory=AdaptiveGains)
    record_steps: Sequence[ArrayLike] | None = None
    blowup: float = 30.0
    query_tolerance: float | ArrayLike = 0.0
    actuation: Actuation = "saturated"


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
    query_tolerance: float | ArrayLike = 0.0,
    actuation: Actuation = "saturated",
) -> list[AdaptiveRun]:
    """Run B adaptive closed loops side by side (see module doc).

    ``zeta_hat_fn(k (M, n), mu (M, n), a) -> (M,)`` with ``M = 2 B`` (rows: case 0 prey,
    case 0 predator, case 1 prey, ...) is called once per step; default: the exact
    operator. With ``query_tolerance`` > 0 it is asked only for the rows whose estimates
    moved by more than that (``sup |Δk̂| + sup |Δμ̂|``) since their last query (``M ≤ 2 B``
    rows), every row at step 0 and at recorded steps, and a row's ζ̂ is held in between:
    an event-triggered sampled-data controller, whose ζ̂ lags the exact one by about the
    operator's Lipschitz constant times the tolerance (measured on the default 20
    cases: 1.5e-5 at 1e-5). ``query_tolerance`` is one number or one per case (B,): a
    case at 0 is asked every step, in the same call as the moved rows of the others, so
    that loops of both kinds share one call per step. The gains κ̂, γ̂, π̂0 follow the
    estimates at every step. ``record_steps[b]`` lists step indices at which case b's
    estimates are kept.
    The plant and the update laws receive ``max(û, 0)`` (``actuation="saturated"``, the
    default) or û (``"raw"``).
    A case stops with a ``failure`` reason when ζ̂ is unusable or the plant blows up.
    Each run's ``seconds`` is its share of the loop's wall time and ``predict_seconds``
    its share of the time spent inside ``zeta_hat_fn``. The keywords after
    ``horizon`` are those of :class:`AdaptiveLoopConfig`.

    The steps around ``zeta_hat_fn`` and the trigger run in compiled kernels
    (:mod:`lsbench.control._compiled`) when numba is available and ``LSBENCH_NO_JIT`` is
    not set, else in numpy; the two agree to rounding.
    """
    config = AdaptiveLoopConfig(horizon=horizon, beta=beta, epsilon=epsilon,
                                gains=gains or AdaptiveGains(), record_steps=record_steps,
                                blowup=blowup, query_tolerance=query_tolerance,
                                actuation=actuation)
    return _simulate(_Starts(plants, equilibria, x0s, k_hat0s, mu_hat0s), zeta_hat_fn,
                     config, compiled=compiled_kernels() is not None)


class _Starts(NamedTuple):
    """B loops' plants, equilibria, initial states and initial estimates (each (2, n))."""

    plants: Sequence[Plant]
    equilibria: Sequence[Equilibrium]
    x0s: Sequence[ArrayLike]
    k_hat0s: Sequence[ArrayLike]
    mu_hat0s: Sequence[ArrayLike]


@dataclass(eq=False)
class _Loop:
    """B adaptive loops side by side: what is fixed for the run, and the state the steps
    advance in place. Profiles are (B, 2, n) unless said; ``x`` and ``x_next`` swap
    every step."""

    grid: AgeGrid
    steps: int
    gains: AdaptiveGains
    beta: float
    epsilon: float
    blowup: float
    k: FloatArray
    g: FloatArray
    decay: FloatArray  # exp(-∫ μ) over each cell, (B, 2, n - 1)
    bc: FloatArray  # 1 - w_0 k(0), (B, 2): the implicit newborns
    x1star0: FloatArray  # (B,)
    pi: FloatArray  # the exact π0 of each species
    norm: FloatArray  # x_i*(0) κ_i, (B, 2)
    x_init: FloatArray
    x: FloatArray
    x_next: FloatArray
    k_hat: FloatArray
    mu_hat: FloatArray
    flat_k: FloatArray  # views of k_hat, mu_hat as the (2 B, n) rows ζ̂ is asked for
    flat_mu: FloatArray
    sigma: FloatArray
    rho: FloatArray
    grad: FloatArray  # scratch
    tmp: FloatArray
    y: FloatArray

    @property
    def size(self) -> int:
        return self.x.shape[0]

    def swap(self) -> None:
        self.x, self.x_next = self.x_next, self.x


@dataclass(eq=False)
class _Status:
    """Which cases still run; a failed case keeps its reason and last good step."""

    ok: NDArray[np.bool_]
    end: NDArray[np.int64]
    failure: list[str | None]
    all_ok: bool = True

    @classmethod
    def start(cls, size: int, steps: int) -> _Status:
        return cls(np.ones(size, dtype=bool), np.full(size, steps), [None] * size)

    def fail(self, cases: NDArray[np.intp], step: int, reason: str) -> None:
        """Stop those of ``cases`` still running at ``step``, for ``reason``."""
        for b in (int(i) for i in cases):
            if self.ok[b]:
                self.ok[b] = False
                self.failure[b] = reason
                self.end[b] = max(step - 1, 0)
        self.all_ok = bool(self.ok.all())


@dataclass(eq=False)
class _Log:
    """u (T, B) commanded and applied, η and ζ̂ (T, B, 2) at every step (NaN after a
    case stops), the estimates
    at the requested steps, and the time spent inside the approximator."""

    u: FloatArray
    applied: FloatArray
    eta: FloatArray
    zeta_hat: FloatArray
    wanted: list[set[int]]
    record_at: set[int]
    recorded: list[list[tuple[float, FloatArray, FloatArray, FloatArray]]]
    predict_seconds: float = 0.0

    @classmethod
    def start(cls, size: int, steps: int,
              record_steps: Sequence[ArrayLike] | None) -> _Log:
        none: list[ArrayLike] = [[] for _ in range(size)]
        wanted = [set(np.asarray(s, dtype=np.int64).tolist()) for s in (record_steps or none)]
        return cls(u=np.full((steps + 1, size), np.nan),
                   applied=np.full((steps + 1, size), np.nan),
                   eta=np.full((steps + 1, size, 2), np.nan),
                   zeta_hat=np.full((steps + 1, size, 2), np.nan), wanted=wanted,
                   record_at=set().union(*wanted) if wanted else set(),
                   recorded=[[] for _ in range(size)])

    def keep_estimates(self, step: int, t: float, loop: _Loop, ok: NDArray[np.bool_],
                       zeta_hat: FloatArray) -> None:
        if step in self.record_at:
            for b in range(loop.size):
                if ok[b] and step in self.wanted[b]:
                    self.recorded[b].append((t, loop.k_hat[b].copy(), loop.mu_hat[b].copy(),
                                             zeta_hat[b].copy()))

    def predict(self, fn: ZetaHatFn, loop: _Loop, rows: NDArray[np.intp] | None = None
                ) -> FloatArray:
        """ζ̂ at the current estimates of ``rows`` of the (2 B, n) batch (default: all,
        shaped (B, 2)), the call timed."""
        k, mu = (loop.flat_k, loop.flat_mu) if rows is None else (loop.flat_k[rows],
                                                                  loop.flat_mu[rows])
        called = time.perf_counter()
        zeta_hat = np.ascontiguousarray(fn(k, mu, loop.grid.a), dtype=np.float64)
        self.predict_seconds += time.perf_counter() - called
        return zeta_hat.reshape(loop.size, 2) if rows is None else zeta_hat.reshape(-1)


def _moved_rows(loop: _Loop, asked_k: FloatArray, asked_mu: FloatArray,
                tolerance: FloatArray, running: NDArray[np.bool_]) -> NDArray[np.intp]:
    """The numpy trigger (the oracle of :func:`~lsbench.control._compiled.adaptive_moved`):
    the rows of running cases whose tolerance is 0 or whose estimates moved by more than
    it (``sup |Δk̂| + sup |Δμ̂|``) since they were last asked."""
    moved = (np.max(np.abs(loop.flat_k - asked_k), axis=1)
             + np.max(np.abs(loop.flat_mu - asked_mu), axis=1)) > tolerance
    return np.flatnonzero((moved | ~(tolerance > 0)) & np.repeat(running, 2))


@dataclass(eq=False)
class _Queries:
    """The event trigger of ``query_tolerance``: each row's tolerance (2 B,) (0: asked
    every step), its ζ̂ and the estimates (2 B, n) it was last asked at. ``kernels``: the
    compiled trigger's module, or None for numpy's."""

    tolerance: FloatArray
    kernels: Any = None
    held: FloatArray | None = None
    k: FloatArray | None = None
    mu: FloatArray | None = None
    rows: NDArray[np.int64] | None = None

    @property
    def triggered(self) -> bool:
        """Whether some row is held between queries (a tolerance > 0)."""
        return bool((self.tolerance > 0).any())

    def zeta_hat(self, fn: ZetaHatFn, loop: _Loop, log: _Log, status: _Status,
                 every_row: bool) -> FloatArray:
        """ζ̂ (B, 2) for this step: asked afresh for every row (the first step, a
        recorded one, or no tolerance anywhere), else, in one call, for the running rows
        whose tolerance is 0 or whose estimates moved by more than it."""
        if every_row or self.held is None or not self.triggered:
            fresh = log.predict(fn, loop)
            if self.triggered:
                self.held = fresh.reshape(-1).copy()
                self.k, self.mu = loop.flat_k.copy(), loop.flat_mu.copy()
            return fresh
        assert self.k is not None and self.mu is not None
        rows = self._moved(loop, status)
        if rows.size:
            self.held[rows] = log.predict(fn, loop, rows)
            self.k[rows], self.mu[rows] = loop.flat_k[rows], loop.flat_mu[rows]
        return self.held.reshape(loop.size, 2).copy()

    def _moved(self, loop: _Loop, status: _Status) -> NDArray[np.intp]:
        assert self.k is not None and self.mu is not None
        if self.kernels is None:
            return _moved_rows(loop, self.k, self.mu, self.tolerance, status.ok)
        if self.rows is None:
            self.rows = np.empty(2 * loop.size, dtype=np.int64)
        count = self.kernels.adaptive_moved(loop.flat_k, loop.flat_mu, self.k, self.mu,
                                            self.tolerance, status.ok, self.rows)
        return self.rows[:count]


def _row_tolerances(query_tolerance: float | ArrayLike, size: int) -> FloatArray:
    """``query_tolerance`` (one number, or one per case) as one value per row (2 B,),
    refused unless finite and >= 0."""
    tol = np.asarray(query_tolerance, dtype=np.float64)
    if tol.ndim == 0:
        tol = np.full(size, float(tol))
    if tol.shape != (size,) or not (np.isfinite(tol).all() and (tol >= 0).all()):
        shown = tol.tolist() if tol.size <= 8 else f"an array of shape {tol.shape}"
        raise InputError(f"query_tolerance must be a finite number >= 0, or one per case "
                         f"({size}), got {shown}", argument="query_tolerance",
                         value=query_tolerance)
    return np.repeat(tol, 2)


class _Gains(NamedTuple):
    """κ̂, γ̂ (B, 2) and π̂0 (B, 2, n) at the current estimates; ``usable`` (B,)."""

    kappa: FloatArray
    gamma: FloatArray
    pi0: FloatArray
    usable: NDArray[np.bool_]


def _checked_profiles(size: int, n: int, **named: Sequence[ArrayLike]) -> list[FloatArray]:
    """Each of ``named`` stacked to (B, 2, n) float64 copies, refused unless finite and
    non-negative."""
    out = []
    for name, values in named.items():
        arr = np.stack([np.asarray(v, dtype=np.float64) for v in values]).copy()
        if arr.shape != (size, 2, n) or not np.isfinite(arr).all() or (arr < 0).any():
            raise InputError(f"{name} must hold finite, non-negative (2, {n}) profiles",
                             argument=name, value=arr.shape)
        out.append(arr)
    return out


def _setup(starts: _Starts, config: AdaptiveLoopConfig) -> _Loop:
    """The loops' constants and their state at t = 0 (zero filters)."""
    plants, equilibria = starts.plants, starts.equilibria
    size, grid = len(plants), plants[0].grid
    k, g = np.stack([p.k for p in plants]), np.stack([p.g for p in plants])
    decay = np.exp(-grid.cell_integrals(np.stack([p.mu for p in plants])))
    x, k_hat, mu_hat = _checked_profiles(size, grid.n, x0=starts.x0s, k_hat0=starts.k_hat0s,
                                         mu_hat0=starts.mu_hat0s)
    x_next = np.empty_like(x)
    x_next[..., 0] = 0.0
    return _Loop(
        grid=grid, steps=max(1, round(config.horizon / grid.h)), gains=config.gains,
        beta=config.beta, epsilon=config.epsilon, blowup=config.blowup, k=k, g=g, decay=decay,
        bc=1.0 - grid.weights[0] * k[:, :, 0],
        x1star0=np.array([e.x1star0 for e in equilibria]),
        pi=np.stack([np.stack([e.pi01, e.pi02]) for e in equilibria]),
        norm=np.array([[e.x1star0 * e.kappa1, e.x2star0 * e.kappa2] for e in equilibria]),
        x_init=x.copy(), x=x, x_next=x_next, k_hat=k_hat, mu_hat=mu_hat,
        flat_k=k_hat.reshape(2 * size, grid.n), flat_mu=mu_hat.reshape(2 * size, grid.n),
        sigma=np.zeros_like(x), rho=np.zeros_like(x), grad=np.empty_like(x),
        tmp=np.empty_like(x), y=np.empty_like(x))


class _NumpyPath:
    """The steps around ``zeta_hat_fn`` in numpy: the fallback, and the kernels' oracle."""

    def __init__(self, loop: _Loop) -> None:
        self.workspace = _GainsWorkspace(loop.grid, loop.g)

    def gains(self, loop: _Loop, zeta_hat: FloatArray) -> tuple[_Gains, bool]:
        """The gains, and whether every case's ζ̂ and gains are usable."""
        gains = _Gains(*self.workspace(loop.k_hat, loop.mu_hat, zeta_hat))
        return gains, bool(gains.usable.all()) and bool(np.isfinite(zeta_hat).all())

    def control(self, loop: _Loop, gains: _Gains, zeta_hat: FloatArray, status: _Status
                ) -> tuple[FloatArray, FloatArray, NDArray[np.bool_] | None]:
        """û (B,) (eq. ``eq-eta-cont-PDE``), η (B, 2) of the exact π0, and the cases that
        escaped (None when none did)."""
        beta, epsilon, w, tmp = loop.beta, loop.epsilon, loop.grid.weights, loop.tmp
        z1, z2 = zeta_hat[:, 0], zeta_hat[:, 1]
        a_hat = 1.0 / (loop.x1star0 * gains.gamma[:, 1])
        c0 = z2 - a_hat + beta * ((1 + epsilon) * (z2 - z1) - epsilon * a_hat)
        np.multiply(loop.x, gains.pi0, out=tmp)
        p_hat = tmp @ w
        u = (c0 - beta * gains.kappa[:, 0] / gains.gamma[:, 1] / p_hat[:, 0]
             + beta * (1 + epsilon) * gains.gamma[:, 0] / gains.kappa[:, 1] * p_hat[:, 1])
        if not status.all_ok:
            u[~status.ok] = 0.0
        np.multiply(loop.x, loop.pi, out=tmp)
        eta = np.log((tmp @ w) / loop.norm)
        if np.abs(eta).max() < loop.blowup and np.isfinite(u).all():
            return u, eta, None
        return u, eta, ~(np.isfinite(u) & (np.abs(eta) < loop.blowup).all(1))

    def advance(self, loop: _Loop, u: FloatArray, status: _Status, t: float) -> None:
        """One explicit Euler step of the update laws, then of the plant, from t."""
        np.multiply(loop.g, loop.x[:, ::-1], out=loop.tmp)
        loss = loop.tmp @ loop.grid.weights  # ∫ g1 x2, ∫ g2 x1
        loss[:, 1] = 1.0 / loss[:, 1]
        rate = u[:, None] + loss
        if not status.all_ok:
            u[~status.ok], rate[~status.ok] = 0.0, 0.0
        _update_k_hat(loop)
        _update_mu_hat(loop, rate, t)
        _advance_plant(loop, rate, status)
        loop.swap()


def _update_k_hat(loop: _Loop) -> None:
    """eq. ``eq:khat-update``, at the current state, projected onto k̂ ≥ 0."""
    x, tmp, w = loop.x, loop.tmp, loop.grid.weights
    np.multiply(loop.k_hat, x, out=tmp)
    excess = x[..., 0] - tmp @ w
    np.multiply(x, x, out=tmp)
    excess /= 1.0 + tmp @ w
    np.multiply(x, (loop.grid.h * loop.gains.gamma_k * excess)[..., None], out=tmp)
    loop.k_hat += tmp
    np.maximum(loop.k_hat, 0.0, out=loop.k_hat)


def _update_mu_hat(loop: _Loop, rate: FloatArray, t: float) -> None:
    """The filters σ, ρ and eq. ``eq:uhat-update``, projected onto μ̂ ≥ 0; ``rate``
    (B, 2) is ``u + ℓ_i``."""
    x, tmp, grad, h = loop.x, loop.tmp, loop.grad, loop.grid.h
    alpha = loop.gains.alpha
    decay_filter = 1.0 - h * alpha
    _gradient(x, h, grad)
    np.multiply(rate[..., None], x, out=tmp)
    grad += tmp  # r = -(∂a x + rate x)
    loop.sigma *= decay_filter
    np.multiply(x, h, out=tmp)
    loop.sigma += tmp
    loop.rho *= decay_filter
    grad *= h
    loop.rho -= grad
    y = loop.y
    np.multiply(loop.sigma, alpha, out=y)
    y += loop.rho
    y -= x
    np.multiply(loop.x_init, math.exp(-alpha * (t + h)), out=tmp)
    y += tmp
    np.multiply(loop.mu_hat, loop.sigma, out=tmp)
    y -= tmp  # y - μ̂ σ
    np.multiply(loop.sigma, loop.sigma, out=tmp)
    tmp += 1.0
    np.divide(loop.sigma, tmp, out=tmp)
    tmp *= h * loop.gains.gamma_mu
    tmp *= y
    loop.mu_hat += tmp
    np.maximum(loop.mu_hat, 0.0, out=loop.mu_hat)


def _advance_plant(loop: _Loop, rate: FloatArray, status: _Status) -> None:
    """The plant into ``x_next``: exact transport, exponential losses, implicit newborns;
    a stopped case keeps its state."""
    x, x_next = loop.x, loop.x_next
    np.multiply(x[..., :-1], loop.decay, out=x_next[..., 1:])
    x_next[..., 1:] *= np.exp(-loop.grid.h * rate)[..., None]
    x_next[..., 0] = 0.0
    np.multiply(loop.k, x_next, out=loop.tmp)
    x_next[..., 0] = (loop.tmp @ loop.grid.weights) / loop.bc
    if not status.all_ok:
        x_next[~status.ok] = x[~status.ok]


class _CompiledPath:
    """The same steps in the kernels of :mod:`lsbench.control._compiled`, on buffers
    allocated once."""

    def __init__(self, loop: _Loop, kernels: Any) -> None:
        size, h, opts = loop.size, loop.grid.h, loop.gains
        self.kernels = kernels
        self.gains_ = _Gains(np.empty((size, 2)), np.empty((size, 2)), np.empty_like(loop.x),
                             np.ones(size, dtype=bool))
        self.log_n, self.survival = np.empty_like(loop.x), np.empty_like(loop.x)
        self.u, self.eta = np.empty(size), np.empty((size, 2))
        self.escaped = np.zeros(size, dtype=bool)
        self.constants = np.array([h, h * opts.gamma_k, h * opts.gamma_mu, opts.alpha,
                                   1.0 - h * opts.alpha, 0.0])

    def gains(self, loop: _Loop, zeta_hat: FloatArray) -> tuple[_Gains, bool]:
        grid, out = loop.grid, self.gains_
        # Whether every ζ̂ is finite and every case's gains representable.
        good = self.kernels.adaptive_log_survival(loop.mu_hat, zeta_hat, grid.a, grid.interior,
                                                  grid.head, grid.tail, self.log_n, out.usable)
        np.exp(self.log_n, out=self.survival)
        good &= self.kernels.adaptive_gains(loop.k_hat, self.survival, loop.g, grid.interior,
                                            grid.head, grid.tail, grid.moment_weights,
                                            grid.weights, out.pi0, out.kappa, out.gamma,
                                            out.usable)
        return out, good

    def control(self, loop: _Loop, gains: _Gains, zeta_hat: FloatArray, status: _Status
                ) -> tuple[FloatArray, FloatArray, NDArray[np.bool_] | None]:
        inside = self.kernels.adaptive_control(
            loop.x, gains.pi0, loop.pi, loop.grid.weights, zeta_hat, gains.kappa,
            gains.gamma, loop.x1star0, loop.norm, loop.beta, loop.epsilon, loop.blowup,
            status.ok, self.u, self.eta, self.escaped)
        return self.u, self.eta, None if inside else self.escaped

    def advance(self, loop: _Loop, u: FloatArray, status: _Status, t: float) -> None:
        self.constants[5] = math.exp(-loop.gains.alpha * (t + loop.grid.h))
        self.kernels.adaptive_advance(loop.x, loop.x_next, loop.k_hat, loop.mu_hat,
                                      loop.sigma, loop.rho, loop.x_init, loop.k, loop.g,
                                      loop.decay, loop.grid.weights, loop.bc, u, status.ok,
                                      self.constants)
        loop.swap()


def _stop_unusable(loop: _Loop, status: _Status, gains: _Gains, zeta_hat: FloatArray,
                   step: int, t: float) -> None:
    """Fail the cases whose ζ̂ is not finite or whose gains are unusable, and give the
    stopped cases harmless values so the batch's arithmetic stays finite."""
    ok = status.ok
    finite = np.isfinite(zeta_hat).all(axis=1)
    for b in (int(i) for i in np.flatnonzero(ok & ~finite)):
        status.fail(np.array([b]), step, f"at t = {t:.6g}: zeta_hat is {zeta_hat[b].tolist()}")
    for b, why in _unusable(np.flatnonzero(ok & ~gains.usable), loop.k_hat, loop.mu_hat,
                            loop.g, zeta_hat, loop.grid, t).items():
        status.fail(np.array([b]), step, why)
    dead = ~ok
    zeta_hat[dead], gains.kappa[dead], gains.gamma[dead] = 1.0, 1.0, 1.0
    gains.pi0[dead] = 1.0


def _step(loop: _Loop, path: _NumpyPath | _CompiledPath, status: _Status, log: _Log, fn: ZetaHatFn,
          step: int, queries: _Queries, saturate: bool) -> bool:
    """Ask for ζ̂, record, control, and advance to the next step with the applied input
    (``max(û, 0)`` when ``saturate``); False when the run ends here (the horizon reached,
    or every case stopped)."""
    t = step * loop.grid.h
    zeta_hat = queries.zeta_hat(fn, loop, log, status, step == 0 or step in log.record_at)
    log.keep_estimates(step, t, loop, status.ok, zeta_hat)
    gains, good = path.gains(loop, zeta_hat)
    if not good:
        _stop_unusable(loop, status, gains, zeta_hat, step, t)
    u, eta, escaped = path.control(loop, gains, zeta_hat, status)
    # A new array: the compiled path's û buffer is overwritten at the next step, and the
    # numpy path zeroes a stopped case's entry in what it is handed.
    applied = np.maximum(u, 0.0) if saturate else u.copy()
    log.u[step], log.applied[step] = u, applied
    log.eta[step], log.zeta_hat[step] = eta, zeta_hat
    if escaped is not None:
        status.fail(np.flatnonzero(status.ok & escaped), step, f"plant blew up at t = {t:.6g}")
    if step == loop.steps or not status.ok.any():
        return False
    path.advance(loop, applied, status, t)
    return True


def _runs(loop: _Loop, status: _Status, log: _Log, seconds: float,
          actuation: Actuation) -> list[AdaptiveRun]:
    """One :class:`AdaptiveRun` per case, its logs cut at its last good step."""
    n, size, h = loop.grid.n, loop.size, loop.grid.h
    t_all = np.arange(loop.steps + 1, dtype=np.float64) * h
    runs = []
    for b in range(size):
        stop = int(status.end[b]) + 1
        rec = log.recorded[b]
        traj = Trajectory(model="adaptive", actuation=actuation, horizon=loop.steps * h,
                          t=t_all[:stop], u=log.u[:stop, b].copy(),
                          eta=log.eta[:stop, b].copy(), zeta_hat=log.zeta_hat[:stop, b].copy(),
                          failure=status.failure[b])
        runs.append(AdaptiveRun(
            trajectory=traj, k_hat=loop.k_hat[b].copy(), mu_hat=loop.mu_hat[b].copy(),
            recorded_t=np.array([r[0] for r in rec]),
            recorded_k=np.array([r[1] for r in rec]).reshape(-1, 2, n),
            recorded_mu=np.array([r[2] for r in rec]).reshape(-1, 2, n),
            recorded_zeta_hat=np.array([r[3] for r in rec]).reshape(-1, 2),
            seconds=seconds / size, predict_seconds=log.predict_seconds / size,
            applied_u=log.applied[:stop, b].copy(),
        ))
    return runs


def _simulate(starts: _Starts, zeta_hat_fn: ZetaHatFn | None, config: AdaptiveLoopConfig,
              *, compiled: bool) -> list[AdaptiveRun]:
    """:func:`simulate_adaptive_batch` on the kernels (``compiled``, when loaded) or numpy."""
    check_beta_epsilon(config.beta, config.epsilon)
    if config.actuation not in ("saturated", "raw"):
        raise InputError(f"actuation must be 'saturated' or 'raw', got {config.actuation!r}",
                         argument="actuation", value=config.actuation)
    saturate = config.actuation == "saturated"
    tolerance = _row_tolerances(config.query_tolerance, len(starts.plants))
    loop = _setup(starts, config)
    kernels = compiled_kernels() if compiled else None
    path: _NumpyPath | _CompiledPath = (_NumpyPath(loop) if kernels is None
                                        else _CompiledPath(loop, kernels))
    status = _Status.start(loop.size, loop.steps)
    log = _Log.start(loop.size, loop.steps, config.record_steps)
    fn = zeta_hat_fn or _exact
    queries = _Queries(tolerance, kernels)
    start = time.perf_counter()
    with np.errstate(all="ignore"):
        for step in range(loop.steps + 1):
            if not _step(loop, path, status, log, fn, step, queries, saturate):
                break
    return _runs(loop, status, log, time.perf_counter() - start, config.actuation)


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


@dataclass(frozen=True, eq=False)
class AdaptiveCase:
    """One adaptive closed loop to run: a predator–prey ``plant`` at its ``equilibrium``,
    started from ``x0`` (2, n) with the initial estimates ``k_hat0``, ``mu_hat0`` (2, n).
    Compared and hashed by identity: :func:`adaptive_cases` returns the same objects for
    the same options, so a case set can key a cache."""

    name: str
    plant: Plant
    equilibrium: Equilibrium
    x0: FloatArray
    k_hat0: FloatArray
    mu_hat0: FloatArray


def _estimate_seed(seed: int) -> int:
    """The seed of the estimates' draw: a stream independent of the plants' (``seed``)."""
    return int(np.random.SeedSequence([seed, 6]).generate_state(1)[0])


@lru_cache(maxsize=8)
def adaptive_cases(plants: int, estimates: int, seed: int, n: int, A: float = 1.0,
                   u_star_fraction: float = 0.5) -> tuple[AdaptiveCase, ...]:
    """``plants × estimates`` adaptive cases drawn from the paper's family (``sec-adaptive``).

    The plants are the closed-loop task's draws: ``sample_paper_family(2 plants, seed)``
    paired into (prey, predator), each at the setpoint with ``u* = u_star_fraction ·
    min(ζ1, ζ2)`` (Proposition ``prop:steady``) and started from the prey-dominated
    Figure 5 initial condition. Each plant is run from ``estimates`` mismatched initial
    estimates ``(k̂(0), μ̂(0))``: further, independent draws of the family (seeded from
    ``seed`` on their own stream), as :func:`~lsbench.control.scenarios.figure6_estimates`
    draws the Figure 6 case's. Case ``i · estimates + j`` is plant i from estimate j,
    named ``plant-i-estimate-j``.
    """
    for name, value in (("plants", plants), ("estimates", estimates)):
        if value < 1:
            raise InputError(f"{name} must be >= 1, got {value}", argument=name, value=value)
    grid = age_grid(A, n)
    draw = sample_paper_family(2 * plants, seed, grid)
    start = sample_paper_family(2 * plants * estimates, _estimate_seed(seed), grid)
    cases = []
    for i in range(plants):
        pair = slice(2 * i, 2 * i + 2)
        plant = Plant.from_profiles(grid, draw.k[pair][0], draw.mu[pair][0], draw.g[pair][0],
                                    draw.k[pair][1], draw.mu[pair][1], draw.g[pair][1])
        eq = plant.steady_state(_feasible_setpoint(plant, u_star_fraction))
        x0 = figure5_ic(eq, grid)
        for j in range(estimates):
            row = slice(2 * (i * estimates + j), 2 * (i * estimates + j) + 2)
            cases.append(AdaptiveCase(f"plant-{i}-estimate-{j}", plant, eq, x0,
                                      start.k[row].copy(), start.mu[row].copy()))
    return tuple(cases)


def simulate_adaptive_cases(cases: Sequence[AdaptiveCase], zeta_hat_fn: ZetaHatFn | None = None,
                            horizon: float = 25.0, **kwargs: Any) -> list[AdaptiveRun]:
    """:func:`simulate_adaptive_batch` on ``cases``, all of them in one batch (one call of
    ``zeta_hat_fn`` per step covers every case's estimates)."""
    return simulate_adaptive_batch([c.plant for c in cases], [c.equilibrium for c in cases],
                                   [c.x0 for c in cases], [c.k_hat0 for c in cases],
                                   [c.mu_hat0 for c in cases], zeta_hat_fn, horizon, **kwargs)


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
    # The raw actuation: the paper's loop feeds û as computed, and this is its data set
    # (the adaptive-train split the paper's adaptive FNO is fitted to).
    config = AdaptiveLoopConfig(horizon=horizon, gains=gains or AdaptiveGains(),
                                record_steps=[r.ravel() for r in record], actuation="raw")
    runs = _simulate(_Starts(plants, eqs, x0s, kh, mh), zeta_hat_fn, config, compiled=False)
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
