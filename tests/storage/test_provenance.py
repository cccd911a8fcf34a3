"""A record's environment says what decides its last bits, and the board headers print it.

numpy's SIMD dispatch, the BLAS kernels, the compiled solver (numba's target CPU), torch's
CPU capability and the thread counts decide a result's last bits; the CPU's brand string
does not, and a hypervisor may mask it. Records written before these fields parse as
before, with the fields ``None``.
"""

from __future__ import annotations

import json
import os
import re
import subprocess
import sys
from datetime import UTC, datetime
from importlib import metadata
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from threadpoolctl import threadpool_info

from lsbench.render import md_escape
from lsbench.report.contributed import hardware
from lsbench.report.html import _hardware
from lsbench.report.publish import _environments
from lsbench.storage.exchange import read_results_file
from lsbench.storage.provenance import (
    RUNTIME_FIELDS,
    Environment,
    code_path_variables,
    environment,
    isa_summary,
    machines,
)
from lsbench.storage.records import (
    CellInfo,
    Metric,
    MetricRecord,
    Provenance,
    ResultsFile,
    parse_record,
)

NEW_FIELDS = ("numpy_simd", "blas", "jit", "numba", "numba_cpu", "torch_cpu_capability",
              "blas_threads", "openmp_threads", "torch_threads", "solver_threads",
              "code_path_variables")
CELL: dict[str, Any] = dict(suite="quick", task="accuracy", task_version="1",
                            approximator="newton", approximator_version="1",
                            approximator_kind="numeric", options_hash="ab",
                            dataset_hash="cd" * 8, seed=0)
# A masked brand string, as a cloud machine's: only the ISA fields tell machines apart.
MASKED: dict[str, Any] = dict(lsbench_version="0.1.0", python="3.11.7", numpy="2.4.6",
                              torch="2.13.0+cpu", platform="Linux-6.18-x86_64",
                              machine="x86_64", cpu="Intel(R) Xeon(R) Processor", cpu_count=2,
                              git_commit=None)


def _record(env: Environment) -> MetricRecord:
    provenance = Provenance(environment=env, options={"seed": 0},
                            key_inputs={"fit": None, "max_cases": None,
                                        "task": {"name": "accuracy"}},
                            timestamp=datetime(2026, 1, 2, tzinfo=UTC), wall_time_s=0.5)
    return MetricRecord(cell=CellInfo(**CELL), provenance=provenance,
                        metric=Metric(name="mae", value=1e-9, unit="1/time", split="test"))


def _avx512(**runtime: Any) -> Environment:
    fields = dict(numpy_simd=("X86_V2", "X86_V3", "X86_V4"),
                  blas=("numpy openblas 0.3.31 SkylakeX",), numba="0.68.1", solver_threads=2,
                  code_path_variables=())
    return Environment(**MASKED, **{**fields, **runtime})


def _in_a_fresh_process(code: str, **env: str) -> dict[str, Any]:
    """``environment()`` of a new interpreter after ``code``, as JSON."""
    script = f"{code}\nfrom lsbench.storage.provenance import environment\n" \
             "print(environment().model_dump_json())"
    variables = {k: v for k, v in os.environ.items() if k != "LSBENCH_NO_JIT"} | env
    done = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True,
                          env=variables, timeout=300, check=True)
    result: dict[str, Any] = json.loads(done.stdout.strip().splitlines()[-1])
    return result


# -- what the environment records ------------------------------------------------------


def test_the_environment_names_numpy_simd_blas_and_threads(
        capsys: pytest.CaptureFixture[str]) -> None:
    env = environment()
    np.show_runtime()
    shown = capsys.readouterr().out
    assert env.numpy_simd, "numpy reports at least its baseline"
    assert all(f"'{target}'" in shown for target in env.numpy_simd), (env.numpy_simd, shown)
    blas = [p for p in threadpool_info() if p["user_api"] == "blas"]
    assert env.blas_threads == max(p["num_threads"] for p in blas)
    (numpy_blas,) = [p for p in blas if "numpy" in Path(p["filepath"]).parts[-2]]
    assert env.blas is not None and (f"numpy {numpy_blas['internal_api']} "
                                     f"{numpy_blas['version']}") in " + ".join(env.blas)
    assert env.solver_threads == len(os.sched_getaffinity(0))
    assert env.numba == metadata.version("numba")


def test_a_numeric_process_imports_neither_torch_nor_numba_to_describe_itself() -> None:
    env = _in_a_fresh_process(
        "import sys\nfrom lsbench.storage.provenance import environment\nenvironment()\n"
        "assert 'torch' not in sys.modules and 'numba' not in sys.modules, 'imported'")
    assert env["torch_cpu_capability"] is None and env["torch_threads"] is None
    assert env["numba_cpu"] is None
    assert env["jit"] is None  # no kernel was asked for: none ran
    assert env["numba"] == metadata.version("numba")  # read from metadata, cheaply


def test_the_jit_switched_off_is_recorded_as_off() -> None:
    env = _in_a_fresh_process(
        "import numpy as np\nfrom lsbench.operators import lotka_sharpe\n"
        "lotka_sharpe(np.full((3, 101), 2.0), np.zeros((3, 101)), np.linspace(0, 1, 101))",
        LSBENCH_NO_JIT="1")
    assert env["jit"] is False and env["numba_cpu"] is None
    assert "LSBENCH_NO_JIT=1" in env["code_path_variables"]


