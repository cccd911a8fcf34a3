"""``lsbench simulate``: one predator–prey closed loop under the (approximate) controller.

The default approximator is the exact operator; ``--error E1 E2`` injects
``ζ̂_i = ζ_i - e_i`` instead; ``NAME`` (or ``--approximator NAME``, a name or a
configuration label) uses a registered approximator's ``predict``. An infeasible
setpoint, an unusable ζ̂ and a plant that blows up exit with code 2 and one line on
stderr (the trajectory so far is still written).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import TYPE_CHECKING, Any

from lsbench.cli.options import (
    add_approximator_argument,
    add_checkpoint_arguments,
    add_format_argument,
    add_plugin_argument,
    approximator_label,
    check_label_options,
    emit,
    output_format,
    selected_approximator,
)
from lsbench.errors import InputError

if TYPE_CHECKING:
    import numpy as np

    from lsbench.plugins import Registry


__all__ = ["register"]

MODELS = ("reduced", "pde", "adaptive")
# Upper bounds of the options: beyond them a run overflows float64 or never ends.
MAX_HORIZON = 1000.0
MAX_OPTION = 1e6
# The reduced model stops a run once |η_i| reaches this (lsbench.control.reduced).
BLOWUP_ETA = 30.0
_PLOT_SUFFIXES = (".png", ".pdf", ".svg")


def register(subparsers: Any) -> None:
    parser = subparsers.add_parser(
        "simulate",
        help="run one closed loop of the predator–prey controller",
        description="Simulate the predator–prey system under the controller fed with ζ̂ "
        "(exact, exact minus --error, or an approximator's), score its practical "
        "stability, and optionally save the trajectory and a Figure-5-style plot.",
    )
    add_approximator_argument(parser, required=False,
                              what="the approximator whose predict feeds ζ̂ to the controller")
    add_checkpoint_arguments(parser)
    add_plugin_argument(parser)
    parser.add_argument("--error", nargs=2, type=float, metavar=("E1", "E2"),
                        help="inject ζ̂_i = ζ_i - e_i")
    parser.add_argument("--model", choices=MODELS, default="pde",
                        help="reduced: the η-model on the manifold; pde: the age-structured "
                        "PDE; adaptive: the PDE with ζ̂ recomputed online (Section IX, "
                        "sec-adaptive)")
    parser.add_argument("--plant", type=Path, metavar="PLANT.npz",
                        help="a, k1, mu1, g1, k2, mu2, g2 [default: the documented plant]")
    parser.add_argument("--x1star0", type=float, default=None, metavar="X",
                        help="prey newborn setpoint x1*(0) [default: 8.45]")
    parser.add_argument("--eta0", nargs=2, type=float, metavar=("H1", "H2"),
                        help="initial η (reduced model; PDE: start on the manifold)")
    parser.add_argument("--ic", metavar="NAME|FILE.npz", default=None,
                        help="figure5, perturbed, manifold, or an .npz with x1, x2 "
                        "[default: figure5; manifold with --eta0]")
    parser.add_argument("--horizon", type=float, default=25.0, metavar="T",
                        help="simulated time")
    parser.add_argument("--beta", type=float, default=1.0, metavar="B",
                        help="the controller's gain β")
    parser.add_argument("--epsilon", type=float, default=0.1, metavar="EPS",
                        help="the controller's ε")
    parser.add_argument("--saturate", action="store_true",
                        help="apply max(û, 0) instead of û (labelled 'saturated')")
    parser.add_argument("-o", "--out", type=Path, metavar="TRAJ.npz",
                        help="write the trajectory")
    parser.add_argument("--plot", type=Path, metavar="FIG.png", help="plot x1, x2 and u")
    add_format_argument(parser)
    parser.set_defaults(handler=run)


def _zeta_hat_fn(args: argparse.Namespace) -> Any:
    """The approximator's ``predict`` (``None``: exact), with ``--error`` subtracted."""
    import numpy as np

    fn = None
    if args.approximator:
        from lsbench.execution.fitting import checkpoint_leaf
        from lsbench.plugins import get_registry

        registry = get_registry(args.plugins)
        name, label_options, label = approximator_label(args.approximator)
        if args.checkpoint is None:
            approx = registry.create(name, **label_options)
        else:
            folder = label if label_options else registry.get(name).name
            approx = registry.create(name, checkpoint=checkpoint_leaf(
                args.checkpoint, folder, args.checkpoint_seed))
            check_label_options(approx, label_options, args.approximator)
        if not approx.is_fitted:
            raise InputError(f"approximator {args.approximator!r} is not fitted: pass "
                             "--checkpoint DIR", argument="approximator",
                             value=args.approximator)
        fn = approx.predict
    if args.error is None:
        return fn
    from lsbench.operators import lotka_sharpe

    base = fn or lotka_sharpe
    errors = np.array(args.error, dtype=np.float64)

    def shifted(k: np.ndarray, mu: np.ndarray, a: np.ndarray) -> np.ndarray:
        values = np.asarray(base(k, mu, a), dtype=np.float64).reshape(-1, 2)
        return (values - errors).reshape(-1)

    return shifted


