"""Where and with what a result was measured: machine, environment, source commit.

Everything here is read locally (``/proc/cpuinfo``, package metadata, ``git`` on
lsbench's own source tree); nothing touches the network. Like pytest-benchmark's
``machine_info`` and asv's ``machine.json``, the environment is recorded with
every result so that a number can always be traced to the hardware and the
versions that produced it.

The CPU's brand string may be masked by a hypervisor ("Intel(R) Xeon(R) Processor"), and
it is the instruction set that decides a result's last bits: so the environment also
records numpy's SIMD dispatch targets, the BLAS and its kernel architecture, whether
lsbench's compiled kernels ran and numba's target CPU, torch's CPU capability, the
thread counts and the environment variables that change those code paths. What a
process has not loaded it does not load to describe it (torch, numba): those fields are
``None`` until a cell needed them. :func:`isa_summary` puts it on one line.
"""

from __future__ import annotations

import hashlib
import importlib
import json
import math
import os
import platform
import re
import subprocess
import sys
from collections.abc import Iterable, Iterator
from functools import lru_cache
from importlib import metadata
from pathlib import Path
from typing import Any

from pydantic import BaseModel, ConfigDict

__all__ = [
    "Environment",
    "canonical_json",
    "environment",
    "git_commit",
    "isa_summary",
    "lsbench_commit",
    "machine_text",
    "machines",
    "providing_distribution",
    "stable_hash",
]

# A git that hangs (e.g. on a stale lock or a network filesystem) must not hang a run.
_GIT_TIMEOUT_S = 5.0
# Environment variables that change which kernels run, hence a result's last bits.
CODE_PATH_VARIABLES = (
    "LSBENCH_NO_JIT", "NUMBA_CPU_NAME", "NUMBA_CPU_FEATURES", "NUMBA_DISABLE_JIT",
    "NPY_DISABLE_CPU_FEATURES", "NPY_ENABLE_CPU_FEATURES", "OPENBLAS_CORETYPE",
    "MKL_CBWR", "MKL_ENABLE_INSTRUCTIONS", "ONEDNN_MAX_CPU_ISA", "DNNL_MAX_CPU_ISA",
    "ATEN_CPU_CAPABILITY", "OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS",
)
_VALUE_CHARS = 100
_UNPRINTABLE = re.compile(r"[^\x20-\x7e]")
# Fields a process learns as it runs (a cell that imports torch or compiles a kernel):
# records of one machine and run differ in these only, and a board header merges them.
RUNTIME_FIELDS = ("blas", "jit", "numba_cpu", "torch_cpu_capability", "blas_threads",
                  "openmp_threads", "torch_threads")


class Environment(BaseModel):
    """The software and hardware a result was measured on."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    lsbench_version: str
    python: str
    numpy: str
    torch: str | None
    platform: str
    machine: str
    cpu: str
    cpu_count: int
    git_commit: str | None
    # What decides the last bits; None where not recorded (records made before them) or,
    # for numba and torch, where the process had not loaded the library.
    numpy_simd: tuple[str, ...] | None = None
    """numpy's SIMD targets in use: its baseline, then the dispatched ones the CPU has."""
    blas: tuple[str, ...] | None = None
    """Each BLAS loaded: the package shipping it, library, version, kernel architecture."""
    jit: bool | None = None
    """Whether lsbench's compiled kernels ran (False: off or failed; None: none asked)."""
    numba: str | None = None
    """numba's version (installed), whether or not the kernels ran."""
    numba_cpu: str | None = None
    """The CPU numba compiled for (``NUMBA_CPU_NAME``, else LLVM's host CPU)."""
    torch_cpu_capability: str | None = None
    """``torch.backends.cpu.get_cpu_capability()`` (e.g. AVX512, AVX2, DEFAULT)."""
    blas_threads: int | None = None
    openmp_threads: int | None = None
    torch_threads: int | None = None
    solver_threads: int | None = None
    """Threads the solver splits a large batch across: the cores this process may use."""
    code_path_variables: tuple[str, ...] | None = None
    """Those of :data:`CODE_PATH_VARIABLES` that are set, as ``NAME=value``."""


def _package_version(name: str) -> str | None:
    try:
        return metadata.version(name)
    except metadata.PackageNotFoundError:
        return None


