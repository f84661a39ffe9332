"""Progress bars for long work (rich): description, bar, count, rate and time left."""

from __future__ import annotations

import contextlib
import sys
from collections.abc import Iterator

from rich.progress import (
    BarColumn,
    MofNCompleteColumn,
    Progress,
    TextColumn,
    TimeElapsedColumn,
    TimeRemainingColumn,
)


class _Rate(TextColumn):
    """Completed units per second, with the unit's name."""

    def __init__(self, unit: str = "it"):
        super().__init__("")
        self.unit = unit

    def render(self, task):  # type: ignore[override]
        from rich.text import Text

        speed = task.finished_speed or task.speed
        return Text("" if speed is None else f"{speed:,.2f} {self.unit}/s", style="cyan")


@contextlib.contextmanager
def progress_bar(enabled: bool = True, unit: str = "it") -> Iterator[Progress]:
    """A rich progress bar on stderr; ``enabled=False`` gives a silent one with the same API."""
    bar = Progress(
        TextColumn("{task.description}"),
        BarColumn(),
        MofNCompleteColumn(),
        _Rate(unit),
        TimeElapsedColumn(),
        TextColumn("eta"),
        TimeRemainingColumn(),
        disable=not enabled,
        transient=False,
        redirect_stdout=False,
        redirect_stderr=False,
        expand=False,
    )
    bar.console.file = sys.stderr
    with bar:
        yield bar
