"""The compiled small-batch kernel against the numpy small-batch path and the general path.

:mod:`lsbench._compiled` runs the algorithm of :mod:`lsbench._small_batch` in two numba
kernels. Both paths and the general path (the oracle) must agree to rounding, the kernel
must defer exactly the samples for which the numpy path hands its batch back,
``LSBENCH_NO_JIT=1`` must give the numpy path, and numba's on-disk cache must spare a
second process the compile.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numba
import numpy as np
import pytest

from lsbench import _compiled, _small_batch, operators
from lsbench.data.families import sample_paper_family
from lsbench.grid import age_grid
from lsbench.operators import RESIDUAL_TOL, _solve_lotka_sharpe_general, lotka_sharpe

GRID = age_grid()
SAMPLE = sample_paper_family(600, seed=11, a=GRID)
CONST = operators._small_batch_grid(GRID)
EPS = float(np.finfo(np.float64).eps)
# The kernel and BLAS sum the 501 terms of each moment in different orders: F differs by a
# few ulps, ζ by that over F'(ζ) = -T; see test_operators_small_batch for the spread.
ZETA_RTOL = 64 * EPS
# Newton stops at |F - 1| <= tol / 4, not at rounding: where a step lands near that line,
# one path takes one step more. Both roots are certified; the small-batch tests allow this.
STOP_RTOL = 2e-14


def _rows(batch: int) -> tuple[np.ndarray, np.ndarray]:
    return np.ascontiguousarray(SAMPLE.k[:batch]), np.ascontiguousarray(SAMPLE.mu[:batch])


def _numpy_small(k: np.ndarray, mu: np.ndarray) -> tuple[np.ndarray, ...] | None:
    with np.errstate(invalid="ignore", over="ignore"):
        return _small_batch.solve(k, mu, CONST, RESIDUAL_TOL, operators._second_order_start)


def test_numba_compiles_the_kernel_under_this_numpy() -> None:
    # Fails, rather than falling back in silence, when the pinned numba cannot compile
    # against the installed numpy.
    assert numba.__version__ == "0.68.1"
    assert operators._compiled_solve() is _compiled.solve, operators.jit_unavailable()


@pytest.mark.parametrize("batch", [1, 2, 3, 100, 600])
def test_paper_families_match_the_numpy_path_and_the_oracle(batch: int) -> None:
    k, mu = _rows(batch)
    found = _compiled.solve(k, mu, CONST, RESIDUAL_TOL)
    numpy_found = _numpy_small(k, mu)
    assert not found[3].any() and numpy_found is not None
    oracle = _solve_lotka_sharpe_general(k, mu, GRID)
    for reference in (numpy_found, (oracle.zeta, oracle.R0, oracle.residual)):
        zeta, r0, bound = reference
        scale = np.maximum(1.0, np.abs(zeta))
        assert np.max(np.abs(found[0] - zeta) / scale) <= ZETA_RTOL
        assert np.allclose(found[1], r0, rtol=16 * EPS, atol=0)
        assert np.max(np.abs(found[2] - bound)) <= 1e-15
    assert np.all(found[2] <= RESIDUAL_TOL)
    assert found[0].dtype == found[1].dtype == found[2].dtype == np.float64


def test_a_sample_gets_the_same_root_alone_and_in_a_batch() -> None:
    # Blocks of four share the moment product, the remainder is summed one sample at a
    # time; the lanes are the same, so a root does not depend on its neighbours, and a
    # chunked solve is the same to the bit as a one-shot one.
    k, mu = _rows(9)
    together = _compiled.solve(k, mu, CONST, RESIDUAL_TOL)
    for i in range(9):
        alone = _compiled.solve(k[i : i + 1], mu[i : i + 1], CONST, RESIDUAL_TOL)
        for j in range(3):
            assert alone[j][0] == together[j][i]
    shifted = _compiled.solve(k[3:], mu[3:], CONST, RESIDUAL_TOL)
    assert np.array_equal(shifted[0], together[0][3:])


@pytest.mark.parametrize("batch", [1, 2, 100])
@pytest.mark.parametrize(
    ("k0", "m"),
    [(40.0, 0.0), (0.01, 3.0), (1e-3, 0.0), (1.0, 0.0), (0.9, 0.0), (5.0, 0.3), (150.0, 0.0)],
)
def test_edge_cases_are_deferred_as_the_numpy_path_hands_them_back(
    batch: int, k0: float, m: float
) -> None:
    # Large |ζ| (re-expansion), R0 < 1 and R0 = 1, alone and among paper families.
    k, mu = _rows(batch)
    k, mu = k.copy(), mu.copy()
    k[-1], mu[-1] = k0, m
    found = _compiled.solve(k, mu, CONST, RESIDUAL_TOL)
    numpy_found = _numpy_small(k, mu)
    # Only the edge sample can be deferred; the numpy path hands back its whole batch.
    assert not found[3][:-1].any()
    assert found[3][-1] == (numpy_found is None)
    oracle = _solve_lotka_sharpe_general(k, mu, GRID)
    scale = np.maximum(1.0, np.abs(oracle.zeta))
    kept = ~found[3]
    assert np.max(np.abs(found[0] - oracle.zeta)[kept] / scale[kept], initial=0.0) <= STOP_RTOL
    solution = operators.solve_lotka_sharpe(k, mu, GRID.a)
    assert solution.iterations == oracle.iterations
    assert np.max(np.abs(solution.zeta - oracle.zeta) / scale) <= STOP_RTOL
    assert np.all(solution.residual <= RESIDUAL_TOL)


@pytest.mark.parametrize("batch", [1, 2, 100])
@pytest.mark.parametrize(
    ("what", "index", "value"),
    [("k", 17, -0.02), ("mu", 300, -1e-9), ("k", 3, np.nan), ("mu", 9, np.nan),
     ("k", 250, np.inf), ("mu", 500, np.inf), ("mu", 0, -np.inf),
     ("k", slice(None), 1e308), ("mu", slice(None), 1e308), ("k", slice(None), 0.0)],
)
def test_bad_values_make_the_kernel_defer(
    batch: int, what: str, index: int | slice, value: float
) -> None:
    # The general path then words the error; test_operators_small_batch checks the words.
    k, mu = _rows(batch)
    k, mu = k.copy(), mu.copy()
    (k if what == "k" else mu)[-1, index] = value
    defer = _compiled.solve(k, mu, CONST, RESIDUAL_TOL)[3]
    assert defer[-1] and not defer[:-1].any()


def test_read_only_inputs_use_the_one_compiled_signature() -> None:
    k, mu = _rows(3)
    k, mu = k.copy(), mu.copy()
    writable = _compiled.solve(k, mu, CONST, RESIDUAL_TOL)
    k.setflags(write=False)
    mu.setflags(write=False)
    read_only = _compiled.solve(k, mu, CONST, RESIDUAL_TOL)
    assert np.array_equal(writable[0], read_only[0])
    assert len(_compiled._roots.signatures) == len(_compiled._log_survival.signatures) == 1


def test_the_newton_plugin_and_the_loops_reach_the_kernel(monkeypatch: pytest.MonkeyPatch) -> None:
    from lsbench_plugins.newton import Newton

    calls: list[int] = []

    def counted(k: np.ndarray, *args: object) -> object:
        calls.append(k.shape[0])
        return _compiled.solve(k, *args)  # type: ignore[arg-type]

    monkeypatch.setattr(operators, "_compiled_solve", lambda: counted)
    newton = Newton()
    for batch in (1, 2):
        k, mu = _rows(batch)
        zeta = newton.predict(k, mu, GRID.a)
        assert np.allclose(zeta, _solve_lotka_sharpe_general(k, mu, GRID).zeta, rtol=1e-13)
    # The closed loop's species pair and the adaptive loop pass the grid itself.
    lotka_sharpe(SAMPLE.k[:2], SAMPLE.mu[:2], GRID)
    assert calls == [1, 2, 2]


def _run(code: str, **env: str) -> dict[str, object]:
    environment = {**os.environ, **env}
    out = subprocess.run([sys.executable, "-c", code], check=True, capture_output=True,
                         text=True, env=environment).stdout
    return dict(json.loads(out.splitlines()[-1]))


_PROBE = """
import json, sys
import numpy as np
from lsbench import operators
from lsbench.data.families import sample_paper_family
from lsbench.grid import age_grid
grid = age_grid()
sample = sample_paper_family(600, seed=11, a=grid)
zeta = [operators.lotka_sharpe(sample.k[:b], sample.mu[:b], grid.a).tolist() for b in (1, 2, 100)]
out = {"zeta": zeta, "numba": "numba" in sys.modules,
       "jit": operators._compiled_solve() is not None}
