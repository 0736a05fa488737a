"""A 10 s UR5 simulation four ways, timed side by side in one run (issue 13, section 5).

The closed loop is the same everywhere: RK4 at 1 ms, PD+ with the feedforward (9) of the
nominal model, u = M_n(q) q_d'' + C_n(q, q') q_d' + g_n(q) + K_p e + K_d e', and the plant
q'' = M^-1 (u - C q' - g) of the actual model. The payload is a point mass at the payload frame
(tool0; nominal 1.5 kg, actual 3 kg), added in Pinocchio to the inertia of the body that
carries tool0. The rows:

- a Python RK4 loop calling Pinocchio (``pin.crba``, ``pin.computeCoriolisMatrix``,
  ``pin.computeGeneralizedGravity`` for the feedforward, ``pin.aba`` for the plant): what a
  Python user writes; the first ratio column is against it;
- the same loop in C++ on Pinocchio (benchmarks/pinocchio_cpp/arm6_loop.cpp), built once
  against the headers and libraries of the ``pin`` wheel (plus cmeel-eigen and
  cmeel-urdfdom-headers) into gainbench's compile cache, under pinocchio_cpp/ (g++ takes about
  20 s and 1 GB; the library is reused while the source, the flags and the compiler stay the
  same); the second ratio column is against it;
- the compiled gainbench closed loop, one run and a batch of 64 (theta, payload) runs, through
  the public API (``load_design("examples/ur5_linear.toml")``, ``Simulator``, ``run``,
  ``run_batch``). Without that file, or without URDF arms in gainbench, these rows say
  "skipped: ..." and why.

Every loop runs the same case: the design file's trajectory, gains, payloads and initial state
when gainbench can load it, else the script's own (``BUILTIN``: sinusoids about the UR5's home
pose, zero initial error, gains with a 20 rad/s bandwidth; ``--print-design`` prints it as a
design file). Every loop reads the reference from a table computed once (as the compiled loop
does), row i at t = i dt / 2. The final states of the Python and C++ Pinocchio loops must agree
to AGREEMENT (1e-9), and gainbench's to GAINBENCH_AGREEMENT (1e-8, issue 13's cross-check),
else the comparison is not fair; the script says PASS or FAIL for these and for the floors of
issue 13 (FLOORS), and misses never change its exit status.

Times are wall seconds per 10 s run, the median over ``--repeat`` interleaved rounds (each
round times every loop once, so a change of load hits them alike); thread CPU time is shown
beside them (all threads' CPU for the batch). The machine's load average is printed with them.

Run from the repository root:
  python benchmarks/arm6_speed.py [--repeat N] [--markdown | --json] [--horizon S]
                                  [--design FILE] [--no-cpp] [--no-gainbench] [--cache-dir DIR]
  python benchmarks/arm6_speed.py --print-design > examples/ur5_linear.toml   # the built-in case
"""
from __future__ import annotations

import argparse
import ctypes
import hashlib
import importlib.metadata as metadata
import json
import os
import platform
import re
import shutil
import statistics
import subprocess
import sys
import time
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any, Callable

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
DESIGN = ROOT / "examples" / "ur5_linear.toml"
CPP_SOURCE = ROOT / "benchmarks" / "pinocchio_cpp" / "arm6_loop.cpp"
UR5_URDF = "ur_description/urdf/ur5_robot.urdf"  # inside example-robot-data's robots/ folder
BATCH = 64
MAX_HORIZON = 600.0  # s: the reference table of 6 joints takes 0.29 MB a simulated second
AGREEMENT = 1e-9  # max |x_python - x_cpp| at the horizon, rad and rad/s
GAINBENCH_AGREEMENT = 1e-8  # max |x_gainbench - x_python| at the horizon (issue 13, section 2)
FLOORS = {  # name: (metric, comparison, bound); checked only when the rows exist
    "compiled single run >= 3x faster than the C++ Pinocchio loop": ("single_vs_cpp", ">=", 3.0),
    "batch throughput >= 1.7x the single-run throughput": ("batch_vs_single", ">=", 1.7),
}
CXX_FLAGS = ("-O3", "-std=c++17", "-fPIC", "-shared")  # no -march=native: it breaks the ABI with the prebuilt library
LIBRARIES = ("pinocchio_parsers", "pinocchio_default")
DEFINE_TARGETS = ("pinocchio_headers", "pinocchio_parsers")  # their INTERFACE_COMPILE_DEFINITIONS are needed
NEEDED_FILES = {  # file under the cmeel prefix: the package that ships it
    "include/pinocchio/algorithm/aba.hpp": "pin",
    "include/eigen3/Eigen/Core": "cmeel-eigen",
    "include/urdfdom_headers/urdf_model/model.h": "cmeel-urdfdom-headers",
    "lib/libpinocchio_default.so": "pin",
    "lib/libpinocchio_parsers.so": "pin",
    "lib/cmake/pinocchio/pinocchioTargets.cmake": "pin",
}


class Skipped(Exception):
    """A row that cannot run on this machine or for this design; the message says why."""


