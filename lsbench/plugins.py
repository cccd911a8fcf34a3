"""The plugin manager and the registries of approximators, tasks, splits and scenarios.

Approximators, tasks, splits and closed-loop scenarios reach lsbench only through the
hooks of :mod:`lsbench.hookspecs` (``register_approximators``, ``register_tasks``,
``register_splits``, ``register_scenarios``), from three sources:

- installed distributions, through entry points of the group ``lsbench``
  (lsbench's own built-ins in ``lsbench_plugins`` come this way too);
- local files given as ``--plugin PATH`` (``plugin_paths`` below);
- plugin objects passed to :func:`load_registry` directly (tests, notebooks).

The environment variable ``LSBENCH_PLUGINS`` restricts the entry points that load:

- unset: every entry point of every installed distribution loads;
- a comma-separated list: only entry points whose name, or whose distribution's
  name, is listed load (names compare case-insensitively, with ``-``, ``_`` and
  ``.`` equivalent); a listed name that matches nothing is an :class:`InputError`;
- empty (or only commas and spaces): no entry point loads.

The entry point ``core`` of the ``lsbench`` distribution (the built-in tasks, splits
and scenarios, no approximator) always loads. Local files always load. A plugin that
fails (import error, unknown hook, bad registration) is recorded as a
:class:`PluginFailure`, reported once on stderr and skipped; everything else keeps
working. Two providers registering the same name is a *conflict*: both are listed
(``lsbench list`` status ``conflict``) and only a use of that name is refused, naming
both, so a local file can never silently replace a built-in.

Nothing is imported before the first call to :func:`get_registry` (lazy loading), and
there is no process-wide "current" registry: whoever needs a name resolved is handed the
registry (or what was resolved in it) explicitly.
"""

from __future__ import annotations

import hashlib
import importlib.util
import inspect
import os
import re
import sys
from collections.abc import Callable, Iterable, Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from importlib import metadata
from pathlib import Path
from types import ModuleType
from typing import Any

import pluggy
from pydantic import ValidationError

from lsbench import hookspecs
from lsbench.approximator import TAGS, Approximator, ApproximatorOptions, fit_signature_problem
from lsbench.components import MetricSpec, Scenario, SplitInfo, Task
from lsbench.errors import (
    InputError,
    LsbenchError,
    PluginError,
    PluginFault,
    interrupt_mark,
    is_plugin_exit,
    plugin_call,
    validation_problem,
)

__all__ = [
    "ALWAYS_LOADED",
    "COMPONENT_KINDS",
    "ENV_VAR",
    "Component",
    "PluginFailure",
    "Provider",
    "Registration",
    "Registry",
    "clear_registry_cache",
    "get_approximator",
    "get_registry",
    "load_registry",
    "registry_for",
    "selected_plugins",
]

ENV_VAR = "LSBENCH_PLUGINS"
# (distribution, entry point) pairs that LSBENCH_PLUGINS never filters out: the core's
# tasks, splits and scenarios, which every suite needs and which compete with nothing.
ALWAYS_LOADED = frozenset({("lsbench", "core")})
# What the non-approximator hooks register, by kind: hook name and registry attribute.
COMPONENT_KINDS: dict[str, str] = {
    "task": "register_tasks", "split": "register_splits", "scenario": "register_scenarios",
}
_NAME_PATTERN = re.compile(r"[a-z0-9][a-z0-9._-]*")


def _normalize(name: str) -> str:
    return re.sub(r"[-_.]+", "-", name).strip().lower()


@dataclass(frozen=True)
class Provider:
    """Where a plugin comes from: its name, and its distribution or its file."""

    plugin: str
    distribution: str | None = None
    distribution_version: str | None = None
    path: str | None = None

    def describe(self) -> str:
        """E.g. ``plugin 'newton' (distribution lsbench 0.1.0)``."""
        if self.path is not None:
            return f"plugin file {self.path}"
        if self.distribution is not None:
            version = f" {self.distribution_version}" if self.distribution_version else ""
            return f"plugin {self.plugin!r} (distribution {self.distribution}{version})"
        return f"plugin {self.plugin!r}"


