"""The training loop every learned approximator shares.

Mini-batch AdamW on the mean squared error, with a per-step cosine schedule from the
initial learning rate to zero over the whole budget, early stopping on a validation
set (the best weights are restored), and a rich progress bar that shows the losses.
Seeded and deterministic on CPU: the initial weights come from ``torch.manual_seed``
and the batch order from a generator of its own, so the same seed, data and thread
count give bit-identical weights.

Budgets (:class:`TrainBudget`, :mod:`lsbench.learned.budgets`) name the epochs and
batch size of a fit: ``test``, ``quick`` and ``paper``, each approximator with numbers
of its own (``lsbench list --options NAME`` lists them).
"""

from __future__ import annotations

import math
import sys
import time
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager
from dataclasses import dataclass, field
from typing import Literal

import torch

from lsbench.learned.budgets import BUDGET_NAMES, DEFAULT_BUDGETS, BudgetName, TrainBudget
from lsbench.progress import progress_bar

__all__ = [
    "BUDGET_NAMES",
    "DEFAULT_BUDGETS",
    "BudgetName",
    "TrainBudget",
    "TrainConfig",
    "TrainResult",
    "torch_threads",
    "train_model",
]

@dataclass(frozen=True)
class TrainConfig:
    """Everything :func:`train_model` needs besides the model and the data."""

    epochs: int
    batch_size: int
    lr: float
    weight_decay: float = 0.0
    patience: int | None = None
    seed: int = 0
    threads: int | None = 1
    progress: bool = False
    description: str = "training"
    # Full-batch L-BFGS iterations after the AdamW epochs (0: none): a second-order polish
    # that small float64 networks can afford where first-order steps stall.
    lbfgs_steps: int = 0
    # The validation score that picks the kept epoch: "mse" (the loss) or "mae" (the
    # paper's released code keeps its best-validation-MAE checkpoint).
    select: Literal["mse", "mae"] = "mse"
    # Where stderr is not a terminal, progress is one line per epoch at most this often
    # (seconds), the first and last epoch always.
    log_interval_s: float = 5.0


@dataclass
class TrainResult:
    """Losses per epoch (normalised MSE), the epoch whose weights were kept, and time."""

    train_loss: list[float] = field(default_factory=list)
    val_loss: list[float] = field(default_factory=list)
    best_epoch: int = 0
    seconds: float = 0.0
    stopped_early: bool = False

    def as_dict(self) -> dict[str, object]:
        return {"train_loss": self.train_loss, "val_loss": self.val_loss,
                "best_epoch": self.best_epoch, "seconds": self.seconds,
                "stopped_early": self.stopped_early}


@contextmanager
def torch_threads(threads: int | None) -> Iterator[None]:
    """Run the block with ``threads`` intra-op threads (None: leave torch's setting).

    Sets (and restores) the count only when it differs: ``set_num_threads`` costs more
    than a batch-1 forward pass of a small network, and predict runs this every call.
    """
    before = torch.get_num_threads()
    wanted = before if threads is None else max(1, threads)
    if wanted == before:
        yield
        return
    torch.set_num_threads(wanted)
    try:
        yield
    finally:
        torch.set_num_threads(before)


def _snapshot(model: torch.nn.Module) -> dict[str, torch.Tensor]:
    """A copy of the model's tensors: a library's non-tensor state entries (neuraloperator's
    ``_metadata``) are left out, since ``load_state_dict`` would refuse them as unexpected."""
    return {key: value.detach().clone() for key, value in model.state_dict().items()
            if isinstance(value, torch.Tensor)}


def _cosine(total_steps: int) -> Callable[[int], float]:
    return lambda step: 0.5 * (1.0 + math.cos(math.pi * min(step, total_steps) / total_steps))


def _errors(model: torch.nn.Module, inputs: Sequence[torch.Tensor], target: torch.Tensor,
            batch_size: int) -> tuple[float, float]:
    """Mean squared and mean absolute error over a whole set, in chunks, without gradients."""
    model.eval()
    squared = absolute = 0.0
    with torch.no_grad():
        for start in range(0, target.shape[0], batch_size):
            chunk = slice(start, start + batch_size)
            error = model(*(x[chunk] for x in inputs)) - target[chunk]
            squared += float((error ** 2).sum())
            absolute += float(error.abs().sum())
    rows = max(1, target.shape[0])
    return squared / rows, absolute / rows


def _mse(model: torch.nn.Module, inputs: Sequence[torch.Tensor], target: torch.Tensor,
         batch_size: int) -> float:
    """Mean squared error over a whole set, evaluated in chunks without gradients."""
    return _errors(model, inputs, target, batch_size)[0]