@dataclass(frozen=True)
class Builtin:
    """The script's own case, used when examples/ur5_linear.toml cannot be loaded by gainbench."""

    home: tuple[float, ...] = (0.0, -np.pi / 2, np.pi / 2, -np.pi / 2, -np.pi / 2, 0.0)
    amplitude: tuple[float, ...] = (0.6, 0.4, 0.5, 0.5, 0.5, 0.8)  # rad
    frequency: tuple[float, ...] = (0.8, 1.0, 1.2, 1.4, 1.6, 1.8)  # rad/s: peak speed 1.44 rad/s < 3.15
    # k_p = 400 M_ii, k_d = 40 M_ii (M_ii the largest along the path): 20 rad/s, critically damped
    kp: tuple[float, ...] = (900.0, 1700.0, 500.0, 110.0, 100.0, 7.0)
    kd: tuple[float, ...] = (90.0, 170.0, 50.0, 11.0, 10.0, 0.7)
    payload: float = 3.0
    payload_nominal: float = 1.5
    frame: str = "tool0"
    offset: tuple[float, float, float] = (0.0, 0.0, 0.0)
    gravity: tuple[float, float, float] = (0.0, 0.0, -9.81)
    horizon: float = 10.0
    dt: float = 1e-3

    @property
    def q0(self) -> np.ndarray:
        """q_d(0): the run starts on the reference, at rest (q_d'(0) = 0)."""
        return np.add(self.home, self.amplitude)


BUILTIN = Builtin()


@dataclass(frozen=True, eq=False)
class Case:
    """Everything the Pinocchio loops need: model, payload, gains, step, start and reference table."""

    source: str
    urdf: Path
    frame: str
    offset: np.ndarray
    gravity: np.ndarray
    payload: float
    payload_nominal: float
    kp: np.ndarray
    kd: np.ndarray
    x0: np.ndarray
    dt: float
    steps: int
    table: np.ndarray = field(repr=False)  # (2 steps + 1) x 3n: [q_d, q_d', q_d''] at t = i dt / 2

    @property
    def n(self) -> int:
        return len(self.kp)

    @property
    def horizon(self) -> float:
        return self.steps * self.dt


def log(message: str, quiet: bool) -> None:
    """Progress to stderr (stdout is kept for the table or the JSON object)."""
    if not quiet:
        print(message, file=sys.stderr, flush=True)


def half_step_times(dt: float, steps: int) -> np.ndarray:
    """The times of the reference table: i dt / 2 for i = 0 .. 2 steps."""
    return np.arange(2 * steps + 1) * (dt / 2)


def sinusoid_table(b: Builtin, steps: int) -> np.ndarray:
    """The built-in reference q_d = home + A cos(w t) and its two derivatives at half_step_times."""
    t = half_step_times(b.dt, steps)[:, None]
    a, w = np.asarray(b.amplitude), np.asarray(b.frequency)
    return np.hstack([b.home + a * np.cos(w * t), -a * w * np.sin(w * t), -a * w**2 * np.cos(w * t)])


def steps_for(horizon: float, dt: float) -> int:
    """Whole RK4 steps of a horizon, rounded as gainbench's Scenario.steps does."""
    return max(1, round(horizon / dt))


def robots_dir() -> Path:
    """example-robot-data's robots/ folder (the URDFs ship inside the wheel: no download)."""
    try:
        dist = metadata.distribution("example-robot-data")
    except metadata.PackageNotFoundError:
        raise Skipped("example-robot-data is not installed (pip install example-robot-data)") from None
    return Path(dist.locate_file("cmeel.prefix/share/example-robot-data/robots"))


def builtin_case(horizon: float | None) -> Case:
    """The script's own UR5 case over ``horizon`` seconds (default BUILTIN.horizon)."""
    b = BUILTIN
    steps = steps_for(horizon or b.horizon, b.dt)
    return Case("built-in (BUILTIN in benchmarks/arm6_speed.py)", robots_dir() / UR5_URDF, b.frame,
                np.asarray(b.offset), np.asarray(b.gravity), b.payload, b.payload_nominal, np.asarray(b.kp),
                np.asarray(b.kd), np.concatenate([b.q0, np.zeros(6)]), b.dt, steps, sinusoid_table(b, steps))


def builtin_design_toml() -> str:
    """BUILTIN as a gainbench design file (issue 13's format), for examples/ur5_linear.toml."""
    b = BUILTIN

    def vec(values) -> str:
        return "[" + ", ".join(repr(float(v)) for v in values) + "]"

    def per_joint(values) -> str:
        return "[" + ", ".join(f"[{float(v)!r}]" for v in values) + "]"

    return "\n".join([
        'name = "ur5_linear"',
        'description = "UR5, linear PD+, 3 kg payload (1.5 kg nominal): the case of benchmarks/arm6_speed.py"',
        "", "[robot]", 'builtin = "ur5"', "[robot.payload]", f'link = "{b.frame}"', f"offset = {vec(b.offset)}",
        "", "[trajectory]", 'kind = "sinusoids"', f"offset = {vec(b.home)}", f"amplitude = {per_joint(b.amplitude)}",
        f"frequency = {per_joint(b.frequency)}", f"phase = {per_joint([0.0] * 6)}",
        "", "[scenario]", f"horizon = {b.horizon!r}", f"dt = {b.dt!r}", f"q0 = {vec(b.q0)}", f"v0 = {vec([0.0] * 6)}",
        f"payload = {b.payload!r}", f"payload_nominal = {b.payload_nominal!r}",
        "", "[controller]", 'family = "linear_pd"', "[controller.gains]", f"kp = {vec(b.kp)}", f"kd = {vec(b.kd)}", ""])


