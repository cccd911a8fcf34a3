"""The main job: sample the paper's families, solve them with `lsbench solve`, print a summary."""

from __future__ import annotations

import tempfile
from pathlib import Path

import numpy as np

from lsbench.cli import main
from lsbench.data.families import sample_paper_family
from lsbench.grid import age_grid


def run() -> int:
    grid = age_grid()
    sample = sample_paper_family(10_000, seed=0, a=grid)
    with tempfile.TemporaryDirectory() as tmp:
        data = Path(tmp) / "paper_families.npz"
        np.savez(data, a=grid.a, k=sample.k, mu=sample.mu)
        print(f"sampled {len(sample.k)} families of the paper (R0 > 1.2) on n = {grid.n} ages")
        return main(["solve", str(data), "--out", str(Path(tmp) / "zeta.npz")])


if __name__ == "__main__":
    raise SystemExit(run())
