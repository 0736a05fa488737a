"""The compile cache loads only libraries it built itself: planted, truncated, garbage or
mismatched files are rebuilt, unsafe folders and files are refused, an unwritable folder is an
EnvironmentFault, and concurrent builders of one key make one library. C source built with
``load_library`` (the affine kernel's way in) is kept by the same rules.

Each test has its own cache folder and compiles a tiny function (a few hundredths of a second).
Crashes and code that must never run are tried in child processes. Root ignores file modes, so
a child that must meet a read-only folder drops the capabilities that bypass them (setpriv).
"""
from __future__ import annotations

import ctypes
import hashlib
import json
import os
import shutil
import stat
import subprocess
import sys
import textwrap
from pathlib import Path

import casadi as ca
import numpy as np
import pytest

from gainbench.sim import compile as cache
from gainbench.sim.compile import cache_dir, load_compiled, load_library, use_cache_dir
from gainbench.sim.errors import CompileError, EnvironmentFault

ENV = "GAINBENCH_CACHE_DIR"
TINY = "x = ca.SX.sym('x', 2)\nfn = ca.Function('tiny', [x], [3 * ca.sin(x) + x[0]])"
EXPECTED = 3 * np.sin([1.0, 2.0]) + 1.0

# One line of JSON per cache folder given on the command line: what loading TINY from it did.
CHILD = textwrap.dedent("""
    import json, os, sys, time
    from pathlib import Path
    import casadi as ca
    from gainbench.sim.compile import load_compiled
    from gainbench.sim.errors import EnvironmentFault
    {tiny}
    if os.environ.get("BARRIER"):  # start loading together with the other children
        Path(os.environ["BARRIER"], str(os.getpid())).touch()
        while len(os.listdir(os.environ["BARRIER"])) < int(os.environ["PEERS"]):
            time.sleep(0.005)
    for folder in sys.argv[1:]:
        os.environ["GAINBENCH_CACHE_DIR"] = folder
        try:
            c = load_compiled(fn)
        except EnvironmentFault as exc:
            print(json.dumps({{"error": str(exc), "exit_code": exc.exit_code}}), flush=True)
            continue
        print(json.dumps({{"compiled": c.compiled_now, "library": str(c.library),
                          "value": [float(v) for v in c.function([1, 2]).full().ravel()]}}), flush=True)
""").format(tiny=TINY)


def _tiny() -> ca.Function:
    scope = {"ca": ca}
    exec(TINY, scope)
    return scope["fn"]


def _modes_honoured() -> list[str]:
    """A command prefix under which file modes bind this user (for root: setpriv without the
    capabilities that override them)."""
    if os.geteuid() != 0:
        return []
    setpriv = shutil.which("setpriv")
    if setpriv is None:
        pytest.skip("root ignores file modes and setpriv is not installed")
    return [setpriv, "--bounding-set", "-dac_override,-dac_read_search,-fowner", "--"]


def _child(*folders: Path, prefix: list[str] | None = None, env: dict | None = None,
           wait: bool = True) -> subprocess.CompletedProcess | subprocess.Popen:
    cmd = [*(prefix or []), sys.executable, "-c", CHILD, *map(str, folders)]
    proc = subprocess.Popen(cmd, env={**os.environ, **(env or {})}, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)
    if not wait:
        return proc
    out, err = proc.communicate(timeout=60)
    return subprocess.CompletedProcess(cmd, proc.returncode, out, err)


def _lines(result) -> list[dict]:
    assert result.returncode == 0, result.stderr
    return [json.loads(line) for line in result.stdout.splitlines()]


def _library(folder: Path) -> Path:
    (library,) = folder.glob("*.so")
    return library


def _record(library: Path) -> Path:
    return library.with_name(library.name + ".sha256")


def _record_matches(library: Path) -> bool:
    digest = hashlib.sha256(library.read_bytes()).hexdigest()
    return _record(library).read_text() == f"{digest}  {library.name}\n"


