"""The campaign store read back: a whole store reads as SQL ranks it, a damaged one is named
(table, field, rows) and never written to, whichever way it is opened."""
from __future__ import annotations

import hashlib
import math
import shutil
import sqlite3
import sys
from pathlib import Path

import numpy as np
import pytest

from gainbench.optimize.evaluate import Evaluation
from gainbench.optimize.results import load_results
from gainbench.optimize.spec import load_campaign
from gainbench.cli import main
from gainbench.optimize.store import MIGRATIONS, SCHEMA_VERSION, Store, StoreDamaged, StoreError, open_existing
from gainbench.sim.errors import ConfigError

from support.campaign_files import small_campaign_text

SIZES = {"linear_pd": 4, "paper_nonlinear": 10}


def _record(theta, objective: float, feasible: bool = True, status: str = "ok") -> Evaluation:
    return Evaluation(tuple(float(t) for t in theta), objective, 0.0 if feasible else 1.5, feasible, status,
                      {"kd_over_delta_C": 1.0, "scope": "global"},
                      {"ise": objective, "tail": 0.1, "peak_torque": [10.0, 5.0]} if feasible else {}, 1.0)


@pytest.fixture
def campaign(tmp_path):
    path = tmp_path / "small.toml"
    path.write_text(small_campaign_text(budget=16))
    return load_campaign(path)


def build(campaign, folder: Path, finished: bool = True) -> Path:
    """A store as a finished small campaign leaves it, written directly (no simulation): two
    generations of four per run, one baseline, certificate and check per family."""
    rng = np.random.default_rng(0)
    with Store.open_for(folder, campaign.text, campaign.config_hash, {"gainbench": "test"}, campaign.seeds,
                        False, sizes=SIZES) as store:
        for family, size in SIZES.items():
            for seed in campaign.seeds:
                run = store.run_id(family, seed)
                for generation in range(2):
                    units = rng.uniform(size=(4, size))
                    records = [_record(1 + 100 * u, float(1 + u.sum()), feasible=bool(i % 2), status="ok" if i % 2
                                       else "uncertified") for i, u in enumerate(units)]
                    store.write_generation(run, generation, units, records)
                store.finish_run(run, "done", "budget used", 0.1)
            best = store.best(family=family)
            store.set_baseline(family, f"paper_{family}", _record(np.ones(size), 5.0))
            store.set_certificate(family, best.eval_id, {"verdict": "proved", "scope": "global", "mu": 0.1, "r": 2.0,
                                                         "damping_margin": 0.5, "requirement": "none"})
            store.set_check(family, "best", "1 kHz", 0, _record(best.record.theta, 1.5))
            store.set_design_certificates(family, "best", best.record.theta,
                                          [(mode, {"verdict": "proved", "scope": "global"}) for mode in ("paper", "tight")])
        if finished:
            store.set_meta("finished_at", "1700000000.0")
    return folder / Store.FILE


def files(folder: Path) -> dict[str, bytes]:
    return {p.name: p.read_bytes() for p in sorted(folder.iterdir()) if p.is_file()}


def sql(path: Path, statement: str, *args) -> None:
    with sqlite3.connect(path) as con:
        con.execute(statement, args)
    con.close()


# -- a whole store ---------------------------------------------------------------------------

def test_a_whole_store_reads_back_as_sql_ranks_it(campaign, tmp_path):
    path = build(campaign, tmp_path / "out")
    with open_existing(tmp_path / "out") as store:
        contents = store.contents()
        assert contents.damage == ()
        assert len(contents.evaluations) == 2 * 2 * 8 and len(contents.runs) == 4
        for run in contents.runs:
            assert contents.best(run_id=run.run_id) == store.best(run_id=run.run_id)
        for family in SIZES:
            assert contents.best(family=family) == store.best(family=family)
        assert contents.status_counts() == {"ok": 16, "uncertified": 16}
        assert [(f, d, c) for f, d, c, _ in contents.checks] == [(f, "best", "1 kHz") for f in SIZES]
        assert {f: source for f, (source, _) in contents.baselines.items()} == {f: f"paper_{f}" for f in SIZES}
        assert contents.certificates["linear_pd"]["verdict"] == "proved"
    result = load_results(path.parent)
    assert result.damage == () and result.complete and not any("DAMAGED" in n for n in result.notes)
    assert result.best["linear_pd"].certificate["verdict"] == "proved"
    assert {f: list(b.certificates) for f, b in result.best.items()} == {f: ["paper", "tight"] for f in SIZES}


