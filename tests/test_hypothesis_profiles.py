"""The hypothesis profiles of tests/conftest.py: `ci` repeats itself, `dev` explores."""

from __future__ import annotations

import os

from hypothesis import given, settings
from hypothesis import strategies as st


def _draws(profile: str) -> list[int]:
    drawn: list[int] = []

    @settings(settings.get_profile(profile), max_examples=25)
    @given(st.integers())
    def draw(value: int) -> None:
        drawn.append(value)

    draw()
    return drawn


def test_ci_draws_the_same_examples_every_run() -> None:
    assert _draws("ci") == _draws("ci")
    ci = settings.get_profile("ci")
    assert ci.derandomize and ci.database is None and ci.deadline is None


def test_dev_explores() -> None:
    """New examples each run: two runs of 25 integers agree only by a vanishing chance."""
    assert not settings.get_profile("dev").derandomize
    assert _draws("dev") != _draws("dev")


def test_the_loaded_profile_follows_hypothesis_profile() -> None:
    """`ci` unless HYPOTHESIS_PROFILE names another (as CI and `make test` leave it)."""
    wanted = settings.get_profile(os.environ.get("HYPOTHESIS_PROFILE", "ci"))
    loaded = settings.default
    assert loaded is not None
    assert (loaded.derandomize, loaded.database) == (wanted.derandomize, wanted.database)
