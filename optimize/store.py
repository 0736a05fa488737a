"""The campaign store: one SQLite database (WAL mode) in the output folder, one writer.

It holds the campaign's config text and hash, package versions and seeds, the runs, every
evaluation (written a generation at a time, in one transaction, so a killed campaign leaves
whole generations only), the baselines, the certificates of the best designs and, in every
bounds mode a report shows, the certificates of the exported and baseline designs.

Reading a store never writes to it: ``open_existing`` opens it read-only after checking that it
is a whole SQLite file with the campaign's tables and config (else ``StoreDamaged``, exit 2), and
``Store.contents`` reads every row, checking each field, so a damaged row is named (table, field,
row) and left out instead of breaking whoever reads it. ``Store.open_for`` opens a store for
writing only once all of that holds.

The schema is versioned (``PRAGMA user_version``, ``SCHEMA_VERSION``): ``MIGRATIONS[k]`` takes a
store of version k to k + 1. Version 0 is every layout written before the schema had a version
(today's layout, and the older ones the code still reads); a new store is created at the latest
version. A store opened for writing (a new campaign, a resume) is upgraded in place, in one
transaction. A store opened read-only (the summary, the report, ``Store(path, readonly=True)``)
is never changed: an older one is copied into memory and the copy upgraded, so every reader sees
the latest layout and the file stays byte for byte as it was. A store of a version newer than
this code knows is refused (``StoreError``, exit 2), read or written.
"""
from __future__ import annotations

import hashlib
import json
import math
import os
import sqlite3
import time
from dataclasses import dataclass
from functools import cached_property
from pathlib import Path
from typing import Any, Callable, Iterable, Mapping, Sequence
from urllib.request import pathname2url

import numpy as np

from ..design.certificate import VERDICTS
from ..sim.errors import ConfigError, EnvironmentFault, GainbenchError, shorten

from .evaluate import Evaluation
from .lock import LOCK_FILE

__all__ = [
    "CERTIFIED_DESIGNS", "Contents", "Damage", "DesignCertificates", "FINISHED", "MIGRATIONS", "NO_RESUME",
    "PARTIAL_REPORT", "RANKING", "READS_NOTHING", "RunRow", "SCHEMA", "SCHEMA_VERSION", "Store", "StoreDamaged",
    "StoreError", "StoredEvaluation", "damaged", "open_checked", "open_existing",
]

FINISHED = ("done", "no_certified_design", "converged")
"""The statuses of a run that ended (the others: pending, running)."""

CERTIFIED_DESIGNS = ("best", "baseline")
"""The designs of a family whose certificates a campaign stores: the exported best, the baseline."""

_TABLES_V1 = """
CREATE TABLE meta (key TEXT PRIMARY KEY, value TEXT NOT NULL);
CREATE TABLE runs (
    run_id INTEGER PRIMARY KEY, family TEXT NOT NULL, seed INTEGER NOT NULL, variant TEXT NOT NULL DEFAULT '',
    torque_scale REAL NOT NULL DEFAULT 1.0,
    status TEXT NOT NULL DEFAULT 'pending', evaluations INTEGER NOT NULL DEFAULT 0,
    generations INTEGER NOT NULL DEFAULT 0, best_eval INTEGER, message TEXT DEFAULT '',
    wall_s REAL DEFAULT 0, UNIQUE (family, seed, variant));
CREATE TABLE evaluations (
    eval_id INTEGER PRIMARY KEY, run_id INTEGER NOT NULL REFERENCES runs(run_id),
    generation INTEGER NOT NULL, member INTEGER NOT NULL, unit TEXT NOT NULL, params TEXT NOT NULL,
    objective REAL, fitness REAL NOT NULL, violation REAL NOT NULL, feasible INTEGER NOT NULL,
    status TEXT NOT NULL, constraints TEXT NOT NULL, metrics TEXT NOT NULL, wall_ms REAL NOT NULL,
    written_at REAL NOT NULL, UNIQUE (run_id, generation, member));
CREATE TABLE baselines (family TEXT PRIMARY KEY, source TEXT NOT NULL, record TEXT NOT NULL);
CREATE TABLE certificates (family TEXT PRIMARY KEY, eval_id INTEGER, certificate TEXT NOT NULL);
"""
_CHECKS_TABLE = """CREATE TABLE checks (family TEXT NOT NULL, design TEXT NOT NULL, check_name TEXT NOT NULL,
    position INTEGER NOT NULL, record TEXT NOT NULL, PRIMARY KEY (family, design, check_name))"""
_DESIGN_CERTIFICATES_TABLE = """CREATE TABLE design_certificates (family TEXT NOT NULL, design TEXT NOT NULL,
    mode TEXT NOT NULL, position INTEGER NOT NULL, theta TEXT NOT NULL, certificate TEXT NOT NULL,
    PRIMARY KEY (family, design, mode))"""


def _table_names(db: sqlite3.Connection) -> set[str]:
    return {r[0] for r in db.execute("SELECT name FROM sqlite_master WHERE type = 'table'")}


def _to_version_1(db: sqlite3.Connection) -> None:
    """Every layout written before the schema had a version -> today's (version 1). Each step
    fills in what an older layout lacks, and does nothing to a store that has it:

    - the checks table (stores written before [[check]] existed);
    - evaluations.written_at (stores written before it was recorded: NULL, read as 0);
    - meta.config_text_sha256 (stores written before 0.3, whose config_hash is the SHA-256 of
      the config text itself): that hash, which the text is checked against.

    A table the campaign's readers need is never created here: a store without one is damaged,
    and its readers say so."""
    tables = _table_names(db)
    if "checks" not in tables:
        db.execute(_CHECKS_TABLE)
    if "evaluations" in tables and "written_at" not in {r[1] for r in db.execute("PRAGMA table_info(evaluations)")}:
        db.execute("ALTER TABLE evaluations ADD COLUMN written_at REAL")
    if "meta" in tables:
        db.execute("INSERT INTO meta (key, value) SELECT 'config_text_sha256', value FROM meta WHERE key = "
                   "'config_hash' AND NOT EXISTS (SELECT 1 FROM meta WHERE key = 'config_text_sha256')")


def _to_version_2(db: sqlite3.Connection) -> None:
    """Version 1 -> 2: the certificates of the exported and baseline designs in every bounds
    mode a report shows (none stored in an upgraded store: its readers certify, as before)."""
    db.execute(_DESIGN_CERTIFICATES_TABLE)


MIGRATIONS: tuple[Callable[[sqlite3.Connection], None], ...] = (_to_version_1, _to_version_2)
"""``MIGRATIONS[k]`` upgrades a store of schema version k to k + 1, inside the caller's transaction."""

