"""A fuzz test that stays: mutated design and campaign files through the parsers and the cheap
commands. Every case must end in a result (exit 0, 1 or 3) or in exit 2 with one line
``gainbench: error: ...``; never another exception, a signal or a hang.

The mutations start from the example files (with a 50-step horizon, so a simulation costs
milliseconds) and the small test campaign: keys deleted or added, types changed, extreme and
non-finite numbers, same-length lists of extremes, hostile formulas, broken TOML, bytes that are
not UTF-8, long strings. Commands run in this process through ``main()`` on CasADi's virtual
machine (no C compiler, so no case waits for a compile), each under a time limit; a few cases
also run as a subprocess with the compiler, to see that none ends in a signal.
"""
from __future__ import annotations

import contextlib
import copy
import datetime as dt
import faulthandler
import io
import json
import math
import os
import signal
import subprocess
import sys
import tempfile
import tomllib
import traceback
import warnings
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable

import pytest
from hypothesis import HealthCheck, Phase, given, settings
from hypothesis import strategies as st

from gainbench.cli import main
from gainbench.design.files import load_design
from gainbench.optimize.spec import load_campaign
from gainbench.sim.errors import GainbenchError

from support.campaign_files import small_campaign_text

ROOT = Path(__file__).resolve().parents[2]
EXAMPLES = ROOT / "examples"
CASE_SECONDS = 15.0  # a command using more CPU than this is a hang (a legitimate one takes a second or two)
REFINE_CELLS = 8192  # certify a design only if it asks for at most this many cells per refined bound (8 bounds)
MESSAGE_CHARS = 1000  # an error line longer than this floods the terminal
SHORT = {"horizon": 0.05, "tail_start": 0.02}  # 50 RK4 steps of 1 ms

# ----- the files mutated ------------------------------------------------------------------------


def _example(name: str) -> dict:
    return tomllib.loads((EXAMPLES / name).read_text())


def _short(data: dict) -> dict:
    """The design with a 50-step horizon and a short refinement budget (fast to simulate and certify)."""
    data = copy.deepcopy(data)
    data["scenario"].update(SHORT)
    data.setdefault("certificate", {})["refine_cells"] = 4096
    return data


def _custom() -> dict:
    """The paper's arm written out as data, a formula trajectory, every scenario table."""
    data = _short(_example("paper_linear.toml"))
    data["name"] = "custom"
    data["robot"] = {"name": "two_link", "gravity": 9.81,
                     "links": [{"length": 1.0, "mass": 1.0, "com": 0.5, "inertia": 0.0833},
                               {"length": 1.0, "mass": 1.0, "com": 0.5, "inertia": 0.0833}],
                     "point_masses": [{"name": "motor 2", "link": 1, "position": 1.0, "mass": 0.5}],
                     "payload": {"link": 2, "position": 1.0},
                     "friction": {"viscous": [0.1, 0.1], "coulomb": [0.2, 0.1], "smooth_velocity": 0.01}}
    data["trajectory"] = {"kind": "expression", "q": ["pi/4 + 0.5*(1 - cos(pi*t/2))", "pi/2 + 0.25*(1 - cos(pi*t))"]}
    data["scenario"].update({
        "sampling": {"rate": 1000.0, "delay": True, "velocity": "measured"},
        "noise": {"position_std": [1e-4, 1e-4], "velocity_std": [1e-2, 1e-2], "seed": 1},
        "disturbance": {"bias": [0.1, 0.0], "amplitude": [0.5, 0.2], "frequency": [3.0, 5.0], "phase": [0.0, 1.0]},
        "friction": {"viscous": [0.5, 0.3], "coulomb": [1.0, 0.5], "smooth_velocity": 0.01},
        "saturate": True, "divergence_limit": 50.0})
    return data


def _quintic() -> dict:
    data = _short(_example("paper_nonlinear.toml"))
    data["trajectory"] = {"kind": "quintic", "start": [0.0, 0.0], "goal": [0.8, 1.2], "duration": 0.04, "t0": 0.0}
    return data