def cpu_model() -> str:
    """The CPU's marketing name (``model name`` of ``/proc/cpuinfo`` on Linux)."""
    try:
        text = Path("/proc/cpuinfo").read_text(encoding="utf-8", errors="replace")
    except OSError:
        text = ""
    for line in text.splitlines():
        key, _, value = line.partition(":")
        if key.strip() in ("model name", "Hardware", "Processor") and value.strip():
            return value.strip()
    return platform.processor() or platform.machine() or "unknown"


def git_commit(directory: str | Path | None = None) -> str | None:
    """The commit checked out in ``directory`` (default: the working directory).

    Returns the 40-hex commit, suffixed with ``+dirty`` when tracked files have
    uncommitted changes, or ``None`` outside a repository or without git.
    """
    cwd = Path(directory) if directory is not None else Path.cwd()
    env = {**os.environ, "GIT_OPTIONAL_LOCKS": "0", "GIT_TERMINAL_PROMPT": "0"}

    def git(*args: str) -> str | None:
        try:
            done = subprocess.run(
                ["git", *args], cwd=cwd, env=env, capture_output=True, text=True,
                timeout=_GIT_TIMEOUT_S, check=False,
            )
        except (OSError, subprocess.SubprocessError):
            return None
        return done.stdout.strip() if done.returncode == 0 else None

    commit = git("rev-parse", "--verify", "HEAD")
    if not commit:
        return None
    dirty = git("status", "--porcelain", "--untracked-files=no")
    return f"{commit}+dirty" if dirty else commit


def _source_root() -> Path:
    """The folder above the imported ``lsbench`` package (a checkout's root when
    lsbench is installed editable, ``site-packages`` when installed from a wheel)."""
    # This file is lsbench/storage/provenance.py.
    return Path(__file__).resolve().parent.parent.parent


def lsbench_commit(root: str | Path | None = None) -> str | None:
    """The commit of lsbench's own source tree (``+dirty`` when it has uncommitted
    changes), not the working directory's; ``None`` when lsbench is not imported from a
    git checkout (the record's ``lsbench_version`` then identifies it).

    The tree counts only if its top level holds the imported package, so an installed
    lsbench inside some other repository (a virtualenv in a project) is not misread.
    """
    folder = Path(root) if root is not None else _source_root()
    try:
        done = subprocess.run(["git", "rev-parse", "--show-toplevel"], cwd=folder,
                              env={**os.environ, "GIT_OPTIONAL_LOCKS": "0"},
                              capture_output=True, text=True, timeout=_GIT_TIMEOUT_S,
                              check=False)
    except (OSError, subprocess.SubprocessError):
        return None
    if done.returncode != 0 or Path(done.stdout.strip()).resolve() != folder.resolve():
        return None
    return git_commit(folder)


@lru_cache(maxsize=1)
def _distributions() -> dict[str, list[str]]:
    return dict(metadata.packages_distributions())


@lru_cache(maxsize=256)
def providing_distribution(module: str) -> str | None:
    """``"name version"`` of the installed distribution that ships ``module``, if any.

    A plugin loaded from a local file (``--plugin PATH``) belongs to none: ``None``.
    """
    names = _distributions().get(module.partition(".")[0], [])
    if not names:
        return None
    version = _package_version(names[0])
    return f"{names[0]} {version}" if version else names[0]


def numpy_simd() -> tuple[str, ...] | None:
    """numpy's SIMD targets in use: the baseline it was built for, then the dispatch
    targets this CPU supports (what ``numpy.show_runtime()`` calls ``found``)."""
    umath = None
    for name in ("numpy._core._multiarray_umath", "numpy.core._multiarray_umath"):  # 2.x, 1.x
        try:
            umath = importlib.import_module(name)
            break
        except ImportError:
            continue
    if umath is None:
        return None
    baseline = list(getattr(umath, "__cpu_baseline__", []))
    features = getattr(umath, "__cpu_features__", {})
    found = [t for t in getattr(umath, "__cpu_dispatch__", []) if features.get(t)]
    return tuple(str(t) for t in baseline + found)


def _threadpools() -> list[dict[str, Any]]:
    """threadpoolctl's view of the loaded BLAS and OpenMP libraries (empty without it)."""
    try:
        from threadpoolctl import threadpool_info
    except ImportError:
        return []
    return [dict(pool) for pool in threadpool_info()]


