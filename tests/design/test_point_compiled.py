"""The compiled point evaluator (``design.affine_compiled.evaluate_compiled``) that
``SymmetricMatrixFunction.matrices`` now uses: on the certificate's functions of the paper's arm,
the 3-link arm and the UR5, at seeded random points (wide, tiny and overflowing ones), its values
equal CasADi's virtual machine's bit for bit (NaN and the sign of zero included); a function with
an operation it has no rule for falls back to the virtual machine."""
from __future__ import annotations

import math
from pathlib import Path

import casadi as ca
import numpy as np
import pytest

from gainbench.design.affine_compiled import evaluate_compiled
from gainbench.design.refine import SymmetricMatrixFunction
from gainbench.sim.dynamics import build_dynamics, christoffel
from gainbench.sim.errors import ConfigError

ROOT = Path(__file__).resolve().parents[2]
ARMS = {"paper": "paper_nonlinear.toml", "three_link": "three_link_linear.toml", "ur5": "ur5_linear.toml"}


@pytest.fixture(scope="module", params=list(ARMS))
def functions(request):
    """SymmetricMatrixFunctions of one arm as the bounds build them: M(q, m), C^T C, the
    Christoffel Gram matrix, ||C(q, x) x||^2 / |x|^4 (a division)."""
    from gainbench.design.files import load_design

    try:
        robot = load_design(ROOT / "examples" / ARMS[request.param]).robot
    except ConfigError as exc:  # the UR5 needs the optional example-robot-data
        pytest.skip(f"no built-in {request.param}: {exc}")
    n, dyn = robot.n, build_dynamics(robot)

    def coriolis_gram(x):
        C = dyn.C(x[:n], x[n:2 * n], x[2 * n])
        return C.T @ C

    def coriolis_square(z):
        q, x = z[:n], z[n:]
        v = dyn.C(q, x, 1.0) @ x
        r = ca.dot(x, x)
        return ca.dot(v, v) / (r * r)

    def gram(q):
        c = christoffel(dyn.M(q, 0.0), q)
        W = ca.vertcat(*[ca.horzcat(*[c[i][j][k] for i in range(n) for j in range(n)]) for k in range(n)])
        return W @ W.T

    return {"M": SymmetricMatrixFunction(lambda x: dyn.M(x[:n], x[n]), n + 1),
            "C^T C": SymmetricMatrixFunction(coriolis_gram, 2 * n + 1),
            "coriolis": SymmetricMatrixFunction(coriolis_square, 2 * n),
            "gram": SymmetricMatrixFunction(gram, n)}


def _virtual_machine(fn: SymmetricMatrixFunction, points: np.ndarray) -> np.ndarray:
    out = np.array(fn.value.map(points.shape[0])(points.T))
    return out.T.reshape(-1, fn.n, fn.n).transpose(0, 2, 1)


def _points(dims: int, seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    wide = rng.uniform(-2 * math.pi, 2 * math.pi, (3000, dims))
    tiny = rng.uniform(-1e-8, 1e-8, (200, dims))
    exact = np.zeros((5, dims))  # zeros: 0/0 in the Coriolis quotient, signed zeros elsewhere
    huge = rng.uniform(-1e300, 1e300, (50, dims))  # overflow to inf and NaN
    return np.vstack([wide, tiny, exact, -exact, huge])


@pytest.mark.parametrize("seed", [0, 1])
def test_matrices_equal_the_virtual_machine_bit_for_bit(functions, seed):
    for name, fn in functions.items():
        points = _points(fn.dims, seed)
        with np.errstate(all="ignore"):
            compiled = evaluate_compiled(fn.value, points)
            assert compiled is not None, f"{name}: the evaluator has no rule for an operation"
            ours, theirs = fn.matrices(points), _virtual_machine(fn, points)
        assert ours.shape == theirs.shape == (len(points), fn.n, fn.n)
        same = ours.view(np.int64) == theirs.view(np.int64)  # bits: NaN payloads and -0.0 too
        assert same.all(), f"{name}: {np.sum(~same)} entries differ"


def test_unsupported_operation_falls_back_to_the_virtual_machine():
    fn = SymmetricMatrixFunction(lambda x: ca.diag(ca.vertcat(ca.exp(x[0]), ca.fmin(x[0], x[1]))), 2)
    points = np.random.default_rng(0).uniform(-3, 3, (64, 2))
    assert evaluate_compiled(fn.value, points) is None
    assert np.array_equal(fn.matrices(points), _virtual_machine(fn, points))


def test_evaluator_checks_the_points_shape():
    fn = SymmetricMatrixFunction(lambda x: ca.diag(x), 3)
    with pytest.raises(ValueError):
        evaluate_compiled(fn.value, np.zeros((4, 2)))


def test_a_moment_without_a_compiler_is_not_remembered(monkeypatch):
    """With no compiler (CC empty) the evaluator says None; once the compiler is back it
    evaluates again: a None is never kept for the rest of the process (in one CI run a test that
    hid the compiler left every later point evaluation in that worker on None)."""
    from gainbench.sim.compile import loaded_once

    x = ca.SX.sym("x", 2)
    fn = ca.Function("f", [x], [ca.sin(x[0]) * x[1]])
    points = np.array([[0.5, 2.0], [1.0, -1.0]])
    calls = []
    probe = loaded_once(lambda: calls.append(1) or (None if len(calls) < 3 else "loaded"))
    assert probe() is None and probe() is None and probe() == "loaded" and probe() == "loaded" and len(calls) == 3
    with monkeypatch.context() as m:
        m.setenv("CC", "")
        hidden = evaluate_compiled(fn, points)  # None if this is the first use in the process
    found = evaluate_compiled(fn, points)
    assert found is not None and hidden is None or np.array_equal(hidden, found)
    np.testing.assert_array_equal(found[:, 0], np.sin(points[:, 0]) * points[:, 1])
