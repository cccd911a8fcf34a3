"""Ratios between benchmarks of one run, printed after pytest-benchmark's own tables."""

from __future__ import annotations

from typing import Any


def _medians(config: Any) -> dict[tuple[str, Any], float]:
    session = getattr(config, "_benchmarksession", None)
    out: dict[tuple[str, Any], float] = {}
    for bench in getattr(session, "benchmarks", []) or []:
        info = bench.extra_info
        key = info.get("batch", info.get("roots"))
        out[(info.get("role", bench.name), key)] = bench.stats.median
    return out


def pytest_terminal_summary(terminalreporter: Any, exitstatus: int, config: Any) -> None:
    medians = _medians(config)
    if not any(role == "lotka_sharpe" for role, _ in medians):
        return
    write = terminalreporter.write_line
    write("")
    write("lotka_sharpe against references measured in this run (medians):")
    per_root = {
        role: medians[(role, roots)] / roots
        for (role, roots) in medians
        if role in ("textbook", "plugin")
    }
    for (role, batch), seconds in sorted(medians.items(), key=lambda kv: str(kv[0])):
        if role != "lotka_sharpe":
            continue
        line = f"  batch {batch:>6}: {1e6 * seconds / batch:8.2f} µs per pair"
        exp = medians.get(("exp", batch))
        if exp:
            line += f" = {seconds / exp:5.2f} exp passes"
        for name, root_seconds in sorted(per_root.items()):
            line += f"; {root_seconds * batch / seconds:7.1f}x {name} bisection"
        write(line)
    for name, root_seconds in sorted(per_root.items()):
        write(f"  {name} bisection: {1e3 * root_seconds:.3f} ms per root")