def design_scenario(design, horizon: float | None):
    """The design's scenario, over ``horizon`` seconds when given (tail window reset if it no longer fits)."""
    sc = design.scenario
    if horizon is None:
        return sc
    tail = sc.tail_start if sc.tail_start is not None and sc.tail_start < horizon else None
    return replace(sc, horizon=horizon, tail_start=tail)


def design_case(path: Path, horizon: float | None) -> tuple[Any, Case]:
    """(gainbench Design, Case) of a design file; Skipped when gainbench cannot load it or the
    Pinocchio loops cannot run the same closed loop (a family other than linear_pd, friction, ...)."""
    from gainbench.design.files import load_design, read_toml
    from gainbench.sim.errors import GainbenchError

    if not path.is_file():
        raise Skipped(f"{display(path)} not found (URDF arms are not on this branch yet)")
    try:
        design = load_design(path)
    except GainbenchError as exc:
        raise Skipped(f"gainbench cannot load {display(path)}: {exc}") from None
    scenario = design_scenario(design, horizon)
    refuse_unmatched(design, scenario)
    robot = read_toml(path).get("robot", {})
    mount = robot.get("payload", {})
    theta = design.family.split(np.asarray(design.theta, float))
    n = design.robot.n
    q0 = np.zeros(n) if scenario.q0 is None else np.asarray(scenario.q0, float)
    v0 = np.zeros(n) if scenario.v0 is None else np.asarray(scenario.v0, float)
    steps = scenario.steps
    q, v, a = design.trajectory.evaluate(half_step_times(scenario.dt, steps))
    return design, Case(display(path), urdf_of(robot, path), str(mount.get("link", "tool0")),
                        vector3(mount.get("offset", (0.0, 0.0, 0.0)), "robot.payload.offset", path),
                        vector3(robot.get("gravity", (0.0, 0.0, -9.81)), "robot.gravity", path), scenario.payload,
                        scenario.payload_nominal, np.asarray(theta["kp"], float), np.asarray(theta["kd"], float),
                        np.concatenate([q0, v0]), scenario.dt, steps, np.ascontiguousarray(np.hstack([q, v, a])))


def vector3(value: Any, key: str, path: Path) -> np.ndarray:
    """``value`` as a finite 3-vector, else Skipped naming the key (a planar arm's scalar gravity, ...)."""
    try:
        vec = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        vec = np.zeros(0)
    if vec.shape != (3,) or not np.isfinite(vec).all():
        raise Skipped(f"{display(path)}: {key} is {value!r}, not the 3-vector the Pinocchio loops need")
    return vec


def refuse_unmatched(design, scenario) -> None:
    """Skipped unless the design's closed loop is one the Pinocchio loops also compute."""
    from gainbench.sim.scenario import plant_friction

    friction = plant_friction(design.robot, scenario)
    reasons = [
        (design.family.name != "linear_pd", f"family {design.family.name} (the Pinocchio loops run linear_pd)"),
        (scenario.sampling is not None, "a sampled controller"),
        (scenario.disturbance is not None, "a disturbance"),
        (scenario.saturate, "torque saturation"),
        (friction is not None and any(friction.viscous + friction.coulomb), "friction"),
    ]
    found = [why for bad, why in reasons if bad]
    if found:
        raise Skipped(f"the design has {', '.join(found)}, which the Pinocchio loops do not model")


def urdf_of(robot: dict, path: Path) -> Path:
    """The URDF a design file's [robot] names: builtin "ur5", or a file relative to the design."""
    if robot.get("builtin") == "ur5":
        return robots_dir() / UR5_URDF
    if isinstance(robot.get("urdf"), str):
        return (path.parent / robot["urdf"]).resolve()
    raise Skipped(f"{display(path)}: [robot] is neither builtin = \"ur5\" nor a urdf file")


def display(path: Path) -> str:
    """A path relative to the repository when it lies inside it."""
    try:
        return str(Path(path).resolve().relative_to(ROOT))
    except ValueError:
        return str(path)


# --- the Python loop on Pinocchio ------------------------------------------------------------

def import_pinocchio():
    """The pinocchio module, or Skipped naming the package to install."""
    try:
        import pinocchio
    except ImportError:
        raise Skipped("pinocchio is not installed (pip install pin)") from None
    return pinocchio


