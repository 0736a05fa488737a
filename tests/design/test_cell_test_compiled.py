"""The compiled cell test (``design.cell_test_compiled``) against the numpy reference
(``design.refine._test_cells_numpy``) on seeded random cells of the paper arm's, the 3-link arm's
and the UR5's matrix functions (M(q) with the payload as a variable, M(q)^2, the Gram matrix of the
Christoffel symbols, |g(q)|^2 (1 x 1), and negations, as ``extreme_eigenvalue`` tests the largest
eigenvalue):

- soundness: the plain bound of a cell is <= lambda_min at points sampled in it, and a proved cell
  has lambda_min > mu at points sampled in it;
- agreement: proved is the same wherever ||F|| is not within 1e-6 of the limit, lam agrees to
  1e-12 relative (plus 1e-14 ||S(c)||_2: both are backward stable, and W W^T is singular at
  places), the plain bounds to 1e-9 relative (of the bound, or of ||S(c)||_2 where the bound is
  nearer zero than that);
- the branch and bound's queue takes its cells in the order the stacked arrays gave them.
"""
from __future__ import annotations

import math
from pathlib import Path

import casadi as ca
import numpy as np
import pytest

from gainbench.design import refine
from gainbench.design.affine_compiled import affine_enclose_compiled
from gainbench.design.cell_test_compiled import cell_test_compiled, prepare_cell_test
from gainbench.design.refine import SymmetricMatrixFunction
from gainbench.sim.dynamics import build_dynamics, christoffel
from gainbench.sim.errors import ConfigError

ROOT = Path(__file__).resolve().parents[2]
ARMS = {"paper": "paper_nonlinear.toml", "three_link": "three_link_linear.toml", "ur5": "ur5_linear.toml"}
WIDTHS = (1e-3, 0.03, 0.2, 0.8)  # the cells' half widths, rad
CELLS = 1024  # per width
LIMIT = 1.0 - 1e-9  # the bound on ||F|| a proof needs

pytestmark = pytest.mark.skipif(not prepare_cell_test(), reason="no C compiler: the numpy reference serves")


@pytest.fixture(scope="module", params=list(ARMS))
def functions(request):
    """(name, function, box) of one arm: the functions the certificate refines, and more."""
    from gainbench.design.files import load_design

    try:
        robot = load_design(ROOT / "examples" / ARMS[request.param]).robot
    except ConfigError as exc:  # the UR5 needs the optional example-robot-data
        pytest.skip(f"no built-in {request.param}: {exc}")
    n, dyn = robot.n, build_dynamics(robot)

    def gram(q):  # W W^T of the Christoffel symbols, as model_bounds' Gram bound
        c = christoffel(dyn.M(q, 0.0), q)
        W = ca.vertcat(*[ca.horzcat(*[c[i][j][k] for i in range(n) for j in range(n)]) for k in range(n)])
        return W @ W.T

    def gravity_square(q):  # |g(q)|^2, 1 x 1
        g = dyn.g(q, 1.0)
        return ca.dot(g, g)

    q_box = (-math.pi * np.ones(n), math.pi * np.ones(n))
    M = SymmetricMatrixFunction(lambda x: dyn.M(x[:n], x[n]), n + 1)
    square = SymmetricMatrixFunction(lambda q: dyn.M(q, 0.5) @ dyn.M(q, 0.5), n)
    G = SymmetricMatrixFunction(gram, n)
    M_box = (np.r_[q_box[0], 0.0], np.r_[q_box[1], 1.0])
    return [("M", M, M_box), ("-M", refine._Negated(M), M_box), ("M^2", square, q_box),
            ("-gram", refine._Negated(G), q_box), ("gram", G, q_box),
            ("|g|^2", SymmetricMatrixFunction(gravity_square, n), q_box)]


def _cells(box, seed: int) -> refine._Cells:
    """Seeded random cells in ``box``: CELLS of each half width of WIDTHS (clipped to the box)."""
    rng = np.random.default_rng(seed)
    lower, upper = box
    los, his = [], []
    for w in WIDTHS:
        c = lower + rng.uniform(size=(CELLS, len(lower))) * (upper - lower)
        half = w * (upper - lower) / (2 * math.pi) * rng.uniform(0.5, 1.0, (CELLS, len(lower)))
        los.append(np.maximum(c - half, lower))
        his.append(np.minimum(c + half, upper))
    lo, hi = np.vstack(los), np.vstack(his)
    inherited = np.where(rng.uniform(size=len(lo)) < 0.2, -1e3, -np.inf)
    return refine._Cells(lo, hi, inherited)


