"""The safety checks of the files kept in the cache folder: the folder, the lock, the checked read.

The compile cache (``sim.compile``) and the bounds' disk store (``design.bounds_store``) keep their
files in one folder and trust nothing they did not write themselves:

- the folder must belong to the current user and not be writable by group or others (a missing
  one is created 0o700): ``checked_cache_dir``;
- every file is opened without following links and must be a regular file owned by the user, not
  writable by group or others: ``opened``, ``read_checked``, ``file_digest``;
- writers and readers of one entry serialise on a ``flock``: ``locked``;
- what the folder holds is counted by ``measured`` and removed, one entry under its lock at a
  time, by ``remove_entry`` (``gainbench cache info`` and ``gainbench cache clear``).

A file or folder that fails a check is a fault of the machine: ``EnvironmentFault``.
"""
from __future__ import annotations

import fcntl
import hashlib
import os
import re
import stat
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path

from .errors import EnvironmentFault

CHOOSE = "or choose another folder with --cache-dir or GAINBENCH_CACHE_DIR"
"""How every message about an unusable cache folder ends."""


def reason(exc: OSError) -> str:
    """An error's system message in lower case.

    Parameters
    ----------
    exc : OSError
        The error.

    Returns
    -------
    str
        Its message, e.g. ``permission denied``.
    """
    text = exc.strerror or str(exc)
    return text[:1].lower() + text[1:]


def checked_cache_dir(folder: Path) -> Path:
    """A cache folder, created 0o700 if missing, once it is known to be the current user's own
    and not writable by group or others (else anyone could plant a library in it).

    Parameters
    ----------
    folder : Path
        The folder.

    Returns
    -------
    Path
        ``folder``, checked.

    Raises
    ------
    EnvironmentFault
        When it cannot be created or used, or is unsafe.
    """
    try:
        folder.mkdir(mode=0o700, parents=True)
        os.chmod(folder, 0o700)  # mkdir's mode is masked by the umask
    except FileExistsError:
        pass
    except OSError as exc:
        raise EnvironmentFault(f"cannot create the compile cache {folder}: {reason(exc)}; fix it, {CHOOSE}") from exc
    try:
        st = os.stat(folder)
    except OSError as exc:
        raise EnvironmentFault(f"cannot use the compile cache {folder}: {reason(exc)}; fix it, {CHOOSE}") from exc
    if not stat.S_ISDIR(st.st_mode):
        raise EnvironmentFault(f"the compile cache {folder} is not a folder: remove it, {CHOOSE}")
    if st.st_uid != os.geteuid():
        raise EnvironmentFault(f"unsafe compile cache {folder}: owned by uid {st.st_uid}, not by you "
                               f"(uid {os.geteuid()}), so its libraries cannot be trusted: {CHOOSE[3:]}")
    if st.st_mode & 0o022:
        raise EnvironmentFault(f"unsafe compile cache {folder}: writable by group or others (mode "
                               f"{stat.S_IMODE(st.st_mode):04o}), so anyone could plant a library in it: "
                               f"fix it with `chmod go-w {folder}` and delete the files it holds (they are "
                               f"rebuilt), {CHOOSE}")
    return folder


@contextmanager
def locked(path: Path, exclusive: bool) -> Iterator[None]:
    """Hold a ``flock`` on ``path`` (created 0o600) for the ``with`` block.

    Where no lock file can be made (a read-only or full folder) none is needed: nobody can
    replace a file there. Without the lock nothing unsafe is read either: the checks still
    apply; only a concurrent computation could then be done twice.

    Parameters
    ----------
    path : Path
        The lock file.
    exclusive : bool
        An exclusive lock (a writer) or a shared one (a reader).

    Returns
    -------
    Iterator[None]
        A context manager holding the lock.
    """
    try:
        fd = os.open(path, os.O_RDONLY | os.O_CREAT | os.O_NOFOLLOW | os.O_NONBLOCK | os.O_CLOEXEC, 0o600)
    except OSError:
        fd = None
    try:
        if fd is not None:
            try:
                fcntl.flock(fd, fcntl.LOCK_EX if exclusive else fcntl.LOCK_SH)
            except OSError:  # a file system without locks (some network mounts)
                pass
        yield
    finally:
        if fd is not None:
            os.close(fd)


def file_digest(path: Path) -> str | None:
    """The SHA-256 of a checked file's bytes.

    Parameters
    ----------
    path : Path
        The file (see ``opened`` for the checks).

    Returns
    -------
    str or None
        The hex digest, None if the file does not exist.
    """
    with opened(path) as f:
        return None if f is None else hashlib.file_digest(f, "sha256").hexdigest()