SCHEMA_VERSION = len(MIGRATIONS)
"""The schema version this code writes (``PRAGMA user_version`` of a store it creates or upgrades)."""

SCHEMA = ";\n".join([_TABLES_V1.strip().rstrip(";"), _CHECKS_TABLE, _DESIGN_CERTIFICATES_TABLE]) + ";\n"
"""The tables of a new store, at ``SCHEMA_VERSION``."""


def _migrate(db: sqlite3.Connection, version: int) -> None:
    """Apply every migration from ``version`` on and stamp the latest version (in the caller's
    transaction)."""
    for step in MIGRATIONS[version:]:
        step(db)
    db.execute(f"PRAGMA user_version = {SCHEMA_VERSION}")


class StoreError(GainbenchError, RuntimeError):
    """The output folder cannot be used for this campaign."""


# What a user is told about a damaged store (after "expected ..., got ..."); {folder} is the run folder.
READS_NOTHING = "the store is damaged and was left unchanged; nothing in it can be read"
NO_RESUME = ("the store is damaged and was left unchanged; it cannot be resumed or read whole: `gainbench report "
             "{folder}` writes a report of its intact parts (or run the campaign into another --out)")

PARTIAL_REPORT = ("the store is damaged and was left unchanged; the report of its intact parts is written to {pdf}, "
                  "the damage listed first among its notes")


class StoreDamaged(ConfigError):
    """The campaign store is damaged: which file, table and field, what was expected and found,
    and what can still be done with it. Exit 2; nothing in the store is changed."""

    def __init__(self, file: str | Path, key: str, expected: str, got: str | None, then: str):
        self.then = then
        super().__init__(key, expected, got, file=str(file))

    def _text(self) -> str:
        found = "" if self.got is None else f", got {self.got}"
        return f"{self.file}: {self.key}: expected {self.expected}{found}; {self.then}"


@dataclass(frozen=True)
class Damage:
    """One damaged field of a store: the rows (by key) whose value is not what was expected."""

    table: str
    field: str
    expected: str
    got: str  # the first bad value, shortened
    rows: tuple[str, ...]
    total: int  # rows the table holds

    @property
    def key(self) -> str:
        """``table.field``."""
        return f"{self.table}.{self.field}"

    def describe(self) -> str:
        """``evaluations.params of 2 of 64 rows (eval_id 7, eval_id 9): expected ..., got ...``.

        Returns
        -------
        str
            One line.
        """
        shown = ", ".join(self.rows[:3]) + (f", ... ({len(self.rows) - 3} more)" if len(self.rows) > 3 else "")
        return f"{self.key} of {len(self.rows)} of {self.total} rows ({shown}): expected {self.expected}, got {self.got}"


def damaged(file: str | Path, damage: tuple[Damage, ...], then: str) -> StoreDamaged:
    """The error naming the first damaged field (and how many others there are).

    Parameters
    ----------
    file : str or Path
        The store.
    damage : tuple of Damage
        What a checked read found (at least one).
    then : str
        What the user can still do (``NO_RESUME``, ``PARTIAL_REPORT``, ...).

    Returns
    -------
    StoreDamaged
        The error to raise.
    """
    first = damage[0]
    others = sorted({d.key for d in damage[1:]} - {first.key})
    rows = ", ".join(first.rows[:3]) + (", ..." if len(first.rows) > 3 else "")
    got = f"{first.got} ({rows}; {len(first.rows)} of {first.total} rows damaged" + (
        f"; also damaged: {', '.join(others)})" if others else ")")
    return StoreDamaged(file, first.key, first.expected, got, then)


class _Bad(ValueError):
    """A stored value that is not what its field holds."""

    def __init__(self, expected: str):
        super().__init__(expected)
        self.expected = expected


class _Undecodable(bytes):
    """A TEXT value that is not UTF-8 (the read-only connection's text factory keeps its bytes)."""


def _decode(raw: bytes) -> str | bytes:
    try:
        return raw.decode("utf-8")
    except UnicodeDecodeError:
        return _Undecodable(raw)


def _shown(value: Any) -> str:
    if isinstance(value, _Undecodable):
        return f"text that is not UTF-8 ({shorten(repr(bytes(value)), 60)})"
    if isinstance(value, bytes):
        return f"a blob of {len(value)} bytes"
    return shorten(repr(value), 80)


# -- the checks of stored fields: each returns the value read, or raises _Bad ----------------

_NUMBER = (int, float)  # exact types: JSON and SQLite give no subclasses, and a bool is not a number here


def _is_number(value: Any) -> bool:
    return type(value) in _NUMBER


def _integer(value: Any) -> int:
    if not isinstance(value, int) or isinstance(value, bool):
        raise _Bad("an integer")
    return value


def _number(value: Any) -> float:
    if not _is_number(value):
        raise _Bad("a number")
    return float(value)


def _optional_number(value: Any) -> float | None:
    return None if value is None else _number(value)


def _objective_column(value: Any) -> float | None:
    """NULL for an infinite objective (as ``write_generation`` stores it), else a finite number."""
    if value is None:
        return None
    if not _is_number(value) or not math.isfinite(value):
        raise _Bad("a finite number, or NULL for an infinite one")
    return float(value)


def _scale(value: Any) -> float:
    if not _is_number(value) or not math.isfinite(value) or value <= 0:
        raise _Bad("a positive factor")
    return float(value)


def _text(value: Any) -> str:
    if not isinstance(value, str):
        raise _Bad("text")
    return value


def _optional_text(value: Any) -> str:
    return "" if value is None else _text(value)


def _flag(value: Any) -> bool:
    if value not in (0, 1) or isinstance(value, (float, str)):
        raise _Bad("0 or 1")
    return bool(value)


def _json(kind: str, check: Callable[[Any], bool]) -> Callable[[Any], Any]:
    """A checker of a JSON text field whose parsed value must pass ``check``."""
    expected = f"JSON text of {kind}"

    def read(value: Any) -> Any:
        if not isinstance(value, str):
            raise _Bad(expected)
        try:
            parsed = json.loads(value)
        except (ValueError, RecursionError):
            raise _Bad(expected) from None
        if not check(parsed):
            raise _Bad(expected)
        return parsed
    return read


def _finite_numbers(value: Any) -> bool:
    return type(value) is list and all(type(v) in _NUMBER and v - v == 0 for v in value)  # inf - inf, nan - nan: nan


def _number_or_none(value: Any) -> bool:
    return value is None or type(value) in (int, float, bool)


def _metrics_table(value: Any) -> bool:
    """{name: number, or a list of numbers}, as the evaluator writes them."""
    return isinstance(value, dict) and all(
        _number_or_none(v) or (isinstance(v, list) and all(_number_or_none(x) for x in v)) for v in value.values())


