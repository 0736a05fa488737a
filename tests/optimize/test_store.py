"""The campaign store read back: a whole store reads as SQL ranks it, a damaged one is named
(table, field, rows) and never written to, whichever way it is opened."""
from __future__ import annotations

import hashlib
import sqlite3
from pathlib import Path

import numpy as np
import pytest

from gainbench.optimize.evaluate import Evaluation
from gainbench.optimize.results import load_results
from gainbench.optimize.spec import load_campaign
from gainbench.optimize.store import Store, StoreDamaged, StoreError, open_existing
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
