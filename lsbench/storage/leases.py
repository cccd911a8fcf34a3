"""Leases: which runner computes which cell of a store, until when.

The store's ``leases`` table holds a row per cell being computed: the cell's key, its
holder (``host:pid:tag``), the holder's host and pid, the expiry (seconds since 1970,
UTC) and the cell's label. Right before a group of cells runs, its runner claims them
(:func:`claim`); another runner skips a cell whose lease is live (unexpired, and its
process alive where this host can tell), and takes it once the lease lapses. A lease
counts as expiring at most :data:`LEASE_CAP_FACTOR` TTLs after a claimant first sees
it, whatever expiry its row says (another host's clock, a hand-written row).

Rows are checked where they are read (:func:`read_lease`): a row whose expiry is not a
finite number (``'never'``, ``9e999``, a blob), or whose key, holder, host or pid has
the wrong type, is *malformed*. It withholds no cell, ``lsbench store leases`` shows it
with what is wrong, and ``--clear`` (or ``lsbench run --force``) drops it. Nothing here
opens a transaction: :class:`~lsbench.storage.store.Store` calls these functions inside
its own, and turns their SQLite errors into a one-line store error.
"""

from __future__ import annotations

import math
import os
import socket
import sqlite3
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any, Literal

from lsbench.errors import escape_text
from lsbench.storage.migrations import IMPORTS_VERSION, LEASES_VERSION

__all__ = [
    "LEASE_CAP_FACTOR",
    "Holder",
    "Lease",
    "alive",
    "claim",
    "clear_stale",
    "read_lease",
    "read_leases",
    "release",
    "renew",
]

# A lease counts as expiring at most this many TTLs after it is first seen, whatever
# expiry its row claims (another host's clock, a hand-written row).
LEASE_CAP_FACTOR = 3.0
# How much of a malformed value a problem shows (a hand-edited row may hold megabytes).
_SHOWN_MAX = 40


@dataclass(frozen=True)
class Holder:
    """Who holds a lease: this process, unless given (``host``, ``pid``, a random tag)."""

    host: str = field(default_factory=socket.gethostname)
    pid: int = field(default_factory=os.getpid)
    tag: str = field(default_factory=lambda: os.urandom(6).hex())

    @property
    def name(self) -> str:
        return f"{self.host}:{self.pid}:{self.tag}"


def alive(host: str, pid: int) -> bool:
    """Whether a lease holder may still run (only a process of this host can be asked).

    A pid no process can have (0 and below address process groups; one past the
    platform's ``pid_t`` overflows) is not alive.
    """
    if host != socket.gethostname():
        return True
    if pid <= 0:
        return False
    try:
        os.kill(pid, 0)
    except (ProcessLookupError, OverflowError, ValueError):
        return False
    except PermissionError:
        return True
    return True


@dataclass(frozen=True)
class Lease:
    """A row of the ``leases`` table: who computes which cell, until when.

    ``live`` says whether it still withholds its cell from other runners: unexpired,
    and its process alive where this host can tell (:func:`alive`). ``problem`` says
    why a malformed row is (its fields then show the row's values as text, ``expires``
    is NaN); such a row is never live.
    """

    key: str
    holder: str
    host: str
    pid: int
    expires: float
    label: str | None
    live: bool
    problem: str | None = None

    @property
    def state(self) -> Literal["live", "stale", "malformed"]:
        """``"malformed"`` (see ``problem``), ``"live"`` or ``"stale"``."""
        if self.problem is not None:
            return "malformed"
        return "live" if self.live else "stale"


def _shown(value: object) -> str:
    """A stored value as safe text, cut: for a problem's message."""
    text = repr(value)
    if len(text) > _SHOWN_MAX:
        text = text[:_SHOWN_MAX] + "…"
    return escape_text(text)


def _text(value: object) -> str:
    """A value of a text column as text, whatever SQLite holds there."""
    return value if isinstance(value, str) else _shown(value)