def _constraints_table(value: Any) -> bool:
    """{name: margin}, and text for the scope or an evaluation's error message."""
    return isinstance(value, dict) and all(_number_or_none(v) or isinstance(v, str) for v in value.values())


_CERTIFICATE_FIELDS: dict[str, Callable[[Any], bool]] = {
    "verdict": lambda v: v in VERDICTS, "scope": lambda v: v is None or isinstance(v, str),
    "mu": _number_or_none, "r": _number_or_none, "damping_margin": _number_or_none,
    "requirement": lambda v: v is None or isinstance(v, str), "meets_requirement": _number_or_none,
    "requirement_misses": lambda v: isinstance(v, list) and all(isinstance(x, str) for x in v),
}


def _certificate(value: Any) -> bool:
    """A certificate record: a table whose fields read back (verdict, scope, mu, r, ...) hold
    what the certificate writes."""
    return isinstance(value, dict) and all(check(value[k]) for k, check in _CERTIFICATE_FIELDS.items() if k in value)


_RECORD_FIELDS: dict[str, Callable[[Any], bool]] = {
    "theta": _finite_numbers, "objective": _is_number, "violation": _is_number,
    "feasible": lambda v: isinstance(v, bool), "status": lambda v: isinstance(v, str),
    "constraints": _constraints_table, "metrics": _metrics_table, "wall_ms": _is_number,
}


def _evaluation_record(value: Any) -> bool:
    """A whole Evaluation as JSON (baselines and checks store them so)."""
    return isinstance(value, dict) and all(k in value and check(value[k]) for k, check in _RECORD_FIELDS.items())


_params = _json("a list of finite numbers", _finite_numbers)
_constraints = _json("a table of margins", _constraints_table)
_metrics = _json("a table of metrics (numbers or lists of numbers)", _metrics_table)
_record_json = _json("an evaluation record (theta, objective, violation, feasible, status, constraints, metrics, "
                     "wall_ms)", _evaluation_record)
_certificate_json = _json("a certificate table (verdict, scope, mu, r, ...)", _certificate)

RUN_FIELDS = {"run_id": _integer, "family": _text, "seed": _integer, "variant": _text, "torque_scale": _scale,
              "status": _text, "evaluations": _integer, "generations": _integer, "message": _optional_text,
              "wall_s": _optional_number}
EVALUATION_FIELDS = {"eval_id": _integer, "run_id": _integer, "generation": _integer, "member": _integer,
                     "unit": _params, "params": _params, "objective": _objective_column, "violation": _number,
                     "feasible": _flag, "status": _text, "constraints": _constraints, "metrics": _metrics,
                     "wall_ms": _number, "written_at": _optional_number}
BASELINE_FIELDS = {"family": _text, "source": _text, "record": _record_json}
CERTIFICATE_FIELDS = {"family": _text, "certificate": _certificate_json}
CHECK_FIELDS = {"family": _text, "design": _text, "check_name": _text, "position": _integer, "record": _record_json}
DESIGN_CERTIFICATE_FIELDS = {"family": _text, "design": _text, "mode": _text, "position": _integer,
                             "theta": _params, "certificate": _certificate_json}


def _positive_integer_text(value: Any) -> bool:
    return isinstance(value, str) and value.isdigit() and int(value) > 0


def _number_text(value: Any) -> bool:
    try:
        return isinstance(value, str) and math.isfinite(float(value))
    except ValueError:
        return False


META_FIELDS: dict[str, tuple[str, Callable[[Any], bool]]] = {
    "versions": ("JSON text of a table of versions", lambda v: isinstance(_loads(v), dict)),
    "seeds": ("JSON text of a list of integers",
              lambda v: isinstance(_loads(v), list) and all(isinstance(x, int) and not isinstance(x, bool)
                                                            for x in _loads(v))),
    "requirements": ("JSON text of a table of requirements", lambda v: isinstance(_loads(v), dict)),
    "budget_cap": ("a positive whole number", _positive_integer_text),
    "started_at": ("a time in epoch seconds", _number_text),
    "finished_at": ("a time in epoch seconds", _number_text),
    "created": ("text", lambda v: isinstance(v, str)),
    "backend": ("text", lambda v: isinstance(v, str)),
    "campaign_file": ("text", lambda v: isinstance(v, str)),
}


def _loads(value: Any) -> Any:
    """Parsed JSON text, or None when it is not JSON text."""
    if not isinstance(value, str):
        return None
    try:
        return json.loads(value)
    except (ValueError, RecursionError):
        return None


class _Problems:
    """The damaged fields found while reading, grouped by (table, field)."""

    def __init__(self) -> None:
        self.found: dict[tuple[str, str], list] = {}
        self.totals: dict[str, int] = {}

    def add(self, table: str, field_: str, row: str, expected: str, value: Any) -> None:
        entry = self.found.setdefault((table, field_), [expected, _shown(value), []])
        entry[2].append(row)

    def damage(self) -> tuple[Damage, ...]:
        return tuple(Damage(t, f, expected, got, tuple(rows), self.totals.get(t, len(rows)))
                     for (t, f), (expected, got, rows) in self.found.items())


def _checked_rows(rows: list, fields: Mapping[str, Callable], table: str, label: Callable,
                  problems: _Problems) -> list[dict]:
    """The rows whose every field passes its check, as {field: value read}; the others are
    recorded in ``problems`` and left out."""
    problems.totals[table] = problems.totals.get(table, 0) + len(rows)
    out = []
    for row in rows:
        values, intact = {}, True
        for name, check in fields.items():
            raw = row[name] if name in row.keys() else None
            try:
                values[name] = check(raw)
            except _Bad as bad:
                problems.add(table, name, label(row), bad.expected, raw)
                intact = False
        if intact:
            out.append(values)
    return out


def _label(key: str) -> Callable:
    return lambda row: f"{key} {_shown(row[key])}"


@dataclass(frozen=True)
class RunRow:
    """One row of the runs table, as read."""

    run_id: int
    family: str
    seed: int
    variant: str
    torque_scale: float
    status: str
    evaluations: int
    generations: int
    message: str
    wall_s: float


@dataclass(frozen=True)
class StoredEvaluation:
    """One row of the evaluations table: where it was asked (run, generation, member, the
    optimiser's unit point) and what it scored (``record``)."""

    eval_id: int
    run_id: int
    generation: int
    member: int
    unit: tuple[float, ...]
    record: Evaluation
    written_at: float = 0.0  # epoch seconds when its generation was stored (0: a store from before)


@dataclass(frozen=True)
class DesignCertificates:
    """The stored certificates of one design of a family (``design``: "best", the exported one,
    or "baseline"), one record (``Certificate.to_dict``) per bounds mode, the spec's own first."""

    family: str
    design: str
    theta: tuple[float, ...]
    records: Mapping[str, dict]  # bounds mode -> certificate record, in the order stored


