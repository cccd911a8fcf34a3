"""``lsbench serve``: the published leaderboard folder on localhost, for a quick look."""

from __future__ import annotations

import argparse
import functools
import http.server
from pathlib import Path
from typing import Any

from lsbench.errors import InputError

__all__ = ["QuietHandler", "make_server", "register"]

HOST = "127.0.0.1"


class QuietHandler(http.server.SimpleHTTPRequestHandler):
    """Serves files without a log line per request (errors are still logged)."""

    def log_request(self, code: int | str = "-", size: int | str = "-") -> None:
        pass


def make_server(directory: Path, port: int = 0, *, quiet: bool = False
                ) -> http.server.ThreadingHTTPServer:
    """A server for ``directory`` on 127.0.0.1 (``port`` 0: any free port; read
    ``server.server_address[1]``). Only the loopback interface is bound."""
    if not directory.is_dir():
        raise InputError(f"{directory} is not a folder (run `lsbench publish` first, or pass "
                         "--dir DIR)", argument="--dir", value=str(directory))
    if not 0 <= port <= 65535:
        raise InputError(f"a port is between 0 and 65535, got {port}", argument="--port",
                         value=port)
    handler_class = QuietHandler if quiet else http.server.SimpleHTTPRequestHandler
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
