"""Error types shared by every package: each carries where the bad value came from."""
from __future__ import annotations

from typing import Any

_MISSING = object()
SHOWN = 200  # characters of a bad value quoted in a message: a pasted array must not flood the terminal


def shorten(text: str, limit: int = SHOWN) -> str:
    """``text`` cut to at most ``limit`` characters, marked with an ellipsis when cut.

    Parameters
    ----------
    text : str
        The text to show.
    limit : int
        The most characters returned.

    Returns
    -------
    str
        ``text``, or its first ``limit - 3`` characters and ``...``.
    """
    return text if len(text) <= limit else text[: limit - 3] + "..."


def one_line(text: str) -> str:
    """``text`` with every character that does not print (a newline, a carriage return, a tab, an
    escape, a line separator, a bidirectional override...) written as its Python escape, so text
    taken from a file can never start a second line of a message nor redraw the terminal.

    Parameters
    ----------
    text : str
        The text to show.

    Returns
    -------
    str
        ``text`` with each such character as ``repr`` writes it (``\\n``, ``\\x1b``, ``\\u2028``);
        printable characters, the space included, are kept.
    """
    if text.isprintable():
        return text
    return "".join(c if c.isprintable() else repr(c)[1:-1] for c in text)


class GainbenchError(Exception):
    """Base of every error the workbench raises on purpose (the CLI maps these to exit 2)."""

    exit_code = 2


class ConfigError(GainbenchError, ValueError):
    """A value in a spec or file is missing or not what was expected.

    ``key`` is a dotted path such as ``scenario.dt`` or ``robot.links[1].mass`` (list entries are
    numbered from 1, as links and joints are). The value shown is shortened to ``SHOWN`` characters.
    The message is one line whatever the key, the expectation or the file name hold: names quoted
    from a file (a URDF joint's, a file's own) may carry a newline, which is escaped (``one_line``).
    """

    def __init__(self, key: str, expected: str, got: Any = _MISSING, file: str | None = None):
        self.key = key
        self.expected = expected
        self.got = got
        self.file = file
        super().__init__(self._text())

    def _text(self) -> str:
        where = f"{self.file}: " if self.file else ""
        found = "" if self.got is _MISSING else f", got {shorten(repr(self.got))}"
        return one_line(f"{where}{self.key}: expected {self.expected}{found}")

    def in_file(self, file: str) -> "ConfigError":
        """The same error, naming the file it came from."""
        return ConfigError(self.key, self.expected, self.got, file=str(file))

    def moved(self, old: str, new: str) -> "ConfigError":
        """The same error with the key prefix ``old`` replaced by ``new`` (a table read in another
        place, e.g. a [[check]]'s scenario keys reported under ``check[2]``)."""
        if self.key == old or self.key.startswith((old + ".", old + "[")):
            return ConfigError(new + self.key[len(old):], self.expected, self.got, self.file)
        return self


class EnvironmentFault(GainbenchError, RuntimeError):
    """The machine, not the input, stopped the work: the compile cache cannot be written or
    loaded, a worker died twice, a disk or permission error. Never stored as a result: a campaign
    stops at once (exit 1) and ``--resume`` continues once the cause is fixed."""

    exit_code = 1


class CompileError(EnvironmentFault):
    """The generated C code could not be compiled or loaded (or no compiler was found where one
    is required): a fault of the machine's toolchain, not of the input, so exit 1 and never a
    result."""

__all__ = ["shorten", "one_line", "GainbenchError", "ConfigError", "EnvironmentFault", "CompileError"]
