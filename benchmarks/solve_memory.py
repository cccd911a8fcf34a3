"""Peak memory of ``lsbench solve`` against the batch size B (hardening issue, point 5).

Writes a compressed .npz of B profiles at n = 501 without ever holding it in memory
(the .npy members are streamed into the zip), runs ``lsbench solve --json --out`` on
it in a fresh process, and reports that process's peak RSS. Run:

    .venv/bin/python benchmarks/solve_memory.py 20000 2000000

Memory independent of B means the peak RSS at the largest B is close to the smallest's.
"""

from __future__ import annotations

import json
import subprocess
import sys
import tempfile
import time
import zipfile
from pathlib import Path

import numpy as np

from lsbench.data.families import sample_paper_family
from lsbench.grid import age_grid

N = 501
DISTINCT = 4  # profiles repeated down the batch, within deflate's 32 KiB window


def write_npz(path: Path, batch: int) -> None:
    grid = age_grid(n=N)
    sample = sample_paper_family(DISTINCT, 0, grid)
    with zipfile.ZipFile(path, "w", compression=zipfile.ZIP_DEFLATED) as archive:
        with archive.open("a.npy", "w") as handle:
            np.lib.format.write_array(handle, grid.a)
        for name, rows in (("k", sample.k), ("mu", sample.mu)):
            with archive.open(f"{name}.npy", "w", force_zip64=True) as handle:
                header = {"descr": "<f8", "fortran_order": False, "shape": (batch, N)}
                np.lib.format.write_array_header_1_0(handle, header)
                block = np.ascontiguousarray(np.tile(rows, (1024 // DISTINCT, 1)))
                for start in range(0, batch, len(block)):
                    handle.write(block[: min(len(block), batch - start)].tobytes())


def peak_rss_mib(batch: int, folder: Path) -> tuple[float, float, float]:
    data, out = folder / f"b{batch}.npz", folder / f"z{batch}.npz"
    write_npz(data, batch)
    script = ("import resource, sys; from lsbench.cli import main; code = main(sys.argv[1:]); "
              "print(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss, file=sys.stderr); "
              "sys.exit(code)")
    start = time.perf_counter()
    result = subprocess.run([sys.executable, "-c", script, "solve", str(data), "--json",
                             "--out", str(out)], capture_output=True, text=True, check=True)
    wall = time.perf_counter() - start
    report = json.loads(result.stdout)
    assert report["count"] == batch and report["residual_max"] <= 1e-13
    rss_kib = float(result.stderr.strip().splitlines()[-1])
    return rss_kib / 1024, data.stat().st_size / 2**20, wall


def main() -> None:
    batches = [int(b) for b in sys.argv[1:]] or [20_000, 2_000_000]
    with tempfile.TemporaryDirectory() as tmp:
        for batch in batches:
            rss, size, wall = peak_rss_mib(batch, Path(tmp))
            print(f"B = {batch:>9,}  file {size:7.1f} MiB  peak RSS {rss:7.1f} MiB  "
                  f"wall {wall:6.1f} s")


if __name__ == "__main__":
    main()
