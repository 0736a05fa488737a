"""The campaign store: one SQLite database (WAL mode) in the output folder, one writer.

It holds the campaign's config text and hash, package versions and seeds, the runs, every
evaluation (written a generation at a time, in one transaction, so a killed campaign leaves
whole generations only), the baselines and the certificates of the best designs.
"""
from __future__ import annotations

import json
import math
import sqlite3
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Iterable

import numpy as np

from ..sim.errors import ConfigError, GainbenchError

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

    def __init__(self, path: Path, readonly: bool = False):
        self.path = Path(path)
        uri = f"file:{self.path}?mode=ro" if readonly else f"file:{self.path}"
        self.db = sqlite3.connect(uri, uri=True, isolation_level=None, timeout=30)
        self.db.row_factory = sqlite3.Row
        if not readonly:
            self.db.execute("PRAGMA journal_mode=WAL")
            self.db.execute("PRAGMA synchronous=NORMAL")
            self.db.executescript(SCHEMA)

    @classmethod
    def open_for(cls, folder: Path, config_text: str, config_hash: str, versions: dict, seeds, resume: bool) -> "Store":
        """Open (or create) the store of a campaign, refusing to mix campaigns."""
        folder = Path(folder)
        path = folder / cls.FILE
        if path.exists():
            store = cls(path)
            stored = store.meta("config_hash")
            if stored is None:
                store.close()
                raise StoreError(f"{path}: not a gainbench campaign store (no config hash)")
            if stored != config_hash:
                store.close()
                raise StoreError(f"{folder}: holds a different campaign (config hash {stored[:12]}, this one "
                                 f"{config_hash[:12]}); use another --out")
            if not resume:
                store.close()
                raise StoreError(f"{folder}: already holds this campaign; continue it with --resume or use another --out")
            return store
        if folder.exists() and any(p.name != LOCK_FILE for p in folder.iterdir()):
            raise StoreError(f"{folder}: is not empty and holds no campaign store; use another --out")
        folder.mkdir(parents=True, exist_ok=True)
        store = cls(path)
        with store.transaction():
            store._set_meta("config_text", config_text)
            store._set_meta("config_hash", config_hash)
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


def open_existing(folder: Path) -> Store:
    """Open a run folder's store read-only (reports); a folder without one is a clear error."""
    path = Path(folder) / Store.FILE
    if not path.exists():
        raise ConfigError("RUN_DIR", f"a campaign output folder holding {Store.FILE}", str(folder))
    try:
        store = Store(path, readonly=True)
        store.meta("config_hash")
    except sqlite3.DatabaseError as exc:
        raise ConfigError("RUN_DIR", f"a readable campaign store ({exc})", str(path)) from None
    return store
