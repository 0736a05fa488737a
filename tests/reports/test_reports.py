"""Reports read back: page count, the text they carry, a rendered page, and bad input."""
from __future__ import annotations

import sqlite3
from pathlib import Path

import numpy as np
import pypdfium2 as pdfium
import pytest

from gainbench.cli import main
from gainbench.optimize.campaign import run_campaign
from gainbench.optimize.evaluate import evaluate_chunk
from gainbench.optimize.results import family_sizes
from gainbench.optimize.spec import load_campaign
from gainbench.optimize.store import Store
from gainbench.reports.analysis import fmt
from gainbench.reports.campaign_report import write_campaign_report

ROOT = Path(__file__).resolve().parents[2]
from support.campaign_files import small_campaign_text  # noqa: E402


def _text(pdf_path: Path) -> tuple[int, str]:
    pdf = pdfium.PdfDocument(str(pdf_path))
    text = "\n".join(pdf[i].get_textpage().get_text_range() for i in range(len(pdf)))
    return len(pdf), text


def _campaign(tmp_path, budget=48):
    path = tmp_path / "small.toml"
    path.write_text(small_campaign_text(budget))
    return load_campaign(path)


@pytest.fixture(scope="module")
def finished(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("report")
    result = run_campaign(_campaign(tmp), out=tmp / "out", workers=1, progress=False)
    return result


def test_report_names_families_gains_and_verdicts(finished, tmp_path):
    pdf = write_campaign_report(finished.folder, tmp_path / "r.pdf", figures=tmp_path / "figs")
    pages, text = _text(pdf)
    assert pages == 8  # the gains share the set-up's page, the runs the certificates' (issue 21); a transient page
    for needle in ("linear_pd", "paper_nonlinear", "Theorem 1 certificates", "paper's gains", "Provenance",
                   "Set-up", "Verdict", finished.config_hash):
        assert needle in text, needle
    for family, best in finished.best.items():  # the gains in the store are the gains in the report
        gains = best.record.theta
        assert all(fmt(v, 5) in text for v in gains), family
        assert f"certificate {best.certificate['verdict']}" in text
    assert {p.name for p in (tmp_path / "figs").iterdir()} == {"figure1.png", "convergence.png", "robustness.png"}


def test_a_rendered_page_is_not_blank(finished, tmp_path):
    pdf = pdfium.PdfDocument(str(write_campaign_report(finished.folder, tmp_path / "r.pdf")))
    image = np.asarray(pdf[3].render(scale=1).to_pil().convert("L"), dtype=float)  # the Figure 1 page
    assert image.std() > 20 and (image < 128).mean() > 0.01


def test_the_report_is_reproducible_with_source_date_epoch(finished, tmp_path, monkeypatch):
    monkeypatch.setenv("SOURCE_DATE_EPOCH", "1700000000")
    a = write_campaign_report(finished.folder, tmp_path / "a.pdf").read_bytes()
    b = write_campaign_report(finished.folder, tmp_path / "b.pdf").read_bytes()
    assert a == b
    assert "2023-11-14 22:13 UTC" in _text(tmp_path / "a.pdf")[1]


def _fails_for_nonlinear(*task):
    if task[2] == "paper_nonlinear":
        raise RuntimeError("injected failure")
    return evaluate_chunk(*task)


def test_a_campaign_stopped_by_the_machine_reports_what_is_there(tmp_path):
    """Failed evaluations are not results: the campaign stops, and its report shows the whole
    generations stored before, marked incomplete, with no evaluation counted as failed."""
    from gainbench.optimize.results import load_results
    from gainbench.sim.errors import EnvironmentFault

    with pytest.raises(EnvironmentFault, match="injected failure"):
        run_campaign(_campaign(tmp_path), out=tmp_path / "failing", workers=1, progress=False,
                     evaluate_fn=_fails_for_nonlinear)
    result = load_results(tmp_path / "failing")
    assert "error" not in result.status_counts and sum(result.status_counts.values()) > 0
    _, text = _text(write_campaign_report(result.folder, tmp_path / "r.pdf"))
    assert "INCOMPLETE" in text and "failed (error)" not in text


def test_an_empty_or_half_written_campaign_reports_what_is_there(tmp_path, finished):
    campaign = _campaign(tmp_path)
    Store.open_for(tmp_path / "empty", campaign.text, campaign.config_hash, {}, campaign.seeds, False,
                   sizes=family_sizes(campaign)).close()
    _, text = _text(write_campaign_report(tmp_path / "empty", tmp_path / "e.pdf"))
    assert "INCOMPLETE" in text and "no run has started" in text
    half = tmp_path / "half"
    half.mkdir()
    (half / Store.FILE).write_bytes((finished.folder / Store.FILE).read_bytes())
    with sqlite3.connect(half / Store.FILE) as con:
        con.execute("UPDATE runs SET status = 'running' WHERE seed = 2")
    assert main(["report", str(half)]) == 0
    _, text = _text(half / "report.pdf")
    assert "INCOMPLETE" in text and "seed 2" in text


def test_a_folder_that_is_not_a_campaign_is_a_clear_error(tmp_path, capsys):
    assert main(["report", str(tmp_path)]) == 2
    assert "RUN_DIR" in capsys.readouterr().err
    (tmp_path / Store.FILE).write_text("not a database")
    assert main(["report", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert f"{tmp_path / Store.FILE}: (file): expected a SQLite campaign store, got a file SQLite cannot read" in err
    assert "Traceback" not in err and len(err.splitlines()) == 1
    assert main(["report", str(tmp_path / Store.FILE)]) == 2
    assert "not the file itself" in capsys.readouterr().err


def test_compare_the_paper_designs(tmp_path, capsys):
    import json
    out = tmp_path / "compare.pdf"
    assert main(["compare", str(ROOT / "examples" / "paper_linear.toml"),
                 str(ROOT / "examples" / "paper_nonlinear.toml"), "-o", str(out), "--json"]) == 0
    data = json.loads(capsys.readouterr().out)
    lin, nl = data["designs"]
    assert lin["design"] == "paper_linear" and nl["design"] == "paper_nonlinear"
    assert nl["ise"] < lin["ise"] and max(nl["tail_max_error"]) < max(lin["tail_max_error"])
    assert lin["verdict"] == "proved" and nl["verdict"] == "proved"  # the nonlinear by its validated transient
    pages, text = _text(out)
    assert pages == 4 and "paper_linear" in text and "paper_nonlinear" in text
    assert "Validated transient of paper_nonlinear" in text and "Validated transient of paper_linear" not in text
    assert "every payload inside the SDP invariant set by t = 0.474 s" in text
    assert main(["compare", str(ROOT / "examples" / "paper_linear.toml"), str(ROOT / "examples" / "paper_nonlinear.toml")]) == 0
    assert "paper_nonlinear" in capsys.readouterr().out


def test_compare_refuses_another_robot(tmp_path, capsys):
    text = (ROOT / "examples" / "paper_linear.toml").read_text().replace(
        'builtin = "paper_two_link"',
        "[[robot.links]]\nlength = 1.0\nmass = 2.0\ncom = 0.5\ninertia = 0.1\n[[robot.links]]\nlength = 1.0\n"
        "mass = 1.0\ncom = 0.5\ninertia = 0.1\n[robot.payload]\nlink = 2\nposition = 1.0")
    other = tmp_path / "other.toml"
    other.write_text(text)
    assert main(["compare", str(ROOT / "examples" / "paper_linear.toml"), str(other)]) == 2
    err = capsys.readouterr().err
    assert str(other) in err and "robot" in err and "same robot" in err


def _no_certifying(*args, **kwargs):
    raise AssertionError("certified again")


def test_the_report_reads_the_certificates_the_campaign_stored(finished, tmp_path, monkeypatch):
    """The campaign certified its best designs and baselines in every mode the report shows; the
    report renders those (certifying nothing) exactly as it renders a store without them, whose
    designs it certifies itself."""
    import gainbench.optimize.certificates as certificates
    from gainbench.optimize.results import load_results

    monkeypatch.setenv("SOURCE_DATE_EPOCH", "1700000000")
    result = load_results(finished.folder)
    assert result.best  # linear_pd finds a design
    for f in result.families:
        assert list(f.baseline_certificates) == ["paper", "tight"]
        assert f.baseline_certificates["paper"]["ultimate_bound"] is not None  # the SDP bound in the spec's mode
        assert f.baseline_certificates["tight"]["ultimate_bound"] is None
        if f.best is not None:
            assert list(f.best.certificates) == ["paper", "tight"]
            assert f.best.certificates["paper"]["verdict"] == f.best.certificate["verdict"]
    older = tmp_path / "older"
    older.mkdir()
    (older / Store.FILE).write_bytes((finished.folder / Store.FILE).read_bytes())
    with sqlite3.connect(older / Store.FILE) as con:
        con.execute("DELETE FROM design_certificates")  # a store from before they were stored
    con.close()
    assert all(not f.baseline_certificates and not (f.best and f.best.certificates)
               for f in load_results(older).families)
    with monkeypatch.context() as patch:
        patch.setattr(certificates, "certify", _no_certifying)
        _, stored = _text(write_campaign_report(finished.folder, tmp_path / "stored.pdf"))
        with pytest.raises(AssertionError, match="certified again"):
            write_campaign_report(older, tmp_path / "never.pdf")
    _, certified = _text(write_campaign_report(older, tmp_path / "certified.pdf"))
    assert stored.replace(str(finished.folder), "RUN") == certified.replace(str(older), "RUN")


def test_compare_reads_an_exported_design_s_stored_certificate(finished, tmp_path, monkeypatch):
    """`gainbench compare` of a campaign's exported file reads the certificate stored beside it;
    the same file elsewhere (no store) is certified, to the same row."""
    import gainbench.optimize.certificates as certificates
    from gainbench.reports.compare import compare_designs

    exported = finished.best["linear_pd"].design_file
    alone = tmp_path / exported.name
    alone.write_text(exported.read_text())
    with monkeypatch.context() as patch:
        patch.setattr(certificates, "certify", _no_certifying)
        rows, _ = compare_designs([exported])
        with pytest.raises(AssertionError, match="certified again"):
            compare_designs([alone])
    assert rows == compare_designs([alone])[0]
    assert rows[0]["verdict"] == finished.best["linear_pd"].certificates["paper"]["verdict"]
