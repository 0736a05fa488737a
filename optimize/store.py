"""The campaign store: one SQLite database (WAL mode) in the output folder, one writer.

It holds the campaign's config text and hash, package versions and seeds, the runs, every
evaluation (written a generation at a time, in one transaction, so a killed campaign leaves
whole generations only), the baselines and the certificates of the best designs.

Reading a store never writes to it: ``open_existing`` opens it read-only after checking that it
is a whole SQLite file with the campaign's tables and config (else ``StoreDamaged``, exit 2), and
``Store.contents`` reads every row, checking each field, so a damaged row is named (table, field,
row) and left out instead of breaking whoever reads it. ``Store.open_for`` opens a store for
writing only once all of that holds.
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
from typing import Any, Callable, Iterable, Mapping
from urllib.request import pathname2url

import numpy as np

from ..sim.errors import ConfigError, EnvironmentFault, GainbenchError, shorten

from .evaluate import Evaluation
from .lock import LOCK_FILE

SCHEMA = """
CREATE TABLE IF NOT EXISTS meta (key TEXT PRIMARY KEY, value TEXT NOT NULL);
CREATE TABLE IF NOT EXISTS runs (
    run_id INTEGER PRIMARY KEY, family TEXT NOT NULL, seed INTEGER NOT NULL, variant TEXT NOT NULL DEFAULT '',
    torque_scale REAL NOT NULL DEFAULT 1.0,
    status TEXT NOT NULL DEFAULT 'pending', evaluations INTEGER NOT NULL DEFAULT 0,
    generations INTEGER NOT NULL DEFAULT 0, best_eval INTEGER, message TEXT DEFAULT '',
    wall_s REAL DEFAULT 0, UNIQUE (family, seed, variant));
CREATE TABLE IF NOT EXISTS evaluations (
    eval_id INTEGER PRIMARY KEY, run_id INTEGER NOT NULL REFERENCES runs(run_id),
    generation INTEGER NOT NULL, member INTEGER NOT NULL, unit TEXT NOT NULL, params TEXT NOT NULL,
    objective REAL, fitness REAL NOT NULL, violation REAL NOT NULL, feasible INTEGER NOT NULL,
    status TEXT NOT NULL, constraints TEXT NOT NULL, metrics TEXT NOT NULL, wall_ms REAL NOT NULL,
    written_at REAL NOT NULL, UNIQUE (run_id, generation, member));
CREATE TABLE IF NOT EXISTS baselines (family TEXT PRIMARY KEY, source TEXT NOT NULL, record TEXT NOT NULL);
CREATE TABLE IF NOT EXISTS certificates (family TEXT PRIMARY KEY, eval_id INTEGER, certificate TEXT NOT NULL);
CREATE TABLE IF NOT EXISTS checks (family TEXT NOT NULL, design TEXT NOT NULL, check_name TEXT NOT NULL,
    position INTEGER NOT NULL, record TEXT NOT NULL, PRIMARY KEY (family, design, check_name));
"""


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
        return f"{self.table}.{self.field}"

    def describe(self) -> str:
        """``evaluations.params of 2 of 64 rows (eval_id 7, eval_id 9): expected ..., got ...``."""
        shown = ", ".join(self.rows[:3]) + (f", ... ({len(self.rows) - 3} more)" if len(self.rows) > 3 else "")
        return f"{self.key} of {len(self.rows)} of {self.total} rows ({shown}): expected {self.expected}, got {self.got}"


def damaged(file: str | Path, damage: tuple[Damage, ...], then: str) -> StoreDamaged:
    """The error naming the first damaged field (and how many others there are)."""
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


VERDICTS = ("proved", "conditional", "failed")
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
class Contents:
    """Everything a store holds, read once and checked; ``damage`` names what was left out."""

    meta: Mapping[str, str]
    runs: tuple[RunRow, ...]
    evaluations: tuple["StoredEvaluation", ...]  # in eval_id order
    baselines: Mapping[str, tuple[str, Evaluation]]
    certificates: Mapping[str, dict]
    checks: tuple[tuple[str, str, str, Evaluation], ...]  # in (family, design, position) order
    damage: tuple[Damage, ...] = ()

    @cached_property
    def _by_run(self) -> dict[int, tuple["StoredEvaluation", ...]]:
        out: dict[int, list[StoredEvaluation]] = {}
        for e in self.evaluations:
            out.setdefault(e.run_id, []).append(e)
        return {k: tuple(v) for k, v in out.items()}

    def of_run(self, run_id: int) -> tuple["StoredEvaluation", ...]:
        return self._by_run.get(run_id, ())

    def generations(self, run_id: int) -> dict[int, list["StoredEvaluation"]]:
        out: dict[int, list[StoredEvaluation]] = {}
        for item in sorted(self.of_run(run_id), key=lambda e: (e.generation, e.member)):
            out.setdefault(item.generation, []).append(item)
        return out

    def best(self, run_id: int | None = None, family: str | None = None, variant: str = "") -> "StoredEvaluation | None":
        """As ``Store.best``: the feasible evaluation with the lowest objective (ties: the earliest)."""
        if run_id is not None:
            items = self.of_run(run_id)
        else:
            runs = [r.run_id for r in self.runs if r.variant == variant and (family is None or r.family == family)]
            items = [e for r in runs for e in self.of_run(r)]
        feasible = [e for e in items if e.record.feasible]
        return min(feasible, key=_rank, default=None)

    def status_counts(self) -> dict[str, int]:
        counts: dict[str, int] = {}
        for e in self.evaluations:
            counts[e.record.status] = counts.get(e.record.status, 0) + 1
        return counts


def _rank(e: "StoredEvaluation") -> tuple:
    """SQLite's order of ``ORDER BY objective, eval_id``: a NULL (infinite) objective first."""
    return (math.isfinite(e.record.objective), e.record.objective, e.eval_id)


