"""``lsbench solve DATA.npz``: the exact Lotka–Sharpe operator on a user's profiles."""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    import numpy as np




__all__ = ["register"]


def register(subparsers: Any) -> None:
    parser = subparsers.add_parser(
        "solve",
        help="solve the Lotka–Sharpe condition for profiles in an .npz file",
        description="Read a (n,), k and mu ((n,) or (B, n)) from DATA.npz, compute ζ and R0 "
        "with the exact batched solver, and print a summary.",
    )
    parser.add_argument("data", type=Path, metavar="DATA.npz",
                        help="arrays a (n,), k and mu ((n,) or (B, n))")
    parser.add_argument("--out", type=Path, metavar="OUT.npz", help="write zeta and R0 here")
    parser.add_argument("--json", action="store_true", help="print the summary as JSON")
    parser.set_defaults(handler=run)


def summary(
    zeta: np.ndarray, r0: np.ndarray, residual: np.ndarray, seconds: float, n: int
) -> dict[str, Any]:
    """Summary statistics of one solve on ``n`` ages; ``seconds`` is the solver's wall time."""
    import numpy as np

    count = int(zeta.size)
    return {
        "count": count,
        "n": n,
        "zeta_min": float(np.min(zeta)),
        "zeta_max": float(np.max(zeta)),
        "zeta_mean": float(np.mean(zeta)),
        "declining": int(np.sum(zeta < 0)),
        "R0_min": float(np.min(r0)),
        "R0_max": float(np.max(r0)),
        "residual_max": float(np.max(residual)),
        "seconds": seconds,
        "us_per_sample": 1e6 * seconds / count,
    }


def run(args: argparse.Namespace) -> int:
    import numpy as np

    from lsbench.cli.npz import load_profiles
    from lsbench.operators import solve_lotka_sharpe

    a, k, mu = load_profiles(args.data)
    start = time.perf_counter()
    solution = solve_lotka_sharpe(k, mu, a)
    seconds = time.perf_counter() - start
    zeta = np.atleast_1d(solution.zeta)
    report = summary(zeta, np.atleast_1d(solution.R0), np.atleast_1d(solution.residual), seconds,
                     int(a.size))
    if args.out is not None:
        np.savez(args.out, zeta=solution.zeta, R0=solution.R0)
        report["out"] = str(args.out)
    if args.json:
        print(json.dumps(report, sort_keys=True))
    else:
        print(
            f"solved {report['count']} profiles on n = {report['n']} ages in "
            f"{seconds * 1e3:.2f} ms ({report['us_per_sample']:.2f} µs per sample)\n"
            f"  ζ in [{report['zeta_min']:.6g}, {report['zeta_max']:.6g}], "
            f"mean {report['zeta_mean']:.6g}; {report['declining']} declining (ζ < 0)\n"
            f"  R0 in [{report['R0_min']:.6g}, {report['R0_max']:.6g}]; "
            f"max |F(ζ) - 1| <= {report['residual_max']:.2g}"
        )
        if args.out is not None:
            print(f"  wrote zeta and R0 to {args.out}")
    return 0
