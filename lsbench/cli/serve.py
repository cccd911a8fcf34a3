"""``lsbench serve``: the published leaderboard folder on localhost, for a quick look.

Only files inside the folder are served: a path that resolves outside it (a
symlink, a ``..``) is answered 404, a path the file system cannot represent (a NUL
byte) 400, and a request whose ``Host`` is not the loopback 403, so that a web page
elsewhere cannot read the folder through DNS rebinding. Only regular files are read: a
FIFO or device in the folder is answered 404 instead of blocking a request thread, and a
connection that sends nothing is closed after :data:`CONNECTION_TIMEOUT` seconds.
"""

from __future__ import annotations

import argparse
import functools
import http.server
import os
import stat
from pathlib import Path
from typing import Any

from lsbench.errors import InputError

__all__ = ["QuietHandler", "SafeHandler", "make_server", "register"]

HOST = "127.0.0.1"
# Seconds a connection may stay silent (a half-open one) before it is closed.
CONNECTION_TIMEOUT = 30.0


_LOCAL_HOSTS = frozenset({"localhost", "127.0.0.1", "[::1]", "::1"})


def _host_name(header: str) -> str:
    """The name of a Host header without its port (``[::1]:8000`` → ``[::1]``)."""
    header = header.strip().lower()
    if header.startswith("["):
        return header[:header.find("]") + 1]
    return header.rsplit(":", 1)[0] if header.count(":") == 1 else header


class SafeHandler(http.server.SimpleHTTPRequestHandler):
    """Serves the folder's own files to loopback clients, nothing else."""

    def send_head(self) -> Any:
        host = self.headers.get("Host")
        if host is None or _host_name(host) not in _LOCAL_HOSTS:
            self.send_error(403, "only requests for localhost are served")
            return None
        try:
            path = self.translate_path(self.path)
            real = os.path.realpath(path)
        except ValueError:  # an embedded NUL byte, from %00
            self.send_error(400, "bad path")
            return None
        root = os.path.realpath(self.directory)
        if os.path.commonpath([root, real]) != root or not _readable(real):
            self.send_error(404, "File not found")
            return None
        return super().send_head()


def _not_special(path: str) -> bool:
    """True for a regular file, a folder or nothing at ``path`` (then the handler answers
    404 itself); False for a FIFO, device or socket."""
    try:
        mode = os.stat(path).st_mode
    except OSError:
        return True
    return stat.S_ISREG(mode) or stat.S_ISDIR(mode)


def _readable(path: str) -> bool:
    """Whether serving ``path`` opens only regular files (for a folder, its index pages
    are what is opened): opening a FIFO would block the request thread."""
    if os.path.isdir(path):
        return all(_not_special(os.path.join(path, index))
                   for index in ("index.html", "index.htm"))
    return _not_special(path)


class QuietHandler(SafeHandler):
    """Serves files without a log line per request (errors are still logged)."""

    def log_request(self, code: int | str = "-", size: int | str = "-") -> None:
        pass


def make_server(directory: Path, port: int = 0, *, quiet: bool = False,
                timeout: float = CONNECTION_TIMEOUT) -> http.server.ThreadingHTTPServer:
    """A server for ``directory`` on 127.0.0.1 (``port`` 0: any free port; read
    ``server.server_address[1]``). Only the loopback interface is bound; a connection
    silent for ``timeout`` seconds is closed."""
    if not directory.is_dir():
        raise InputError(f"{directory} is not a folder (run `lsbench publish` first, or pass "
                         "--dir DIR)", argument="--dir", value=str(directory))
    if not 0 <= port <= 65535:
        raise InputError(f"a port is between 0 and 65535, got {port}", argument="--port",
                         value=port)
    base = QuietHandler if quiet else SafeHandler
    # The socket timeout is read from the class when a connection is set up.
    handler_class = type(base.__name__, (base,), {"timeout": timeout})
    handler = functools.partial(handler_class, directory=str(directory))
    try:
        return http.server.ThreadingHTTPServer((HOST, port), handler)
    except OSError as exc:
        raise InputError(f"cannot listen on {HOST}:{port}: {exc.strerror or exc}",
                         argument="--port", value=port) from exc


def register(subparsers: Any) -> None:
    parser = subparsers.add_parser(
        "serve", help="serve the published leaderboards on localhost",
        description="Serve a folder written by `lsbench publish` on 127.0.0.1 until "
        "interrupted; open the printed address in a browser.")
    parser.add_argument("--dir", type=Path, default=Path("leaderboards"), metavar="DIR",
                        help="folder to serve")
    parser.add_argument("--port", type=int, default=8000, metavar="N",
                        help="port (0: any free port)")
    parser.set_defaults(handler=handle)


def handle(args: argparse.Namespace) -> int:
    server = make_server(args.dir, args.port)
    with server:
        print(f"serving {args.dir} at http://{HOST}:{server.server_address[1]}/ "
              "(Ctrl-C to stop)", flush=True)
        server.serve_forever()
    return 0
