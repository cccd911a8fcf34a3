"""lsbench's wrapper around a torch network at batch 1: ``predict`` against a bare forward.

Usage::

    .venv/bin/python benchmarks/bench_predict_overhead.py
        [--approximators fno,deeponet,laplace-mlp,neuralop-fno] [--repeats 300]
        [--json OUT.json]

For each learned approximator (at its default architecture, fitted for one epoch on 64
families: latency does not depend on the weights' values), one case of the test split on
the 501-point grid is timed four ways, interleaved call by call so that a load on the
machine slows all alike, each under ``torch.inference_mode()`` on one intra-op thread:

- ``network``: the network alone, ``model(*inputs)`` on inputs already encoded, cast and
  placed;
- ``forward``: the bare forward of the whole approximator on float64 torch profiles
  (the plugin's ``_encode``, the cast, the network, the de-normalisation and the
  offset): everything ``predict`` computes, without lsbench's wrapper;
- ``predict``: ``approximator.predict(k, mu, a)`` on numpy float64 profiles: the
  forward plus the wrapper (validation of the profiles and the grid, the copies in and
  out of numpy, inference mode, the thread setting);
- ``forward, 2 threads``: the forward on two intra-op threads, which says whether one
  thread (what ``predict`` uses up to ``lsbench.learned.base.SMALL_BATCH`` rows) is the
  faster choice at batch 1. It runs in a phase of its own: a second thread leaves
  OpenMP workers spinning after its call, which would slow whichever call came next.

It prints, per approximator, the median over the repeats of the per-round ratios
``predict / forward`` (the wrapper's overhead, budget 1.5) and ``predict / network``
(the wrapper and the plugin's encoding together: for approximators whose features cost
as much as their network, such as laplace-mlp's exact Laplace features, this is well
above the wrapper's), their 25th-75th percentiles, the median times, and the median of
``forward, 2 threads / forward``. It exits 1 when a ``predict / forward`` median is
above 1.5. Wall-clock on whatever else the machine runs: the ratios, taken within a
round, move much less with the load than the times do.
"""

from __future__ import annotations

import argparse
import importlib
import importlib.util
import json
import sys
import time
from collections.abc import Callable
from typing import Any

import numpy as np

BUDGET = 1.5


def _fitted(name: str) -> Any:
    from lsbench.data.datasets import load_split
    from lsbench.plugins import get_registry

    registry = get_registry()
    splits = registry.splits()
    train = load_split("train", size=64, seed=0, splits=splits)
    approximator = _class(registry, name)(budget="test", epochs=1)
    return approximator.fit(train), load_split("test", size=8, seed=0, splits=splits)


def _class(registry: Any, name: str) -> Any:
    """The approximator class ``name``; a built-in plugin newer than the installed entry
    points (an editable install not yet refreshed) is read from its module."""
    from lsbench.errors import InputError

    try:
        return registry.get(name)
    except InputError:
        module = importlib.import_module("lsbench_plugins." + name.replace("-", "_"))
        found: list[Any] = []
        module.register_approximators(register=found.append)
        return found[0]


def _time(fn: Callable[[], object]) -> float:
    start = time.perf_counter()
    fn()
    return time.perf_counter() - start


def _measure(name: str, repeats: int) -> dict[str, Any]:
    import torch

    from lsbench.grid import as_grid
    from lsbench.learned.features import as_tensor
    from lsbench.learned.training import torch_threads

    approximator, test = _fitted(name)
    k, mu, a = test.k[:1], test.mu[:1], test.a
    grid = as_grid(a)
    model = approximator._require_fitted()
    k_t, mu_t = as_tensor(k), as_tensor(mu)
    inputs, _ = approximator._encode(k_t, mu_t, grid)
    cast = approximator._cast(inputs)

    def network() -> object:
        with torch.inference_mode(), torch_threads(1):
            return model(*cast)

    def forward_on(threads: int) -> Callable[[], object]:
        def forward() -> object:
            with torch.inference_mode(), torch_threads(threads):
                return approximator._forward(k_t, mu_t, grid)
        return forward

    def predict() -> object:
        return approximator.predict(k, mu, a)

    with torch.inference_mode():
        bare = approximator._forward(k_t, mu_t, grid).numpy()
    # The forward is the computation predict wraps: the two agree to rounding.
    agree = float(np.max(np.abs(approximator.predict(k, mu, a) - bare)))
    t = _interleaved({"network": network, "forward": forward_on(1), "predict": predict},
                     repeats)
    two = _interleaved({"forward, 2 threads": forward_on(2), "forward, 1 thread":
                        forward_on(1)}, repeats)
    over_forward = t["predict"] / t["forward"]
    over_network = t["predict"] / t["network"]
    return {
        "approximator": name,
        "median_s": {label: float(np.median(v)) for label, v in (t | two).items()},
        "overhead": float(np.median(over_forward)),
        "overhead_q25_q75": [float(q) for q in np.quantile(over_forward, [0.25, 0.75])],
        "over_network": float(np.median(over_network)),
        "over_network_q25_q75": [float(q) for q in np.quantile(over_network, [0.25, 0.75])],
        "two_threads_over_one": float(np.median(two["forward, 2 threads"]
                                                / two["forward, 1 thread"])),
        "predict_minus_forward_max_abs": agree,
        "repeats": repeats,
    }


def _interleaved(calls: dict[str, Callable[[], object]], repeats: int
                 ) -> dict[str, np.ndarray]:
    """Each call's times over ``repeats`` rounds, one call of each per round, after a
    warm-up (caches, first-call allocations)."""
    for fn in calls.values():
        for _ in range(5):
            fn()
    times: dict[str, list[float]] = {label: [] for label in calls}
    for _ in range(repeats):
        for label, fn in calls.items():
            times[label].append(_time(fn))
    return {label: np.asarray(v) for label, v in times.items()}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--approximators", default="fno,deeponet,laplace-mlp,neuralop-fno")
    parser.add_argument("--repeats", type=int, default=300)
    parser.add_argument("--json", metavar="OUT.json")
    args = parser.parse_args(argv)
    results = []
    for name in args.approximators.split(","):
        if name == "neuralop-fno" and importlib.util.find_spec("neuralop") is None:
            print(f"{name}: skipped (pip install 'lsbench[neuralop]')")
            continue
        r = _measure(name, args.repeats)
        results.append(r)
        m = r["median_s"]
        low, high = r["overhead_q25_q75"]
        n_low, n_high = r["over_network_q25_q75"]
        print(f"{name}: predict / forward {r['overhead']:.2f} [{low:.2f}, {high:.2f}] "
              f"(budget {BUDGET}); predict / network {r['over_network']:.2f} "
              f"[{n_low:.2f}, {n_high:.2f}]; medians: network {1e3 * m['network']:.3f} ms, "
              f"forward {1e3 * m['forward']:.3f} ms, predict {1e3 * m['predict']:.3f} ms; "
              f"forward on 2 threads / 1 thread {r['two_threads_over_one']:.2f}")
    if args.json:
        with open(args.json, "w", encoding="utf-8") as out:
            json.dump(results, out, indent=2)
    return 1 if any(r["overhead"] > BUDGET for r in results) else 0


if __name__ == "__main__":
    sys.exit(main())
