"""Campaigns end to end: storage, export, determinism across backends, resume, faults."""
from __future__ import annotations

import os
import signal
import sqlite3
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from gainbench.design.files import load_design
from gainbench.cli import main
from gainbench.optimize.campaign import run_campaign
from gainbench.optimize.evaluate import evaluate_chunk
from gainbench.optimize.spec import load_campaign
from gainbench.optimize.store import Store, StoreError

from support.campaign_files import ROOT, small_campaign_text


def _campaign(tmp_path, budget=48, optimizer="cmaes", name="small.toml"):
    path = tmp_path / name
    path.write_text(small_campaign_text(budget, optimizer))
    return load_campaign(path)


def _bests(result):
    return {family: b.record.theta for family, b in result.best.items()}


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    """The small campaign run once in this process: the result every other way must reproduce."""
    tmp = tmp_path_factory.mktemp("ref")
    campaign = _campaign(tmp)
    return campaign, run_campaign(campaign, out=tmp / "out", workers=1, progress=False)


def test_store_holds_everything(reference):
    campaign, result = reference
    with Store(result.folder / Store.FILE, readonly=True) as store:
        assert store.meta("config_hash") == campaign.config_hash
        assert store.meta("config_text") == campaign.text
        assert "casadi" in store.meta("versions") and store.meta("seeds") == "[1, 2]"
        rows = store.evaluations()
        assert len(rows) == sum(r.evaluations for r in result.runs) == 4 * 48
        assert {r.record.status for r in rows} <= {"ok", "uncertified", "over_cap", "diverged"}
        mode = store.db.execute("PRAGMA journal_mode").fetchone()[0]
        assert mode == "wal"
    assert [(r.family, r.seed) for r in result.runs] == [("linear_pd", 1), ("linear_pd", 2),
                                                          ("paper_nonlinear", 1), ("paper_nonlinear", 2)]
    assert all(r.status == "done" for r in result.runs)
    assert set(result.baselines) == {"linear_pd", "paper_nonlinear"}


def test_best_designs_are_exported_as_design_files(reference, capsys):
    _, result = reference
    for family, best in result.best.items():
        design = load_design(best.design_file)
        np.testing.assert_allclose(design.theta, best.record.theta, rtol=1e-15)
        assert design.family.name == family and best.certificate["verdict"] in ("proved", "conditional")
        assert main(["simulate", str(best.design_file), "--json"]) == 0
        expected = {"proved": 0, "conditional": 3}[best.certificate["verdict"]]
        assert main(["certify", str(best.design_file), "--json"]) == expected
    capsys.readouterr()


def test_same_results_whatever_the_workers(reference, tmp_path):
    campaign, expected = reference
    loky = run_campaign(campaign, out=tmp_path / "loky", workers=2, progress=False)
    assert _bests(loky) == _bests(expected)
    with Store(tmp_path / "loky" / Store.FILE, readonly=True) as a, Store(expected.folder / Store.FILE, readonly=True) as b:
        def key(store):
            return sorted((e.run_id, e.generation, e.member, e.record.theta, e.record.fitness) for e in store.evaluations())
        assert key(a) == key(b)  # the same evaluations, written in another order by the two lanes


def test_dask_local_cluster_gives_the_same_results(reference, tmp_path):
    campaign, expected = reference
    result = run_campaign(campaign, out=tmp_path / "dask", workers=2, backend="dask", progress=False)
    assert _bests(result) == _bests(expected)


def test_differential_evolution_campaign(tmp_path):
    campaign = _campaign(tmp_path, budget=64, optimizer="de")
    result = run_campaign(campaign, out=tmp_path / "de", workers=1, progress=False)
    assert all(r.evaluations > 0 for r in result.runs)
    assert "linear_pd" in result.best
    with Store(result.folder / Store.FILE, readonly=True) as store:
        sizes = {r["family"]: len(store.generations(r["run_id"])[0]) for r in store.runs()}
    assert sizes == {"linear_pd": 8, "paper_nonlinear": 10}  # scipy's popsize multiplier times the dimension


def test_a_folder_holding_another_campaign_is_refused(reference, tmp_path):
    campaign, expected = reference
    other = _campaign(tmp_path, budget=40, name="other.toml")
    with pytest.raises(StoreError, match="different campaign"):
        run_campaign(other, out=expected.folder, workers=1, progress=False, resume=True)
    with pytest.raises(StoreError, match="--resume"):
        run_campaign(campaign, out=expected.folder, workers=1, progress=False)
    (tmp_path / "junk").mkdir()
    (tmp_path / "junk" / "notes.txt").write_text("mine")
    with pytest.raises(StoreError, match="not empty"):
        run_campaign(campaign, out=tmp_path / "junk", workers=1, progress=False)
    assert (tmp_path / "junk" / "notes.txt").read_text() == "mine"


