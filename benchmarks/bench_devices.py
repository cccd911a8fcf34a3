"""Training time per epoch and inference throughput of the learned approximators, per device.

Usage::

    .venv/bin/python benchmarks/bench_devices.py [--approximators fno,deeponet,laplace-mlp]
        [--train-size 256] [--epochs 2] [--json OUT.json]

For each approximator (the paper's architecture) and each device present (the CPU, and
CUDA where torch finds it): seconds per training epoch (the fit's wall time over its
epochs, at ``--train-size`` families) and predict throughput at batch 1 (median of
repeated calls) and batch 10,000 (best of 2). GPU figures read as ratios against the
CPU row of the same run.
"""

from __future__ import annotations

import argparse
import json
import statistics
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from lsbench.data.families import sample_paper_family
from lsbench.grid import age_grid
from lsbench.operators import lotka_sharpe
from lsbench.plugins import get_registry


@dataclass(frozen=True)
class _Set:
    a: np.ndarray
    k: np.ndarray
    mu: np.ndarray
    zeta: np.ndarray
    content_hash: str


def _devices() -> list[str]:
    import torch

    return ["cpu", "cuda"] if torch.cuda.is_available() else ["cpu"]


def _throughput(model: Any, data: _Set, batch: int, repeats: int) -> float:
    index = np.arange(batch) % data.k.shape[0]
    k, mu = data.k[index], data.mu[index]
    model.predict(k, mu, data.a)  # warm-up (CUDA kernels, caches)
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        model.predict(k, mu, data.a)
        times.append(time.perf_counter() - start)
    best = statistics.median(times) if batch == 1 else min(times)
    return batch / best


def measure(name: str, device: str, train: _Set, epochs: int) -> dict[str, Any]:
    model: Any = get_registry().create(name, budget="test", epochs=epochs, device=device)
    start = time.perf_counter()
    model.fit(train)
    fit_s = time.perf_counter() - start
    ran = len(model.history.train_loss) if model.history else epochs
    return {"approximator": name, "device": model.device_name,
            "epoch_s": fit_s / max(ran, 1), "train_size": len(train.zeta),
            "batch1_per_s": _throughput(model, train, 1, 50),
            "batch10000_per_s": _throughput(model, train, 10_000, 2)}


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--approximators", default="fno,deeponet,laplace-mlp")
    parser.add_argument("--train-size", type=int, default=256)
    parser.add_argument("--epochs", type=int, default=2)
    parser.add_argument("--json", type=Path)
    args = parser.parse_args()
    grid = age_grid()
    draw = sample_paper_family(args.train_size, 0, grid)
    train = _Set(grid.a, draw.k, draw.mu, lotka_sharpe(draw.k, draw.mu, grid), "devices")
    rows = [measure(name.strip(), device, train, args.epochs)
            for name in args.approximators.split(",") for device in _devices()]
    print(f"| approximator | device | s / epoch ({args.train_size} families) | "
          "batch 1 (1/s) | batch 10,000 (1/s) | × CPU (10,000) |")
    print("|---|---|---|---|---|---|")
    cpu = {r["approximator"]: r for r in rows if r["device"] == "cpu"}
    for r in rows:
        ratio = r["batch10000_per_s"] / cpu[r["approximator"]]["batch10000_per_s"]
        print(f"| {r['approximator']} | {r['device']} | {r['epoch_s']:.3g} | "
              f"{r['batch1_per_s']:.3g} | {r['batch10000_per_s']:.3g} | {ratio:.3g} |")
    if args.json:
        args.json.write_text(json.dumps(rows, indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
