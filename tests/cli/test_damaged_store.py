"""A damaged campaign store through the command line: `run --resume` and `report` exit 2 with one
line naming the store and the damaged table/field, never a traceback, and leave every stored
byte as it was; `report` still writes the intact parts of a store whose rows are damaged."""
from __future__ import annotations

import hashlib
import shutil
import sqlite3
from pathlib import Path

import pypdfium2 as pdfium
import pytest

from gainbench.optimize.lock import LOCK_FILE
from gainbench.cli import main
from gainbench.optimize.store import Store

from support.campaign_files import small_campaign_text


@pytest.fixture(scope="module")
def campaign(tmp_path_factory):
    """A small finished campaign (16 evaluations per run: linear_pd finds a certified design)
    and a copy of it stopped half-way."""
    folder = tmp_path_factory.mktemp("damaged")
    file = folder / "small.toml"
    file.write_text(small_campaign_text(budget=16))
    finished = folder / "finished"
    assert main(["run", str(file), "--out", str(finished), "--workers", "1", "--quiet", "--no-report"]) == 0
    unfinished = folder / "unfinished"
    shutil.copytree(finished, unfinished)
    _sql(unfinished / Store.FILE, "DELETE FROM meta WHERE key = 'finished_at'")
    _sql(unfinished / Store.FILE, "UPDATE runs SET status = 'running' WHERE run_id = 4")
    return file, finished, unfinished


def _sql(path: Path, statement: str, *args) -> None:
    with sqlite3.connect(path) as con:
        con.execute(statement, args)
    con.close()


def _files(folder: Path) -> dict[str, str]:
    """Every stored file's digest; the coordinator lock records who last held it, and is no data."""
    return {p.name: hashlib.sha256(p.read_bytes()).hexdigest() for p in sorted(folder.iterdir())
            if p.is_file() and p.name != LOCK_FILE}


def _store_directory(path: Path) -> None:
    path.unlink()
    path.mkdir()


ROW_DAMAGE = {  # name -> (SQL, the key the error names)
    "evaluations.params": ("UPDATE evaluations SET params = '[1.0,' WHERE eval_id = 3", "evaluations.params"),
    "evaluations.metrics": ("UPDATE evaluations SET metrics = X'FFFE' WHERE eval_id = 5", "evaluations.metrics"),
    "baselines.record": ("UPDATE baselines SET record = '{}' WHERE family = 'linear_pd'", "baselines.record"),
    "certificates.certificate": ("UPDATE certificates SET certificate = 'null'", "certificates.certificate"),
    "meta.versions": ("UPDATE meta SET value = '[' WHERE key = 'versions'", "meta.versions"),
}
FILE_DAMAGE = {  # name -> (what damages campaign.sqlite, the key the error names)
    "not a database": (lambda p: p.write_bytes(b"this is not a database\n" * 300), "(file)"),
    "truncated": (lambda p: p.write_bytes(p.read_bytes()[:5000]), "(file)"),
    "meta.config_text": (lambda p: _sql(p, "UPDATE meta SET value = 'name = 1' WHERE key = 'config_text'"),
                         "meta.config_text"),
    "no evaluations table": (lambda p: _sql(p, "DROP TABLE evaluations"), "evaluations"),
    "a directory": (_store_directory, "(file)"),
}


def _damaged_copy(tmp_path: Path, source: Path, how: str) -> tuple[Path, str]:
    folder = tmp_path / "out"
    shutil.copytree(source, folder)
    path = folder / Store.FILE
    if how in ROW_DAMAGE:
        statement, key = ROW_DAMAGE[how]
        _sql(path, statement)
    else:
        damage, key = FILE_DAMAGE[how]
        damage(path)
    return folder, key


def _one_error_line(capsys, store: Path, key: str) -> str:
    err = capsys.readouterr().err
    assert "Traceback" not in err
    lines = err.splitlines()
    assert len(lines) == 1 and lines[0].startswith(f"gainbench: error: {store}: {key}: expected "), err
    return lines[0]


@pytest.mark.parametrize("state", ["finished", "unfinished"])
@pytest.mark.parametrize("how", sorted(ROW_DAMAGE) + sorted(FILE_DAMAGE))
def test_resuming_a_damaged_store_is_refused_and_changes_nothing(campaign, tmp_path, capsys, how, state):
    file, finished, unfinished = campaign
    folder, key = _damaged_copy(tmp_path, finished if state == "finished" else unfinished, how)
    before = _files(folder)
    code = main(["run", str(file), "--resume", "--out", str(folder), "--workers", "1", "--quiet", "--no-report"])
    assert code == 2
    if how == "a directory":  # the lead's check in `run`: nothing to resume there
        err = capsys.readouterr().err
        assert len(err.splitlines()) == 1 and err.startswith("gainbench: error: ") and str(folder) in err
    else:
        line = _one_error_line(capsys, folder / Store.FILE, key)
        assert "left unchanged" in line
    assert _files(folder) == before


@pytest.mark.parametrize("how", sorted(FILE_DAMAGE))
def test_the_report_of_a_damaged_file_is_refused(campaign, tmp_path, capsys, how):
    folder, key = _damaged_copy(tmp_path, campaign[1], how)
    before = _files(folder)
    assert main(["report", str(folder)]) == 2
    line = _one_error_line(capsys, folder / Store.FILE, key)
    assert "nothing in it can be read" in line
    assert _files(folder) == before and not (folder / "report.pdf").exists()


def _first_page(pdf: Path) -> str:
    return pdfium.PdfDocument(str(pdf))[0].get_textpage().get_text_range()


def test_the_report_of_damaged_rows_shows_the_intact_parts_and_says_so(campaign, tmp_path, capsys):
    folder, key = _damaged_copy(tmp_path, campaign[1], "evaluations.params")
    _sql(folder / Store.FILE, ROW_DAMAGE["certificates.certificate"][0])
    before = _files(folder)
    assert main(["report", str(folder), "-o", str(tmp_path / "r.pdf")]) == 2
    line = _one_error_line(capsys, folder / Store.FILE, key)
    assert "also damaged: certificates.certificate" in line
    assert f"the report of its intact parts is written to {tmp_path / 'r.pdf'}" in line
    assert _files(folder) == before
    text = " ".join(_first_page(tmp_path / "r.pdf").split())
    # two certificate rows: linear_pd's best, and paper_nonlinear's baseline kept (no searched design was feasible)
    for damage in ("evaluations.params of 1 of 64 rows (eval_id 3)", "certificates.certificate of 2 of 2 rows"):
        assert f"DAMAGED store, left out: {damage}" in text, text
    assert "linear_pd: objective" in text and "no certificate stored" in text