def _objective(value: float) -> float | None:
    """The objective column's value: NULL for an infinite (or NaN) objective."""
    return value if math.isfinite(value) else None


_RANK_COLUMNS: dict[str, Callable[[StoredEvaluation], Any]] = {
    "objective": lambda e: _objective(e.record.objective),
    "eval_id": lambda e: e.eval_id,
}
RANKING = tuple(_RANK_COLUMNS)
"""The order of a family's feasible designs, best first: the evaluations table's columns, sorted
ascending (the lowest objective; ties: the earliest). SQL ranks by ``ORDER BY`` these columns
(``Store.best``, ``Store.ranked``), a checked read by the same columns' values (``Contents.best``)."""

_ORDER_BY = "ORDER BY " + ", ".join(f"e.{column}" for column in RANKING)


def _rank(e: StoredEvaluation) -> tuple:
    """The sort key of ``RANKING`` in SQLite's order: each column as stored, a NULL (an infinite
    objective) before every number."""
    return tuple((value is not None, value) for value in (column(e) for column in _RANK_COLUMNS.values()))


@dataclass(frozen=True)
class Contents:
    """Everything a store holds, read once and checked; ``damage`` names what was left out."""

    meta: Mapping[str, str]
    runs: tuple[RunRow, ...]
    evaluations: tuple[StoredEvaluation, ...]  # in eval_id order
    baselines: Mapping[str, tuple[str, Evaluation]]
    certificates: Mapping[str, dict]
    checks: tuple[tuple[str, str, str, Evaluation], ...]  # in (family, design, position) order
    design_certificates: tuple[DesignCertificates, ...] = ()  # in (family, design) order
    damage: tuple[Damage, ...] = ()

    @cached_property
    def _by_run(self) -> dict[int, tuple[StoredEvaluation, ...]]:
        out: dict[int, list[StoredEvaluation]] = {}
        for e in self.evaluations:
            out.setdefault(e.run_id, []).append(e)
        return {k: tuple(v) for k, v in out.items()}

    def of_run(self, run_id: int) -> tuple[StoredEvaluation, ...]:
        """The intact evaluations of one run.

        Parameters
        ----------
        run_id : int
            The run.

        Returns
        -------
        tuple of StoredEvaluation
            In eval_id order.
        """
        return self._by_run.get(run_id, ())

    def generations(self, run_id: int) -> dict[int, list[StoredEvaluation]]:
        """The intact evaluations of one run by generation.

        Parameters
        ----------
        run_id : int
            The run.

        Returns
        -------
        dict
            generation -> its evaluations in member order.
        """
        out: dict[int, list[StoredEvaluation]] = {}
        for item in sorted(self.of_run(run_id), key=lambda e: (e.generation, e.member)):
            out.setdefault(item.generation, []).append(item)
        return out

    def best(self, run_id: int | None = None, family: str | None = None, variant: str = "") -> StoredEvaluation | None:
        """As ``Store.best``, over the intact evaluations: the first feasible one in ``RANKING``.

        Parameters
        ----------
        run_id : int, optional
            One run; else every run of ``family`` (all families when None) of ``variant``.
        family : str, optional
            The family, when ``run_id`` is not given.
        variant : str
            The variant of the runs ("" the main runs).

        Returns
        -------
        StoredEvaluation or None
            The best, or None when none is feasible.
        """
        if run_id is not None:
            items = self.of_run(run_id)
        else:
            runs = [r.run_id for r in self.runs if r.variant == variant and (family is None or r.family == family)]
            items = [e for r in runs for e in self.of_run(r)]
        return min((e for e in items if e.record.feasible), key=_rank, default=None)

    def status_counts(self) -> dict[str, int]:
        """How many intact evaluations have each status.

        Returns
        -------
        dict
            status -> count.
        """
        counts: dict[str, int] = {}
        for e in self.evaluations:
            counts[e.record.status] = counts.get(e.record.status, 0) + 1
        return counts


def _dumps(value) -> str:
    return json.dumps(value, allow_nan=True)