def _paper_campaign() -> dict:
    data = _example("paper_campaign.toml")
    for family in data["family"]:  # the mutated copy lives elsewhere: baselines by absolute path
        family["baseline"] = str(EXAMPLES / family["baseline"])
    return data


def _urdf_arm() -> dict:
    """The paper's arm as URDF (examples/planar_two_link.urdf, copied beside the file: its text is
    mutated too, see ``urdf_mutation``)."""
    data = _short(_example("paper_linear.toml"))
    data["name"] = "urdf_arm"
    data["robot"] = {"urdf": URDF_NAME, "payload": {"link": "tip", "offset": [0.0, 0.0, 0.0]},
                     "gravity": [0.0, 0.0, -9.81]}
    return data


def _waypoints() -> dict:
    data = _short(_example("paper_linear.toml"))
    data["trajectory"] = {"kind": "waypoints", "points": [[0.0, 0.0], [0.4, -0.3], [0.4, -0.3], [0.1, 0.2]],
                          "times": [0.0, 0.02, 0.03, 0.045]}
    return data


URDF_NAME = "planar_two_link.urdf"
URDF_TEXT = (EXAMPLES / URDF_NAME).read_bytes()
DESIGNS = {
    "paper_linear": _short(_example("paper_linear.toml")),
    "paper_nonlinear": _short(_example("paper_nonlinear.toml")),
    "three_link": _short(_example("three_link_linear.toml")),
    "custom": _custom(),
    "quintic": _quintic(),
    "urdf_arm": _urdf_arm(),
    "waypoints": _waypoints(),
}
CAMPAIGNS = {"paper_campaign": _paper_campaign(), "small": tomllib.loads(small_campaign_text(budget=16))}


# ----- TOML out (inline tables: any nesting, one key per line at the top) ------------------------

