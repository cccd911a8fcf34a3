"""``lsbench serve`` serves only regular files inside its folder (index pages included),
reads the Host header strictly and bounds the connections it holds at once."""

from __future__ import annotations

import http.client
import os
import socket
import threading
import time
from collections.abc import Iterator
from pathlib import Path

import pytest

from lsbench.cli.serve import MAX_CONNECTIONS, make_server


@pytest.fixture
def linked(tmp_path: Path) -> Iterator[tuple[int, Path]]:
    """A served folder whose sub-folders' index pages link out of it."""
    root = tmp_path / "boards"
    for sub in ("sub", "htm", "ok"):
        (root / sub).mkdir(parents=True)
    (root / "index.html").write_text("hello")
    (root / "ok" / "index.html").write_text("inside")
    (tmp_path / "secret.txt").write_text("secret")
    os.symlink(tmp_path / "secret.txt", root / "sub" / "index.html")
    os.symlink(tmp_path / "secret.txt", root / "htm" / "index.htm")
    os.symlink(root / "index.html", root / "same.html")  # a link that stays inside
    server = make_server(root, 0, quiet=True, timeout=2.0)
    thread = threading.Thread(target=server.serve_forever, daemon=True)
    thread.start()
    try:
        yield server.server_address[1], root
    finally:
        server.shutdown()
        server.server_close()


def get(port: int, path: str, host: str = "localhost") -> tuple[int, bytes]:
    conn = http.client.HTTPConnection("127.0.0.1", port, timeout=10)
    try:
        conn.putrequest("GET", path, skip_host=True)
        conn.putheader("Host", host)
        conn.endheaders()
        response = conn.getresponse()
        return response.status, response.read()
    finally:
        conn.close()


@pytest.mark.parametrize("path", ["/sub/", "/htm/"])
def test_an_index_page_linking_out_of_the_folder_is_refused(linked: tuple[int, Path],
                                                            path: str) -> None:
    status, body = get(linked[0], path)
    assert status == 404 and b"secret" not in body


def test_index_pages_and_links_inside_the_folder_are_served(linked: tuple[int, Path]) -> None:
    assert get(linked[0], "/ok/") == (200, b"inside")
    assert get(linked[0], "/") == (200, b"hello")
    assert get(linked[0], "/same.html") == (200, b"hello")


@pytest.mark.parametrize("host", ["[::1]evil.com", "localhost:1@evil.com", "localhost:80:80",
                                  "localhost:port", "[::1]:1@evil.com", "localhost evil.com",
                                  "127.0.0.1.evil.com", "localhost:999999", ""])
def test_a_host_that_is_not_exactly_the_loopback_is_refused(linked: tuple[int, Path],
                                                            host: str) -> None:
    assert get(linked[0], "/index.html", host=host)[0] == 403


@pytest.mark.parametrize("host", ["localhost", "LOCALHOST:8000", "127.0.0.1", "[::1]",
                                  "[::1]:8000", "127.0.0.1:1"])
def test_loopback_hosts_are_served(linked: tuple[int, Path], host: str) -> None:
    assert get(linked[0], "/index.html", host=host) == (200, b"hello")


def _threads() -> int:
    return threading.active_count()


@pytest.fixture
def patient(tmp_path: Path) -> Iterator[int]:
    """A served folder whose connections may stay silent for long (the default)."""
    root = tmp_path / "boards"
    root.mkdir()
    (root / "index.html").write_text("hello")
    server = make_server(root, 0, quiet=True)
    thread = threading.Thread(target=server.serve_forever, daemon=True)
    thread.start()
    try:
        yield server.server_address[1]
    finally:
        server.shutdown()
        server.server_close()


def test_slow_connections_hold_a_bounded_number_of_threads(patient: int) -> None:
    before = _threads()
    slow: list[socket.socket] = []
    try:
        for _ in range(3 * MAX_CONNECTIONS):
            sock = socket.create_connection(("127.0.0.1", patient), timeout=5)
            sock.sendall(b"GET /index.html HTTP/1.1\r\nHost: localhost\r\n")  # never ends
            slow.append(sock)
        time.sleep(0.5)
        # One thread per admitted connection at most; the others were closed.
        assert _threads() - before <= MAX_CONNECTIONS + 2
    finally:
        for sock in slow:
            sock.close()
    deadline = time.monotonic() + 10
    while _threads() - before > 2 and time.monotonic() < deadline:
        time.sleep(0.1)
    assert get(patient, "/index.html") == (200, b"hello")  # the server still answers


def test_a_connection_that_trickles_bytes_is_closed_at_its_lifetime(tmp_path: Path) -> None:
    root = tmp_path / "boards"
    root.mkdir()
    (root / "index.html").write_text("hello")
    server = make_server(root, 0, quiet=True, timeout=5.0, lifetime=1.0)
    thread = threading.Thread(target=server.serve_forever, daemon=True)
    thread.start()
    try:
        with socket.create_connection(("127.0.0.1", server.server_address[1]),
                                      timeout=10) as sock:
            sock.sendall(b"GET /index.html HTTP/1.1\r\n")
            start = time.monotonic()
            closed = False
            while time.monotonic() - start < 8:  # a header every 0.2 s: never idle
                try:
                    sock.sendall(b"X-A: b\r\n")
                except OSError:
                    closed = True
                    break
                sock.settimeout(0.2)
                try:
                    if sock.recv(1) == b"":
                        closed = True
                        break
                except TimeoutError:
                    pass
            assert closed and time.monotonic() - start < 5
    finally:
        server.shutdown()
        server.server_close()