class Store:
    """A campaign database; use as a context manager so the connection always closes."""

    FILE = "campaign.sqlite"

    def __init__(self, path: Path, readonly: bool = False, untouched: bool = False):
        """Connect. Writable: create a new store at ``SCHEMA_VERSION``, or upgrade an older one
        in place. ``readonly`` opens with SQLite's mode=ro, keeps TEXT that is not UTF-8 as
        bytes, for the checks to name, and reads an older store through an upgraded copy in
        memory (see the module's notes); ``untouched`` (read-only too) also leaves the folder as
        it is (see ``_untouched``) and leaves the upgrade to the caller (``open_checked``, which
        checks the file first). A store newer than this code is a ``StoreError``."""
        self.path = Path(path)
        readonly = readonly or untouched
        query = self._untouched() if untouched else "?mode=ro" if readonly else ""
        uri = "file:" + pathname2url(str(self.path.absolute())) + query
        self.db = sqlite3.connect(uri, uri=True, isolation_level=None, timeout=30)
        self.db.row_factory = sqlite3.Row
        if readonly:
            self.db.text_factory = _decode
            if not untouched:
                self._read_as_latest()
        else:
            self._upgrade_in_place()

    def _untouched(self) -> str:
        """mode=ro, and immutable=1 when no write-ahead log holds anything (no -wal file, or an
        empty one): then nothing newer than the file itself exists, and SQLite creates no -wal
        or -shm file beside it, so reading leaves the folder byte for byte as it was. A store
        with log frames (a campaign running now) is read through the log."""
        wal = Path(f"{self.path}-wal")
        quiet = not wal.exists() or wal.stat().st_size == 0
        return "?mode=ro&immutable=1" if quiet else "?mode=ro"

    @property
    def version(self) -> int:
        """The schema version of the store as opened (``PRAGMA user_version``).

        Returns
        -------
        int
            ``SCHEMA_VERSION`` once opened (read through an upgraded copy, or upgraded).
        """
        return int(self.db.execute("PRAGMA user_version").fetchone()[0])

    def _known_version(self) -> int:
        version = self.version
        if version > SCHEMA_VERSION:
            raise StoreError(f"{self.path}: the campaign store has schema version {version}, newer than this "
                             f"gainbench reads (up to {SCHEMA_VERSION}); read it with the gainbench that wrote it")
        return version

    def _upgrade_in_place(self) -> None:
        """A new (empty) file gets the latest tables; an older store is upgraded, in one transaction."""
        version = self._known_version()
        self.db.execute("PRAGMA journal_mode=WAL")
        self.db.execute("PRAGMA synchronous=NORMAL")
        if not _table_names(self.db):
            self.db.executescript(f"BEGIN IMMEDIATE;\n{SCHEMA}PRAGMA user_version = {SCHEMA_VERSION};\nCOMMIT;")
        elif version < SCHEMA_VERSION:
            with self.transaction():
                _migrate(self.db, version)

    def _read_as_latest(self) -> None:
        """Read an older store through a copy in memory upgraded to the latest version; the file
        is left as it is."""
        version = self._known_version()
        if version == SCHEMA_VERSION:
            return
        memory = sqlite3.connect(":memory:", isolation_level=None)
        self.db.backup(memory)
        self.db.close()
        memory.row_factory, memory.text_factory = sqlite3.Row, _decode
        self.db = memory
        with self.transaction():
            _migrate(self.db, version)

    @classmethod
    def open_for(cls, folder: Path, config_text: str, config_hash: str, versions: dict, seeds, resume: bool, *,
                 sizes: Mapping[str, int]) -> "Store":
        """Open (or create) the store of a campaign, refusing to mix campaigns. An existing store
        is checked read-only first, every row of it before a resume, and opened for writing (and
        upgraded to the latest schema) only when it is whole: a damaged store is never written to.

        Parameters
        ----------
        folder : Path
            The campaign's output folder.
        config_text, config_hash : str
            The campaign file's text and the hash of its parsed configuration.
        versions : dict
            The package versions to record in a new store.
        seeds : sequence of int
            The campaign's seeds, recorded in a new store.
        resume : bool
            Whether an existing store of this campaign may be continued.
        sizes : mapping
            family -> parameter count, of the campaign: a stored run of another family, or a
            design with another parameter count, is damage.

        Returns
        -------
        Store
            Open for writing.
        """
        folder = Path(folder)
        path = folder / cls.FILE
        if path.exists() or path.is_symlink():
            with open_checked(path) as store:
                stored = store.meta("config_hash")
                if stored != config_hash:
                    raise StoreError(f"{folder}: holds a different campaign (config hash {stored[:12]}, this one "
                                     f"{config_hash[:12]}); use another --out")
                if not resume:
                    raise StoreError(f"{folder}: already holds this campaign; continue it with --resume or use "
                                     "another --out")
                damage = store.contents(sizes).damage
            if damage:
                raise damaged(path, damage, NO_RESUME.format(folder=folder))
            return cls(path)
        if folder.exists() and any(p.name != LOCK_FILE for p in folder.iterdir()):
            raise StoreError(f"{folder}: is not empty and holds no campaign store; use another --out")
        folder.mkdir(parents=True, exist_ok=True)
        store = cls(path)
        with store.transaction():
            store._set_meta("config_text", config_text)
            store._set_meta("config_hash", config_hash)
            store._set_meta("config_text_sha256", hashlib.sha256(config_text.encode()).hexdigest())
            store._set_meta("versions", json.dumps(versions))
            store._set_meta("seeds", json.dumps(list(seeds)))
            store._set_meta("created", time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()))
        return store

    def __enter__(self) -> "Store":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def close(self) -> None:
        """Close the connection."""
        self.db.close()

    def transaction(self) -> "_Transaction":
        """A context manager holding one write transaction (BEGIN IMMEDIATE ... COMMIT, or
        ROLLBACK on an exception).

        Returns
        -------
        _Transaction
            Enter it to write.
        """
        return _Transaction(self.db)

    def _set_meta(self, key: str, value: str) -> None:
        self.db.execute("INSERT OR REPLACE INTO meta (key, value) VALUES (?, ?)", (key, value))

    def set_meta(self, key: str, value: str) -> None:
        """Store one meta value.

        Parameters
        ----------
        key, value : str
            The key and its text.
        """
        with self.transaction():
            self._set_meta(key, value)

    def meta(self, key: str) -> str | None:
        """One meta value.

        Parameters
        ----------
        key : str
            The key.

        Returns
        -------
        str or None
            Its text, None when the store has none.
        """
        row = self.db.execute("SELECT value FROM meta WHERE key = ?", (key,)).fetchone()
        return None if row is None else row["value"]

    def run_id(self, family: str, seed: int, variant: str = "", torque_scale: float = 1.0) -> int:
        """The run of (family, seed, variant), made when missing.

        Parameters
        ----------
        family : str
            The family searched.
        seed : int
            The campaign seed of the run.
        variant : str
            "" for a main run, else the name of an extra run (a Pareto point).
        torque_scale : float
            The torque-limit factor of a Pareto run (1 for the main runs).

        Returns
        -------
        int
            Its run_id.
        """
        with self.transaction():
            self.db.execute("INSERT OR IGNORE INTO runs (family, seed, variant, torque_scale) VALUES (?, ?, ?, ?)",
                            (family, seed, variant, torque_scale))
        return self.db.execute("SELECT run_id FROM runs WHERE family = ? AND seed = ? AND variant = ?",
                               (family, seed, variant)).fetchone()[0]

    def runs(self, variant: str | None = "") -> list[sqlite3.Row]:
        """The runs table's rows.

        Parameters
        ----------
        variant : str or None
            "" the main runs, a name the runs of that variant, None every run.

        Returns
        -------
        list of sqlite3.Row
            In run_id order.
        """
        if variant is None:
            return self.db.execute("SELECT * FROM runs ORDER BY run_id").fetchall()
        return self.db.execute("SELECT * FROM runs WHERE variant = ? ORDER BY run_id", (variant,)).fetchall()

    def run(self, run_id: int) -> sqlite3.Row:
        """One row of the runs table.

        Parameters
        ----------
        run_id : int
            The run.

        Returns
        -------
        sqlite3.Row
            Its row.
        """
        return self.db.execute("SELECT * FROM runs WHERE run_id = ?", (run_id,)).fetchone()

    def write_generation(self, run_id: int, generation: int, units: np.ndarray, records: Iterable[Evaluation]) -> None:
        """All evaluations of one generation, and the run's counters, in one transaction.

        Parameters
        ----------
        run_id, generation : int
            The run and the generation's number.
        units : ndarray
            The optimiser's points (one row per member).
        records : iterable of Evaluation
            What each member scored, in member order.
        """
        records = list(records)
        now = time.time()
        with self.transaction():
            for member, (u, r) in enumerate(zip(units, records)):
                self.db.execute(
                    "INSERT INTO evaluations (run_id, generation, member, unit, params, objective, fitness, violation,"
                    " feasible, status, constraints, metrics, wall_ms, written_at) VALUES (?,?,?,?,?,?,?,?,?,?,?,?,?,?)",
                    (run_id, generation, member, _dumps([float(x) for x in u]), _dumps(list(r.theta)),
                     _objective(r.objective), r.fitness, r.violation, int(r.feasible), r.status,
                     _dumps(r.constraints), _dumps(r.metrics), r.wall_ms, now))
            self.db.execute("UPDATE runs SET evaluations = evaluations + ?, generations = ?, status = 'running'"
                            " WHERE run_id = ?", (len(records), generation + 1, run_id))

    def finish_run(self, run_id: int, status: str, message: str, wall_s: float) -> None:
        """Record how a run ended, and its best evaluation.

        Parameters
        ----------
        run_id : int
            The run.
        status, message : str
            One of ``FINISHED`` and the reason.
        wall_s : float
            Seconds this session spent on it (added to what is stored).
        """
        best = self.best(run_id)
        with self.transaction():
            self.db.execute("UPDATE runs SET status = ?, message = ?, best_eval = ?, wall_s = wall_s + ? WHERE run_id = ?",
                            (status, message, best.eval_id if best else None, wall_s, run_id))

    def generations(self, run_id: int) -> dict[int, list[StoredEvaluation]]:
        """One run's evaluations by generation (what a resume replays).

        Parameters
        ----------
        run_id : int
            The run.

        Returns
        -------
        dict
            generation -> its evaluations in member order.
        """
        rows = self.db.execute("SELECT * FROM evaluations WHERE run_id = ? ORDER BY generation, member", (run_id,))
        out: dict[int, list[StoredEvaluation]] = {}
        for row in rows:
            out.setdefault(row["generation"], []).append(self._decoded(row))
        return out

    def evaluations(self, run_id: int | None = None) -> list[StoredEvaluation]:
        """Every evaluation (of one run), as frozen records.

        Parameters
        ----------
        run_id : int, optional
            One run; every run when None.

        Returns
        -------
        list of StoredEvaluation
            In eval_id order.
        """
        query = "SELECT * FROM evaluations" + (" WHERE run_id = ?" if run_id is not None else "") + " ORDER BY eval_id"
        return [self._decoded(r) for r in self.db.execute(query, () if run_id is None else (run_id,))]

    def best(self, run_id: int | None = None, family: str | None = None, variant: str = "") -> StoredEvaluation | None:
        """The first feasible evaluation in ``RANKING`` (the lowest objective; ties: the earliest).

        Parameters
        ----------
        run_id : int, optional
            One run; else the runs of ``variant`` (of ``family`` when given).
        family : str, optional
            The family, when ``run_id`` is not given.
        variant : str
            The variant of the runs ("" the main runs).

        Returns
        -------
        StoredEvaluation or None
            The best, None when none is feasible.
        """
        query = ("SELECT e.* FROM evaluations e JOIN runs r ON e.run_id = r.run_id WHERE e.feasible = 1"
                 + (" AND e.run_id = ?" if run_id is not None else " AND r.variant = ?")
                 + (" AND r.family = ?" if family else "") + f" {_ORDER_BY} LIMIT 1")
        args = tuple(a for a in ((run_id if run_id is not None else variant), family) if a is not None)
        row = self.db.execute(query, args).fetchone()
        return None if row is None else self._decoded(row)

    def exported(self, family: str) -> StoredEvaluation | None:
        """The design exported as a family's best: the finalist its certificate record names
        (the best that meets the requirement), else the best feasible one.

        Parameters
        ----------
        family : str
            The family.

        Returns
        -------
        StoredEvaluation or None
            None when the family has no feasible design, or when its exported design is its
            baseline, kept (a certificate stored without an evaluation).
        """
        row = self.db.execute("SELECT eval_id FROM certificates WHERE family = ?", (family,)).fetchone()
        if row is not None and row["eval_id"] is None:
            return None
        if row is not None:
            found = self.db.execute("SELECT * FROM evaluations WHERE eval_id = ?", (row["eval_id"],)).fetchone()
            if found is not None:
                return self._decoded(found)
        return self.best(family=family)

    def ranked(self, family: str, limit: int, variant: str = "") -> list[StoredEvaluation]:
        """A family's ``limit`` best feasible evaluations of one variant, in ``RANKING``: the
        finalists a requirement checked only at the end is tried on.

        Parameters
        ----------
        family : str
            The family.
        limit : int
            How many.
        variant : str
            The variant of the runs ("" the main runs).

        Returns
        -------
        list of StoredEvaluation
            Best first.
        """
        rows = self.db.execute(
            "SELECT e.* FROM evaluations e JOIN runs r ON e.run_id = r.run_id WHERE e.feasible = 1 AND r.variant = ? "
            f"AND r.family = ? {_ORDER_BY} LIMIT ?", (variant, family, limit)).fetchall()
        return [self._decoded(row) for row in rows]

    def count(self, family: str, feasible: bool = False, variant: str = "") -> int:
        """How many evaluations a family's runs of one variant stored (only the feasible ones
        with ``feasible``).

        Parameters
        ----------
        family : str
            The family.
        feasible : bool
            Count only the feasible evaluations.
        variant : str
            The variant of the runs ("" the main runs).

        Returns
        -------
        int
            The count.
        """
        row = self.db.execute(
            "SELECT COUNT(*) FROM evaluations e JOIN runs r ON e.run_id = r.run_id WHERE r.variant = ? AND r.family = ?"
            + (" AND e.feasible = 1" if feasible else ""), (variant, family)).fetchone()
        return int(row[0])

    def baseline(self, family: str) -> Evaluation | None:
        """A family's stored baseline evaluation.

        Parameters
        ----------
        family : str
            The family.

        Returns
        -------
        Evaluation or None
            None when the family has no baseline stored.
        """
        row = self.db.execute("SELECT record FROM baselines WHERE family = ?", (family,)).fetchone()
        return None if row is None else _record(json.loads(row["record"]))

    def set_baseline(self, family: str, source: str, record: Evaluation) -> None:
        """Store a family's baseline and what it scored.

        Parameters
        ----------
        family, source : str
            The family and the baseline's name.
        record : Evaluation
            Its evaluation.
        """
        with self.transaction():
            self.db.execute("INSERT OR REPLACE INTO baselines VALUES (?, ?, ?)", (family, source, _dumps(_record_dict(record))))

    def set_certificate(self, family: str, eval_id: int | None, certificate: dict) -> None:
        """Store the final certificate record of a family's exported design.

        Parameters
        ----------
        family : str
            The family.
        eval_id : int or None
            The evaluation exported.
        certificate : dict
            The record (verdict, scope, mu, r, requirement, ...).
        """
        with self.transaction():
            self.db.execute("INSERT OR REPLACE INTO certificates VALUES (?, ?, ?)", (family, eval_id, _dumps(certificate)))

    def set_design_certificates(self, family: str, design: str, theta: Sequence[float],
                                records: Sequence[tuple[str, dict]]) -> None:
        """Store the certificates of one design of a family, replacing those stored before.

        Parameters
        ----------
        family : str
            The family.
        design : str
            One of ``CERTIFIED_DESIGNS``.
        theta : sequence of float
            The design's parameters (a reader uses the records only for these).
        records : sequence of (str, dict)
            (bounds mode, ``Certificate.to_dict()``), the spec's own mode first.
        """
        with self.transaction():
            self.db.execute("DELETE FROM design_certificates WHERE family = ? AND design = ?", (family, design))
            for position, (mode, record) in enumerate(records):
                self.db.execute("INSERT INTO design_certificates VALUES (?, ?, ?, ?, ?, ?)",
                                (family, design, mode, position, _dumps([float(x) for x in theta]), _dumps(record)))

    def set_check(self, family: str, design: str, check: str, position: int, record: Evaluation) -> None:
        """Store one re-check of a design on a [[check]] scenario.

        Parameters
        ----------
        family, design, check : str
            The family, "best" or "baseline", and the check's name.
        position : int
            The check's place in the campaign file.
        record : Evaluation
            What the design scored there.
        """
        with self.transaction():
            self.db.execute("INSERT OR REPLACE INTO checks VALUES (?, ?, ?, ?, ?)",
                            (family, design, check, position, _dumps(_record_dict(record))))

    def contents(self, sizes: Mapping[str, int] | None = None) -> Contents:
        """Every row, each field checked (best on a read-only store): a damaged row is left out
        and named in ``Contents.damage``, so a reader can use what is intact.

        Parameters
        ----------
        sizes : mapping, optional
            family -> parameter count, of the campaign: then a run of another family and a
            design with another parameter count are damage too.

        Returns
        -------
        Contents
            The intact rows and the damage found.
        """
        problems = _Problems()
        meta = self._checked_meta(problems)
        runs = tuple(r for r in map(lambda v: RunRow(**v), self._read("runs", problems))
                     if _known_family(r, sizes, problems))
        family_of = {r.run_id: r.family for r in runs}
        evaluations = tuple(e for e in map(_evaluation, self._read("evaluations", problems))
                            if _fits(e, family_of, sizes, problems))
        baselines = {v["family"]: (v["source"], _record(v["record"])) for v in self._read("baselines", problems)
                     if _baseline_fits(v, sizes, problems)}
        certificates = {v["family"]: v["certificate"] for v in self._read("certificates", problems)}
        checks = tuple((v["family"], v["design"], v["check_name"], _record(v["record"]))
                       for v in self._read("checks", problems))
        designs = _design_certificates(self._read("design_certificates", problems))
        return Contents(meta, runs, evaluations, baselines, certificates, checks, designs, problems.damage())

    def design_certificates(self) -> tuple[DesignCertificates, ...]:
        """The stored certificates of the exported and baseline designs, each row checked (a
        damaged one left out), without reading the rest of the store.

        Returns
        -------
        tuple of DesignCertificates
            In (family, design) order.
        """
        return _design_certificates(self._read("design_certificates", _Problems()))

    def _read(self, table: str, problems: _Problems) -> list[dict]:
        """The intact rows of ``table`` as {field: value read} (see ``READ``)."""
        order, fields, label = READ[table]
        rows = self.db.execute(f"SELECT * FROM {table} ORDER BY {order}").fetchall()
        return _checked_rows(rows, fields, table, label, problems)

    def _checked_meta(self, problems: _Problems) -> dict[str, str]:
        rows = self.db.execute("SELECT key, value FROM meta").fetchall()
        problems.totals["meta"] = len(rows)
        meta = {}
        for row in rows:
            key, value = row["key"], row["value"]
            if not isinstance(key, str):
                problems.add("meta", "key", _shown(key), "text", key)
                continue
            expected, check = META_FIELDS.get(key, ("text", lambda v: isinstance(v, str)))
            if check(value):
                meta[key] = value
            else:
                problems.add("meta", key, f"key {key!r}", expected, value)
        return meta

    def _decoded(self, row: sqlite3.Row) -> StoredEvaluation:
        """One evaluations row read by SQL (the store was checked whole when opened), through
        the checks and the decoder ``contents`` reads every row with."""
        problems = _Problems()
        intact = _checked_rows([row], EVALUATION_FIELDS, "evaluations", _label("eval_id"), problems)
        if not intact:
            raise damaged(self.path, problems.damage(), NO_RESUME.format(folder=self.path.parent))
        return _evaluation(intact[0])