def toml_value(value: Any) -> str:
    """``value`` as a TOML value; nan, inf and -0.0 as TOML spells them."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int):
        return str(value)
    if isinstance(value, float):
        if math.isnan(value):
            return "nan"
        if math.isinf(value):
            return "inf" if value > 0 else "-inf"
        return repr(value)
    if isinstance(value, str):
        return json.dumps(value, ensure_ascii=False).replace("\x7f", "\\u007f")
    if isinstance(value, (dt.datetime, dt.date, dt.time)):
        return value.isoformat()
    if isinstance(value, list):
        return "[" + ", ".join(toml_value(v) for v in value) + "]"
    if isinstance(value, dict):
        return "{" + ", ".join(f"{json.dumps(k, ensure_ascii=False)} = {toml_value(v)}" for k, v in value.items()) + "}"
    raise TypeError(type(value))


def toml_text(data: dict) -> str:
    return "".join(f"{json.dumps(k, ensure_ascii=False)} = {toml_value(v)}\n" for k, v in data.items())


# ----- mutations ----------------------------------------------------------------------------------

Path_ = tuple  # a key path: str keys of tables, int indices of lists


@dataclass(frozen=True)
class Mutation:
    """One change: ``set`` a value at ``path`` (a new key when it did not exist), ``delete`` it,
    or change the file's bytes (``text``: ``value`` is (kind, position, bytes)), or the URDF's
    beside it (``urdf``: the same)."""

    op: str
    path: Path_ = ()
    value: Any = None

    def __str__(self) -> str:
        where = ".".join(f"[{p + 1}]" if isinstance(p, int) else p for p in self.path).replace(".[", "[")
        if self.op == "delete":
            return f"delete {where}"
        if self.op in ("text", "urdf"):
            kind, position, data = self.value
            return f"{self.op} {kind} at {position}: {data[:60]!r}{'...' if len(data) > 60 else ''}"
        shown = toml_value(self.value) if not isinstance(self.value, str) else json.dumps(self.value)
        return f"{where} = {shown[:80]}{'...' if len(shown) > 80 else ''}"


@dataclass(frozen=True)
class Case:
    """A base file and the mutations applied to it, in order."""

    base: str
    mutations: tuple[Mutation, ...]

    def __str__(self) -> str:
        return f"{self.base}: " + "; ".join(map(str, self.mutations))


def paths(node: Any, prefix: Path_ = ()) -> list[Path_]:
    """Every key path in ``node`` (tables, lists and their entries)."""
    out = []
    items = node.items() if isinstance(node, dict) else enumerate(node) if isinstance(node, list) else ()
    for key, value in items:
        out.append(prefix + (key,))
        out += paths(value, prefix + (key,))
    return out


def value_at(data: Any, path: Path_) -> Any:
    for key in path:
        data = data[key]
    return data


def mutated(base: dict, mutations: tuple[Mutation, ...]) -> bytes:
    """The bytes of the base file with the mutations applied."""
    data = copy.deepcopy(base)
    texts = []
    for m in mutations:
        if m.op == "text":
            texts.append(m)
            continue
        if m.op == "urdf":
            continue
        try:
            _apply(data, m)
        except (KeyError, IndexError, TypeError):  # an earlier mutation removed or replaced its table
            continue
    return _edited(toml_text(data).encode(), texts)


def _edited(raw: bytes, edits: list[Mutation]) -> bytes:
    for m in edits:
        kind, position, piece = m.value
        at = min(position, len(raw))
        raw = raw[:at] + piece + (raw[at:] if kind == "insert" else raw[at + len(piece):] if kind == "overwrite" else b"")
    return raw


def mutated_urdf(mutations: tuple[Mutation, ...]) -> bytes:
    """The URDF beside a ``urdf_arm`` case, with its ``urdf`` mutations applied."""
    return _edited(URDF_TEXT, [m for m in mutations if m.op == "urdf"])


def _apply(data: dict, m: Mutation) -> None:
    parent, key = value_at(data, m.path[:-1]), m.path[-1]
    if not isinstance(parent, (dict, list)) or isinstance(parent, list) != isinstance(key, int):
        raise TypeError(m)
    if m.op == "delete":
        del parent[key]
    elif isinstance(parent, list) and key >= len(parent):
        parent.append(copy.deepcopy(m.value))  # a copy: a later mutation must not reach into the base
    else:
        parent[key] = copy.deepcopy(m.value)


NAMED_NUMBERS = [1e308, -1e308, -0.0, 0.0, 2**63, -(2**63) - 1, 2**64, 5e-324, 1e-300, math.nan, math.inf, -math.inf,
                 -1.0, -5.0, 1, 0, 3, 1e15]
NUMBER_STRINGS = ["nan", "-nan", "inf", "-inf", "1e308", "1e309", "-0.0", "0x10", "1_000", ""]
FORMULAS = ["1/0", "log(0)", "sqrt(-1)", "0*t/0", "exp(1e308*t)", "t**-1", "tan(pi/2)", "1e308*1e308", "((((", "t t",
            "__import__('os').getpid()", "t.real", "[t, t]", "lambda: t", "max()", "sin(t, t)", "q", "nan", "inf",
            "1" * 400, "(" * 200 + "t" + ")" * 200, "-" * 5000 + "t", "t" + "+t" * 5000]
KEYS = ["gravity", "horizon", "dt", "kp", "kd", "kp_max", "kd_vel", "q", "links", "kind", "builtin", "family",
        "baseline", "seeds", "budget", "x" * 300, "", "é", "rate", "payload", "name", "caps", "require", "at_least"]
numbers = st.one_of(st.sampled_from(NAMED_NUMBERS), st.floats(allow_nan=True, allow_infinity=True),
                    st.integers(min_value=-2**70, max_value=2**70))
scalars = st.one_of(numbers, st.sampled_from(NUMBER_STRINGS + FORMULAS), st.booleans(),
                    st.sampled_from([dt.date(2020, 1, 1), dt.time(12, 0), dt.datetime(2020, 1, 1, 12, 0)]),
                    st.text(max_size=20), st.sampled_from(["x" * 100_000, "🤖" * 50, "a\nb", "\x00", "\x7f"]))
values = st.recursive(scalars, lambda inner: st.one_of(st.lists(inner, max_size=4),
                                                       st.dictionaries(st.sampled_from(KEYS), inner, max_size=3)),
                      max_leaves=6)


def like(original: Any) -> st.SearchStrategy:
    """Values shaped like ``original`` but hostile: same-length lists of extremes, scaled and
    sign-flipped numbers, formulas for strings, other types anywhere."""
    options = [values, st.just([]), st.just({})]
    if isinstance(original, bool):
        options.append(st.sampled_from([0, 1, "true"]))
    elif isinstance(original, (int, float)):
        options += [numbers, st.sampled_from([-1, 0, 1e300, 1e-300, -1e308]).map(lambda k: original * k),
                    st.sampled_from(NUMBER_STRINGS)]
    elif isinstance(original, str):
        options += [st.sampled_from(FORMULAS + NUMBER_STRINGS), st.just(original * 1000)]
    elif isinstance(original, list) and original:
        n = len(original)
        if all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in original):
            options += [st.lists(st.sampled_from(NAMED_NUMBERS), min_size=n, max_size=n),
                        st.lists(numbers, min_size=max(0, n - 1), max_size=n + 1),
                        st.lists(st.sampled_from(NUMBER_STRINGS), min_size=n, max_size=n)]
        if all(isinstance(v, str) for v in original):
            options.append(st.lists(st.sampled_from(FORMULAS), min_size=n, max_size=n))
        options += [st.just(original[:-1]), st.just(original + original[-1:]), st.just([original])]
    elif isinstance(original, dict):
        options.append(st.just({k: v for k, v in list(original.items())[:-1]}))
    return st.one_of(options)


TEXT_PIECES = [b"\xff\xfe", b"\x80", b"\xc3\x28", b"\xe9", b"\x00", b"\xef\xbb\xbf", b"[[", b"]", b"=", b'"', b"'''",
               b"\r", b"\n[robot]\n", b"\nname = 1\n", b"\t= =", b"a" * 10_000, "é".encode("latin-1")]


@st.composite
def data_mutation(draw, base: dict) -> Mutation:
    all_paths = paths(base)
    path = draw(st.sampled_from(all_paths))
    op = draw(st.sampled_from(["set", "set", "set", "delete", "add"]))
    if op == "delete":
        return Mutation("delete", path)
    if op == "add":
        table = draw(st.sampled_from([()] + [p for p in all_paths if isinstance(value_at(base, p), (dict, list))]))
        container = value_at(base, table)
        key = len(container) if isinstance(container, list) else draw(st.sampled_from(KEYS))
        return Mutation("set", table + (key,), draw(values))
    return Mutation("set", path, draw(like(value_at(base, path))))


@st.composite
def text_mutation(draw, base: dict) -> Mutation:
    size = len(toml_text(base).encode())
    kind = draw(st.sampled_from(["insert", "overwrite", "cut"]))
    position = draw(st.integers(min_value=0, max_value=size))
    piece = b"" if kind == "cut" else draw(st.one_of(st.sampled_from(TEXT_PIECES), st.binary(min_size=1, max_size=8)))
    return Mutation("text", (), (kind, position, piece))


URDF_PIECES = [b'"nan"', b'"-1"', b'"1e308"', b'"0 0 0"', b'"1 2"', b"<", b">", b"</robot>", b"<!--", b'"', b"&lol;",
               b'<!DOCTYPE r [<!ENTITY x SYSTEM "file:///etc/passwd">]>', b'<link name="tip"/>',
               b'<joint name="joint2" type="fixed"><parent link="link2"/><child link="link1"/></joint>',
               b'type="prismatic"', b'<mimic joint="joint1"/>', b"\xff\xfe", b"\x00", b"e" * 5000]


@st.composite
def urdf_mutation(draw) -> Mutation:
    """Bytes of the URDF inserted or overwritten, or the file cut short; half the positions are
    at a quote or a '<', where a piece changes a number, a name or the tree."""
    kind = draw(st.sampled_from(["insert", "overwrite", "cut"]))
    quotes = [i for i in range(len(URDF_TEXT)) if URDF_TEXT[i:i + 1] in (b'"', b"<")]
    position = draw(st.one_of(st.sampled_from(quotes), st.integers(min_value=0, max_value=len(URDF_TEXT))))
    piece = b"" if kind == "cut" else draw(st.one_of(st.sampled_from(URDF_PIECES), st.binary(min_size=1, max_size=8)))
    return Mutation("urdf", (), (kind, position, piece))  # "cut": the file ends at position


def cases(bases: dict[str, dict]) -> st.SearchStrategy:
    @st.composite
    def case(draw) -> Case:
        name = draw(st.sampled_from(sorted(bases)))
        base = bases[name]
        options = [data_mutation(base), data_mutation(base), data_mutation(base), text_mutation(base)]
        if name == "urdf_arm":
            options += [urdf_mutation()] * 4
        one = st.one_of(options)
        return Case(name, tuple(draw(st.lists(one, min_size=1, max_size=2))))
    return case()


# ----- running one case ----------------------------------------------------------------------------

class CaseTimeout(BaseException):
    """The case ran past CASE_SECONDS of CPU (a BaseException, so no handler in the code under test eats it)."""


@dataclass(frozen=True)
class Outcome:
    """How a case ended: ``result`` (exit 0/1/3 or a value), ``refused`` (exit 2, one error
    line), ``skipped`` (asks for longer than a case may take, by its own request), or a
    failure: ``crash`` (another exception), ``message`` (a bad error line), ``hang``, ``signal``."""

    kind: str
    detail: str = ""

    @property
    def handled(self) -> bool:
        return self.kind in ("result", "refused", "skipped")


@contextlib.contextmanager
def time_limit(seconds: float):
    """Raise CaseTimeout in this thread after ``seconds`` of this process's CPU time (ITIMER_PROF:
    a loop that never ends burns CPU, while a loaded machine only makes the wall clock run
    ahead); as a last resort (stuck in C code without using CPU), dump every stack and exit the
    test process after ten times as long on the wall clock."""
    def expire(signum, frame):
        raise CaseTimeout()
    previous = signal.signal(signal.SIGPROF, expire)
    signal.setitimer(signal.ITIMER_PROF, seconds)
    faulthandler.dump_traceback_later(seconds * 10, exit=True, file=sys.__stderr__)
    try:
        yield
    finally:
        signal.setitimer(signal.ITIMER_PROF, 0)
        signal.signal(signal.SIGPROF, previous)
        faulthandler.cancel_dump_traceback_later()


@contextlib.contextmanager
def no_compiler():
    """CasADi's virtual machine instead of the C compiler (no case waits for a compile)."""
    old = os.environ.get("CC")
    os.environ["CC"] = ""
    try:
        yield
    finally:
        if old is None:
            os.environ.pop("CC", None)
        else:
            os.environ["CC"] = old