@dataclass(frozen=True)
class PluginFailure:
    """A plugin that was skipped: who it is and why (the exception, as text)."""

    provider: Provider
    error: str

    def to_error(self) -> PluginError:
        return PluginError(f"{self.provider.describe()} failed: {self.error}")


@dataclass(frozen=True)
class Registration:
    """One registered approximator class and the plugin that provided it."""

    cls: type[Approximator]
    provider: Provider


@dataclass(frozen=True)
class Component:
    """A task, split or scenario registered by a plugin: its kind, name, object, provider."""

    kind: str
    name: str
    obj: Any
    provider: Provider


@dataclass
class Registry:
    """The approximators, tasks, splits and scenarios of one configuration, and the
    plugins that failed.

    Iterating yields the :class:`Registration` records sorted by name. The
    approximators are collected when the registry is built; the tasks, splits and
    scenarios on first use (:attr:`components`), so that listing approximators imports
    no task's, split's or scenario's module (a plugin failing in those hooks is
    recorded then). Every lookup of a name goes through one registry object passed
    explicitly: the runner resolves a suite's names in it when the suite is expanded.
    """

    plugin_manager: pluggy.PluginManager
    registrations: dict[str, Registration] = field(default_factory=dict)
    failures: list[PluginFailure] = field(default_factory=list)
    # A name registered by several providers: each of them, and no entry above.
    conflicts: dict[str, list[Registration]] = field(default_factory=dict)
    # Entry points LSBENCH_PLUGINS filtered out, by normalized name (for the hint).
    filtered: dict[str, Provider] = field(default_factory=dict)
    # What built this registry (LSBENCH_PLUGINS, local files): enough for a worker
    # process to build the same one (get_registry(*config)).
    config: tuple[str | None, tuple[str, ...]] = (None, ())
    _collect_components: Callable[[], tuple[dict[str, dict[str, Component]],
                                            dict[str, dict[str, list[Component]]]]] | None = \
        field(default=None, repr=False)
    _components: dict[str, dict[str, Component]] | None = field(default=None, repr=False)
    _component_conflicts: dict[str, dict[str, list[Component]]] | None = field(
        default=None, repr=False)

    def __iter__(self) -> Iterator[Registration]:
        return iter(sorted(self.registrations.values(), key=lambda r: r.cls.name))

    def __contains__(self, name: object) -> bool:
        return name in self.registrations

    def __len__(self) -> int:
        return len(self.registrations)

    def load_components(self) -> None:
        """Collect the tasks, splits and scenarios now (they are otherwise collected on
        first use), e.g. in a worker before its first cell's clock starts."""
        if self._components is None:
            if self._collect_components is None:
                self._components = {kind: {} for kind in COMPONENT_KINDS}
                self._component_conflicts = {kind: {} for kind in COMPONENT_KINDS}
            else:
                self._components, self._component_conflicts = self._collect_components()
                self._collect_components = None

    @property
    def components(self) -> dict[str, dict[str, Component]]:
        """The registered tasks, splits and scenarios: kind -> name -> :class:`Component`."""
        self.load_components()
        assert self._components is not None
        return self._components

    @property
    def component_conflicts(self) -> dict[str, dict[str, list[Component]]]:
        """Component names registered by several providers: kind -> name -> each of them."""
        self.load_components()
        assert self._component_conflicts is not None
        return self._component_conflicts

    def names(self) -> list[str]:
        return sorted(self.registrations)

    def get(self, name: str) -> type[Approximator]:
        """The class registered as ``name``.

        :class:`PluginError` naming both providers for a conflict; :class:`InputError`
        listing the known names (and a filtering ``LSBENCH_PLUGINS``) for an unknown one.
        """
        if name in self.conflicts:
            raise _conflict_error("approximator", name,
                                  [r.provider for r in self.conflicts[name]])
        try:
            return self.registrations[name].cls
        except KeyError:
            known = ", ".join(self.names()) or "none"
            failed = "".join(
                f"; {f.provider.describe()} failed to load ({f.error})" for f in self.failures
            )
            raise InputError(
                f"unknown approximator {name!r} (known: {known}){failed}{self._hint(name)}",
                argument="name", value=name,
            ) from None

    def _hint(self, name: str) -> str:
        provider = self.filtered.get(_normalize(name))
        if provider is None:
            return ""
        return (f"; {ENV_VAR} filtered out "
                f"{provider.describe()}: add {provider.plugin!r} to {ENV_VAR} to keep it")

    def component(self, kind: str, name: str) -> Any:
        """The task, split or scenario ``name`` (``kind`` one of :data:`COMPONENT_KINDS`)."""
        if name in self.component_conflicts[kind]:
            raise _conflict_error(kind, name,
                                  [c.provider for c in self.component_conflicts[kind][name]])
        try:
            return self.components[kind][name].obj
        except KeyError:
            known = ", ".join(sorted(self.components[kind])) or "none"
            raise InputError(f"unknown {kind} {name!r} (known: {known})", argument=kind,
                             value=name) from None

    def component_names(self, kind: str) -> list[str]:
        """Names of the registered ``kind`` components (conflicting ones excluded), sorted."""
        return sorted(self.components[kind])

    def task(self, name: str) -> type[Task]:
        """The task class registered as ``name`` (the ``register_tasks`` hook)."""
        cls: type[Task] = self.component("task", name)
        return cls

    def split(self, name: str) -> SplitInfo:
        """The split registered as ``name`` (the ``register_splits`` hook)."""
        info: SplitInfo = self.component("split", name)
        return info

    def splits(self) -> dict[str, SplitInfo]:
        """Every registered split by name (conflicting names left out)."""
        return {name: self.split(name) for name in self.component_names("split")}

    def scenarios(self) -> dict[str, Scenario]:
        """Every registered scenario (plant or initial condition) by name."""
        return {name: self.component("scenario", name)
                for name in self.component_names("scenario")}

    def metric_declarations(self) -> dict[str, tuple[MetricSpec, ...]]:
        """Each registered task's declared metrics (``Task.metrics``), by task name: what
        the boards read to title, format, rank and judge a task's columns."""
        return {name: tuple(getattr(self.task(name), "metrics", ()))
                for name in self.component_names("task")}

    def create(
        self, name: str, *, checkpoint: str | Path | None = None, **options: Any
    ) -> Approximator:
        """An instance of ``name``: built from ``options``, or loaded from ``checkpoint``."""
        cls = self.get(name)
        if checkpoint is None:
            return _construct(cls, options)
        if options:
            raise InputError(
                f"options {sorted(options)} cannot be combined with a checkpoint, which "
                "holds the options it was trained with",
                argument="options", value=sorted(options),
            )
        return _load_checkpoint(cls, Path(checkpoint))


