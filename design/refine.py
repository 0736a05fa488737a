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

The cell test runs in compiled C (``design.cell_test_compiled``: the same mathematics per cell,
every bound padded for the C arithmetic's rounding), with ``_test_cells_numpy`` as the reference
and the path on a machine without a C compiler. The queue of cells is first in, first out, in
one growing buffer.

The value a bound is compared with (``RefinedBound.sampled``) is the best found: the sampled
extreme, improved at the end by a seeded multi-start local search (``best_found``: a bounded
Newton-type search from the best sampled points, fixed evaluation counts), so "guaranteed
against best found" is the gap within which the truth lies. The proof itself is unchanged by it: mu follows the branch and
bound's own samples, and a lower best found only narrows the reported gap.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import casadi as ca
import numpy as np
from scipy.optimize import minimize

from .affine_compiled import affine_enclose_compiled, evaluate_compiled, prepare_kernel
from .cell_test_compiled import cell_test_compiled, prepare_cell_test
from .interval import cells as grid_cells


@dataclass(frozen=True)
class RefinedBound:
    """A guaranteed bound, the sampled extreme it is compared with, and how it was obtained."""

    bound: float  # guaranteed: <= the true minimum (which="min") or >= the true maximum
    sampled: float  # the best extreme found (samples, cell centres, best_found): the truth lies between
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
        n = S.shape[0]
        # the symmetric part, each pair (i, j), (j, i) one expression (0.5 (a + b) = 0.5 (b + a)
        # in floating point and in affine arithmetic alike), and common subexpressions evaluated
        # once (ca.cse): the same values, about a third fewer instructions for a Gram matrix
        sym = ca.SX(n, n)
        for i in range(n):
            for j in range(i, n):
                sym[i, j] = sym[j, i] = 0.5 * (S[i, j] + S[j, i])
        self.n, self.dims = n, dims
        self.value = ca.Function("S", [x], [ca.cse(ca.vec(ca.densify(sym)))])
        self.depends = np.array([bool(ca.depends_on(ca.vec(S), x[i])) for i in range(dims)])

    def matrices(self, points: np.ndarray) -> np.ndarray:
        """S at many points (rows): (points, n, n). By the compiled point evaluator (CasADi's
        virtual machine's values bit for bit, ``design.affine_compiled.evaluate_compiled``), else
        on the virtual machine itself."""
        flat = evaluate_compiled(self.value, points)
        if flat is None:
            count = points.shape[0]
            maps = self.__dict__.setdefault("_maps", {})
            if count not in maps:
                maps[count] = self.value.map(count)
            flat = np.array(maps[count](points.T)).T
        return flat.reshape(-1, self.n, self.n).transpose(0, 2, 1)


class _Negated(SymmetricMatrixFunction):
    """-S: its smallest eigenvalue is minus the largest of S."""

    def __init__(self, fn: SymmetricMatrixFunction):
        x = ca.SX.sym("x", fn.dims)
        self.n, self.dims, self.depends = fn.n, fn.dims, fn.depends
        self.value = ca.Function("S", [x], [-fn.value(x)])


@dataclass(frozen=True)
class _Cells:
    """Cells: boxes and the plain bound inherited from an enclosing cell."""

    lo: np.ndarray
    hi: np.ndarray
    plain: np.ndarray

    def __len__(self) -> int:
        return len(self.lo)


class _Queue:
    """The cells still to prove, first in first out: taken from the front ``batch`` at a time,
    the halves of those not proved appended at the back. One buffer, taken from by views and
    appended to in place; when full, what is left and the new cells move to the buffer's front
    if they fit below the cells taken last, else into a new buffer twice their size. A take's
    view stays intact, and writes to it stay out of the queue, until the next take. So a
    batch costs the copy of its own new cells, not of the whole queue, the buffer's memory is
    reused rather than allocated afresh (the Panda's queue of millions of cells spent 10 s of
    135 in fresh allocations), and the cells come out in the order a stack of the whole queue
    gave them."""

    def __init__(self, cells: _Cells):
        self._lo, self._hi, self._plain = cells.lo.copy(), cells.hi.copy(), cells.plain.copy()
        self._start, self._end = 0, len(cells)
        self._taken = 0  # where the cells taken last begin

    def __len__(self) -> int:
        return self._end - self._start

    def take(self, count: int) -> _Cells:
        """The first ``count`` cells (all that are left, if fewer), removed from the queue."""
        stop = min(self._start + count, self._end)
        # views: until the next take, a push writes only past the end, below these cells, or into a new buffer
        part = _Cells(self._lo[self._start:stop], self._hi[self._start:stop], self._plain[self._start:stop])
        self._taken, self._start = self._start, stop
        return part

    def push(self, cells: _Cells) -> None:
        """Append ``cells`` at the back."""
        count = len(cells)
        live = self._end - self._start
        if self._end + count > len(self._lo) and live + count <= self._taken:
            # to the front, below the cells taken last: neither the move nor this push touches them
            for buffer in (self._lo, self._hi, self._plain):
                buffer[:live] = buffer[self._start:self._end]
            self._start, self._end, self._taken = 0, live, 0
        if self._end + count > len(self._lo):
            size = max(2 * (live + count), 1024)
            lo, hi, plain = (np.empty((size, self._lo.shape[1])), np.empty((size, self._hi.shape[1])),
                             np.empty(size))
            lo[:live], hi[:live], plain[:live] = (self._lo[self._start:self._end], self._hi[self._start:self._end],
                                                  self._plain[self._start:self._end])
            self._lo, self._hi, self._plain, self._start, self._end, self._taken = lo, hi, plain, 0, live, 0
        self._lo[self._end:self._end + count] = cells.lo
        self._hi[self._end:self._end + count] = cells.hi
        self._plain[self._end:self._end + count] = cells.plain
        self._end += count

    def lowest_plain(self) -> float:
        """The smallest plain bound of the cells left."""
        return float(self._plain[self._start:self._end].min())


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


_SCREEN_STEPS = 4  # power iterations of _norm_below's screen
_SCREEN_GUARD = 1e-6  # relative: the screen decides only this far from the limit


def _norm_below(F: np.ndarray, limit: float) -> np.ndarray:
    """``_norm(F) < limit`` for nonnegative F (finite), with LAPACK's eigvalsh only on the
    matrices a cheap screen leaves undecided.

    For Fs = max(F, F^T), nonnegative and symmetric, and any positive x (here x after a few
    power iterations from ones), the Collatz-Wielandt ratio max_i (Fs x)_i / x_i is an upper
    bound and the Rayleigh quotient x^T Fs x / x^T x a lower bound of the Perron root
    lambda = lambda_max(Fs) (true of the exact values; computed ones, sums of nonnegative terms,
    are within (n + 2) u of them). eigvalsh's lambda^ is within p(n) u lambda of lambda (LAPACK's
    backward error bound, ||Fs||_2 = lambda here). So an upper bound below
    limit (1 - _SCREEN_GUARD) gives lambda^ (1 + 1e-12) + 1e-300 < limit, and a lower bound above
    limit (1 + _SCREEN_GUARD) gives the opposite, with a margin of 1e-6 against errors of about
    1e-15: the answer is ``_norm(F) < limit`` exactly, and a True is proved by the upper bound
    itself. The rest go to ``_norm``."""
    Fs = np.maximum(F, F.transpose(0, 2, 1))
    x = np.ones(Fs.shape[:2])
    for _ in range(_SCREEN_STEPS):  # (a NaN from an overflow leaves the matrix undecided)
        y = np.einsum("bij,bj->bi", Fs, x)
        top = y.max(axis=1, keepdims=True)
        x = y / np.where(top > 0, top, 1.0) + 1e-6  # positive: the bounds hold for any positive x
    y = np.einsum("bij,bj->bi", Fs, x)
    upper = (y / x).max(axis=1)
    lower = (x * y).sum(axis=1) / (x * x).sum(axis=1)
    below = upper < limit * (1 - _SCREEN_GUARD)
    open_ = ~below & ~(lower > limit * (1 + _SCREEN_GUARD))
    if open_.any():
        below[open_] = _norm(F[open_]) < limit
    return below


def _test_cells(fn: SymmetricMatrixFunction, part: _Cells, mu: float, split_dims: np.ndarray):
    """For each cell: (proved lambda_min > mu on it, the centre's lambda_min, a plain guaranteed
    lower bound of lambda_min over it, the dimension to split); the last two only for the cells
    not proved (the others retire: -inf or their inherited bound, and 0). By the compiled cell
    test (``design.cell_test_compiled``), else by the numpy reference ``_test_cells_numpy``."""
    lo, hi = part.lo, part.hi
    centre, half = 0.5 * (lo + hi), 0.5 * (hi - lo)
    with np.errstate(all="ignore"):
        Sc = fn.matrices(centre)
        enc = affine_enclose_compiled(fn.value, lo, hi)
    compiled = cell_test_compiled(Sc, enc, mu, split_dims, half, part.plain)
    if compiled is None:
        return _test_cells_numpy(fn, part, mu, split_dims, Sc, enc)
    return compiled.proved, compiled.lam, compiled.plain, compiled.split


def _test_cells_numpy(fn: SymmetricMatrixFunction, part: _Cells, mu: float, split_dims: np.ndarray,
                      Sc: np.ndarray | None = None, enc=None):
    """``_test_cells`` in numpy, the reference (and the path without a C compiler); ``Sc`` and
    ``enc`` (S at the centres, the affine enclosure) are computed when not given."""
    lo, hi = part.lo, part.hi
    count, n = len(lo), fn.n
    centre, half = 0.5 * (lo + hi), 0.5 * (hi - lo)
    with np.errstate(all="ignore"):
        Sc = fn.matrices(centre) if Sc is None else Sc
        enc = affine_enclose_compiled(fn.value, lo, hi) if enc is None else enc
        S0 = enc.centre.reshape(count, n, n) - Sc
        G = enc.coefficients.reshape(count, -1, n, n)
        R = enc.radius.reshape(count, n, n)
        finite = np.isfinite(Sc).all(axis=(1, 2))
        lam = np.where(finite, np.linalg.eigvalsh(np.where(finite[:, None, None], Sc, 0.0))[:, 0], -np.inf)
        wide = np.abs(S0) + np.abs(G).sum(axis=1) + R  # |S(x) - S(c)| <= wide on the cell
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
        proved = ok & (lam > mu)
        proved[proved] = _norm_below(F[proved], 1.0 - 1e-9)  # the others fail whatever the norm
        # the plain bound serves only cells kept (a proved cell retires): computed for those alone,
        # each matrix's eigvalsh the same whatever else is in the batch
        plain = np.full(count, -np.inf)
        keep = ~proved & np.isfinite(wide).all(axis=(1, 2))
        plain[keep] = lam[keep] - _norm(wide[keep])
        # split where the linear terms weigh most; the remainder is shared out by width. Only a
        # cell not proved is split: the others get dimension 0 (each row's sums are its own)
        split = ~proved
        s = scale[split]
        terms = PG[split] * s[:, None, :, None]
        terms *= s[:, None, None, :]
        terms *= terms  # ** 2, as numpy's power of 2 computes it
        weight = np.sqrt(terms.sum(axis=(2, 3)))
        rest = np.sqrt(((PR[split] * s[:, :, None] * s[:, None, :]) ** 2).sum(axis=(1, 2)))
    share = np.where(split_dims, half[split], 0.0)
    share = share / np.maximum(share.sum(axis=1, keepdims=True), 1e-300)
    score = np.where(np.isfinite(weight), weight, 0.0) + np.where(np.isfinite(rest), rest, 1e300)[:, None] * share
    score = np.where(split_dims & (half[split] > 0), score, -1.0)
    dims = np.zeros(count, dtype=np.intp)
    dims[split] = score.argmax(axis=1)
    return proved, lam, np.maximum(plain, part.plain), dims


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
                       samples: int = 2048, seed: int = 0, search: bool = True) -> RefinedBound:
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
    search : bool
        Improve the sampled extreme by ``best_found``'s multi-start local search at the end (the
        bound is the same either way; a caller that uses the bound alone can skip it).

    Returns
    -------
    RefinedBound
        The guaranteed bound, the sampled extreme, the cells evaluated, whether it converged and
        ``max_cells``; a bound of -inf (min) or inf (max) when S overflows at a sample.
    """
    sign = 1.0 if which == "min" else -1.0
    target = fn if which == "min" else _Negated(fn)
    prepare_kernel()  # load (or build) the compiled kernels before the first cells
    prepare_cell_test()
    cells, sampled = _start(target, boxes, initial, samples, seed)
    queue = _Queue(cells)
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
        part = queue.take(batch)
        proved, lam, plain, split = _test_cells(target, part, mu, target.depends)
        total += len(part)
        if np.any(~(lam > mu)):  # a sample below mu: the minimum is lower than thought
            sampled = min(sampled, float(np.nanmin(np.where(np.isnan(lam), np.inf, lam))))
            mu = min(mu, sampled - slack * abs(sampled))
        keep = ~proved
        lo, hi = _halve(part.lo[keep], part.hi[keep], split[keep])
        queue.push(_Cells(lo, hi, np.tile(plain[keep], 2)))
    converged = len(queue) == 0 and slack == tolerance
    bound = min(mu, queue.lowest_plain()) if len(queue) else mu
    sampled = sign * best_found(fn, boxes, which, seed=seed, known=sign * sampled) if search else sampled
    return RefinedBound(sign * bound, sign * sampled, total, converged, max_cells)


LOCAL_STARTS = 8
"""Starts of ``best_found``'s local searches: the best of its sampled points."""
LOCAL_SAMPLES = 2048
"""Seeded random points of the boxes ``best_found`` picks its starts from."""
LOCAL_ITERATIONS = 120
"""Function evaluations of each local search (TNC), a fixed count: the same result on every machine."""


