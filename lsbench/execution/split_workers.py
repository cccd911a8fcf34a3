"""A suite's data identity, with its plugins' splits built in a worker process.

:func:`~lsbench.execution.plan.expand` builds a suite's splits before any cell runs (so
that a broken split fails the run once, and the cells find the data in the on-disk
cache) and keys the cells by their identity (:func:`lsbench.data.splits.dataset_hash`).
A plugin's split builder is plugin code: it may ignore SIGALRM, retry inside ``except
BaseException``, print, fork daemons or allocate without bound, so a run builds it in
a worker process of :func:`~lsbench.execution.isolation.run_isolated`, under the cells'
time and memory limits, killed with everything it started when it runs past them.
The splits lsbench's own ``core`` plugin registers are built here, in this process: they
are lsbench's code, which returns to Python often enough for the SIGALRM time limit of
:func:`~lsbench.data.splits.build_splits` to stop it, and they need no process start-up.
"""

from __future__ import annotations

from collections.abc import Collection

from lsbench.approximator import data_identity
from lsbench.data.splits import build_splits, identities_hash
from lsbench.errors import InputError, PluginError, exception_text, safe_text
from lsbench.execution.isolation import Lost, run_isolated
from lsbench.execution.limits import describe_memory, refuse_starved
from lsbench.plugins import ALWAYS_LOADED, Registry, registry_for
from lsbench.suites import SuiteData

__all__ = ["plugin_splits", "suite_data_hash"]

# A job: the suite's data section (JSON), one of its split names, cache, registry config.
_Job = tuple[str, str, bool, tuple[str | None, tuple[str, ...]]]
# A worker's answer: ("ok", identity) or ("error", exception type, message).
_Answer = tuple[str, ...]
_OUTPUT_SHOWN = 300


def plugin_splits(spec: SuiteData, registry: Registry) -> set[str]:
    """The split names of ``spec`` whose registered split a plugin other than lsbench's
    ``core`` provides (names the registry does not know are left out: building them
    fails at once, in this process, with the known names)."""
    components = registry.components["split"]
    out = set()
    for name, split in spec.splits.items():
        component = components.get(split.split or name)
        if component is None:
            continue
        provider = component.provider
        if provider.path is not None or (provider.distribution,
                                          provider.plugin) not in ALWAYS_LOADED:
            out.add(name)
    return out


def _load(config: tuple[str | None, tuple[str, ...]]) -> None:
    """A split worker's start: its registry, components collected before the clock runs."""
    refuse_starved(registry_for(config))


def _build_one(job: _Job) -> _Answer:
    """Build one split in a worker; its identity, or the error as text (never raises: an
    exception would end the worker, and the parent would learn only that it died)."""
    spec_json, name, cache, config = job
    try:
        registry = registry_for(config)
        spec = SuiteData.model_validate_json(spec_json)
        built = build_splits(spec, splits=registry.splits(), cache=cache, names=(name,))
        return ("ok", data_identity(built[name]))
    except (Exception, SystemExit, KeyboardInterrupt) as exc:
        # SIGINT is ignored in a worker: a KeyboardInterrupt here is the plugin's own.
        text = str(exc) if isinstance(exc, InputError | PluginError) else exception_text(exc)
        return ("error", type(exc).__name__, text)


def _last_line(output: str) -> str:
    lines = [line for line in output.splitlines() if line.strip()]
    return safe_text(lines[-1], _OUTPUT_SHOWN, tail=True) if lines else ""


def _lost_error(registered: str, lost: Lost, timeout: float | None,
                memory: int | None) -> PluginError:
    if lost.cause == "timeout":
        message = (f"split {registered!r}: building it took longer than {timeout:g} s "
                   "(--cell-timeout; its worker process was killed)")
    else:
        message = f"split {registered!r}: {lost.reason.replace('this cell', 'the split')}"
        if memory is not None and lost.cause == "crash":
            message += (f" (its worker process may have run out of its memory limit, "
                        f"{describe_memory(memory)}, --cell-memory)")
    said = _last_line(lost.output)
    return PluginError(message + (f"; its last output: {said!r}" if said else ""))


def _answer_error(registered: str, answer: _Answer, memory: int | None) -> Exception:
    _, kind, text = answer
    if kind == "InputError":
        return InputError(text, argument="split", value=registered)
    if kind == "MemoryError" and memory is not None:
        text += (f" (past the memory limit of its worker process, {describe_memory(memory)},"
                 " --cell-memory)")
    if kind != "PluginError":
        text = f"split {registered!r}.build raised {text}"
    return PluginError(text)


def suite_data_hash(spec: SuiteData, registry: Registry, *, cache: bool = True,
                    timeout: float | None = None, memory: int | None = None,
                    isolated: Collection[str] = ()) -> str:
    """The ``dataset_hash`` of the cells of a suite whose data section is ``spec``,
    building every split: those named in ``isolated`` (see :func:`plugin_splits`) in one
    worker process, one after another, each within ``timeout`` seconds and the worker
    within ``memory`` bytes of address space (RLIMIT_AS); the others here, within
    ``timeout`` (SIGALRM). A split that fails, or runs past a limit, is a
    :class:`~lsbench.errors.PluginError` naming it; the worker's output is dropped but
    for its last line, in the error.
    """
    local = [name for name in spec.splits if name not in isolated]
    identities: dict[str, str] = {}
    if local:
        built = build_splits(spec, splits=registry.splits(), cache=cache, timeout=timeout,
                             names=local)
        identities.update((name, data_identity(built[name])) for name in local)
    jobs: list[_Job] = [(spec.model_dump_json(), name, cache, registry.config)
                        for name in sorted(isolated) if name in spec.splits]
    if not jobs:
        return identities_hash(identities)
    results = run_isolated(_build_one, [jobs], workers=1, timeout=timeout,
                           initializer=_load, initargs=(registry.config,), memory=memory)
    try:
        for job, answer in results:
            name = job[1]
            registered = spec.splits[name].split or name
            if isinstance(answer, Lost):
                raise _lost_error(registered, answer, timeout, memory)
            if answer[0] != "ok":
                raise _answer_error(registered, answer, memory)
            identities[name] = answer[1]
    finally:
        results.close()  # a split that failed: its worker is killed, the rest not built
    return identities_hash(identities)