def _ours(filename: str) -> bool:
    """A file of the project's own code (not its tests, not an installed package)."""
    path = Path(filename)
    return path.is_relative_to(ROOT) and not {"tests", ".venv"} & set(path.relative_to(ROOT).parts)


def _where(frame: traceback.FrameSummary) -> str:
    path = Path(frame.filename)
    return f"{path.relative_to(ROOT) if path.is_relative_to(ROOT) else path}:{frame.lineno} in {frame.name}"


def _crash(exc: BaseException) -> Outcome:
    """The exception, the innermost frame of the project's own code (whose file owns the bug)
    and the innermost frame overall."""
    frames = traceback.extract_tb(exc.__traceback__)
    ours = [f for f in frames if _ours(f.filename)] or frames
    last = "" if ours[-1] is frames[-1] else f" (last frame {_where(frames[-1])})"
    return Outcome("crash", f"{type(exc).__name__} at {_where(ours[-1])}{last}: {str(exc)[:200]}")


def _error_line(text: str) -> Outcome:
    """exit 2's stderr: exactly one line, ``gainbench: error: ...``, not a flood."""
    lines = text.splitlines()
    if len(lines) != 1 or not lines[0].startswith("gainbench: error: ") or len(lines[0]) > MESSAGE_CHARS:
        return Outcome("message", f"{len(lines)} line(s), {len(text)} chars: {text[:300]!r}")
    return Outcome("refused", lines[0])