def _record_dict(r: Evaluation) -> dict:
    return {"theta": list(r.theta), "objective": r.objective, "violation": r.violation, "feasible": r.feasible,
            "status": r.status, "constraints": r.constraints, "metrics": r.metrics, "wall_ms": r.wall_ms}


def _record(d: dict) -> Evaluation:
    return Evaluation(tuple(d["theta"]), d["objective"], d["violation"], d["feasible"], d["status"],
                      d["constraints"], d["metrics"], d["wall_ms"])


class _Transaction:
    def __init__(self, db: sqlite3.Connection):
        self.db = db

    def __enter__(self):
        self.db.execute("BEGIN IMMEDIATE")
        return self.db

    def __exit__(self, exc_type, exc, tb):
        self.db.execute("ROLLBACK" if exc_type else "COMMIT")
        return False


READ = {  # table -> (row order, field checks, how a row is named in a message)
    "runs": ("run_id", RUN_FIELDS, _label("run_id")),
    "evaluations": ("eval_id", EVALUATION_FIELDS, _label("eval_id")),
    "baselines": ("family", BASELINE_FIELDS, _label("family")),
    "certificates": ("family", CERTIFICATE_FIELDS, _label("family")),
    "checks": ("family, design, position", CHECK_FIELDS,
               lambda r: f"{_shown(r['family'])}/{_shown(r['design'])}/{_shown(r['check_name'])}"),
    "design_certificates": ("family, design, position", DESIGN_CERTIFICATE_FIELDS,
                            lambda r: f"{_shown(r['family'])}/{_shown(r['design'])}/{_shown(r['mode'])}"),
}


