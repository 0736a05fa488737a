"""Compile C source once, cache the shared library on disk, load it: a CasADi function's
generated C (``load_compiled``) or any C source (``load_library``).

The cache key is a SHA-256 of the source, the compiler and its flags (and, for a CasADi
function, the CasADi version), so any process (a worker, a later session) with the same source
reuses the library without compiling. Without a C compiler a CasADi function runs on CasADi's
virtual machine, with a warning, unless a compiler is required.

Loading a shared library runs its code, so the cache trusts nothing it did not write itself
(the folder, file and lock checks are ``sim.cache_files``'):

- the folder must belong to the current user and not be writable by group or others (a missing
  one is created 0o700); every file is opened without following links and must be a regular
  file owned by the user, not writable by group or others;
- each library ``NAME_KEY.so`` has a record ``NAME_KEY.so.sha256`` (``sha256sum`` format) with
  the SHA-256 of its bytes, written when it was built. A library whose record is missing or
  does not match (planted, truncated, empty, garbage) is never loaded: it is rebuilt;
- a build compiles to a temporary name and renames the library, then its record, into place
  under an exclusive ``flock`` of ``.NAME_KEY.lock``; a reader hashes and loads under a shared
  one, so the bytes it loads are the bytes it checked, and a second builder that waited finds
  the first one's library and loads it instead of compiling again. A crash between the two
  renames leaves a pair that does not match, which the next run rebuilds.
"""
from __future__ import annotations

import ctypes
import hashlib
import os
import re
import shutil
import subprocess
import tempfile
import time
import warnings
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import casadi as ca

from .cache_files import (FilesHeld, checked_cache_dir, file_digest, locked, measured, named, read_checked, reason,
                          remove_entry)
from .errors import CompileError, EnvironmentFault

# -fvisibility=hidden keeps CasADi's helpers (casadi_sq, casadi_fabs, ...) out of the PLT so they inline;
# only the CASADI_SYMBOL_EXPORT entry points stay visible to casadi.external.
DEFAULT_FLAGS = ("-O3", "-fPIC", "-shared", "-fvisibility=hidden",
                 "-DCASADI_SYMBOL_EXPORT=__attribute__((visibility(\"default\")))", "-fno-math-errno")

ENV_VAR = "GAINBENCH_CACHE_DIR"
RECORD_SUFFIX = ".sha256"
# Libraries and records are read-only, for the user too: rewriting a library in place (rather than
# replacing it) crashes every process that has it loaded, with SIGBUS. (gcc's output mode would
# follow the umask: 0o775 under umask 002, which the checks refuse.)
FILE_MODE = 0o444
_RECORD_MAX = 4096  # bytes: a longer record is garbage, not read
_SIMULATOR = "the generated simulator"  # what a CompileError about load_compiled's library names


def cache_dir(override: str | Path | None = None, configured: str | Path | None = None) -> Path:
    """The compile cache folder, by the one precedence every caller uses.

    Parameters
    ----------
    override : str, Path or None
        The folder asked for explicitly (``--cache-dir``): it wins.
    configured : str, Path or None
        The folder a campaign names (its ``cache_dir`` key): used when neither ``override`` nor
        ``$GAINBENCH_CACHE_DIR`` names one. (``--cache-dir`` sets that variable for the rest of
        the process and its workers, so it stays first there too.)

    Returns
    -------
    Path
        ``override``, else ``$GAINBENCH_CACHE_DIR``, else ``configured``, else
        ``~/.cache/gainbench`` (an empty value counts as unset), as an absolute path. Only the
        name is resolved; ``use_cache_dir`` (and every build) creates and checks the folder.
    """
    chosen = next((c for c in (override, os.environ.get(ENV_VAR), configured) if c not in (None, "")),
                  Path.home() / ".cache" / "gainbench")
    return Path(os.path.abspath(Path(chosen).expanduser()))