def run_parser(parse: Callable[[Path], Any], file: Path) -> tuple[Outcome, Any]:
    """A parser returns a value or raises a GainbenchError whose message is one short line."""
    try:
        with time_limit(CASE_SECONDS), warnings.catch_warnings():
            warnings.simplefilter("ignore")
            value = parse(file)
    except CaseTimeout:
        return Outcome("hang", f"{parse.__name__} ran past {CASE_SECONDS} s"), None
    except GainbenchError as exc:
        return _error_line(f"gainbench: error: {exc}\n"), None
    except BaseException as exc:  # noqa: BLE001 - classifying is the point
        return _crash(exc), None
    return Outcome("result"), value


def run_command(argv: list[str], compiler: bool = False) -> Outcome:
    """``main(argv)`` in this process: exit 0/1/3, or exit 2 with one error line. On CasADi's
    virtual machine unless ``compiler``."""
    out, err = io.StringIO(), io.StringIO()
    try:
        with time_limit(CASE_SECONDS), no_compiler() if not compiler else contextlib.nullcontext(), \
                warnings.catch_warnings(), \
                contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
            warnings.simplefilter("ignore")
            code = main(argv)
    except CaseTimeout:
        return Outcome("hang", f"{argv[0]} ran past {CASE_SECONDS} s")
    except BaseException as exc:  # noqa: BLE001
        return _crash(exc)
    if code in (0, 1, 3):
        if "--json" in argv:
            try:
                json.loads(out.getvalue())
            except ValueError:
                return Outcome("message", f"exit {code} with stdout that is not JSON: {out.getvalue()[:200]!r}")
        return Outcome("result", f"exit {code}")
    if code == 2:
        return _error_line(err.getvalue())
    return Outcome("crash", f"exit {code}: {err.getvalue()[-300:]!r}")