def _overwrite(path: Path, data: bytes) -> None:
    """Replace a cache file's bytes in place (it is read-only, also for its owner)."""
    path.chmod(0o644)
    path.write_bytes(data)


@pytest.fixture
def seeded(tmp_path, monkeypatch) -> Path:
    """A cache folder holding a valid library of TINY and its record, the current cache, from
    which this process has not loaded anything yet (the dynamic loader would hand back an
    already loaded library by its path without reading the file again)."""
    seed = tmp_path / "seed"
    monkeypatch.setenv(ENV, str(seed))
    load_compiled(_tiny())
    folder = tmp_path / "cache"
    shutil.copytree(seed, folder)
    monkeypatch.setenv(ENV, str(folder))
    return folder


def _planted(tmp_path: Path, marker: Path) -> Path:
    """A shared library that writes ``marker`` as soon as it is loaded."""
    src = tmp_path / "planted.c"
    src.write_text('#include <stdio.h>\n__attribute__((constructor)) static void planted(void) '
                   f'{{ FILE *f = fopen("{marker}", "w"); if (f) {{ fputs("ran", f); fclose(f); }} }}\n')
    lib = tmp_path / "planted.so"
    subprocess.run(["gcc", "-shared", "-fPIC", str(src), "-o", str(lib)], check=True)
    return lib


@pytest.mark.parametrize("record", ["missing", "stale"])
def test_a_planted_library_is_rebuilt_and_its_code_never_runs(tmp_path, seeded, record):
    marker = tmp_path / "planted-code-ran"
    planted = _planted(tmp_path, marker)
    subprocess.run([sys.executable, "-c", "import ctypes, sys; ctypes.CDLL(sys.argv[1])", str(planted)], check=True)
    assert marker.exists(), "control: loading the planted library runs its code"
    marker.unlink()
    library = _library(seeded)
    os.replace(planted, library)
    if record == "missing":
        _record(library).unlink()
    loaded = load_compiled(_tiny())
    assert not marker.exists()
    assert loaded.compiled_now and loaded.library == library and _record_matches(library)
    np.testing.assert_allclose(np.array(loaded.function([1, 2])).ravel(), EXPECTED)


