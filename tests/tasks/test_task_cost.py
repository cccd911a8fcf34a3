"""The cost task: timings, memory and parameter counts."""

from __future__ import annotations

from runnerkit import (
    SPLITS,
    Exact,
    Mean,
    context,
    suite,
)

from lsbench.control.scenarios import BUILTIN_SCENARIO_MAP
from lsbench.tasks import TaskContext
from lsbench.tasks.cost import CostOptions, CostTask, parameter_count

# -- the cost task -----------------------------------------------------------------------


def test_cost_task_reports_timings_memory_and_parameters() -> None:
    options = CostOptions(repeats=3, warmup=1, throughput_batch=40)
    learned = Mean().fit(SPLITS["train"])
    metrics = {m.name: m for m in CostTask(options).run(learned, context("mean"), seed=0)}
    assert metrics["latency_batch1_s"].value > 0
    assert metrics["throughput_per_s"].better == "higher"
    assert metrics["throughput_batch"].value == 40
    assert metrics["fit_time_s"].value == 0.25
    assert metrics["parameter_count"].value == 1
    assert metrics["peak_traced_memory_bytes"].value > 0
    assert metrics["max_rss_bytes"].value > 0
    assert parameter_count(Exact()) is None


def test_cost_throughput_batch_respects_max_cases() -> None:
    s = suite(approximators=[{"name": "exact", "max_cases": 7}])
    ctx = TaskContext(suite=s, task=s.tasks[1], approximator=s.approximators[0], splits=SPLITS,
                      scenarios=BUILTIN_SCENARIO_MAP)
    metrics = {m.name: m.value for m in CostTask(CostOptions(repeats=1)).run(Exact(), ctx, 0)}
    assert metrics["throughput_batch"] == 7