class _Reporter:
    """Training progress on stderr: a bar with the losses on a terminal; elsewhere (a log
    file, CI) one line per epoch at most every ``log_interval_s`` seconds."""

    def __init__(self, config: TrainConfig) -> None:
        self.config = config
        self.lines = config.progress and not sys.stderr.isatty()
        self.bar = progress_bar(
            fields=("loss {task.fields[loss]:.3e}  val {task.fields[val]:.3e}",),
            transient=True, disable=not config.progress or self.lines)
        self.start = time.perf_counter()
        self.last: float | None = None

    def __enter__(self) -> _Reporter:
        self.bar.__enter__()
        self.task = self.bar.add_task(self.config.description, total=self.config.epochs,
                                      loss=math.nan, val=math.nan)
        return self

    def __exit__(self, *exc: object) -> None:
        self.bar.__exit__(None, None, None)

    def epoch(self, epoch: int, result: TrainResult, last: bool) -> None:
        val = result.val_loss[-1] if result.val_loss else math.nan
        self.bar.update(self.task, advance=1, loss=result.train_loss[-1], val=val)
        if not self.lines:
            return
        now = time.perf_counter()
        if not (last or self.last is None or now - self.last >= self.config.log_interval_s):
            return
        self.last = now
        shown = (f"  val {val:.3e} (best epoch {result.best_epoch + 1})" if result.val_loss
                 else "")
        print(f"{self.config.description}: epoch {epoch + 1}/{self.config.epochs}  train "
              f"{result.train_loss[-1]:.3e}{shown}  {now - self.start:.0f} s",
              file=sys.stderr, flush=True)


def train_model(model: torch.nn.Module, inputs: Sequence[torch.Tensor], target: torch.Tensor,
                config: TrainConfig, *,
                val: tuple[Sequence[torch.Tensor], torch.Tensor] | None = None) -> TrainResult:
    """Fit ``model`` so that ``model(*inputs)`` matches ``target`` (B,) in the MSE sense.

    ``inputs`` are tensors with the batch on their first axis; targets are already
    normalised. With ``val`` the weights of the epoch with the lowest validation MSE
    (or MAE: ``config.select``) are restored at the end, and training stops after
    ``patience`` epochs without a new best. Returns the loss history; the model is
    modified in place. ``config.progress`` reports each epoch's losses (:class:`_Reporter`).
    """
    start = time.perf_counter()
    size = int(target.shape[0])
    steps_per_epoch = math.ceil(size / config.batch_size)
    optimizer = torch.optim.AdamW(model.parameters(), lr=config.lr,
                                  weight_decay=config.weight_decay)
    schedule = torch.optim.lr_scheduler.LambdaLR(
        optimizer, _cosine(config.epochs * steps_per_epoch))
    order = torch.Generator().manual_seed(config.seed)
    result = TrainResult()
    best = math.inf
    best_state = _snapshot(model)
    with torch_threads(config.threads), _Reporter(config) as report:
        for epoch in range(config.epochs):
            model.train()
            running = 0.0
            for index in torch.randperm(size, generator=order).split(config.batch_size):
                optimizer.zero_grad(set_to_none=True)
                loss = torch.mean((model(*(x[index] for x in inputs)) - target[index]) ** 2)
                loss.backward()
                optimizer.step()
                schedule.step()
                running += float(loss.detach()) * index.numel()
            result.train_loss.append(running / size)
            score = result.train_loss[-1]
            if val is not None:
                mse, mae = _errors(model, val[0], val[1], 1024)
                result.val_loss.append(mse)
                score = mae if config.select == "mae" else mse
            if score < best:
                best, result.best_epoch = score, epoch
                if val is not None:
                    best_state = _snapshot(model)
            stop = config.patience is not None and epoch - result.best_epoch >= config.patience
            report.epoch(epoch, result, last=stop or epoch == config.epochs - 1)
            if stop:
                result.stopped_early = True
                break
        if config.lbfgs_steps:
            model.load_state_dict(best_state if val is not None else _snapshot(model))
            best = _polish(model, inputs, target, config, val, result, best)
            best_state = _snapshot(model)
    if val is not None:
        model.load_state_dict(best_state)
    model.eval()
    result.seconds = time.perf_counter() - start
    return result


def _polish(model: torch.nn.Module, inputs: Sequence[torch.Tensor], target: torch.Tensor,
            config: TrainConfig, val: tuple[Sequence[torch.Tensor], torch.Tensor] | None,
            result: TrainResult, best: float) -> float:
    """Full-batch L-BFGS from the current weights; keeps them only if validation improves."""
    before = _snapshot(model)
    optimizer = torch.optim.LBFGS(model.parameters(), lr=1.0, max_iter=config.lbfgs_steps,
                                  history_size=50, line_search_fn="strong_wolfe",
                                  tolerance_grad=1e-14, tolerance_change=1e-16)
    model.train()

    def closure() -> torch.Tensor:
        optimizer.zero_grad(set_to_none=True)
        loss = torch.mean((model(*inputs) - target) ** 2)
        loss.backward()
        return loss

    optimizer.step(closure)
    score = _mse(model, inputs, target, 4096)
    result.train_loss.append(score)
    if val is not None:
        mse, mae = _errors(model, val[0], val[1], 4096)
        result.val_loss.append(mse)
        score = mae if config.select == "mae" else mse
    if score < best and math.isfinite(score):
        result.best_epoch = len(result.train_loss) - 1
        return score
    model.load_state_dict(before)
    return best
