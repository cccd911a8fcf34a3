"""The adaptive loops' keywords are one config object (AdaptiveLoopConfig): the public
function's keywords are its fields, it runs the same loop, and it is checked as before."""

from __future__ import annotations

import dataclasses
import inspect

import numpy as np
import pytest

from lsbench.control.adaptive import (
    AdaptiveGains,
    AdaptiveLoopConfig,
    _simulate,
    _Starts,
    adaptive_cases,
    simulate_adaptive_batch,
)
from lsbench.control.pde import compiled_kernels
from lsbench.errors import InputError

N, HORIZON = 51, 1.0


def test_the_public_keywords_are_the_configs_fields_with_its_defaults() -> None:
    params = inspect.signature(simulate_adaptive_batch).parameters
    keywords = {name: p.default for name, p in params.items()
                if p.kind is inspect.Parameter.KEYWORD_ONLY}
    fields = {f.name: f for f in dataclasses.fields(AdaptiveLoopConfig)}
    assert set(keywords) | {"horizon"} == set(fields)
    assert params["horizon"].default == fields["horizon"].default
    for name, default in keywords.items():
        if name == "gains":  # None there: the default gains, built by the config
            assert default is None and AdaptiveLoopConfig().gains == AdaptiveGains()
        else:
            assert default == fields[name].default, name


def test_a_config_runs_the_loop_the_keywords_run() -> None:
    cases = adaptive_cases(2, 1, 3, N)
    starts = _Starts([c.plant for c in cases], [c.equilibrium for c in cases],
                     [c.x0 for c in cases], [c.k_hat0 for c in cases],
                     [c.mu_hat0 for c in cases])
    options = dict(beta=0.5, gains=AdaptiveGains(gamma_k=10.0), record_steps=[[0, 7], [3]],
                   blowup=20.0, query_tolerance=[0.0, 1e-4])
    by_keywords = simulate_adaptive_batch(*starts, None, HORIZON, **options)
    by_config = _simulate(starts, None, AdaptiveLoopConfig(horizon=HORIZON, **options),
                          compiled=compiled_kernels() is not None)
    for one, two in zip(by_keywords, by_config, strict=True):
        np.testing.assert_allclose(one.trajectory.u, two.trajectory.u, rtol=1e-12)
        np.testing.assert_allclose(one.recorded_k, two.recorded_k, rtol=1e-12)
        np.testing.assert_array_equal(one.recorded_t, two.recorded_t)
    # The config's settings reach the loop: other gains give another run.
    other = simulate_adaptive_batch(*starts, None, HORIZON, **{**options, "gains": None})
    assert not np.allclose(other[0].trajectory.u, by_keywords[0].trajectory.u)


@pytest.mark.parametrize(("change", "argument"), [
    ({"beta": -1.0}, "beta"), ({"query_tolerance": -1e-3}, "query_tolerance"),
    ({"query_tolerance": [0.0, 0.0, 0.0]}, "query_tolerance"),
])
def test_a_bad_setting_is_refused_by_name(change: dict[str, object], argument: str) -> None:
    cases = adaptive_cases(2, 1, 3, N)
    starts = _Starts([c.plant for c in cases], [c.equilibrium for c in cases],
                     [c.x0 for c in cases], [c.k_hat0 for c in cases],
                     [c.mu_hat0 for c in cases])
    with pytest.raises(InputError) as caught:
        simulate_adaptive_batch(*starts, None, 0.1, **change)  # type: ignore[arg-type]
    assert caught.value.argument == argument
