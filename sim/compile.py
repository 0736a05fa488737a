"""Generate C from a CasADi function, compile it once, cache the library on disk, load it.

The cache key is a SHA-256 of the generated source, the CasADi version, the compiler and its
flags, so any process (a worker, a later session) with the same function reuses the library
without compiling. Compilation writes to a temporary name and renames into place, which makes
two processes compiling the same function at once safe. Without a C compiler the function runs
on CasADi's virtual machine, with a warning, unless a compiler is required.
"""
from __future__ import annotations

import hashlib
import os
import shutil
import subprocess
import tempfile
import time
import warnings
from dataclasses import dataclass
from pathlib import Path

import casadi as ca

from .errors import CompileError

# -fvisibility=hidden keeps CasADi's helpers (casadi_sq, casadi_fabs, ...) out of the PLT so they inline;
# only the CASADI_SYMBOL_EXPORT entry points stay visible to casadi.external.
DEFAULT_FLAGS = ("-O3", "-fPIC", "-shared", "-fvisibility=hidden",
                 "-DCASADI_SYMBOL_EXPORT=__attribute__((visibility(\"default\")))", "-fno-math-errno")


def cache_dir() -> Path:
    """``$GAINBENCH_CACHE_DIR`` or ``~/.cache/gainbench``."""
    root = os.environ.get("GAINBENCH_CACHE_DIR") or Path.home() / ".cache" / "gainbench"
    path = Path(root)
    path.mkdir(parents=True, exist_ok=True)
    return path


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


def generate_source(fn: ca.Function) -> str:
    """The C source CasADi generates for ``fn`` (deterministic for the same graph)."""
    with tempfile.TemporaryDirectory() as tmp:
        name = f"{fn.name()}.c"
        cg = ca.CodeGenerator(name, {"with_header": False, "casadi_real": "double"})
        cg.add(fn)
        cg.generate(tmp + os.sep)
        return (Path(tmp) / name).read_text()


def load_compiled(fn: ca.Function, flags: tuple[str, ...] = DEFAULT_FLAGS, require_compiler: bool = False) -> CompiledFunction:
    """Compile (or reuse from the cache) ``fn`` and load it with ``casadi.external``."""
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
    folder = cache_dir()
    library = folder / f"{fn.name()}_{key[:24]}.so"
    compiled_now, seconds = False, 0.0
    if not library.exists():
        start = time.perf_counter()
        _compile(cc, flags, source, folder, library)
        seconds = time.perf_counter() - start
        compiled_now = True
    try:
        loaded = ca.external(fn.name(), str(library))
    except RuntimeError as exc:
        raise CompileError(f"could not load compiled simulator {library}: {exc}") from exc
    return CompiledFunction(loaded, library, compiled_now, seconds, key)


def _compile(cc: str, flags: tuple[str, ...], source: str, folder: Path, library: Path) -> None:
    fd, tmp_so = tempfile.mkstemp(prefix=".tmp-", suffix=".so", dir=folder)
    os.close(fd)
    tmp_c = tmp_so[:-3] + ".c"
    Path(tmp_c).write_text(source)
    try:
        result = subprocess.run([cc, *flags, tmp_c, "-o", tmp_so, "-lm"], capture_output=True, text=True)
        if result.returncode != 0:
            raise CompileError(f"{cc} failed on the generated simulator:\n{result.stderr[-2000:]}")
        os.replace(tmp_so, library)  # atomic: a concurrent reader sees the old name or the whole file
    finally:
        for leftover in (tmp_c, tmp_so):
            if os.path.exists(leftover):
                os.unlink(leftover)
