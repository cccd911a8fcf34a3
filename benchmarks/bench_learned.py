"""Figures of the learned approximators: training time, size, inference cost, accuracy per split.

Usage::

    .venv/bin/python benchmarks/bench_learned.py [--budget quick|paper]
        [--approximators fno,deeponet,laplace-mlp] [--option NAME:KEY=VALUE ...]
        [--label TEXT] [--data DIR] [--save DIR] [--json OUT.json]

For each approximator: fit on the ``train`` split of the budget's size (early stopping
on ``val``), then report the wall time of the fit, the parameter count, inference µs per
sample at batch 1 (median of repeated calls) and at batch 1,000 (best of 3; the exact
solver best of 20), and the MAE
and max |e| of ζ̂ on every split. The exact batched solver (:func:`lsbench.lotka_sharpe`)
is timed in the same run, so that the cost of each learned model can be read as a
ratio against it. Timings are wall-clock on whatever else the machine is running.
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

from lsbench.cli.options import parse_options
from lsbench.data.datasets import Dataset, load_split
from lsbench.errors import InputError
from lsbench.learned.training import DEFAULT_BUDGETS
from lsbench.operators import lotka_sharpe
from lsbench.plugins import get_registry

SPLIT_ORDER = ("test", "shifted", "grid-251", "grid-1001", "noisy", "near-critical",
               "adaptive")


def _per_sample_us(fn: Any, batch: int, repeats: int) -> float:
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        fn()
        times.append(time.perf_counter() - start)
    return 1e6 * (min(times) if batch > 1 else statistics.median(times)) / batch


def _splits(data: str | None) -> dict[str, Dataset]:
    out = {}
    for name in SPLIT_ORDER:
        try:
            out[name] = load_split(name, directory=data, splits=get_registry().splits())
        except InputError as exc:  # the adaptive split has no provider yet
            print(f"# skipping split {name}: {exc}", file=sys.stderr)
    return out


def _exact_cost(test: Dataset) -> dict[str, float]:
    one_k, one_mu = test.k[:1], test.mu[:1]
    return {
        "batch1_us": _per_sample_us(lambda: lotka_sharpe(one_k, one_mu, test.a), 1, 200),
        "batch1000_us": _per_sample_us(lambda: lotka_sharpe(test.k, test.mu, test.a),
                                       len(test), 20),
    }


def _scores(model: Any, splits: dict[str, Dataset]) -> dict[str, dict[str, Any]]:
    out: dict[str, dict[str, Any]] = {}
    for name, data in splits.items():
        try:
            error = np.abs(model.predict(data.k, data.mu, data.a) - data.zeta)
        except Exception as exc:  # one failing split must not lose the others
            out[name] = {"error": f"{type(exc).__name__}: {exc}"}
            continue
        out[name] = {"mae": float(error.mean()), "max_abs": float(error.max())}
    return out


def run_one(name: str, options: dict[str, Any], budget: str, splits: dict[str, Dataset],
            data: str | None, save: Path | None, train_size: int | None = None
            ) -> dict[str, Any]:
    registry = get_registry()
    cls = registry.get(name)
    model: Any = registry.create(name, budget=budget, **options)
    size = train_size or getattr(cls, "budgets", DEFAULT_BUDGETS)[budget].train_size
    train = load_split("train", size=size, directory=data, splits=registry.splits())
    val = load_split("val", directory=data, splits=registry.splits())
    start = time.perf_counter()
    model.fit(train, val=val, progress=sys.stderr.isatty())
    fit_s = time.perf_counter() - start
    if save is not None:
        model.save(save / name)
    test = splits["test"]
    history = model.history
    row: dict[str, Any] = {
        "name": name, "options": model.options.model_dump(mode="json"), "budget": budget,
        "train_hash": train.content_hash, "train_size": len(train), "fit_s": fit_s,
        "epochs": len(history.train_loss), "best_epoch": history.best_epoch,
        "train_mse_normalised": history.train_loss[history.best_epoch],
        "val_mse_normalised": history.val_loss[history.best_epoch],
        "parameters": model.parameter_count(),
        "batch1_us": _per_sample_us(lambda: model.predict(test.k[:1], test.mu[:1], test.a),
                                    1, 50),
        "batch1000_us": _per_sample_us(lambda: model.predict(test.k, test.mu, test.a),
                                       len(test), 3),
        "splits": _scores(model, splits),
    }
    return row


def _table(rows: list[dict[str, Any]], exact: dict[str, float], splits: list[str]) -> str:
    head = ["approximator", "fit s", "epochs", "params", "µs/sample b=1", "µs/sample b=1000",
            "× exact (b=1000)"] + [f"{s} MAE / max" for s in splits]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    lines.append("| exact solver | – | – | – | " f"{exact['batch1_us']:.1f} | "
                 f"{exact['batch1000_us']:.2f} | 1 |" + " 0 |" * len(splits))
    for row in rows:
        cells = [row["label"], f"{row['fit_s']:.1f}", str(row["epochs"]),
                 f"{row['parameters']:,}", f"{row['batch1_us']:.0f}",
                 f"{row['batch1000_us']:.1f}",
                 f"{row['batch1000_us'] / exact['batch1000_us']:.2g}"]
        for split in splits:
            score = row["splits"].get(split, {})
            cells.append(f"{score['mae']:.2e} / {score['max_abs']:.2e}" if "mae" in score
                         else str(score.get("error", "–")))
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--budget", choices=["test", "quick", "paper"], default="quick")
    parser.add_argument("--approximators", default="fno,deeponet,laplace-mlp")
    parser.add_argument("--option", action="append", default=[], metavar="NAME:KEY=VALUE")
    parser.add_argument("--label", default="", help="suffix of the row labels")
    parser.add_argument("--data", help="dataset cache directory")
    parser.add_argument("--save", type=Path, help="save each checkpoint under DIR/NAME")
    parser.add_argument("--json", type=Path, help="write the rows as JSON here")
    parser.add_argument("--train-size", type=int, help="override the budget's train size")
    args = parser.parse_args()
    names = [n.strip() for n in args.approximators.split(",") if n.strip()]
    options: dict[str, list[str]] = {name: [] for name in names}
    for item in args.option:
        name, _, pair = item.partition(":")
        options.setdefault(name, []).append(pair)
    splits = _splits(args.data)
    exact = _exact_cost(splits["test"])
    rows = []
    for name in names:
        row = run_one(name, parse_options(options[name]), args.budget, splits, args.data,
                      args.save, args.train_size)
        row["label"] = f"{name} ({args.budget}{', ' + args.label if args.label else ''})"
        rows.append(row)
        print(f"# {row['label']}: fit {row['fit_s']:.1f} s, test MAE "
              f"{row['splits']['test'].get('mae', float('nan')):.3g}", file=sys.stderr)
    print(_table(rows, exact, list(splits)))
    if args.json:
        args.json.write_text(json.dumps({"exact": exact, "rows": rows, "splits": {
            name: {"hash": d.content_hash, "size": len(d)} for name, d in splits.items()},
            "known_splits": get_registry().component_names("split")}, indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
