"""The model bounds of a robot, kept on disk beside the compiled simulators.

A 6-joint arm's bounds take a minute, and a campaign needs them in every worker and again for the
final certificates and the report, so each part of them (``BoundsPart``) is kept in the compile
cache folder as JSON (numbers and text only) under the SHA-256 of its inputs and of the code it
comes from (``code_digest``); the inputs include the work budget (``refine_cells``) and the
tolerance, so a bound computed with less work is never served for a request of more (a
different budget computes afresh), and a part read back says so (``from_cache`` on each of its
refinement records). The files are checked as the compile cache checks its own, by the
same functions (``sim.cache_files``): the user's own, not writable by others, no link.
"""
from __future__ import annotations

import contextlib
import hashlib
import json
import os
import re
import tempfile
from collections.abc import Callable
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path
from typing import TypeVar

from ..sim.cache_files import FilesHeld, checked_cache_dir, locked, measured, named, read_checked, remove_entry
from ..sim.compile import cache_dir
from ..sim.errors import EnvironmentFault

from .refine import RefinedBound

T = TypeVar("T")
STORE_FORMAT = 2
STORE_ENV = "GAINBENCH_BOUNDS_STORE"
"""Set to 0 to compute every bound afresh (the store is on by default)."""
STORE_MAX_BYTES = 1 << 20
SOURCES = ("design/affine.py", "design/affine_compiled.py", "design/cell_test_compiled.py", "design/interval.py",
           "design/refine.py", "design/model_bounds.py", "design/bounding_models.py", "design/bounds_store.py",
           "design/trajectory_bounds.py", "sim/chain.py", "sim/dynamics.py", "sim/robot.py", "sim/trajectory.py",
           "sim/urdf.py")
"""The code the stored bounds come from, relative to the package's root (``code_digest``)."""


@dataclass(frozen=True)
class BoundsPart:
    """Some of the model bounds: values, how each was obtained, and their refinement records."""

    values: dict
    methods: dict
    refinement: dict

    def to_json(self) -> dict:
        """The part as JSON data (numbers and text only).

        Returns
        -------
        dict
            ``values``, ``methods`` and ``refinement`` (each record as a list).
        """
        return {"values": self.values, "methods": self.methods,
                "refinement": {k: [r.bound, r.sampled, r.cells, r.converged, r.max_cells]
                               for k, r in self.refinement.items()}}

    @classmethod
    def from_json(cls, data: dict) -> "BoundsPart":
        """A part read back from ``to_json``'s data.

        Parameters
        ----------
        data : dict
            What ``to_json`` wrote.

        Returns
        -------
        BoundsPart
            The part, every refinement record marked ``from_cache``.
        """
        values = {str(k): float(v) for k, v in data["values"].items()}
        methods = {str(k): str(v) for k, v in data["methods"].items()}
        refinement = {str(k): RefinedBound(float(b), float(s), int(c), bool(ok), int(budget), from_cache=True)
                      for k, (b, s, c, ok, budget) in data["refinement"].items()}
        return cls(values, methods, refinement)


@lru_cache(maxsize=1)
def code_digest() -> str:
    """The SHA-256 of the code the bounds come from: a stored bound is never reused by other code.

    Returns
    -------
    str
        The hex digest of the files of ``SOURCES``.
    """
    root = Path(__file__).resolve().parents[1]
    digest = hashlib.sha256()
    for name in SOURCES:
        path = root / name
        digest.update(name.encode() + b"\0" + (path.read_bytes() if path.exists() else b"") + b"\0")
    return digest.hexdigest()