def _conflict_error(kind: str, name: str, providers: Sequence[Provider]) -> PluginError:
    who = " and by ".join(p.describe() for p in providers)
    return PluginError(f"{kind} name {name!r} is registered twice: by {who}; load only one "
                       f"of them ({ENV_VAR} selects entry points, --plugin adds files)")


# What plugin code may raise and lsbench catches: any Exception, and the SystemExit or
# KeyboardInterrupt that is the plugin's own (lsbench.errors.is_plugin_exit); each site
# re-raises a user's Ctrl-C.
_PLUGIN_RAISES = (Exception, SystemExit, KeyboardInterrupt)


def _reraise_user_interrupt(exc: BaseException, mark: int | None) -> None:
    if not isinstance(exc, Exception) and not is_plugin_exit(exc, mark):
        raise exc


def _construct(cls: type[Approximator], options: Mapping[str, Any]) -> Approximator:
    mark = interrupt_mark()
    try:
        return cls(**options)
    except LsbenchError:
        raise
    except ValidationError as exc:
        problem = validation_problem(exc, fallback="options")
        known = ", ".join(cls.Options.model_fields)
        raise InputError(
            f"invalid option {problem.where!r} for {cls.name}: {problem.message} "
            f"(got {problem.value!r}; options: {known})",
            argument=problem.where, value=problem.value, where=cls.name,
        ) from None
    except _PLUGIN_RAISES as exc:
        _reraise_user_interrupt(exc, mark)
        raise PluginFault(cls.name, "__init__", exc) from exc