def use_cache_dir(path: str | Path | None = None, configured: str | Path | None = None) -> Path:
    """Make the folder ``cache_dir(path, configured)`` names this process's compile cache.

    Parameters
    ----------
    path : str, Path or None
        The folder asked for explicitly (``--cache-dir``).
    configured : str, Path or None
        A campaign's ``cache_dir``, below ``path`` and ``$GAINBENCH_CACHE_DIR``.

    Returns
    -------
    Path
        The folder, checked (created 0o700 if missing) and set as ``$GAINBENCH_CACHE_DIR``, so
        workers started afterwards inherit it. Raises ``EnvironmentFault`` for a folder that is
        unsafe or cannot be created.
    """
    folder = checked_cache_dir(cache_dir(path, configured))
    os.environ[ENV_VAR] = str(folder)
    return folder


def find_compiler() -> str | None:
    """``$CC`` if set (an empty or missing one means: no compiler), else gcc or cc on PATH.

    Returns
    -------
    str or None
        The compiler's full path, or None when there is none (the simulator then runs on
        CasADi's virtual machine).
    """
    if "CC" in os.environ:
        cc = os.environ["CC"]
        return shutil.which(cc) if cc else None
    return shutil.which("gcc") or shutil.which("cc")


@dataclass(frozen=True)
class CompiledFunction:
    """A loaded function and how it was obtained."""

    function: ca.Function
    library: Path | None  # None when running on CasADi's virtual machine
    compiled_now: bool  # True when this call ran the compiler
    compile_seconds: float
    key: str


@dataclass(frozen=True)
class _Entry:
    """The files of one cached function: the library, its SHA-256 record and its lock."""

    library: Path

    @property
    def record(self) -> Path:
        return self.library.with_name(self.library.name + RECORD_SUFFIX)

    @property
    def lock(self) -> Path:
        return self.library.with_name(f".{self.library.stem}.lock")


LIBRARY_NAME = re.compile(r"[A-Za-z0-9_]+_[0-9a-f]{24}\.so")
"""The names of the libraries the cache builds (``NAME_KEY.so``, KEY 24 hex digits)."""


def compiled_held(folder: Path) -> FilesHeld:
    """The compiled libraries a cache folder holds (records not counted) and the bytes of the
    libraries and their records together.

    Parameters
    ----------
    folder : Path
        The cache folder (checked by the caller).

    Returns
    -------
    FilesHeld
        How many libraries, and the bytes of them and their records.
    """
    libraries = named(folder, LIBRARY_NAME)
    records = [_Entry(library).record for library in libraries]
    return FilesHeld(measured(libraries).files, measured(libraries + records).bytes)


def clear_compiled(folder: Path) -> int:
    """Remove every compiled library of a cache folder and its record, each under its exclusive
    lock (the record first: a reader then rebuilds rather than loading half an entry).

    Parameters
    ----------
    folder : Path
        The cache folder (checked by the caller).

    Returns
    -------
    int
        How many libraries were removed.
    """
    removed = 0
    for library in named(folder, LIBRARY_NAME):
        entry = _Entry(library)
        remove_entry(entry.lock, [entry.record, entry.library])
        removed += 1
    return removed


def generate_source(fn: ca.Function) -> str:
    """The C source CasADi generates for ``fn`` (deterministic for the same graph).

    Parameters
    ----------
    fn : casadi.Function
        The function to generate code for.

    Returns
    -------
    str
        The C source; it is part of the cache key.
    """
    with tempfile.TemporaryDirectory() as tmp:
        name = f"{fn.name()}.c"
        cg = ca.CodeGenerator(name, {"with_header": False, "casadi_real": "double"})
        cg.add(fn)
        cg.generate(tmp + os.sep)
        return (Path(tmp) / name).read_text()


def load_compiled(fn: ca.Function, flags: tuple[str, ...] = DEFAULT_FLAGS, require_compiler: bool = False) -> CompiledFunction:
    """Load ``fn``'s library from the cache when its record vouches for it, else compile it
    into the cache first; load it with ``casadi.external``.

    Parameters
    ----------
    fn : casadi.Function
        The function to compile.
    flags : tuple of str
        The compiler flags (part of the cache key).
    require_compiler : bool
        Raise ``CompileError`` when there is no C compiler, instead of warning and running ``fn``
        on CasADi's virtual machine.

    Returns
    -------
    CompiledFunction
        The loaded function, its library (None on the virtual machine), whether this call
        compiled it and in how many seconds, and its cache key (SHA-256 of the CasADi version,
        compiler, flags and source).
    """
    source = generate_source(fn)
    cc = find_compiler()
    key = _key(ca.__version__, str(cc), " ".join(flags), source)
    if cc is None:
        if require_compiler:
            raise CompileError("no C compiler found (set CC or install gcc): cannot compile the simulator")
        warnings.warn("no C compiler found: running the simulator on CasADi's virtual machine (much slower)",
                      RuntimeWarning, stacklevel=2)
        return CompiledFunction(fn, None, False, 0.0, key)
    built = _cached(fn.name(), key, cc, flags, source, lambda library: _external(fn.name(), library), _SIMULATOR)
    return CompiledFunction(built.loaded, built.library, built.compiled_now, built.seconds, key)


