"""Run docs/tutorial.md's commands and check (or, with --update, rewrite) their outputs.

Each ```console block of the tutorial is one command (``$ ...``) and its output. The
commands run in order in a scratch folder holding a copy of docs/tutorial/, with the
virtual environment's ``bin`` first on PATH, stdout on a pseudo-terminal 100 columns
wide (what a user sees), and ``export NAME=VALUE`` lines setting the environment of
the commands after them. Outputs are compared by :func:`matches`: after
:func:`normalise` (timings, measured costs, scratch paths and hashes vary from run to run)
the text must be the same and each printed number equal within what its printed digits
and the machine's rounding allow (:func:`numbers_close`), since another CPU or code path
moves the last bits of every label.
"""

from __future__ import annotations

import argparse
import os
import pty
import re
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
TUTORIAL = ROOT / "docs" / "tutorial.md"
BLOCK = re.compile(r"```console\n\$ (?P<command>[^\n]*)\n(?P<output>.*?)```", re.S)
WIDTH = 100

_RULES: list[tuple[str, str]] = [
    (r"\x1b\[[0-9;?]*[A-Za-z]", ""),                        # terminal colours
    (r"\b[0-9a-f]{40}(\+dirty)?\b", "<commit>"),
    (r"\b[0-9a-f]{12,39}\b", "<hash>"),
    (r"\(\d+(\.\d+)? s\)", "(<seconds>)"),
    (r"[^|]*\(\d+ cores, [^)]*\)", " <hardware>"),          # the machine it ran on
    (r"\d+(\.\d+)?(e[+-]\d+)? ?(ns|µs|ms|s)\b", "<time>"),   # latencies, fit times
    (r"\d+(\.\d+)?(e[+-]\d+)?/s\b", "<rate>"),
    (r"\d+(\.\d+)? ?(B|KiB|MiB|GiB)\b", "<bytes>"),
    # The speed-ups over the exact solver, just before latency and throughput: timings.
    (r"\| -?\d[\d.e+-]* \| -?\d[\d.e+-]* (\| <time> \| <rate> \|)",
     r"| <speed-up> | <speed-up> \1"),
    (r"(?<![\w.])\d+\.\d\d(?![\w.])", "<seconds>"),          # the run table's time (s)
    (r"[-─━]{3,}", "---"),                                   # rules scale with widths
    (r"[ \t]+", " "),
]


def normalise(text: str, scratch: str = "") -> str:
    """``text`` with what varies between runs replaced by placeholders."""
    text = text.replace("\r\n", "\n")
    if scratch:
        text = text.replace(scratch, ".")
    for pattern, repl in _RULES:
        text = re.sub(pattern, repl, text)
    return "\n".join(line.rstrip() for line in text.strip().splitlines())


# A printed number: no letter, digit or dot right before or after it (so not part of a
# name such as ``seed-0`` or ``grid-251``, which are text).
_NUMBER = re.compile(r"(?<![\w.])-?(?:\d+\.\d*|\d+)(?:e[-+]?\d+)?(?![\w.])")
# Errors below this (1/time) are at the labels' rounding level: they depend on the
# summation order of the machine and the path (label tolerance ~1e-13), not the method.
_ROUNDING_LEVEL = 1e-11
# The relative drift a value may show on another machine beyond its printed rounding.
_DRIFT = 1e-6


def _unit(token: str) -> float:
    """One unit in the last printed digit of ``token``; 0 for an integer (exact)."""
    mantissa, _, exponent = token.lower().partition("e")
    if "." not in mantissa:
        return 0.0 if not exponent else 10.0 ** int(exponent)
    digits = len(mantissa.split(".")[1])
    return 10.0 ** (int(exponent or 0) - digits)


