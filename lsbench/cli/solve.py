"""``lsbench solve DATA.npz``: the exact Lotka–Sharpe operator on a user's profiles."""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path
from typing import TYPE_CHECKING, Any

from lsbench.cli.options import add_format_argument, emit
from lsbench.errors import InputError

if TYPE_CHECKING:
    import numpy as np

    from lsbench.render import Table


__all__ = ["register"]


def register(subparsers: Any) -> None:
    parser = subparsers.add_parser(
        "solve",
        help="solve the Lotka–Sharpe condition for profiles in an .npz file",
        description="Read a (n,), k and mu ((n,) or (B, n)) from DATA.npz, compute ζ and R0 "
        "with the exact batched solver, and print a summary. Large files are read and "
        "solved in chunks of rows, so memory does not grow with B.",
    )
    parser.add_argument("data", type=Path, metavar="DATA.npz",
                        help="arrays a (n,), k and mu ((n,) or (B, n))")
    parser.add_argument("-o", "--out", type=Path, metavar="OUT.npz",
                        help="write zeta and R0 here")
    add_format_argument(parser, default="a text summary; table, md, csv: its fields as a "
                        "table; json: one JSON object")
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


def summary_table(report: dict[str, Any]) -> Table:
    """``--format table|md|csv``: the summary's fields, one row each."""
    from lsbench.render import fields_table

    return fields_table(f"{report['count']} profiles on n = {report['n']} ages", report)


def _check_out(path: Path | None, data: Path) -> None:
    """Refuse an --out the solve could not write, or that is its input, before solving."""
    from lsbench.cli.outputs import check_output_file

    if path is None:
        return
    check_output_file(path, "--out", inputs=[("DATA.npz", data)])
    if not path.parent.is_dir():
        raise InputError(f"--out {path}: the folder {path.parent} does not exist",
                         argument="--out", value=str(path))


def solve_chunked(path: Path, chunk_bytes: int | None = None) -> tuple[
        np.ndarray, np.ndarray, np.ndarray, np.ndarray, float]:
    """``a``, ζ, R0 and the residual bounds of every profile of ``path``, solved chunk by
    chunk (memory independent of B); the float is the solver's wall time in seconds."""
    import numpy as np

    from lsbench.data.npz import CHUNK_BYTES, iter_profiles
    from lsbench.operators import solve_lotka_sharpe

    a, shape, chunks = iter_profiles(path, chunk_bytes or CHUNK_BYTES)
    rows = shape[0] if shape else 1
    zeta, r0, residual = (np.empty(rows, dtype=np.float64) for _ in range(3))
    seconds = 0.0
    for start, k, mu in chunks:
        stop = start + k.shape[0]
        began = time.perf_counter()
        try:
            solution = solve_lotka_sharpe(k, mu, a)
        except InputError as exc:
            raise InputError(f"{path}: in profiles {start}..{stop - 1}: {exc}",
                             argument=exc.argument, value=exc.value,
                             where=f"{path}, profiles {start}..{stop - 1}") from None
        seconds += time.perf_counter() - began
        zeta[start:stop], r0[start:stop] = solution.zeta, solution.R0
        residual[start:stop] = solution.residual
    if not shape:
        return a, zeta.reshape(()), r0.reshape(()), residual.reshape(()), seconds
    return a, zeta, r0, residual, seconds


def run(args: argparse.Namespace) -> int:
    import numpy as np

    _check_out(args.out, args.data)
    a, zeta_all, r0_all, residual, seconds = solve_chunked(args.data)
    zeta = np.atleast_1d(zeta_all)
    report = summary(zeta, np.atleast_1d(r0_all), np.atleast_1d(residual), seconds,
                     int(a.size))
    if args.out is not None:
        from lsbench.atomic import atomic_path

        try:
            # At exactly --out (np.savez would append .npz to another name), atomically.
            with atomic_path(args.out, suffix=".npz") as tmp:
                np.savez(tmp, zeta=zeta_all, R0=r0_all)
        except OSError as exc:
            raise InputError(f"cannot write --out {args.out}: {exc.strerror or exc}",
                             argument="--out", value=str(args.out)) from None
        report["out"] = str(args.out)
    if args.format == "json":
        print(json.dumps(report, sort_keys=True))
    elif args.format is not None:
        emit([summary_table(report)], args)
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