def _load_checkpoint(cls: type[Approximator], path: Path) -> Approximator:
    if cls.kind != "learned":
        raise InputError(
            f"{cls.name} is a numeric approximator: it has no checkpoint to load",
            argument="checkpoint", value=str(path),
        )
    if not path.is_dir():
        raise InputError(
            f"checkpoint {path} is not a directory", argument="checkpoint", value=str(path)
        )
    with plugin_call(cls.name, "load"):
        return cls.load(path)


def selected_plugins(environ: Mapping[str, str] | None = None) -> frozenset[str] | None:
    """The normalized names ``LSBENCH_PLUGINS`` selects, or ``None`` when it is unset."""
    value = (os.environ if environ is None else environ).get(ENV_VAR)
    if value is None:
        return None
    return frozenset(_normalize(part) for part in value.split(",") if part.strip())


def _validate(cls: object, provider: Provider) -> type[Approximator]:
    """Check a registered class against the contract of :class:`Approximator`."""
    what = provider.describe()
    if not (inspect.isclass(cls) and issubclass(cls, Approximator)):
        raise PluginError(f"{what} registered {cls!r}, which is not an Approximator subclass")
    name = getattr(cls, "name", None)
    if not (isinstance(name, str) and _NAME_PATTERN.fullmatch(name)):
        raise PluginError(
            f"{what} registered {cls.__qualname__} with name {name!r}: names are lower-case "
            "letters, digits, '.', '_' and '-'"
        )
    if inspect.isabstract(cls):
        missing = ", ".join(sorted(getattr(cls, "__abstractmethods__", ())))
        raise PluginError(f"{what} registered {name!r}, which is abstract (missing: {missing})")
    if cls.kind not in ("numeric", "learned"):
        raise PluginError(f"{what}: {name!r} has kind {cls.kind!r}, not 'numeric' or 'learned'")
    unknown = set(cls.tags) - TAGS
    if unknown:
        raise PluginError(
            f"{what}: {name!r} declares unknown tags {sorted(unknown)} (known: {sorted(TAGS)})"
        )
    options = cls.Options
    if not (inspect.isclass(options) and issubclass(options, ApproximatorOptions)):
        raise PluginError(f"{what}: {name!r}.Options does not subclass ApproximatorOptions")
    if options.model_config.get("extra") != "forbid":
        raise PluginError(f"{what}: {name!r}.Options must reject unknown fields (extra='forbid')")
    problem = fit_signature_problem(cls)
    if problem:
        raise PluginError(f"{what}: {problem}")
    return cls