def read_lease(row: Sequence[Any], now: float) -> Lease:
    """The lease of a ``(key, holder, host, pid, expires, label)`` row, checked: any
    value of the wrong type (a text or infinite expiry, a text pid) makes it malformed,
    and a malformed lease is never live."""
    key, holder, host, pid, expires, label = row
    problems = [f"{name} {_shown(value)} is not text" for name, value in
                (("key", key), ("holder", holder), ("host", host))
                if not isinstance(value, str)]
    if not isinstance(pid, int):
        problems.append(f"pid {_shown(pid)} is not a whole number")
    if (isinstance(expires, bool) or not isinstance(expires, int | float)
            or not math.isfinite(expires)):
        problems.append(f"expiry {_shown(expires)} is not a time (finite seconds since "
                        "1970)")
    if label is not None and not isinstance(label, str):
        problems.append(f"label {_shown(label)} is not text")
    if problems:
        return Lease(_text(key), _text(holder), _text(host), pid if isinstance(pid, int) else 0,
                     math.nan, label if isinstance(label, str) else None, False,
                     "; ".join(problems))
    return Lease(key, holder, host, pid, float(expires), label,
                 float(expires) > now and alive(host, pid))


def _rows(db: sqlite3.Connection, version: int, now: float,
          where: str = "", params: Sequence[Any] = ()) -> list[tuple[int, Lease]]:
    """``(rowid, lease)`` of the rows matching ``where``, soonest to expire first."""
    if version < LEASES_VERSION:
        return []
    label = "label" if version >= IMPORTS_VERSION else "NULL"
    rows = db.execute(f"SELECT rowid, key, holder, host, pid, expires, {label} FROM leases "
                      f"{where} ORDER BY expires, key", params).fetchall()
    return [(int(r[0]), read_lease(r[1:], now)) for r in rows]


def read_leases(db: sqlite3.Connection, version: int,
                keys: Sequence[str] | None = None) -> list[Lease]:
    """The leases (on ``keys``, or all of them), soonest to expire first, malformed
    rows included (:func:`read_lease`)."""
    wanted = set(keys) if keys is not None else None
    return [lease for _, lease in _rows(db, version, time.time())
            if wanted is None or lease.key in wanted]


def clear_stale(db: sqlite3.Connection, version: int) -> list[Lease]:
    """Delete every lease that is not live (expired, its process gone, or malformed);
    returns them. Call inside a write transaction."""
    stale = [(rowid, lease) for rowid, lease in _rows(db, version, time.time())
             if not lease.live]
    # By rowid: a malformed row's key or holder may not be text to match on.
    db.executemany("DELETE FROM leases WHERE rowid = ?", [(rowid,) for rowid, _ in stale])
    return [lease for _, lease in stale]


def claim(db: sqlite3.Connection, keys: Sequence[str], holder: Holder, *, ttl: float,
          done: set[str], labels: Mapping[str, str] | None = None) -> list[str]:
    """Lease those of ``keys`` not in ``done`` that no other holder's live lease
    withholds; returns the keys now held. A row claiming more than
    :data:`LEASE_CAP_FACTOR` TTLs from now is cut to that, for every later claimant
    too; a malformed row is replaced. Call inside a write transaction."""
    now = time.time()
    cap = now + LEASE_CAP_FACTOR * ttl
    held: list[str] = []
    for key in keys:
        if key in done:
            continue
        row = db.execute("SELECT key, holder, host, pid, expires, NULL FROM leases "
                         "WHERE key = ?", (key,)).fetchone()
        lease = read_lease(row, now) if row is not None else None
        if lease is not None and lease.problem is None and lease.holder != holder.name:
            if lease.expires > cap:
                db.execute("UPDATE leases SET expires = ? WHERE key = ?", (cap, key))
            if lease.live:  # unexpired (the cap is later than now) and alive
                continue
        db.execute("INSERT OR REPLACE INTO leases (key, holder, host, pid, expires, label) "
                   "VALUES (?, ?, ?, ?, ?, ?)",
                   (key, holder.name, holder.host, holder.pid, now + ttl,
                    (labels or {}).get(key)))
        held.append(key)
    return held


def renew(db: sqlite3.Connection, holder: Holder, *, ttl: float) -> None:
    """Extend every lease of ``holder`` to ``ttl`` seconds from now."""
    db.execute("UPDATE leases SET expires = ? WHERE holder = ?", (time.time() + ttl,
                                                                    holder.name))


def release(db: sqlite3.Connection, holder: Holder, keys: Sequence[str] | None = None) -> None:
    """Drop ``holder``'s leases (on ``keys``, or all of them)."""
    if keys is None:
        db.execute("DELETE FROM leases WHERE holder = ?", (holder.name,))
    else:
        db.executemany("DELETE FROM leases WHERE holder = ? AND key = ?",
                       [(holder.name, k) for k in keys])