if out["jit"]:
    from lsbench import _compiled
    out["stats"] = _compiled.cache_stats()
print(json.dumps(out))
"""


def test_no_jit_environment_variable_gives_the_numpy_path(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    result = _run(_PROBE, LSBENCH_NO_JIT="1")
    assert result["jit"] is False and result["numba"] is False
    zeta = result["zeta"]
    assert isinstance(zeta, list)
    compiled = [lotka_sharpe(SAMPLE.k[:b], SAMPLE.mu[:b], GRID.a) for b in (1, 2, 100)]
    monkeypatch.setattr(operators, "_compiled_solve", lambda: None)
    for values, batch, with_jit in zip(zeta, (1, 2, 100), compiled, strict=True):
        numpy_path = lotka_sharpe(SAMPLE.k[:batch], SAMPLE.mu[:batch], GRID.a)
        assert np.array_equal(np.array(values), numpy_path)
        assert np.max(np.abs(with_jit - numpy_path) / np.maximum(1, np.abs(numpy_path))) \
            <= ZETA_RTOL


def test_a_second_process_loads_the_kernel_from_the_cache(tmp_path: Path) -> None:
    # NUMBA_CACHE_DIR is numba's first cache locator: an empty folder forces a compile.
    cold = _run(_PROBE, NUMBA_CACHE_DIR=str(tmp_path))
    warm = _run(_PROBE, NUMBA_CACHE_DIR=str(tmp_path))
    assert cold["jit"] is True and warm["jit"] is True
    cold_stats, warm_stats = cold["stats"], warm["stats"]
    assert isinstance(cold_stats, dict) and isinstance(warm_stats, dict)
    for kernel in ("log_survival", "roots"):
        assert cold_stats[kernel]["misses"] == 1 and cold_stats[kernel]["hits"] == 0
        assert warm_stats[kernel]["misses"] == 0 and warm_stats[kernel]["hits"] == 1
    assert any(tmp_path.rglob("*.nbi")) and any(tmp_path.rglob("*.nbc"))
    assert warm["zeta"] == cold["zeta"]


def test_unaligned_buffers_take_the_kernel_too() -> None:
    # Buffers unpickled out of band (as Dask sends them) may be unaligned.
    k = SAMPLE.k[:2]
    raw = np.zeros(k.nbytes + 1, dtype=np.uint8)
    raw[1:] = np.frombuffer(k.tobytes(), dtype=np.uint8)
    unaligned = np.frombuffer(raw.data, dtype=np.float64, offset=1).reshape(k.shape)
    assert not unaligned.flags.aligned
    assert np.array_equal(lotka_sharpe(unaligned, SAMPLE.mu[:2], GRID.a),
                          lotka_sharpe(k, SAMPLE.mu[:2], GRID.a))