def read_checked(path: Path, limit: int) -> bytes | None:
    """Up to ``limit`` bytes of a checked file.

    Parameters
    ----------
    path : Path
        The file (see ``opened`` for the checks).
    limit : int
        The most bytes read.

    Returns
    -------
    bytes or None
        Its first bytes, None if the file does not exist.
    """
    with opened(path) as f:
        return None if f is None else f.read(limit)


@contextmanager
def opened(path: Path) -> Iterator:
    """``path`` opened for reading once it is known to be a regular file of the current user
    that group and others cannot write. Never follows a symbolic link and never blocks (a FIFO
    planted under the name is refused, not waited on).

    Parameters
    ----------
    path : Path
        The file.

    Returns
    -------
    Iterator
        A context manager giving the binary file object, or None when the file does not exist.

    Raises
    ------
    EnvironmentFault
        For a link, a file that is not regular, another user's, or writable by others.
    """
    try:
        fd = os.open(path, os.O_RDONLY | os.O_NOFOLLOW | os.O_NONBLOCK | os.O_CLOEXEC)
    except FileNotFoundError:
        fd = None
    except OSError as exc:
        if os.path.islink(path):  # O_NOFOLLOW refused it
            raise _unsafe(path, "it is a symbolic link") from exc
        raise EnvironmentFault(f"cannot read the compile cache {path}: {reason(exc)}; fix it, {CHOOSE}") from exc
    if fd is None:
        yield None
        return
    try:
        _check_file(path, os.fstat(fd))
    except BaseException:
        os.close(fd)
        raise
    with os.fdopen(fd, "rb") as f:
        yield f


def _check_file(path: Path, st: os.stat_result) -> None:
    """Refuse what the cache never writes: not a regular file, another user's, writable by others."""
    if not stat.S_ISREG(st.st_mode):
        raise _unsafe(path, "it is not a regular file")
    if st.st_uid != os.geteuid():
        raise _unsafe(path, f"it is owned by uid {st.st_uid}, not by you (uid {os.geteuid()})")
    if st.st_mode & 0o022:
        raise _unsafe(path, f"it is writable by group or others (mode {stat.S_IMODE(st.st_mode):04o})")


def _unsafe(path: Path, why: str) -> EnvironmentFault:
    return EnvironmentFault(f"unsafe file in the compile cache {path}: {why}, so it cannot be trusted: "
                            f"delete it (it is rebuilt), {CHOOSE}")


@dataclass(frozen=True)
class FilesHeld:
    """How many files of one kind a cache folder holds, and their total size in bytes."""

    files: int
    bytes: int


def named(folder: Path, pattern: re.Pattern) -> list[Path]:
    """The entries of ``folder`` whose whole name matches ``pattern``, sorted (links are listed,
    never followed).

    Parameters
    ----------
    folder : Path
        The cache folder (checked by the caller).
    pattern : re.Pattern
        The names of one kind of file the cache writes.

    Returns
    -------
    list of Path
        The matching entries.
    """
    try:
        names = os.listdir(folder)
    except FileNotFoundError:
        return []
    except OSError as exc:
        raise EnvironmentFault(f"cannot list the compile cache {folder}: {reason(exc)}; fix it, {CHOOSE}") from exc
    return [folder / name for name in sorted(names) if pattern.fullmatch(name)]


def measured(paths: list[Path]) -> FilesHeld:
    """How many of ``paths`` exist and their total size (of the entries themselves: a link's own size).

    Parameters
    ----------
    paths : list of Path
        Files of the cache.

    Returns
    -------
    FilesHeld
        The count and the bytes.
    """
    count = size = 0
    for path in paths:
        try:
            st = os.lstat(path)
        except FileNotFoundError:
            continue
        count, size = count + 1, size + st.st_size
    return FilesHeld(count, size)


def remove_entry(lock: Path, paths: list[Path]) -> int:
    """Remove the files of one cache entry (in the order given: a record before its library)
    under an exclusive lock of ``lock``, so no reader of the entry sees half of it.

    Parameters
    ----------
    lock : Path
        The entry's lock file (kept: a process waiting on it keeps a valid lock).
    paths : list of Path
        Its files.

    Returns
    -------
    int
        How many files were removed.
    """
    removed = 0
    with locked(lock, exclusive=True):
        for path in paths:
            try:
                os.unlink(path)  # a link is removed itself, never what it points to
                removed += 1
            except FileNotFoundError:
                continue
            except OSError as exc:
                raise EnvironmentFault(f"cannot remove {path}: {reason(exc)}; fix it, {CHOOSE}") from exc
    return removed


__all__ = ["CHOOSE", "FilesHeld", "checked_cache_dir", "measured", "named", "remove_entry", "file_digest", "locked", "opened", "read_checked", "reason"]
