"""Faults of the machine are never results: the campaign stops (exit 1, one line naming the
cause), nothing is stored for the failed generation, and --resume after the fix gives the store
an undisturbed run gives."""
from __future__ import annotations

import os
import shutil
import sqlite3
import stat
import subprocess
import sys
from pathlib import Path

import pytest

from gainbench.optimize.campaign import run_campaign
from gainbench.optimize.evaluate import evaluate_chunk
from gainbench.optimize.lock import FolderBusy, FolderLock
from gainbench.optimize.spec import load_campaign
from gainbench.sim.errors import ConfigError, EnvironmentFault

from support.campaign_files import ROOT, small_campaign_text

def _rows(db: Path) -> list[tuple]:
    """Every stored evaluation, keyed by its run and position: what two equal stores share."""
    with sqlite3.connect(f"file:{db}?mode=ro", uri=True) as con:
        return con.execute(
            "SELECT r.family, r.seed, r.variant, e.generation, e.member, e.params, e.fitness, e.status "
            "FROM evaluations e JOIN runs r ON e.run_id = r.run_id "
            "ORDER BY r.family, r.seed, r.variant, e.generation, e.member").fetchall()


def _bests(result) -> dict:
    return {family: b.record.theta for family, b in result.best.items()}


@pytest.fixture(scope="module")
def undisturbed(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("undisturbed")
    path = tmp / "small.toml"
    path.write_text(small_campaign_text(32))
    campaign = load_campaign(path)
    return campaign, run_campaign(campaign, out=tmp / "out", workers=1, progress=False)


def test_a_fault_stops_the_campaign_and_resume_evaluates_exactly_what_is_missing(undisturbed, tmp_path):
    campaign, expected = undisturbed
    out, calls = tmp_path / "out", []

    def disk_full_after_three(*task):
        calls.append(len(task[3]))
        if len(calls) > 3:
            raise OSError(28, "No space left on device")
        return evaluate_chunk(*task)

    with pytest.raises(EnvironmentFault, match=r"No space left on device.*continue with --resume"):
        run_campaign(campaign, out=out, workers=1, progress=False, evaluate_fn=disk_full_after_three)
    stored = _rows(out / "campaign.sqlite")
    assert len(stored) == 3 * 8  # three whole generations; the failed one (tried twice) is not a result
    assert {row[-1] for row in stored} <= {"ok", "uncertified", "over_cap", "diverged"}
    with sqlite3.connect(out / "campaign.sqlite") as con:
        assert {s for (s,) in con.execute("SELECT status FROM runs")} <= {"pending", "running"}  # no run ended
        assert con.execute("SELECT value FROM meta WHERE key = 'finished_at'").fetchone() is None

    resumed_calls = []

    def counting(*task):
        resumed_calls.append(len(task[3]))
        return evaluate_chunk(*task)

    resumed = run_campaign(campaign, out=out, workers=1, progress=False, resume=True, evaluate_fn=counting)
    assert _rows(out / "campaign.sqlite") == _rows(expected.folder / "campaign.sqlite")
    assert _bests(resumed) == _bests(expected)
    assert sum(resumed_calls) == len(_rows(out / "campaign.sqlite")) - len(stored)


def test_ctrl_c_inside_compiled_code_stops_after_the_generation_and_resumes(undisturbed, tmp_path):
    """CasADi turns a KeyboardInterrupt raised inside its call into a SystemError (seen in the
    wild: the campaign retried it as a fault, ran on and exited 0). Ctrl-C is held until the
    generation in flight is stored, then stops the campaign."""
    import signal

    campaign, expected = undisturbed
    out, calls = tmp_path / "out", []

    def interrupted_inside_casadi(*task):
        calls.append(1)
        try:
            if len(calls) == 3:
                os.kill(os.getpid(), signal.SIGINT)  # Ctrl-C lands in the middle of the simulation
            return evaluate_chunk(*task)
        except KeyboardInterrupt as exc:
            raise SystemError("<function DM.__array__> returned a result with an exception set") from exc

    with pytest.raises(KeyboardInterrupt):
        run_campaign(campaign, out=out, workers=1, progress=False, evaluate_fn=interrupted_inside_casadi)
    assert len(calls) == 3 and len(_rows(out / "campaign.sqlite")) == 3 * 8  # its generation is kept
    assert signal.getsignal(signal.SIGINT) is signal.default_int_handler  # and the handler restored
    run_campaign(campaign, out=out, workers=1, progress=False, resume=True)
    assert _rows(out / "campaign.sqlite") == _rows(expected.folder / "campaign.sqlite")


def test_the_cli_names_the_fault_in_one_line_and_exits_1(tmp_path, capsys, monkeypatch):
    from gainbench import cli

    path = tmp_path / "small.toml"
    path.write_text(small_campaign_text(16))

    def broken(self, thetas):
        raise PermissionError(13, "Permission denied", "/somewhere/cache")

    monkeypatch.setattr("gainbench.optimize.evaluate.Evaluator.evaluate", broken)
    code = cli.main(["run", str(path), "--out", str(tmp_path / "out"), "--workers", "1", "--quiet", "--no-report"])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 1
    assert len(err) == 1 and err[0].startswith("gainbench: error: ") and "Permission denied" in err[0]
    assert "--resume" in err[0] and "Traceback" not in err[0]


def test_a_second_coordinator_is_refused_naming_the_holder(tmp_path):
    folder = tmp_path / "out"
    with FolderLock(folder):
        probe = subprocess.run(
            [sys.executable, "-c", "import sys; from gainbench.optimize.lock import FolderLock\n"
             f"FolderLock({str(folder)!r}).acquire()"], capture_output=True, text=True)
        assert probe.returncode != 0 and "FolderBusy" in probe.stderr
        assert f"process {os.getpid()}" in probe.stderr
    FolderLock(folder).acquire().release()  # free again once the holder lets go


def test_two_resumes_into_one_folder_one_is_refused(undisturbed, tmp_path):
    campaign, _ = undisturbed
    out = tmp_path / "out"
    with FolderLock(out):
        with pytest.raises(FolderBusy, match="in use by another gainbench campaign"):
            run_campaign(campaign, out=out, workers=1, progress=False)
    assert [p.name for p in out.iterdir()] == [".gainbench.lock"]  # nothing else was written


@pytest.mark.parametrize("where", ["file", "under_file"])
def test_an_output_path_that_cannot_be_a_folder_is_bad_input(undisturbed, tmp_path, where):
    campaign, _ = undisturbed
    target = tmp_path / "taken"
    target.write_text("not a folder")
    out = target if where == "file" else target / "sub"
    with pytest.raises(ConfigError, match="output folder"):
        run_campaign(campaign, out=out, workers=1, progress=False)
    assert target.read_text() == "not a folder"


def test_an_unusable_backend_leaves_no_half_made_store(undisturbed, tmp_path, monkeypatch):
    campaign, _ = undisturbed

    def unreachable(*args):
        raise EnvironmentFault("cannot reach the dask scheduler tcp://127.0.0.1:1 within 10 s")

    monkeypatch.setattr("gainbench.optimize.campaign.make_backend", unreachable)
    out = tmp_path / "fresh"
    with pytest.raises(EnvironmentFault, match="cannot reach"):
        run_campaign(campaign, out=out, workers=1, progress=False)
    assert not out.exists()


# --- the faults the issue names, through the command line, with two worker processes ---------


def _read_only(cache: Path) -> list[str]:
    """The command prefix under which ``cache`` cannot be written. Root ignores file modes, so
    as root the child runs in its own mount namespace with the folder bind-mounted read-only (a
    read-only file system); any other user gets a folder without write permission."""
    if os.geteuid() != 0:
        os.chmod(cache, stat.S_IRUSR | stat.S_IXUSR)
        return []
    if shutil.which("unshare") is None or shutil.which("mount") is None:
        pytest.skip("running as root without unshare/mount: a read-only folder cannot stop this user")
    script = f'mount --bind "{cache}" "{cache}" && mount -o remount,bind,ro "{cache}" "{cache}" && exec "$@"'
    return ["unshare", "-m", "sh", "-c", script, "sh"]


def _gainbench(args: list[str], cache: Path, prefix: tuple[str, ...] = ()) -> subprocess.CompletedProcess:
    env = {**os.environ, "GAINBENCH_CACHE_DIR": str(cache), "PYTHONPATH": str(ROOT)}
    return subprocess.run([*prefix, sys.executable, "-m", "gainbench", *args], env=env, capture_output=True,
                          text=True, timeout=600)


@pytest.mark.slow
def test_a_read_only_cache_stops_the_campaign_and_resume_after_the_fix_completes_it(undisturbed, tmp_path):
    campaign, expected = undisturbed
    cache, out = tmp_path / "cache", tmp_path / "out"
    cache.mkdir(mode=0o700)  # empty: every worker must build, and cannot
    (tmp_path / "small.toml").write_text(campaign.text)
    run = ["run", str(tmp_path / "small.toml"), "--out", str(out), "--workers", "2", "--quiet", "--no-report"]
    first = _gainbench(run, cache, tuple(_read_only(cache)))
    lines = first.stderr.strip().splitlines()
    assert first.returncode == 1, first.stderr
    assert len(lines) == 1 and lines[0].startswith("gainbench: error: ") and "Traceback" not in first.stderr
    assert f"cannot write the compile cache {cache}" in lines[0] and "--resume" in lines[0]
    stored = _rows(out / "campaign.sqlite")  # generations that needed no simulation (none certified) are results
    assert {row[-1] for row in stored} <= {"uncertified", "over_cap"} and len(stored) < len(_rows(expected.folder / "campaign.sqlite"))
    os.chmod(cache, 0o700)
    second = _gainbench(run + ["--resume"], cache)
    assert second.returncode == 0, second.stderr
    assert _rows(out / "campaign.sqlite") == _rows(expected.folder / "campaign.sqlite")


@pytest.mark.slow
def test_a_corrupted_cached_library_is_rebuilt_and_the_campaign_goes_on(undisturbed, tmp_path):
    campaign, expected = undisturbed
    cache = tmp_path / "cache"
    cache.mkdir(mode=0o700)
    (tmp_path / "small.toml").write_text(campaign.text)
    run = ["--workers", "2", "--quiet", "--no-report"]
    first = _gainbench(["run", str(tmp_path / "small.toml"), "--out", str(tmp_path / "a"), *run], cache)
    assert first.returncode == 0, first.stderr
    libraries = sorted(cache.glob("*.so"))
    assert libraries
    for i, library in enumerate(libraries):  # truncated, garbage, empty: a crash or a refusal before
        data = library.read_bytes()
        library.chmod(0o600)
        library.write_bytes(data[: len(data) // 2] if i % 3 == 0 else b"garbage" * 100 if i % 3 == 1 else b"")
        library.chmod(0o400)
    second = _gainbench(["run", str(tmp_path / "small.toml"), "--out", str(tmp_path / "b"), *run], cache)
    assert second.returncode == 0, second.stderr
    assert _rows(tmp_path / "b" / "campaign.sqlite") == _rows(expected.folder / "campaign.sqlite")
