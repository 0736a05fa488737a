"""--cache-dir chooses the compile cache of every command that compiles, and is checked first."""
from __future__ import annotations

import os

from gainbench.cli import main

from support.campaign_files import ROOT

DESIGN = str(ROOT / "examples" / "paper_linear.toml")


def test_simulate_builds_into_the_chosen_cache(tmp_path, monkeypatch, capsys):
    monkeypatch.delenv("GAINBENCH_CACHE_DIR", raising=False)
    monkeypatch.setenv("HOME", str(tmp_path / "home"))  # the default cache must stay untouched
    cache = tmp_path / "cache"
    assert main(["simulate", DESIGN, "--json", "--cache-dir", str(cache)]) == 0
    assert sorted(p.suffix for p in cache.glob("*.so*")) == [".sha256", ".so"]
    assert os.environ["GAINBENCH_CACHE_DIR"] == str(cache)  # worker processes started now inherit it
    assert not (tmp_path / "home").exists()


def test_an_unsafe_cache_folder_is_refused_before_any_work(tmp_path, capsys, monkeypatch):
    monkeypatch.delenv("GAINBENCH_CACHE_DIR", raising=False)
    cache = tmp_path / "shared"
    cache.mkdir()
    cache.chmod(0o777)
    assert main(["simulate", DESIGN, "--cache-dir", str(cache)]) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("gainbench: error: unsafe compile cache") and "chmod go-w" in err[0]
    assert list(cache.iterdir()) == []


def test_a_campaign_may_name_its_cache_and_the_hash_ignores_it(tmp_path, monkeypatch, capsys):
    from gainbench.optimize.spec import load_campaign

    from support.campaign_files import small_campaign_text

    monkeypatch.delenv("GAINBENCH_CACHE_DIR", raising=False)
    plain, keyed = tmp_path / "plain.toml", tmp_path / "keyed.toml"
    plain.write_text(small_campaign_text(8))
    keyed.write_text('cache_dir = "my-cache"\n' + small_campaign_text(8))
    assert load_campaign(keyed).config_hash == load_campaign(plain).config_hash  # a machine setting
    assert load_campaign(keyed).cache_dir == tmp_path / "my-cache"
    code = main(["run", str(keyed), "--out", str(tmp_path / "out"), "--workers", "1", "--quiet", "--no-report"])
    assert code == 0, capsys.readouterr().err
    assert list((tmp_path / "my-cache").glob("*.so"))


def test_one_precedence_decides_the_cache(tmp_path, monkeypatch):
    """--cache-dir, then $GAINBENCH_CACHE_DIR, then the campaign's cache_dir, then the default:
    sim.compile.cache_dir decides it for the command line, run_campaign and the workers alike."""
    from gainbench.sim.compile import cache_dir, use_cache_dir

    monkeypatch.setenv("HOME", str(tmp_path / "home"))
    monkeypatch.delenv("GAINBENCH_CACHE_DIR", raising=False)
    assert cache_dir() == tmp_path / "home" / ".cache" / "gainbench"
    assert cache_dir(configured=tmp_path / "campaign") == tmp_path / "campaign"
    assert cache_dir(tmp_path / "option", tmp_path / "campaign") == tmp_path / "option"
    monkeypatch.setenv("GAINBENCH_CACHE_DIR", str(tmp_path / "env"))
    assert cache_dir(configured=tmp_path / "campaign") == tmp_path / "env"
    assert cache_dir(tmp_path / "option", tmp_path / "campaign") == tmp_path / "option"
    monkeypatch.setenv("GAINBENCH_CACHE_DIR", "")  # empty counts as unset
    assert cache_dir(configured=tmp_path / "campaign") == tmp_path / "campaign"
    assert use_cache_dir(None, tmp_path / "campaign") == tmp_path / "campaign"
    assert os.environ["GAINBENCH_CACHE_DIR"] == str(tmp_path / "campaign")