def write_case(folder: Path, case: Case, bases: dict[str, dict]) -> Path:
    file = folder / f"{case.base}.toml"
    file.write_bytes(mutated(bases[case.base], case.mutations))
    if case.base == "urdf_arm":
        (folder / URDF_NAME).write_bytes(mutated_urdf(case.mutations))
    return file


VM_STEPS = 20_000  # more RK4 steps than this: simulate in a subprocess (compiled, memory-capped)
MEMORY = 6 * 2**30  # bytes of address space a subprocess may take (a million steps take 3.2 GB)


def design_outcomes(case: Case) -> list[tuple[str, Outcome]]:
    """The design parser, then certify and simulate (JSON), on one mutated design file."""
    with tempfile.TemporaryDirectory() as tmp:
        file = write_case(Path(tmp), case, DESIGNS)
        parsed, design = run_parser(load_design, file)
        out = [("load_design", parsed)]
        if parsed.kind == "result":  # an accepted file: the commands must handle it too
            steps = design.scenario.horizon / design.scenario.dt
            simulate = ["simulate", str(file), "--json"]
            certify = ["certify", str(file), "--json"]
            out += [("certify", run_command(certify) if _refinement(design) <= REFINE_CELLS else
                     Outcome("skipped", "the file asks for more refinement than a case may take")),
                    ("simulate", run_command(simulate) if steps <= VM_STEPS else run_process(simulate))]
        elif parsed.kind == "refused":  # the commands must refuse it the same way
            out.append(("certify", run_command(["certify", str(file), "--json"])))
        return out


def _refinement(design) -> int:
    """The cells of refinement per bound the design's [certificate] asks for (0: none, or
    one that certify will refuse)."""
    try:
        return design.certificate_spec().refine_cells
    except GainbenchError:
        return 0.0


