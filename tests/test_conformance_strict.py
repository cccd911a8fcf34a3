"""The conformance kit's allowed failures are strict: a listed check that passes fails."""

from __future__ import annotations

import pytest

pytest_plugins = ["pytester"]

KIT_TEST = '''
from typing import Any

from lsbench.approximator import Approximator
from lsbench.operators import lotka_sharpe
from lsbench.testing import parametrize_with_checks


class Exact(Approximator):
    name = "exact"
    kind = "numeric"
    tags = frozenset({"resolution-independent"})

    def predict(self, k: Any, mu: Any, a: Any) -> Any:
        return lotka_sharpe(k, mu, a)


class BatchDependent(Exact):
    name = "batch-dependent"

    def predict(self, k: Any, mu: Any, a: Any) -> Any:
        zeta = super().predict(k, mu, a)
        return zeta - zeta.mean() + zeta[0]


@parametrize_with_checks([Exact, BatchDependent],
                         allowed_failures={"check_batch_invariance": "batch-dependent"})
def test_kit(approximator: Any, check: Any) -> None:
    check(approximator)
'''


def test_an_allowed_failure_that_passes_fails_the_run(pytester: pytest.Pytester) -> None:
    """Exact passes check_batch_invariance, listed for every approximator: XPASS(strict),
    a failure; BatchDependent still fails it: an xfail."""
    pytester.makepyfile(test_kit=KIT_TEST)
    result = pytester.runpytest("-p", "no:cacheprovider", "-k", "check_batch_invariance")
    result.assert_outcomes(failed=1, xfailed=1)
    result.stdout.fnmatch_lines(["*exact-check_batch_invariance*XPASS(strict)*"])