class _Builder:
    """Registers plugins one at a time, so that a failing one is isolated."""

    def __init__(self, warn: bool) -> None:
        self.pm = pluggy.PluginManager(hookspecs.PROJECT_NAME)
        self.pm.add_hookspecs(hookspecs)
        self.registry = Registry(plugin_manager=self.pm)
        self.warn = warn
        self.failed: set[str] = set()
        # The provider of each registered plugin, by its pluggy name.
        self.providers: dict[str, Provider] = {}
        # Filled while a hook implementation runs (see _call).
        self.calling: Provider | None = None
        self.pending: list[tuple[str, str, Any, Provider]] = []

    def fail(self, provider: Provider, exc: BaseException | str) -> None:
        error = exc if isinstance(exc, str) else f"{type(exc).__name__}: {exc}"
        failure = PluginFailure(provider=provider, error=error)
        self.registry.failures.append(failure)
        if self.warn:
            print(f"lsbench: warning: {failure.to_error()}; skipped", file=sys.stderr)

    def add(self, plugin: object, provider: Provider) -> None:
        key = provider.path or provider.plugin
        if self.pm.has_plugin(key):
            key = f"{key} ({provider.distribution})"
        try:
            self.pm.register(plugin, name=key)
            self.pm.check_pending()
        except (ValueError, pluggy.PluginValidationError) as exc:
            if self.pm.is_registered(plugin):
                self.pm.unregister(plugin)
            self.fail(provider, exc)
            return
        self.providers[key] = provider

    def _call(self, hook: str, register: Callable[..., None]) -> None:
        """Call each implementation of ``hook`` on its own, in pluggy's order.

        One call per implementation (pluggy's public ``get_hookimpls``), not one
        ``pm.hook`` call for all: lsbench knows which plugin is registering, and a
        plugin that raises is skipped as a whole (its registrations in every hook are
        dropped) while the others run on. A registration hook has nothing to wrap, so
        a wrapper implementation is a failure of its plugin.
        """
        caller = getattr(self.pm.hook, hook)
        # pluggy calls the last registered (and tryfirst) implementations first.
        for impl in reversed(caller.get_hookimpls()):
            key = impl.plugin_name
            provider = self.providers.get(key, Provider(plugin=key))
            if key in self.failed:
                continue
            if impl.hookwrapper or impl.wrapper:
                self._drop(key, provider, f"{hook} is a registration hook: it cannot be a "
                                          "wrapper")
                continue
            self.calling, mark = provider, len(self.pending)
            interrupts = interrupt_mark()
            try:
                # As pluggy does: pass only the arguments the implementation declares.
                impl.function(*({"register": register}[name] for name in impl.argnames))
            except _PLUGIN_RAISES as exc:
                _reraise_user_interrupt(exc, interrupts)
                del self.pending[mark:]
                self._drop(key, provider, exc)
            finally:
                self.calling = None

    def _drop(self, key: str, provider: Provider, exc: BaseException | str) -> None:
        self.failed.add(key)
        self.fail(provider, exc)

    def _register(self, kind: str) -> Any:
        def register(obj: Any, name: str | None = None) -> None:
            provider = self.calling
            if provider is None:
                raise PluginError(f"register for {kind} was called outside a hook call")
            if kind == "approximator":
                obj = _validate(obj, provider)
                name = obj.name
            else:
                name = _component_name(kind, obj, name, provider)
                _validate_component(kind, obj, name, provider)
            self.pending.append((kind, str(name), obj, provider))

        return register

    def collect(self) -> Registry:
        """The approximators now; the components when the registry first needs them."""
        self._call("register_approximators", self._register("approximator"))
        registry = self.registry
        for _kind, name, obj, provider in self.pending:
            _add(registry.registrations, registry.conflicts, name,
                 Registration(cls=obj, provider=provider))
        self.pending = []
        registry._collect_components = self.collect_components
        return registry

    def collect_components(self) -> tuple[dict[str, dict[str, Component]],
                                          dict[str, dict[str, list[Component]]]]:
        for kind, hook in COMPONENT_KINDS.items():
            self._call(hook, self._register(kind))
        unique: dict[str, dict[str, Component]] = {kind: {} for kind in COMPONENT_KINDS}
        conflicts: dict[str, dict[str, list[Component]]] = {kind: {} for kind in COMPONENT_KINDS}
        for kind, name, obj, provider in self.pending:
            _add(unique[kind], conflicts[kind], name,
                 Component(kind=kind, name=name, obj=obj, provider=provider))
        self.pending = []
        return unique, conflicts


def _add(unique: dict[str, Any], conflicts: dict[str, list[Any]], name: str, entry: Any) -> None:
    if name in conflicts:
        conflicts[name].append(entry)
    elif name in unique:
        conflicts[name] = [unique.pop(name), entry]
    else:
        unique[name] = entry


def _component_name(kind: str, obj: Any, name: str | None, provider: Provider) -> str:
    name = name if name is not None else getattr(obj, "name", None)
    if not (isinstance(name, str) and _NAME_PATTERN.fullmatch(name)):
        raise PluginError(f"{provider.describe()} registered a {kind} named {name!r}: names "
                          "are lower-case letters, digits, '.', '_' and '-'")
    return name


def _validate_component(kind: str, obj: Any, name: str, provider: Provider) -> None:
    """Check a task, split or scenario against its contract when it is registered, so that
    a bad one is one line naming its plugin instead of an error far from it."""
    problem = {"task": _task_problem, "split": _split_problem,
               "scenario": _scenario_problem}[kind](obj)
    if problem:
        raise PluginError(f"{provider.describe()} registered the {kind} {name!r}: {problem}")