@dataclass(frozen=True)
class StoredEvaluation:
    eval_id: int
    run_id: int
    generation: int
    member: int
    unit: tuple[float, ...]
    record: Evaluation
    written_at: float = 0.0  # epoch seconds when its generation was stored


def _dumps(value) -> str:
    return json.dumps(value, allow_nan=True)


def _objective(value: float) -> float | None:
    return value if math.isfinite(value) else None


class Store:
    """A campaign database; use as a context manager so the connection always closes."""

    FILE = "campaign.sqlite"

    def __init__(self, path: Path, readonly: bool = False, untouched: bool = False):
        """Connect; ``readonly`` opens with SQLite's mode=ro and keeps TEXT that is not UTF-8 as
        bytes, for the checks to name; ``untouched`` (read-only too) also leaves the folder as
        it is (see ``_untouched``)."""
        self.path = Path(path)
        readonly = readonly or untouched
        query = self._untouched() if untouched else "?mode=ro" if readonly else ""
        uri = "file:" + pathname2url(str(self.path.absolute())) + query
        self.db = sqlite3.connect(uri, uri=True, isolation_level=None, timeout=30)
        self.db.row_factory = sqlite3.Row
        if readonly:
            self.db.text_factory = _decode
        else:
            self.db.execute("PRAGMA journal_mode=WAL")
            self.db.execute("PRAGMA synchronous=NORMAL")
            self.db.executescript(SCHEMA)

    def _untouched(self) -> str:
        """mode=ro, and immutable=1 when no write-ahead log holds anything (no -wal file, or an
        empty one): then nothing newer than the file itself exists, and SQLite creates no -wal
        or -shm file beside it, so reading leaves the folder byte for byte as it was. A store
        with log frames (a campaign running now) is read through the log."""
        wal = Path(f"{self.path}-wal")
        quiet = not wal.exists() or wal.stat().st_size == 0
        return "?mode=ro&immutable=1" if quiet else "?mode=ro"

    @classmethod
    def open_for(cls, folder: Path, config_text: str, config_hash: str, versions: dict, seeds, resume: bool) -> "Store":
        """Open (or create) the store of a campaign, refusing to mix campaigns. An existing store
        is checked read-only first, every row of it before a resume, and opened for writing only
        when it is whole: a damaged store is never written to."""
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
                damage = store.contents(_sizes(config_text)).damage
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
        self.db.close()

    def transaction(self):
        return _Transaction(self.db)

    def _set_meta(self, key: str, value: str) -> None:
        self.db.execute("INSERT OR REPLACE INTO meta (key, value) VALUES (?, ?)", (key, value))

    def set_meta(self, key: str, value: str) -> None:
        with self.transaction():
            self._set_meta(key, value)

    def meta(self, key: str) -> str | None:
        row = self.db.execute("SELECT value FROM meta WHERE key = ?", (key,)).fetchone()
        return None if row is None else row["value"]

    def run_id(self, family: str, seed: int, variant: str = "", torque_scale: float = 1.0) -> int:
        """The run of (family, seed); ``variant`` names an extra run (a Pareto point, whose
        torque-limit factor is ``torque_scale``)."""
        with self.transaction():
            self.db.execute("INSERT OR IGNORE INTO runs (family, seed, variant, torque_scale) VALUES (?, ?, ?, ?)",
                            (family, seed, variant, torque_scale))
        return self.db.execute("SELECT run_id FROM runs WHERE family = ? AND seed = ? AND variant = ?",
                               (family, seed, variant)).fetchone()[0]

    def runs(self, variant: str | None = "") -> list[sqlite3.Row]:
        """The main runs (``variant=""``), the runs of one variant, or all (``None``)."""
        if variant is None:
            return self.db.execute("SELECT * FROM runs ORDER BY run_id").fetchall()
        return self.db.execute("SELECT * FROM runs WHERE variant = ? ORDER BY run_id", (variant,)).fetchall()

    def run(self, run_id: int) -> sqlite3.Row:
        return self.db.execute("SELECT * FROM runs WHERE run_id = ?", (run_id,)).fetchone()

    def write_generation(self, run_id: int, generation: int, units: np.ndarray, records: Iterable[Evaluation]) -> None:
        """All evaluations of one generation, and the run's counters, in one transaction."""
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
        best = self.best(run_id)
        with self.transaction():
            self.db.execute("UPDATE runs SET status = ?, message = ?, best_eval = ?, wall_s = wall_s + ? WHERE run_id = ?",
                            (status, message, best.eval_id if best else None, wall_s, run_id))

    def generations(self, run_id: int) -> dict[int, list[StoredEvaluation]]:
        rows = self.db.execute("SELECT * FROM evaluations WHERE run_id = ? ORDER BY generation, member", (run_id,))
        out: dict[int, list[StoredEvaluation]] = {}
        for row in rows:
            out.setdefault(row["generation"], []).append(self._stored(row))
        return out

    def evaluations(self, run_id: int | None = None) -> list[StoredEvaluation]:
        query = "SELECT * FROM evaluations" + (" WHERE run_id = ?" if run_id is not None else "") + " ORDER BY eval_id"
        return [self._stored(r) for r in self.db.execute(query, () if run_id is None else (run_id,))]

    def best(self, run_id: int | None = None, family: str | None = None, variant: str = "") -> StoredEvaluation | None:
        """The feasible evaluation with the lowest objective (ties: the earliest), of one run or
        of a family's runs of one variant (the main runs by default)."""
        query = ("SELECT e.* FROM evaluations e JOIN runs r ON e.run_id = r.run_id WHERE e.feasible = 1"
                 + (" AND e.run_id = ?" if run_id is not None else " AND r.variant = ?")
                 + (" AND r.family = ?" if family else "") + " ORDER BY e.objective, e.eval_id LIMIT 1")
        args = tuple(a for a in ((run_id if run_id is not None else variant), family) if a is not None)
        row = self.db.execute(query, args).fetchone()
        return None if row is None else self._stored(row)

    def exported(self, family: str) -> StoredEvaluation | None:
        """The design exported as a family's best: the finalist its certificate record names
        (the best that meets the requirement), else the best feasible one."""
        row = self.db.execute("SELECT eval_id FROM certificates WHERE family = ?", (family,)).fetchone()
        if row is not None and row["eval_id"] is not None:
            found = self.db.execute("SELECT * FROM evaluations WHERE eval_id = ?", (row["eval_id"],)).fetchone()
            if found is not None:
                return self._stored(found)
        return self.best(family=family)

    def ranked(self, family: str, limit: int, variant: str = "") -> list[StoredEvaluation]:
        """A family's ``limit`` best feasible evaluations of one variant, best first (the order
        of ``best``): the finalists a requirement checked only at the end is tried on."""
        rows = self.db.execute(
            "SELECT e.* FROM evaluations e JOIN runs r ON e.run_id = r.run_id WHERE e.feasible = 1 AND r.variant = ? "
            "AND r.family = ? ORDER BY e.objective, e.eval_id LIMIT ?", (variant, family, limit)).fetchall()
        return [self._stored(row) for row in rows]

    def status_counts(self) -> dict[str, int]:
        return {r["status"]: r["n"] for r in self.db.execute("SELECT status, COUNT(*) AS n FROM evaluations GROUP BY status")}

    def set_baseline(self, family: str, source: str, record: Evaluation) -> None:
        with self.transaction():
            self.db.execute("INSERT OR REPLACE INTO baselines VALUES (?, ?, ?)", (family, source, _dumps(_record_dict(record))))

    def baselines(self) -> dict[str, tuple[str, Evaluation]]:
        return {r["family"]: (r["source"], _record(json.loads(r["record"]))) for r in self.db.execute("SELECT * FROM baselines")}

    def set_certificate(self, family: str, eval_id: int | None, certificate: dict) -> None:
        with self.transaction():
            self.db.execute("INSERT OR REPLACE INTO certificates VALUES (?, ?, ?)", (family, eval_id, _dumps(certificate)))

    def certificates(self) -> dict[str, dict]:
        return {r["family"]: json.loads(r["certificate"]) for r in self.db.execute("SELECT * FROM certificates")}

    def set_check(self, family: str, design: str, check: str, position: int, record: Evaluation) -> None:
        with self.transaction():
            self.db.execute("INSERT OR REPLACE INTO checks VALUES (?, ?, ?, ?, ?)",
                            (family, design, check, position, _dumps(_record_dict(record))))

    def checks(self) -> list[tuple[str, str, str, Evaluation]]:
        """(family, design, check name, record), in the campaign file's order of checks."""
        try:
            rows = self.db.execute("SELECT * FROM checks ORDER BY family, design, position").fetchall()
        except sqlite3.OperationalError:  # a store written before checks existed
            return []
        return [(r["family"], r["design"], r["check_name"], _record(json.loads(r["record"]))) for r in rows]

    def contents(self, sizes: Mapping[str, int] | None = None) -> Contents:
        """Every row, each field checked (best on a read-only store): a damaged row is left out
        and named in ``Contents.damage``, so a reader can use what is intact. With ``sizes``
        (family -> parameter count, from the campaign), a run of another family and a design
        with another parameter count are damage too."""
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
        return Contents(meta, runs, evaluations, baselines, certificates, checks, problems.damage())

    def _read(self, table: str, problems: _Problems) -> list[dict]:
        """The intact rows of ``table`` as {field: value read} (see ``READ``)."""
        order, fields, label = READ[table]
        return _checked_rows(self._rows(table, order), fields, table, label, problems)

    def _rows(self, table: str, order: str) -> list[sqlite3.Row]:
        try:
            return self.db.execute(f"SELECT * FROM {table} ORDER BY {order}").fetchall()
        except sqlite3.OperationalError:  # the checks table of a store written before checks existed
            if table == "checks":
                return []
            raise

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

    @staticmethod
    def _stored(row: sqlite3.Row) -> StoredEvaluation:
        objective = row["objective"]
        record = Evaluation(
            theta=tuple(json.loads(row["params"])), objective=math.inf if objective is None else objective,
            violation=row["violation"], feasible=bool(row["feasible"]), status=row["status"],
            constraints=json.loads(row["constraints"]), metrics=json.loads(row["metrics"]), wall_ms=row["wall_ms"])
        return StoredEvaluation(row["eval_id"], row["run_id"], row["generation"], row["member"],
                                tuple(json.loads(row["unit"])), record,
                                row["written_at"] if "written_at" in row.keys() else 0.0)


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
}


