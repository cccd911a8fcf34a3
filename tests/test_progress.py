"""One progress bar (lsbench.progress) for run, reproduce and training: its columns in one
order, on stderr, and no other module building its own from rich."""

from __future__ import annotations

import ast
from pathlib import Path

from rich.progress import BarColumn, MofNCompleteColumn, TextColumn, TimeElapsedColumn

from lsbench.progress import progress_bar

LSBENCH = Path(__file__).resolve().parents[1] / "lsbench"


def test_the_bar_shows_step_bar_count_fields_then_time() -> None:
    bar = progress_bar(fields=("loss {task.fields[loss]:.3e}",))
    kinds = [type(column) for column in bar.columns]
    assert kinds == [TextColumn, BarColumn, MofNCompleteColumn, TextColumn, TimeElapsedColumn]
    assert [c.text_format for c in bar.columns if isinstance(c, TextColumn)] == [
        "{task.description}", "loss {task.fields[loss]:.3e}"]
    assert bar.console.stderr and not bar.console._highlight
    assert not bar.live.transient and not bar.disable
    assert progress_bar(transient=True, disable=True).live.transient


def test_training_reports_on_the_same_bar() -> None:
    from lsbench.learned.training import TrainConfig, _Reporter

    reporter = _Reporter(TrainConfig(epochs=3, batch_size=4, lr=1e-3, progress=False))
    kinds = [type(column) for column in reporter.bar.columns]
    assert kinds == [TextColumn, BarColumn, MofNCompleteColumn, TextColumn, TimeElapsedColumn]
    assert reporter.bar.console.stderr and not reporter.bar.console._highlight
    assert reporter.bar.disable  # progress=False draws nothing


def test_no_other_module_builds_a_rich_progress_bar() -> None:
    builders = []
    for path in sorted(LSBENCH.rglob("*.py")):
        if path.name == "progress.py" and path.parent == LSBENCH:
            continue
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
            if isinstance(node, ast.ImportFrom) and node.module == "rich.progress":
                builders.append(str(path.relative_to(LSBENCH)))
    assert builders == [], f"rich.progress imported outside lsbench.progress: {builders}"