def numbers_close(documented: str, actual: str) -> bool:
    """Whether two printed numbers can be the same quantity rounded on two machines.

    Integers (counts, sizes, seeds) must be equal. Floats may differ by half a unit of
    each one's last printed digit plus a relative drift of 1e-6; two values both below
    1e-11 are equal (rounding-level errors).
    """
    x, y = float(documented), float(actual)
    ux, uy = _unit(documented), _unit(actual)
    if ux == 0.0 and uy == 0.0:
        return x == y
    if abs(x) <= _ROUNDING_LEVEL and abs(y) <= _ROUNDING_LEVEL:
        return True
    return abs(x - y) <= 0.5 * (ux + uy) + _DRIFT * max(abs(x), abs(y))


def matches(documented: str, actual: str) -> bool:
    """Whether a command's output is what the tutorial documents: the same text after
    :func:`normalise`, and every number :func:`numbers_close` to the documented one."""
    left, right = normalise(documented), normalise(actual)
    if _NUMBER.sub("<n>", left) != _NUMBER.sub("<n>", right):
        return False
    return all(numbers_close(a, b) for a, b in
               zip(_NUMBER.findall(left), _NUMBER.findall(right), strict=True))


def _run(command: str, cwd: Path, env: dict[str, str]) -> str:
    master, slave = pty.openpty()
    try:
        proc = subprocess.Popen(["bash", "-c", command], cwd=cwd, env=env, stdout=slave,
                                stderr=subprocess.DEVNULL, stdin=subprocess.DEVNULL)
        os.close(slave)
        chunks = []
        while True:
            try:
                data = os.read(master, 65536)
            except OSError:  # the pty closes with EIO when the command exits
                break
            if not data:
                break
            chunks.append(data)
        code = proc.wait(timeout=300)
    finally:
        os.close(master)
    out = b"".join(chunks).decode("utf-8", "replace")
    return out if code == 0 else out + f"\n(exit code {code})"


def run_tutorial(path: Path = TUTORIAL) -> list[tuple[str, str, str]]:
    """(command, documented output, actual output) for every block, run in order."""
    text = path.read_text(encoding="utf-8")
    results = []
    with tempfile.TemporaryDirectory() as scratch:
        cwd = Path(scratch)
        shutil.copytree(ROOT / "docs" / "tutorial", cwd / "docs" / "tutorial",
                        ignore=shutil.ignore_patterns("__pycache__"))
        env = {k: v for k, v in os.environ.items()
               if k not in ("LSBENCH_PLUGINS", "LSBENCH_STORE")}
        env |= {"PATH": f"{Path(sys.executable).parent}{os.pathsep}{env.get('PATH', '')}",
                "COLUMNS": str(WIDTH), "LINES": "50", "TERM": "dumb", "NO_COLOR": "1"}
        for match in BLOCK.finditer(text):
            command = match["command"]
            if command.startswith("export "):
                name, _, value = command.removeprefix("export ").partition("=")
                env[name] = value.replace("$PWD", str(cwd))
                actual = ""
            else:
                actual = _run(command, cwd, env)
            results.append((command, match["output"], actual.replace(str(cwd), ".")))
    return results


def update(path: Path = TUTORIAL) -> None:
    """Rewrite every block's output with what its command prints now."""
    results = iter(run_tutorial(path))

    def block(match: re.Match[str]) -> str:
        command, _, actual = next(results)
        body = actual.replace("\r\n", "\n").rstrip()
        body = re.sub(r"\x1b\[[0-9;?]*[A-Za-z]", "", body)
        body = "\n".join(line.rstrip() for line in body.splitlines())
        return f"```console\n$ {command}\n{body + chr(10) if body else ''}```"

    path.write_text(BLOCK.sub(block, path.read_text(encoding="utf-8")), encoding="utf-8")


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--update", action="store_true", help="rewrite the outputs")
    args = parser.parse_args()
    if args.update:
        update()
        return 0
    drift = [(c, normalise(d), normalise(a)) for c, d, a in run_tutorial()
             if not matches(d, a)]
    for command, documented, actual in drift:
        print(f"$ {command}\n--- documented\n{documented}\n--- actual\n{actual}\n")
    return 1 if drift else 0


if __name__ == "__main__":
    raise SystemExit(main())