def _files(folder: Path) -> dict[str, tuple[bytes, int]]:
    """Every file of an output folder: its bytes and modification time."""
    return {str(p.relative_to(folder)): (p.read_bytes(), p.stat().st_mtime_ns)
            for p in sorted(folder.rglob("*")) if p.is_file()}


def test_resume_of_a_finished_campaign_evaluates_nothing(reference):
    """From Python as from the command line: a finished campaign with the same configuration
    is returned as stored; no search, baseline, export or check runs, and nothing is written."""
    campaign, expected = reference

    def refusing(*task):
        raise AssertionError("a finished campaign evaluated a candidate")

    before = _files(expected.folder)
    again = run_campaign(campaign, out=expected.folder, workers=1, progress=False, resume=True,
                         evaluate_fn=refusing)
    assert again.nothing_to_do and not expected.nothing_to_do
    assert _bests(again) == _bests(expected) and again.config_hash == expected.config_hash
    assert _files(expected.folder) == before


def _stored_generations(db: Path) -> int:
    if not db.exists():
        return 0
    try:
        with sqlite3.connect(f"file:{db}?mode=ro", uri=True, timeout=1) as con:
            return con.execute("SELECT COUNT(DISTINCT run_id || '-' || generation) FROM evaluations").fetchone()[0]
    except sqlite3.OperationalError:
        return 0