def _owner(path: str) -> str:
    """The package that ships a shared library: ``numpy`` for ``.../numpy.libs/x.so``."""
    parts = Path(path).parts
    if "site-packages" in parts and parts.index("site-packages") + 1 < len(parts):
        top = parts[parts.index("site-packages") + 1]
        return top.removesuffix(".libs")
    return Path(path).name


def _blas(pools: list[dict[str, Any]]) -> tuple[str, ...] | None:
    """Each loaded BLAS as ``"numpy openblas 0.3.31 Haswell"`` (the package that ships it,
    the library, its version and the kernel architecture it picked), sorted: numpy's runs
    numpy's products, scipy's the factorisations. No parentheses, so that the header's
    ``(cores, ...)`` stays one parenthesis."""
    found = set()
    for pool in pools:
        if pool.get("user_api") == "blas":
            parts = [_owner(str(pool.get("filepath") or "")),
                     str(pool.get("internal_api") or pool.get("prefix") or "blas")]
            parts += [str(pool[key]) for key in ("version", "architecture") if pool.get(key)]
            found.add(" ".join(p for p in parts if p))
    return tuple(sorted(found)) or None


def _threads(pools: list[dict[str, Any]], api: str) -> int | None:
    counts = [int(p["num_threads"]) for p in pools
              if p.get("user_api") == api and p.get("num_threads")]
    return max(counts) if counts else None


def jit_ran() -> bool | None:
    """Whether lsbench's compiled kernels ran in this process: True when a kernel module
    is in use, False when ``LSBENCH_NO_JIT`` is set or every one asked for failed, None
    when none was asked for yet (no cell needed one)."""
    from lsbench import jit

    if jit.jit_disabled():
        return False
    states = jit.asked()
    return any(states.values()) if states else None


def numba_cpu() -> str | None:
    """The CPU numba compiles for, if numba is loaded (never imported here: seconds)."""
    numba = sys.modules.get("numba")
    if numba is None:
        return None
    name = getattr(getattr(numba, "config", None), "CPU_NAME", None)
    if name:
        return str(name)
    try:
        from llvmlite import binding

        return str(binding.get_host_cpu_name())
    except Exception:  # a broken llvmlite: numba could not have compiled either
        return None


def _torch_runtime() -> tuple[str | None, int | None]:
    """torch's CPU capability and intra-op threads, if torch is loaded (never imported
    here: a numeric run must not pay for importing it, and its kernels did not run)."""
    torch = sys.modules.get("torch")
    if torch is None:
        return None, None
    try:
        return str(torch.backends.cpu.get_cpu_capability()), int(torch.get_num_threads())
    except Exception:  # an older or partial torch: what it cannot say is not recorded
        return None, None


def usable_cores() -> int:
    """The cores this process may run on (its affinity), else the machine's count."""
    if hasattr(os, "sched_getaffinity"):
        return len(os.sched_getaffinity(0)) or 1
    return os.cpu_count() or 1


def code_path_variables() -> tuple[str, ...]:
    """``NAME=value`` of each :data:`CODE_PATH_VARIABLES` set (printable, bounded)."""
    found = []
    for name in CODE_PATH_VARIABLES:
        if (value := os.environ.get(name)) is not None:
            found.append(f"{name}={_UNPRINTABLE.sub('?', value)[:_VALUE_CHARS]}")
    return tuple(found)


@lru_cache(maxsize=1)
def _static() -> dict[str, Any]:
    """What does not change while a process runs, read once (git, ``/proc``, metadata)."""
    from lsbench._version import __version__

    return {
        "lsbench_version": __version__,
        "python": platform.python_version(),
        "numpy": _package_version("numpy") or "unknown",
        # Read from metadata: a numeric run need not import torch to learn its version.
        "torch": _package_version("torch"),
        "platform": platform.platform(),
        "machine": platform.machine(),
        "cpu": cpu_model(),
        "cpu_count": os.cpu_count() or 1,
        "git_commit": lsbench_commit(),
        "numpy_simd": numpy_simd(),
        "numba": _package_version("numba"),
        "solver_threads": usable_cores(),
        "code_path_variables": code_path_variables(),
    }


