"""What the torch-based approximators share: fit, predict, save, load.

A subclass of :class:`TorchApproximator` supplies two things:

- ``_encode(k, mu, grid)``: the model inputs computed from float64 torch profiles (B, n),
  differentiably, plus an ``offset`` (B,) the network corrects (zero, or a classical
  estimate such as Euler–Lotka's ``ln R0 / T``);
- ``_make_core(grid, inputs)``: the network, with its input normalisation fitted on the
  training inputs (``inputs is None`` when rebuilding from a checkpoint).

The base class fits the output normalisation on the training split, trains with
:func:`lsbench.learned.training.train_model`, predicts
``ζ̂ = offset + mean + std · net(inputs)`` in float64, and saves and loads checkpoints
(:mod:`lsbench.learned.checkpoints`). The exact features of the paper's Figure 1 are in
:mod:`lsbench.learned.features`.

This module imports torch only inside the methods that build, fit, run or load a model,
so registering a learned approximator (``lsbench list``) costs no torch import.

Devices: option ``device`` (``cpu``, ``cuda``, ``auto``: CUDA when torch sees a device,
else the CPU) places the network for fit and predict; features are encoded on the CPU in
float64 and moved.

Inference: ``predict`` runs under ``torch.inference_mode()`` (no autograd state, no
version counters). At batch 1 or 2 (the closed loops) it pays for little besides the
network and the encoding: the grid is validated once per distinct ``a``, each profile is
copied once into a float64 tensor (never a view of the caller's array) and cast once to
the network's dtype, the output once back to float64; up to :data:`SMALL_BATCH` rows run
on one intra-op thread (at batch 1 a second thread made the forward pass 1.1 to 4.5
times slower, never faster, for the four built-in networks on a 2-core machine:
``benchmarks/bench_predict_overhead.py``), and threads are set only when they differ.
Tensors cached across calls must be built outside inference mode
(:func:`lsbench.learned.features.constant_cache`), or a later fit could not use them.
"""

from __future__ import annotations

from abc import abstractmethod
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any, ClassVar, Literal, Self

import numpy as np
from numpy.typing import ArrayLike, NDArray
from pydantic import Field, ValidationError

from lsbench.approximator import (
    Approximator,
    ApproximatorOptions,
    LabelledSet,
    NotFittedError,
    data_identity,
)
from lsbench.errors import InputError, validation_problem
from lsbench.grid import AgeGrid, age_grid, as_grid
from lsbench.learned.budgets import DEFAULT_BUDGETS, BudgetName, TrainBudget
from lsbench.validation import as_profile, as_scalar_batch

if TYPE_CHECKING:
    import torch

    from lsbench.learned.features import Tensors
    from lsbench.learned.model import NormalisedModel
    from lsbench.learned.training import TrainResult

__all__ = ["DEVICES", "SMALL_BATCH", "Device", "LearnedOptions", "TorchApproximator",
           "resolve_device"]

FloatArray = NDArray[np.float64]
# Rows per forward pass at inference: bounds memory for the (B, C, n) activations.
CHUNK = 2048
# Batches of at most this many rows predict on one intra-op thread whatever ``threads``
# says: their operations are too small to share, and a second thread costs more in
# synchronisation than it saves (measured at batch 1: benchmarks/bench_predict_overhead.py).
SMALL_BATCH = 8

Device = Literal["cpu", "cuda", "auto"]
DEVICES: tuple[Device, ...] = ("cpu", "cuda", "auto")


def resolve_device(device: str) -> torch.device:
    """The torch device of option ``device``; ``cuda`` without a CUDA device is an error."""
    import torch

    if device not in DEVICES:
        raise InputError(f"device must be one of {', '.join(DEVICES)}, got {device!r}",
                         argument="device", value=device)
    available = torch.cuda.is_available()
    if device == "cuda" and not available:
        raise InputError("device 'cuda' was asked for, but torch finds no CUDA device on "
                         "this machine (use 'cpu' or 'auto')", argument="device", value=device)
    return torch.device("cuda" if device == "cuda" or (device == "auto" and available)
                        else "cpu")