def _task_problem(cls: Any) -> str:
    from lsbench.components import TaskOptions

    if not inspect.isclass(cls):
        return f"a task is a class, got {type(cls).__name__}"
    names = ("name", "version", "Options", "metrics", "run")
    found: dict[str, Any] = {a: getattr(cls, a) for a in names if hasattr(cls, a)}
    missing = [a for a in names if a not in found]
    if missing:
        return f"it has no attribute {missing[0]!r}"
    if not isinstance(found["version"], str):
        return f"version is {found['version']!r}, not a string"
    if not (inspect.isclass(found["Options"]) and issubclass(found["Options"], TaskOptions)):
        return "Options does not subclass lsbench.components.TaskOptions"
    metrics = found["metrics"]
    if not (isinstance(metrics, tuple) and all(isinstance(m, MetricSpec) for m in metrics)):
        return "metrics is not a tuple of MetricSpec"
    if not callable(found["run"]):
        return "run is not callable"
    return ""


def _split_problem(info: Any) -> str:
    if not isinstance(info, SplitInfo):
        return f"a split is a SplitInfo, got {type(info).__name__}"
    if isinstance(info.size, bool) or not isinstance(info.size, int) or info.size <= 0:
        return f"size is {info.size!r}, not a positive integer"
    if info.n is not None and (isinstance(info.n, bool) or not isinstance(info.n, int)
                               or info.n < 3):
        return f"n is {info.n!r}, not None or an integer of at least 3"
    if not callable(info.build):
        return f"build is {info.build!r}, not callable"
    return ""


def _scenario_problem(scenario: Any) -> str:
    if not isinstance(scenario, Scenario):
        return f"a scenario is a Scenario, got {type(scenario).__name__}"
    if scenario.kind not in ("plant", "initial-condition"):
        return f"kind is {scenario.kind!r}, not 'plant' or 'initial-condition'"
    if not callable(scenario.build):
        return f"build is {scenario.build!r}, not callable"
    return ""


def _entry_point_provider(ep: metadata.EntryPoint) -> Provider:
    dist = ep.dist
    return Provider(
        plugin=ep.name,
        distribution=dist.name if dist is not None else None,
        distribution_version=dist.version if dist is not None else None,
    )


def _load_entry_points(builder: _Builder, selection: frozenset[str] | None,
                       raw: str | None) -> None:
    matched: set[str] = set()
    for ep in sorted(metadata.entry_points(group=hookspecs.PROJECT_NAME), key=lambda e: e.name):
        provider = _entry_point_provider(ep)
        names = {_normalize(ep.name)}
        if provider.distribution is not None:
            names.add(_normalize(provider.distribution))
        always = (provider.distribution, ep.name) in ALWAYS_LOADED
        if selection is not None and not always:
            if not names & selection:
                builder.registry.filtered[_normalize(ep.name)] = provider
                continue
            matched |= names & selection
        mark = interrupt_mark()
        try:
            module = ep.load()
        except _PLUGIN_RAISES as exc:
            _reraise_user_interrupt(exc, mark)
            builder.fail(provider, exc)
            continue
        builder.add(module, provider)
    unmatched = sorted((selection or frozenset()) - matched)
    if unmatched:
        raise InputError(
            f"{ENV_VAR} names {unmatched[0]!r}, but no installed entry point or distribution "
            f"has that name", argument=ENV_VAR, value=raw)


def _import_file(path: Path) -> ModuleType:
    digest = hashlib.sha1(str(path).encode()).hexdigest()[:10]
    stem = re.sub(r"\W", "_", path.stem)
    module_name = f"_lsbench_plugin_{stem}_{digest}"
    spec = importlib.util.spec_from_file_location(module_name, path)
    if spec is None or spec.loader is None:
        raise PluginError(f"{path} is not an importable Python file")
    module = importlib.util.module_from_spec(spec)
    # Registered before execution so that pydantic and dataclasses can resolve the
    # module's own annotations.
    sys.modules[module_name] = module
    try:
        spec.loader.exec_module(module)
    except BaseException:
        del sys.modules[module_name]
        raise
    return module


