"""The compiled affine kernel: on the functions the certificate encloses (M(q), the Coriolis
operator, the Gram matrix of the Christoffel symbols, |g|^2 of the paper's arm, the 3-link arm
and the UR5), over seeded random boxes of several widths, its enclosures equal
``design.affine.affine_enclose``'s bit for bit and contain sampled values of the function;
functions it has no rule for get numpy's result; the cached library is rebuilt when its record
does not vouch for it."""
from __future__ import annotations

import hashlib
import math
import os
import shutil
from pathlib import Path

import casadi as ca
import numpy as np
import pytest

from gainbench.design.affine import affine_enclose
from gainbench.design.affine_compiled import affine_enclose_compiled, kernel_library, program
from gainbench.design.refine import SymmetricMatrixFunction
from gainbench.sim.dynamics import build_dynamics, christoffel
from gainbench.sim.errors import ConfigError

ROOT = Path(__file__).resolve().parents[2]
ARMS = {"paper": "paper_nonlinear.toml", "three_link": "three_link_linear.toml", "ur5": "ur5_linear.toml"}
WIDTHS = (1e-3, 0.05, 0.5, 2 * math.pi)


@pytest.fixture(scope="module", params=list(ARMS))
def functions(request):
    """The certificate's SX functions of one arm, by name (as design.bounds builds them)."""
    from gainbench.design.files import load_design

    try:
        robot = load_design(ROOT / "examples" / ARMS[request.param]).robot
    except ConfigError as exc:  # the UR5 needs the optional example-robot-data
        pytest.skip(f"no built-in {request.param}: {exc}")
    n, dyn = robot.n, build_dynamics(robot)

    def coriolis_square(z):  # ||C(q, x) x||^2 / |x|^4, as bounds._coriolis_square
        q, x = z[:n], z[n:]
        v = dyn.C(q, x, 1.0) @ x
        r = ca.dot(x, x)
        return ca.dot(v, v) / (r * r)

    def gram(q):  # W W^T of the Christoffel symbols, as bounds._gram
        c = christoffel(dyn.M(q, 0.0), q)
        W = ca.vertcat(*[ca.horzcat(*[c[i][j][k] for i in range(n) for j in range(n)]) for k in range(n)])
        return W @ W.T

    def gravity_square(q):
        g = dyn.g(q, 1.0)
        return ca.dot(g, g)

    return {"M": SymmetricMatrixFunction(lambda q: dyn.M(q, 1.0), n).value,
            "g vector": ca.Function("g", [q := ca.SX.sym("q", n)], [dyn.g(q, 1.0)]),
            "|g|^2": SymmetricMatrixFunction(gravity_square, n).value,
            "coriolis": SymmetricMatrixFunction(coriolis_square, 2 * n).value,
            "gram": SymmetricMatrixFunction(gram, n).value}


def _boxes(fn: ca.Function, count: int, width: float, seed: int):
    rng = np.random.default_rng(seed)
    centre = rng.uniform(-math.pi, math.pi, (count, fn.nnz_in(0)))
    # mixed widths within a batch too, and some degenerate (point) dimensions
    half = 0.5 * width * rng.uniform(0.0, 1.0, centre.shape) * (rng.uniform(size=centre.shape) > 0.1)
    return centre - half, centre + half


def _assert_identical(a, b):
    for name in ("centre", "coefficients", "radius"):
        x, y = getattr(a, name), getattr(b, name)
        assert x.shape == y.shape, name
        assert np.array_equal(x, y), f"{name}: {np.sum(x != y)} entries differ, by up to {np.max(np.abs(x - y))}"


@pytest.mark.parametrize("width", WIDTHS)
def test_compiled_enclosures_equal_numpys_bit_for_bit(functions, width):
    for name, fn in functions.items():
        assert program(fn) is not None, f"{name}: an operation without a compiled rule"
        lo, hi = _boxes(fn, 300, width, seed=int(width * 1000) + len(name))
        _assert_identical(affine_enclose(fn, lo, hi), affine_enclose_compiled(fn, lo, hi))


@pytest.mark.parametrize("width", WIDTHS[:3])
def test_compiled_enclosures_contain_sampled_values(functions, width):
    rng = np.random.default_rng(7)
    for name, fn in functions.items():
        lo, hi = _boxes(fn, 200, width, seed=3)
        enc = affine_enclose_compiled(fn, lo, hi)
        mid, half = 0.5 * (lo + hi), 0.5 * (hi - lo)
        for _ in range(5):
            eps = rng.uniform(-1, 1, lo.shape)
            values = np.array(fn.map(len(lo))((mid + half * eps).T)).T.reshape(len(lo), -1)
            affine = enc.centre + np.einsum("bd,bdo->bo", eps, enc.coefficients)
            ok = np.isfinite(values)
            assert np.all(np.abs(values - affine)[ok] <= enc.radius[ok]), name


def test_edge_cases_match_numpy():
    """Divisions by intervals holding 0, |x| across 0, overflow, constants only, point boxes."""
    x = ca.SX.sym("x", 3)
    outs = [x[0] / x[1], 1 / (x[0] - x[2]), ca.fabs(x[1]), ca.fabs(x[0] * x[1] - 0.1), x[0] * 1e300 * x[1],
            ca.sin(x[2] * 40) * ca.cos(x[0]), (x[0] + 3) / 2.0, ca.SX(2.5) * ca.SX(4.0) + x[1] * 0,
            (x[2] - x[1]) ** 2, -x[0] + 2 * x[1]]
    fn = ca.Function("edge", [x], [ca.vertcat(*outs)])
    rng = np.random.default_rng(11)
    lo = rng.uniform(-2, 2, (500, 3))
    hi = lo + rng.choice([0.0, 1e-9, 0.3, 3.0], size=lo.shape)
    _assert_identical(affine_enclose(fn, lo, hi), affine_enclose_compiled(fn, lo, hi))


def test_functions_without_a_rule_get_numpys_result():
    x = ca.SX.sym("x", 2)
    fn = ca.Function("f", [x], [ca.fmin(x[0], x[1]) + ca.exp(x[0])])
    assert program(fn) is None
    lo, hi = np.zeros((4, 2)), np.ones((4, 2))
    _assert_identical(affine_enclose(fn, lo, hi), affine_enclose_compiled(fn, lo, hi))


def test_a_library_its_record_does_not_vouch_for_is_rebuilt(tmp_path, monkeypatch):
    from gainbench.sim.compile import find_compiler

    if find_compiler() is None:
        pytest.skip("no C compiler")
    seed, folder = tmp_path / "seed", tmp_path / "cache"
    monkeypatch.setenv("GAINBENCH_CACHE_DIR", str(seed))
    assert kernel_library() is not None
    # a copy this process has not loaded (overwriting a loaded library in place would crash it, SIGBUS)
    shutil.copytree(seed, folder)
    monkeypatch.setenv("GAINBENCH_CACHE_DIR", str(folder))
    (library,) = folder.glob("gainbench_affine_*.so")
    os.chmod(library, 0o644)
    library.write_bytes(b"garbage")  # a planted or truncated library: never loaded
    os.chmod(library, 0o444)
    assert kernel_library() is not None  # ctypes would raise on loading the garbage
    rebuilt = library.read_bytes()
    assert rebuilt.startswith(b"\x7fELF")
    record = library.with_name(library.name + ".sha256").read_text()
    assert record == f"{hashlib.sha256(rebuilt).hexdigest()}  {library.name}\n"
