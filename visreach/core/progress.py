"""Progress bars for long work, or nothing when output is not a terminal user's."""

from __future__ import annotations

from contextlib import contextmanager
from typing import Callable, Iterator

from rich.console import Console
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn, TimeRemainingColumn


class Reporter:
    def __init__(self, enabled: bool = True, console: Console | None = None):
        self.enabled = enabled
        self.console = console or Console(stderr=True)

    @contextmanager
    def task(self, description: str, total: float, unit: str, completed: float = 0) -> Iterator[Callable[[float], None]]:
        if not self.enabled:
            yield lambda n: None
            return
        columns = [TextColumn("{task.description}"), BarColumn(), MofNCompleteColumn() if unit != "s"
                   else TextColumn("{task.completed:.2f}/{task.total:g} s"), TextColumn(unit if unit != "s" else ""),
                   TimeElapsedColumn(), TimeRemainingColumn()]
        with Progress(*columns, console=self.console, transient=False) as bar:
            task = bar.add_task(description, total=total, completed=completed)
            yield lambda n: bar.advance(task, n)