def _inputs(args: argparse.Namespace) -> list[tuple[str, Any]]:
    """The files this simulation reads, which no output may replace."""
    ic = args.ic if args.ic is not None and args.ic.endswith(".npz") else None
    return [("--plant", args.plant), ("--ic", ic),
            *(("--plugin", plugin) for plugin in args.plugins)]


def _check_path(path: Path | None, option: str, args: argparse.Namespace,
                suffixes: tuple[str, ...] = ()) -> None:
    from lsbench.cli.outputs import check_output_file

    if path is None:
        return
    other = ("--out", args.out if option == "--plot" else None)
    check_output_file(path, option, inputs=[*_inputs(args), other],
                      folders=[("--checkpoint", args.checkpoint)])
    if not path.parent.is_dir():
        raise InputError(f"{option} {path}: the folder {path.parent} does not exist",
                         argument=option, value=str(path))
    if suffixes and path.suffix.lower() not in suffixes:
        raise InputError(f"{option} {path}: the file name must end in "
                         f"{', '.join(suffixes)}", argument=option, value=str(path))


def _check_bounded(args: argparse.Namespace) -> None:
    import numpy as np

    for option, value in (("--beta", args.beta), ("--epsilon", args.epsilon),
                          ("--x1star0", args.x1star0)):
        if value is not None and not (np.isfinite(value) and abs(value) <= MAX_OPTION):
            raise InputError(f"{option} must be a finite number of magnitude at most "
                             f"{MAX_OPTION:g}, got {value}", argument=option, value=value)
    if not (np.isfinite(args.horizon) and 0 < args.horizon <= MAX_HORIZON):
        raise InputError(f"--horizon must be a finite number in (0, {MAX_HORIZON:g}], got "
                         f"{args.horizon}", argument="horizon", value=args.horizon)
    if args.eta0 is not None and not (np.isfinite(args.eta0).all()
                                      and np.abs(args.eta0).max() < BLOWUP_ETA):
        raise InputError(f"--eta0 must be two finite numbers with |eta| < {BLOWUP_ETA:g} "
                         f"(beyond it the plant has blown up: a species died out or "
                         f"exploded), got {args.eta0}", argument="eta0", value=args.eta0)
    if args.error is not None and not (np.isfinite(args.error).all()
                                       and np.abs(args.error).max() <= MAX_OPTION):
        raise InputError(f"--error must be two finite numbers of magnitude at most "
                         f"{MAX_OPTION:g}, got {args.error}", argument="error",
                         value=args.error)


