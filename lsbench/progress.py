"""One progress bar on stderr for everything that takes a while.

``lsbench run`` and ``lsbench reproduce`` advance it once per cell, and the training loop
(:mod:`lsbench.learned.training`) once per epoch, with its losses as extra fields. Each
shows the step being taken, the bar, steps done out of the total and the time elapsed,
in that order, so that the three read alike. rich is imported when a bar is made, not
when this module is: a plain ``import lsbench`` loads no rich.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from rich.console import Console
    from rich.progress import Progress

__all__ = ["progress_bar", "stderr_console"]


def stderr_console() -> Console:
    """The console a bar draws on: stderr, with no syntax highlighting of the captions
    (a cell label's numbers are not coloured as if they were code)."""
    from rich.console import Console

    return Console(stderr=True, highlight=False)


def progress_bar(*, disable: bool = False, transient: bool = False,
                 fields: Sequence[str] = (), console: Console | None = None) -> Progress:
    """A progress bar: the task's description, the bar, ``done/total``, ``fields`` and
    the elapsed time.

    ``fields`` are rich ``TextColumn`` format strings over the task's own fields, shown
    between the count and the time, e.g. ``"loss {task.fields[loss]:.3e}"`` (the task
    then needs ``loss=`` when it is added). ``disable`` draws nothing (``--no-progress``,
    or a log where a line per step is written instead); ``transient`` clears the bar when
    it stops. ``console`` defaults to :func:`stderr_console`.
    """
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

    return Progress(TextColumn("{task.description}"), BarColumn(), MofNCompleteColumn(),
                    *(TextColumn(text) for text in fields), TimeElapsedColumn(),
                    console=console if console is not None else stderr_console(),
                    disable=disable, transient=transient)
