"""How a campaign tells the world what it is doing: labelled phases, counts, one line per event.

The campaign runner only talks to a ``Progress``; the command line renders it (live bars on a
terminal, plain lines otherwise), a Python caller may pass its own or ``Silent()``.
"""
from __future__ import annotations

import sys
import time
from typing import Protocol, TextIO


class Progress(Protocol):
    """The events a campaign reports."""

    def phase(self, name: str, total: int | None = None, unit: str = "evaluations") -> None:
        """A new phase starts (``total`` units of work, when known); the previous one is over."""

    def advance(self, amount: int = 1) -> None:
        """Some units of the current phase are done."""

    def event(self, text: str) -> None:
        """Something worth one line happened (a run finished, a design was certified)."""

    def close(self) -> None:
        """The campaign is over (or interrupted): end the display."""


class Silent:
    """Reports nothing."""

    def phase(self, name: str, total: int | None = None, unit: str = "evaluations") -> None:
        pass

    def advance(self, amount: int = 1) -> None:
        pass

    def event(self, text: str) -> None:
        pass

    def close(self) -> None:
        pass


class Lines:
    """One line per phase and per event, never a redrawn bar: for logs, pipes and CI."""

    def __init__(self, stream: TextIO | None = None):
        self.stream = stream or sys.stderr
        self._name: str | None = None
        self._done = 0
        self._unit = ""
        self._started = 0.0

    def _print(self, text: str) -> None:
        try:
            print(text, file=self.stream, flush=True)
        except (BrokenPipeError, ValueError):  # a closed stream must not stop the campaign
            pass

    def _end(self) -> None:
        if self._name is not None:
            count = f"{self._done} {self._unit}, " if self._done else ""
            self._print(f"[{self._name}] done: {count}{time.perf_counter() - self._started:.1f} s")
        self._name = None

    def phase(self, name: str, total: int | None = None, unit: str = "evaluations") -> None:
        self._end()
        self._name, self._done, self._unit = name, 0, unit
        self._started = time.perf_counter()
        self._print(f"[{name}] started" + (f": {total} {unit}" if total else ""))

    def advance(self, amount: int = 1) -> None:
        self._done += amount

    def event(self, text: str) -> None:
        self._print(f"[{self._name or 'campaign'}] {text}")

    def close(self) -> None:
        self._end()

__all__ = ["Progress", "Silent", "Lines"]