def pin_model(case: Case, mass: float):
    """The case's URDF as a Pinocchio model, with ``mass`` kg at the payload frame and the case's gravity."""
    pin = import_pinocchio()
    try:
        model = pin.buildModelFromUrdf(str(case.urdf))
    except (ValueError, RuntimeError) as exc:  # a missing or malformed file
        raise Skipped(f"Pinocchio cannot read {case.urdf}: {exc}") from None
    if model.nq != model.nv or model.nv != case.n:
        raise Skipped(f"{case.urdf.name}: Pinocchio gives nq {model.nq}, nv {model.nv} for {case.n} joints")
    if not model.existFrame(case.frame):
        raise Skipped(f"{case.urdf.name} has no frame {case.frame}")
    frame = model.frames[model.getFrameId(case.frame)]
    model.inertias[frame.parentJoint] += pin.Inertia(mass, frame.placement.act(case.offset), np.zeros((3, 3)))
    model.gravity.linear = case.gravity
    return model


def python_loop(case: Case) -> Callable[[], np.ndarray]:
    """A plain Python RK4 loop on Pinocchio, as a user would write it: () -> final [q, v]."""
    pin = import_pinocchio()
    nominal, actual = pin_model(case, case.payload_nominal), pin_model(case, case.payload)
    dn, da = nominal.createData(), actual.createData()
    n, h, kp, kd = case.n, case.dt, case.kp, case.kd
    qd_t, vd_t, ad_t = case.table[:, :n], case.table[:, n:2 * n], case.table[:, 2 * n:]

    def accel(q, v, i):
        M = pin.crba(nominal, dn, q)
        C = pin.computeCoriolisMatrix(nominal, dn, q, v)
        g = pin.computeGeneralizedGravity(nominal, dn, q)
        u = M @ ad_t[i] + C @ vd_t[i] + g + kp * (qd_t[i] - q) + kd * (vd_t[i] - v)
        return pin.aba(actual, da, q, v, u)

    def run() -> np.ndarray:
        q, v = case.x0[:n].copy(), case.x0[n:].copy()
        for k in range(case.steps):
            a1 = accel(q, v, 2 * k)
            v2 = v + h / 2 * a1
            a2 = accel(q + h / 2 * v, v2, 2 * k + 1)
            v3 = v + h / 2 * a2
            a3 = accel(q + h / 2 * v2, v3, 2 * k + 1)
            v4 = v + h * a3
            a4 = accel(q + h * v3, v4, 2 * k + 2)
            q = q + h / 6 * (v + 2 * v2 + 2 * v3 + v4)
            v = v + h / 6 * (a1 + 2 * a2 + 2 * a3 + a4)
        return np.concatenate([q, v])

    return run


# --- the C++ loop on Pinocchio ---------------------------------------------------------------

def cmeel_prefix() -> Path:
    """The prefix the cmeel wheels (pin, cmeel-eigen, ...) install headers and libraries into;
    Skipped naming the package when a needed file is absent."""
    try:
        prefix = Path(metadata.distribution("libpinocchio").locate_file("cmeel.prefix"))
    except metadata.PackageNotFoundError:
        raise Skipped("the pin wheel (libpinocchio) is not installed: pip install pin cmeel-eigen "
                      "cmeel-urdfdom-headers") from None
    missing = sorted({package for rel, package in NEEDED_FILES.items() if not (prefix / rel).exists()})
    if missing:
        raise Skipped(f"headers or libraries absent under {prefix}: pip install {' '.join(missing)}")
    return prefix


def pinocchio_defines(prefix: Path) -> list[str]:
    """-D flags from the INTERFACE_COMPILE_DEFINITIONS of the pinocchio CMake targets we use."""
    text = (prefix / "lib/cmake/pinocchio/pinocchioTargets.cmake").read_text()
    defines: list[str] = []
    for target in DEFINE_TARGETS:
        block = re.search(rf"set_target_properties\(pinocchio::{target} .*?\n\)", text, re.S)
        found = re.search(r'INTERFACE_COMPILE_DEFINITIONS "([^"]*)"', block.group(0)) if block else None
        if found is None:
            raise Skipped(f"no compile definitions for pinocchio::{target} in pinocchioTargets.cmake")
        defines += [f"-D{d}" for d in found.group(1).split(";") if d and "$<" not in d]
    return list(dict.fromkeys(defines))


def cpp_command(prefix: Path, cxx: str, output: Path) -> list[str]:
    """The g++ command line that builds arm6_loop.cpp into the shared library ``output``."""
    lib = prefix / "lib"
    includes = [f"-I{prefix / sub}" for sub in ("include", "include/eigen3", "include/urdfdom_headers")]
    return [cxx, *CXX_FLAGS, *pinocchio_defines(prefix), *includes, str(CPP_SOURCE), "-o", str(output),
            f"-L{lib}", f"-Wl,-rpath,{lib}", *[f"-l{name}" for name in LIBRARIES]]