def device_label(device: torch.device) -> str:
    """``cpu``, or ``cuda:<name of the GPU>`` (what the cost task records)."""
    import torch

    if device.type == "cuda":
        return f"cuda:{torch.cuda.get_device_name(device)}"
    return device.type


class LearnedOptions(ApproximatorOptions):
    """Options shared by the learned approximators.

    ``budget`` picks epochs, batch size, patience, grid stride and L-BFGS steps
    (:class:`TrainBudget`); the fields of the same names override the budget's when given.
    ``device`` places the network (see the module docstring).
    """

    budget: BudgetName = Field(default="quick", description=(
        "training budget preset: its epochs, batch size, patience, grid stride and L-BFGS "
        "steps, which each approximator sets for itself (the presets are listed under "
        "lsbench list --options NAME)"))
    epochs: int | None = Field(default=None, gt=0, description=(
        "AdamW epochs (null: the budget's)"))
    batch_size: int | None = Field(default=None, gt=0, description=(
        "training mini-batch size (null: the budget's)"))
    patience: int | None = Field(default=None, gt=0, description=(
        "early stopping: epochs without a better validation score before training stops, "
        "the best epoch's weights kept (null: the budget's; a budget without one trains "
        "every epoch)"))
    lr: float = Field(default=1e-3, gt=0, description=(
        "initial AdamW learning rate, on a per-step cosine schedule to zero over the "
        "epochs"))
    weight_decay: float = Field(default=1e-4, ge=0, description="AdamW weight decay")
    dtype: Literal["float32", "float64"] = Field(default="float32", description=(
        "the network's floating-point type (features are computed in float64)"))
    grid_stride: int | None = Field(default=None, gt=0, description=(
        "train on every grid_stride-th age only, when it divides n - 1 (null: the "
        "budget's); predictions use the full grid"))
    lbfgs_steps: int | None = Field(default=None, ge=0, description=(
        "full-batch L-BFGS iterations after the AdamW epochs (null: the budget's; 0: "
        "none)"))
    device: Device = Field(default="cpu", description=(
        "where the network runs: cpu, cuda, or auto (CUDA when torch sees a device, else "
        "the CPU)"))


