"""The conformance kit's failure messages are one readable line: the values and their
difference, never two equal-looking array reprs or an escaped newline."""

from __future__ import annotations

from typing import Any

import numpy as np

from lsbench.approximator import Approximator
from lsbench.operators import lotka_sharpe
from lsbench.testing import check_approximator


class Exact(Approximator):
    name = "exact-msg"
    kind = "numeric"
    tags = frozenset({"resolution-independent"})

    def predict(self, k: Any, mu: Any, a: Any) -> Any:
        return lotka_sharpe(k, mu, a)


class AloneDiffers(Exact):
    """A batch of one is off by 1e-6: too small to show in an array's repr."""

    def predict(self, k: Any, mu: Any, a: Any) -> Any:
        zeta = super().predict(k, mu, a)
        return zeta + 1e-6 if np.shape(k)[0] == 1 else zeta


class FineGridNaN(Exact):
    def predict(self, k: Any, mu: Any, a: Any) -> Any:
        zeta = super().predict(k, mu, a)
        if np.shape(a)[0] == 1001:
            zeta[2] = np.nan
        return zeta


def _error(cls: type[Approximator], check: str) -> str:
    result = next(r for r in check_approximator(cls) if r.check == check)
    assert not result.passed and result.error is not None
    return result.error


def test_batch_of_one_shows_the_values_and_their_difference() -> None:
    error = _error(AloneDiffers, "check_batch_invariance")
    assert "array(" not in error
    assert "a batch of one predicts" in error and "difference 1e-06" in error
    values = error.split("predicts ")[1].split(" (difference")[0]
    alone, within = (float(x) for x in values.split(" for case 0, the full batch "))
    assert abs(alone - within - 1e-6) < 1e-12 and alone != within


def test_resolution_independent_failure_is_one_line() -> None:
    error = _error(FineGridNaN, "check_resolution_independent")
    assert "\n" not in error and "\\x0a" not in error and "array(" not in error
    assert error.endswith("on n = 1001 predict returned 1 non-finite values of 6, "
                          "e.g. nan for case 2")
