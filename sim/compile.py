"""Generate C from a CasADi function, compile it once, cache the library on disk, load it.

The cache key is a SHA-256 of the generated source, the CasADi version, the compiler and its
flags, so any process (a worker, a later session) with the same function reuses the library
without compiling. Without a C compiler the function runs on CasADi's virtual machine, with a
warning, unless a compiler is required.

Loading a shared library runs its code, so the cache trusts nothing it did not write itself:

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

import fcntl
import hashlib
import os
import shutil
import stat
import subprocess
import tempfile
import time
import warnings
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path

import casadi as ca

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
_CHOOSE = "or choose another folder with --cache-dir or GAINBENCH_CACHE_DIR"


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


def checked_cache_dir(folder: Path) -> Path:
    """``folder``, created 0o700 if missing, once it is known to be a folder of the current user
    that group and others cannot write (else anyone could plant a library in it)."""
    try:
        folder.mkdir(mode=0o700, parents=True)
        os.chmod(folder, 0o700)  # mkdir's mode is masked by the umask
    except FileExistsError:
        pass
    except OSError as exc:
        raise EnvironmentFault(f"cannot create the compile cache {folder}: {_reason(exc)}; fix it, {_CHOOSE}") from exc
    try:
        st = os.stat(folder)
    except OSError as exc:
        raise EnvironmentFault(f"cannot use the compile cache {folder}: {_reason(exc)}; fix it, {_CHOOSE}") from exc
    if not stat.S_ISDIR(st.st_mode):
        raise EnvironmentFault(f"the compile cache {folder} is not a folder: remove it, {_CHOOSE}")
    if st.st_uid != os.geteuid():
        raise EnvironmentFault(f"unsafe compile cache {folder}: owned by uid {st.st_uid}, not by you "
                               f"(uid {os.geteuid()}), so its libraries cannot be trusted: {_CHOOSE[3:]}")
    if st.st_mode & 0o022:
        raise EnvironmentFault(f"unsafe compile cache {folder}: writable by group or others (mode "
                               f"{stat.S_IMODE(st.st_mode):04o}), so anyone could plant a library in it: "
                               f"fix it with `chmod go-w {folder}` and delete the files it holds (they are "
                               f"rebuilt), {_CHOOSE}")
    return folder


def find_compiler() -> str | None:
    """``$CC`` if set (an empty or missing one means: no compiler), else gcc or cc on PATH."""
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


def generate_source(fn: ca.Function) -> str:
    """The C source CasADi generates for ``fn`` (deterministic for the same graph)."""
    with tempfile.TemporaryDirectory() as tmp:
        name = f"{fn.name()}.c"
        cg = ca.CodeGenerator(name, {"with_header": False, "casadi_real": "double"})
        cg.add(fn)
        cg.generate(tmp + os.sep)
        return (Path(tmp) / name).read_text()


def load_compiled(fn: ca.Function, flags: tuple[str, ...] = DEFAULT_FLAGS, require_compiler: bool = False) -> CompiledFunction:
    """Load ``fn``'s library from the cache when its record vouches for it, else compile it
    into the cache first; load it with ``casadi.external``."""
    source = generate_source(fn)
    cc = find_compiler()
    ident = "\n".join([ca.__version__, str(cc), " ".join(flags), source])
    key = hashlib.sha256(ident.encode()).hexdigest()
    if cc is None:
        if require_compiler:
            raise CompileError("no C compiler found (set CC or install gcc): cannot compile the simulator")
        warnings.warn("no C compiler found: running the simulator on CasADi's virtual machine (much slower)",
                      RuntimeWarning, stacklevel=2)
        return CompiledFunction(fn, None, False, 0.0, key)
    entry = _Entry(checked_cache_dir(cache_dir()) / f"{fn.name()}_{key[:24]}.so")
    with _locked(entry.lock, exclusive=False):
        if _is_valid(entry):
            return CompiledFunction(_external(fn.name(), entry.library), entry.library, False, 0.0, key)
    with _locked(entry.lock, exclusive=True):
        if _is_valid(entry):  # another process built it while this one waited for the lock
            return CompiledFunction(_external(fn.name(), entry.library), entry.library, False, 0.0, key)
        start = time.perf_counter()
        _build(cc, flags, source, entry)
        seconds = time.perf_counter() - start
        return CompiledFunction(_external(fn.name(), entry.library), entry.library, True, seconds, key)


def _external(name: str, library: Path) -> ca.Function:
    try:
        return ca.external(name, str(library))
    except RuntimeError as exc:
        raise CompileError(f"could not load compiled simulator {library}: {exc}") from exc


@contextmanager
def _locked(path: Path, exclusive: bool) -> Iterator[None]:
    """Hold a ``flock`` on ``path`` (created 0o600). Where no lock file can be made (a read-only
    or full folder) none is needed: nobody can replace a library there, and a build fails with
    its own clear error. Without the lock nothing unsafe is loaded either: the checks and the
    record still apply; only a concurrent build could then be done twice."""
    try:
        fd = os.open(path, os.O_RDONLY | os.O_CREAT | os.O_NOFOLLOW | os.O_NONBLOCK | os.O_CLOEXEC, 0o600)
    except OSError:
        fd = None
    try:
        if fd is not None:
            try:
                fcntl.flock(fd, fcntl.LOCK_EX if exclusive else fcntl.LOCK_SH)
            except OSError:  # a file system without locks (some network mounts)
                pass
        yield
    finally:
        if fd is not None:
            os.close(fd)


def _is_valid(entry: _Entry) -> bool:
    """Whether the library exists and its record holds the SHA-256 of its bytes. Raises
    ``EnvironmentFault`` for a file that is not the user's own regular, protected file."""
    library = _digest(entry.library)
    if library is None:
        return False
    record = _read(entry.record, _RECORD_MAX + 1)
    return record is not None and record == _record_text(library, entry.library).encode()


