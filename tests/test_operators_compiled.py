"""The compiled kernel against the numpy path of the Lotka–Sharpe solve, its oracle.

:mod:`lsbench._compiled` runs the numpy path's algorithm in two numba kernels. The two
must agree within the stated tolerance (never to the bit: they sum in other orders),
the kernel must defer exactly the samples the numpy path's first expansion cannot
certify, ``LSBENCH_NO_JIT=1`` must give the numpy path, and numba's on-disk cache must
spare a second process the compile. That a sample's bits do not depend on its batch is
``tests/test_operators_determinism.py``. The kernel is imported here directly, so these
tests run under ``LSBENCH_NO_JIT=1`` too; the loader's answer is checked on its own.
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
from oracles import solve_lotka_sharpe_numpy

from lsbench import _compiled, jit, operators
from lsbench.data.families import sample_paper_family
from lsbench.grid import age_grid
from lsbench.operators import RESIDUAL_TOL, lotka_sharpe

GRID = age_grid()
SAMPLE = sample_paper_family(600, seed=11, a=GRID)
CONST = operators._solver_constants(GRID)
# Both roots are certified to |F(ζ) - 1| <= 1e-13 and |F'(ζ)| = κ >= 0.2 on the paper's
# families (tests/test_operators_determinism.py checks it), so they lie within
# 2e-13 / 0.2 = 1e-12 of each other; in practice a few ulps of F over κ apart.
ZETA_ATOL = 1e-12


def _rows(batch: int) -> tuple[np.ndarray, np.ndarray]:
    return np.ascontiguousarray(SAMPLE.k[:batch]), np.ascontiguousarray(SAMPLE.mu[:batch])


@pytest.fixture(autouse=True)
def kernel_in_use(monkeypatch: pytest.MonkeyPatch) -> None:
    """``solve_lotka_sharpe`` runs the kernel in every test, whatever LSBENCH_NO_JIT says."""
    monkeypatch.setattr(operators, "_compiled_solve", lambda: _compiled.solve)


def test_numba_compiles_the_kernel_under_this_numpy() -> None:
    # Fails, rather than falling back in silence, when the pinned numba cannot compile
    # against the installed numpy.
    assert numba.__version__ == "0.68.1"
    loaded = jit.kernels("lsbench._compiled")
    if jit.jit_disabled():
        assert loaded is None and jit.unavailable("lsbench._compiled") == "LSBENCH_NO_JIT is set"
    else:
        assert loaded is _compiled, jit.unavailable("lsbench._compiled")


@pytest.mark.parametrize("batch", [1, 2, 3, 100, 600])
def test_paper_families_match_the_numpy_path(batch: int) -> None:
    k, mu = _rows(batch)
    found = _compiled.solve(k, mu, CONST, RESIDUAL_TOL)
    assert not found[3].any()
    oracle = solve_lotka_sharpe_numpy(k, mu, GRID)
    assert np.max(np.abs(found[0] - oracle.zeta)) <= ZETA_ATOL
    # R0 = ν_0, a sum of 501 positive terms in another order: a few ulps apart.
    assert np.allclose(found[1], oracle.R0, rtol=1e-13, atol=0)
    assert np.all(found[2] <= RESIDUAL_TOL) and np.all(oracle.residual <= RESIDUAL_TOL)
    assert found[0].dtype == found[1].dtype == found[2].dtype == np.float64


def test_the_kernels_start_is_the_numpy_start() -> None:
    # _compiled._start transcribes operators._second_order_start for one sample; math.log
    # and numpy's log may differ by an ulp, so the two agree to rounding.
    k, mu = _rows(600)
    k = np.concatenate([k, np.full((3, GRID.n), 40.0), np.full((1, GRID.n), 0.01)])
    mu = np.concatenate([mu, np.zeros((3, GRID.n)), np.full((1, GRID.n), 3.0)])
    nu, _ = operators._maternity_moments(k, mu, CONST)
    numpy_start = operators._second_order_start(nu, GRID)
    kernel_start = np.array([_compiled._start.py_func(*row[:3], CONST.c) for row in nu])
    assert np.allclose(kernel_start, numpy_start, rtol=1e-14, atol=1e-300)


@pytest.mark.parametrize("batch", [1, 2, 100])
@pytest.mark.parametrize(
    ("k0", "m"),
    [(40.0, 0.0), (0.01, 3.0), (1e-3, 0.0), (1.0, 0.0), (0.9, 0.0), (5.0, 0.3), (150.0, 0.0)],
)
def test_edge_cases_are_deferred_as_the_numpy_path_re_expands_them(
    batch: int, k0: float, m: float
) -> None:
    # Large |ζ| (re-expansion), R0 < 1 and R0 = 1, alone and among paper families.
    k, mu = _rows(batch)
    k, mu = k.copy(), mu.copy()
    k[-1], mu[-1] = k0, m
    found = _compiled.solve(k, mu, CONST, RESIDUAL_TOL)
    # Only the edge sample can be deferred: exactly when the numpy path's first
    # expansion cannot certify it either.
    assert not found[3][:-1].any()
    edge = solve_lotka_sharpe_numpy(k[-1:], mu[-1:], GRID)
    assert found[3][-1] == (edge.iterations > 1)
    oracle = solve_lotka_sharpe_numpy(k, mu, GRID)
    kept = ~found[3]
    assert np.max(np.abs(found[0] - oracle.zeta)[kept], initial=0.0) <= ZETA_ATOL
    solution = operators.solve_lotka_sharpe(k, mu, GRID.a)
    assert solution.iterations == oracle.iterations
    # A deferred sample is solved by the numpy path itself: the same bits.
    assert np.array_equal(solution.zeta[~kept], oracle.zeta[~kept])
    # κ = |F'(ζ)| falls like 1 / ζ for the large roots: the tolerance scales with |ζ|.
    scale = np.maximum(1.0, np.abs(oracle.zeta))
    assert np.max(np.abs(solution.zeta - oracle.zeta) / scale) <= ZETA_ATOL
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
    # The numpy path then words the error; test_operators.py checks the words.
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
        assert np.allclose(zeta, solve_lotka_sharpe_numpy(k, mu, GRID).zeta, rtol=1e-13)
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
    sys.path.insert(0, TESTS)
    from jitkit import cache_stats
    out["stats"] = cache_stats()
print(json.dumps(out))
""".replace("TESTS", repr(str(Path(__file__).resolve().parent)))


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
        # The numpy path in another process on this machine: the same bits.
        assert np.array_equal(np.array(values), numpy_path)
        assert np.max(np.abs(with_jit - numpy_path)) <= ZETA_ATOL


@pytest.mark.slow  # whole runs in worker processes: `make test-slow`, in CI
def test_a_second_process_loads_the_kernel_from_the_cache(tmp_path: Path) -> None:
    # NUMBA_CACHE_DIR is numba's first cache locator: an empty folder forces a compile.
    cold = _run(_PROBE, NUMBA_CACHE_DIR=str(tmp_path), LSBENCH_NO_JIT="0")
    warm = _run(_PROBE, NUMBA_CACHE_DIR=str(tmp_path), LSBENCH_NO_JIT="0")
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