def stored(kind: str, key: tuple, compute: Callable[[], BoundsPart]) -> BoundsPart:
    """``compute()``, kept in the compile cache folder under the SHA-256 of its inputs and of the code.

    One process computes while the others wait on a lock, then read. A file that fails the
    checks is a fault of the machine (EnvironmentFault); a folder that cannot be written only
    means the bounds are computed again next time; a damaged file is computed again and replaced.

    Parameters
    ----------
    kind : str
        Which part (``inertia``, ``coriolis-paper``, ...).
    key : tuple
        Its inputs (their ``repr`` is hashed).
    compute : callable
        Computes the part.

    Returns
    -------
    BoundsPart
        The stored part, or the computed one.
    """
    return stored_record(kind, key, compute, BoundsPart.to_json, BoundsPart.from_json, code_digest())


def stored_record(kind: str, key: tuple, compute: Callable[[], T], encode: Callable[[T], dict],
                  decode: Callable[[dict], T], code: str) -> T:
    """``compute()``, kept as JSON in the compile cache folder under the SHA-256 of ``kind``,
    ``key`` and ``code`` (the digest of the code the record comes from), as ``stored`` keeps
    the model bounds: one process computes while the others wait on its lock; a damaged file is
    computed again and replaced; a folder that cannot be written only means it is computed again
    next time. Any record that is a deterministic function of its key may be kept this way.

    Parameters
    ----------
    kind : str
        Which record (part of the key).
    key : tuple
        Its inputs (their ``repr`` is hashed).
    compute : callable
        Computes the record.
    encode : callable
        The record as JSON data (numbers, text, lists, dicts).
    decode : callable
        The record from ``encode``'s data (marked as read from the store where it says so).
    code : str
        The digest of the code the record comes from (a record of other code is never served).

    Returns
    -------
    object
        The stored record, or the computed one.
    """
    if os.environ.get(STORE_ENV, "1") == "0":
        return compute()
    text = repr((kind, STORE_FORMAT, code, key))
    name = f"bounds-{hashlib.sha256(text.encode()).hexdigest()[:40]}"
    try:
        folder = checked_cache_dir(cache_dir())
    except EnvironmentFault:
        return compute()  # no usable folder: nothing to reuse, nothing unsafe read
    path = folder / f"{name}.json"
    with locked(folder / f"{name}.lock", exclusive=True):
        raw = read_checked(path, STORE_MAX_BYTES + 1)
        if raw is not None and len(raw) <= STORE_MAX_BYTES:
            try:
                data = json.loads(raw)
                if data.get("key") == text:
                    return decode(data["part"])
            except (ValueError, KeyError, TypeError, AttributeError, IndexError):
                pass  # a damaged file: computed again and replaced
        record = compute()
        tmp = None
        try:
            fd, tmp = tempfile.mkstemp(prefix=".tmp-", suffix=".json", dir=folder)
            with os.fdopen(fd, "w") as f:
                json.dump({"key": text, "part": encode(record)}, f)
            os.chmod(tmp, 0o444)
            os.replace(tmp, path)
            tmp = None
        except (OSError, ValueError):
            pass  # a read-only or full folder: the record is right, only not kept
        finally:
            if tmp is not None:
                with contextlib.suppress(OSError):
                    os.unlink(tmp)
        return record


STORED_NAME = re.compile(r"bounds-[0-9a-f]{40}\.json")
"""The names of the stored bounds' files."""


def stored_held(folder: Path) -> FilesHeld:
    """The stored bounds a cache folder holds and their bytes.

    Parameters
    ----------
    folder : Path
        The cache folder (checked by the caller).

    Returns
    -------
    FilesHeld
        How many files, and their bytes.
    """
    return measured(named(folder, STORED_NAME))


def clear_store(folder: Path) -> int:
    """Remove every stored bound of a cache folder, each under its exclusive lock.

    Parameters
    ----------
    folder : Path
        The cache folder (checked by the caller).

    Returns
    -------
    int
        How many were removed.
    """
    return sum(remove_entry(path.with_suffix(".lock"), [path]) for path in named(folder, STORED_NAME))


__all__ = ["BoundsPart", "SOURCES", "STORED_NAME", "STORE_ENV", "STORE_FORMAT", "STORE_MAX_BYTES", "clear_store", "code_digest",
           "stored", "stored_held", "stored_record"]
