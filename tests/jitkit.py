"""Test-only views of the compiled kernels that the library itself never needs.

Subprocess probes (the tests' and ``benchmarks/bench_jit_cache.py``'s) import it after
putting this folder on ``sys.path``.
"""

from __future__ import annotations


def cache_stats() -> dict[str, object]:
    """Where numba caches the solver's kernels, and the hits and misses of this process."""
    from lsbench import _compiled

    kernels = {"log_survival": _compiled._log_survival, "roots": _compiled._roots}
    return {
        name: {"path": kernel.stats.cache_path, "hits": sum(kernel.stats.cache_hits.values()),
               "misses": sum(kernel.stats.cache_misses.values())}
        for name, kernel in kernels.items()
    }
