"""``lsbench evaluate NAME --data DATA.npz``: score one approximator on the user's own cases."""

from __future__ import annotations

import argparse
import json
import math

from lsbench.cli.options import (
    add_approximator_argument,
    add_checkpoint_arguments,
    add_format_argument,
    add_option_argument,
    add_plugin_argument,
    approximator_label,
    check_label_options,
    emit,
    output_format,
    parse_options,
    selected_approximator,
)
from lsbench.errors import InputError, LsbenchError, PluginError

__all__ = ["register"]

KEYS = ("mae", "rmse", "max_abs", "p95_abs", "mean_residual", "max_residual", "count")


def run(args: argparse.Namespace) -> int:
    from lsbench.execution.fitting import checkpoint_leaf
    from lsbench.plugins import get_registry
    from lsbench.tasks.evaluate import evaluate, load_evaluation_data

    args.name = selected_approximator(args)
    data = load_evaluation_data(args.data)
    registry = get_registry(args.plugins)
    if args.checkpoint is None and args.checkpoint_seed is not None:
        raise InputError("--checkpoint-seed picks a checkpoint: it needs --checkpoint DIR",
                         argument="--checkpoint-seed", value=args.checkpoint_seed)
    name, label_options, label = approximator_label(args.name)
    options = parse_options(args.options)
    if args.checkpoint is None:
        approximator = registry.create(name, **label_options, **options)
    else:
        registry.get(name)  # an unknown name is said before the folder is looked at
        folder = label if label_options else registry.get(name).name
        approximator = registry.create(
            name, checkpoint=checkpoint_leaf(args.checkpoint, folder, args.checkpoint_seed),
            **options)
        check_label_options(approximator, label_options, args.name)
    if not approximator.is_fitted:
        raise InputError(
            f"{args.name} is a learned approximator: pass --checkpoint DIR with its trained "
            "state", argument="--checkpoint",
        )
    try:
        scores = evaluate(approximator, data)
    except LsbenchError:
        raise
    except Exception as exc:
        raise PluginError(f"{args.name} failed on {args.data}: {type(exc).__name__}: {exc}"
                          ) from exc
    values = scores.model_dump()
    if output_format(args) == "json":
        # JSON has no infinity: a residual that overflows float64 is written as null.
        print(json.dumps({key: (None if isinstance(v, float) and not math.isfinite(v) else v)
                          for key, v in values.items()}))
        return 0
    from lsbench.render import Field, Table

    labels = "given" if data.labelled else "exact operator"
    table = Table(title=f"{args.name} on {args.data} ({scores.count} cases, labels: {labels})",
                  fields=[Field("score", "score"), Field("value", "value", True)])
    for key in KEYS:
        value = values[key]
        table.add([key, str(value) if key == "count" else format(value, ".6g")],
                  {"score": key, "value": value})
    emit([table], args)
    return 0


def register(subparsers: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    parser = subparsers.add_parser(
        "evaluate", help="score one approximator on cases from an .npz file",
        description="Score approximator NAME on DATA.npz (arrays a, k, mu and optionally "
        "zeta; without zeta the exact operator labels the cases). Prints mae, rmse, "
        "max_abs, p95_abs, the residual |F(zeta_hat) - 1| and the count.",
    )
    add_approximator_argument(parser)
    parser.add_argument("--data", required=True, metavar="DATA.npz", help="the cases")
    add_checkpoint_arguments(parser)
    add_format_argument(parser)
    add_option_argument(parser)
    add_plugin_argument(parser)
    parser.set_defaults(handler=run)
