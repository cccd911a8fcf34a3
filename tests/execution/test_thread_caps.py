"""Worker pools share the cores out: each child's numeric thread pools are capped."""

from __future__ import annotations

import os

import pytest

from lsbench.execution.isolation import THREAD_ENV, child_thread_caps, run_isolated


def _thread_env(_: int) -> dict[str, str | None]:
    return {name: os.environ.get(name) for name in THREAD_ENV}


def _cores() -> int:
    return len(os.sched_getaffinity(0))


@pytest.fixture
def unset_threads(monkeypatch: pytest.MonkeyPatch) -> None:
    for name in THREAD_ENV:
        monkeypatch.delenv(name, raising=False)


def test_the_cores_are_shared_out_among_the_workers(unset_threads: None) -> None:
    cores = _cores()
    assert child_thread_caps(1) == {name: str(cores) for name in THREAD_ENV}
    assert child_thread_caps(2) == {name: str(max(1, cores // 2)) for name in THREAD_ENV}
    # More workers than cores: one thread each, never zero.
    assert child_thread_caps(cores + 3) == {name: "1" for name in THREAD_ENV}


def test_a_users_setting_is_kept(unset_threads: None, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("OMP_NUM_THREADS", "7")
    caps = child_thread_caps(2)
    assert "OMP_NUM_THREADS" not in caps
    assert set(caps) == set(THREAD_ENV) - {"OMP_NUM_THREADS"}


def test_children_start_with_the_caps_and_the_parent_keeps_its_environment(
        unset_threads: None) -> None:
    workers = _cores() + 1  # one thread each, whatever the machine
    results = dict(run_isolated(_thread_env, [[0], [1]], workers=workers))
    for env in results.values():
        assert env == {name: "1" for name in THREAD_ENV}
    assert all(name not in os.environ for name in THREAD_ENV)
