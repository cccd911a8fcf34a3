"""A metric's name reaches every board (terminal, README, web page, CSV): one holding a
control character is refused where it is declared and where a task returns it."""

from __future__ import annotations

import pytest
from pydantic import ValidationError

from lsbench.components import Metric, MetricSpec, PerCase
from lsbench.errors import InputError

HOSTILE = ["y\x1b[31m", "a\u202eb", "x\ny", "del\x7f"]


@pytest.mark.parametrize("name", HOSTILE)
def test_a_declared_metric_with_a_control_character_is_refused(name: str) -> None:
    with pytest.raises(InputError, match="control character"):
        MetricSpec(name, "title")


@pytest.mark.parametrize("name", HOSTILE)
def test_a_returned_metric_with_a_control_character_is_refused(name: str) -> None:
    with pytest.raises(ValidationError, match="control character"):
        Metric(name=name, value=1.0)
    with pytest.raises(ValidationError, match="control character"):
        Metric(name="mae", value=1.0, split=name)
    with pytest.raises(ValidationError, match="control character"):
        PerCase.encode(name, [1.0])


def test_ordinary_names_still_pass() -> None:
    assert Metric(name="max_abs", value=1.0, split="grid-251", unit="1/time").column == \
        "grid-251/max_abs"
    assert MetricSpec("p95_abs", "P95 |e|").name == "p95_abs"