def _check(args: argparse.Namespace) -> None:
    args.approximator = selected_approximator(args, required=False)
    if args.checkpoint is not None and not args.approximator:
        raise InputError("--checkpoint needs --approximator", argument="checkpoint")
    if args.checkpoint_seed is not None and args.checkpoint is None:
        raise InputError("--checkpoint-seed picks a checkpoint: it needs --checkpoint DIR",
                         argument="--checkpoint-seed", value=args.checkpoint_seed)
    _check_bounded(args)
    _check_path(args.out, "--out", args)
    _check_path(args.plot, "--plot", args, _PLOT_SUFFIXES)
    if args.eta0 is not None and args.ic not in (None, "manifold") and args.model != "reduced":
        raise InputError("--eta0 starts the PDE on the manifold; it conflicts with --ic "
                         f"{args.ic}", argument="eta0", value=args.eta0)


def _initial_state(ic: str, eq: Any, grid: Any, args: argparse.Namespace,
                   registry: Registry) -> np.ndarray:
    """The start ``ic`` (a registered scenario of ``registry``, the ``--plugin`` files
    included, or an .npz file); a scenario that raises or builds an unusable state is a
    one-line error naming the plugin that registered it."""
    from lsbench.control import initial_condition
    from lsbench.errors import LsbenchError

    scenarios = registry.scenarios()
    entry = registry.components["scenario"].get(ic)
    try:
        return initial_condition(ic, eq, grid, eta0=args.eta0, scenarios=scenarios)
    except Exception as exc:
        if entry is None or ic == "random":
            raise  # a file, an unknown name or a built-in parametrised start: as it is
        reason = str(exc) if isinstance(exc, LsbenchError) else (
            f"its builder raised {type(exc).__name__}: {' '.join(str(exc).split())[:200]}")
        raise InputError(f"initial condition {ic!r} of {entry.provider.describe()} is "
                         f"unusable: {reason}", argument="--ic", value=ic) from None


def run(args: argparse.Namespace) -> int:
    _check(args)
    try:
        return _run(args)
    except (OverflowError, FloatingPointError, ZeroDivisionError) as exc:
        raise InputError(f"these options overflow the simulation ({type(exc).__name__}: "
                         f"{exc}); choose smaller values", argument="options",
                         value=None) from None


def _run(args: argparse.Namespace) -> int:
    import numpy as np

    from lsbench.control import (
        DEFAULT_X1STAR0,
        approximate_controller,
        c_star,
        default_plant,
        eta_of_state,
        figure6_estimates,
        load_plant,
        score,
        simulate_adaptive,
        simulate_pde,
        simulate_reduced,
        stability_constants,
    )
    from lsbench.control.trajectory import Actuation
    from lsbench.plugins import get_registry

    plant = load_plant(args.plant) if args.plant else default_plant()
    x1star0 = DEFAULT_X1STAR0 if args.x1star0 is None else args.x1star0
    eq = plant.steady_state(x1star0)
    constants = stability_constants(eq, args.beta, args.epsilon)
    fn = _zeta_hat_fn(args)
    ic = args.ic or ("manifold" if args.eta0 is not None else "figure5")
    x0 = _initial_state(ic, eq, plant.grid, args, get_registry(args.plugins))
    actuation: Actuation = "saturated" if args.saturate else "raw"
    zeta = np.array([eq.zeta1, eq.zeta2])
    zeta_hat = zeta
    if args.model == "adaptive":
        k_hat0, mu_hat0 = figure6_estimates(plant.grid)
        run_ = simulate_adaptive(plant, eq, x0, k_hat0, mu_hat0, fn, args.horizon,
                                 beta=args.beta, epsilon=args.epsilon)
        traj = run_.trajectory
        if traj.zeta_hat is not None and len(traj.zeta_hat):
            zeta_hat = traj.zeta_hat[-1]
    else:
        if fn is not None:
            zeta_hat = np.asarray(fn(np.array(plant.k), np.array(plant.mu), plant.a),
                                  dtype=np.float64).reshape(-1)
        law = approximate_controller(plant, x1star0, zeta_hat, beta=args.beta,
                                     epsilon=args.epsilon)
        if args.model == "reduced":
            eta0 = args.eta0 if args.eta0 is not None else eta_of_state(x0, eq, plant)
            traj = simulate_reduced(eq, law.reduced(eq), eta0, args.horizon,
                                    actuation=actuation)
        else:
            traj = simulate_pde(plant, eq, law, x0, args.horizon, actuation=actuation)
    label = args.approximator or ("exact-minus-error" if args.error else "exact")
    metrics = score(traj, eq, constants, label=label, ic=ic,
                    zeta_hat=(float(zeta_hat[0]), float(zeta_hat[1])), grid=plant.grid)
    delta = float(np.abs(zeta - zeta_hat).sum())
    try:
        certificate = c_star(plant, eq, delta, beta=args.beta, epsilon=args.epsilon,
                             boundary_samples=1024)
        c_value: float | None = certificate.c_star
    except InputError:
        c_value = None
    report = metrics.to_dict()
    report.update({
        "zeta": zeta.tolist(), "zeta_hat": [float(v) for v in zeta_hat], "delta": delta,
        "u_star": eq.u_star, "x1star0": eq.x1star0, "x2star0": eq.x2star0,
        "c_star": c_value,
        "in_theorem_region": None if c_value is None else bool(report["omega_c"] < c_value),
    })
    try:
        _write(traj, eq, args)
    except OSError as exc:
        raise InputError(f"cannot write the output: {exc}", argument="--out/--plot",
                         value=str(args.out or args.plot)) from None
    if output_format(args) == "json":
        print(json.dumps(report))
    else:
        _print_summary(report, args)
    if traj.failure:
        print(f"lsbench simulate: error: {traj.failure}", file=sys.stderr)
        return 2
    return 0


