"""Guaranteed extreme eigenvalues of a smooth symmetric matrix function over boxes, proved by
branch and bound to within a tolerance of the sampled extreme (or as close as a budget of
cells allows).

The smallest eigenvalue is bounded by proving S(x) - mu I positive definite on every cell for
one mu just below the sampled minimum s, mu = s - tolerance |s|. On a cell with centre c:

- S over the cell is an affine form (``design.affine``): S(x) in S0 + sum_i G_i eps_i + [-R, R];
- S(c) - mu I = U D U^T, factorised from the last joint to the first (U unit upper
  triangular). For a serial arm the last rows of M are the inertia of the last bodies, nearly
  constant, so in that basis the near-singular direction (a light wrist spinning) sits in one
  pivot of D whose entry of U^-1 (S(x) - S(c)) U^-T is small, instead of being smeared over
  every entry as in an eigenbasis;
- then S(x) - mu I = U (D + E(x)) U^T with |E(x)| <= E^ elementwise, and D + E(x) > 0 for every
  x of the cell when ||D^-1/2 E^ D^-1/2||_2 < 1 (a congruence and a scaled Weyl bound).

A cell whose centre already has a pivot <= 0 is a sample below mu: mu moves down with the new
sampled minimum. Cells that pass are retired; the others are halved across the dimension whose
terms weigh most in that norm. Whatever the budget, the result is guaranteed: past fixed
fractions of the cell budget (1/2, 3/4, 7/8, ...) mu is loosened (a cell proved for mu is proved
for any smaller mu), and cells still unproved at the end contribute the plain bound
lambda_min(S(c)) - ||E^||_2 of their last enclosure. The budget is work (cells), never seconds:
the same inputs give the same bound on every machine, however loaded.

The largest eigenvalue is the smallest of -S.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import casadi as ca
import numpy as np

from .affine_compiled import affine_enclose_compiled
from .interval import cells as grid_cells


@dataclass(frozen=True)
class RefinedBound:
    """A guaranteed bound, the sampled extreme it is compared with, and how it was obtained."""

    bound: float  # guaranteed: <= the true minimum (which="min") or >= the true maximum
    sampled: float  # the extreme seen at the sampled points (the cell centres): the truth lies between
    cells: int  # cells evaluated (the work spent)
    converged: bool  # proved within the tolerance of the sampled value
    max_cells: int = 0  # the budget it was computed with (0: not a refinement, e.g. a sum of bounds)
    from_cache: bool = False  # read from the bounds' disk store (design.bounds_store), not computed now

    @property
    def tightness(self) -> float:
        """|bound / sampled - 1|: how far the guaranteed bound can be from the truth, relatively."""
        if self.sampled == 0:
            return 0.0 if self.bound == 0 else math.inf
        return abs(self.bound / self.sampled - 1.0)


class SymmetricMatrixFunction:
    """x -> S(x), an n x n symmetric matrix, smooth on the boxes it is asked about."""

    def __init__(self, build, dims: int):
        """``build(x)`` returns the matrix as a CasADi SX expression of the SX vector ``x``."""
        x = ca.SX.sym("x", dims)
        S = ca.densify(ca.SX(build(x)))
        S = 0.5 * (S + S.T)
        self.n, self.dims = S.shape[0], dims
        self.value = ca.Function("S", [x], [ca.vec(S)])
        self.depends = np.array([bool(ca.depends_on(ca.vec(S), x[i])) for i in range(dims)])

    def matrices(self, points: np.ndarray) -> np.ndarray:
        """S at many points (rows): (points, n, n)."""
        count = points.shape[0]
        maps = self.__dict__.setdefault("_maps", {})
        if count not in maps:
            maps[count] = self.value.map(count)
        out = np.array(maps[count](points.T))
        return out.T.reshape(-1, self.n, self.n).transpose(0, 2, 1)


class _Negated(SymmetricMatrixFunction):
    """-S: its smallest eigenvalue is minus the largest of S."""

    def __init__(self, fn: SymmetricMatrixFunction):
        x = ca.SX.sym("x", fn.dims)
        self.n, self.dims, self.depends = fn.n, fn.dims, fn.depends
        self.value = ca.Function("S", [x], [-fn.value(x)])


@dataclass(frozen=True)
class _Cells:
    """The cells still to prove: boxes and the plain bound inherited from an enclosing cell."""

    lo: np.ndarray
    hi: np.ndarray
    plain: np.ndarray

    def __len__(self) -> int:
        return len(self.lo)

    def take(self, count: int) -> tuple["_Cells", "_Cells"]:
        return (_Cells(self.lo[:count], self.hi[:count], self.plain[:count]),
                _Cells(self.lo[count:], self.hi[count:], self.plain[count:]))

    def join(self, other: "_Cells") -> "_Cells":
        return _Cells(np.vstack([self.lo, other.lo]), np.vstack([self.hi, other.hi]),
                      np.concatenate([self.plain, other.plain]))


def _tip_first_ldl(A: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """A = U diag(D) U^T for a batch of symmetric matrices, U unit upper triangular, pivots
    taken from the last row up (the tip of a serial arm first)."""
    A = A.copy()
    cells_, n, _ = A.shape
    U = np.tile(np.eye(n), (cells_, 1, 1))
    D = np.zeros((cells_, n))
    for k in range(n - 1, -1, -1):
        D[:, k] = A[:, k, k]
        with np.errstate(divide="ignore", invalid="ignore"):
            col = A[:, :k, k] / D[:, k][:, None]
        U[:, :k, k] = col
        A[:, :k, :k] -= col[:, :, None] * A[:, None, :k, k]
    return U, D


def _norm(F: np.ndarray) -> np.ndarray:
    """An upper bound on the spectral norm of every matrix dominated entrywise by the
    nonnegative F: the Perron root of its symmetric part's entrywise maximum (its largest
    eigenvalue, padded for rounding)."""
    F = np.maximum(F, F.transpose(0, 2, 1))
    return np.linalg.eigvalsh(F)[:, -1] * (1 + 1e-12) + 1e-300


def _test_cells(fn: SymmetricMatrixFunction, part: _Cells, mu: float, split_dims: np.ndarray):
    """For each cell: (proved lambda_min > mu on it, the centre's lambda_min, a plain guaranteed
    lower bound of lambda_min over it, the dimension to split)."""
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
        wide = np.abs(S0) + np.abs(G).sum(axis=1) + R  # |S(x) - S(c)| <= wide on the cell
        plain = lam - _norm(np.where(np.isfinite(wide), wide, 0.0))
        plain = np.where(np.isfinite(wide).all(axis=(1, 2)), plain, -np.inf)
        U, D = _tip_first_ldl(Sc - mu * np.eye(n))
        P = np.linalg.inv(np.where(np.isfinite(U), U, np.eye(n)))
        Pt, absP = P.transpose(0, 2, 1), np.abs(P)
        # P (S(c) - mu I) P^T is diag(D) up to rounding, which goes into E^ with the rest
        rounding = np.abs(np.abs(P @ (Sc - mu * np.eye(n)) @ Pt) - np.abs(D)[:, :, None] * np.eye(n))
        rounding = rounding + 1e-13 * (absP @ (np.abs(Sc) + abs(mu)) @ absP.transpose(0, 2, 1))
        PG = np.abs(P[:, None] @ G @ Pt[:, None])
        PR = absP @ R @ absP.transpose(0, 2, 1)
        E = np.abs(P @ S0 @ Pt) + PG.sum(axis=1) + PR + rounding
        scale = 1.0 / np.sqrt(np.where(D > 0, D, np.nan))
        F = E * scale[:, :, None] * scale[:, None, :]
        ok = (D > 0).all(axis=1) & np.isfinite(F).all(axis=(1, 2))
        proved = ok & (_norm(np.where(ok[:, None, None], F, 0.0)) < 1.0 - 1e-9) & (lam > mu)
        # split where the linear terms weigh most; the remainder is shared out by width
        weight = np.sqrt(((PG * scale[:, None, :, None] * scale[:, None, None, :]) ** 2).sum(axis=(2, 3)))
        rest = np.sqrt(((PR * scale[:, :, None] * scale[:, None, :]) ** 2).sum(axis=(1, 2)))
    share = np.where(split_dims, half, 0.0)
    share = share / np.maximum(share.sum(axis=1, keepdims=True), 1e-300)
    score = np.where(np.isfinite(weight), weight, 0.0) + np.where(np.isfinite(rest), rest, 1e300)[:, None] * share
    score = np.where(split_dims & (half > 0), score, -1.0)
    return proved, lam, np.maximum(plain, part.plain), score.argmax(axis=1)


def _halve(lo: np.ndarray, hi: np.ndarray, dims: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Each cell cut in two across its dimension ``dims[i]``: the two halves, stacked."""
    rows = np.arange(len(lo))
    mid = 0.5 * (lo[rows, dims] + hi[rows, dims])
    left_hi, right_lo = hi.copy(), lo.copy()
    left_hi[rows, dims] = mid
    right_lo[rows, dims] = mid
    return np.vstack([lo, right_lo]), np.vstack([left_hi, hi])