def _limit_memory() -> None:
    import resource

    resource.setrlimit(resource.RLIMIT_AS, (MEMORY, MEMORY))


def run_process(argv: list[str], seconds: float = 6 * CASE_SECONDS) -> Outcome:
    """``gainbench argv`` in a process of its own, compiled, with MEMORY of address space: a
    long simulation cannot take this one down with it, and a signal shows."""
    try:
        proc = subprocess.run([sys.executable, "-m", "gainbench", *argv], capture_output=True, text=True,
                              timeout=seconds, preexec_fn=_limit_memory)
    except subprocess.TimeoutExpired:
        return Outcome("hang", f"{argv[0]} ran past {seconds} s")
    if proc.returncode < 0:
        return Outcome("signal", f"{argv[0]} killed by signal {-proc.returncode}: {proc.stderr[-300:]!r}")
    if "Traceback" in proc.stderr or "terminate called" in proc.stderr:
        return Outcome("crash", _traceback_summary(proc.stderr))
    if proc.returncode == 2:
        return _error_line(proc.stderr)
    if proc.returncode in (0, 1, 3):
        return Outcome("result", f"exit {proc.returncode}")
    return Outcome("crash", f"exit {proc.returncode}: {proc.stderr[-300:]!r}")


def _traceback_summary(stderr: str) -> str:
    """The exception line, and the innermost frame of our own code, of a printed traceback."""
    lines = stderr.strip().splitlines()
    ours = [ln.strip() for ln in lines if ln.strip().startswith("File ") and str(ROOT) in ln and "/.venv/" not in ln]
    where = ours[-1].replace(f"{ROOT}/", "") if ours else "?"
    return f"{lines[-1][:200] if lines else '?'} ({where})"


def campaign_outcomes(case: Case) -> list[tuple[str, Outcome]]:
    with tempfile.TemporaryDirectory() as tmp:
        file = write_case(Path(tmp), case, CAMPAIGNS)
        return [("load_campaign", run_parser(load_campaign, file)[0])]


def assert_handled(case: Case, outcomes: list[tuple[str, Outcome]]) -> None:
    bad = [f"{name}: {o.kind}: {o.detail}" for name, o in outcomes if not o.handled]
    assert not bad, f"{case}\n" + "\n".join(bad)


# ----- the cases named in issue 10 (each must stay handled), then the generated ones ---------------

def _set(base: str, path: Path_, value: Any) -> Case:
    return Case(base, (Mutation("set", path, value),))


NAMED_DESIGNS = [
    Case("paper_linear", (Mutation("text", (), ("insert", 40, b"\xff\xfe caf\xe9")),)),
    _set("paper_linear", ("scenario", "horizon"), 1e308),
    _set("paper_nonlinear", ("controller", "gains", "kd_vel"), [-5.0, -1.0]),
    _set("custom", ("trajectory", "q"), ["1/0", "1/0"]),
    _set("custom", ("trajectory", "q"), "1/0"),
    _set("custom", ("robot", "gravity"), 1e308),
    _set("three_link", ("robot", "gravity"), 1e308),
]
NAMED_CAMPAIGNS = [
    Case("small", (Mutation("text", (), ("insert", 10, b"\x80\x81")),)),
    _set("small", ("family", 0, "caps", "kp_max"), [0.0, 0.0]),
    _set("paper_campaign", ("family", 1, "caps", "kp_max"), [0.0, 0.0]),
    _set("small", ("scenario", "horizon"), 1e308),
    _set("small", ("robot",), {"name": "two_link", "gravity": 1e308, "links": DESIGNS["custom"]["robot"]["links"]}),
]