def _write(traj: Any, eq: Any, args: argparse.Namespace) -> None:
    """The trajectory and the plot, each written atomically at exactly its path (np.savez
    would append .npz to another name)."""
    from lsbench.atomic import atomic_path

    if args.out is not None:
        with atomic_path(args.out, suffix=".npz") as tmp:
            traj.save(tmp)
    if args.plot is not None:
        with atomic_path(args.plot, suffix=args.plot.suffix) as tmp:
            _plot(traj, eq, tmp)


def _print_summary(report: dict[str, Any], args: argparse.Namespace) -> None:
    from lsbench.render import Field, Table

    rows = [
        ("model", report["model"]), ("controller", report["label"]),
        ("u*", f"{report['u_star']:.6g}"), ("min u", report["min_u"]),
        ("ultimate bound (max r, last fifth)", report["ultimate_bound"]),
        ("settling time (r <= tol)", report["settling_time"]),
        ("stays in Omega_c", report["stays_in_omega_c"]),
        ("final relative L2 (x1, x2)", report["final_rel_l2"]),
        ("passed", report["passed"]),
    ]
    table = Table(title="", fields=[Field("score", "score"), Field("value", "value")])
    for name, value in rows:
        table.add([name, str(value)], {"score": name, "value": value})
    emit([table], args)


def _plot(traj: Any, eq: Any, path: Path) -> None:
    import matplotlib
    import numpy as np

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 3, figsize=(13, 3.6))
    if traj.x1 is not None:
        extent = (float(traj.t_x[0]), float(traj.t_x[-1]), 0.0, 1.0)
        for ax, x, name in ((axes[0], traj.x1, "x1"), (axes[1], traj.x2, "x2")):
            image = ax.imshow(x.T, origin="lower", aspect="auto", extent=extent, cmap="viridis")
            fig.colorbar(image, ax=ax)
            ax.set(xlabel="t", ylabel="age a / A", title=f"{name}(a, t)")
    else:
        for i, (ax, target) in enumerate(zip(axes[:2], (eq.x1star0, eq.x2star0), strict=True)):
            ax.plot(traj.t, target * np.exp(traj.eta[:, i]))
            ax.axhline(target, ls="--", color="r")
            ax.set(xlabel="t", title=f"x{i + 1}(0, t) on the manifold")
    axes[2].plot(traj.t, traj.u, label="u(t)")
    axes[2].axhline(eq.u_star, ls="--", color="r", label="u*")
    axes[2].axhline(0.0, color="k", lw=0.5)
    axes[2].set(xlabel="t", title=f"dilution u ({traj.actuation})")
    axes[2].legend()
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