def _value_and_jacobian(fn: SymmetricMatrixFunction) -> ca.Function:
    """x -> (vec S(x), d vec S / dx), built once per function."""
    cached = fn.__dict__.get("_value_and_jacobian")
    if cached is None:
        x = ca.SX.sym("x", fn.dims)
        S = fn.value(x)
        cached = fn.__dict__["_value_and_jacobian"] = ca.Function("SJ", [x], [S, ca.jacobian(S, x)])
    return cached


def _local_search(fn: SymmetricMatrixFunction, SJ: ca.Function, sign: float, start: np.ndarray, lower: np.ndarray,
                  upper: np.ndarray, iterations: int) -> float:
    """The smallest value of lambda_min(sign * S) (lambda_min of S for sign 1, -lambda_max for -1)
    reached by a bounded local search (TNC) from ``start`` within the box, its gradient
    v^T (dS/dx_i) v from the extreme eigenvector v (exact where that eigenvalue is simple)."""
    n, seen = fn.n, [math.inf]

    def objective(x):
        S, J = SJ(x)
        S = sign * np.array(S).reshape(n, n)
        if not np.all(np.isfinite(S)):
            return math.inf, np.zeros(len(x))
        values, vectors = np.linalg.eigh(0.5 * (S + S.T))
        v = vectors[:, 0]
        grad = sign * (np.outer(v, v).reshape(-1, order="F") @ np.array(J))
        seen[0] = min(seen[0], float(values[0]))
        return float(values[0]), np.where(np.isfinite(grad), grad, 0.0)

    with np.errstate(all="ignore"):
        # TNC (bounded truncated Newton) rather than L-BFGS-B: the same results here, without the
        # BLAS threads L-BFGS-B wakes on every step (ten times its CPU time on a busy machine)
        minimize(objective, start, jac=True, method="TNC", bounds=list(zip(lower, upper)),
                 options={"maxfun": iterations, "ftol": 1e-15, "gtol": 1e-12})
    return seen[0]