def test_loaded_kernels_and_torch_are_recorded_with_their_isa() -> None:
    import torch
    from llvmlite import binding

    env = _in_a_fresh_process(
        # A thread count set in that process, not this one's: the test runner's workers
        # and their environment may set another.
        "import numpy as np, torch\ntorch.set_num_threads(3)\n"
        "from lsbench.operators import lotka_sharpe\n"
        "lotka_sharpe(np.full((3, 101), 2.0), np.zeros((3, 101)), np.linspace(0, 1, 101))",
        LSBENCH_NO_JIT="0")
    assert env["jit"] is True
    assert env["numba_cpu"] == (os.environ.get("NUMBA_CPU_NAME") or binding.get_host_cpu_name())
    assert env["torch_cpu_capability"] == torch.backends.cpu.get_cpu_capability()
    assert env["torch_threads"] == 3


def test_variables_that_change_the_code_paths_are_recorded(
        monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("MKL_CBWR", "COMPATIBLE")
    monkeypatch.setenv("ONEDNN_MAX_CPU_ISA", "SSE41\x1b[31m")
    monkeypatch.delenv("NUMBA_CPU_NAME", raising=False)
    found = code_path_variables()
    assert "MKL_CBWR=COMPATIBLE" in found
    assert "ONEDNN_MAX_CPU_ISA=SSE41?[31m" in found  # a control character made inert
    assert not any(v.startswith("NUMBA_CPU_NAME=") for v in found)


# -- old records -----------------------------------------------------------------------


def test_a_record_without_the_new_fields_still_parses(tmp_path: Path) -> None:
    data = json.loads(_record(environment()).model_dump_json())
    for name in NEW_FIELDS:
        del data["provenance"]["environment"][name]
    old = parse_record(data)
    assert all(getattr(old.provenance.environment, name) is None for name in NEW_FIELDS)
    # An imported results.json is parsed strictly: old and new environments both pass.
    path = tmp_path / "results.json"
    new = _record(_avx512(jit=True, numba_cpu="skylake-avx512"))
    path.write_text(json.dumps({"suite": "quick", "records": [
        data, json.loads(new.model_dump_json())]}))
    parsed = read_results_file(path)
    assert parsed.records[1] == new and parsed.records[0] == old


def test_a_committed_board_read_as_old_records_prints_its_header_as_before() -> None:
    path = Path(__file__).resolve().parents[2] / "leaderboards" / "quick" / "results.json"
    data = json.loads(path.read_text(encoding="utf-8"))
    for record in data["records"]:  # as written before these fields (a no-op on old files)
        for name in NEW_FIELDS:
            record["provenance"]["environment"].pop(name, None)
    old = ResultsFile.model_validate(data).records
    lines = _environments(old)
    assert len(lines) == len({r.provenance.environment for r in old}) >= 1
    e = old[0].provenance.environment
    assert any(line.startswith(f"- {md_escape(e.cpu)} ({e.cpu_count} cores, "
                               f"{md_escape(e.machine)}), ") for line in lines), lines


# -- the board headers -----------------------------------------------------------------


def test_the_board_headers_print_the_isa_beside_the_cpu_in_one_line() -> None:
    records = [_record(_avx512(jit=True, numba_cpu="skylake-avx512",
                               torch_cpu_capability="AVX512", blas_threads=2,
                               torch_threads=2))]
    isa = ("numpy X86_V4, numpy openblas 0.3.31 SkylakeX, numba skylake-avx512, torch AVX512, "
           "JIT on, threads 2 BLAS, 2 torch, 2 solver")
    (markdown,) = _environments(records)
    assert markdown.startswith(
        f"- Intel(R) Xeon(R) Processor (2 cores, x86\\_64; {md_escape(isa)}), ")
    assert "numpy X86\\_V4, " in markdown
    assert "\n" not in markdown
    html_text = _hardware(records)
    assert f"<li>Intel(R) Xeon(R) Processor (2 cores, x86_64; {isa}), " in html_text
    assert hardware(records) == f"Intel(R) Xeon(R) Processor (2 cores, x86_64; {isa})"
    # One parenthesis after the name (what the tutorial's check masks as the machine).
    live = hardware([_record(environment())])
    assert re.fullmatch(r"[^|]*\(\d+ cores, [^)]*\)", live), live


def test_one_machine_is_one_header_line_whatever_its_cells_loaded() -> None:
    # A numeric cell (no torch, no kernel asked) and a learned one of the same run.
    numeric = _avx512(blas_threads=2)
    learned = _avx512(jit=True, numba_cpu="skylake-avx512", torch_cpu_capability="AVX512",
                      blas_threads=2, openmp_threads=2, torch_threads=2,
                      blas=("numpy openblas 0.3.31 SkylakeX", "scipy openblas 0.3.30 SkylakeX"))
    off = _avx512(jit=False, blas_threads=2)  # the same store resumed with LSBENCH_NO_JIT=1
    (line,) = _environments([_record(numeric), _record(learned), _record(off)])
    assert "torch AVX512, JIT off/on," in line
    assert "numpy openblas 0.3.31 SkylakeX + scipy openblas 0.3.30 SkylakeX, numba" in line
    other = Environment(**{**_avx512().model_dump(), "numpy_simd": ("X86_V2", "X86_V3"),
                           "blas": ("numpy openblas 0.3.31 Haswell",)})
    assert len(_environments([_record(numeric), _record(other)])) == 2
    assert [isa for _, isa in machines([numeric, learned])] == [isa_summary([numeric, learned])]
    assert set(RUNTIME_FIELDS) <= set(NEW_FIELDS)


def test_header_values_are_escaped_as_the_rest_of_the_header() -> None:
    hostile = _avx512(numba_cpu="<b>|x*", jit=True)
    (markdown,) = _environments([_record(hostile)])
    assert "numba &lt;b&gt;\\|x\\*" in markdown
    assert "numba &lt;b&gt;|x*" in _hardware([_record(hostile)])