class TorchApproximator(Approximator):
    """Base of the learned approximators written in torch (see the module docstring)."""

    kind: ClassVar[Literal["numeric", "learned"]] = "learned"
    Options: ClassVar[type[ApproximatorOptions]] = LearnedOptions
    budgets: ClassVar[dict[str, TrainBudget]] = DEFAULT_BUDGETS
    # Rows per forward pass in ``predict`` (results agree across chunkings to rounding).
    predict_chunk: ClassVar[int] = CHUNK
    # Options for a fit of a second or two: what the conformance kit uses.
    test_options: ClassVar[dict[str, Any]] = {"budget": "test"}
    # True for architectures that only accept the training grid's n.
    fixed_grid: ClassVar[bool] = False
    # torch intra-op threads for fit and predict (an instance may override it). One by
    # default: on a shared 2-core machine a second thread made training steps 5 to 50
    # times slower (threads spin at every barrier while the other core is busy).
    threads: int | None = 1
    # The validation score that picks the epoch kept: "mse" (the training loss) or "mae".
    select_on: ClassVar[Literal["mse", "mae"]] = "mse"

    options: LearnedOptions

    def __init__(self, options: ApproximatorOptions | None = None, **kwargs: Any) -> None:
        super().__init__(options, **kwargs)
        self._model: NormalisedModel | None = None
        # The training set's identity (data_identity: what --reuse-checkpoints compares)
        # and its content hash (recorded as information: it moves with the machine).
        self.train_spec_hash: str | None = None
        self.train_hash: str | None = None
        self.train_grid: tuple[float, int] | None = None
        self.history: TrainResult | None = None
        self._device: torch.device | None = None
        # (bytes of the last ``a``, its grid): predict validates each distinct grid once.
        self._last_grid: tuple[bytes, AgeGrid] | None = None

    # -- what a subclass supplies -------------------------------------------------------
    @abstractmethod
    def _encode(self, k: torch.Tensor, mu: torch.Tensor, grid: AgeGrid
                ) -> tuple[Tensors, torch.Tensor]:
        """Model inputs (float64) and offset (B,) from float64 profiles (B, n)."""

    @abstractmethod
    def _make_core(self, grid: AgeGrid, inputs: Tensors | None) -> torch.nn.Module:
        """The network; its input normalisation fitted on ``inputs`` unless None."""

    def _training_data(self, data: LabelledSet, grid: AgeGrid) -> tuple[Tensors, torch.Tensor]:
        """Training inputs and residual targets; by default :meth:`_evaluation_data`."""
        return self._evaluation_data(data, grid)

    def _evaluation_data(self, data: LabelledSet, grid: AgeGrid
                         ) -> tuple[Tensors, torch.Tensor]:
        """Inputs and residual targets ``ζ - offset`` of a labelled set, as predicted."""
        from lsbench.learned.features import as_tensor

        inputs, offset = self._encode(as_tensor(data.k), as_tensor(data.mu), grid)
        return inputs, as_tensor(data.zeta) - offset

    # -- the contract -------------------------------------------------------------------
    @property
    def is_fitted(self) -> bool:
        return self._model is not None

    @property
    def torch_dtype(self) -> torch.dtype:
        import torch

        return torch.float64 if self.options.dtype == "float64" else torch.float32

    def budget(self) -> TrainBudget:
        """The budget in force, with the explicit overrides of the options applied."""
        base = self.budgets[self.options.budget]
        return TrainBudget(
            train_size=base.train_size,
            epochs=self.options.epochs or base.epochs,
            batch_size=self.options.batch_size or base.batch_size,
            patience=self.options.patience or base.patience,
            grid_stride=self.options.grid_stride or base.grid_stride,
            lbfgs_steps=(base.lbfgs_steps if self.options.lbfgs_steps is None
                         else self.options.lbfgs_steps),
        )

    def fit(self, train: LabelledSet, *, val: LabelledSet | None = None,
            progress: bool = False, threads: int | None = None, **kwargs: Any) -> Self:
        """Train from scratch on ``train`` (early stopping on ``val``); returns ``self``.

        Deterministic given the options' seed, the data and ``threads`` (torch
        intra-op threads during the fit; default :attr:`threads`). ``progress`` shows the
        epoch and the losses as it goes: a bar on a terminal, else a line every few
        seconds (:func:`~lsbench.learned.training.train_model`).
        """
        import torch

        from lsbench.learned.model import NormalisedModel
        from lsbench.learned.training import TrainConfig, torch_threads, train_model

        threads = self.threads if threads is None else threads
        if kwargs:
            raise InputError(f"fit got unknown arguments {sorted(kwargs)}", argument="fit",
                             value=sorted(kwargs))
        device = resolve_device(self.options.device)
        grid = _check_set(train, "train")
        train_spec_hash, train_hash = data_identity(train), str(train.content_hash)
        budget = self.budget()
        train = _coarsened(train, grid, budget.grid_stride)
        if val is not None:
            val = _coarsened(val, _check_set(val, "val"), budget.grid_stride)
        grid = as_grid(train.a)
        config = TrainConfig(epochs=budget.epochs, batch_size=budget.batch_size,
                             lr=self.options.lr, weight_decay=self.options.weight_decay,
                             patience=budget.patience if val is not None else None,
                             seed=self.options.seed, threads=threads, progress=progress,
                             description=f"fit {self.name}", lbfgs_steps=budget.lbfgs_steps,
                             select=self.select_on)
        with torch.random.fork_rng(devices=[]), torch_threads(threads):
            torch.manual_seed(self.options.seed)
            inputs, target = self._training_data(train, grid)
            model = NormalisedModel(self._make_core(grid, inputs), target).cast(self.torch_dtype)
            validation = None
            if val is not None:
                val_inputs, val_target = self._evaluation_data(val, _check_set(val, "val"))
                validation = (self._cast(val_inputs, device), model.normalise(val_target)
                              .to(device, self.torch_dtype))
            targets = model.normalise(target).to(device, self.torch_dtype)
            model = model.to(device)
            self.history = train_model(model, self._cast(inputs, device), targets,
                                       config, val=validation)
        self._model = model
        self._device = device
        self.train_spec_hash, self.train_hash = train_spec_hash, train_hash
        self.train_grid = (grid.A, grid.n)
        return self

    @property
    def target_std(self) -> float:
        """The standard deviation (1/time) of the targets the network was trained on: ζ
        less the encoding's offset (:meth:`_evaluation_data`), over the training set as
        :meth:`_training_data` gives it (DeepONet's adds its rescaled levels). The
        training losses are MSEs of those targets divided by its square, so
        ``loss * target_std**2`` is the MSE of ζ in (1/time)²."""
        return float(self._require_fitted().y_std)

    def parameter_count(self) -> int:
        """Number of trained scalars (normalisation statistics not included)."""
        return int(sum(p.numel() for p in self._require_fitted().parameters()))

    def _cast(self, inputs: Tensors, device: torch.device | None = None) -> Tensors:
        return tuple(x.to(device or self.device, self.torch_dtype) for x in inputs)

    @property
    def device(self) -> torch.device:
        """Where the network runs (resolved from the ``device`` option at fit or load)."""
        if self._device is None:
            self._device = resolve_device(self.options.device)
        return self._device

    @property
    def device_name(self) -> str:
        """``cpu`` or ``cuda:<GPU name>``: the device of fit and predict."""
        return device_label(self.device)

    def _grid_of(self, a: ArrayLike) -> AgeGrid:
        if isinstance(a, AgeGrid):
            return a
        key = np.asarray(a).tobytes()
        if self._last_grid is None or self._last_grid[0] != key:
            self._last_grid = (key, as_grid(a))
        return self._last_grid[1]

    def _require_fitted(self) -> NormalisedModel:
        if self._model is None:
            raise NotFittedError(f"{self.name} is not fitted: call fit() or load() first")
        return self._model

    def _check_grid(self, grid: AgeGrid) -> None:
        assert self.train_grid is not None
        A, n = self.train_grid
        if self.fixed_grid and (grid.n != n or grid.A != A):
            raise InputError(
                f"a has {grid.n} points on [0, {grid.A:g}], but {self.name} was trained on "
                f"{n} points on [0, {A:g}] and accepts no other grid", argument="a",
                value=grid.n)

    def torch_forward(self, k: Any, mu: Any, a: Any) -> Any:
        """Differentiable ζ̂ (B,) float64 from torch profiles k, mu (B, n) on ``a`` (n,)."""
        import torch

        grid = self._grid_of(a.detach().cpu().numpy() if isinstance(a, torch.Tensor) else a)
        return self._forward(k.to(torch.float64), mu.to(torch.float64), grid)

    def _forward(self, k: torch.Tensor, mu: torch.Tensor, grid: AgeGrid) -> torch.Tensor:
        model = self._require_fitted()
        self._check_grid(grid)
        inputs, offset = self._encode(k, mu, grid)
        out = model.denormalise(model(*self._cast(inputs)))
        return offset + out.to(offset.device)

    def predict(self, k: ArrayLike, mu: ArrayLike, a: ArrayLike) -> FloatArray:
        """ζ̂ for k, mu of shape (..., n) on ``a`` (n,); returns float64 of shape (...)."""
        import torch

        from lsbench.learned.training import torch_threads

        self._require_fitted()
        grid = self._grid_of(a)
        k_ = as_profile("k", k, grid.n, nonzero=True)
        mu_ = as_profile("mu", mu, grid.n)
        if k_.shape != mu_.shape:
            raise InputError(f"k has shape {k_.shape} but mu has shape {mu_.shape}",
                             argument="mu", value=mu_.shape)
        self._check_grid(grid)
        shape = k_.shape[:-1]
        # One float64 copy each (never a view of the caller's, possibly read-only, array).
        flat_k = torch.from_numpy(np.array(k_.reshape(-1, grid.n), dtype=np.float64))
        flat_mu = torch.from_numpy(np.array(mu_.reshape(-1, grid.n), dtype=np.float64))
        rows = flat_k.shape[0]
        threads = 1 if rows <= SMALL_BATCH else self.threads
        with torch.inference_mode(), torch_threads(threads):
            chunk = self.predict_chunk
            if rows <= chunk:
                return self._forward(flat_k, flat_mu, grid).numpy().reshape(shape)
            out = np.empty(rows, dtype=np.float64)
            for start in range(0, rows, chunk):
                part = slice(start, start + chunk)
                out[part] = self._forward(flat_k[part], flat_mu[part], grid).numpy()
        return out.reshape(shape)

    def save(self, directory: str | Path) -> Path:
        """Write weights, options and the training set's identity and hash to ``directory``."""
        from lsbench.learned.checkpoints import save_checkpoint

        model = self._require_fitted()
        assert self.train_grid is not None and self.train_hash is not None
        assert self.train_spec_hash is not None
        metadata = {"train_grid": {"A": self.train_grid[0], "n": self.train_grid[1]},
                    "history": self.history.as_dict() if self.history else None}
        return save_checkpoint(directory, name=self.name, version=self.version,
                               options=self.options, tensors=model.state_dict(),
                               train_hash=self.train_hash,
                               train_spec_hash=self.train_spec_hash, metadata=metadata)

    @classmethod
    def load(cls, directory: str | Path) -> Self:
        """Rebuild from :meth:`save`'s files; no code from them is executed."""
        from lsbench.learned.checkpoints import load_checkpoint
        from lsbench.learned.model import NormalisedModel
        from lsbench.learned.training import TrainResult

        checkpoint = load_checkpoint(directory, name=cls.name)
        try:
            options = cls.Options.model_validate(checkpoint.options)
        except ValidationError as exc:
            problem = validation_problem(exc, fallback="options")
            raise InputError(f"checkpoint {directory} has invalid options: {problem.describe()}",
                             argument="directory", value=str(directory),
                             where=problem.where) from None
        obj = cls(options)
        obj.device  # noqa: B018  (an unavailable device fails before any weights are read)
        grid_meta = checkpoint.metadata.get("train_grid") or {}
        try:
            grid = age_grid(float(grid_meta["A"]), int(grid_meta["n"]))
        except (KeyError, TypeError, ValueError):
            raise InputError(f"checkpoint {directory} does not record its training grid",
                             argument="directory", value=str(directory)) from None
        _check_shapes(obj, grid, checkpoint.tensors, directory)
        model = NormalisedModel(obj._make_core(grid, None), None).cast(obj.torch_dtype)
        try:
            model.load_state_dict(checkpoint.tensors, strict=True)
        except RuntimeError as exc:
            raise InputError(f"checkpoint {directory} does not fit {cls.name}'s network: {exc}",
                             argument="directory", value=str(directory)) from None
        model.eval()
        obj._model = model.to(obj.device)
        obj.train_hash = checkpoint.train_hash
        # None for a checkpoint written before spec identity: --reuse-checkpoints refuses it.
        obj.train_spec_hash = checkpoint.train_spec_hash
        obj.train_grid = (grid.A, grid.n)
        history = checkpoint.metadata.get("history")
        obj.history = TrainResult(**history) if isinstance(history, dict) else None
        return obj