def load_library(name: str, source: str, flags: tuple[str, ...]) -> ctypes.CDLL:
    """Load the shared library built from C ``source`` from the cache when its record vouches
    for it, else compile it into the cache first; load it with ``ctypes``.

    The library is kept, checked, locked and rebuilt exactly as ``load_compiled``'s are (the
    module's docstring says how).

    Parameters
    ----------
    name : str
        The library's name in the cache (``NAME_KEY.so``), e.g. ``gainbench_affine``.
    source : str
        The C source; it should export its entry points (``-fvisibility=hidden`` in ``flags``
        hides everything else).
    flags : tuple of str
        The compiler flags, ``-shared -fPIC`` among them (part of the cache key).

    Returns
    -------
    ctypes.CDLL
        The loaded library, its key the SHA-256 of the compiler, flags and source. Raises
        ``CompileError`` when there is no C compiler or it fails on ``source``, and
        ``EnvironmentFault`` for an unsafe or unwritable cache folder.
    """
    cc = find_compiler()
    if cc is None:
        raise CompileError(f"no C compiler found (set CC or install gcc): cannot compile {name}")
    key = _key(cc, " ".join(flags), source)
    return _cached(name, key, cc, flags, source, _cdll, name).loaded


def optional_library(name: str, source: str, flags: tuple[str, ...]) -> ctypes.CDLL | None:
    """``load_library``'s library, or None on a machine without a C compiler (the caller then
    falls back to its pure-Python path); a compiler that fails on ``source`` still raises.

    Parameters
    ----------
    name : str
        The library's name in the cache.
    source : str
        The C source.
    flags : tuple of str
        The compiler flags.

    Returns
    -------
    ctypes.CDLL or None
        The loaded library, or None without a C compiler.
    """
    if find_compiler() is None:
        return None
    return load_library(name, source, flags)


def loaded_once(load: Callable[[], object]) -> Callable[[], object]:
    """``load`` called until it gives something, then that kept: a library's typed entry points,
    loaded once per process, but a None (no C compiler at that moment, e.g. a test that hid it)
    never kept, so a compiler found later is used.

    Parameters
    ----------
    load : callable
        Loads the entry points, or returns None without a compiler.

    Returns
    -------
    callable
        The same, remembering its first result that is not None.
    """
    kept: list = []

    def once():
        if not kept:
            value = load()
            if value is None:
                return None
            kept.append(value)
        return kept[0]
    once.__doc__, once.__name__ = load.__doc__, load.__name__
    return once


def _key(*parts: str) -> str:
    """The SHA-256 of the parts, one a line: a library's cache key."""
    return hashlib.sha256("\n".join(parts).encode()).hexdigest()


@dataclass(frozen=True)
class _Built:
    """A library from the cache, loaded, and whether this call compiled it (and how long that took)."""

    loaded: object
    library: Path
    compiled_now: bool
    seconds: float


def _cached(name: str, key: str, cc: str, flags: tuple[str, ...], source: str,
            load: Callable[[Path], object], what: str) -> _Built:
    """The library ``NAME_KEY.so`` of ``source``, loaded by ``load`` under a shared lock once its
    record vouches for it, else built under an exclusive one first (unless another process built
    it while this one waited). ``what`` names the source in a compiler's error."""
    entry = _Entry(checked_cache_dir(cache_dir()) / f"{name}_{key[:24]}.so")
    with locked(entry.lock, exclusive=False):
        if _is_valid(entry):
            return _Built(load(entry.library), entry.library, False, 0.0)
    with locked(entry.lock, exclusive=True):
        if _is_valid(entry):  # another process built it while this one waited for the lock
            return _Built(load(entry.library), entry.library, False, 0.0)
        start = time.perf_counter()
        _build(cc, flags, source, entry, what)
        seconds = time.perf_counter() - start
        return _Built(load(entry.library), entry.library, True, seconds)


