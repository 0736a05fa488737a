"""The terminal display of a campaign: rich bars on a terminal, one plain line per event otherwise."""
from __future__ import annotations

import sys

from rich.console import Console
from rich.progress import (BarColumn, MofNCompleteColumn, Progress as Bars, TextColumn, TimeElapsedColumn,
                           TimeRemainingColumn)

from .optimize.progress import Lines, Progress, Silent

__all__ = ["RichProgress", "campaign_progress"]


class RichProgress:
    """One labelled bar per phase (search, Pareto sweep, baselines, final certificates, re-checks,
    report), finished phases kept on screen, events printed above the bars. The display starts
    with the first phase: a campaign that has nothing to do shows none."""

    def __init__(self):
        self.console = Console(stderr=True)
        self.bars = Bars(TextColumn("[bold]{task.description:<18}"), BarColumn(), MofNCompleteColumn(),
                         TextColumn("{task.fields[unit]}"), TimeElapsedColumn(), TimeRemainingColumn(),
                         TextColumn("{task.fields[status]}"), console=self.console, transient=False)
        self.started = False
        self.task = None

    def _end(self) -> None:
        if self.task is not None:
            task = self.bars.tasks[self.task]
            if task.total is None:
                self.bars.update(self.task, total=max(task.completed, 1), completed=max(task.completed, 1))
            else:
                self.bars.update(self.task, completed=task.total)
        self.task = None

    def phase(self, name: str, total: int | None = None, unit: str = "evaluations") -> None:
        self._end()
        if not self.started:
            self.bars.start()
            self.started = True
        self.task = self.bars.add_task(name, total=total, unit=unit, status="")

    def advance(self, amount: int = 1) -> None:
        if self.task is not None:
            self.bars.advance(self.task, amount)

    def status(self, text: str) -> None:
        if self.task is not None:
            self.bars.update(self.task, status=text)

    def event(self, text: str) -> None:
        self.console.print(f"  {text}", highlight=False)

    def interrupted(self) -> None:
        if self.task is not None:
            task = self.bars.tasks[self.task]
            self.bars.update(self.task, description=f"{task.description} (interrupted)")
            self.console.print(f"  interrupted after {int(task.completed)} {task.fields.get('unit', '')}",
                               highlight=False)
        self.task = None

    def close(self) -> None:
        self._end()
        if self.started:
            self.bars.stop()


def campaign_progress(quiet: bool) -> Progress:
    """The display of a campaign run from the command line.

    Parameters
    ----------
    quiet : bool
        ``--quiet``: no display at all.

    Returns
    -------
    Progress
        Silent with ``quiet``; live bars when stderr is a terminal; else plain lines (logs,
        pipes, CI).
    """
    if quiet:
        return Silent()
    if sys.stderr.isatty():
        return RichProgress()
    return Lines(sys.stderr)

__all__ = ["RichProgress", "campaign_progress"]