def _known_family(run: RunRow, sizes: Mapping[str, int] | None, problems: _Problems) -> bool:
    if sizes is None or run.family in sizes:
        return True
    problems.add("runs", "family", f"run_id {run.run_id}", f"a family of the campaign ({', '.join(sizes)})",
                 run.family)
    return False


def _sizes(config_text: str) -> dict[str, int]:
    """family -> parameter count, of the campaign whose text is ``config_text``."""
    import tomllib

    from .spec import parse_campaign

    campaign = parse_campaign(tomllib.loads(config_text), config_text, Path("campaign.toml"), load_baselines=False)
    return {f.name: f.family.n_params for f in campaign.families}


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


TABLES = {  # the columns every reader relies on (checks may be missing: stores from before checks)
    "meta": ("key", "value"),
    "runs": tuple(RUN_FIELDS),
    "evaluations": tuple(f for f in EVALUATION_FIELDS if f != "written_at"),  # older stores lack written_at
    "baselines": tuple(BASELINE_FIELDS),
    "certificates": tuple(CERTIFICATE_FIELDS),
}


def open_checked(path: Path) -> Store:
    """``path`` opened read-only once it is shown to be a whole campaign store: a readable
    SQLite file that passes SQLite's own check, with the campaign's tables and columns and a
    config text that matches its hash. Anything else is ``StoreDamaged``; a file the machine
    will not let us read is an ``EnvironmentFault``."""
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
    # own SHA-256 (stores written before 0.3 have only config_hash, then the text's)
    key = "config_text_sha256" if store.meta("config_text_sha256") is not None else "config_hash"
    expected = store.meta(key)
    if hashlib.sha256(text.encode()).hexdigest() != expected:
        raise StoreDamaged(store.path, "meta.config_text", f"the text whose SHA-256 is meta.{key} "
                           f"({shorten(str(expected), 12)})", "a text with another hash (the config was changed)", then)


def open_existing(folder: Path) -> Store:
    """Open a run folder's store read-only (reports), checked (see ``open_checked``); a folder
    without one is a clear error."""
    path = Path(folder) / Store.FILE
    if not path.exists() and not path.is_symlink():
        raise ConfigError("RUN_DIR", f"a campaign output folder (one holding {Store.FILE})", str(folder))
    return open_checked(path)
