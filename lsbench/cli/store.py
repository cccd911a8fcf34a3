"""``lsbench store``: maintenance of a results store (check, leases, imports, prune)."""

from __future__ import annotations

import argparse
import sys
from datetime import UTC, datetime
from pathlib import Path
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from lsbench.storage.store import PrunedCell, PruneSelection, Store

__all__ = ["register"]

PRUNE_HELP = (
    "Delete stored cells: every attempt (the whole history) of the cells that match ALL "
    "the criteria given (each repeatable criterion matches any of its values). The results "
    "store is append-only; prune is its one exception, for results no longer wanted: "
    "configurations dropped from a suite file (--not-in-suite-file), a plugin's rows "
    "(--approximator, --label), a whole suite (--suite), or the cells one `lsbench import` "
    "wrote (--import ID; `lsbench store imports` lists them). The count of what matches is "
    "printed before anything is deleted; --dry-run lists it and deletes nothing. The "
    "deletion is one transaction, noted in the store's `prunes` table. Exit code 0, or 2 "
    "for a bad criterion.")


def register(subparsers: Any) -> None:
    from lsbench.cli.options import add_format_argument, add_plugin_argument, add_store_argument

    parser = subparsers.add_parser(
        "store", help="inspect and tidy the results store",
        description="Maintenance of the results store.")
    actions = parser.add_subparsers(
        dest="action", required=True, metavar="ACTION",
        help="check: the full integrity check; leases: who computes which cell; imports: "
        "the recorded imports; prune: delete cells")
    check = actions.add_parser(
        "check", help="run the full integrity check",
        description="Run SQLite's full integrity_check on the store (every page, index and "
        "constraint) and read every record against the results schema. Exit code 0 when "
        "sound, 2 when damaged (each problem on its own line), read-only throughout.")
    add_store_argument(check)
    check.set_defaults(handler=handle_check)

    leases = actions.add_parser(
        "leases", help="list the leases of running (or stopped) runs",
        description="List the store's leases: which run (host:pid) computes which cell, "
        "until when, and whether the lease is live (unexpired, its process alive where "
        "this host can tell), stale, or malformed (a row whose expiry or pid is not a "
        "number: shown with what is wrong). Neither a stale nor a malformed lease withholds "
        "its cell; --clear deletes both (`lsbench run --force` does too).")
    add_store_argument(leases)
    leases.add_argument("--clear", action="store_true", help="delete the stale leases")
    add_format_argument(leases)
    leases.set_defaults(handler=handle_leases)

    imports = actions.add_parser(
        "imports", help="list the imports recorded in the store",
        description="List every `lsbench import` recorded in the store (stores from before "
        "schema version 4 did not record them): its id (for `store prune --import ID`), "
        "file, suite, time and the cells it wrote that are still stored.")
    add_store_argument(imports)
    add_format_argument(imports)
    imports.set_defaults(handler=handle_imports)

    prune = actions.add_parser("prune", help="delete cells (the append-only exception)",
                               description=PRUNE_HELP)
    add_store_argument(prune)
    prune.add_argument("-s", "--suite", dest="suites", action="append", default=[], metavar="NAME",
                       help="cells of this suite (repeatable)")
    prune.add_argument("-a", "--approximator", dest="approximators", action="append", default=[],
                       metavar="NAME", help="cells of this approximator, every configuration "
                       "of it; a configuration label, NAME[KEY=VALUE,...], is --label's "
                       "(repeatable)")
    prune.add_argument("--label", dest="labels", action="append", default=[],
                       metavar="LABEL", help="cells of this board row: a configuration's "
                       "label, or an unswept approximator's name (repeatable)")
    prune.add_argument("--not-in-suite-file", type=Path, metavar="SUITE.json",
                       help="cells of this file's suite that its current definition no "
                       "longer has (another configuration, task, seed or dataset)")
    add_plugin_argument(prune)
    prune.add_argument("--import", dest="import_id", type=int, metavar="ID",
                       help="the cells that import ID wrote (`lsbench store imports`)")
    prune.add_argument("--dry-run", action="store_true",
                       help="list what would be deleted, and delete nothing")
    prune.set_defaults(handler=handle_prune)


def handle_check(args: argparse.Namespace) -> int:
    from lsbench.cli.safe import escape_controls
    from lsbench.storage.store import Store, StoreError, resolve_store_path

    path = resolve_store_path(args.store)
    with Store(path, readonly=True, quick_check=False) as store:
        problems = store.check()
        try:
            cells: int | str = store.count_cells()
        except StoreError:
            cells = "unknown"
        version = store.version
    if problems:
        for problem in problems:
            print(escape_controls(f"{path}: {problem}", one_line=True), file=sys.stderr)
        print(f"{path}: damaged ({len(problems)} problems)", file=sys.stderr)
        return 2
    print(f"{path}: ok ({cells} cell attempts, store schema version {version})")
    return 0


