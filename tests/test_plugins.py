"""The registry: discovery, isolation of failing plugins, name clashes, LSBENCH_PLUGINS."""

from __future__ import annotations

import re
import subprocess
import sys
import textwrap
from pathlib import Path
from types import SimpleNamespace
from typing import Any

import numpy as np
import pytest
from pydantic import ConfigDict

from lsbench.approximator import Approximator, ApproximatorOptions
from lsbench.cli.options import parse_options
from lsbench.errors import InputError, PluginError
from lsbench.hookspecs import hookimpl
from lsbench.plugins import (
    clear_registry_cache,
    get_approximator,
    get_registry,
    load_registry,
    selected_plugins,
)
from lsbench.testing import tiny_labelled_set

ROOT = Path(__file__).resolve().parents[1]
BUILT_INS = {"bisection", "chebyshev", "euler-lotka", "newton"}
EXAMPLE = ROOT / "plugins" / "example" / "lsbench_example" / "__init__.py"


class Constant(Approximator):
    """Predicts a constant: enough to exercise the registry."""

    name = "constant"
    kind = "numeric"

    def predict(self, k: Any, mu: Any, a: Any) -> Any:
        return np.zeros(np.shape(k)[0])


def plugin(*classes: type, hook_name: str = "register_approximators") -> Any:
    """A plugin object whose hook registers ``classes``."""

    def register_approximators(register: Any) -> None:
        for cls in classes:
            register(cls)

    register_approximators.__name__ = hook_name
    return SimpleNamespace(**{hook_name: hookimpl(register_approximators)},
                           __name__=f"plugin_{hook_name}_{len(classes)}")


def write(tmp_path: Path, name: str, body: str) -> Path:
    path = tmp_path / name
    path.write_text(textwrap.dedent(body))
    return path


@pytest.fixture(autouse=True)
def _fresh_cache() -> Any:
    clear_registry_cache()
    yield
    clear_registry_cache()


def test_hook_register_approximators_records_class_and_provider() -> None:
    registry = load_registry(plugins=[plugin(Constant)], entry_points=False)
    assert registry.names() == ["constant"]
    reg = next(iter(registry))
    assert reg.cls is Constant and reg.cls.kind == "numeric" and not reg.cls.tags
    assert reg.provider.plugin == "plugin_register_approximators_1"
    assert registry.failures == []


def test_built_ins_come_through_entry_points_of_the_lsbench_distribution() -> None:
    registry = load_registry(environ={})
    assert set(registry.names()) >= BUILT_INS
    for reg in registry:
        if reg.cls.name in BUILT_INS:
            assert reg.provider.distribution == "lsbench"
            assert reg.cls.__module__.startswith("lsbench_plugins.")


def test_core_never_imports_the_built_ins_by_name() -> None:
    importing = re.compile(
        r"^\s*(from|import)\s+lsbench_plugins|import_module\(\s*['\"]lsbench_plugins", re.M
    )
    offenders = [str(path.relative_to(ROOT)) for path in (ROOT / "lsbench").rglob("*.py")
                 if importing.search(path.read_text())]
    assert offenders == []
    assert importing.search("from lsbench_plugins.newton import Newton")


def test_plugins_load_lazily_on_first_use() -> None:
    code = (
        "import sys, lsbench, lsbench.plugins, lsbench.cli;"
        "before = [m for m in sys.modules if m.startswith('lsbench_plugins.')];"
        "lsbench.plugins.get_registry();"
        "after = [m for m in sys.modules if m.startswith('lsbench_plugins.')];"
        "print(len(before), len(after) > 0)"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True, env={"LSBENCH_PLUGINS": "newton", "PATH": ""})
    assert out.stdout.split() == ["0", "True"]