def environment() -> Environment:
    """The environment of this process now: read once what cannot change, and each call
    what a cell may have changed (the JIT, torch and numba loaded, the thread pools;
    about a millisecond)."""
    pools = _threadpools()
    capability, torch_threads = _torch_runtime()
    return Environment(
        **_static(), blas=_blas(pools), jit=jit_ran(), numba_cpu=numba_cpu(),
        torch_cpu_capability=capability, blas_threads=_threads(pools, "blas"),
        openmp_threads=_threads(pools, "openmp"), torch_threads=torch_threads,
    )


def _merged(values: Iterable[Any]) -> list[Any]:
    """The distinct known values, in a stable order."""
    return sorted({v for v in values if v is not None}, key=str)


def _shown(values: list[Any], text: Any = str) -> str:
    return "/".join(text(v) for v in values)


def _isa_parts(envs: list[Environment]) -> Iterator[str]:
    e = envs[0]
    if e.numpy_simd:
        yield f"numpy {e.numpy_simd[-1]}"
    if libraries := sorted({lib for x in envs for lib in x.blas or ()}):
        yield " + ".join(libraries)
    if cpus := _merged(x.numba_cpu for x in envs):
        yield f"numba {_shown(cpus)}"
    if caps := _merged(x.torch_cpu_capability for x in envs):
        yield f"torch {_shown(caps)}"
    if jit := _merged(x.jit for x in envs):
        yield "JIT " + _shown(jit, lambda on: "on" if on else "off")
    threads = [(name, _merged(getattr(x, field) for x in envs)) for name, field in (
        ("BLAS", "blas_threads"), ("OpenMP", "openmp_threads"), ("torch", "torch_threads"),
        ("solver", "solver_threads"))]
    if shown := [f"{_shown(counts)} {name}" for name, counts in threads if counts]:
        yield "threads " + ", ".join(shown)
    if e.code_path_variables:
        yield " ".join(e.code_path_variables)


def isa_summary(environments: Iterable[Environment]) -> str:
    """One line of what decides the bits, over the environments of one machine and run
    (e.g. ``numpy X86_V3, numpy openblas 0.3.31 Haswell, numba znver3, torch AVX2, JIT on,
    threads 2 BLAS, 2 solver``); values that differ between them are joined by ``/``.
    Empty for environments recorded before these fields."""
    return ", ".join(_isa_parts(list(environments)))


def machine_text(env: Environment, isa: str) -> str:
    """``AMD EPYC (2 cores, x86_64; numpy X86_V3, ...)``: the CPU's name, and beside it its
    cores and what decides the bits (``isa``, from :func:`machines`; omitted if empty)."""
    inside = f"{env.cpu_count} cores, {env.machine}" + (f"; {isa}" if isa else "")
    return f"{env.cpu} ({inside})"


def machines(environments: Iterable[Environment]) -> list[tuple[Environment, str]]:
    """The distinct machines among ``environments`` (equal but for :data:`RUNTIME_FIELDS`),
    each as one of its environments and the :func:`isa_summary` of all of them."""
    groups: dict[str, list[Environment]] = {}
    for env in set(environments):  # a store's records share a few environments
        static = env.model_dump(mode="json", exclude=set(RUNTIME_FIELDS))
        groups.setdefault(canonical_json(static), []).append(env)
    return [(envs[0], isa_summary(envs)) for _, envs in sorted(groups.items())]


def _normalise(value: Any) -> Any:
    """JSON-ready form with one spelling per value (tuples as lists, floats by repr)."""
    if isinstance(value, BaseModel):
        return _normalise(value.model_dump(mode="json"))
    if isinstance(value, dict):
        return {str(k): _normalise(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_normalise(v) for v in value]
    if isinstance(value, float) and not math.isfinite(value):
        return repr(value)
    if isinstance(value, Path):
        return str(value)
    return value


def canonical_json(value: Any) -> str:
    """A canonical JSON text of ``value``: sorted keys, no whitespace, non-finite floats as text."""
    return json.dumps(_normalise(value), sort_keys=True, separators=(",", ":"),
                      ensure_ascii=False, allow_nan=False)


def stable_hash(value: Any, length: int = 16) -> str:
    """A short SHA-256 hex digest of :func:`canonical_json` (stable across runs and machines)."""
    return hashlib.sha256(canonical_json(value).encode("utf-8")).hexdigest()[:length]
