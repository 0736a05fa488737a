"""One coordinator per output folder: an exclusive ``fcntl.flock`` on a lock file inside it.

The lock is held for the whole campaign (search, checks, exports) and released by the kernel
when the process ends, however it ends, so a killed coordinator never leaves a stale lock. The
file keeps the holder's process id, host and start time, which a refused second coordinator
names. The file itself stays (deleting a lock file races with a process about to lock it).
flock is advisory and per host: two coordinators on different machines sharing the folder over
NFS are not excluded (the README says so).
"""
from __future__ import annotations

import errno
import fcntl
import json
import os
import shutil
import socket
import time
from pathlib import Path

from ..sim.errors import ConfigError, EnvironmentFault

LOCK_FILE = ".gainbench.lock"


class FolderBusy(EnvironmentFault):
    """Another coordinator holds the output folder (exit 1: wait for it, then --resume)."""


def _create(folder: Path) -> bool:
    """Make the output folder (and its parents); True when it did not exist. A path that is a
    file, lies under a file or cannot be created is bad input, named as such."""
    if folder.is_dir():
        return False
    if folder.exists():
        raise ConfigError("output folder", "a folder (this path is a file)", str(folder))
    try:
        folder.mkdir(parents=True)
    except FileExistsError:  # created meanwhile by someone else: fine if it is a folder
        if not folder.is_dir():
            raise ConfigError("output folder", "a folder (this path is a file)", str(folder)) from None
        return False
    except NotADirectoryError:
        raise ConfigError("output folder", "a path whose parents are folders (one of them is a file)",
                          str(folder)) from None
    except PermissionError:
        raise ConfigError("output folder", "a folder that can be created here (permission denied)",
                          str(folder)) from None
    except OSError as exc:
        raise EnvironmentFault(f"cannot create the output folder {folder}: {exc.strerror or exc}") from None
    return True


class FolderLock:
    """``with FolderLock(folder):`` runs one coordinator in ``folder`` at a time (created if needed)."""

    def __init__(self, folder: str | Path):
        self.folder = Path(folder)
        self.path = self.folder / LOCK_FILE
        self.created = False
        self._fd: int | None = None

    def acquire(self) -> "FolderLock":
        self.created = _create(self.folder)
        try:
            fd = os.open(self.path, os.O_RDWR | os.O_CREAT, 0o644)
        except PermissionError:
            raise ConfigError("output folder", "a folder this user can write (permission denied)",
                              str(self.folder)) from None
        except OSError as exc:
            raise EnvironmentFault(f"cannot write the lock file {self.path}: {exc.strerror or exc}") from None
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError as exc:
            holder = _read_holder(fd)
            os.close(fd)
            if exc.errno in (errno.EWOULDBLOCK, errno.EAGAIN, errno.EACCES):
                raise FolderBusy(f"{self.folder} is in use by another gainbench campaign ({holder}); wait for it to "
                                 "finish or stop it, then continue with --resume") from None
            raise EnvironmentFault(f"cannot lock {self.path}: {exc.strerror or exc}") from None
        holder = {"pid": os.getpid(), "host": socket.gethostname(), "since": time.strftime("%Y-%m-%d %H:%M:%S")}
        os.ftruncate(fd, 0)
        os.pwrite(fd, json.dumps(holder).encode(), 0)
        self._fd = fd
        return self

    def release(self) -> None:
        if self._fd is not None:
            fcntl.flock(self._fd, fcntl.LOCK_UN)
            os.close(self._fd)
            self._fd = None

    def discard(self) -> None:
        """Release, and remove the folder again if this lock created it and nothing else was
        written into it (a campaign that could not start leaves nothing behind)."""
        self.release()
        if self.created and self.folder.is_dir() and [p.name for p in self.folder.iterdir()] == [LOCK_FILE]:
            shutil.rmtree(self.folder, ignore_errors=True)

    def __enter__(self) -> "FolderLock":
        return self.acquire()

    def __exit__(self, *exc) -> None:
        self.release()


def _read_holder(fd: int) -> str:
    try:
        info = json.loads(os.pread(fd, 4096, 0).decode() or "{}")
        return f"process {info['pid']} on {info['host']}, since {info['since']}"
    except (ValueError, KeyError, OSError, UnicodeDecodeError):
        return "a process whose details the lock file does not show"

__all__ = ["LOCK_FILE", "FolderBusy", "FolderLock"]