def _load_files(builder: _Builder, plugin_paths: Iterable[str | Path]) -> None:
    for raw in plugin_paths:
        try:
            path = Path(raw).expanduser().resolve()
            found = path.is_file()
        except (OSError, RuntimeError):  # a symlink loop, a name too long
            found = False
        if not found:
            raise InputError(
                f"--plugin {raw}: no such file", argument="--plugin", value=str(raw)
            )
        provider = Provider(plugin=path.name, path=str(path))
        mark = interrupt_mark()
        try:
            module = _import_file(path)
        except _PLUGIN_RAISES as exc:
            _reraise_user_interrupt(exc, mark)
            builder.fail(provider, exc)
            continue
        builder.add(module, provider)


def load_registry(
    *,
    plugin_paths: Iterable[str | Path] = (),
    plugins: Iterable[object] = (),
    entry_points: bool = True,
    environ: Mapping[str, str] | None = None,
    warn: bool = True,
) -> Registry:
    """Build a fresh registry (uncached; most callers want :func:`get_registry`).

    ``plugin_paths`` are local ``.py`` files; ``plugins`` are plugin objects (e.g.
    modules) registered as they are; ``entry_points=False`` skips installed
    distributions; ``environ`` replaces ``os.environ`` for ``LSBENCH_PLUGINS``;
    ``warn`` reports each failed plugin on stderr.

    Raises :class:`InputError` for a missing file or an ``LSBENCH_PLUGINS`` name that
    matches nothing; a name clash is recorded in ``conflicts``, not raised.
    """
    builder = _Builder(warn=warn)
    if entry_points:
        env = os.environ if environ is None else environ
        _load_entry_points(builder, selected_plugins(env), env.get(ENV_VAR))
    _load_files(builder, plugin_paths)
    for plugin in plugins:
        name = getattr(plugin, "__name__", None) or type(plugin).__name__
        builder.add(plugin, Provider(plugin=str(name)))
    return builder.collect()


_CACHE: dict[tuple[str | None, tuple[str, ...]], Registry] = {}


def get_registry(plugin_paths: Sequence[str | Path] = ()) -> Registry:
    """The registry for the current ``LSBENCH_PLUGINS`` and these local plugin files.

    Loaded on first use and cached per configuration, so plugins import (and warn)
    once per process. Its :attr:`Registry.config` rebuilds it elsewhere
    (:func:`registry_for`).
    """
    # realpath, unlike Path.resolve, never raises (a symlink loop stays as it is).
    paths = tuple(os.path.realpath(os.path.expanduser(p)) for p in plugin_paths)
    return registry_for((os.environ.get(ENV_VAR), paths))


def registry_for(config: tuple[str | None, tuple[str, ...]]) -> Registry:
    """The registry of ``config`` (an ``LSBENCH_PLUGINS`` value or ``None``, and local
    plugin files): how a worker process builds the registry its cells were expanded in,
    whatever its own environment says. Cached per configuration."""
    registry = _CACHE.get(config)
    if registry is None:
        selection, paths = config
        environ = {k: v for k, v in os.environ.items() if k != ENV_VAR}
        if selection is not None:
            environ[ENV_VAR] = selection
        registry = _CACHE[config] = load_registry(plugin_paths=paths, environ=environ)
        registry.config = config
    return registry


def clear_registry_cache() -> None:
    """Forget cached registries (after installing a plugin, or changing ``LSBENCH_PLUGINS``)."""
    _CACHE.clear()


def get_approximator(
    name: str,
    plugin_paths: Sequence[str | Path] = (),
    checkpoint: str | Path | None = None,
    **options: Any,
) -> Approximator:
    """An approximator by registry name: ``cls(**options)``, or ``cls.load(checkpoint)``.

    Raises :class:`InputError` for an unknown name, an invalid option or a missing
    checkpoint, and :class:`PluginError` when the plugin's ``load`` fails.
    """
    return get_registry(plugin_paths).create(name, checkpoint=checkpoint, **options)