class _TooBig(Exception):
    """The network the options describe registers more tensors than its weights could fit."""


# A network whose options make it register more than this many parameters, buffers and
# submodules per stored tensor (plus a few) cannot be the one its weights came from.
_REGISTRATIONS_PER_TENSOR = 4
_REGISTRATIONS_SLACK = 64


def _check_shapes(obj: TorchApproximator, grid: AgeGrid, tensors: Mapping[str, Any],
                  directory: str | Path) -> None:
    """Refuse a checkpoint whose options describe another network than its weights hold,
    before that network is allocated: the options are the manifest's, which can be edited
    (``hidden: 100000`` would allocate tens of GB). The options were checked against their
    schema's bounds already (``Options.model_validate``); the network is built on torch's
    ``meta`` device, which records shapes and allocates nothing, and the build is stopped
    as soon as it registers more parameters, buffers and submodules than
    :data:`_REGISTRATIONS_PER_TENSOR` per stored tensor: ``depth: 5000000`` would
    otherwise build five million layers' objects (gigabytes, minutes) to learn that they
    do not fit."""
    import threading

    import torch
    from torch.nn.modules import module as torch_module

    from lsbench.learned.model import NormalisedModel

    limit = _REGISTRATIONS_PER_TENSOR * len(tensors) + _REGISTRATIONS_SLACK
    count = 0
    builder = threading.get_ident()  # the hooks are global: count this thread's only

    def counted(*_: object) -> None:
        nonlocal count
        if threading.get_ident() != builder:
            return
        count += 1
        if count > limit:
            raise _TooBig

    hooks = [torch_module.register_module_parameter_registration_hook(counted),
             torch_module.register_module_buffer_registration_hook(counted),
             torch_module.register_module_module_registration_hook(counted)]
    try:
        with torch.device("meta"):
            shapes = {name: tuple(value.shape) for name, value in NormalisedModel(
                obj._make_core(grid, None), None).state_dict().items()}
    except _TooBig:
        raise InputError(f"checkpoint {directory} does not fit {obj.name}'s network with its "
                         f"recorded options: they describe a network of more than {limit} "
                         f"parameters, buffers and layers, its weights hold {len(tensors)} "
                         f"tensors (options {_sizes(obj)})", argument="directory",
                         value=str(directory)) from None
    except Exception:  # a core that cannot be built on meta is loaded as it was
        return
    finally:
        for hook in hooks:
            hook.remove()
    stored = {name: tuple(value.shape) for name, value in tensors.items()}
    for name in sorted(shapes.keys() | stored.keys()):
        if shapes.get(name) != stored.get(name):
            raise InputError(f"checkpoint {directory} does not fit {obj.name}'s network with "
                             f"its recorded options: {name} is {stored.get(name)} in the "
                             f"weights, {shapes.get(name)} by the options",
                             argument="directory", value=str(directory), where=name)


