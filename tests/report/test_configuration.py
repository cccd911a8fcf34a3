"""Every output shows the configuration a row ran with: the options in force (the
training budget preset and the suite's overrides applied) and those set away from the
approximator's defaults, beside its name and in a configurations table."""

from __future__ import annotations

import contextlib
import io
import json
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest

from lsbench.cli import main
from lsbench.learned.budgets import TrainBudget
from lsbench.plugins import get_registry
from lsbench.report.configuration import changed_note, configured, option_info
from lsbench.suites import Budget, Suite

# fno small enough to fit in a second or two; the epochs come from the suite's budget.
SMALL_FNO = {"width": 8, "modes": 4, "layers": 2, "head": 16}


def quick_fno() -> TrainBudget:
    """fno's quick budget as it is registered (its numbers may change: never copied)."""
    budget = get_registry().get("fno").budgets["quick"]  # type: ignore[attr-defined]
    assert isinstance(budget, TrainBudget)
    return budget


def suite(epochs: int) -> dict[str, Any]:
    return {
        "name": "eight", "reference": "newton",
        "dataset": {"seed": 0, "n": 33, "splits": {"train": {"size": 48}, "val": {"size": 16},
                                                   "test": {"size": 24}}},
        "approximators": [{"name": "newton"}, {"name": "fno", "options": SMALL_FNO}],
        "tasks": [{"name": "accuracy", "splits": ["test"]}],
        "budget": {"preset": "quick", "epochs": epochs},
    }


def cli(*argv: str) -> tuple[int, str]:
    out = io.StringIO()
    with contextlib.redirect_stdout(out):
        code = main(list(argv))
    return code, out.getvalue()


@pytest.fixture(scope="module")
def ran(tmp_path_factory: pytest.TempPathFactory) -> Iterator[dict[str, Any]]:
    """The suite run twice, at 8 epochs (store A) and at 16 (store B), in Markdown."""
    folder = tmp_path_factory.mktemp("eight")
    with pytest.MonkeyPatch.context() as patch:
        patch.setenv("LSBENCH_DATA", str(folder / "data"))
        runs: dict[str, Any] = {"folder": folder}
        for name, epochs in (("a", 8), ("b", 16)):
            path = folder / f"{name}.json"
            path.write_text(json.dumps(suite(epochs)))
            store = folder / f"{name}.sqlite"
            code, out = cli("run", "--suite", str(path), "--store", str(store),
                            "--in-process", "--quiet", "--format", "md")
            assert code == 0, out
            runs[name] = {"suite": path, "store": store, "out": out}
        yield runs


def lines_with(text: str, needle: str) -> list[str]:
    return [line for line in text.splitlines() if needle in line]


def test_the_run_summary_and_headline_mark_the_suite_epochs(ran: dict[str, Any]) -> None:
    out = ran["a"]["out"]
    summary, _, rest = out.partition("## eight: headline")
    headline, _, configurations = rest.partition("## configurations")
    assert lines_with(summary, "| fno (non-default: epochs=8"), summary
    assert lines_with(headline, "| fno (non-default: epochs=8"), headline
    # The reference runs at its defaults: nothing beside its name.
    assert lines_with(headline, "| newton (reference) |"), headline
    quick = quick_fno()
    [row] = lines_with(configurations, "| fno |")
    # The 8 epochs with the rest of the quick preset that the suite did not override.
    for shown in ("budget=quick", "epochs=8", f"batch\\_size={quick.batch_size}",
                  f"patience={json.dumps(quick.patience)}", "width=8"):
        assert shown in row, row


