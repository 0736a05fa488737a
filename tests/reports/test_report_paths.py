"""Where `gainbench report` writes: a bad -o or --figures, or a run folder with no campaign, is
exit 2 with one line naming the option and the path, checked before any page is drawn, and
nothing is written; a failure while writing is the machine's (exit 1)."""
from __future__ import annotations

import errno
import os
import shutil
from pathlib import Path

import pytest

from gainbench.cli import main
from gainbench.optimize.store import Store
from gainbench.reports import campaign_report
from gainbench.sim.errors import EnvironmentFault

from support.campaign_files import small_campaign_text


@pytest.fixture(scope="module")
def run_folder(tmp_path_factory):
    folder = tmp_path_factory.mktemp("paths")
    file = folder / "small.toml"
    file.write_text(small_campaign_text(budget=16))
    assert main(["run", str(file), "--out", str(folder / "run"), "--workers", "1", "--quiet", "--no-report"]) == 0
    return folder / "run"


@pytest.fixture
def run(run_folder, tmp_path):
    """A copy of the finished run folder, and its files' bytes as they were."""
    folder = tmp_path / "run"
    shutil.copytree(run_folder, folder)
    return folder, _files(folder)


def _files(folder: Path) -> dict[str, bytes]:
    return {p.name: p.read_bytes() for p in sorted(folder.iterdir()) if p.is_file()}


def _refused(capsys, argv: list[str], needle: str) -> None:
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert "Traceback" not in err and len(err.splitlines()) == 1, err
    assert err.startswith("gainbench: error: ") and needle in err, err


def _read_only_folder(tmp_path: Path) -> Path:
    """A folder this process cannot create files in: a chmod 555 folder, or (as root, who
    ignores modes) /sys, whose file system refuses new files."""
    folder = tmp_path / "read-only"
    folder.mkdir()
    folder.chmod(0o555)
    for candidate in (folder, Path("/sys")):
        try:
            (candidate / "probe").touch()
        except OSError:
            return candidate
        (candidate / "probe").unlink()
    pytest.skip("no folder here refuses new files")


def test_a_folder_as_the_pdf_is_refused(run, tmp_path, capsys):
    folder, before = run
    (tmp_path / "reports").mkdir()
    _refused(capsys, ["report", str(folder), "-o", str(tmp_path / "reports")],
             f"--output: expected a PDF file path, not a folder, got '{tmp_path / 'reports'}'")
    _refused(capsys, ["report", str(folder), "-o", f"{tmp_path / 'new'}/"], "--output: expected a PDF file path, not a folder")
    assert not (tmp_path / "new").exists() and list((tmp_path / "reports").iterdir()) == []
    assert _files(folder) == before


def test_a_pdf_under_a_file_is_refused(run, tmp_path, capsys):
    folder, before = run
    (tmp_path / "notes.txt").write_text("mine")
    for output in (tmp_path / "notes.txt" / "r.pdf", tmp_path / "notes.txt" / "a" / "b" / "r.pdf"):
        _refused(capsys, ["report", str(folder), "-o", str(output)],
                 f"--output: expected a path whose folders can be made ({tmp_path / 'notes.txt'} is a file)")
    assert (tmp_path / "notes.txt").read_text() == "mine" and _files(folder) == before


def test_a_pdf_in_a_read_only_folder_is_refused(run, tmp_path, capsys):
    folder, before = run
    locked = _read_only_folder(tmp_path)
    _refused(capsys, ["report", str(folder), "-o", str(locked / "r.pdf")],
             "--output: expected a folder this user can write to")
    _refused(capsys, ["report", str(folder), "--figures", str(locked / "figs")], "--figures: expected a folder")
    assert not (locked / "r.pdf").exists() and _files(folder) == before


def test_the_store_itself_as_the_pdf_is_refused(run, capsys):
    folder, before = run
    for output in (folder / Store.FILE, folder / ".." / folder.name / Store.FILE):
        _refused(capsys, ["report", str(folder), "-o", str(output)],
                 "--output: expected a PDF file path other than the campaign store")
    assert _files(folder) == before


def test_a_file_as_the_figures_folder_is_refused(run, tmp_path, capsys):
    folder, before = run
    (tmp_path / "figs.png").write_bytes(b"png")
    _refused(capsys, ["report", str(folder), "-o", str(tmp_path / "r.pdf"), "--figures", str(tmp_path / "figs.png")],
             f"--figures: expected a folder for the PNG files, not a file, got '{tmp_path / 'figs.png'}'")
    _refused(capsys, ["report", str(folder), "-o", str(tmp_path / "r.pdf"), "--figures",
                      str(tmp_path / "figs.png" / "sub")], "--figures: expected a path whose folders can be made")
    (tmp_path / "figs" / "figure1.png").mkdir(parents=True)
    _refused(capsys, ["report", str(folder), "-o", str(tmp_path / "r.pdf"), "--figures", str(tmp_path / "figs")],
             "figure1.png is a folder there")
    assert not (tmp_path / "r.pdf").exists() and (tmp_path / "figs.png").read_bytes() == b"png"
    assert _files(folder) == before


def test_a_folder_without_a_campaign_is_refused(tmp_path, capsys):
    (tmp_path / "empty").mkdir()
    (tmp_path / "plain.txt").write_text("x")
    for folder in (tmp_path / "empty", tmp_path / "missing", tmp_path / "plain.txt"):
        _refused(capsys, ["report", str(folder)], f"RUN_DIR: expected a campaign output folder (one holding "
                                                  f"{Store.FILE}), got '{folder}'")
    assert list((tmp_path / "empty").iterdir()) == []


def test_a_report_into_new_folders_leaves_no_probe_or_partial_file(run, tmp_path, capsys):
    folder, before = run
    output = tmp_path / "a" / "b" / "report.pdf"
    assert main(["report", str(folder), "-o", str(output), "--figures", str(tmp_path / "figs")]) == 0
    assert capsys.readouterr().out.splitlines()[0] == f"report written to {output}"  # then the figures' line
    assert [p.name for p in output.parent.iterdir()] == ["report.pdf"]
    assert sorted(p.name for p in (tmp_path / "figs").iterdir()) == ["convergence.png", "figure1.png", "robustness.png"]
    assert _files(folder) == before


def test_a_write_that_fails_is_the_machines_fault(tmp_path, monkeypatch):
    from matplotlib.backends import backend_pdf

    def full(path, **kwargs):
        Path(path).write_bytes(b"%PDF-1.4 half")
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))

    monkeypatch.setattr(backend_pdf, "PdfPages", full)
    with pytest.raises(EnvironmentFault, match="the report could not be written .No space left on device"):
        campaign_report.write_pdf([], tmp_path / "r.pdf", {})
    assert list(tmp_path.iterdir()) == []  # no half-written file left behind
    assert EnvironmentFault.exit_code == 1


def test_report_with_figures_says_where_it_wrote_the_report_and_each_figure(run, tmp_path, capsys):
    folder, _ = run
    figures = tmp_path / "figs"
    assert main(["report", str(folder), "--figures", str(figures)]) == 0
    out = capsys.readouterr().out.splitlines()
    assert out[0] == f"report written to {folder / 'report.pdf'}"
    assert out[1] == f"figures written to {figures}: figure1.png, convergence.png, robustness.png"
    assert sorted(p.name for p in figures.iterdir()) == ["convergence.png", "figure1.png", "robustness.png"]
    assert main(["report", str(folder), "-o", str(tmp_path / "r.pdf")]) == 0
    assert capsys.readouterr().out.splitlines() == [f"report written to {tmp_path / 'r.pdf'}"]
