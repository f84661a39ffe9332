"""Progress bars for long work (rich): description, bar, count, rate and time left.

On a terminal the bar redraws in place. Written to a file (a background job's log), rich
draws nothing until the work ends, so the bar then also writes one plain line per update,
at most every :data:`LOG_EVERY_S` seconds and always at the end of a task: a log shows
how far a long run is and when it will finish.
"""

from __future__ import annotations

import contextlib
import datetime
import sys
import time
from collections.abc import Iterator

from rich.progress import (
    BarColumn,
    MofNCompleteColumn,
    Progress,
    TextColumn,
    TimeElapsedColumn,
    TimeRemainingColumn,
)
from rich.text import Text


class _Rate(TextColumn):
    """Completed units per second, with the unit's name."""

    def __init__(self, unit: str = "it"):
        super().__init__("")
        self.unit = unit

    def render(self, task):  # type: ignore[override]
        speed = task.finished_speed or task.speed
        unit = task.fields.get("unit", self.unit)
        return Text("" if speed is None else f"{speed:,.2f} {unit}/s", style="cyan")


LOG_EVERY_S = 30.0


class _LoggingProgress(Progress):
    """A rich ``Progress`` that also writes plain lines when its console is not a terminal."""

    def __init__(self, *columns, unit: str = "it", **kwargs):
        super().__init__(*columns, **kwargs)
        self.unit = unit
        self._last_line: dict[int, float] = {}
        self._first: dict[int, tuple[float, float]] = {}

    def update(self, task_id, **kwargs) -> None:  # type: ignore[override]
        super().update(task_id, **kwargs)
        self._log(task_id)

    def advance(self, task_id, advance: float = 1) -> None:
        super().advance(task_id, advance)
        self._log(task_id)

    def _log(self, task_id) -> None:
        if self.disable or self.console.is_terminal:
            return
        task = self._tasks[task_id]
        now = time.monotonic()
        # the rate over the whole task so far: rich's own estimate keeps only the last
        # 30 s of updates, and a learner that reports every few minutes has none
        start_time, start_done = self._first.setdefault(task_id, (now, task.completed))
        if not task.finished and now - self._last_line.get(task_id, -LOG_EVERY_S) < LOG_EVERY_S:
            return
        self._last_line[task_id] = now
        unit = task.fields.get("unit", self.unit)  # a task's own unit (add_task(unit=...))
        done = f"{task.completed:,.6g}" + ("" if task.total is None else f"/{task.total:,.6g}")
        speed = (task.completed - start_done) / (now - start_time) if now > start_time else 0.0
        rate = f", {speed:,.3g} {unit}/s" if speed > 0 else ""
        eta = ""
        if speed > 0 and task.total is not None and not task.finished:
            left = (task.total - task.completed) / speed
            eta = f", eta {datetime.timedelta(seconds=round(left))}"
        elapsed = datetime.timedelta(seconds=round(task.elapsed or 0.0))
        self.console.print(f"{task.description}: {done} {unit}{rate}, elapsed {elapsed}"
                           f"{eta}", markup=False, highlight=False, soft_wrap=True)  # fmt: skip


@contextlib.contextmanager
def progress_bar(enabled: bool = True, unit: str = "it") -> Iterator[Progress]:
    """A rich progress bar on stderr; ``enabled=False`` gives a silent one with the same API.
    ``unit`` names what is counted; a task added with ``unit=...`` counts its own."""
    bar = _LoggingProgress(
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
        unit=unit,
    )
    bar.console.file = sys.stderr
    with bar:
        yield bar