def build_cpp(cache: Path, quiet: bool) -> tuple[Path, float]:
    """The C++ loop's shared library in ``cache`` (built on a miss: about 20 s of g++), and the
    seconds g++ took (0 when it was cached). The name carries a digest of the source, the command
    line, the compiler's version and pin's, so any change rebuilds; a record of the library's own
    SHA-256 beside it catches a damaged file, which is rebuilt."""
    from gainbench.sim.cache_files import checked_cache_dir

    cxx = os.environ.get("CXX") or "g++"
    if not shutil.which(cxx):
        raise Skipped(f"no C++ compiler ({cxx}) on PATH")
    prefix = cmeel_prefix()
    version = subprocess.run([cxx, "--version"], capture_output=True, text=True).stdout.splitlines()[:1]
    key = "\0".join([CPP_SOURCE.read_text(), *cpp_command(prefix, cxx, Path("OUT")), *version,
                     metadata.version("libpinocchio")])
    checked_cache_dir(cache.parent)  # the library is loaded into this process: nobody else may swap either folder
    folder = checked_cache_dir(cache)
    library = folder / f"arm6_loop-{hashlib.sha256(key.encode()).hexdigest()[:16]}.so"
    record = library.with_suffix(".sha256")
    if library.is_file() and record.is_file() and record.read_text().strip() == file_digest(library):
        return library, 0.0
    log(f"building the C++ Pinocchio loop once (g++ -O3, about 20 s and 1 GB) into {library} ...", quiet)
    start = time.perf_counter()
    built = compile_to(cpp_command(prefix, cxx, library.with_name(f"{library.name}.{os.getpid()}.tmp")), library)
    write_atomic(record, file_digest(built) + "\n")
    return built, time.perf_counter() - start