def _norm_F(fn, part, mu):
    """||F|| as the numpy reference bounds it (_norm of F), inf where a pivot is not positive."""
    lo, hi = part.lo, part.hi
    count, n = len(lo), fn.n
    with np.errstate(all="ignore"):
        Sc = fn.matrices(0.5 * (lo + hi))
        enc = affine_enclose_compiled(fn.value, lo, hi)
        S0 = enc.centre.reshape(count, n, n) - Sc
        G = enc.coefficients.reshape(count, -1, n, n)
        R = enc.radius.reshape(count, n, n)
        U, D = refine._tip_first_ldl(Sc - mu * np.eye(n))
        P = np.linalg.inv(np.where(np.isfinite(U), U, np.eye(n)))
        Pt, absP = P.transpose(0, 2, 1), np.abs(P)
        rounding = np.abs(np.abs(P @ (Sc - mu * np.eye(n)) @ Pt) - np.abs(D)[:, :, None] * np.eye(n))
        rounding = rounding + 1e-13 * (absP @ (np.abs(Sc) + abs(mu)) @ absP.transpose(0, 2, 1))
        E = (np.abs(P @ S0 @ Pt) + np.abs(P[:, None] @ G @ Pt[:, None]).sum(axis=1)
             + absP @ R @ absP.transpose(0, 2, 1) + rounding)
        scale = 1.0 / np.sqrt(np.where(D > 0, D, np.nan))
        F = E * scale[:, :, None] * scale[:, None, :]
        ok = (D > 0).all(axis=1) & np.isfinite(F).all(axis=(1, 2))
        norm = np.full(count, np.inf)
        norm[ok] = refine._norm(F[ok])
    return norm


def _levels(fn, part):
    """mu at which some cells are proved and some not: quantiles of lambda_min at the centres."""
    lam = np.linalg.eigvalsh(fn.matrices(0.5 * (part.lo + part.hi)))[:, 0]
    low = lam.min()
    return [low - 0.02 * abs(low), float(np.quantile(lam, 0.3)), float(np.quantile(lam, 0.7))]


def _both(fn, part, mu):
    """(compiled, numpy) results of the cell test of ``part`` at ``mu``."""
    lo, hi = part.lo, part.hi
    with np.errstate(all="ignore"):
        Sc = fn.matrices(0.5 * (lo + hi))
        enc = affine_enclose_compiled(fn.value, lo, hi)
    compiled = cell_test_compiled(Sc, enc, mu, fn.depends, 0.5 * (hi - lo), part.plain)
    assert compiled is not None
    return compiled, refine._test_cells_numpy(fn, part, mu, fn.depends, Sc, enc), Sc


def test_compiled_agrees_with_the_numpy_reference(functions):
    counts = np.zeros(2, dtype=int)  # proved, not
    for k, (name, fn, box) in enumerate(functions):
        part = _cells(box, seed=k)
        for mu in _levels(fn, part):
            ours, (proved, lam, plain, _), Sc = _both(fn, part, mu)
            assert np.array_equal(np.isfinite(ours.lam), np.isfinite(lam)), name
            finite = np.isfinite(lam)
            size = np.linalg.norm(Sc[finite], 2, axis=(1, 2))
            # both are backward stable: within a few u ||S(c)|| of the truth (W W^T is singular at places)
            assert np.all(np.abs(ours.lam[finite] - lam[finite]) <= 1e-12 * np.abs(lam[finite]) + 1e-14 * size), name
            norm = _norm_F(fn, part, mu)
            clear = ~(np.abs(norm - LIMIT) <= 1e-6)
            assert np.array_equal(ours.proved[clear], proved[clear]), (name, mu)
            both = ~ours.proved & ~proved
            scale = np.maximum(np.abs(plain[both]), np.linalg.norm(Sc[both], 2, axis=(1, 2)))
            gap = np.abs(ours.plain[both] - plain[both])
            assert np.all((gap <= 1e-9 * scale) | (ours.plain[both] == plain[both])), name
            # a proved cell retires with the bound it inherited
            assert np.array_equal(ours.plain[ours.proved], np.maximum(part.plain, -np.inf)[ours.proved])
            counts += [int(ours.proved.sum()), int((~ours.proved).sum())]
    assert counts[0] > 1000 and counts[1] > 1000  # both kinds of cells, many of each