def _known_family(run: RunRow, sizes: Mapping[str, int] | None, problems: _Problems) -> bool:
    if sizes is None or run.family in sizes:
        return True
    problems.add("runs", "family", f"run_id {run.run_id}", f"a family of the campaign ({', '.join(sizes)})",
                 run.family)
    return False


def _fits(e: StoredEvaluation, family_of: Mapping[int, str], sizes: Mapping[str, int] | None,
          problems: _Problems) -> bool:
    """Whether an evaluation belongs to an intact run and has its family's parameter count."""
    if e.run_id not in family_of:
        problems.add("evaluations", "run_id", f"eval_id {e.eval_id}", "a run of the runs table (intact, of the "
                     "campaign's families)", e.run_id)
        return False
    size = None if sizes is None else sizes[family_of[e.run_id]]
    if size is not None and len(e.record.theta) != size:
        problems.add("evaluations", "params", f"eval_id {e.eval_id}", f"{size} parameters ({family_of[e.run_id]})",
                     list(e.record.theta))
        return False
    return True


def _baseline_fits(v: dict, sizes: Mapping[str, int] | None, problems: _Problems) -> bool:
    size = None if sizes is None else sizes.get(v["family"])
    if size is not None and len(v["record"]["theta"]) != size:
        problems.add("baselines", "record", f"family {v['family']!r}", f"a record with {size} parameters "
                     f"({v['family']})", v["record"]["theta"])
        return False
    return True