def _when(timestamp: float) -> str:
    """A lease's expiry as UTC time; one outside what a date can show (1e12 is the year
    33658), as how far it lies, so that no row makes the listing fail."""
    if timestamp != timestamp:  # NaN: a malformed row, its problem says why
        return "?"
    try:
        return datetime.fromtimestamp(timestamp, UTC).isoformat(timespec="seconds")
    except (OverflowError, ValueError, OSError):
        return "after 9999-12-31" if timestamp > 0 else "before 0001-01-01"


def handle_leases(args: argparse.Namespace) -> int:
    from lsbench.cli.options import emit
    from lsbench.render import Field, Table
    from lsbench.storage.store import Store, resolve_store_path

    path = resolve_store_path(args.store)
    with Store(path, readonly=not args.clear) as store:
        cleared = store.clear_stale_leases() if args.clear else []
        leases = store.leases()
    malformed = sum(lease.state == "malformed" for lease in leases)
    notes = [f"cleared {len(cleared)} stale leases"] if args.clear else []
    if malformed:
        notes.append(f"{malformed} malformed rows withhold no cell; --clear drops them")
    table = Table(title=f"{len(leases)} leases in {path}",
                  fields=[Field("key", "cell key"), Field("label", "cell"),
                          Field("holder", "holder"), Field("expires", "expires (UTC)"),
                          Field("state", "state"), Field("problem", "problem")],
                  note="; ".join(notes))
    for lease in leases:
        holder = f"{lease.host}:{lease.pid}"
        # JSON has no NaN: a malformed row's expiry is null, its problem says why.
        expires = None if lease.problem is not None else lease.expires
        table.add([lease.key, lease.label or "", holder, _when(lease.expires), lease.state,
                   lease.problem or ""],
                  {"key": lease.key, "label": lease.label, "host": lease.host,
                   "pid": lease.pid, "expires": expires, "state": lease.state,
                   "problem": lease.problem})
    emit([table], args)
    return 0


def handle_imports(args: argparse.Namespace) -> int:
    from lsbench.cli.options import emit
    from lsbench.render import Field, Table
    from lsbench.storage.store import Store, resolve_store_path

    path = resolve_store_path(args.store)
    with Store(path, readonly=True) as store:
        imports = store.imports()
    table = Table(title=f"{len(imports)} imports in {path}",
                  fields=[Field("id", "id", True), Field("source", "file"),
                          Field("suite", "suite"), Field("imported_at", "imported (UTC)"),
                          Field("cells", "cells", True)])
    for number, source, suite, when, cells in imports:
        table.add([str(number), source, suite, when, str(cells)],
                  {"id": number, "source": source, "suite": suite, "imported_at": when,
                   "cells": cells})
    emit([table], args)
    return 0


def _selection(args: argparse.Namespace, store: Store) -> PruneSelection:
    from lsbench.errors import InputError
    from lsbench.storage.store import PruneSelection

    keep_suite, keep_keys = None, None
    if args.not_in_suite_file is not None:
        from lsbench.execution.plan import expand
        from lsbench.plugins import get_registry
        from lsbench.suites import load_suite

        suite = load_suite(args.not_in_suite_file)
        keep_suite = suite.name
        keep_keys = frozenset(c.key for c in expand(suite, registry=get_registry(args.plugins)))
    if args.import_id is not None:
        known = [number for number, *_ in store.imports()]
        if args.import_id not in known:
            listed = ", ".join(map(str, known)) or "none recorded"
            raise InputError(f"--import {args.import_id}: no such import in {store.path} "
                             f"(its imports: {listed})", argument="--import",
                             value=args.import_id)
    # A configuration label given as an approximator is one board row, as --label names it.
    names = tuple(a for a in args.approximators if "[" not in a)
    labels = (*args.labels, *(a for a in args.approximators if "[" in a))
    return PruneSelection(suites=tuple(args.suites), approximators=names,
                          labels=labels, keep_suite=keep_suite,
                          keep_keys=keep_keys, import_id=args.import_id)


def _count_line(cells: list[PrunedCell], selection: PruneSelection, dry_run: bool) -> str:
    records = sum(c.records for c in cells)
    verb = "would delete" if dry_run else "deleting"
    return (f"{len(cells)} cell attempts ({records} records) match {selection.describe()}: "
            f"{verb} them")


def handle_prune(args: argparse.Namespace) -> int:
    from lsbench.cli.safe import escape_controls
    from lsbench.storage.store import Store, resolve_store_path

    path = resolve_store_path(args.store)
    with Store(path, readonly=args.dry_run) as store:
        selection = _selection(args, store)

        def announce(cells: list[PrunedCell]) -> None:
            # Printed (and flushed) inside the transaction, before the first delete.
            print(escape_controls(_count_line(cells, selection, args.dry_run)), flush=True)
            if args.dry_run:
                for c in cells:
                    origin = f", import {c.import_id}" if c.import_id is not None else ""
                    print(escape_controls(f"  {c.suite} · {c.row_name} · {c.task} · seed "
                                          f"{c.seed}: {c.status}, {c.records} records"
                                          f"{origin} (cell {c.key})", one_line=True))

        pruned = store.prune(selection, dry_run=args.dry_run, announce=announce)
    if not args.dry_run:
        print(f"deleted {len(pruned)} cell attempts ({sum(c.records for c in pruned)} "
              f"records) from {path}")
    return 0