def test_a_killed_campaign_resumes_to_the_same_result(tmp_path):
    campaign = _campaign(tmp_path, budget=240)
    out = tmp_path / "killed"
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    proc = subprocess.Popen([sys.executable, "-m", "gainbench", "run", str(campaign.file), "--out", str(out),
                             "--workers", "1", "--no-report"], env=env,
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    deadline = time.time() + 120
    while _stored_generations(out / Store.FILE) < 12 and time.time() < deadline and proc.poll() is None:
        time.sleep(0.05)
    assert proc.poll() is None, "the campaign finished before it could be killed"
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    with Store(out / Store.FILE, readonly=True) as store:
        stored = len(store.evaluations())
        assert 0 < stored < 4 * 240
    calls = []

    def counting(*task):
        calls.append(len(task[3]))
        return evaluate_chunk(*task)

    resumed = run_campaign(campaign, out=out, workers=1, progress=False, resume=True, evaluate_fn=counting)
    uninterrupted = run_campaign(campaign, out=tmp_path / "whole", workers=1, progress=False)
    assert _bests(resumed) == _bests(uninterrupted)
    total = sum(r.evaluations for r in resumed.runs)
    assert total == sum(r.evaluations for r in uninterrupted.runs)
    assert sum(calls) == total - stored  # nothing stored was evaluated again


def test_a_worker_that_dies_mid_generation_is_retried(reference, tmp_path):
    import cloudpickle

    from support import faults

    try:
        from joblib.externals import cloudpickle as vendored  # older joblib pickles with its own copy
    except ImportError:
        vendored = cloudpickle
    campaign, expected = reference
    faults.MARKER = str(tmp_path / "died")
    picklers = list({id(m): m for m in (cloudpickle, vendored)}.values())
    for pickler in picklers:
        pickler.register_pickle_by_value(faults)
    try:
        result = run_campaign(campaign, out=tmp_path / "faulty", workers=2, progress=False, evaluate_fn=faults.die_once)
    finally:
        for pickler in picklers:
            pickler.unregister_pickle_by_value(faults)
        faults.MARKER = ""
    assert Path(faults.__file__).exists() and (tmp_path / "died").exists()  # a worker really died
    assert _bests(result) == _bests(expected)
    assert "error" not in result.status_counts


def test_bounds_that_exclude_every_certified_design_stop_the_run(tmp_path):
    text = small_campaign_text(400) + "\n[family.bounds]\nkd_num = [0.1, 1.0]\n"  # for paper_nonlinear
    path = tmp_path / "hopeless.toml"
    path.write_text(text)
    result = run_campaign(load_campaign(path), out=tmp_path / "hopeless", workers=1, progress=False)
    nl = [r for r in result.runs if r.family == "paper_nonlinear"]
    assert all(r.status == "no_certified_design" and r.evaluations < 400 for r in nl)
    assert "exclude every certified design" in nl[0].message and "kd_over_delta_C" in nl[0].message
    kept = result.best["paper_nonlinear"]  # no searched design: the baseline is exported, and says why
    assert kept.stored is None and "no searched design was feasible" in kept.kept_baseline


@pytest.mark.slow
def test_the_paper_campaign(tmp_path):
    """Section V redone: every searched design the campaign finds is certified at least as strongly
    as the paper's own design of its family on verdict, rate and radius, meets the torque limits
    exactly (the tolerance is for the published gains only), and beats the paper's ISE, the
    nonlinear one the linear one (ISE and tail error); none keeps the paper's SDP ultimate bound,
    so each family exports the paper's design, saying so, and never one worse than it."""
    campaign = load_campaign(ROOT / "examples" / "paper_campaign.toml")
    result = run_campaign(campaign, out=tmp_path / "paper", progress=False)
    lin, nl = result.best["linear_pd"], result.best["paper_nonlinear"]
    assert nl.stored.record.metrics["ise"] < lin.stored.record.metrics["ise"]
    assert nl.stored.record.metrics["tail"] < lin.stored.record.metrics["tail"]
    limits = np.array(campaign.study.scenario.torque_limits)
    for best in (lin, nl):
        baseline = result.baselines[best.family]
        assert baseline.feasible  # the paper's gains count, within the rounding tolerance
        searched = best.stored.record
        assert searched.feasible and np.all(np.array(searched.metrics["peak_torque"]) <= limits)
        assert searched.objective < baseline.objective
        assert best.certificate["meets_requirement"] is True and best.record.objective <= baseline.objective
        if best.kept_baseline:  # the paper's design exported: the best searched one misses the SDP bound
            assert "SDP ultimate bound" in best.kept_baseline and best.record.objective == baseline.objective
            searched_sdp = best.certificate["searched_certificate"]["ultimate_bound"]
            paper_sdp = best.certificate["ultimate_bound"]
            assert not searched_sdp["feasible"] or any(
                a > b for a, b in zip(searched_sdp["position_bound"], paper_sdp["position_bound"]))


def test_ctrl_c_stops_cleanly_and_says_how_to_resume(tmp_path):
    campaign = _campaign(tmp_path, budget=800)  # long enough that the signal always lands mid-campaign
    out = tmp_path / "interrupted"
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    proc = subprocess.Popen([sys.executable, "-m", "gainbench", "run", str(campaign.file), "--out", str(out),
                             "--workers", "1", "--no-report"], env=env,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    deadline = time.time() + 120
    while _stored_generations(out / Store.FILE) < 6 and time.time() < deadline and proc.poll() is None:
        time.sleep(0.05)
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 130 and "--resume" in err and "Traceback" not in err
    # log mode (stderr is a pipe): the phase says how far it got, and never that it is done
    assert "[search] interrupted after " in err and "[search] done" not in err, err
    resumed = run_campaign(campaign, out=out, workers=1, progress=False, resume=True)
    assert all(r.status == "done" for r in resumed.runs)


def test_cli_run_prints_the_summary(tmp_path, capsys):
    campaign = _campaign(tmp_path, budget=32)
    assert main(["run", str(campaign.file), "--out", str(tmp_path / "cli"), "--workers", "1", "--quiet",
                 "--no-report"]) == 0
    out = capsys.readouterr().out
    assert "best linear_pd" in out and "paper's gains" in out and "evaluations by status" in out
    assert main(["run", str(campaign.file), "--out", str(tmp_path / "cli"), "--quiet", "--no-report"]) == 2
    assert "--resume" in capsys.readouterr().err


REALISM = """
[[check]]
name = "digital"
sampling = { rate = 250.0, delay = true }
noise = { position_std = [1e-4, 1e-4], velocity_std = [1e-2, 1e-2], seed = 1 }

[sweep]
rates = [1000.0, 250.0]

[pareto]
torque_scales = [0.6, 0.8]
budget = 32
"""


def test_checks_sweeps_and_the_pareto_front(tmp_path, capsys):
    from gainbench.optimize.store import Store
    from gainbench.reports.campaign_report import write_campaign_report

    path = tmp_path / "realism.toml"
    path.write_text(small_campaign_text(32) + REALISM)
    campaign = load_campaign(path)
    assert [c.name for c in campaign.checks] == ["digital", "1000 Hz", "250 Hz"]
    assert campaign.checks[0].scenario.sampling.rate == 250.0 and campaign.checks[0].scenario.noise.active
    result = run_campaign(campaign, out=tmp_path / "out", workers=1, progress=False)
    assert {(f, d, c) for f, d, c, _ in result.checks} >= {("linear_pd", "best", "digital"), ("linear_pd", "baseline", "250 Hz")}
    with Store(result.folder / Store.FILE, readonly=True) as store:
        assert len(store.runs(variant=None)) == 4 + 2 * 2
    for family, front in result.pareto.items():
        assert [s for s, _ in front] == [0.6, 0.8, 1.0]
        objectives = [r.objective for _, r in front if r is not None]
        assert objectives == sorted(objectives, reverse=True)  # looser limits never track worse
        for scale, record in front:
            if record is not None:
                limits = np.array(campaign.study.scenario.torque_limits) * scale * 1.0005
                assert np.all(np.array(record.metrics["peak_torque"]) <= limits + 1e-9) or scale == 1.0
    pdf = write_campaign_report(result.folder, tmp_path / "r.pdf")
    import pypdfium2 as pdfium
    doc = pdfium.PdfDocument(str(pdf))
    text = "\n".join(doc[i].get_textpage().get_text_range() for i in range(len(doc)))
    assert "Re-checks on other scenarios" in text and "Pareto front" in text and "digital" in text