def test_a_folder_with_uri_characters_in_its_name_is_read_and_written(campaign, tmp_path):
    folder = tmp_path / "run #1 ?x=%20"
    build(campaign, folder, finished=False)
    assert load_results(folder).folder == folder
    with Store.open_for(folder, campaign.text, campaign.config_hash, {}, campaign.seeds, True, sizes=SIZES) as store:
        store.set_meta("finished_at", "1.0")
    assert not (tmp_path / "run ").exists()


# -- damaged fields: named, left out, the rest read, nothing written -------------------------

FIELD_DAMAGE = [  # (table, field, SQL that damages it, the row named)
    ("evaluations", "params", "UPDATE evaluations SET params = '[1.0, ' WHERE eval_id = 2", "eval_id 2"),
    ("evaluations", "params", "UPDATE evaluations SET params = '[\"a\", 1]' WHERE eval_id = 2", "eval_id 2"),
    ("evaluations", "params", "UPDATE evaluations SET params = CAST(X'FF5B315D' AS TEXT) WHERE eval_id = 2",
     "eval_id 2"),
    ("evaluations", "params", "UPDATE evaluations SET params = '[1.0, 2.0]' WHERE eval_id = 2", "eval_id 2"),
    ("evaluations", "unit", "UPDATE evaluations SET unit = X'00FF' WHERE eval_id = 3", "eval_id 3"),
    ("evaluations", "constraints", "UPDATE evaluations SET constraints = '[]' WHERE eval_id = 4", "eval_id 4"),
    ("evaluations", "metrics", "UPDATE evaluations SET metrics = '{\"ise\": \"low\"}' WHERE eval_id = 2", "eval_id 2"),
    ("evaluations", "metrics", "UPDATE evaluations SET metrics = 'NaN' WHERE eval_id = 2", "eval_id 2"),
    ("evaluations", "feasible", "UPDATE evaluations SET feasible = 'yes' WHERE eval_id = 2", "eval_id 2"),
    ("evaluations", "objective", "UPDATE evaluations SET objective = 'x' WHERE eval_id = 2", "eval_id 2"),
    ("evaluations", "objective", "UPDATE evaluations SET objective = 9e999 WHERE eval_id = 2", "eval_id 2"),
    ("evaluations", "run_id", "UPDATE evaluations SET run_id = 99 WHERE eval_id = 2", "eval_id 2"),
    ("runs", "seed", "UPDATE runs SET seed = 'one' WHERE run_id = 1", "run_id 1"),
    ("runs", "torque_scale", "UPDATE runs SET torque_scale = -1 WHERE run_id = 1", "run_id 1"),
    ("runs", "family", "UPDATE runs SET family = 'nonesuch' WHERE run_id = 1", "run_id 1"),
    ("baselines", "record", "UPDATE baselines SET record = '{\"theta\": [1]}' WHERE family = 'linear_pd'",
     "family 'linear_pd'"),
    ("baselines", "record", "UPDATE baselines SET record = replace(record, '[1.0, 1.0, 1.0, 1.0]', '[1.0]') "
                            "WHERE family = 'linear_pd'", "family 'linear_pd'"),
    ("certificates", "certificate", "UPDATE certificates SET certificate = '{\"mu\": \"fast\"}' WHERE family = 'linear_pd'",
     "family 'linear_pd'"),
    ("checks", "record", "UPDATE checks SET record = 'null' WHERE family = 'paper_nonlinear'", "paper_nonlinear"),
    ("design_certificates", "certificate", "UPDATE design_certificates SET certificate = '{\"verdict\": 1}' "
     "WHERE family = 'linear_pd' AND mode = 'tight'", "'linear_pd'/'best'/'tight'"),
    ("design_certificates", "theta", "UPDATE design_certificates SET theta = '[1.0,' WHERE family = 'linear_pd' "
     "AND mode = 'paper'", "'linear_pd'/'best'/'paper'"),
    ("meta", "versions", "UPDATE meta SET value = '{oops' WHERE key = 'versions'", "versions"),
    ("meta", "budget_cap", "INSERT INTO meta VALUES ('budget_cap', '-3')", "budget_cap"),
    ("meta", "requirements", "INSERT INTO meta VALUES ('requirements', '[')", "requirements"),
]


