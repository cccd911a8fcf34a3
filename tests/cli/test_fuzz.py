"""Every subcommand, driven with random and hostile arguments and files, answers with an
exit code in {0, 1, 2, 3} and never a traceback (or an "internal error": an exception
that slipped past the one-line errors). Commands run in-process through
:func:`lsbench.cli.main`; the examples per command are capped to keep a 2-core CI fast."""

from __future__ import annotations

import atexit
import contextlib
import io
import json
import os
import shutil
import sqlite3
import tempfile
import zipfile
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from lsbench.cli import main

EXAMPLES = 40
HOSTILE_TEXT = ["", "-", "--", "-1", "0", "1", "nan", "inf", "-inf", "1e308", "-1e308",
                "1e-320", str(2**70), str(-(2**70)), "../../evil", "/", "/dev/null",
                "/nonexistent/folder/x", "%00", "\x1b[2J\x1b]0;t\x07", "=1+2", "a" * 5000,
                "tcp://", "notaurl", "tcp://256.0.0.1:99999", "newton", "quick"]


def _write_hostile_files(root: Path) -> list[str]:
    root.mkdir(parents=True, exist_ok=True)
    files: dict[str, bytes] = {
        "empty.json": b"", "garbage.bin": os.urandom(4096), "deep.json": b"[" * 100_000,
        "bignum.json": b"1" * 100_000, "wrong.json": b'{"name": "x", "records": 3}',
        "nul.json": b'{"name": "\\u0000"}', "utf.json": b"\xff\xfe\x00",
        "suite.json": json.dumps({"name": "../x", "dataset": {"n": 10**9, "splits": {}},
                                  "approximators": [], "tasks": []}).encode(),
        "results.json": json.dumps({"suite": "s", "records": [{"status": "ok"}]}).encode(),
    }
    for name, data in files.items():
        (root / name).write_bytes(data)
    np.save(root / "array.npy", np.ones((3, 5)))
    np.savez(root / "fields.npz", x=np.ones(3))
    np.savez(root / "empty.npz", a=np.linspace(0, 1, 11), k=np.empty((0, 11)),
             mu=np.empty((0, 11)))
    np.savez(root / "object.npz", a=np.array([None, 1], dtype=object), k=np.ones(2),
             mu=np.ones(2))
    np.savez(root / "nan.npz", a=np.linspace(0, 1, 11), k=np.full(11, np.nan),
             mu=np.ones(11))
    np.savez(root / "shape.npz", a=np.ones((2, 2)), k=np.ones(3), mu=np.ones(3))
    np.savez(root / "ok.npz", a=np.linspace(0, 1, 11), k=np.ones((2, 11)),
             mu=np.ones((2, 11)))
    with zipfile.ZipFile(root / "bomb.npz", "w") as archive:
        archive.writestr("a.npy", b"\x93NUMPY\x01\x00" + b"\xff" * 20)
    data = (root / "ok.npz").read_bytes()
    (root / "truncated.npz").write_bytes(data[: len(data) // 2])
    stranger = sqlite3.connect(root / "stranger.sqlite")
    stranger.execute("CREATE TABLE t (x)")
    stranger.commit()
    stranger.close()
    shutil.copy(Path(__file__).parents[1] / "fixtures" / "store_v1.sqlite", root / "v1.sqlite")
    damaged = bytearray((root / "v1.sqlite").read_bytes())
    damaged[5000:9000] = os.urandom(4000)
    (root / "damaged.sqlite").write_bytes(bytes(damaged))
    (root / "folder").mkdir(exist_ok=True)
    loop = root / "loop"
    if not loop.is_symlink():
        os.symlink(loop, loop)
    return sorted(str(p) for p in root.iterdir())


_ROOT = Path(tempfile.mkdtemp(prefix="lsbench-fuzz-"))
atexit.register(shutil.rmtree, _ROOT, ignore_errors=True)
FILES = _write_hostile_files(_ROOT / "files")
VALUES = st.one_of(st.sampled_from(HOSTILE_TEXT), st.sampled_from(FILES),
                   st.text(max_size=30), st.integers().map(str),
                   st.floats(allow_nan=True, allow_infinity=True).map(repr))
PATHS = st.one_of(st.sampled_from(FILES), st.sampled_from(HOSTILE_TEXT), st.text(max_size=20))


def flags(options: dict[str, st.SearchStrategy[str] | None]) -> st.SearchStrategy[list[str]]:
    """A random subset of ``options`` (None: a switch), each with a drawn value."""
    def build(chosen: list[str], draw: st.DataObject) -> list[str]:
        out: list[str] = []
        for name in chosen:
            strategy = options[name]
            out += [name] if strategy is None else [name, draw.draw(strategy)]
        return out

    return st.builds(build, st.lists(st.sampled_from(sorted(options)), unique=True,
                                     max_size=len(options)), st.data())


def _invoke(argv: list[str]) -> tuple[int, str]:
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        try:
            code = main(argv)
        except SystemExit as exc:  # argparse: usage errors (2) and --help (0)
            code = exc.code if isinstance(exc.code, int) else 2
    return code, err.getvalue()


def check(argv: list[str]) -> None:
    code, err = _invoke(argv)
    assert code in (0, 1, 2, 3), (argv, code, err)
    assert "Traceback" not in err, (argv, err)
    assert "internal error" not in err, (argv, err)


@pytest.fixture(autouse=True)
def _quiet_world(tmp_path_factory: pytest.TempPathFactory,
                 monkeypatch: pytest.MonkeyPatch) -> None:
    work = tmp_path_factory.mktemp("fuzz")
    monkeypatch.chdir(work)
    monkeypatch.setenv("LSBENCH_STORE", str(work / "default.sqlite"))
    monkeypatch.setenv("LSBENCH_DATA", str(work / "data"))
    monkeypatch.setenv("LSBENCH_PLUGINS", "")
    # serve would serve until interrupted: answer at once instead.
    import http.server

    monkeypatch.setattr(http.server.ThreadingHTTPServer, "serve_forever",
                        lambda self, poll_interval=0.5: None)


FUZZ = settings(max_examples=EXAMPLES, deadline=None, derandomize=True,
                suppress_health_check=[HealthCheck.function_scoped_fixture,
                                       HealthCheck.too_slow])

STORE = {"--store": PATHS}
FORMATS = st.sampled_from(["table", "md", "csv", "json", "x"])
COMMANDS: dict[str, Callable[[], st.SearchStrategy[list[str]]]] = {
    "solve": lambda: st.builds(lambda p, f: ["solve", p, *f], PATHS,
                               flags({"--out": PATHS, "--json": None,
                                      "--format": FORMATS})),
    "run": lambda: st.builds(lambda s, f: ["run", "--suite", s, "--no-progress", *f],
                             st.sampled_from([*FILES, "/nonexistent.json", ""]),
                             flags({**STORE, "--workers": VALUES, "--cell-timeout": VALUES,
                                    "--executor": st.sampled_from(["local", "dask", "x"]),
                                    "--scheduler": VALUES, "--seed": VALUES,
                                    "--approximator": VALUES, "--task": VALUES,
                                    "--reuse-checkpoints": PATHS, "--force": None,
                                    "--option": VALUES, "--cell-memory": VALUES})),
    "leaderboard": lambda: st.builds(lambda f: ["leaderboard", *f], flags(
        {**STORE, "--suite": VALUES, "--task": VALUES,
         "--format": st.sampled_from(["table", "md", "csv", "json", "x"])})),
    "publish": lambda: st.builds(lambda f: ["publish", *f], flags(
        {**STORE, "--out": PATHS, "--suite": VALUES})),
    "import": lambda: st.builds(lambda p, f: ["import", p, *f], PATHS, flags(STORE)),
    "store": lambda: st.builds(lambda f: ["store", "check", *f], flags(STORE)),
    "list": lambda: st.builds(lambda f: ["list", *f], flags({"--json": None,
                                                           "--plugin": PATHS})),
    "check": lambda: st.builds(lambda n, f: ["check", n, *f],
                               VALUES.filter(lambda v: v not in ("newton", "quick")),
                               flags({"--json": None, "--plugin": PATHS})),
    "evaluate": lambda: st.builds(lambda n, f: ["evaluate", n, *f], VALUES, flags(
        {"--data": PATHS, "--checkpoint": PATHS, "--checkpoint-seed": VALUES,
         "--approximator": VALUES, "--json": None})),
    "fit": lambda: st.builds(lambda n, f: ["fit", n, "--out", "fit-out", *f],
                             VALUES.filter(lambda v: v not in ("newton", "quick")),
                             flags({"--budget": VALUES, "--data-seed": VALUES,
                                    "--train": PATHS, "--val": PATHS, "--json": None,
                                    "--format": FORMATS})),
    "dataset": lambda: st.one_of(
        st.builds(lambda t, f: ["dataset", "info", t, *f], PATHS, flags({"--json": None})),
        st.builds(lambda s, f: ["dataset", "build", s, *f],
                  st.text(max_size=10).filter(lambda v: not v.startswith("-")) | PATHS,
                  flags({"--size": VALUES, "--data-seed": VALUES, "--n": VALUES,
                         "--out": PATHS}))),
    "simulate": lambda: st.builds(
        lambda f, h: ["simulate", "--model", "reduced", "--horizon", h, *f],
        flags({"--eta0": st.builds(lambda a, b: f"{a} {b}", VALUES, VALUES),
               "--epsilon": VALUES, "--beta": VALUES, "--x1star0": VALUES,
               "--error": VALUES, "--out": PATHS, "--plot": PATHS, "--plant": PATHS,
               "--ic": VALUES, "--json": None, "--saturate": None,
               "--approximator": VALUES, "--checkpoint-seed": VALUES}),
        st.sampled_from(["0.5", "1e12", "nan", "-1", "0", "inf"])),
    "compare": lambda: st.builds(lambda a, b, f: ["compare", a, b, *f], PATHS, PATHS, flags(
        {**STORE, "--suite": VALUES, "--task": VALUES, "--approximator": VALUES,
         "--alpha": VALUES, "--all-metrics": None,
         "--format": st.sampled_from(["table", "md", "csv", "json", "x"])})),
    "reproduce": lambda: st.builds(lambda p, f: ["reproduce", p, "--quiet", *f], PATHS, flags(
        {"--store": PATHS, "--suite": VALUES, "--task": VALUES, "--approximator": VALUES,
         "--workers": VALUES, "--in-process": None, "--plugin": PATHS,
         "--format": st.sampled_from(["table", "md", "csv", "json", "x"])})),
    "export": lambda: st.builds(lambda s, o, f: ["export", "--suite", s, "--out", o, *f],
                                VALUES, PATHS, flags(STORE)),
    "serve": lambda: st.builds(lambda f: ["serve", *f], flags({"--dir": PATHS,
                                                              "--port": VALUES})),
    "new": lambda: st.builds(lambda n, d, f: ["new", "approximator", n, "--dir", d, *f],
                             VALUES.filter(lambda v: not v.startswith("-")), PATHS,
                             flags({"--kind": st.sampled_from(["numeric", "learned", "x"])})),
    "suite": lambda: st.one_of(
        st.builds(lambda n, f: ["suite", "show", n, *f],
                  st.sampled_from([*FILES, "quick", "paper", "/nonexistent.json", ""]),
                  flags({"--expanded": None})),
        st.builds(lambda f: ["suite", "schema", *f], flags({"--json": None}))),
}


def _split_pairs(argv: list[str]) -> list[str]:
    # "--eta0 a b" travels as one drawn string: give argparse its two values.
    out: list[str] = []
    for item in argv:
        out += item.split(" ", 1) if out and out[-1] == "--eta0" else [item]
    return out


@pytest.mark.parametrize("command", sorted(COMMANDS))
def test_no_command_tracebacks_on_hostile_input(command: str) -> None:
    @FUZZ
    @given(COMMANDS[command]())
    def fuzz(argv: list[str]) -> None:
        check(_split_pairs(argv))

    fuzz()


def test_every_subcommand_is_fuzzed() -> None:
    from lsbench.cli import COMMANDS as REGISTERED

    names = {"import" if c == "import_results" else c for c in REGISTERED}
    assert names == set(COMMANDS)
