"""``lsbench fit NAME --out DIR``: train a learned approximator and save its checkpoint."""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path
from typing import TYPE_CHECKING, Any

from lsbench.cli.options import (
    DeprecatedAlias,
    add_approximator_argument,
    add_format_argument,
    add_option_argument,
    add_plugin_argument,
    add_quiet_argument,
    approximator_label,
    emit,
    parse_options,
    selected_approximator,
)
from lsbench.errors import InputError, PluginError

if TYPE_CHECKING:
    from lsbench.data.datasets import Dataset
    from lsbench.learned.budgets import TrainBudget
    from lsbench.plugins import Registry
    from lsbench.render import Table


__all__ = ["register"]


def _data(args: argparse.Namespace, split: str, size: int, path: str | None,
          registry: Registry) -> Dataset:
    from lsbench.data.datasets import load_dataset, load_split

    if path is not None:
        return load_dataset(path)
    return load_split(split, size=size, seed=args.data_seed, directory=args.data,
                      splits=registry.splits())


def _check_out(args: argparse.Namespace, target: Path) -> None:
    """Refuse, before any training, an --out that is a file, whose checkpoint folder
    ``target`` (replaced as a whole by the save) holds an input of this fit, or that
    resolves outside --out (a symbolic link out of it, as ``run`` refuses)."""
    import os

    from lsbench.cli.outputs import check_output_folder

    inputs = [("--train", args.train), ("--val", args.val), ("--data", args.data),
              *(("--plugin", plugin) for plugin in args.plugins)]
    check_output_folder(args.out, "--out", inputs=inputs, written=[target])
    root, real = Path(os.path.realpath(args.out)), Path(os.path.realpath(target))
    if root not in real.parents:
        raise InputError(f"--out {args.out}: the checkpoint folder {target} resolves to "
                         f"{real}, outside {args.out}: refused (replace the link with a "
                         "folder)", argument="--out", value=str(args.out))


