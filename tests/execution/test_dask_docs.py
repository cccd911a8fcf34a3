"""docs/dask.md stays true: the progress line it quotes, the grace period, the options it
passes to lsbench and to Dask's own commands, and the refused local-only limits."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

from lsbench.errors import InputError

ROOT = Path(__file__).resolve().parents[2]
PAGE = " ".join((ROOT / "docs" / "dask.md").read_text(encoding="utf-8").split())


def test_the_lost_worker_line_is_the_one_quoted() -> None:
    from lsbench.execution.dask import DaskExecutor

    said: list[str] = []
    executor = DaskExecutor("tcp://node0:8786", on_notice=said.append)
    executor._seen = {"tcp://10.0.0.1:4000", "tcp://10.0.0.2:4000"}
    executor._say_lost({"tcp://10.0.0.2:4000"})
    assert said == ["dask: lost worker tcp://10.0.0.1:4000; 1 worker left, its cells are "
                    "retried on the others"]
    assert "dask: lost worker tcp://...; 1 worker left, its cells are retried on the others" \
        in PAGE


def test_the_grace_period_is_the_one_said() -> None:
    from lsbench.execution.dask import POOL_GRACE_S

    assert f"every worker for {POOL_GRACE_S:g} seconds" in PAGE


def test_the_run_command_parses_and_local_limits_are_refused() -> None:
    from lsbench.api import check_run_options

    command = re.search(r"\$ (lsbench run --suite quick --executor dask [^$`]*?--store "
                        r"results\.sqlite)", PAGE)
    assert command is not None
    assert "--scheduler tcp://node0:8786 --workers 4" in command.group(1)
    check_run_options(workers=4, executor="dask", scheduler="tcp://node0:8786")
    for limit in ({"cell_timeout": 10.0}, {"cell_memory": 2**30}):
        with pytest.raises(InputError, match="for the local executor"):
            check_run_options(executor="dask", **limit)
    assert "are refused with `--executor dask`" in PAGE


def test_the_dask_options_exist() -> None:
    pytest.importorskip("distributed", reason="the dask extra is not installed")
    from distributed.cli.dask_scheduler import main as scheduler
    from distributed.cli.dask_worker import main as worker

    def flags(command: object) -> set[str]:
        return {o for p in command.params for o in (*p.opts, *p.secondary_opts)}  # type: ignore[attr-defined]

    assert {"--host", "--port", "--dashboard-address", "--no-dashboard"} <= flags(scheduler)
    assert {"--nworkers", "--nthreads", "--dashboard-address", "--no-nanny",
            "--memory-limit", "--lifetime"} <= flags(worker)
    for flag in ("--dashboard-address :8787", "--nworkers 2 --nthreads 1", "--no-dashboard",
                 "--no-nanny", "--memory-limit"):
        assert flag in PAGE