def best_found(fn: SymmetricMatrixFunction, boxes: list[tuple[np.ndarray, np.ndarray]], which: str = "min",
               starts: int = LOCAL_STARTS, samples: int = LOCAL_SAMPLES, seed: int = 0,
               iterations: int = LOCAL_ITERATIONS, known: float | None = None) -> float:
    """The smallest (or largest) eigenvalue of S found over the union of ``boxes`` by a
    multi-start local search: ``samples`` seeded random points and the boxes' centres, then a
    bounded truncated Newton search (scipy's TNC) within its box from each of the ``starts``
    best of them, for at most ``iterations`` evaluations of S and its derivative (by CasADi;
    the eigenvalue's gradient v^T (dS/dx_i) v from its eigenvector v). Deterministic: the same
    on every machine. The true extreme lies between it and a guaranteed bound
    (``extreme_eigenvalue``).

    Parameters
    ----------
    fn : SymmetricMatrixFunction
        x -> S(x).
    boxes : list of (numpy.ndarray, numpy.ndarray)
        (lower, upper) corners of the boxes of x whose union is searched.
    which : str
        ``"min"`` for the smallest eigenvalue, anything else for the largest.
    starts : int
        Local searches, from the best sampled points.
    samples : int
        Seeded random points sampled first.
    seed : int
        Seed of those points.
    iterations : int
        Evaluations of S (and its derivative) in each local search.
    known : float, optional
        A value already found (e.g. the extreme at the cells' centres of a branch and bound): the
        result is never worse.

    Returns
    -------
    float
        The extreme found (nan when S overflows at every point and nothing is ``known``).
    """
    sign = 1.0 if which == "min" else -1.0
    rng = np.random.default_rng([seed, 1])
    lowers, uppers, points, owner = [], [], [], []
    for k, (lower, upper) in enumerate(boxes):
        lower, upper = np.asarray(lower, float), np.asarray(upper, float)
        count = max(samples // len(boxes), 1)
        points += [0.5 * (lower + upper)[None, :], lower + rng.uniform(size=(count, len(lower))) * (upper - lower)]
        owner += [k] * (count + 1)
        lowers.append(lower)
        uppers.append(upper)
    points, owner = np.vstack(points), np.asarray(owner)
    with np.errstate(all="ignore"):
        S = sign * fn.matrices(points)
    finite = np.isfinite(S).all(axis=(1, 2))
    values = np.full(len(points), math.inf)
    values[finite] = np.linalg.eigvalsh(S[finite])[:, 0]
    found = [sign * known] if known is not None and math.isfinite(known) else []
    order = [int(i) for i in np.argsort(values, kind="stable")[:starts] if math.isfinite(values[i])]
    found += [float(values[i]) for i in order[:1]]
    SJ = _value_and_jacobian(fn)
    for i in order:
        k = owner[i]
        found.append(_local_search(fn, SJ, sign, points[i], lowers[k], uppers[k], iterations))
    return sign * min(found) if found else math.nan


__all__ = ["LOCAL_ITERATIONS", "LOCAL_SAMPLES", "LOCAL_STARTS", "RefinedBound", "SymmetricMatrixFunction", "best_found",
           "extreme_eigenvalue"]