@pytest.mark.parametrize("table, field, statement, row", FIELD_DAMAGE,
                         ids=[f"{t}.{f}:{s[:40]}" for t, f, s, _ in FIELD_DAMAGE])
def test_a_damaged_field_is_named_left_out_and_never_written(campaign, tmp_path, table, field, statement, row):
    path = build(campaign, tmp_path / "out")
    sql(path, statement)
    before = files(path.parent)
    with pytest.raises(StoreDamaged) as err:  # read whole: refused, naming the field and the row
        load_results(path.parent)
    message = str(err.value)
    assert message.startswith(f"{path}: {table}.{field}: expected ") and row in message, message
    assert "left unchanged" in message and f"gainbench report {path.parent}" in message
    partial = load_results(path.parent, partial=True)  # read for a report: the intact parts
    (damage,) = [d for d in partial.damage if d.key == f"{table}.{field}"]
    assert any(row in r for r in damage.rows) and len(damage.rows) == 1
    assert partial.notes[0].startswith(f"DAMAGED store, left out: {table}.{field} of 1 of ")
    if table == "evaluations":
        assert sum(r.evaluations for r in partial.runs) == 32 and len(partial.status_counts) == 2
        assert sum(partial.status_counts.values()) == 31
    with pytest.raises(StoreDamaged, match="cannot be resumed"):
        Store.open_for(path.parent, campaign.text, campaign.config_hash, {}, campaign.seeds, True, sizes=SIZES)
    assert files(path.parent) == before


def test_the_best_design_of_a_damaged_store_is_the_best_intact_one(campaign, tmp_path):
    path = build(campaign, tmp_path / "out")
    with open_existing(path.parent) as store:
        best = store.best(family="linear_pd")
    sql(path, "UPDATE evaluations SET metrics = '{' WHERE eval_id = ?", best.eval_id)
    with sqlite3.connect(path) as con:
        (runner_up,) = con.execute(
            "SELECT e.eval_id FROM evaluations e JOIN runs r USING (run_id) WHERE r.family = 'linear_pd' AND "
            "e.feasible = 1 AND e.eval_id != ? ORDER BY e.objective, e.eval_id LIMIT 1", (best.eval_id,)).fetchone()
    con.close()
    partial = load_results(path.parent, partial=True)
    assert partial.best["linear_pd"].stored.eval_id == runner_up != best.eval_id
    assert any("best of the intact evaluations" in n for n in partial.notes)


# -- damaged files: nothing can be read, nothing is written ----------------------------------

