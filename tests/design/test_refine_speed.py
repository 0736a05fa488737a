"""The faster numpy cell test ``design.refine._test_cells_numpy`` decides every cell as before: the Perron-root screen
``_norm_below`` answers exactly ``_norm(F) < limit`` (on seeded random nonnegative matrices, many
within a hair of the limit), and ``extreme_eigenvalue`` on the paper's arm, the 3-link arm and the
UR5 returns bit for bit what it returned with the previous ``_test_cells`` (kept below as the
reference: eigvalsh of every matrix, the plain bound of every cell)."""
from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from gainbench.design import refine
from gainbench.design.affine_compiled import affine_enclose_compiled
from gainbench.design.refine import SymmetricMatrixFunction, extreme_eigenvalue
from gainbench.sim.dynamics import build_dynamics
from gainbench.sim.errors import ConfigError

ROOT = Path(__file__).resolve().parents[2]
ARMS = {"paper": "paper_nonlinear.toml", "three_link": "three_link_linear.toml", "ur5": "ur5_linear.toml"}


def _reference_test_cells(fn, part, mu, split_dims):
    """``_test_cells`` as it was before the screen (commit 7ba93d5), the reference."""
    lo, hi = part.lo, part.hi
    count, n = len(lo), fn.n
    centre, half = 0.5 * (lo + hi), 0.5 * (hi - lo)
    with np.errstate(all="ignore"):
        Sc = fn.matrices(centre)
        enc = affine_enclose_compiled(fn.value, lo, hi)
        S0 = enc.centre.reshape(count, n, n) - Sc
        G = enc.coefficients.reshape(count, -1, n, n)
        R = enc.radius.reshape(count, n, n)
        finite = np.isfinite(Sc).all(axis=(1, 2))
        lam = np.where(finite, np.linalg.eigvalsh(np.where(finite[:, None, None], Sc, 0.0))[:, 0], -np.inf)
        wide = np.abs(S0) + np.abs(G).sum(axis=1) + R
        plain = lam - refine._norm(np.where(np.isfinite(wide), wide, 0.0))
        plain = np.where(np.isfinite(wide).all(axis=(1, 2)), plain, -np.inf)
        U, D = refine._tip_first_ldl(Sc - mu * np.eye(n))
        P = np.linalg.inv(np.where(np.isfinite(U), U, np.eye(n)))
        Pt, absP = P.transpose(0, 2, 1), np.abs(P)
        rounding = np.abs(np.abs(P @ (Sc - mu * np.eye(n)) @ Pt) - np.abs(D)[:, :, None] * np.eye(n))
        rounding = rounding + 1e-13 * (absP @ (np.abs(Sc) + abs(mu)) @ absP.transpose(0, 2, 1))
        PG = np.abs(P[:, None] @ G @ Pt[:, None])
        PR = absP @ R @ absP.transpose(0, 2, 1)
        E = np.abs(P @ S0 @ Pt) + PG.sum(axis=1) + PR + rounding
        scale = 1.0 / np.sqrt(np.where(D > 0, D, np.nan))
        F = E * scale[:, :, None] * scale[:, None, :]
        ok = (D > 0).all(axis=1) & np.isfinite(F).all(axis=(1, 2))
        proved = ok & (refine._norm(np.where(ok[:, None, None], F, 0.0)) < 1.0 - 1e-9) & (lam > mu)
        weight = np.sqrt(((PG * scale[:, None, :, None] * scale[:, None, None, :]) ** 2).sum(axis=(2, 3)))
        rest = np.sqrt(((PR * scale[:, :, None] * scale[:, None, :]) ** 2).sum(axis=(1, 2)))
    share = np.where(split_dims, half, 0.0)
    share = share / np.maximum(share.sum(axis=1, keepdims=True), 1e-300)
    score = np.where(np.isfinite(weight), weight, 0.0) + np.where(np.isfinite(rest), rest, 1e300)[:, None] * share
    score = np.where(split_dims & (half > 0), score, -1.0)
    return proved, lam, np.maximum(plain, part.plain), score.argmax(axis=1)


@pytest.mark.parametrize("n", [1, 2, 3, 6])
def test_screen_answers_exactly_as_eigvalsh(n):
    rng = np.random.default_rng(n)
    F = rng.uniform(0, 1, (4000, n, n)) * (rng.uniform(size=(4000, n, n)) > 0.3)  # sparse: reducible ones too
    F[:200] = 0.0
    F[200:400] = np.eye(n) * rng.uniform(0, 2, (200, 1, 1))  # diagonal: the root is the largest entry
    root = refine._norm(F)
    # scale most of them so their root sits near the limit: far, close, within the guard, at it
    target = 1.0 - 1e-9
    offsets = np.concatenate([rng.uniform(-0.5, 0.5, 1600), rng.uniform(-1e-5, 1e-5, 1000),
                              rng.uniform(-1e-11, 1e-11, 800), np.zeros(200)])
    F[400:] *= ((target * (1 + offsets)) / np.where(root[400:] > 0, root[400:], 1.0))[:, None, None]
    expected = refine._norm(F) < target
    assert expected.any() and not expected.all()
    assert np.array_equal(refine._norm_below(F, target), expected)


@pytest.fixture(scope="module", params=list(ARMS))
def arm(request):
    from gainbench.design.files import load_design

    try:
        return load_design(ROOT / "examples" / ARMS[request.param]).robot
    except ConfigError as exc:  # the UR5 needs the optional example-robot-data
        pytest.skip(f"no built-in {request.param}: {exc}")


def test_refinement_bit_identical_to_the_reference(arm, monkeypatch):
    n, dyn = arm.n, build_dynamics(arm)
    cases = [(SymmetricMatrixFunction(lambda x: dyn.M(x[:n], x[n]), n + 1),
              (np.r_[-math.pi * np.ones(n), 0.0], np.r_[math.pi * np.ones(n), 1.0])),
             (SymmetricMatrixFunction(lambda q: dyn.M(q, 0.5) @ dyn.M(q, 0.5), n),
              (-0.7 * np.ones(n), 0.9 * np.ones(n)))]
    cells = 6000 if n > 3 else 20_000
    for fn, box in cases:
        for which in ("min", "max"):
            kwargs = dict(which=which, tolerance=0.01, max_cells=cells, batch=1024, search=False)
            with monkeypatch.context() as m:  # the numpy path (the compiled one: test_cell_test_compiled.py)
                m.setattr(refine, "_test_cells", refine._test_cells_numpy)
                ours = extreme_eigenvalue(fn, [box], **kwargs)
            with monkeypatch.context() as m:
                m.setattr(refine, "_test_cells", _reference_test_cells)
                theirs = extreme_eigenvalue(fn, [box], **kwargs)
            assert (ours.bound, ours.sampled, ours.cells, ours.converged) == \
                (theirs.bound, theirs.sampled, theirs.cells, theirs.converged), (which, ours, theirs)
