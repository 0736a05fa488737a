"""Reading an input file (a design, a campaign, a URDF) without ever blocking or reading without
end: only a regular file is read, opened without blocking, at most a given number of bytes."""
from __future__ import annotations

import os
import stat
from pathlib import Path

from .errors import ConfigError


class UnreadableFile(Exception):
    """Why an input file cannot be read: the message is what was found (for ConfigError's "got");
    ``special`` when it exists but is no regular file."""

    def __init__(self, found: str, special: bool = False) -> None:
        super().__init__(found)
        self.special = special


def read_regular_file(path: str | Path, limit: int) -> bytes:
    """At most ``limit + 1`` bytes of the regular file ``path`` (one more than ``limit`` says it is
    larger). The open does not block and the file is checked before reading: a FIFO would block
    the open (or the read) for ever, and a device (/dev/zero, /dev/urandom) or a directory is no
    input file. Raises UnreadableFile.

    Parameters
    ----------
    path : str or pathlib.Path
        The file to read.
    limit : int
        The most bytes the caller accepts.

    Returns
    -------
    bytes
        The file's first ``limit + 1`` bytes at most.
    """
    try:
        fd = os.open(path, os.O_RDONLY | os.O_NONBLOCK | getattr(os, "O_CLOEXEC", 0))
    except ValueError:  # a NUL byte in the path
        raise UnreadableFile("a path with a NUL byte") from None
    except OSError as exc:
        raise UnreadableFile(exc.strerror or str(exc)) from None
    try:
        mode = os.fstat(fd).st_mode
        if not stat.S_ISREG(mode):
            raise UnreadableFile(_kind(mode), special=True)
        with os.fdopen(fd, "rb") as stream:
            fd = -1  # the stream closes it
            return stream.read(limit + 1)
    except OSError as exc:
        raise UnreadableFile(exc.strerror or str(exc)) from None
    finally:
        if fd >= 0:
            os.close(fd)


def read_robot_file(path: str | Path, key: str, kind: str, limit: int) -> bytes:
    """A robot file's bytes (``kind``: "URDF", "MJCF") for the design key ``key``, or a ConfigError
    naming the key and what was expected: a regular, readable file of at most ``limit`` bytes.

    Parameters
    ----------
    path : str or Path
        The file.
    key : str
        The design key that named it (``robot.urdf``, ``robot.mjcf``).
    kind : str
        The format, for the message.
    limit : int
        The most bytes accepted.

    Returns
    -------
    bytes
        Its contents.
    """
    try:
        raw = read_regular_file(path, limit)
    except UnreadableFile as exc:
        raise ConfigError(key, f"a regular {kind} file" if exc.special else f"a readable {kind} file",
                          f"{path}: {exc}") from None
    if len(raw) > limit:
        raise ConfigError(key, f"a{'n' if kind[0] in 'AEFHILMNORSX' else ''} {kind} file of at most "
                          f"{limit // 2**20} MiB", str(path))
    return raw


def _kind(mode: int) -> str:
    """What a file that is not regular is, as a message's "got"."""
    if stat.S_ISDIR(mode):
        return "Is a directory"  # as the system says it
    if stat.S_ISFIFO(mode):
        return "a FIFO (named pipe), not a regular file"
    if stat.S_ISCHR(mode) or stat.S_ISBLK(mode):
        return "a device, not a regular file"
    return "not a regular file"

__all__ = ["UnreadableFile", "read_regular_file", "read_robot_file"]
