"""A fit lsbench cannot call (scikit-learn's ``fit(self, X, y)``) is refused once, in one
line that states the call lsbench makes, instead of a raw TypeError per check."""

from __future__ import annotations

from pathlib import Path
from typing import Any, Self

import numpy as np
import pytest

from lsbench.approximator import FIT_CALL, Approximator, fit_signature_problem
from lsbench.cli import main
from lsbench.operators import lotka_sharpe
from lsbench.plugins import clear_registry_cache
from lsbench.testing import check_approximator

PLUGIN = '''
import numpy as np
from lsbench import hookimpl
from lsbench.approximator import Approximator


class GP(Approximator):
    name = "gp-profile"
    kind = "learned"

    def fit(self, X, y):
        return self

    def predict(self, k, mu, a):
        return np.zeros(np.shape(k)[0])


@hookimpl
def register_approximators(register):
    register(GP)
'''


class Exact(Approximator):
    name = "exact-fit"
    kind = "numeric"

    def predict(self, k: Any, mu: Any, a: Any) -> Any:
        return lotka_sharpe(k, mu, a)


class SklearnStyle(Exact):
    name = "sklearn-style"

    def fit(self, X: Any, y: Any) -> Self:  # type: ignore[override]
        return self


class NoTrain(Exact):
    name = "no-train"

    def fit(self) -> Self:  # type: ignore[override]
        return self


class ValByName(Exact):
    name = "val-by-name"

    def fit(self, train: Any, val: Any) -> Self:  # type: ignore[override]
        return self


class Keywords(Exact):
    name = "keywords"

    def fit(self, train: Any, *, val: Any = None, progress: bool = False,
            epochs: int = 3) -> Self:
        return self


@pytest.fixture(autouse=True)
def _fresh_registry(monkeypatch: pytest.MonkeyPatch) -> Any:
    monkeypatch.setenv("LSBENCH_PLUGINS", "newton")
    clear_registry_cache()
    yield
    clear_registry_cache()


def test_the_problem_names_the_signature_and_the_call_lsbench_makes() -> None:
    assert fit_signature_problem(SklearnStyle) == (
        "sklearn-style.fit(self, X, y) does not accept the call lsbench makes: "
        "fit(train, *, val=..., progress=...)")
    assert FIT_CALL in fit_signature_problem(NoTrain)


@pytest.mark.parametrize("cls", [Exact, ValByName, Keywords])
def test_a_fit_lsbench_can_call_has_no_problem(cls: type[Approximator]) -> None:
    assert fit_signature_problem(cls) == ""


def test_the_kit_reports_the_signature_once() -> None:
    results = check_approximator(SklearnStyle)
    assert [(r.check, r.passed) for r in results] == [("check_fit_signature", False)]
    assert results[0].error == fit_signature_problem(SklearnStyle)


def test_a_kit_check_run_on_its_own_states_the_call_not_a_type_error() -> None:
    from lsbench.testing import applicable_checks

    check = next(c for c in applicable_checks(SklearnStyle)
                 if c.name == "check_output_shape_dtype_finite")
    with pytest.raises(AssertionError, match=r"does not accept the call lsbench makes"):
        check(SklearnStyle())


def test_registration_refuses_the_plugin_in_one_line(tmp_path: Path,
                                                     capsys: pytest.CaptureFixture[str]) -> None:
    path = tmp_path / "gp.py"
    path.write_text(PLUGIN)
    assert main(["list", "--plugin", str(path), "--format", "json"]) == 0
    out = capsys.readouterr()
    assert "gp-profile.fit(self, X, y) does not accept the call lsbench makes: " \
           "fit(train, *, val=..., progress=...)" in out.out
    assert '"name": "gp-profile"' not in out.out


def test_lsbench_check_reports_it_once_without_a_type_error(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    path = tmp_path / "gp.py"
    path.write_text(PLUGIN)
    code = main(["check", "gp-profile", "--plugin", str(path)])
    out = capsys.readouterr()
    text = out.out + out.err
    assert code != 0
    assert "does not accept the call lsbench makes: fit(train, *, val=..., progress=...)" \
        in out.err.splitlines()[-1]
    assert "TypeError" not in text
    assert "missing 1 required positional argument" not in text
    assert "check_fit_returns_self" not in text


def test_a_well_formed_fit_still_passes_the_kit() -> None:
    results = check_approximator(Keywords)
    assert results and all(r.passed for r in results), [r for r in results if not r.passed]
    assert np.isfinite(Keywords().predict(*_case())).all()


def _case() -> tuple[Any, Any, Any]:
    from lsbench.testing import tiny_labelled_set

    data = tiny_labelled_set(4)
    return data.k, data.mu, data.a
