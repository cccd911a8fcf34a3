"""Task, split and scenario options are discoverable: ``lsbench list --options NAME`` for
each kind, one clean line per task in ``list --tasks``, and a bad task option's error
listing the valid ones with their types."""

from __future__ import annotations

import json
from typing import Any

import pytest

from lsbench.approximator import format_annotation, option_fields
from lsbench.cli import main
from lsbench.cli.list import describe
from lsbench.errors import InputError
from lsbench.plugins import clear_registry_cache, get_registry
from lsbench.suites import TaskSpec
from lsbench.tasks import make_task
from lsbench.tasks.closed_loop import ClosedLoopOptions


@pytest.fixture(autouse=True)
def _fresh_registry(monkeypatch: pytest.MonkeyPatch) -> Any:
    monkeypatch.delenv("LSBENCH_PLUGINS", raising=False)
    clear_registry_cache()
    yield
    clear_registry_cache()


def _json(capsys: pytest.CaptureFixture[str], *argv: str) -> Any:
    assert main(["list", *argv, "--json"]) == 0
    return json.loads(capsys.readouterr().out)


def test_list_options_of_a_task_gives_its_fields(capsys: pytest.CaptureFixture[str]) -> None:
    rows = {r["name"]: r for r in _json(capsys, "--options", "closed-loop")}
    assert list(rows) == list(ClosedLoopOptions.model_fields)
    assert rows["plants"]["type"] == "int" and rows["plants"]["default"] == 20
    assert rows["plants"]["bounds"] == ">= 0"
    assert rows["n"]["type"] == "int | None" and rows["n"]["default"] is None
    assert rows["actuation"]["type"] == "'saturated' | 'raw'"
    assert set(rows["plants"]) >= {"name", "type", "default", "description"}


def test_list_options_of_a_task_as_a_table(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["list", "--options", "cost", "--format", "md"]) == 0
    out = capsys.readouterr().out
    assert "| repeats | int (>= 1) | 25 |" in out
    assert "task cost: Fit time, latency, throughput, memory and size" in out


def test_list_options_of_a_split(capsys: pytest.CaptureFixture[str]) -> None:
    split = _json(capsys, "--options", "noisy")
    info = get_registry().split("noisy")
    assert split["component"] == "split" and split["size"] == info.size
    assert split["n"] == info.n and split["version"] == info.version
    assert split["options"] == json.loads(json.dumps(dict(info.options)))


def test_list_options_of_a_scenario(capsys: pytest.CaptureFixture[str]) -> None:
    scenario = _json(capsys, "--options", "figure5")
    assert scenario == {"name": "figure5", "component": "scenario",
                        "kind": "initial-condition",
                        "description": get_registry().scenarios()["figure5"].description}


def test_an_ambiguous_name_is_resolved_in_order_and_lists_the_kinds(
        capsys: pytest.CaptureFixture[str]) -> None:
    # 'adaptive' is both a task and a split: the task comes first, the note names the split.
    rows = _json(capsys, "--options", "adaptive")
    assert {r["name"] for r in rows} == {"n", "A", "horizon", "tol", "plants", "estimates",
                                         "case_seed", "online_samples", "query_tolerance",
                                         "figure6_query_tolerance", "actuation"}
    assert main(["list", "--options", "adaptive", "--json"]) == 0
    assert "'adaptive' is also a split (--options split:adaptive)" in capsys.readouterr().err
    split = _json(capsys, "--options", "split:adaptive")
    assert split["component"] == "split"


def test_an_unknown_name_lists_every_kind(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["list", "--options", "nope"]) == 2
    err = capsys.readouterr().err
    assert "unknown name 'nope'" in err
    for part in ("approximators: ", "tasks: ", "splits: ", "scenarios: ", "closed-loop",
                 "newton", "figure5", "noisy"):
        assert part in err
    assert len(err.strip().splitlines()) == 1
    assert main(["list", "--options", "widget:newton"]) == 2
    assert "is not one of approximator, task, split, scenario" in capsys.readouterr().err


def test_list_options_of_an_approximator_is_unchanged(capsys: pytest.CaptureFixture[str]) -> None:
    rows = {r["name"]: r for r in _json(capsys, "--options", "chebyshev")}
    assert rows["degree"]["type"] == "int" and rows["degree"]["default"] == 24


def test_list_tasks_gives_one_clean_line_each(capsys: pytest.CaptureFixture[str]) -> None:
    rows = {r["name"]: r["description"] for r in _json(capsys, "--tasks")}
    assert rows["accuracy"] == "Errors of predict on each split of the task spec"
    for text in rows.values():
        assert text and "`" not in text and "docstring" not in text and "\n" not in text
        assert ":class:" not in text and ":func:" not in text


def test_describe_strips_roles_and_keeps_a_description() -> None:
    class Doc:
        """Runs :class:`~lsbench.tasks.TaskBase` on ``predict`` (see the module docstring).

        More text.
        """

    class Described(Doc):
        description = "what it measures"

    assert describe(Doc) == "Runs TaskBase on predict"
    assert describe(Described) == "what it measures"


def test_format_annotation_words() -> None:
    bounds: list[str] = []
    assert format_annotation(ClosedLoopOptions.model_fields["n"].annotation, bounds) == \
        "int | None"
    assert bounds == [">= 7"]
    fields = {f.name: f for f in option_fields(ClosedLoopOptions)}
    assert fields["start_amplitude"].summary() == \
        "start_amplitude: float (>= 0.0, < 1.0) = 0.2"


def _task_error(**options: Any) -> str:
    registry = get_registry()
    with pytest.raises(InputError) as info:
        make_task(TaskSpec(name="closed-loop", options=options), registry.task("closed-loop"))
    return str(info.value)


def test_an_unknown_task_option_lists_the_valid_ones_with_types() -> None:
    message = _task_error(plnts=21)
    assert message.startswith("task 'closed-loop' has no option 'plnts' (options: "
                              "plants: int (>= 0) = 20, plant_seed: int = 7, ")
    assert "actuation: 'saturated' | 'raw' = 'saturated'" in message
    assert "Extra inputs" not in message


def test_a_bad_task_option_value_states_its_type() -> None:
    message = _task_error(plants=-1)
    assert "invalid option 'plants'" in message
    assert message.endswith("(plants: int (>= 0) = 20)")