def run(args: argparse.Namespace) -> int:
    import numpy as np

    from lsbench.approximator import data_identity, fit_approximator
    from lsbench.data.datasets import load_split
    from lsbench.errors import plugin_call
    from lsbench.execution.fitting import checkpoint_path
    from lsbench.learned.budgets import DEFAULT_BUDGETS, budget_text
    from lsbench.plugins import get_registry

    args.name = selected_approximator(args)
    registry = get_registry(args.plugins)
    name, options, label = approximator_label(args.name, parse_options(args.options))
    cls = registry.get(name)
    if cls.kind != "learned":
        raise InputError(f"{args.name} is a numeric approximator: it has nothing to fit",
                         argument="NAME", value=args.name)
    # A label names its own folder, the one `run --reuse-checkpoints` reads for that row.
    folder = label if label != name else cls.name
    _check_out(args, checkpoint_path(args.out, folder, args.data_seed))
    if "budget" in cls.Options.model_fields:
        options.setdefault("budget", args.budget)
    approximator = registry.create(name, **options)
    budgets: dict[str, TrainBudget] = getattr(cls, "budgets", DEFAULT_BUDGETS)
    budget = budgets.get(args.budget, DEFAULT_BUDGETS[args.budget])
    train = _data(args, "train", budget.train_size, args.train, registry)
    val = _data(args, "val", DEFAULT_BUDGETS["paper"].train_size // 5, args.val, registry)
    # Epoch and losses on stderr as the fit goes: a bar on a terminal, else a line every
    # few seconds (a log file, CI); --quiet silences it.
    progress = not args.quiet
    start = time.perf_counter()
    with plugin_call(args.name, "fit"):
        fitted = fit_approximator(approximator, train, val=val, progress=progress)
    seconds = time.perf_counter() - start
    if fitted is not approximator:
        raise PluginError(f"{args.name}.fit returned {type(fitted).__name__}, not self")
    # The layout `lsbench run --reuse-checkpoints DIR` reads: DIR/<name>/seed-<seed>/.
    with plugin_call(args.name, "save"):
        out = approximator.save(checkpoint_path(args.out, folder, args.data_seed))
    test = load_split("test", seed=args.data_seed, directory=args.data,
                      splits=registry.splits())
    with plugin_call(args.name, "predict"):
        error = np.abs(approximator.predict(test.k, test.mu, test.a) - test.zeta)
    summary = {"name": args.name, "budget": args.budget, "checkpoint": str(out),
               "train_spec_hash": data_identity(train), "train_hash": train.content_hash,
               "train_size": len(train), "fit_seconds": seconds,
               "test_spec_hash": data_identity(test), "test_hash": test.content_hash,
               "test_mae": float(error.mean()), "test_max_abs": float(error.max())}
    history = getattr(approximator, "history", None)
    if history is not None:
        summary |= {"epochs": len(history.train_loss), "best_epoch": history.best_epoch,
                    "train_loss": history.train_loss[-1],
                    "val_loss": history.val_loss[history.best_epoch] if history.val_loss
                    else None,
                    "loss_history": {"train_loss": list(history.train_loss),
                                     "val_loss": list(history.val_loss)}}
    if args.format == "json":
        print(json.dumps(summary, sort_keys=True))
        return 0
    if args.format is not None:
        emit(summary_tables(summary), args)
        return 0
    # The budget in force, from the approximator's registered budgets and its options.
    in_force = (approximator.budget() if callable(getattr(approximator, "budget", None))
                else budget)
    print(f"{args.name} ({args.budget}: {budget_text(in_force, samples=False)}) trained on "
          f"{len(train)} samples in {seconds:.1f} s, saved to {out}")
    shown = [key for key in SHOWN if summary.get(key) is not None]
    # The widest key and a space: train_spec_hash is longer than the others.
    width = max((len(key) for key in shown), default=0) + 1
    for key in shown:
        value = summary[key]
        print(f"  {key:<{width}}{value:.4g}" if isinstance(value, float)
              else f"  {key:<{width}}{value}")
    if history is not None and history.train_loss:
        print("\n".join(history_lines(history.train_loss, history.val_loss,
                                       history.best_epoch)))
    return 0


# The summary's fields the text output shows, in order.
SHOWN = ("train_spec_hash", "epochs", "best_epoch", "train_loss", "val_loss", "test_mae",
         "test_max_abs")


def summary_tables(summary: dict[str, Any]) -> list[Table]:
    """``--format table|md|csv``: the summary's fields (one row each) and, for a fit
    with a history, the loss per epoch (normalised MSE)."""
    from lsbench.render import Field, Table, fields_table

    fields = fields_table(f"{summary['name']} ({summary['budget']})", summary, digits=".4g",
                          skip=("loss_history",))
    tables = [fields]
    history = summary.get("loss_history")
    if history and history["train_loss"]:
        losses = Table(title="loss history (normalised MSE)",
                       fields=[Field("epoch", "epoch", True), Field("train", "train", True),
                               Field("val", "val", True)])
        val = history["val_loss"]
        for epoch, train in enumerate(history["train_loss"]):
            v = val[epoch] if epoch < len(val) else None
            losses.add([str(epoch + 1), f"{train:.3e}", "-" if v is None else f"{v:.3e}"],
                       {"epoch": epoch + 1, "train": train, "val": v})
        tables.append(losses)
    return tables


def history_lines(train: list[float], val: list[float], best: int, rows: int = 10) -> list[str]:
    """The loss history (normalised MSE per epoch) as a small table: at most ``rows``
    epochs, evenly spaced, the first, the best (marked) and the last included."""
    count = len(train)
    shown = sorted({0, best, count - 1,
                    *(round(i * (count - 1) / max(rows - 1, 1)) for i in range(rows))})
    lines = ["  loss history (normalised MSE)", "    epoch   train       val"]
    for epoch in shown:
        v = f"{val[epoch]:.3e}" if epoch < len(val) else "-"
        mark = "  best" if epoch == best else ""
        lines.append(f"    {epoch + 1:>5}   {train[epoch]:.3e}   {v}{mark}")
    return lines


def register(subparsers: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    from lsbench.learned.budgets import BUDGET_NAMES

    parser = subparsers.add_parser(
        "fit", help="train a learned approximator and save it",
        description="Train approximator NAME on the train split (early stopping on val), "
        "save weights, options and the training set's identity (of its specification, "
        "the same on every machine) to --out, and report the test split's MAE and max |e|.")
    add_approximator_argument(parser, what="a learned approximator")
    parser.add_argument("--budget", choices=BUDGET_NAMES, default="quick",
                        help="training budget preset; its samples, epochs, batch size and "
                        "patience are NAME's own (`lsbench list --options NAME` lists them), "
                        "and the first line of the output says them")
    parser.add_argument("-o", "--out", required=True, metavar="DIR",
                        help="checkpoint folder: the weights go to DIR/<name>/seed-<seed>/ "
                        "(a label's own folder for a label), the layout `lsbench run "
                        "--reuse-checkpoints DIR` reads")
    parser.add_argument("--data", metavar="DIR", help="dataset cache [default: "
                        "$LSBENCH_DATA, else the user data directory]")
    parser.add_argument("--data-seed", dest="data_seed", type=int, default=0, metavar="N",
                        help="base seed of the train, val and test splits; also names the "
                        "checkpoint's seed-<N> folder (`evaluate --checkpoint-seed N` loads it)")
    parser.add_argument("--seed", dest="data_seed", type=int, metavar="N",
                        action=DeprecatedAlias, new="--data-seed")
    parser.add_argument("--train", metavar="FILE.npz", help="train on this dataset file")
    parser.add_argument("--val", metavar="FILE.npz", help="validate on this dataset file")
    add_quiet_argument(parser)
    add_format_argument(parser, default="a text summary and the loss history; json: one "
                        "JSON object")
    add_option_argument(parser)
    add_plugin_argument(parser)
    parser.set_defaults(handler=run)