def _sizes(obj: TorchApproximator) -> str:
    """The whole-number options of ``obj`` set away from their defaults (the sizes a
    network is built from), for a message: ``depth=5000000``."""
    fields = type(obj.options).model_fields
    return ", ".join(f"{k}={v}" for k, v in sorted(obj.options.model_dump().items())
                     if isinstance(v, int) and not isinstance(v, bool) and k in fields
                     and fields[k].default != v) or "as their defaults"


def _check_set(data: LabelledSet, argument: str) -> AgeGrid:
    """Validate a labelled set: grid, (B, n) profiles, (B,) finite labels, at least 2 rows."""
    grid = as_grid(data.a, argument=f"{argument}.a")
    k = as_profile(f"{argument}.k", data.k, grid.n, nonzero=True)
    mu = as_profile(f"{argument}.mu", data.mu, grid.n)
    zeta = as_scalar_batch(f"{argument}.zeta", data.zeta)
    if k.ndim != 2 or mu.shape != k.shape or zeta.shape != k.shape[:1]:
        raise InputError(
            f"{argument} must hold k, mu of shape (B, n) and zeta of shape (B,); got k "
            f"{k.shape}, mu {mu.shape}, zeta {zeta.shape}", argument=argument, value=k.shape)
    if k.shape[0] < 2:
        raise InputError(f"{argument} needs at least 2 samples, got {k.shape[0]}",
                         argument=argument, value=k.shape[0])
    return grid


@dataclass(frozen=True)
class _Coarse:
    """A labelled set restricted to every ``stride``-th age (its hashes are the parent's)."""

    a: FloatArray
    k: FloatArray
    mu: FloatArray
    zeta: FloatArray
    content_hash: str
    spec_hash: str


def _coarsened(data: LabelledSet, grid: AgeGrid, stride: int) -> LabelledSet:
    if stride == 1:
        return data
    if (grid.n - 1) % stride or (grid.n - 1) // stride < 2:
        raise InputError(
            f"grid_stride {stride} does not divide the n - 1 = {grid.n - 1} intervals of the "
            "training grid into at least 2", argument="grid_stride", value=stride)
    return _Coarse(a=np.asarray(data.a)[::stride], k=np.asarray(data.k)[:, ::stride],
                   mu=np.asarray(data.mu)[:, ::stride], zeta=np.asarray(data.zeta),
                   content_hash=data.content_hash, spec_hash=data_identity(data))
