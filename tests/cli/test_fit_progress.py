"""A fit says how it goes (epoch, train and validation loss) and ``lsbench fit`` shows
the loss history; off a terminal, progress is at most one line every few seconds."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

torch = pytest.importorskip("torch", reason="the learned extra (torch) is not installed")

from lsbench.cli import main  # noqa: E402
from lsbench.cli.fit import history_lines  # noqa: E402
from lsbench.learned.training import TrainConfig, train_model  # noqa: E402
from lsbench.plugins import get_registry  # noqa: E402


def _fit(interval: float, capsys: pytest.CaptureFixture[str]) -> list[str]:
    torch.manual_seed(0)
    model = torch.nn.Linear(3, 1)
    x, y = torch.randn(32, 3), torch.randn(32)

    class Flat(torch.nn.Module):
        def __init__(self) -> None:
            super().__init__()
            self.inner = model

        def forward(self, x: torch.Tensor) -> torch.Tensor:
            return self.inner(x).squeeze(-1)

    config = TrainConfig(epochs=6, batch_size=8, lr=1e-2, progress=True,
                         description="fit tiny", log_interval_s=interval)
    train_model(Flat(), (x,), y, config, val=((x[:8],), y[:8]))
    return capsys.readouterr().err.splitlines()


def test_progress_off_a_terminal_is_a_line_per_epoch_at_most_every_interval(
        capsys: pytest.CaptureFixture[str]) -> None:
    every = _fit(0.0, capsys)
    assert len(every) == 6
    assert re.fullmatch(r"fit tiny: epoch 1/6  train \S+  val \S+ \(best epoch 1\)  \d+ s",
                        every[0]), every[0]
    assert every[-1].startswith("fit tiny: epoch 6/6")
    rare = _fit(3600.0, capsys)  # the first and the last epoch only
    assert [line.split("  ")[0] for line in rare] == ["fit tiny: epoch 1/6",
                                                      "fit tiny: epoch 6/6"]


def test_history_lines_keep_first_best_and_last() -> None:
    train = [1.0 / (i + 1) for i in range(40)]
    lines = history_lines(train, [t * 2 for t in train], best=17)
    epochs = [int(line.split()[0]) for line in lines[2:]]
    assert epochs[0] == 1 and epochs[-1] == 40 and 18 in epochs and len(epochs) <= 12
    assert any(line.endswith("best") and line.split()[0] == "18" for line in lines)


def test_lsbench_fit_prints_progress_and_the_loss_history(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    code = main(["fit", "fno", "--budget", "test", "--data", str(tmp_path / "data"),
                 "--out", str(tmp_path / "out"), "--option", "width=4", "--option", "modes=2",
                 "--option", "layers=1", "--option", "head=4"])
    assert code == 0
    captured = capsys.readouterr()
    assert "fit fno: epoch 1/2  train " in captured.err
    assert "loss history (normalised MSE)" in captured.out
    assert re.search(r"^\s+2\s+\S+\s+\S+", captured.out, re.M)
    # The first line says the budget in force, as fno registers it (not a quoted number).
    test = get_registry().get("fno").budgets["test"]  # type: ignore[attr-defined]
    first = captured.out.splitlines()[0]
    assert first.startswith(f"fno (test: {test.epochs} epochs, batch {test.batch_size}"), first