FOUND_DESIGNS = [  # generated cases that once crashed or hung the CLI, kept as fixed regression cases
    _set("quintic", ("controller", "gains", "kp_off"), [-0.0, -0.0]),
    _set("paper_nonlinear", ("controller", "gains", "kp_num", 1), 1e308),
    _set("three_link", ("controller", "gains", "kp", 1), -1e308),
    _set("custom", ("scenario", "friction", "viscous", 1), 1e308),
    _set("custom", ("scenario", "horizon"), 1e308),
    _set("paper_nonlinear", ("scenario", "dt"), 1e-300),
    _set("paper_linear", ("scenario", "horizon"), 1e7),
]
URDF_DESIGNS = [  # hostile inputs of the URDF arms and the waypoints trajectory, kept as regression cases
    Case("urdf_arm", (Mutation("set", ("robot", "urdf"), "a\x00b.urdf"),)),
    Case("urdf_arm", (Mutation("set", ("robot", "locked_joints"), ["tip_mount"]),)),
    Case("urdf_arm", (Mutation("urdf", (), ("overwrite", 0, b"\xff\xfe")),)),
    Case("urdf_arm", (Mutation("urdf", (), ("cut", len(URDF_TEXT) // 2, b"")),)),
    _set("urdf_arm", ("certificate", "error_bound"), [1e-200, 1e-200]),
    _set("waypoints", ("trajectory", "points"), [[0.0, 0.0]] * 1000),
    _set("waypoints", ("trajectory", "times"), [0.0, 0.02, 0.02, 0.045]),
]
FOUND_CAMPAIGNS = [
    Case("small", (Mutation("text", (), ("insert", 217, b"a" * 10_000)),)),
    _set("small", ("family", 1, "baseline"), str(EXAMPLES / "paper_nonlinear.toml") * 1000),
]

FUZZ = settings(derandomize=True, deadline=None, database=None, phases=(Phase.explicit, Phase.generate),
                suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])


@pytest.mark.parametrize("case", NAMED_DESIGNS, ids=str)
def test_the_design_cases_of_issue_10(case):
    assert_handled(case, design_outcomes(case))


@pytest.mark.parametrize("case", NAMED_CAMPAIGNS, ids=str)
def test_the_campaign_cases_of_issue_10(case):
    assert_handled(case, campaign_outcomes(case))


@pytest.mark.parametrize("case", FOUND_DESIGNS, ids=str)
def test_the_design_cases_the_fuzz_found(case):
    assert_handled(case, design_outcomes(case))


@pytest.mark.parametrize("case", URDF_DESIGNS, ids=str)
def test_the_urdf_and_waypoints_cases_of_the_re_audit(case):
    assert_handled(case, design_outcomes(case))


@pytest.mark.parametrize("case", FOUND_CAMPAIGNS, ids=str)
def test_the_campaign_cases_the_fuzz_found(case):
    assert_handled(case, campaign_outcomes(case))


@settings(FUZZ, max_examples=250)
@given(case=cases(DESIGNS))
def test_mutated_designs_are_simulated_certified_or_refused(case):
    assert_handled(case, design_outcomes(case))


@settings(FUZZ, max_examples=500)
@given(case=cases(CAMPAIGNS))
def test_mutated_campaigns_are_read_or_refused(case):
    assert_handled(case, campaign_outcomes(case))


@pytest.mark.parametrize("kind", ["design", "campaign"])
def test_schema(kind, capsys):
    assert run_command(["schema", kind]).kind == "result"


SIGNAL_CASES = [
    _set("paper_linear", ("controller", "gains", "kp"), [1e300, 1e300]),
    _set("custom", ("scenario", "q0"), [1e308, -1e308]),
    _set("three_link", ("scenario", "payload"), 1e300),
]


@pytest.mark.parametrize("case", SIGNAL_CASES, ids=str)
def test_compiled_simulation_of_extreme_designs_ends_without_a_signal(case, tmp_path):
    """The C code of an accepted extreme design, in a process of its own."""
    file = write_case(tmp_path, case, DESIGNS)
    proc = subprocess.run([sys.executable, "-m", "gainbench", "simulate", str(file), "--json"],
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode >= 0, f"{case}: killed by signal {-proc.returncode}"
    if proc.returncode == 2:
        assert _error_line(proc.stderr).handled, proc.stderr
    else:
        assert proc.returncode in (0, 1, 3), proc.stderr[-500:]