def test_a_truncated_library_is_rebuilt_without_a_crash(seeded):
    library = _library(seeded)
    _overwrite(library, library.read_bytes()[: library.stat().st_size // 2])
    (line,) = _lines(_child(seeded))  # a crash (SIGBUS, SIGSEGV) would be a nonzero return code
    assert line["compiled"] is True and line["library"] == str(library)
    np.testing.assert_allclose(line["value"], EXPECTED)
    assert _record_matches(library)


@pytest.mark.parametrize("data", [b"", b"garbage\n" * 64, b"\x7fELF" + bytes(range(256)) * 8],
                         ids=["empty", "text", "elf-magic"])
def test_an_empty_or_garbage_library_is_rebuilt(seeded, data):
    library = _library(seeded)
    _overwrite(library, data)
    loaded = load_compiled(_tiny())
    assert loaded.compiled_now and _record_matches(library)
    np.testing.assert_allclose(np.array(loaded.function([1, 2])).ravel(), EXPECTED)
    assert not load_compiled(_tiny()).compiled_now  # and reused from then on


@pytest.mark.parametrize("text", ["0" * 64 + "  {name}\n", "{digest}  other.so\n", "{digest}", "", "\x00" * 5000],
                         ids=["other-digest", "other-name", "no-newline", "empty", "garbage"])
def test_a_record_that_does_not_match_means_a_rebuild(seeded, text):
    library = _library(seeded)
    digest = hashlib.sha256(library.read_bytes()).hexdigest()
    _overwrite(_record(library), text.format(digest=digest, name=library.name).encode())
    loaded = load_compiled(_tiny())
    assert loaded.compiled_now and _record_matches(library)


def test_a_valid_library_is_loaded_without_compiling(seeded):
    library = _library(seeded)
    loaded = load_compiled(_tiny())
    assert not loaded.compiled_now and loaded.library == library
    assert stat.S_IMODE(library.stat().st_mode) == 0o444 == stat.S_IMODE(_record(library).stat().st_mode)


@pytest.mark.parametrize("mode", [0o770, 0o707, 0o777, 0o1777])
def test_a_folder_others_can_write_is_refused(seeded, mode):
    seeded.chmod(mode)
    with pytest.raises(EnvironmentFault) as info:
        load_compiled(_tiny())
    text = str(info.value)
    assert str(seeded) in text and f"chmod go-w {seeded}" in text and "--cache-dir" in text
    assert info.value.exit_code == 1 and "\n" not in text


def test_a_folder_of_another_user_is_refused(seeded, monkeypatch):
    monkeypatch.setattr(cache.os, "geteuid", lambda: seeded.stat().st_uid + 1)
    with pytest.raises(EnvironmentFault, match=f"unsafe compile cache {seeded}: owned by uid .*--cache-dir"):
        load_compiled(_tiny())


@pytest.mark.parametrize("which", ["library", "record"])
@pytest.mark.parametrize("mode", [0o464, 0o446])
def test_a_library_or_record_others_can_write_is_refused(seeded, which, mode):
    library = _library(seeded)
    target = library if which == "library" else _record(library)
    target.chmod(mode)
    with pytest.raises(EnvironmentFault, match=f"unsafe file in the compile cache {target}: it is writable by group or others"):
        load_compiled(_tiny())


@pytest.mark.skipif(os.geteuid() != 0, reason="giving a file to another user takes root")
def test_a_library_of_another_user_is_refused(seeded):
    library = _library(seeded)
    os.chown(library, 65534, 65534)
    with pytest.raises(EnvironmentFault, match=f"unsafe file in the compile cache {library}: it is owned by uid 65534"):
        load_compiled(_tiny())


@pytest.mark.parametrize("which", ["library", "record"])
@pytest.mark.parametrize("kind", ["symlink", "fifo", "folder"])
def test_a_link_fifo_or_folder_under_the_name_is_refused(seeded, tmp_path, which, kind):
    library = _library(seeded)
    target = library if which == "library" else _record(library)
    elsewhere = tmp_path / "elsewhere"
    os.replace(target, elsewhere)
    if kind == "symlink":
        target.symlink_to(elsewhere)  # the right bytes, but a link could be pointed anywhere
    elif kind == "fifo":
        os.mkfifo(target, 0o600)  # refused, not waited on
    else:
        target.mkdir(mode=0o700)
    why = "it is a symbolic link" if kind == "symlink" else "it is not a regular file"
    with pytest.raises(EnvironmentFault, match=f"unsafe file in the compile cache {target}: {why}"):
        load_compiled(_tiny())


def test_under_a_group_writable_umask_the_cache_is_private_and_its_files_pass_the_checks(tmp_path, monkeypatch):
    folder = tmp_path / "a" / "b"
    monkeypatch.setenv(ENV, str(folder))
    old = os.umask(0o002)  # gcc's output would be 0o775, which the checks refuse
    try:
        assert load_compiled(_tiny()).compiled_now
    finally:
        os.umask(old)
    assert stat.S_IMODE(folder.stat().st_mode) == 0o700
    library = _library(folder)
    assert stat.S_IMODE(library.stat().st_mode) == 0o444 and _record_matches(library)
    assert not load_compiled(_tiny()).compiled_now


def test_a_file_where_the_folder_should_be_is_an_environment_fault(tmp_path, monkeypatch):
    monkeypatch.setenv(ENV, str(tmp_path / "file"))
    (tmp_path / "file").write_text("")
    with pytest.raises(EnvironmentFault, match="is not a folder"):
        load_compiled(_tiny())


def test_a_read_only_folder_loads_a_valid_library_and_cannot_build_one(seeded, tmp_path):
    empty = tmp_path / "empty"
    empty.mkdir(mode=0o700)
    parent = tmp_path / "parent"
    parent.mkdir(mode=0o700)
    for folder in (seeded, empty, parent):
        folder.chmod(0o500)
    try:
        valid, unbuildable, uncreatable = _lines(_child(seeded, empty, parent / "cache", prefix=_modes_honoured()))
    finally:
        for folder in (seeded, empty, parent):
            folder.chmod(0o700)
    assert valid["compiled"] is False and valid["library"] == str(_library(seeded))
    np.testing.assert_allclose(valid["value"], EXPECTED)
    assert unbuildable == {"error": f"cannot write the compile cache {empty}: permission denied; "
                                    "fix it and continue with --resume", "exit_code": 1}
    assert uncreatable["exit_code"] == 1
    assert uncreatable["error"].startswith(f"cannot create the compile cache {parent / 'cache'}: permission denied")
    assert os.listdir(empty) == []


def _mounts_allowed() -> bool:
    unshare = shutil.which("unshare")
    return os.geteuid() == 0 and unshare is not None and subprocess.run(
        [unshare, "-m", "true"], capture_output=True).returncode == 0


@pytest.mark.skipif(not _mounts_allowed(), reason="a private full file system takes root and unshare")
def test_a_full_disk_is_an_environment_fault(tmp_path):
    folder = tmp_path / "full"
    folder.mkdir(mode=0o700)
    fill = f"mount -t tmpfs -o size=64k,mode=0700 tmpfs {folder} && (cat /dev/zero > {folder}/fill 2>/dev/null; true)"
    script = f'{fill} && exec "$@"'
    result = _child(folder, prefix=["unshare", "-m", "sh", "-c", script, "sh"])
    (line,) = _lines(result)
    assert line == {"error": f"cannot write the compile cache {folder}: no space left on device; "
                             "fix it and continue with --resume", "exit_code": 1}


def test_two_processes_building_one_key_make_one_library(tmp_path):
    folder, barrier = tmp_path / "cache", tmp_path / "barrier"
    barrier.mkdir()
    slow_cc = tmp_path / "slow-cc"  # holds the first build open long enough for the second to arrive
    slow_cc.write_text(f'#!/bin/sh\nsleep 0.3\nexec {shutil.which("gcc")} "$@"\n')
    slow_cc.chmod(0o755)
    env = {"CC": str(slow_cc), "BARRIER": str(barrier), "PEERS": "2"}
    procs = [_child(folder, env=env, wait=False) for _ in range(2)]
    results = [p.communicate(timeout=60) for p in procs]
    assert all(p.returncode == 0 for p in procs), [err for _, err in results]
    lines = [json.loads(out) for out, _ in results]
    assert sorted(line["compiled"] for line in lines) == [False, True]  # the second waited, then loaded
    assert lines[0]["library"] == lines[1]["library"]
    for line in lines:
        np.testing.assert_allclose(line["value"], EXPECTED)
    library = _library(folder)
    assert sorted(os.listdir(folder)) == sorted([library.name, _record(library).name, f".{library.stem}.lock"])
    assert _record_matches(library)


SOURCE = '__attribute__((visibility("default"))) double triple(double x) { return 3 * x; }\n'
FLAGS = ("-O2", "-fPIC", "-shared", "-fvisibility=hidden")


def _triple(lib: ctypes.CDLL) -> float:
    fn = lib.triple
    fn.restype, fn.argtypes = ctypes.c_double, [ctypes.c_double]
    return fn(2.0)


@pytest.mark.parametrize("data", ["planted", b"", b"garbage\n" * 64, b"\x7fELF" + bytes(range(256)) * 8],
                         ids=["planted", "empty", "text", "elf-magic"])
def test_a_planted_or_garbage_library_of_c_source_is_rebuilt_never_loaded(tmp_path, monkeypatch, data):
    seed, folder = tmp_path / "seed", tmp_path / "cache"
    monkeypatch.setenv(ENV, str(seed))
    assert _triple(load_library("triple", SOURCE, FLAGS)) == 6.0
    shutil.copytree(seed, folder)  # a path this process has not loaded from
    monkeypatch.setenv(ENV, str(folder))
    library = _library(folder)
    assert library.name.startswith("triple_") and _record_matches(library)
    marker = tmp_path / "planted-code-ran"
    if data == "planted":
        os.replace(_planted(tmp_path, marker), library)  # its record now vouches for other bytes
    else:
        _overwrite(library, data)
    assert _triple(load_library("triple", SOURCE, FLAGS)) == 6.0  # loading the bad bytes would raise
    assert not marker.exists() and _record_matches(library)
    assert sorted(os.listdir(folder)) == sorted([library.name, _record(library).name, f".{library.stem}.lock"])


def test_c_source_in_a_read_only_folder_is_an_environment_fault(tmp_path):
    empty = tmp_path / "empty"
    empty.mkdir(mode=0o500)
    child = textwrap.dedent(f"""
        from gainbench.sim.compile import load_library
        from gainbench.sim.errors import EnvironmentFault
        try:
            load_library("triple", {SOURCE!r}, {FLAGS!r})
        except EnvironmentFault as exc:
            print(exc)
    """)
    try:
        result = subprocess.run([*_modes_honoured(), sys.executable, "-c", child], env={**os.environ, ENV: str(empty)},
                                capture_output=True, text=True, timeout=60)
    finally:
        empty.chmod(0o700)
    assert result.returncode == 0, result.stderr
    assert result.stdout == (f"cannot write the compile cache {empty}: permission denied; "
                             "fix it and continue with --resume\n")
    assert os.listdir(empty) == []


def test_cache_dir_precedence(tmp_path, monkeypatch):
    monkeypatch.setenv("HOME", str(tmp_path / "home"))
    monkeypatch.delenv(ENV, raising=False)
    assert cache_dir() == tmp_path / "home" / ".cache" / "gainbench"
    monkeypatch.setenv(ENV, "")
    assert cache_dir() == tmp_path / "home" / ".cache" / "gainbench"
    monkeypatch.setenv(ENV, str(tmp_path / "env"))
    assert cache_dir() == tmp_path / "env"
    assert cache_dir(tmp_path / "override") == tmp_path / "override"
    assert cache_dir("~/mine") == tmp_path / "home" / "mine"
    monkeypatch.chdir(tmp_path)
    assert cache_dir("relative") == tmp_path / "relative"
    assert not (tmp_path / "override").exists()  # resolving a name creates nothing


def test_use_cache_dir_checks_the_folder_and_hands_it_to_later_workers(tmp_path, monkeypatch):
    monkeypatch.setenv(ENV, str(tmp_path / "before"))
    monkeypatch.chdir(tmp_path)
    folder = use_cache_dir("chosen")
    assert folder == tmp_path / "chosen" and os.environ[ENV] == str(folder)
    assert stat.S_IMODE(folder.stat().st_mode) == 0o700
    worker = subprocess.run([sys.executable, "-c", "import os; print(os.environ['GAINBENCH_CACHE_DIR'])"],
                            cwd="/", capture_output=True, text=True, check=True)
    assert worker.stdout.strip() == str(folder)
    unsafe = tmp_path / "unsafe"
    unsafe.mkdir()
    unsafe.chmod(0o777)
    with pytest.raises(EnvironmentFault, match=f"chmod go-w {unsafe}"):
        use_cache_dir(unsafe)
    assert os.environ[ENV] == str(folder)  # a refused folder is not taken


def test_a_compile_error_is_an_environment_fault():
    assert issubclass(CompileError, EnvironmentFault) and CompileError("x").exit_code == 1
