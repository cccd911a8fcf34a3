"""Where and with what a result was measured: machine, environment, source commit.

Everything here is read locally (``/proc/cpuinfo``, package metadata, ``git`` on
lsbench's own source tree); nothing touches the network. Like pytest-benchmark's
``machine_info`` and asv's ``machine.json``, the environment is recorded with
every result so that a number can always be traced to the hardware and the
versions that produced it.
"""

from __future__ import annotations

import hashlib
import json
import math
import os
import platform
import subprocess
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
    "lsbench_commit",
    "providing_distribution",
    "stable_hash",
]

# A git that hangs (e.g. on a stale lock or a network filesystem) must not hang a run.
_GIT_TIMEOUT_S = 5.0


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
    import lsbench

    return Path(lsbench.__file__).resolve().parent.parent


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


@lru_cache(maxsize=1)
def environment() -> Environment:
    """The environment of this process, read once (the commit of lsbench's own source)."""
    from lsbench import __version__

    return Environment(
        lsbench_version=__version__,
        python=platform.python_version(),
        numpy=_package_version("numpy") or "unknown",
        # Read from metadata: importing torch only to learn its version costs seconds.
        torch=_package_version("torch"),
        platform=platform.platform(),
        machine=platform.machine(),
        cpu=cpu_model(),
        cpu_count=os.cpu_count() or 1,
        git_commit=lsbench_commit(),
    )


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
