"""The ``lsbench`` command line: thin argument parsing over the library.

Each subcommand lives in its own module of this package, exposing
``register(subparsers)`` which adds its parser and sets ``handler`` (a function
``(argparse.Namespace) -> int``). Any :class:`~lsbench.errors.LsbenchError` becomes a
one-line message on stderr, never a traceback; so do inputs that exhaust the interpreter
(RecursionError, MemoryError), and so does a missing optional extra (``fno.fit needs
torch: pip install 'lsbench[learned]'``, :mod:`lsbench.extras`): exit code 2 for bad
input. Exit code 3 is a failure of a plugin or of lsbench, not of the input: an
exception inside plugin code is one line naming the plugin and the method
(:class:`~lsbench.errors.PluginError`, e.g. ``krr-laplace.fit raised TypeError: ...``),
an unexpected exception is one line naming it, and so is a ``SystemExit`` or
``KeyboardInterrupt`` raised by plugin code (never lsbench's exit status; only the user's
Ctrl-C is exit 130, :func:`~lsbench.errors.is_plugin_exit`). ``--traceback`` (before or after the
command) or ``LSBENCH_DEBUG=1`` shows the traceback. Messages are printed with their
control characters escaped (:mod:`lsbench.cli.safe`).
"""

from __future__ import annotations

import argparse
import importlib
import os
import sys
import traceback
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from lsbench.errors import LsbenchError, PluginError, interrupt_mark, is_plugin_exit

__all__ = ["main"]

# Subcommand modules, in the order `lsbench --help` lists them.
COMMANDS: tuple[str, ...] = (
    "solve", "run", "leaderboard", "publish", "list", "check", "evaluate", "fit", "dataset",
    "simulate", "serve", "import_results", "compare", "reproduce", "export", "store", "new",
    "suite",
)
TRACEBACK_HELP = "print the full traceback of an error"


class _Parser(argparse.ArgumentParser):
    """argparse exits with 2 on usage errors already; keep its message to one line.

    Every parser shows defaults one way (:class:`~lsbench.cli.options.DefaultsHelpFormatter`).
    """

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        from lsbench.cli.options import DefaultsHelpFormatter

        kwargs.setdefault("formatter_class", DefaultsHelpFormatter)
        super().__init__(*args, **kwargs)

    def error(self, message: str) -> None:  # type: ignore[override]
        self.exit(2, f"{self.prog}: error: {message}\n")


class _Version(argparse.Action):
    """``--version``: the version and the commit (looked up only when asked)."""

    def __init__(self, option_strings: Sequence[str], dest: str = argparse.SUPPRESS,
                 **kwargs: Any) -> None:
        super().__init__(option_strings, dest, nargs=0, default=argparse.SUPPRESS, **kwargs)

    def __call__(self, parser: argparse.ArgumentParser, *args: Any) -> None:
        print(version_line())
        parser.exit(0)


def version_line() -> str:
    """``lsbench 0.1.0 (commit abc…)``: the commit of the source tree lsbench runs from."""
    from pathlib import Path

    from lsbench._version import __version__
    from lsbench.storage.provenance import git_commit

    commit = git_commit(Path(__file__).resolve().parent)
    return f"lsbench {__version__} (commit {commit or 'unknown: not a git checkout'})"


# What `lsbench --help` opens with: for the user (the module docstring is for maintainers).
DESCRIPTION = ("Benchmark approximators of the Lotka–Sharpe operator G_LS: (k, mu) -> zeta: "
               "run suites of tasks on built-in and plugin approximators, and compare, "
               "rank and publish the results.")


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="lsbench", description=DESCRIPTION)
    parser.add_argument("--version", action=_Version,
                        help="print the version and the commit, then exit")
    parser.add_argument("--traceback", action="store_true", help=TRACEBACK_HELP)
    subparsers = parser.add_subparsers(dest="command", required=True, parser_class=_Parser,
                                       metavar="COMMAND",
                                       help="the command (each has its own --help)")
    for name in COMMANDS:
        importlib.import_module(f"lsbench.cli.{name}").register(subparsers)
    for sub in subparsers.choices.values():
        # SUPPRESS: the subcommand's flag sets the value only when given.
        sub.add_argument("--traceback", action="store_true", default=argparse.SUPPRESS,
                         help=TRACEBACK_HELP)
    return parser


def _call(args: argparse.Namespace) -> int:
    """Run the handler; a missing optional extra becomes its one-line
    :class:`~lsbench.errors.MissingExtraError` (exit 2), naming what to install."""
    from lsbench.extras import missing_extra

    try:
        return int(args.handler(args))
    except Exception as exc:
        missing = missing_extra(exc)
        if missing is None:
            raise
        raise missing from exc


def _absolute_paths(args: argparse.Namespace) -> None:
    """Plugin files and the store as absolute paths, resolved once at the start: plugin
    code run in this process (``run --in-process``) may change the working directory."""
    if getattr(args, "plugins", None):
        args.plugins = [os.path.abspath(os.path.expanduser(p)) for p in args.plugins]
    store = getattr(args, "store", None)
    if isinstance(store, str | Path) and str(store):
        args.store = type(store)(os.path.abspath(os.path.expanduser(store)))


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``lsbench`` console script; returns the exit code."""
    from lsbench.cli.safe import escape_controls

    parser = build_parser()
    args = parser.parse_args(argv)
    for value in argv if argv is not None else sys.argv[1:]:
        if "\x00" in value:  # no file name or value can hold one; the OS would refuse it
            print(f"lsbench {args.command}: error: an argument holds a NUL character: "
                  f"{escape_controls(value, one_line=True)[:100]}", file=sys.stderr)
            return 2

    _absolute_paths(args)

    def say(message: str) -> None:
        print(escape_controls(f"lsbench {args.command}: {message}", one_line=True),
              file=sys.stderr)

    mark = interrupt_mark()  # from here on, a Ctrl-C of the user's is counted
    try:
        return _call(args)
    except LsbenchError as exc:
        if args.traceback or os.environ.get("LSBENCH_DEBUG"):
            traceback.print_exc()
        say(f"error: {exc}")
        return 3 if isinstance(exc, PluginError) else 2
    except RecursionError:
        say("error: the input nests too deeply")
        return 2
    except MemoryError:
        say("error: the input needs more memory than this machine has")
        return 2
    except (SystemExit, KeyboardInterrupt) as exc:
        if not is_plugin_exit(exc, mark):
            print(f"lsbench {args.command}: interrupted", file=sys.stderr)
            return 130
        # No lsbench handler exits or raises KeyboardInterrupt itself: this came from
        # plugin code that no plugin_call wrapped, and must not end lsbench with its code.
        say(f"error: plugin code raised {type(exc).__name__}({exc}): a plugin must not "
            "exit or interrupt the process (rerun with --traceback for where)")
        if args.traceback:
            traceback.print_exc()
        return 3
    except BrokenPipeError:
        # The reader went away (`lsbench list --json | head`): stop quietly, and point
        # stdout at devnull so the interpreter's final flush does not raise again.
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
        return 1
    except OSError as exc:  # the file system refused a path the user gave
        where = f": {exc.filename}" if exc.filename else ""
        say(f"error: {exc.strerror or exc}{where}")
        return 2
    except Exception as exc:
        if os.environ.get("LSBENCH_DEBUG"):
            raise
        if args.traceback:
            traceback.print_exc()
        say(f"internal error: {type(exc).__name__}: {exc} (a bug in lsbench or a plugin; "
            "rerun with --traceback for the traceback)")
        return 3


if __name__ == "__main__":
    raise SystemExit(main())
