"""`gainbench cache info` and `gainbench cache clear`: the cache folder, what it holds, and
removing gainbench's own files only (under each entry's lock, never in an unsafe folder)."""
from __future__ import annotations

import os

from gainbench.cli import main
from gainbench.design.bounds_store import BoundsPart, stored
from gainbench.design.refine import RefinedBound

KEY = "0123456789abcdef01234567"


def _fill(cache):
    """Two fake libraries with their records, one stored bound, and a file of the user's own."""
    cache.mkdir(mode=0o700)
    for name in (f"loop_{KEY}.so", f"gainbench_affine_{KEY}.so"):
        (cache / name).write_bytes(b"\0" * 1000)
        (cache / (name + ".sha256")).write_text("x" * 80)
    part = BoundsPart({"m1": 1.0}, {"m1": "test"}, {"m1": RefinedBound(1.0, 1.1, 8, True, 64)})
    stored("inertia", ("a test",), lambda: part)
    (cache / "notes.txt").write_text("mine")


def test_info_counts_the_libraries_and_the_stored_bounds(tmp_path, monkeypatch, capsys):
    cache = tmp_path / "cache"
    monkeypatch.setenv("GAINBENCH_CACHE_DIR", str(cache))
    monkeypatch.delenv("GAINBENCH_BOUNDS_STORE", raising=False)
    assert main(["cache", "info"]) == 0
    assert "does not exist" in capsys.readouterr().out and not cache.exists()
    _fill(cache)
    assert main(["cache", "info"]) == 0
    out = capsys.readouterr().out
    assert f"cache folder {cache}" in out and "compiled libraries: 2 (2.2 kB" in out and "stored bounds: 1 (" in out


def test_clear_removes_gainbenchs_files_only(tmp_path, monkeypatch, capsys):
    cache = tmp_path / "cache"
    monkeypatch.delenv("GAINBENCH_CACHE_DIR", raising=False)
    monkeypatch.setenv("GAINBENCH_CACHE_DIR", str(cache))
    monkeypatch.delenv("GAINBENCH_BOUNDS_STORE", raising=False)
    _fill(cache)
    assert main(["cache", "clear", "--cache-dir", str(cache)]) == 0
    assert "removed 2 compiled libraries (with their records) and 1 stored bounds" in capsys.readouterr().out
    left = sorted(p.name for p in cache.iterdir() if not p.name.endswith(".lock"))
    assert left == ["notes.txt"]
    assert main(["cache", "info"]) == 0
    assert "compiled libraries: 0 (0 B" in capsys.readouterr().out


def test_clear_refuses_an_unsafe_folder(tmp_path, monkeypatch, capsys):
    cache = tmp_path / "shared"
    monkeypatch.setenv("GAINBENCH_CACHE_DIR", str(cache))
    monkeypatch.delenv("GAINBENCH_BOUNDS_STORE", raising=False)
    _fill(cache)
    cache.chmod(0o777)
    assert main(["cache", "clear"]) == 1
    err = capsys.readouterr().err
    assert "unsafe compile cache" in err
    assert (cache / f"loop_{KEY}.so").exists() and len(list(cache.glob("bounds-*.json"))) == 1
    os.chmod(cache, 0o700)
