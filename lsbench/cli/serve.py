"""``lsbench serve``: the published leaderboard folder on localhost, for a quick look.

Only files inside the folder are served: a path that resolves outside it (a
symlink, a ``..``) is answered 404, a path the file system cannot represent (a NUL
byte) 400, and a request whose ``Host`` is not the loopback 403, so that a web page
elsewhere cannot read the folder through DNS rebinding. Only regular files are read: a
FIFO or device in the folder is answered 404 instead of blocking a request thread, and a
connection that sends nothing is closed after :data:`CONNECTION_TIMEOUT` seconds.

Every file a request would open is resolved first, a folder's index pages included: one
that resolves outside the folder, or is not a regular file, is answered 404. The
``Host`` header must be exactly a loopback name with an optional numeric port. At most
:data:`MAX_CONNECTIONS` connections are served at once (one thread each; the others are
closed on arrival), and none lives longer than :data:`CONNECTION_LIFETIME` seconds, so
that clients trickling bytes cannot hold every thread.
"""

from __future__ import annotations

import argparse
import contextlib
import functools
import http.server
import os
import re
import socket
import stat
import threading
import time
from pathlib import Path
from typing import Any

from lsbench.errors import InputError

__all__ = ["CONNECTION_LIFETIME", "MAX_CONNECTIONS", "QuietHandler", "SafeHandler",
           "make_server", "register"]

HOST = "127.0.0.1"
# Seconds a connection may stay silent (a half-open one) before it is closed.
CONNECTION_TIMEOUT = 30.0
# Seconds a connection may live at all, however it trickles bytes (one request per
# connection: the handler speaks HTTP/1.0); a page of the boards is read in far less.
CONNECTION_LIFETIME = 120.0
# Connections served at once; one more is closed on arrival (a browser opens a few).
MAX_CONNECTIONS = 32

# A Host header as RFC 9110 writes it for the loopback: a name, then an optional port.
_LOCAL_HOST = re.compile(r"(?:localhost|127\.0\.0\.1|\[::1\])(?::(?P<port>[0-9]{1,5}))?",
                         re.IGNORECASE)


def _local_host(header: str | None) -> bool:
    """Whether a Host header names the loopback, exactly (``[::1]evil.com`` and
    ``localhost:1@evil.com`` do not)."""
    match = _LOCAL_HOST.fullmatch(header.strip()) if header is not None else None
    return match is not None and int(match["port"] or 0) <= 65535


# The pages SimpleHTTPRequestHandler serves for a folder (its `index_pages` from 3.12).
_INDEX_PAGES = ("index.html", "index.htm")


def _servable(path: str, root: str) -> bool:
    """Whether ``path`` resolves inside ``root`` to a regular file or a folder, or does not
    exist (then the handler answers 404 itself)."""
    real = os.path.realpath(path)
    if os.path.commonpath([root, real]) != root:
        return False
    try:
        mode = os.stat(real).st_mode
    except OSError:
        return not os.path.lexists(path)  # a dangling link is refused, nothing is 404
    return stat.S_ISREG(mode) or stat.S_ISDIR(mode)


class SafeHandler(http.server.SimpleHTTPRequestHandler):
    """Serves the folder's own files to loopback clients, nothing else."""

    def send_head(self) -> Any:
        if not _local_host(self.headers.get("Host")):
            self.send_error(403, "only requests for localhost are served")
            return None
        try:
            path = self.translate_path(self.path)
            root = os.path.realpath(self.directory)
            # What the handler may open: the path, and for a folder its index pages
            # (each resolved on its own: a link there must not lead out either).
            opened = [path]
            if os.path.isdir(path):
                opened += [os.path.join(path, index) for index in _INDEX_PAGES]
            servable = all(_servable(p, root) for p in opened)
        except ValueError:  # an embedded NUL byte, from %00
            self.send_error(400, "bad path")
            return None
        if not servable:
            self.send_error(404, "File not found")
            return None
        return super().send_head()


class QuietHandler(SafeHandler):
    """Serves files without a log line per request (errors are still logged)."""

    def log_request(self, code: int | str = "-", size: int | str = "-") -> None:
        pass


class BoundedServer(http.server.ThreadingHTTPServer):
    """A threading server that serves at most ``max_connections`` connections at once,
    each for at most ``lifetime`` seconds (one reaper thread shuts the older ones)."""

    daemon_threads = True

    def __init__(self, address: tuple[str, int], handler: Any, *, max_connections: int,
                 lifetime: float) -> None:
        super().__init__(address, handler)
        self.slots = threading.BoundedSemaphore(max_connections)
        self.lifetime = lifetime
        self._deadlines: dict[socket.socket, float] = {}
        self._lock = threading.Lock()
        self._closed = threading.Event()
        threading.Thread(target=self._reap, name="lsbench-serve-reaper", daemon=True).start()

    def process_request(self, request: Any, client_address: Any) -> None:
        # Never wait for a slot: the accepting thread would stall behind slow clients.
        if not self.slots.acquire(blocking=False):
            self.shutdown_request(request)
            return
        with self._lock:
            self._deadlines[request] = time.monotonic() + self.lifetime
        try:
            super().process_request(request, client_address)
        except BaseException:
            self._done(request)
            raise

    def process_request_thread(self, request: Any, client_address: Any) -> None:
        try:
            super().process_request_thread(request, client_address)
        finally:
            self._done(request)

    def _done(self, request: socket.socket) -> None:
        with self._lock:
            self._deadlines.pop(request, None)
        self.slots.release()

    def _reap(self) -> None:
        while not self._closed.wait(min(1.0, self.lifetime / 4)):
            now = time.monotonic()
            with self._lock:
                expired = [r for r, deadline in self._deadlines.items() if deadline <= now]
            for request in expired:
                # Shutting the socket down ends the read its thread is blocked in.
                with contextlib.suppress(OSError):
                    request.shutdown(socket.SHUT_RDWR)

    def server_close(self) -> None:
        self._closed.set()
        super().server_close()


def make_server(directory: Path, port: int = 0, *, quiet: bool = False,
                timeout: float = CONNECTION_TIMEOUT, lifetime: float = CONNECTION_LIFETIME,
                max_connections: int = MAX_CONNECTIONS) -> http.server.ThreadingHTTPServer:
    """A server for ``directory`` on 127.0.0.1 (``port`` 0: any free port; read
    ``server.server_address[1]``). Only the loopback interface is bound; a connection
    silent for ``timeout`` seconds is closed, one older than ``lifetime`` seconds too, and
    at most ``max_connections`` are served at once."""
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
        return BoundedServer((HOST, port), handler, max_connections=max_connections,
                             lifetime=lifetime)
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
