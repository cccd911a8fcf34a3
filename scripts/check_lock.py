"""Check a lock file (``requirements/lock.txt``) against pyproject.toml; exit 1 on a problem.

Usage::

    python3.11 scripts/check_lock.py [LOCK] [--wheels DIR]
    python3.11 scripts/check_lock.py --dev-tools     # the dev extra's names, unpinned
    VENV/bin/python scripts/check_lock.py --installed  # VENV's versions against the lock

What it holds the lock to, one line per problem on stderr:

- no CUDA: no ``nvidia-*``, ``cuda-*`` or ``triton`` package, and torch is a ``+cpu``
  build whose only hash is the one of the CPU wheel in ``--wheels`` (the machines' local
  wheel folder, /opt/wheels) when that wheel is there;
- every pinned package carries at least one ``--hash`` (pip's ``--require-hashes``);
- every requirement of pyproject.toml (core and every extra) is in it, and each dev tool
  at exactly the version the dev extra pins.

Standard library only (tomllib, re), so that ``make lock`` runs it before any venv exists.
"""

from __future__ import annotations

import argparse
import hashlib
import re
import sys
import tomllib
from dataclasses import dataclass, field
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
CUDA_PACKAGE = re.compile(r"^(nvidia-.*|cuda-.*|triton)$")
_NAME = re.compile(r"^\s*([A-Za-z0-9][A-Za-z0-9._-]*)")
_PIN = re.compile(r"^([A-Za-z0-9][A-Za-z0-9._-]*)==(\S+?)(?:\s*;.*)?\s*\\?\s*$")
_HASH = re.compile(r"--hash=sha256:([0-9a-f]{64})")


def canonical(name: str) -> str:
    """The PEP 503 form of a distribution name."""
    return re.sub(r"[-_.]+", "-", name).lower()


@dataclass
class Pin:
    version: str
    hashes: list[str] = field(default_factory=list)


def read_lock(text: str) -> dict[str, Pin]:
    """Package name (canonical) -> its pinned version and hashes, from pip-style lock text."""
    pins: dict[str, Pin] = {}
    current: Pin | None = None
    for line in text.splitlines():
        stripped = line.strip()
        if not stripped or stripped.startswith("#"):
            continue
        match = _PIN.match(line)
        if match:
            current = pins.setdefault(canonical(match[1]), Pin(match[2]))
            continue
        if current is not None and line[:1].isspace():
            current.hashes.extend(_HASH.findall(line))
    return pins


def requirements(pyproject: dict) -> tuple[set[str], dict[str, str | None]]:
    """The names pyproject.toml requires (core and every extra, itself left out), and the
    dev extra's pins (name -> the exact version, None where it is not ``==``)."""
    project = pyproject["project"]
    own = canonical(project["name"])
    extras: dict[str, list[str]] = project.get("optional-dependencies", {})
    names: set[str] = set()
    listed = [*project.get("dependencies", []), *(r for extra in extras.values() for r in extra)]
    for requirement in listed:
        match = _NAME.match(requirement)
        if match and canonical(match[1]) != own:
            names.add(canonical(match[1]))
    dev: dict[str, str | None] = {}
    for requirement in extras.get("dev", []):
        exact = re.match(r"^\s*([A-Za-z0-9][A-Za-z0-9._-]*)\s*==\s*([^\s;,*]+)\s*$",
                         requirement)
        match = exact or _NAME.match(requirement)
        if match:
            dev[canonical(match[1])] = exact[2] if exact else None
    return names, dev


def problems(pins: dict[str, Pin], pyproject: dict, wheels: Path | None) -> list[str]:
    """Every way the lock breaks the rules of the module docstring; empty when it holds."""
    found = [f"{name}=={pin.version}: a CUDA package (only CPU builds are locked)"
             for name, pin in sorted(pins.items()) if CUDA_PACKAGE.match(name)]
    found += [f"{name}=={pin.version}: no --hash (pip --require-hashes refuses it)"
              for name, pin in sorted(pins.items()) if not pin.hashes]
    torch = pins.get("torch")
    if torch is not None:
        if not torch.version.endswith("+cpu"):
            found.append(f"torch=={torch.version}: not a +cpu build (the index's torch is "
                         "CUDA's; lock from the local wheel folder)")
        local = sorted(wheels.glob(f"torch-{torch.version}-*.whl")) if wheels else []
        if local:
            expected = {hashlib.sha256(p.read_bytes()).hexdigest() for p in local}
            if set(torch.hashes) != expected:
                found.append(f"torch=={torch.version}: hashes {sorted(torch.hashes)} are not "
                             f"those of {', '.join(str(p) for p in local)}")
    names, dev = requirements(pyproject)
    found += [f"{name}: required by pyproject.toml, missing from the lock"
              for name in sorted(names - pins.keys())]
    found += [f"{name}: a dev tool, not pinned exactly (==) in the dev extra"
              for name, version in sorted(dev.items()) if version is None]
    found += [f"{name}: the dev extra pins {version}, the lock has {pins[name].version}"
              for name, version in sorted(dev.items())
              if version is not None and name in pins and pins[name].version != version]
    return found


def installed_differences(pins: dict[str, Pin]) -> list[str]:
    """One line per package whose version in the running interpreter's environment is not
    the lock's (or that only one of them has); the project itself left out."""
    from importlib.metadata import distributions

    here = {canonical(d.metadata["Name"]): d.version for d in distributions()}
    here.pop("lsbench", None)
    return [f"{name}: locked {pins[name].version if name in pins else '-'}, "
            f"installed {here.get(name, '-')}"
            for name in sorted(pins.keys() | here.keys())
            if (pins[name].version if name in pins else None) != here.get(name)
            and name not in {"pip", "setuptools", "wheel"} - pins.keys()]


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("lock", nargs="?", type=Path, default=ROOT / "requirements/lock.txt")
    parser.add_argument("--pyproject", type=Path, default=ROOT / "pyproject.toml")
    parser.add_argument("--wheels", type=Path, default=Path("/opt/wheels"))
    parser.add_argument("--dev-tools", action="store_true",
                        help="print the dev extra's names, one a line, and exit")
    parser.add_argument("--installed", action="store_true",
                        help="print where this interpreter's packages differ from the lock")
    args = parser.parse_args(argv)
    pyproject = tomllib.loads(args.pyproject.read_text())
    if args.dev_tools:
        print("\n".join(sorted(requirements(pyproject)[1])))
        return 0
    pins = read_lock(args.lock.read_text())
    if args.installed:
        differences = installed_differences(pins)
        print("\n".join(differences) or "installed: exactly the lock's versions")
        return 0
    wheels = args.wheels if args.wheels.is_dir() else None
    found = problems(pins, pyproject, wheels)
    for line in found:
        print(f"{args.lock}: {line}", file=sys.stderr)
    if found:
        return 1
    print(f"{args.lock}: {len(pins)} packages, all hashed; torch "
          f"{pins['torch'].version if 'torch' in pins else '(none)'}; no CUDA package")
    return 0


if __name__ == "__main__":
    sys.exit(main())
