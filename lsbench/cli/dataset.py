"""``lsbench dataset build|info``: create the benchmark's datasets and describe them."""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import TYPE_CHECKING, Any

from lsbench.cli.options import add_format_argument, add_plugin_argument, emit

if TYPE_CHECKING:
    from lsbench.components import SplitInfo
    from lsbench.data.datasets import Dataset
    from lsbench.render import Table


__all__ = ["register"]


def _registered(args: argparse.Namespace) -> dict[str, SplitInfo]:
    """The splits of the registry of ``--plugin`` files (the built-in ones included)."""
    from lsbench.plugins import get_registry

    return get_registry(args.plugins).splits()


def _split(args: argparse.Namespace) -> Dataset:
    from lsbench.data.datasets import load_split

    return load_split(args.split, size=args.size, seed=args.seed, n=args.n,
                      directory=args.data, splits=_registered(args))


def summary_table(summary: dict[str, Any]) -> Table:
    """``--format table|md|csv``: a dataset's summary fields, one row each."""
    from lsbench.render import fields_table

    return fields_table(f"{summary['split']}: {summary['size']} samples on n = {summary['n']}",
                        summary)


def splits_table(cache: str, rows: dict[str, dict[str, Any]]) -> Table:
    """``--format table|md|csv`` of ``dataset info`` without a target: one row per split."""
    from lsbench.render import Field, Table

    table = Table(title=f"splits (cache: {cache})",
                  fields=[Field("split", "split"), Field("size", "size", True),
                          Field("n", "n", True), Field("description", "description")])
    for name, row in rows.items():
        table.add([name, str(row["size"]), str(row["n"]), row["description"]],
                  {"split": name, **row})
    return table


def _print(summary: dict[str, Any], args: argparse.Namespace,
           path: Path | None = None) -> None:
    if path is not None:
        summary = {**summary, "path": str(path)}
    if args.format == "json":
        print(json.dumps(summary, sort_keys=True))
        return
    if args.format is not None:
        emit([summary_table(summary)], args)
        return
    print(f"{summary['split']}: {summary['size']} samples on n = {summary['n']} "
          f"(A = {summary['A']:g})")
    print(f"  spec_hash     {summary['spec_hash']}")
    print(f"  content_hash  {summary['content_hash']}")
    print(f"  zeta          [{summary['zeta_min']:.6g}, {summary['zeta_max']:.6g}]")
    print(f"  R0            [{summary['R0_min']:.6g}, {summary['R0_max']:.6g}]")
    if path is not None:
        print(f"  path          {path}")


def build(args: argparse.Namespace) -> int:
    from lsbench.cli.outputs import check_output_file
    from lsbench.data.datasets import save_dataset

    if args.out:
        check_output_file(args.out, "--out", inputs=[("--plugin", p) for p in args.plugins])
    dataset = _split(args)
    path = save_dataset(dataset, args.out) if args.out else None
    _print(dataset.summary(), args, path)
    return 0


def info(args: argparse.Namespace) -> int:
    from lsbench.data.datasets import data_dir, load_dataset

    if args.target is None:
        rows = {name: {"size": s.size, "n": s.n or 501, "description": s.description}
                for name, s in _registered(args).items()}
        if args.format == "json":
            print(json.dumps({"data_dir": str(data_dir(args.data)), "splits": rows}))
            return 0
        if args.format is not None:
            emit([splits_table(str(data_dir(args.data)), rows)], args)
            return 0
        print(f"splits (cache: {data_dir(args.data)})")
        for name, row in rows.items():
            print(f"  {name:<14}{row['size']:>6}  n={row['n']:<5} {row['description']}")
        return 0
    target = Path(args.target)
    if target.suffix == ".npz" or target.is_file():
        _print(load_dataset(target).summary(), args, target)
        return 0
    args.split = args.target
    _print(_split(args).summary(), args)
    return 0


def _common(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--size", type=int, help="number of samples [default: the split's]")
    parser.add_argument("--data-seed", dest="seed", type=int, default=0, metavar="N",
                        help="base seed of the split, as `lsbench fit --data-seed N` builds "
                        "it (--seed is the same)")
    parser.add_argument("--seed", dest="seed", type=int, metavar="N", help=argparse.SUPPRESS)
    parser.add_argument("--n", type=int,
                        help="grid points [default: 501; grid-* splits fix theirs]")
    parser.add_argument("--data", metavar="DIR", help="dataset cache [default: "
                        "$LSBENCH_DATA, else the user data directory]")
    add_format_argument(parser, default="a text summary; table, md, csv: its fields (or "
                        "the list of splits) as a table; json: one JSON object")
    add_plugin_argument(parser)


def register(subparsers: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    parser = subparsers.add_parser(
        "dataset", help="build or describe the benchmark's datasets",
        description="Build a split (cached by its spec, content-hashed) or describe a split "
        "or a file. spec_hash is the identity results and checkpoints record (of the "
        "split's specification); content_hash checks a file's integrity.")
    actions = parser.add_subparsers(dest="action", required=True,
                                    parser_class=type(parser), help="build or info")
    build_parser = actions.add_parser(
        "build", help="build (or fetch from the cache) one split",
        description="Build one split (`lsbench dataset info` lists them).")
    # Checked by load_split, not argparse: the split names live with the data, which
    # the parser does not import (the CLI starts without scipy).
    build_parser.add_argument("split", help="which split (see `lsbench dataset info`)")
    build_parser.add_argument("-o", "--out", metavar="FILE.npz",
                              help="also write it here (input of lsbench evaluate)")
    _common(build_parser)
    build_parser.set_defaults(handler=build)
    info_parser = actions.add_parser(
        "info", help="describe a split, a dataset file, or list the splits",
        description="Describe SPLIT or FILE.npz (hash verified); without one, list splits.")
    info_parser.add_argument("target", nargs="?", metavar="SPLIT|FILE.npz",
                             help="a split name or a dataset file [default: list the splits]")
    _common(info_parser)
    info_parser.set_defaults(handler=info)