def _record_text(digest: str, library: Path) -> str:
    """A ``sha256sum`` line: ``cd DIR && sha256sum -c NAME.so.sha256`` checks the library by hand."""
    return f"{digest}  {library.name}\n"


def _digest(path: Path) -> str | None:
    """The SHA-256 of a checked file's bytes, None if it does not exist."""
    with _opened(path) as f:
        return None if f is None else hashlib.file_digest(f, "sha256").hexdigest()


def _read(path: Path, limit: int) -> bytes | None:
    """Up to ``limit`` bytes of a checked file, None if it does not exist."""
    with _opened(path) as f:
        return None if f is None else f.read(limit)


@contextmanager
def _opened(path: Path) -> Iterator:
    """``path`` opened for reading (None if missing) once it is known to be a regular file of
    the current user that group and others cannot write. Never follows a symbolic link and
    never blocks (a FIFO planted under the name is refused, not waited on)."""
    try:
        fd = os.open(path, os.O_RDONLY | os.O_NOFOLLOW | os.O_NONBLOCK | os.O_CLOEXEC)
    except FileNotFoundError:
        fd = None
    except OSError as exc:
        if os.path.islink(path):  # O_NOFOLLOW refused it
            raise _unsafe(path, "it is a symbolic link") from exc
        raise EnvironmentFault(f"cannot read the compile cache {path}: {_reason(exc)}; fix it, {_CHOOSE}") from exc
    if fd is None:
        yield None
        return
    try:
        _check_file(path, os.fstat(fd))
    except BaseException:
        os.close(fd)
        raise
    with os.fdopen(fd, "rb") as f:
        yield f


def _check_file(path: Path, st: os.stat_result) -> None:
    """Refuse what the cache never writes: not a regular file, another user's, writable by others."""
    if not stat.S_ISREG(st.st_mode):
        raise _unsafe(path, "it is not a regular file")
    if st.st_uid != os.geteuid():
        raise _unsafe(path, f"it is owned by uid {st.st_uid}, not by you (uid {os.geteuid()})")
    if st.st_mode & 0o022:
        raise _unsafe(path, f"it is writable by group or others (mode {stat.S_IMODE(st.st_mode):04o})")


def _unsafe(path: Path, why: str) -> EnvironmentFault:
    return EnvironmentFault(f"unsafe file in the compile cache {path}: {why}, so it cannot be trusted: "
                            f"delete it (it is rebuilt), {_CHOOSE}")


def _build(cc: str, flags: tuple[str, ...], source: str, entry: _Entry) -> None:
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
            raise CompileError(f"{cc} failed on the generated simulator:\n{result.stderr[-2000:]}")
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
    return EnvironmentFault(f"cannot write the compile cache {folder}: {_reason(exc)}; "
                            f"fix it and continue with --resume")


def _reason(exc: OSError) -> str:
    """``exc``'s system message in lower case, e.g. ``permission denied``."""
    text = exc.strerror or str(exc)
    return text[:1].lower() + text[1:]
