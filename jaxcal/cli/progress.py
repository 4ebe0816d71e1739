"""Progress bars (rich) for the long steps of a run: the procedure's steps, training, refinement,
an experiment's runs. Host-side only; the numerics never see them.

``with progress_bars() as bars:`` gives ``bars(step, done, total)``, the callback the procedure
takes (``progress=``), and ``bars.task(name)``, a context for one step without a count (a
jitted training or fit: shown as running, then done with its time). On a terminal the bars
redraw in place; elsewhere (a log file, CI) rich prints each finished step once.
"""

from __future__ import annotations

import contextlib
import sys

from rich.console import Console
from rich.progress import (
    BarColumn,
    MofNCompleteColumn,
    Progress,
    SpinnerColumn,
    TextColumn,
    TimeElapsedColumn,
)


class Bars:
    """The callback ``bars(step, done, total)`` and ``bars.task(name)`` of one display."""

    def __init__(self, progress: Progress | None):
        self._progress = progress
        self._tasks: dict[str, int] = {}
        self.last: dict[str, tuple[int, int]] = {}  # step -> (done, total), e.g. for Ctrl-C

    def __call__(self, step: str, done: int, total: int | None) -> None:
        """``done`` of ``total`` (``None``: not known yet, e.g. a fit's iterations)."""
        self.last[step] = (int(done), None if total is None else int(total))
        if self._progress is None:
            return
        if step not in self._tasks:
            self._tasks[step] = self._progress.add_task(step, total=total)
        self._progress.update(self._tasks[step], completed=done, total=total)

    def prefixed(self, prefix: str):
        """The callback for one phase of a run: its steps named ``PREFIX: STEP``."""
        return lambda step, done, total: self(f"{prefix}: {step}", done, total)

    @contextlib.contextmanager
    def task(self, name: str):
        """One step without a count: running while the block runs, then complete."""
        if self._progress is None:
            yield
            return
        tid = self._progress.add_task(name, total=None)
        try:
            yield
        finally:
            self._progress.update(tid, total=1, completed=1)


@contextlib.contextmanager
def progress_bars(enabled: bool = True, console: Console | None = None):
    """A progress display on stderr (``enabled=False``: the same callbacks, nothing shown)."""
    if not enabled:
        yield Bars(None)
        return
    columns = (
        SpinnerColumn(finished_text="done"),
        TextColumn("{task.description:<28}"),
        BarColumn(),
        MofNCompleteColumn(),
        TimeElapsedColumn(),
    )
    with Progress(*columns, console=console or Console(file=sys.stderr)) as progress:
        yield Bars(progress)
