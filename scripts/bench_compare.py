"""Compare the headline benchmarks of a BASE commit and the working tree, in one run.

Usage::

    .venv/bin/python scripts/bench_compare.py BASE [--rounds 3] [--bench FILE ...]
        [--threshold 0.2] [--keep DIR]

BASE is checked out in a temporary ``git worktree`` and imported from there
(``PYTHONPATH``; the virtual environment is shared, and the installed plugins are
shadowed by BASE's through a ``lsbench_plugins`` link). The benchmark files are always
the working tree's, so both sides run the same measurements. pytest-benchmark runs and
saves each side (``--benchmark-json``, ``--benchmark-storage``); its ``compare``
command prints the detailed table of the last round. Exit status 1 when any figure
is more than ``threshold`` slower in the working tree.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
HEADLINE = "benchmarks/test_bench_headline.py"


def _git(*args: str) -> str:
    return subprocess.run(["git", "-C", str(ROOT), *args], check=True, capture_output=True,
                          text=True).stdout.strip()


def _import_env(tree: Path, links: Path) -> dict[str, str]:
    """An environment that imports lsbench and lsbench_plugins from ``tree``, ahead of the
    editable install (its finder comes after ``PYTHONPATH`` on ``sys.meta_path``)."""
    links.mkdir()
    (links / "lsbench_plugins").symlink_to(tree / "plugins", target_is_directory=True)
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join([str(tree), str(links)])
    return env


def _checkout(base: str, scratch: Path) -> dict[str, str]:
    """BASE in a worktree under ``scratch``; the environment that imports it."""
    tree = scratch / "base"
    _git("worktree", "add", "--detach", "--quiet", str(tree), base)
    return _import_env(tree, scratch / "base-path")


def _run(side: str, env: dict[str, str], benches: list[str], out: Path,
         storage: Path) -> dict[str, float]:
    """One pytest-benchmark run of ``benches``; returns the median (s) per benchmark."""
    # -P: the current directory (this tree) must not shadow BASE on sys.path.
    command = [sys.executable, "-P", "-m", "pytest", *benches, "-q", "-p", "no:cacheprovider",
               "--benchmark-only", "--benchmark-enable", f"--benchmark-json={out}",
               f"--benchmark-storage=file://{storage}", f"--benchmark-save={side}",
               "--benchmark-quiet", "-o", "addopts="]
    done = subprocess.run(command, cwd=ROOT, env=env, capture_output=True, text=True)
    if done.returncode == 0 and side == "base" and not out.exists():
        raise SystemExit("the base run wrote no results")
    if done.returncode != 0:
        sys.stderr.write(done.stdout[-4000:] + done.stderr[-4000:])
        raise SystemExit(f"the {side} benchmarks failed (exit {done.returncode})")
    data = json.loads(out.read_text())
    return {b["fullname"].split("::", 1)[-1]: b["stats"]["median"] for b in data["benchmarks"]}


def _table(base: list[dict[str, float]], new: list[dict[str, float]], threshold: float
           ) -> tuple[list[str], bool]:
    # pytest-benchmark compares saved runs column by column but has no notion of
    # interleaved rounds or of a per-benchmark ratio with a threshold: written here.
    names = sorted(set().union(*base) & set().union(*new))
    lines = [f"{'benchmark':48s} {'BASE':>12s} {'tree':>12s} {'tree/BASE':>10s}"]
    slower = False
    for name in names:
        b = statistics.median(r[name] for r in base if name in r)
        n = statistics.median(r[name] for r in new if name in r)
        ratio = n / b
        flag = ""
        if ratio > 1 + threshold:
            flag, slower = f"  SLOWER by {100 * (ratio - 1):.0f} %", True
        lines.append(f"{name:48s} {_fmt(b):>12s} {_fmt(n):>12s} {ratio:10.3f}{flag}")
    return lines, slower


def _fmt(seconds: float) -> str:
    for unit, scale in (("s", 1.0), ("ms", 1e-3), ("µs", 1e-6)):
        if seconds >= scale:
            return f"{seconds / scale:.3g} {unit}"
    return f"{seconds / 1e-9:.3g} ns"


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("base", help="commit (or branch) to compare against")
    parser.add_argument("--rounds", type=int, default=3, help="interleaved rounds per side")
    parser.add_argument("--bench", action="append", help=f"benchmark file (default {HEADLINE})")
    parser.add_argument("--threshold", type=float, default=0.2)
    parser.add_argument("--keep", type=Path, help="keep the saved runs in this directory")
    args = parser.parse_args()
    benches = args.bench or [HEADLINE]
    commit = _git("rev-parse", "--verify", f"{args.base}^{{commit}}")
    with tempfile.TemporaryDirectory(prefix="bench-compare-") as tmp:
        scratch = Path(tmp)
        storage = args.keep or scratch / "storage"
        try:
            base_env = _checkout(commit, scratch)
            tree_env = _import_env(ROOT, scratch / "tree-path")
            base_runs, tree_runs = [], []
            for r in range(args.rounds):
                # Interleaved, so that a change in machine load hits both sides alike.
                base_runs.append(_run("base", base_env, benches, scratch / f"b{r}.json",
                                      storage))
                tree_runs.append(_run("tree", tree_env, benches, scratch / f"t{r}.json",
                                      storage))
                print(f"# round {r + 1}/{args.rounds} done", file=sys.stderr)
        finally:
            _git("worktree", "remove", "--force", str(scratch / "base"))
        subprocess.run([sys.executable, "-m", "pytest_benchmark.cli", "compare",
                        str(scratch / f"b{args.rounds - 1}.json"),
                        str(scratch / f"t{args.rounds - 1}.json"),
                        "--columns=min,median,max", "--group-by=name"], check=False)
        lines, slower = _table(base_runs, tree_runs, args.threshold)
    print(f"\nBASE {commit[:12]} against the working tree; medians over {args.rounds} "
          f"interleaved rounds:")
    print("\n".join(lines))
    if slower:
        print(f"\nat least one figure is more than {100 * args.threshold:.0f} % slower")
    return 1 if slower else 0


if __name__ == "__main__":
    raise SystemExit(main())