def _start(fn: SymmetricMatrixFunction, boxes, initial: int, samples: int, seed: int) -> tuple[_Cells, float]:
    """The first cells (``initial`` per dimension S depends on) and the sampled minimum over
    ``samples`` seeded random points of the boxes and the cells' centres."""
    los, his, points = [], [], []
    rng = np.random.default_rng(seed)
    for lower, upper in boxes:
        lower, upper = np.asarray(lower, float), np.asarray(upper, float)
        split = fn.depends & (upper > lower)
        lo, hi = grid_cells(lower, upper, np.where(split, initial, 1))
        los.append(lo)
        his.append(hi)
        points.append(lower + rng.uniform(size=(max(samples // len(boxes), 1), len(lower))) * (upper - lower))
    lo, hi = np.vstack(los), np.vstack(his)
    points = np.vstack(points + [0.5 * (lo + hi)])
    with np.errstate(all="ignore"):
        values = fn.matrices(points)
    if not np.all(np.isfinite(values)):
        return _Cells(lo, hi, np.full(len(lo), -np.inf)), math.nan
    return _Cells(lo, hi, np.full(len(lo), -np.inf)), float(np.linalg.eigvalsh(values)[:, 0].min())


def extreme_eigenvalue(fn: SymmetricMatrixFunction, boxes: list[tuple[np.ndarray, np.ndarray]], which: str = "min",
                       tolerance: float = 0.02, max_cells: int = 4_000_000, initial: int = 2, batch: int = 4096,
                       samples: int = 2048, seed: int = 0) -> RefinedBound:
    """Guaranteed min (or max) over the union of ``boxes`` of the smallest (largest) eigenvalue of S.

    Proves lambda_min > mu = s - ``tolerance`` |s| (s the sampled minimum) on every cell, halving
    the cells that do not yet pass, ``batch`` at a time, until ``max_cells`` cells are evaluated;
    once more than 1/2, 3/4, 7/8, ... of ``max_cells`` are spent, mu is loosened step by step (see
    the module's docstring). The first cells (``initial`` per dimension that S depends on) are
    always evaluated, for a plain bound, whatever ``max_cells`` (0: those only). The budget is a
    count of cells, so the bound is the same on every machine, under any load.

    Parameters
    ----------
    fn : SymmetricMatrixFunction
        x -> S(x).
    boxes : list of (numpy.ndarray, numpy.ndarray)
        (lower, upper) corners of the boxes of x whose union is searched.
    which : str
        ``"min"`` for a lower bound on the smallest eigenvalue, anything else for an upper bound
        on the largest.
    tolerance : float
        The relative distance from the sampled extreme at which the bound counts as converged.
    max_cells : int
        The most cells evaluated beyond the first ones (the work budget).
    initial : int
        Cells per dimension that S depends on, to start.
    batch : int
        Cells tested at a time.
    samples : int
        Seeded random points of the boxes sampled for the first estimate of the extreme.
    seed : int
        Seed of those points.

    Returns
    -------
    RefinedBound
        The guaranteed bound, the sampled extreme, the cells evaluated, whether it converged and
        ``max_cells``; a bound of -inf (min) or inf (max) when S overflows at a sample.
    """
    sign = 1.0 if which == "min" else -1.0
    target = fn if which == "min" else _Negated(fn)
    queue, sampled = _start(target, boxes, initial, samples, seed)
    if not math.isfinite(sampled):  # an overflowing model: no finite bound exists, say so
        return RefinedBound(-sign * math.inf, math.nan, len(queue), False, max_cells)
    slack, loosest = tolerance, max(64 * tolerance, 1.0)
    mu = sampled - slack * abs(sampled)
    first, total, loosen_at = len(queue), 0, 0.5
    while len(queue) and (total < max_cells or total < first):  # the first cells always, for a plain bound
        if total > loosen_at * max_cells and slack < loosest:
            # a looser mu each time half the remaining budget is spent: every cell proved so far
            # still holds for it, and the rest need wider margins only
            slack, loosen_at = min(4 * slack, loosest), 0.5 * (1 + loosen_at)
            mu = sampled - slack * abs(sampled)
        part, queue = queue.take(batch)
        proved, lam, plain, split = _test_cells(target, part, mu, target.depends)
        total += len(part)
        if np.any(~(lam > mu)):  # a sample below mu: the minimum is lower than thought
            sampled = min(sampled, float(np.nanmin(np.where(np.isnan(lam), np.inf, lam))))
            mu = min(mu, sampled - slack * abs(sampled))
        keep = ~proved
        lo, hi = _halve(part.lo[keep], part.hi[keep], split[keep])
        queue = queue.join(_Cells(lo, hi, np.tile(plain[keep], 2)))
    converged = len(queue) == 0 and slack == tolerance
    bound = min(mu, float(queue.plain.min())) if len(queue) else mu
    return RefinedBound(sign * bound, sign * sampled, total, converged, max_cells)


__all__ = ["RefinedBound", "SymmetricMatrixFunction", "extreme_eigenvalue"]
