"""The committed paper board reproduces from its committed checkpoints, within tolerance.

This is ``lsbench reproduce leaderboards/paper --task accuracy --split test
--approximator <learned>`` (:func:`lsbench.execution.reproduce.reproduce`): for each
learned approximator and each seed of the paper suite, the checkpoint under
``leaderboards/paper/checkpoints/<name>/seed-<seed>`` is loaded (weights only, no code;
its training set's identity checked against the suite's) and the accuracy task reruns
on the test split, rebuilt from its seed (``make reproduce-check`` runs every split).
Every published accuracy metric of it and every per-case |e| must lie within the
tolerance the accuracy task declares
(:class:`lsbench.tasks.Tolerance`): 2e-3 of the model's own max |e| on that split, so a
checkpoint reproduces on another CPU or code path, and a wrong checkpoint, data set or
model does not.
"""

from __future__ import annotations

from pathlib import Path

import pytest

from lsbench.execution.fitting import checkpoint_folder
from lsbench.execution.reproduce import Reproduction, reproduce
from lsbench.plugins import get_registry
from lsbench.report.reproduce import Check, compare
from lsbench.storage.records import MetricRecord, ResultsFile
from lsbench.suites import load_suite

ROOT = Path(__file__).resolve().parents[2]
BOARD = ROOT / "leaderboards" / "paper"
CHECKPOINTS = BOARD / "checkpoints"
SUITE = load_suite("paper")
_SPECS = [spec for spec in SUITE.approximators
          if get_registry().get(spec.name).kind == "learned"]
LEARNED = tuple(sorted({spec.name for spec in _SPECS}))
# (board row, seed) of every learned configuration: its label (fno-adaptive) or its
# name, at its own seeds when it names them.
CASES = sorted((spec.label or spec.name, seed) for spec in _SPECS
               for seed in (spec.seeds or SUITE.seeds))


def test_every_learned_approximator_and_seed_has_a_committed_checkpoint() -> None:
    assert len(LEARNED) >= 3 and len(SUITE.seeds) >= 3
    results = ResultsFile.model_validate_json((BOARD / "results.json").read_text())
    published = {(r.cell.row_name, r.cell.seed) for r in results.records
                 if isinstance(r, MetricRecord) and r.cell.task == "accuracy"}
    assert ("fno-adaptive", 0) in CASES
    for name, seed in CASES:
        folder = CHECKPOINTS / checkpoint_folder(name) / f"seed-{seed}"
        assert folder.is_dir() and any(folder.iterdir()), folder
        assert (name, seed) in published  # and a published row of its own


@pytest.fixture(scope="module")
def reproduction() -> tuple[Reproduction, list[Check]]:
    done = reproduce(BOARD, tasks=["accuracy"], approximators=LEARNED, splits=["test"],
                     in_process=True)
    return done, compare(done.published, done.records, get_registry().metric_declarations())


@pytest.mark.slow  # every committed checkpoint loaded and run: `make test-slow`, in CI
def test_every_learned_checkpoint_ran_none_skipped(
        reproduction: tuple[Reproduction, list[Check]]) -> None:
    done, _ = reproduction
    assert not done.plan.skipped
    assert not done.failed, [reason for _, reason in done.summary.failures][:3]
    assert {(c.info.row_name, c.seed) for c in done.plan.cells} == set(CASES)


@pytest.mark.slow  # every committed checkpoint loaded and run: `make test-slow`, in CI
@pytest.mark.parametrize(("name", "seed"), CASES)
def test_checkpoint_reproduces_the_published_accuracy_within_tolerance(
        reproduction: tuple[Reproduction, list[Check]], name: str, seed: int) -> None:
    _, checks = reproduction
    mine = [c for c in checks if (c.row, c.seed) == (name, seed)]
    assert {c.split for c in mine if c.kind == "abs_error"} == {"test"}
    assert len({c.metric for c in mine}) >= 10  # every accuracy metric of the test split
    outside = [(c.metric, c.kind, c.split, c.deviation, c.allowed, c.problem)
               for c in mine if c.judged and not c.ok]
    assert not outside