def test_failing_import_is_recorded_reported_and_skipped(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    broken = write(tmp_path, "broken.py", "import no_such_module_for_lsbench\n")
    registry = load_registry(plugin_paths=[broken], plugins=[plugin(Constant)],
                             entry_points=False)
    assert registry.names() == ["constant"]
    (failure,) = registry.failures
    assert failure.provider.plugin == "broken.py"
    assert "ModuleNotFoundError" in failure.error and "no_such_module_for_lsbench" in failure.error
    assert isinstance(failure.to_error(), PluginError)
    err = capsys.readouterr().err
    assert "broken.py" in err and "no_such_module_for_lsbench" in err and "skipped" in err


def test_unknown_hook_is_caught_by_check_pending() -> None:
    typo = plugin(Constant, hook_name="register_approximator")
    registry = load_registry(plugins=[typo, plugin(Constant)], entry_points=False,
                             warn=False)
    assert registry.names() == ["constant"]
    (failure,) = registry.failures
    assert "register_approximator" in failure.error and "unknown hook" in failure.error


def test_hook_that_raises_is_skipped_with_its_error() -> None:
    class Exploding:
        __name__ = "exploding"

        @hookimpl
        def register_approximators(self, register: Any) -> None:
            register(Constant)
            raise RuntimeError("boom in the plugin")

    registry = load_registry(plugins=[Exploding()], entry_points=False, warn=False)
    assert registry.names() == []  # nothing half-registered
    assert "RuntimeError: boom in the plugin" in registry.failures[0].error


class Abstract(Approximator):
    name = "abstract"


class BadTags(Constant):
    name = "bad-tags"
    tags = frozenset({"fast"})


class BadName(Constant):
    name = "Bad Name"


class LooseOptions(Constant):
    name = "loose"

    class Options(ApproximatorOptions):
        model_config = ConfigDict(extra="allow", frozen=True)


@pytest.mark.parametrize(("registered", "message"), [
    (object, "not an Approximator subclass"),
    (Constant(), "not an Approximator subclass"),
    (Abstract, "abstract"),
    (BadTags, "unknown tags ['fast']"),
    (BadName, "names are lower-case"),
    (LooseOptions, "extra='forbid'"),
])
def test_invalid_registrations_are_rejected(registered: Any, message: str) -> None:
    registry = load_registry(plugins=[plugin(registered)], entry_points=False, warn=False)
    assert registry.names() == []
    assert message in registry.failures[0].error


def test_name_clash_is_a_conflict_refused_only_where_used(tmp_path: Path) -> None:
    path = write(tmp_path, "my_newton.py", """
        import numpy as np
        from lsbench.approximator import Approximator
        from lsbench.hookspecs import hookimpl

        class MyNewton(Approximator):
            name = "newton"
            def predict(self, k, mu, a):
                return np.zeros(len(k))

        @hookimpl
        def register_approximators(register):
            register(MyNewton)
    """)
    registry = load_registry(plugin_paths=[path], environ={"LSBENCH_PLUGINS": "newton,chebyshev"})
    # Unrelated names keep working; the clashing name is refused, naming both.
    assert registry.names() == ["chebyshev"] and registry.get("chebyshev").name == "chebyshev"
    assert sorted(r.provider.describe() for r in registry.conflicts["newton"]) == sorted(
        [f"plugin file {path}", "plugin 'newton' (distribution lsbench 0.1.0)"])
    with pytest.raises(PluginError) as info:
        registry.get("newton")
    message = str(info.value)
    assert "'newton' is registered twice" in message
    assert "plugin 'newton' (distribution lsbench" in message and str(path) in message


@pytest.mark.parametrize(("value", "expected"), [
    ("newton", {"newton"}),
    ("newton, Chebyshev", {"newton", "chebyshev"}),
    ("euler_lotka", {"euler-lotka"}),
    ("", set()),
    (" , ", set()),
])
def test_lsbench_plugins_restricts_entry_points(value: str, expected: set[str]) -> None:
    registry = load_registry(environ={"LSBENCH_PLUGINS": value})
    assert set(registry.names()) == expected
    assert registry.failures == []


def test_lsbench_plugins_selects_a_whole_distribution_by_name() -> None:
    registry = load_registry(environ={"LSBENCH_PLUGINS": "lsbench"}, warn=False)
    assert set(registry.names()) >= BUILT_INS


def test_lsbench_plugins_naming_nothing_is_an_input_error() -> None:
    with pytest.raises(InputError, match="LSBENCH_PLUGINS names 'no-such-plugin'"):
        load_registry(environ={"LSBENCH_PLUGINS": "newton,no-such-plugin"}, warn=False)


def test_a_filtered_out_reference_says_how_to_keep_it() -> None:
    registry = load_registry(environ={"LSBENCH_PLUGINS": "chebyshev"}, warn=False)
    with pytest.raises(InputError, match="LSBENCH_PLUGINS filtered out plugin 'newton' "
                       r"\(distribution lsbench .*\): add 'newton' to LSBENCH_PLUGINS"):
        registry.get("newton")


def test_selected_plugins_semantics() -> None:
    assert selected_plugins({}) is None
    assert selected_plugins({"LSBENCH_PLUGINS": ""}) == frozenset()
    assert selected_plugins({"LSBENCH_PLUGINS": "A_b.c, d"}) == {"a-b-c", "d"}


def test_local_file_plugins_and_missing_files(tmp_path: Path) -> None:
    registry = load_registry(plugin_paths=[EXAMPLE], entry_points=False)
    reg = next(iter(registry))
    assert reg.cls.name == "example-ridge" and reg.provider.path == str(EXAMPLE)
    with pytest.raises(InputError, match="no such file"):
        load_registry(plugin_paths=[tmp_path / "missing.py"], entry_points=False)


def test_get_registry_is_cached_per_configuration(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("LSBENCH_PLUGINS", "newton")
    first = get_registry()
    assert get_registry() is first and first.names() == ["newton"]
    assert get_registry([EXAMPLE]) is not first
    monkeypatch.setenv("LSBENCH_PLUGINS", "chebyshev")
    assert get_registry().names() == ["chebyshev"]


def test_get_approximator_builds_with_options(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("LSBENCH_PLUGINS", "chebyshev")
    model = get_approximator("chebyshev", degree=9)
    assert model.name == "chebyshev" and model.options.degree == 9  # type: ignore[attr-defined]
    with pytest.raises(InputError, match=r"invalid option 'degre'.*options: seed, degree"):
        get_approximator("chebyshev", degre=9)
    with pytest.raises(InputError, match="unknown approximator 'nope' \\(known: chebyshev\\)"):
        get_approximator("nope")
    with pytest.raises(InputError, match="numeric approximator: it has no checkpoint"):
        get_approximator("chebyshev", checkpoint="/tmp")


def test_get_approximator_loads_a_checkpoint(tmp_path: Path,
                                             monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("LSBENCH_PLUGINS", "")
    train = tiny_labelled_set(16)
    model = get_approximator("example-ridge", [EXAMPLE]).fit(train)
    model.save(tmp_path / "ckpt")
    loaded = get_approximator("example-ridge", [EXAMPLE], checkpoint=tmp_path / "ckpt")
    np.testing.assert_array_equal(loaded.predict(train.k, train.mu, train.a),
                                  model.predict(train.k, train.mu, train.a))
    with pytest.raises(InputError, match="cannot be combined with a checkpoint"):
        get_approximator("example-ridge", [EXAMPLE], checkpoint=tmp_path / "ckpt", alpha=1.0)
    with pytest.raises(InputError, match="is not a directory"):
        get_approximator("example-ridge", [EXAMPLE], checkpoint=tmp_path / "absent")
    (tmp_path / "empty").mkdir()
    with pytest.raises(InputError, match="not a readable example-ridge checkpoint"):
        get_approximator("example-ridge", [EXAMPLE], checkpoint=tmp_path / "empty")


def test_unknown_name_mentions_failed_plugins(tmp_path: Path) -> None:
    broken = write(tmp_path, "fno_like.py", "raise ImportError('needs a GPU library')\n")
    registry = load_registry(plugin_paths=[broken], entry_points=False, warn=False)
    with pytest.raises(InputError, match=r"fno_like\.py failed to load.*needs a GPU library"):
        registry.get("fno-like")


def test_parse_options() -> None:
    assert parse_options(["degree=16", "tol=1e-8", "budget=test", "flag=true"]) == {
        "degree": 16, "tol": 1e-8, "budget": "test", "flag": True}
    with pytest.raises(InputError, match="not KEY=VALUE"):
        parse_options(["degree"])