def _cdll(library: Path) -> ctypes.CDLL:
    try:
        return ctypes.CDLL(str(library))
    except OSError as exc:
        raise CompileError(f"could not load compiled library {library}: {exc}") from exc


def _external(name: str, library: Path) -> ca.Function:
    try:
        return ca.external(name, str(library))
    except RuntimeError as exc:
        raise CompileError(f"could not load compiled simulator {library}: {exc}") from exc


def _is_valid(entry: _Entry) -> bool:
    """Whether the library exists and its record holds the SHA-256 of its bytes. Raises
    ``EnvironmentFault`` for a file that is not the user's own regular, protected file."""
    library = file_digest(entry.library)
    if library is None:
        return False
    record = read_checked(entry.record, _RECORD_MAX + 1)
    return record is not None and record == _record_text(library, entry.library).encode()


def _record_text(digest: str, library: Path) -> str:
    """A ``sha256sum`` line: ``cd DIR && sha256sum -c NAME.so.sha256`` checks the library by hand."""
    return f"{digest}  {library.name}\n"


def _build(cc: str, flags: tuple[str, ...], source: str, entry: _Entry, what: str) -> None:
    """Compile ``source`` to a temporary library, then rename it and its record into place."""
    folder = entry.library.parent
    made: list[str] = []
    try:
        tmp_so = _temp(folder, ".so", made)
        tmp_c = tmp_so[:-3] + ".c"
        made.append(tmp_c)
        _write(folder, tmp_c, source.encode())
        result = subprocess.run([cc, *flags, tmp_c, "-o", tmp_so, "-lm"], capture_output=True, text=True)
        if result.returncode != 0:
            raise CompileError(f"{cc} failed on {what}:\n{result.stderr[-2000:]}")
        try:
            os.chmod(tmp_so, FILE_MODE)
            with open(tmp_so, "rb") as f:
                digest = hashlib.file_digest(f, "sha256").hexdigest()
        except OSError as exc:
            raise _unwritable(folder, exc) from exc
        tmp_record = _temp(folder, RECORD_SUFFIX, made, _record_text(digest, entry.library).encode())
        try:  # atomic each: a reader sees the old file or the whole new one, never a part
            os.replace(tmp_so, entry.library)
            os.replace(tmp_record, entry.record)
        except OSError as exc:
            raise _unwritable(folder, exc) from exc
    finally:
        for leftover in made:
            if os.path.exists(leftover):
                os.unlink(leftover)


def _temp(folder: Path, suffix: str, made: list[str], data: bytes = b"") -> str:
    """A new file ``.tmp-*SUFFIX`` in ``folder`` holding ``data`` (FILE_MODE when not empty),
    noted in ``made`` for clean-up."""
    try:
        fd, name = tempfile.mkstemp(prefix=".tmp-", suffix=suffix, dir=folder)
    except OSError as exc:
        raise _unwritable(folder, exc) from exc
    made.append(name)
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(data)
        if data:
            os.chmod(name, FILE_MODE)
    except OSError as exc:
        raise _unwritable(folder, exc) from exc
    return name


def _write(folder: Path, name: str, data: bytes) -> None:
    """``data`` into the new file ``name`` (the C source gcc reads)."""
    try:
        with open(name, "xb") as f:
            f.write(data)
    except OSError as exc:
        raise _unwritable(folder, exc) from exc


def _unwritable(folder: Path, exc: OSError) -> EnvironmentFault:
    return EnvironmentFault(f"cannot write the compile cache {folder}: {reason(exc)}; "
                            f"fix it and continue with --resume")


__all__ = ["CompiledFunction", "DEFAULT_FLAGS", "ENV_VAR", "FILE_MODE", "LIBRARY_NAME", "RECORD_SUFFIX", "cache_dir",
           "clear_compiled", "compiled_held", "find_compiler",
           "generate_source", "load_compiled", "load_library", "loaded_once", "optional_library", "use_cache_dir"]