def _truncate(path: Path) -> None:
    path.write_bytes(path.read_bytes()[: path.stat().st_size // 2])


def _scramble(path: Path) -> None:
    data = bytearray(path.read_bytes())
    data[4096:12288] = np.random.default_rng(1).integers(0, 256, 8192, dtype=np.uint8).tobytes()
    path.write_bytes(bytes(data))


def _other_config(path: Path) -> None:
    sql(path, "UPDATE meta SET value = value || '\n# edited' WHERE key = 'config_text'")


def _broken_config(path: Path) -> None:
    text = "name = [broken"
    sql(path, "UPDATE meta SET value = ? WHERE key = 'config_text'", text)
    digest = hashlib.sha256(text.encode()).hexdigest()
    sql(path, "UPDATE meta SET value = ? WHERE key IN ('config_hash', 'config_text_sha256')", digest)


FILE_DAMAGE = {  # how the file is damaged -> (what does it, the key the error names)
    "not a database": (lambda p: p.write_bytes(b"SQLite format 2\0" + b"x" * 5000), "(file)"),
    "truncated": (_truncate, "(file)"),
    "scrambled pages": (_scramble, "(file)"),
    "empty": (lambda p: p.write_bytes(b""), "(file)"),
    "no runs table": (lambda p: sql(p, "DROP TABLE runs"), "runs"),
    "no params column": (lambda p: sql(p, "ALTER TABLE evaluations DROP COLUMN params"), "evaluations.params"),
    "config edited": (_other_config, "meta.config_text"),
    "config not a campaign": (_broken_config, "meta.config_text"),
    "never initialised": (lambda p: sql(p, "DELETE FROM meta"), "meta.config_hash"),
}


@pytest.mark.parametrize("how", sorted(FILE_DAMAGE))
def test_a_damaged_file_is_refused_by_every_reader_and_left_as_it_is(campaign, tmp_path, how):
    path = build(campaign, tmp_path / "out", finished=False)
    damage, key = FILE_DAMAGE[how]
    damage(path)
    before = files(path.parent)
    readers = [lambda: load_results(path.parent), lambda: load_results(path.parent, partial=True)]
    writers = [lambda: Store.open_for(path.parent, campaign.text, campaign.config_hash, {}, campaign.seeds, resume,
                                      sizes=SIZES)
               for resume in (True, False)]
    for read in readers + writers:
        if how == "config not a campaign" and read in writers:  # its hash is another text's
            with pytest.raises(StoreError, match="holds a different campaign"):
                read()
            continue
        with pytest.raises(StoreDamaged) as err:
            read()
        assert str(err.value).startswith(f"{path}: {key}: expected "), str(err.value)
        assert "\n" not in str(err.value)
    assert files(path.parent) == before


def test_a_directory_in_place_of_the_store_is_named_as_such(campaign, tmp_path):
    (tmp_path / "out" / Store.FILE).mkdir(parents=True)
    for read in (lambda: load_results(tmp_path / "out"), lambda: open_existing(tmp_path / "out"),
                 lambda: Store.open_for(tmp_path / "out", campaign.text, campaign.config_hash, {}, campaign.seeds, True,
                                          sizes=SIZES)):
        with pytest.raises(StoreDamaged, match="expected the campaign store file, got a directory"):
            read()
    assert list((tmp_path / "out" / Store.FILE).iterdir()) == []


def test_a_whole_store_of_another_campaign_or_not_resumed_is_refused_unchanged(campaign, tmp_path):
    path = build(campaign, tmp_path / "out", finished=False)
    before = files(path.parent)
    with pytest.raises(StoreError, match="different campaign"):
        Store.open_for(path.parent, campaign.text + "#", "0" * 64, {}, campaign.seeds, True, sizes=SIZES)
    with pytest.raises(StoreError, match="--resume"):
        Store.open_for(path.parent, campaign.text, campaign.config_hash, {}, campaign.seeds, False, sizes=SIZES)
    assert files(path.parent) == before
    with Store.open_for(path.parent, campaign.text, campaign.config_hash, {}, campaign.seeds, True, sizes=SIZES) as store:
        assert len(store.runs()) == 4  # a whole store resumes


def test_a_folder_or_file_that_is_no_campaign_is_a_clear_error(tmp_path):
    with pytest.raises(ConfigError, match="RUN_DIR: expected a campaign output folder"):
        load_results(tmp_path)
    (tmp_path / Store.FILE).write_bytes(b"")
    with pytest.raises(ConfigError, match="not the file itself"):
        load_results(tmp_path / Store.FILE)
    with pytest.raises(ConfigError, match="RUN_DIR: expected a campaign output folder"):
        load_results(tmp_path / "missing")


# -- schema versions: every older layout read the same, upgraded only when written ----------

FIXTURES = Path(__file__).resolve().parent / "fixtures"
sys.path.insert(0, str(FIXTURES))
import make_fixtures  # noqa: E402

LAYOUTS = sorted(make_fixtures.LAYOUTS)


def _fixture(tmp_path: Path, name: str) -> Path:
    """A copy of one committed fixture as a run folder's store."""
    folder = tmp_path / name
    folder.mkdir()
    shutil.copyfile(FIXTURES / f"{name}.sqlite", folder / Store.FILE)
    return folder


def _read(folder: Path) -> tuple:
    """What a reader gets from a store: runs, evaluations, best, baseline, certificate, checks."""
    result = load_results(folder)
    run = result.runs[0]
    evaluations = [(e.eval_id, e.generation, e.member, e.unit, e.record, e.written_at) for e in _evaluations(folder)]
    return ((run.family, run.seed, run.status, run.evaluations, run.generations, run.best.eval_id),
            evaluations, result.best["linear_pd"].stored.eval_id, result.best["linear_pd"].certificate,
            result.baselines["linear_pd"], result.checks, result.damage, result.complete)


def _evaluations(folder: Path) -> list:
    with open_existing(folder) as store:
        return list(store.contents().evaluations)


def _dump(path: Path) -> list[str]:
    with sqlite3.connect(path) as con:
        lines = list(con.iterdump()) + [f"user_version {con.execute('PRAGMA user_version').fetchone()[0]}"]
    con.close()
    return lines


@pytest.mark.parametrize("name", LAYOUTS)
def test_the_committed_fixtures_are_what_the_script_writes(tmp_path, name):
    assert _dump(make_fixtures.build(name, tmp_path)) == _dump(FIXTURES / f"{name}.sqlite")


@pytest.mark.parametrize("name", LAYOUTS)
def test_an_older_store_is_read_as_written_and_left_byte_for_byte(tmp_path, name):
    folder = _fixture(tmp_path, name)
    before = files(folder)
    with Store(folder / Store.FILE, readonly=True) as store:
        assert store.version == SCHEMA_VERSION  # read through the upgraded copy
        assert store.best(family="linear_pd").eval_id == 3  # 0.0098 twice: the earlier one
    run, evaluations, best, certificate, baseline, checks, damage, complete = _read(folder)
    assert files(folder) == before  # nothing written, no -wal or -shm file made
    assert run == ("linear_pd", 1, "done", 4, 2, 3) and best == 3 and damage == () and complete
    assert certificate == make_fixtures.CERTIFICATE and baseline.theta == tuple(make_fixtures.BASELINE["theta"])
    rows = make_fixtures.EVALUATION_ROWS
    assert [(e[1], e[2], list(e[3]), list(e[4].theta)) for e in evaluations] == [r[:4] for r in rows]
    assert [e[4].objective for e in evaluations] == [0.0123, math.inf, 0.0098, 0.0098]
    written_at = make_fixtures.LAYOUTS[name][2]
    assert [e[5] for e in evaluations] == ([1765706400.0, 1765706400.0, 1765706410.0, 1765706410.0] if written_at
                                           else [0.0] * 4)
    has_checks = make_fixtures.LAYOUTS[name][1]
    assert [(f, d, c, r.objective) for f, d, c, r in checks] == ([("linear_pd", "best", "1 kHz", 0.0131)]
                                                                  if has_checks else [])
    with sqlite3.connect(folder / Store.FILE) as con:
        assert con.execute("PRAGMA user_version").fetchone()[0] == make_fixtures.LAYOUTS[name][0]
    con.close()


@pytest.mark.parametrize("name", LAYOUTS)
def test_an_older_store_is_upgraded_in_place_when_opened_for_writing(tmp_path, name):
    folder = _fixture(tmp_path, name)
    read_before = _read(folder)
    config_hash = make_fixtures.CONFIG_HASH if make_fixtures.LAYOUTS[name][3] else make_fixtures.TEXT_SHA256
    with Store.open_for(folder, make_fixtures.CONFIG_TEXT, config_hash, {}, [1], True,
                        sizes={"linear_pd": 4}) as store:
        assert store.version == SCHEMA_VERSION
        columns = {r[1] for r in store.db.execute("PRAGMA table_info(evaluations)")}
        assert "written_at" in columns and {"checks", "design_certificates"} <= _tables(store)
        assert store.meta("config_text_sha256") == make_fixtures.TEXT_SHA256
        store.set_design_certificates("linear_pd", "baseline", make_fixtures.BASELINE["theta"],
                                      [("paper", {"verdict": "proved", "scope": "global"})])
    with sqlite3.connect(folder / Store.FILE) as con:
        assert con.execute("PRAGMA user_version").fetchone()[0] == SCHEMA_VERSION
    con.close()
    assert _read(folder) == read_before  # the same contents, now read without a copy
    assert load_results(folder).outcome("linear_pd").baseline_certificates == {
        "paper": {"verdict": "proved", "scope": "global"}}
    before = files(folder)
    Store(folder / Store.FILE).close()  # the latest version: a writable open changes nothing
    assert files(folder).keys() >= before.keys()
    assert _dump(folder / Store.FILE) == _dump_of(before[Store.FILE], tmp_path)


def _dump_of(data: bytes, tmp_path: Path) -> list[str]:
    path = tmp_path / "copy.sqlite"
    path.write_bytes(data)
    return _dump(path)


def _tables(store: Store) -> set[str]:
    return {r[0] for r in store.db.execute("SELECT name FROM sqlite_master WHERE type = 'table'")}


def test_the_migrations_take_a_store_one_version_at_a_time():
    assert SCHEMA_VERSION == len(MIGRATIONS) == 2
    db = sqlite3.connect(":memory:", isolation_level=None)
    db.executescript(make_fixtures.RUNS + make_fixtures.EVALUATIONS.format(written_at="") + make_fixtures.OTHERS)
    MIGRATIONS[0](db)
    assert "checks" in {r[0] for r in db.execute("SELECT name FROM sqlite_master")}
    MIGRATIONS[0](db)  # a store that already has what version 1 adds is left as it is
    MIGRATIONS[1](db)
    assert "design_certificates" in {r[0] for r in db.execute("SELECT name FROM sqlite_master")}


def test_a_new_store_is_written_at_the_latest_version(campaign, tmp_path):
    path = build(campaign, tmp_path / "out")
    with sqlite3.connect(path) as con:
        assert con.execute("PRAGMA user_version").fetchone()[0] == SCHEMA_VERSION
    con.close()


def test_a_store_newer_than_the_code_is_refused_and_left_as_it_is(campaign, tmp_path, capsys):
    folder = _fixture(tmp_path, "v1")
    sql(folder / Store.FILE, f"PRAGMA user_version = {SCHEMA_VERSION + 1}")
    before = files(folder)
    expected = f"{folder / Store.FILE}: the campaign store has schema version {SCHEMA_VERSION + 1}, newer than"
    readers = [lambda: load_results(folder), lambda: load_results(folder, partial=True),
               lambda: Store(folder / Store.FILE, readonly=True),
               lambda: Store.open_for(folder, make_fixtures.CONFIG_TEXT, make_fixtures.CONFIG_HASH, {}, [1], True,
                                      sizes={"linear_pd": 4})]
    for read in readers:
        with pytest.raises(StoreError) as err:
            read()
        assert str(err.value).startswith(expected) and "\n" not in str(err.value), str(err.value)
    assert main(["report", str(folder), "-o", str(tmp_path / "r.pdf")]) == 2
    err = capsys.readouterr().err
    assert len(err.splitlines()) == 1 and expected in err
    assert files(folder) == before and not (tmp_path / "r.pdf").exists()


def test_contents_ranks_as_sql_does_with_ties_and_infinite_objectives(campaign, tmp_path):
    """One order: ``Contents.best`` and ``Store.best`` / ``ranked`` agree on ties (the earliest)
    and put an infinite objective (stored NULL) first, as SQLite sorts it."""
    path = build(campaign, tmp_path / "out")
    sql(path, "UPDATE evaluations SET objective = 2.0 WHERE feasible = 1")  # every feasible design ties
    with open_existing(path.parent) as store:
        contents = store.contents()
        for family in SIZES:
            assert contents.best(family=family) == store.best(family=family) == store.ranked(family, 1)[0]
            assert store.best(family=family).eval_id == min(e.eval_id for e in contents.evaluations
                                                             if e.record.feasible and e.run_id in
                                                             {r.run_id for r in contents.runs if r.family == family})
    sql(path, "UPDATE evaluations SET objective = NULL WHERE eval_id = (SELECT MAX(eval_id) FROM evaluations "
              "WHERE feasible = 1)")
    with open_existing(path.parent) as store:
        contents = store.contents()
        assert [contents.best(run_id=r.run_id) for r in contents.runs] == [store.best(run_id=r.run_id)
                                                                           for r in contents.runs]
        assert math.isinf(store.best(family="paper_nonlinear").record.objective)