def _evaluation(v: dict) -> StoredEvaluation:
    """A StoredEvaluation from a checked evaluations row."""
    record = Evaluation(theta=tuple(v["params"]), objective=math.inf if v["objective"] is None else v["objective"],
                        violation=v["violation"], feasible=v["feasible"], status=v["status"],
                        constraints=v["constraints"], metrics=v["metrics"], wall_ms=v["wall_ms"])
    return StoredEvaluation(v["eval_id"], v["run_id"], v["generation"], v["member"], tuple(v["unit"]), record,
                            v["written_at"] or 0.0)


def _design_certificates(rows: list[dict]) -> tuple[DesignCertificates, ...]:
    """The checked design_certificates rows (in family, design, position order) by design; a
    design whose rows disagree on its parameters keeps those of the first."""
    out: dict[tuple[str, str], DesignCertificates] = {}
    for v in rows:
        key = (v["family"], v["design"])
        if key not in out:
            out[key] = DesignCertificates(v["family"], v["design"], tuple(v["theta"]), {})
        if tuple(v["theta"]) == out[key].theta:
            out[key].records[v["mode"]] = v["certificate"]
    return tuple(out.values())


TABLES = {"meta": ("key", "value"), **{table: tuple(fields) for table, (_, fields, _) in READ.items()}}
"""The tables and columns every reader relies on (of a store read as the latest version)."""


def open_checked(path: Path) -> Store:
    """``path`` opened read-only once it is shown to be a whole campaign store: a readable
    SQLite file that passes SQLite's own check, with the campaign's tables and columns and a
    config text that matches its hash, read as the latest schema (an older store through an
    upgraded copy in memory). Anything else is ``StoreDamaged`` (a newer schema: ``StoreError``);
    a file the machine will not let us read is an ``EnvironmentFault``.

    Parameters
    ----------
    path : Path
        The store file.

    Returns
    -------
    Store
        Open read-only; the file is never changed.
    """
    path = Path(path)
    if path.is_dir():
        raise StoreDamaged(path, "(file)", "the campaign store file", "a directory", READS_NOTHING)
    if not path.exists():
        raise StoreDamaged(path, "(file)", "the campaign store file", "a dangling symbolic link", READS_NOTHING)
    if not os.access(path, os.R_OK):
        raise EnvironmentFault(f"{path}: the campaign store cannot be read (permission denied)")
    if path.stat().st_size == 0:
        raise StoreDamaged(path, "(file)", "a SQLite campaign store", "an empty file (0 bytes)", READS_NOTHING)
    try:
        store = Store(path, untouched=True)
    except sqlite3.Error as exc:
        raise _unreadable(path, exc) from None
    try:
        _check_file(store)
        try:
            store._read_as_latest()
        except sqlite3.Error as exc:
            raise _unreadable(path, exc) from None
        _check_tables(store)
        _check_config(store)
    except BaseException:
        store.close()
        raise
    return store


def _unreadable(path: Path, exc: sqlite3.Error) -> GainbenchError:
    """An I/O failure is the machine's; any other SQLite error means the file is not a store."""
    text = str(exc)
    if "disk I/O error" in text or "unable to open" in text or "locked" in text or "busy" in text:
        return EnvironmentFault(f"{path}: the campaign store cannot be read ({text})")
    return StoreDamaged(path, "(file)", "a SQLite campaign store", f"a file SQLite cannot read ({text})",
                        READS_NOTHING)


def _check_file(store: Store) -> None:
    try:
        result = [r[0] for r in store.db.execute("PRAGMA quick_check").fetchall()]
    except sqlite3.Error as exc:
        raise _unreadable(store.path, exc) from None
    if result != ["ok"]:
        raise StoreDamaged(store.path, "(file)", "an intact SQLite database",
                           f"damaged pages ({shorten(str(result[0]), 120)})", READS_NOTHING)


def _check_tables(store: Store) -> None:
    for table, columns in TABLES.items():
        present = {r[1] for r in store.db.execute(f"PRAGMA table_info({table})")}
        if not present:
            raise StoreDamaged(store.path, table, f"the campaign store's tables ({', '.join(TABLES)})",
                               f"no table {table}", READS_NOTHING)
        missing = [c for c in columns if c not in present]
        if missing:
            raise StoreDamaged(store.path, f"{table}.{missing[0]}", f"the columns of the {table} table",
                               f"no column {', '.join(missing)}", READS_NOTHING)


def _check_config(store: Store) -> None:
    """The campaign's text and its hash are there and agree (the text is how a store is read)."""
    then = READS_NOTHING + " without the campaign it belongs to"
    text, stored = store.meta("config_text"), store.meta("config_hash")
    if stored is None or text is None:
        missing = "config_hash" if stored is None else "config_text"
        raise StoreDamaged(store.path, f"meta.{missing}", "the campaign's config text and its SHA-256 hash",
                           "none (the store was never initialised)", then)
    if not isinstance(text, str) or not isinstance(stored, str):
        raise StoreDamaged(store.path, "meta.config_text", "the campaign's config text", _shown(text), then)
    # config_hash is that of the parsed configuration (a comment edit keeps it); the text has its
    # own SHA-256 (copied from config_hash by the upgrade of a store written before 0.3)
    key = "config_text_sha256"
    expected = store.meta(key)
    if hashlib.sha256(text.encode()).hexdigest() != expected:
        raise StoreDamaged(store.path, "meta.config_text", f"the text whose SHA-256 is meta.{key} "
                           f"({shorten(str(expected), 12)})", "a text with another hash (the config was changed)", then)


def open_existing(folder: Path) -> Store:
    """Open a run folder's store read-only (reports), checked (see ``open_checked``); a folder
    without one is a clear error.

    Parameters
    ----------
    folder : Path
        The campaign's output folder.

    Returns
    -------
    Store
        Open read-only.
    """
    path = Path(folder) / Store.FILE
    if not path.exists() and not path.is_symlink():
        raise ConfigError("RUN_DIR", f"a campaign output folder (one holding {Store.FILE})", str(folder))
    return open_checked(path)