def file_digest(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def compile_to(command: list[str], library: Path) -> Path:
    """Run the g++ ``command`` (whose output is the ``-o`` file) and move its output to ``library``
    atomically (a concurrent run sees the old library or the new one); Skipped when g++ fails."""
    partial = Path(command[command.index("-o") + 1])
    try:
        proc = subprocess.run(command, capture_output=True, text=True)
        if proc.returncode != 0:
            tail = (proc.stderr.strip().splitlines() or ["(no output)"])[-1]
            raise Skipped(f"{Path(command[0]).name} failed on {display(CPP_SOURCE)} (exit {proc.returncode}): {tail}")
        os.chmod(partial, 0o444)  # read-only, as gainbench keeps its libraries
        os.replace(partial, library)
    finally:
        partial.unlink(missing_ok=True)
    return library


def write_atomic(path: Path, text: str) -> None:
    partial = path.with_name(f"{path.name}.{os.getpid()}.tmp")
    try:
        partial.write_text(text)
        os.replace(partial, path)
    finally:
        partial.unlink(missing_ok=True)


class CppLoop:
    """The C++ loop of one case, loaded through ctypes: ``run()`` -> final [q, v]."""

    ERR = 512

    def __init__(self, library: Path, case: Case):
        dbl = ctypes.POINTER(ctypes.c_double)
        try:
            self._lib = lib = ctypes.CDLL(str(library))
        except OSError as exc:
            raise Skipped(f"cannot load the C++ loop {library}: {exc}") from None
        lib.arm6_open.argtypes = [ctypes.c_char_p, ctypes.c_char_p, dbl, ctypes.c_double, ctypes.c_double, dbl,
                                  ctypes.c_char_p, ctypes.c_int]
        lib.arm6_open.restype = ctypes.c_void_p
        lib.arm6_nv.argtypes = [ctypes.c_void_p]
        lib.arm6_close.argtypes = [ctypes.c_void_p]
        lib.arm6_run.argtypes = [ctypes.c_void_p, dbl, dbl, dbl, dbl, ctypes.c_double, ctypes.c_int, dbl,
                                 ctypes.c_char_p, ctypes.c_int]
        lib.arm6_run.restype = ctypes.c_int
        self.case = case
        self._keep = [np.ascontiguousarray(a, dtype=float) for a in (case.offset, case.gravity, case.x0, case.kp,
                                                                      case.kd, case.table)]
        self._ptr = [a.ctypes.data_as(dbl) for a in self._keep]
        self._out = np.zeros(2 * case.n)
        self._err = ctypes.create_string_buffer(self.ERR)
        self._handle = lib.arm6_open(str(case.urdf).encode(), case.frame.encode(), self._ptr[0], case.payload_nominal,
                                     case.payload, self._ptr[1], self._err, self.ERR)
        if not self._handle:
            raise Skipped(f"the C++ loop cannot load {case.urdf.name}: {self._err.value.decode(errors='replace')}")
        if lib.arm6_nv(self._handle) != case.n:
            raise Skipped(f"the C++ loop sees {lib.arm6_nv(self._handle)} joints, not {case.n}")

    def run(self) -> np.ndarray:
        dbl = ctypes.POINTER(ctypes.c_double)
        status = self._lib.arm6_run(self._handle, self._ptr[2], self._ptr[3], self._ptr[4], self._ptr[5],
                                    self.case.dt, self.case.steps, self._out.ctypes.data_as(dbl), self._err, self.ERR)
        if status:
            raise RuntimeError(f"the C++ loop failed: {self._err.value.decode(errors='replace')}")
        return self._out.copy()

    def close(self) -> None:
        if self._handle:
            self._lib.arm6_close(self._handle)
            self._handle = None


# --- timing ------------------------------------------------------------------------------------

LABELS = {
    "python": "Python RK4 loop on Pinocchio (crba, computeCoriolisMatrix, computeGeneralizedGravity, aba)",
    "cpp": "C++ RK4 loop on Pinocchio, same calls (benchmarks/pinocchio_cpp/, g++ -O3)",
    "single": "gainbench compiled closed loop, one run",
    "batch": f"gainbench compiled closed loop, run_batch of {BATCH} (theta, payload), per run",
}


@dataclass(frozen=True, eq=False)
class Row:
    """One line of the table: a loop (``call``, its final state ``final``) and the wall and CPU
    seconds per run of each round, or the reason it was skipped."""

    key: str
    call: Callable[[], object] | None = None
    final: np.ndarray | None = None
    per_call: int = 1  # runs one call makes (the batch: BATCH)
    cpu_clock: Callable[[], float] = time.thread_time  # the batch's threads: time.process_time
    skipped: str | None = None
    wall: list[float] = field(default_factory=list)
    cpu: list[float] = field(default_factory=list)

    @property
    def label(self) -> str:
        return LABELS[self.key]

    @property
    def ms(self) -> float | None:
        return statistics.median(self.wall) * 1e3 if self.wall else None

    @property
    def cpu_ms(self) -> float | None:
        return statistics.median(self.cpu) * 1e3 if self.cpu else None


def skipped(key: str, reason: str, quiet: bool) -> Row:
    """A row that does not run, saying why (also on stderr)."""
    log(f"{key}: skipped: {reason}", quiet)
    return Row(key, skipped=reason)


def time_rounds(rows: list[Row], repeat: int, quiet: bool) -> None:
    """``repeat`` rounds; in each, every row that runs is called once (wall and CPU seconds per run)."""
    live = [r for r in rows if r.skipped is None]
    for r in range(repeat):
        for row in live:
            wall, cpu = time.perf_counter(), row.cpu_clock()
            row.call()
            row.wall.append((time.perf_counter() - wall) / row.per_call)
            row.cpu.append((row.cpu_clock() - cpu) / row.per_call)
        log(f"round {r + 1}/{repeat}: " + ", ".join(f"{row.key} {row.wall[-1] * 1e3:.1f} ms" for row in live), quiet)


def python_row(case: Case, quiet: bool) -> Row:
    """The Python Pinocchio loop, run once for its final state."""
    try:
        call = python_loop(case)
    except Skipped as exc:
        return skipped("python", str(exc), quiet)
    log(f"python: one run of {case.horizon:g} s ...", quiet)
    return Row("python", call, call())


def cpp_row(case: Case, cache: Path, quiet: bool) -> tuple[Row, dict]:
    """The C++ Pinocchio loop (built on a cache miss), run once for its final state, and the build facts."""
    try:
        library, seconds = build_cpp(cache, quiet)
        loop = CppLoop(library, case)
    except Skipped as exc:
        return skipped("cpp", str(exc), quiet), {}
    return Row("cpp", loop.run, loop.run()), {"cpp_build_s": seconds, "cpp_library": str(library)}


def gainbench_rows(path: Path, horizon: float | None, quiet: bool) -> tuple[list[Row], Case | None, dict]:
    """The compiled gainbench rows (single run, batch of BATCH) of a design file, each run once
    for its final state, the design's case and the start-up facts; both rows skipped (case None)
    when gainbench cannot run the file."""
    try:
        design, case = design_case(path, horizon)
    except Skipped as exc:
        return [skipped("single", str(exc), quiet), skipped("batch", str(exc), quiet)], None, {}
    from gainbench.sim.simulator import Simulator

    log(f"gainbench: Simulator of {display(path)} (compiles on a cold cache) ...", quiet)
    start = time.perf_counter()
    sim = Simulator(design.closed_loop(design_scenario(design, horizon)))
    facts = {"gainbench_start_s": time.perf_counter() - start, "gainbench_compiled": bool(sim.compiled),
             "threads": sim.threads}
    thetas = np.tile(design.theta, (BATCH, 1))
    payloads = np.linspace(0.0, case.payload, BATCH)  # the last one is the case's own payload

    def one():
        return sim.run(design.theta)

    def many():
        return sim.run_batch(thetas, payloads)

    single = Row("single", one, np.asarray(one().final_state, float))
    batch = Row("batch", many, np.asarray(many()[-1].final_state, float), BATCH, time.process_time)
    return [single, batch], case, facts


# --- the measurement and its reports -----------------------------------------------------------

def max_diff(a: np.ndarray | None, b: np.ndarray | None) -> float | None:
    return None if a is None or b is None else float(np.max(np.abs(a - b)))


def ratio(a: float | None, b: float | None) -> float | None:
    return None if a is None or b is None else a / b


def measure(design: Path, horizon: float | None, repeat: int, cpp: bool, gainbench: bool, cache: Path,
            quiet: bool = False) -> dict:
    """Every row, timed in interleaved rounds, with the agreement checks and the floors."""
    load_before = os.getloadavg()
    if gainbench:
        gb, case, facts = gainbench_rows(design, horizon, quiet)
    else:
        gb, case, facts = [skipped("single", "--no-gainbench", quiet), skipped("batch", "--no-gainbench", quiet)], None, {}
    case = case or builtin_case(horizon)  # Skipped without example-robot-data: nothing can run
    cc, build = cpp_row(case, cache, quiet) if cpp else (skipped("cpp", "--no-cpp", quiet), {})
    rows = [python_row(case, quiet), cc, *gb]
    time_rounds(rows, repeat, quiet)
    by = {row.key: row for row in rows}
    out = {
        "case": case_summary(case),
        "rows": [row_summary(row, by) for row in rows],
        "checks": checks(by, case),
        "repeat": repeat,
        "load_average_before": list(load_before),
        "load_average_after": list(os.getloadavg()),
        "machine": machine_info(),
        "cpp_build_s": None, "cpp_library": None, **build, **facts,
    }
    out["single_vs_cpp"] = ratio(by["cpp"].ms, by["single"].ms)
    out["batch_vs_single"] = ratio(by["single"].ms, by["batch"].ms)
    out["floors"] = floors(out)
    return out


def case_summary(case: Case) -> dict:
    return {"source": case.source, "urdf": str(case.urdf), "horizon_s": case.horizon, "dt": case.dt,
            "steps": case.steps, "payload": case.payload, "payload_nominal": case.payload_nominal,
            "payload_frame": case.frame, "payload_offset": case.offset.tolist(), "kp": case.kp.tolist(),
            "kd": case.kd.tolist()}


def row_summary(row: Row, by: dict[str, Row]) -> dict:
    return {"key": row.key, "what": row.label, "skipped": row.skipped, "ms": row.ms, "cpu_ms": row.cpu_ms,
            "rounds_ms": [w * 1e3 for w in row.wall], "vs_python": ratio(by["python"].ms, row.ms),
            "vs_cpp": ratio(by["cpp"].ms, row.ms)}


def checks(by: dict[str, Row], case: Case) -> dict:
    """Final-state agreements, and the tracking error left at the horizon (how well the gains track)."""
    n, py = case.n, by["python"].final
    return {
        "python_vs_cpp": max_diff(py, by["cpp"].final),
        "gainbench_vs_python": max_diff(by["single"].final, py),
        "gainbench_vs_cpp": max_diff(by["single"].final, by["cpp"].final),
        "batch_vs_single": max_diff(by["batch"].final, by["single"].final),
        "final_tracking_error": None if py is None else float(np.max(np.abs(case.table[-1, :n] - py[:n]))),
    }


def floors(out: dict) -> dict[str, bool | None]:
    """The agreements and issue 13's floors: True/False, None where a row is missing."""
    c = out["checks"]
    result: dict[str, bool | None] = {
        f"Python and C++ Pinocchio final states agree to {AGREEMENT:g}":
            None if c["python_vs_cpp"] is None else c["python_vs_cpp"] <= AGREEMENT,
        f"gainbench and Pinocchio final states agree to {GAINBENCH_AGREEMENT:g}":
            None if c["gainbench_vs_python"] is None else c["gainbench_vs_python"] <= GAINBENCH_AGREEMENT,
    }
    for name, (key, op, bound) in FLOORS.items():
        value = out[key]
        result[name] = None if value is None else (value >= bound if op == ">=" else value <= bound)
    return result


def machine_info() -> dict:
    cpu = platform.processor() or ""
    try:
        cpu = next(line.split(":", 1)[1].strip() for line in Path("/proc/cpuinfo").read_text().splitlines()
                   if line.startswith("model name"))
    except (OSError, StopIteration):
        pass
    versions = {}
    for name in ("pin", "casadi", "numpy"):
        try:
            versions[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            versions[name] = None
    return {"cpu": cpu, "nproc": os.cpu_count(), "python": platform.python_version(), **versions}


def fmt_ms(value: float | None) -> str:
    return "-" if value is None else f"{value:.4g} ms"


def fmt_x(value: float | None) -> str:
    return "-" if value is None else f"{value:.3g}x"


def fmt_e(value: float | None) -> str:
    return "-" if value is None else f"{value:.1e}"


def verdict(ok: bool | None) -> str:
    return {True: "PASS", False: "FAIL", None: "n/a "}[ok]


def header_lines(out: dict) -> list[str]:
    c, m = out["case"], out["machine"]
    load = " ".join(f"{x:.2f}" for x in out["load_average_before"])
    after = " ".join(f"{x:.2f}" for x in out["load_average_after"])
    return [f"{Path(c['urdf']).stem} closed loop: {c['horizon_s']:g} s, RK4 dt {c['dt']:g} s ({c['steps']} steps), payload "
            f"{c['payload']:g} kg (nominal {c['payload_nominal']:g} kg) at {c['payload_frame']}; case: {c['source']}",
            f"machine: {m['cpu']}, nproc {m['nproc']}, load average {load} (before) / {after} (after); "
            f"Python {m['python']}, pin {m['pin']}, CasADi {m['casadi']}",
            f"timing: median of {out['repeat']} interleaved rounds, one run each (the batch: one call of {BATCH})"]


def check_lines(out: dict) -> list[str]:
    c = out["checks"]
    build = out.get("cpp_build_s")
    built = ("-" if build is None else f"{build:.1f} s of g++" if build else "cached") if out.get("cpp_library") else "-"
    start = out.get("gainbench_start_s")
    return [f"final state max |dx|: Python vs C++ Pinocchio {fmt_e(c['python_vs_cpp'])}, gainbench vs Python "
            f"{fmt_e(c['gainbench_vs_python'])}, batch entry vs single run {fmt_e(c['batch_vs_single'])}; "
            f"tracking error at the horizon {fmt_e(c['final_tracking_error'])} rad",
            f"C++ library: {built}; gainbench Simulator start: "
            + ("-" if start is None else f"{start:.2f} s (compiled={out['gainbench_compiled']})")]


def table(out: dict) -> str:
    rows = out["rows"]
    width = max(len(r["what"]) for r in rows)
    lines = header_lines(out) + ["", f"{'what':<{width}}  {'per run':>12}  {'CPU':>12}  {'vs Python pin':>13}  "
                                     f"{'vs C++ pin':>10}"]
    for r in rows:
        if r["skipped"]:
            lines.append(f"{r['what']:<{width}}  skipped: {r['skipped']}")
        else:
            lines.append(f"{r['what']:<{width}}  {fmt_ms(r['ms']):>12}  {fmt_ms(r['cpu_ms']):>12}  "
                         f"{fmt_x(r['vs_python']):>13}  {fmt_x(r['vs_cpp']):>10}")
    lines += ["", *check_lines(out), ""]
    return "\n".join(lines + [f"{verdict(ok)}  {name}" for name, ok in out["floors"].items()])


def markdown(out: dict) -> str:
    """The README's table: time per run and speed-ups, then the checks and floors in one paragraph."""
    lines = [f"| what | time per {out['case']['horizon_s']:g} s run | speed-up over Python + Pinocchio | "
             "speed-up over C++ Pinocchio |", "| --- | --- | --- | --- |"]
    for r in out["rows"]:
        if r["skipped"]:
            lines.append(f"| {r['what']} | skipped: {r['skipped']} | | |")
        else:
            lines.append(f"| {r['what']} | {fmt_ms(r['ms'])} | {fmt_x(r['vs_python'])} | {fmt_x(r['vs_cpp'])} |")
    floors_text = "; ".join(f"{name} {'met' if ok else 'MISSED' if ok is False else 'not measured'}"
                            for name, ok in out["floors"].items())
    return "\n".join(lines + ["", " ".join(header_lines(out)[1:]) + ".", " ".join(check_lines(out)) + ".", "",
                              f"Checks and floors: {floors_text}."])


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--repeat", type=int, default=5, help="interleaved timing rounds; medians are kept (default 5)")
    parser.add_argument("--horizon", type=float, default=None, help="seconds simulated (default: the design's, 10)")
    parser.add_argument("--design", type=Path, default=None, help=f"design file (default {display(DESIGN)})")
    parser.add_argument("--cache-dir", type=Path, default=None,
                        help="where the C++ library is kept (default: gainbench's compile cache /pinocchio_cpp)")
    parser.add_argument("--no-cpp", action="store_true", help="skip the C++ Pinocchio loop")
    parser.add_argument("--no-gainbench", action="store_true", help="skip the gainbench rows")
    output = parser.add_mutually_exclusive_group()
    output.add_argument("--json", action="store_true", help="print one JSON object")
    output.add_argument("--markdown", action="store_true", help="print the README's table")
    parser.add_argument("--print-design", action="store_true", help="print the built-in case as a design file, exit")
    parser.add_argument("--quiet", action="store_true", help="no progress on stderr")
    args = parser.parse_args(argv)
    if args.print_design:
        print(builtin_design_toml(), end="")
        return 0
    if args.repeat < 1:
        parser.error("--repeat must be at least 1")
    if args.horizon is not None and not 0 < args.horizon <= MAX_HORIZON:
        parser.error(f"--horizon must be in (0, {MAX_HORIZON:g}] seconds")
    if args.design is not None and not args.design.is_file():
        parser.error(f"--design {args.design}: no such file")
    from gainbench.sim.compile import cache_dir
    from gainbench.sim.errors import GainbenchError

    cache = cache_dir(args.cache_dir) / "pinocchio_cpp"
    try:
        out = measure(args.design or DESIGN, args.horizon, args.repeat, not args.no_cpp, not args.no_gainbench,
                      cache, quiet=args.quiet)
    except Skipped as exc:
        print(f"arm6_speed: nothing to time: {exc}", file=sys.stderr)
        return 1
    except GainbenchError as exc:  # an unusable cache folder, a failed compile of the closed loop
        print(f"arm6_speed: error: {exc}", file=sys.stderr)
        return exc.exit_code
    if args.json:
        print(json.dumps(out, indent=2))
    elif args.markdown:
        print(markdown(out))
    else:
        print(table(out))
    return 0


if __name__ == "__main__":
    sys.exit(main())
