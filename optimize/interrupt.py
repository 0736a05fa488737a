"""Ctrl-C during a campaign: stop between generations, never inside a simulation.

A KeyboardInterrupt raised while CasADi's compiled code runs comes back as a ``SystemError``
(or, inside a solver, as nothing at all), so an evaluation would take the interrupt for a fault
of the machine and retry it: the campaign ran on and exited 0, or crashed. Instead the
coordinator only notes the signal, and the campaign raises KeyboardInterrupt itself at the next
safe point (``check``), after the generation in flight is stored. A second Ctrl-C interrupts at
once, as Python would.
"""
from __future__ import annotations

import signal
import threading
from contextlib import contextmanager
from typing import Iterator


class Interrupts:
    """The SIGINTs received while a campaign runs (none when it runs off the main thread)."""

    def __init__(self) -> None:
        self.count = 0

    def _note(self, signum, frame) -> None:  # noqa: ARG002 - the signal module's signature
        self.count += 1
        if self.count > 1:
            raise KeyboardInterrupt

    def check(self) -> None:
        """Raise KeyboardInterrupt if Ctrl-C was pressed since the campaign started."""
        if self.count:
            raise KeyboardInterrupt


@contextmanager
def deferred_interrupts() -> Iterator[Interrupts]:
    """Hold SIGINT until ``check`` (the previous handler is restored on exit). Off the main
    thread, where Python allows no handler, the signal is left alone and ``check`` never fires.

    Yields
    ------
    Interrupts
        The interrupts noted while the block runs.
    """
    interrupts = Interrupts()
    if threading.current_thread() is not threading.main_thread() or \
            signal.getsignal(signal.SIGINT) is not signal.default_int_handler:
        yield interrupts  # not ours to change (a thread, or an embedding program's own handler)
        return
    previous = signal.signal(signal.SIGINT, interrupts._note)
    try:
        yield interrupts
    finally:
        signal.signal(signal.SIGINT, previous)

__all__ = ["Interrupts", "deferred_interrupts"]