def test_compiled_bounds_hold_at_sampled_points(functions):
    rng = np.random.default_rng(7)
    for k, (name, fn, box) in enumerate(functions):
        part = _cells(box, seed=100 + k)
        part = refine._Cells(part.lo, part.hi, np.full(len(part), -np.inf))  # the cell's own plain bound
        for mu in _levels(fn, part):
            ours, _, _ = _both(fn, part, mu)
            pick = rng.choice(len(part), 96, replace=False)
            points = part.lo[pick, None, :] + rng.uniform(size=(96, 48, fn.dims)) * (part.hi - part.lo)[pick, None, :]
            lam = np.linalg.eigvalsh(fn.matrices(points.reshape(-1, fn.dims))).reshape(96, 48, -1)[:, :, 0].min(axis=1)
            assert np.all(ours.plain[pick] <= lam), name
            proved = ours.proved[pick]
            assert np.all(lam[proved] > mu), name


def test_the_queue_keeps_the_stacked_order():
    rng = np.random.default_rng(3)
    start = refine._Cells(rng.uniform(size=(50, 3)), rng.uniform(size=(50, 3)), rng.uniform(size=50))
    queue = refine._Queue(start)
    lo, hi, plain = start.lo, start.hi, start.plain  # the reference: vstack of the whole queue
    for step in range(400):
        count = int(rng.integers(1, 200))
        part = queue.take(count)
        assert np.array_equal(part.lo, lo[:count]) and np.array_equal(part.hi, hi[:count])
        assert np.array_equal(part.plain, plain[:count])
        lo, hi, plain = lo[count:], hi[count:], plain[count:]
        new = int(rng.integers(0, 2 * count + 1)) if step < 300 else 0
        cells = refine._Cells(rng.uniform(size=(new, 3)), rng.uniform(size=(new, 3)), rng.uniform(size=new))
        queue.push(cells)
        lo, hi, plain = np.vstack([lo, cells.lo]), np.vstack([hi, cells.hi]), np.concatenate([plain, cells.plain])
        part.lo[:] = -1.0  # a caller's writes to a part it took never reach the queue
        assert len(queue) == len(lo)
        if len(queue):
            assert queue.lowest_plain() == plain.min()


def test_without_the_compiled_test_the_numpy_reference_serves(monkeypatch):
    """No compiled cell test (no compiler, or a matrix past MAX_SIZE): extreme_eigenvalue runs on
    the numpy reference, exactly as when that path is chosen outright."""
    rng = np.random.default_rng(5)
    B = rng.normal(size=(3, 3))
    C = rng.normal(size=(3, 3))
    fn = SymmetricMatrixFunction(lambda x: ca.DM(B @ B.T + np.eye(3)) + ca.DM(B + B.T) * ca.sin(x[0]) * 0.3
                                 + ca.DM(C + C.T) * ca.cos(x[0] * x[1]) * 0.2, 2)
    box = (np.array([-2.0, -1.0]), np.array([2.0, 1.0]))
    kwargs = dict(which="min", tolerance=1e-4, max_cells=20_000, batch=256, search=False)
    with monkeypatch.context() as m:
        m.setattr(refine, "cell_test_compiled", lambda *args: None)
        fallback = refine.extreme_eigenvalue(fn, [box], **kwargs)
    with monkeypatch.context() as m:
        m.setattr(refine, "_test_cells", refine._test_cells_numpy)
        reference = refine.extreme_eigenvalue(fn, [box], **kwargs)
    compiled = refine.extreme_eigenvalue(fn, [box], **kwargs)
    assert fallback == reference
    assert fallback.cells > 256 and abs(compiled.bound - reference.bound) <= 1e-9 * abs(reference.bound)


def test_a_matrix_past_the_largest_size_is_left_to_numpy():
    from gainbench.design.affine import AffineEnclosure
    from gainbench.design.cell_test_compiled import MAX_SIZE

    n = MAX_SIZE + 1
    Sc = np.tile(np.eye(n), (4, 1, 1))
    enc = AffineEnclosure(Sc.reshape(4, -1), np.zeros((4, 1, n * n)), np.zeros((4, n * n)))
    assert cell_test_compiled(Sc, enc, 0.5, np.ones(1, bool), np.ones((4, 1)), np.full(4, -np.inf)) is None
    small = cell_test_compiled(Sc[:, :MAX_SIZE, :MAX_SIZE], AffineEnclosure(
        Sc[:, :MAX_SIZE, :MAX_SIZE].reshape(4, -1), np.zeros((4, 1, MAX_SIZE ** 2)), np.zeros((4, MAX_SIZE ** 2))),
        0.5, np.ones(1, bool), np.ones((4, 1)), np.full(4, -np.inf))
    assert small is not None and small.proved.all() and np.all(small.lam == 1.0)
