"""Help texts a plugin author reads: each default said once."""

from __future__ import annotations

import pytest

from lsbench.cli import main


def test_new_approximator_states_its_kind_default_once(capsys: pytest.CaptureFixture[str]
                                                       ) -> None:
    with pytest.raises(SystemExit) as done:
        main(["new", "approximator", "--help"])
    assert done.value.code == 0
    text = " ".join(capsys.readouterr().out.split())
    assert ("numeric (no training), learned (a ridge regression with JSON state) or torch "
            "(a small network on TorchApproximator) [default: numeric]") in text
    assert "[numeric]" not in text
