"""The network of a learned approximator wrapped with its output normalisation.

:class:`NormalisedModel` also makes two things hold for any core, including a library's
(neuraloperator's FNO):

- :meth:`~NormalisedModel.cast` converts real floating tensors to the asked dtype and
  complex ones to its complex counterpart (complex128 with float64): ``Module.to(float64)``
  would turn complex spectral weights real, discarding their imaginary parts;
- :meth:`~NormalisedModel.state_dict` holds tensors only. A core may add other entries
  (neuraloperator adds ``_metadata``, a dict of its constructor's arguments); they are
  left out of the best-epoch copy and the checkpoint (``weights.pt`` holds tensors only),
  and :meth:`~NormalisedModel.load_state_dict` ignores them, since the rebuilt core
  carries its own.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import torch

__all__ = ["NormalisedModel", "cast_module", "complex_counterpart", "tensor_state"]


def complex_counterpart(dtype: torch.dtype) -> torch.dtype:
    """complex128 for float64, complex64 for any other real dtype."""
    return torch.complex128 if dtype == torch.float64 else torch.complex64


def cast_module(module: torch.nn.Module, dtype: torch.dtype) -> torch.nn.Module:
    """``module`` with real floating tensors in ``dtype`` and complex ones in its complex
    counterpart (in place, as ``Module.to``); integer and boolean tensors are kept."""
    complex_dtype = complex_counterpart(dtype)

    def convert(t: torch.Tensor) -> torch.Tensor:
        if t.is_complex():
            return t.to(complex_dtype)
        if t.is_floating_point():
            return t.to(dtype)
        return t

    return module._apply(convert)


def tensor_state(state: Mapping[str, Any]) -> dict[str, torch.Tensor]:
    """The tensor entries of a state dict, in order (a library's metadata dropped)."""
    return {key: value for key, value in state.items() if isinstance(value, torch.Tensor)}


class NormalisedModel(torch.nn.Module):
    """The network plus the output normalisation fitted on the training targets."""

    y_mean: torch.Tensor
    y_std: torch.Tensor

    def __init__(self, core: torch.nn.Module, target: torch.Tensor | None) -> None:
        super().__init__()
        self.core = core
        mean = target.mean() if target is not None else torch.tensor(0.0)
        std = target.std() if target is not None and target.numel() > 1 else torch.tensor(1.0)
        self.register_buffer("y_mean", mean.to(torch.float64).reshape(()))
        self.register_buffer("y_std", torch.clamp(std.to(torch.float64), min=1e-12).reshape(()))

    def forward(self, *inputs: torch.Tensor) -> torch.Tensor:
        out: torch.Tensor = self.core(*inputs)
        return out

    def cast(self, dtype: torch.dtype) -> NormalisedModel:
        """Self with its real tensors in ``dtype`` and its complex ones complex
        (:func:`cast_module`)."""
        cast_module(self, dtype)
        return self

    def state_dict(self, *args: Any, **kwargs: Any) -> dict[str, Any]:  # type: ignore[override]
        """The tensors of ``Module.state_dict`` only (see the module docstring)."""
        return tensor_state(super().state_dict(*args, **kwargs))

    def load_state_dict(self, state_dict: Mapping[str, Any], strict: bool = True,
                        assign: bool = False) -> Any:
        """``Module.load_state_dict`` of the tensor entries of ``state_dict``."""
        return super().load_state_dict(tensor_state(state_dict), strict=strict, assign=assign)

    def normalise(self, target: torch.Tensor) -> torch.Tensor:
        return (target - self.y_mean) / self.y_std

    def denormalise(self, out: torch.Tensor) -> torch.Tensor:
        return out.to(torch.float64) * self.y_std + self.y_mean