def test_the_run_json_carries_the_options_in_force(ran: dict[str, Any],
                                                   monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("LSBENCH_DATA", str(ran["folder"] / "data"))
    code, out = cli("run", "--suite", str(ran["a"]["suite"]), "--store", str(ran["a"]["store"]),
                    "--in-process", "--quiet", "--format", "json")
    assert code == 0
    payload = json.loads(out)
    [fno] = [c for c in payload["configurations"] if c["approximator"] == "fno"]
    assert fno["options"]["epochs"] == 8
    assert fno["options"]["batch_size"] == quick_fno().batch_size
    assert fno["changed"]["epochs"] == 8 and "batch_size" not in fno["changed"]
    [headline] = [h for h in payload["headline"] if h["approximator"] == "fno"]
    assert headline["configuration"]["epochs"] == 8


def test_the_leaderboard_marks_the_row_and_lists_its_options(ran: dict[str, Any]) -> None:
    code, out = cli("leaderboard", "--store", str(ran["a"]["store"]), "--format", "md")
    assert code == 0
    board, _, configurations = out.partition("## configurations")
    assert lines_with(board, "| fno (non-default: epochs=8"), board
    assert "epochs=8" in lines_with(configurations, "| fno |")[0]
    code, out = cli("leaderboard", "--store", str(ran["a"]["store"]), "--format", "json")
    [row] = [r for r in json.loads(out) if r["approximator"] == "fno"]
    assert row["configuration"]["epochs"] == 8
    assert row["configuration"]["patience"] == quick_fno().patience
    assert row["changed"]["epochs"] == 8


def test_the_published_readme_and_claims_show_the_epochs(ran: dict[str, Any],
                                                         tmp_path: Path) -> None:
    code, _ = cli("publish", "--store", str(ran["a"]["store"]), "--out", str(tmp_path),
                  "--suite-file", str(ran["a"]["suite"]))
    assert code == 0
    readme = (tmp_path / "eight" / "README.md").read_text(encoding="utf-8")
    claims = (tmp_path / "eight" / "CLAIMS.md").read_text(encoding="utf-8")
    assert lines_with(readme, "| fno (non-default: epochs=8"), readme
    configurations = readme.partition("## Configurations")[2]
    assert "epochs=8" in lines_with(configurations, "| fno |")[0]
    assert "epochs=8" in lines_with(claims.partition("## Configurations")[2], "| fno |")[0]
    # The claims cite the row as the boards name it.
    assert "fno (non-default: epochs=8" in claims
    # The suite page lists them too.
    page = (tmp_path / "eight" / "index.html").read_text(encoding="utf-8")
    assert "epochs=8" in page.partition('id="configurations"')[2]


def test_compare_shows_each_side_s_options_in_force(ran: dict[str, Any]) -> None:
    code, out = cli("compare", str(ran["a"]["store"]), str(ran["b"]["store"]), "--format", "md")
    assert code == 0
    [row] = lines_with(out.partition("## options in force")[2], "| fno |")
    a, b = row.split(" | ")[1:3]
    assert "epochs=8" in a and "epochs=16" in b
    assert lines_with(out.partition("## options in force")[2], "| newton | tol=")


def test_suite_show_expanded_prints_the_options_in_force(tmp_path: Path) -> None:
    path = tmp_path / "eight.json"
    path.write_text(json.dumps(suite(8)))
    code, out = cli("suite", "show", str(path), "--expanded")
    assert code == 0
    data = json.loads(out)
    [fno] = [a for a in data["approximators"] if a["name"] == "fno"]
    quick = quick_fno()
    assert fno["options"]["epochs"] == 8
    assert fno["options"]["budget"] == "quick"
    assert fno["options"]["batch_size"] == quick.batch_size
    assert fno["options"]["patience"] == quick.patience
    assert fno["options"]["width"] == 8
    Suite.model_validate(data)  # still a suite


def test_a_label_that_names_an_option_does_not_repeat_it() -> None:
    assert changed_note("chebyshev[degree=8]", {"degree": 8}) == ""
    assert changed_note("fno", {"epochs": 8}) == "non-default: epochs=8"
    many = {f"o{i}": i for i in range(6)}
    assert changed_note("x", many).endswith("o3=3, …")


def test_the_options_in_force_resolve_each_approximator_s_own_budget() -> None:
    registry = get_registry()
    info = option_info(registry)
    for name in registry.names():
        budgets = getattr(registry.get(name), "budgets", None)
        if not isinstance(budgets, dict):
            continue
        for preset, budget in budgets.items():
            options, changed = configured(name, {"budget": preset, "seed": 3}, info)
            assert (options["epochs"], options["batch_size"], options["patience"]) == (
                budget.epochs, budget.batch_size, budget.patience), (name, preset)
            assert "seed" not in options and "seed" not in changed
            assert ("budget" in changed) == (preset != info[name].defaults["budget"])
    # A configuration's train_size is part of what it ran with.
    options, changed = configured("fno", {}, info, {"train_size": 250})
    assert options["train_size"] == changed["train_size"] == 250
    # An approximator the registry does not know keeps its stored options.
    assert configured("elsewhere", {"k": 1, "seed": 0}, info) == ({"k": 1}, {})


def test_every_option_and_budget_field_has_a_description() -> None:
    from lsbench.approximator import option_fields

    registry = get_registry()
    for name in registry.names():
        empty = [f.name for f in option_fields(registry.get(name).Options) if not f.description]
        assert not empty, (name, empty)
    for model in (TrainBudget, Budget):
        empty = [n for n, f in model.model_fields.items() if not f.description]
        assert not empty, (model.__name__, empty)


def test_list_options_shows_the_registered_presets() -> None:
    registry = get_registry()
    learned = [n for n in registry.names()
               if isinstance(getattr(registry.get(n), "budgets", None), dict)]
    assert "fno" in learned
    for name in learned:
        budgets: dict[str, TrainBudget] = registry.get(name).budgets  # type: ignore[attr-defined]
        code, out = cli("list", "--options", name, "--format", "md")
        assert code == 0
        description = {line.split(" | ")[0].strip("| "): line.split(" | ")[3]
                       for line in out.partition("## budget presets")[0].splitlines()
                       if line.startswith("| ") and " | " in line}
        assert all(description.get(f) for f in ("budget", "epochs", "patience", "device"))
        presets = out.partition(f"## budget presets of {name}")[2]
        for preset, budget in budgets.items():
            [row] = lines_with(presets, f"| {preset} |")
            cells = [c.strip() for c in row.strip("|").split("|")]
            assert cells[1:4] == [str(budget.train_size), str(budget.epochs),
                                  str(budget.batch_size)], (name, preset, row)
        code, out = cli("list", "--options", name, "--format", "json")
        [row] = [r for r in json.loads(out) if r["name"] == "budget"]
        assert row["presets"] == {p: b.model_dump(mode="json") for p, b in budgets.items()}
    # A numeric approximator has no presets.
    code, out = cli("list", "--options", "newton", "--format", "md")
    assert code == 0 and "budget presets" not in out


def test_the_community_board_and_the_rank_figure_mark_the_row(
        ran: dict[str, Any], tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    from matplotlib.axes import Axes

    ticks: list[str] = []
    set_yticks = Axes.set_yticks

    def recorded(self: Axes, ticks_at: Any, labels: Any = None, **kwargs: Any) -> Any:
        ticks.extend(str(label) for label in labels or ())
        return set_yticks(self, ticks_at, labels, **kwargs)

    monkeypatch.setattr(Axes, "set_yticks", recorded)
    contributed = tmp_path / "contributed"
    contributed.mkdir()
    out = tmp_path / "out"
    code, _ = cli("publish", "--store", str(ran["a"]["store"]), "--out", str(out),
                  "--suite-file", str(ran["a"]["suite"]), "--contributed", str(contributed))
    assert code == 0
    community = (out / "community" / "README.md").read_text(encoding="utf-8")
    assert lines_with(community, "| fno (non-default: epochs=8"), community
    assert lines_with(community, "| newton (reference) |"), community
    board = (out / "community" / "board.json").read_text(encoding="utf-8")
    [fno] = [r for r in json.loads(board) if r["approximator"] == "fno"]
    assert fno["changed"]["epochs"] == 8
    # The rank figure's row names, as drawn (the mark on lines of its own).
    assert (out / "eight" / "rank_groups.png").exists()
    [fno_tick] = [" ".join(t.split()) for t in ticks if t.startswith("fno")]
    assert fno_tick.startswith("fno (non-default: epochs=8"), ticks
