"""How a campaign tells the world what it is doing: labelled phases, counts, one line per event.

The campaign runner only talks to a ``Progress``; the command line renders it (live bars on a
terminal, plain lines otherwise), a Python caller may pass its own or ``Silent()``. The clock is
used for display only (how often a log line is written, the ETA it shows), never for a result.
"""
from __future__ import annotations

import math
import sys
import threading
import time
from typing import Protocol, TextIO

__all__ = ["HEARTBEAT_S", "Progress", "Silent", "Lines", "eta_text"]

HEARTBEAT_S = 10.0
"""In log mode, the longest a running phase stays silent (s): a line with the work done, the
best so far and an ETA is written at least this often."""


class Progress(Protocol):
    """The events a campaign reports."""

    def phase(self, name: str, total: int | None = None, unit: str = "evaluations") -> None:
        """A new phase starts (``total`` units of work, when known); the previous one is over."""

    def advance(self, amount: int = 1) -> None:
        """Some units of the current phase are done."""

    def status(self, text: str) -> None:
        """The current state in a few words (e.g. the best objective so far), shown with the count."""

    def event(self, text: str) -> None:
        """Something worth one line happened (a run finished, a design was certified)."""

    def interrupted(self) -> None:
        """The campaign stops on Ctrl-C: the current phase ends unfinished."""

    def close(self) -> None:
        """The campaign is over (or interrupted): end the display."""


class Silent:
    """Reports nothing."""

    def phase(self, name: str, total: int | None = None, unit: str = "evaluations") -> None:
        pass

    def advance(self, amount: int = 1) -> None:
        pass

    def status(self, text: str) -> None:
        pass

    def event(self, text: str) -> None:
        pass

    def interrupted(self) -> None:
        pass

    def close(self) -> None:
        pass


def eta_text(done: int, total: int | None, elapsed: float) -> str:
    """The time left at the current pace, in words ("" when it cannot be estimated).

    Parameters
    ----------
    done : int
        Units done so far in the phase.
    total : int or None
        The phase's units, when known.
    elapsed : float
        Seconds since the phase started.

    Returns
    -------
    str
        e.g. "ETA 2 min 10 s".
    """
    if not total or done <= 0 or done >= total or not math.isfinite(elapsed) or elapsed <= 0:
        return ""
    left = round(elapsed * (total - done) / done)
    return f"ETA {left // 60} min {left % 60} s" if left >= 60 else f"ETA {left} s"


class Lines:
    """One line per phase and per event, never a redrawn bar: for logs, pipes and CI. While a
    phase runs, a line with its count, the last status and an ETA is written whenever nothing
    was written for ``heartbeat`` seconds (a background timer, so a phase without events, such as
    the model bounds at start-up, still shows it is alive)."""

    def __init__(self, stream: TextIO | None = None, heartbeat: float = HEARTBEAT_S):
        self.stream = stream or sys.stderr
        self.heartbeat = heartbeat
        self._name: str | None = None
        self._done = 0
        self._total: int | None = None
        self._unit = ""
        self._status = ""
        self._started = self._written = time.perf_counter()
        self._lock = threading.RLock()
        self._stop = threading.Event()
        self._timer: threading.Thread | None = None

    def _print(self, text: str) -> None:
        with self._lock:
            self._written = time.perf_counter()
            try:
                print(text, file=self.stream, flush=True)
            except (BrokenPipeError, ValueError):  # a closed stream must not stop the campaign
                pass

    def _beat(self) -> None:
        while not self._stop.wait(min(1.0, self.heartbeat)):
            with self._lock:
                if self._name is not None and time.perf_counter() - self._written >= self.heartbeat:
                    self._print(self._line())

    def _line(self) -> str:
        elapsed = time.perf_counter() - self._started
        count = (f"{self._done}/{self._total} {self._unit}" if self._total else
                 f"{self._done} {self._unit}" if self._done else "running")
        parts = [count, self._status, eta_text(self._done, self._total, elapsed), f"{elapsed:.0f} s"]
        return f"[{self._name}] " + ", ".join(p for p in parts if p)

    def _end(self, word: str = "done") -> None:
        if self._name is not None:
            count = f"{self._done} {self._unit}, " if self._done else ""
            self._print(f"[{self._name}] {word}: {count}{time.perf_counter() - self._started:.1f} s")
        self._name = None

    def phase(self, name: str, total: int | None = None, unit: str = "evaluations") -> None:
        with self._lock:
            self._end()
            self._name, self._done, self._total, self._unit, self._status = name, 0, total, unit, ""
            self._started = time.perf_counter()
            self._print(f"[{name}] started" + (f": {total} {unit}" if total else ""))
        if self._timer is None and self.heartbeat > 0:
            self._timer = threading.Thread(target=self._beat, name="gainbench-progress", daemon=True)
            self._timer.start()

    def advance(self, amount: int = 1) -> None:
        with self._lock:
            self._done += amount

    def status(self, text: str) -> None:
        with self._lock:
            self._status = text

    def event(self, text: str) -> None:
        self._print(f"[{self._name or 'campaign'}] {text}")

    def interrupted(self) -> None:
        with self._lock:
            if self._name is not None:
                self._print(f"[{self._name}] interrupted after {self._done} {self._unit} "
                            f"({time.perf_counter() - self._started:.1f} s)")
            self._name = None

    def close(self) -> None:
        self._stop.set()
        if self._timer is not None:
            self._timer.join(timeout=2.0)
            self._timer = None
        with self._lock:
            self._end()
