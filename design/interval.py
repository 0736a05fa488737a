"""Interval evaluation of CasADi SX functions, vectorised over many boxes at once.

Walking the function's instruction list with interval arithmetic gives, for every box of
inputs, an enclosure of every output: a guaranteed bound (up to floating-point rounding, which
``widen`` covers with a relative and absolute margin), not a sampled value. Splitting the
input box into cells tightens the enclosure; the bounds modules use this for gains over the
operating region, the inertia matrix over q and the reference trajectory over time.
"""
from __future__ import annotations

import itertools
import math

import casadi as ca
import numpy as np

TWO_PI = 2.0 * math.pi


def _mul(a_lo, a_hi, b_lo, b_hi):
    products = np.stack([a_lo * b_lo, a_lo * b_hi, a_hi * b_lo, a_hi * b_hi])
    products = np.nan_to_num(products, nan=0.0)  # 0 * inf: the zero factor wins
    return products.min(axis=0), products.max(axis=0)


def _inv(lo, hi):
    straddles = (lo <= 0) & (hi >= 0)
    with np.errstate(divide="ignore"):
        new_lo, new_hi = 1.0 / hi, 1.0 / lo
    return np.where(straddles, -np.inf, new_lo), np.where(straddles, np.inf, new_hi)


def _sin(lo, hi):
    s_lo, s_hi = np.sin(lo), np.sin(hi)
    out_lo, out_hi = np.minimum(s_lo, s_hi), np.maximum(s_lo, s_hi)
    peak = math.pi / 2 + TWO_PI * np.ceil((lo - math.pi / 2) / TWO_PI)
    trough = -math.pi / 2 + TWO_PI * np.ceil((lo + math.pi / 2) / TWO_PI)
    wide = (hi - lo) >= TWO_PI
    out_hi = np.where((peak <= hi) | wide, 1.0, out_hi)
    out_lo = np.where((trough <= hi) | wide, -1.0, out_lo)
    return out_lo, out_hi


def _abs(lo, hi):
    straddles = (lo < 0) & (hi > 0)
    a, b = np.abs(lo), np.abs(hi)
    return np.where(straddles, 0.0, np.minimum(a, b)), np.maximum(a, b)


def _sq(lo, hi):
    a_lo, a_hi = _abs(lo, hi)
    return a_lo * a_lo, a_hi * a_hi


def _monotone(fn):
    def apply(lo, hi):
        with np.errstate(invalid="ignore", divide="ignore"):
            return fn(lo), fn(hi)
    return apply


def _constpow(lo, hi, c):
    if float(c).is_integer():
        k = int(c)
        if k % 2 == 0:
            a_lo, a_hi = _abs(lo, hi)
            return a_lo**k, a_hi**k
        return lo**k, hi**k
    lo = np.maximum(lo, 0.0)  # real powers are defined for x >= 0 only
    return (lo**c, hi**c) if c >= 0 else (hi**c, lo**c)


def _compare(op, a_lo, a_hi, b_lo, b_hi):
    if op == ca.OP_LT:
        true, false = a_hi < b_lo, a_lo >= b_hi
    elif op == ca.OP_LE:
        true, false = a_hi <= b_lo, a_lo > b_hi
    elif op == ca.OP_EQ:
        true, false = (a_lo == a_hi) & (b_lo == b_hi) & (a_lo == b_lo), (a_hi < b_lo) | (b_hi < a_lo)
    else:  # OP_NE
        false, true = (a_lo == a_hi) & (b_lo == b_hi) & (a_lo == b_lo), (a_hi < b_lo) | (b_hi < a_lo)
    return np.where(false, 0.0, np.where(true, 1.0, 0.0)), np.where(true, 1.0, np.where(false, 0.0, 1.0))


_UNARY_MONOTONE = {
    ca.OP_EXP: np.exp, ca.OP_LOG: np.log, ca.OP_TANH: np.tanh, ca.OP_ATAN: np.arctan,
    ca.OP_SQRT: lambda x: np.sqrt(np.maximum(x, 0.0)), ca.OP_SINH: np.sinh, ca.OP_ASINH: np.arcsinh,
    ca.OP_ERF: lambda x: np.vectorize(math.erf)(x), ca.OP_FLOOR: np.floor, ca.OP_CEIL: np.ceil,
    ca.OP_SIGN: np.sign,
}


def evaluate(fn: ca.Function, lo: np.ndarray, hi: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Enclosures of ``fn``'s outputs over boxes [lo, hi] (shape (boxes, n_in)).

    ``fn`` must be an SX function with a single dense vector input. Returns (lo, hi) arrays of
    shape (boxes, n_out) with the outputs stacked (each output densified, column-major).
    Overflow is not an error: an operation that overflows gives an infinite end, and one whose
    result is undefined (inf - inf) the whole line [-inf, inf], so an enclosure stays an
    enclosure and a bound built on it is not finite (which no certificate accepts).

    Parameters
    ----------
    fn : casadi.Function
        An SX function of one dense vector of n_in inputs.
    lo, hi : numpy.ndarray
        The boxes' lower and upper corners, (boxes, n_in) (one box may be given as a vector).

    Returns
    -------
    tuple of numpy.ndarray
        (lo, hi) of the outputs over each box, (boxes, n_out), padded by ``widen``.

    Raises
    ------
    TypeError
        If ``fn`` is not an SX function.
    """
    if not fn.is_a("SXFunction"):
        raise TypeError("interval evaluation needs an SX function")
    with np.errstate(over="ignore", invalid="ignore", divide="ignore"):
        out_lo, out_hi = _walk(fn, lo, hi)
        out_lo, out_hi = widen(out_lo, out_hi)
    return np.where(np.isnan(out_lo), -np.inf, out_lo), np.where(np.isnan(out_hi), np.inf, out_hi)


def _walk(fn: ca.Function, lo: np.ndarray, hi: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The instruction list of ``fn`` evaluated in interval arithmetic (``evaluate`` without the
    rounding margin)."""
    lo = np.atleast_2d(np.asarray(lo, float))
    hi = np.atleast_2d(np.asarray(hi, float))
    boxes = lo.shape[0]
    offsets = np.cumsum([0] + [fn.numel_out(i) for i in range(fn.n_out())])
    out_lo = np.zeros((boxes, offsets[-1]))
    out_hi = np.zeros((boxes, offsets[-1]))
    w_lo = [None] * fn.sz_w()
    w_hi = [None] * fn.sz_w()
    for k in range(fn.n_instructions()):
        op = fn.instruction_id(k)
        i = fn.instruction_input(k)
        o = fn.instruction_output(k)
        if op == ca.OP_INPUT:
            w_lo[o[0]], w_hi[o[0]] = lo[:, i[1]], hi[:, i[1]]
            continue
        if op == ca.OP_OUTPUT:
            nz = fn.sparsity_out(o[0]).find()[o[1]]
            out_lo[:, offsets[o[0]] + nz], out_hi[:, offsets[o[0]] + nz] = w_lo[i[0]], w_hi[i[0]]
            continue
        if op == ca.OP_CONST:
            c = fn.instruction_constant(k)
            w_lo[o[0]], w_hi[o[0]] = np.full(boxes, c), np.full(boxes, c)
            continue
        a_lo, a_hi = w_lo[i[0]], w_hi[i[0]]
        if len(i) > 1:
            b_lo, b_hi = w_lo[i[1]], w_hi[i[1]]
        if op == ca.OP_ASSIGN:
            r = (a_lo, a_hi)
        elif op == ca.OP_ADD:
            r = (a_lo + b_lo, a_hi + b_hi)
        elif op == ca.OP_SUB:
            r = (a_lo - b_hi, a_hi - b_lo)
        elif op == ca.OP_MUL:
            r = _mul(a_lo, a_hi, b_lo, b_hi)
        elif op == ca.OP_DIV:
            r = _mul(a_lo, a_hi, *_inv(b_lo, b_hi))
        elif op == ca.OP_INV:
            r = _inv(a_lo, a_hi)
        elif op == ca.OP_NEG:
            r = (-a_hi, -a_lo)
        elif op == ca.OP_TWICE:
            r = (2 * a_lo, 2 * a_hi)
        elif op == ca.OP_SQ:
            r = _sq(a_lo, a_hi)
        elif op == ca.OP_FABS:
            r = _abs(a_lo, a_hi)
        elif op == ca.OP_SIN:
            r = _sin(a_lo, a_hi)
        elif op == ca.OP_COS:
            r = _sin(a_lo + math.pi / 2, a_hi + math.pi / 2)
        elif op == ca.OP_FMIN:
            r = (np.minimum(a_lo, b_lo), np.minimum(a_hi, b_hi))
        elif op == ca.OP_FMAX:
            r = (np.maximum(a_lo, b_lo), np.maximum(a_hi, b_hi))
        elif op == ca.OP_CONSTPOW:
            if not np.all(b_lo == b_hi):
                raise ValueError("power with a varying exponent")
            r = _constpow(a_lo, a_hi, float(b_lo[0]))
        elif op == ca.OP_POW:  # x^y = exp(y log x), defined for x > 0
            log_lo, log_hi = _monotone(np.log)(np.maximum(a_lo, 0.0), a_hi)
            r = _monotone(np.exp)(*_mul(log_lo, log_hi, b_lo, b_hi))
        elif op in _UNARY_MONOTONE:
            r = _monotone(_UNARY_MONOTONE[op])(a_lo, a_hi)
        elif op in (ca.OP_LT, ca.OP_LE, ca.OP_EQ, ca.OP_NE):
            r = _compare(op, a_lo, a_hi, b_lo, b_hi)
        elif op == ca.OP_NOT:
            r = (1.0 - a_hi, 1.0 - a_lo)
        elif op == ca.OP_AND:
            r = (np.minimum(a_lo, b_lo), np.minimum(a_hi, b_hi))
        elif op == ca.OP_OR:
            r = (np.maximum(a_lo, b_lo), np.maximum(a_hi, b_hi))
        elif op == ca.OP_IF_ELSE_ZERO:  # cond ? b : 0
            certain, never = a_lo > 0, a_hi <= 0
            r = (np.where(certain, b_lo, np.where(never, 0.0, np.minimum(b_lo, 0.0))),
                 np.where(certain, b_hi, np.where(never, 0.0, np.maximum(b_hi, 0.0))))
        else:
            raise ValueError(f"interval arithmetic has no rule for CasADi operation {op}")
        w_lo[o[0]], w_hi[o[0]] = r
    return out_lo, out_hi


def widen(lo: np.ndarray, hi: np.ndarray, rel: float = 1e-12, absolute: float = 1e-14):
    """Pad an enclosure outward to cover floating-point rounding of the interval operations.

    Parameters
    ----------
    lo, hi : numpy.ndarray
        The enclosure's ends.
    rel : float
        The pad relative to the larger magnitude of the two ends.
    absolute : float
        The pad added regardless of magnitude.

    Returns
    -------
    tuple of numpy.ndarray
        (lo - pad, hi + pad) with pad = rel * max(|lo|, |hi|) + absolute.
    """
    pad = rel * np.maximum(np.abs(lo), np.abs(hi)) + absolute
    return lo - pad, hi + pad


def cells(lower, upper, per_dim) -> tuple[np.ndarray, np.ndarray]:
    """Split the box [lower, upper] into a grid of equal cells.

    Parameters
    ----------
    lower, upper : array_like
        The box's corners, one number per dimension.
    per_dim : int or array_like of int
        The cells per dimension: one count for all, or one per dimension.

    Returns
    -------
    tuple of numpy.ndarray
        (lo, hi), the cells' corners, (cells, dims), the last dimension varying fastest; a box of
        no dimensions is one cell of shape (1, 0).
    """
    lower, upper = np.asarray(lower, float), np.asarray(upper, float)
    counts = np.broadcast_to(np.asarray(per_dim, int), lower.shape)
    edges = [np.linspace(a, b, c + 1) for a, b, c in zip(lower, upper, counts)]
    index = np.array(list(itertools.product(*[range(c) for c in counts])), dtype=int).reshape(-1, len(counts))
    lo = np.column_stack([edges[d][index[:, d]] for d in range(len(counts))]) if len(counts) else np.zeros((1, 0))
    hi = np.column_stack([edges[d][index[:, d] + 1] for d in range(len(counts))]) if len(counts) else np.zeros((1, 0))
    return lo, hi


def enclose(fn: ca.Function, lower, upper, per_dim) -> tuple[np.ndarray, np.ndarray]:
    """Enclosures of fn over every cell of a grid on [lower, upper].

    Parameters
    ----------
    fn : casadi.Function
        An SX function of one dense vector (``evaluate``).
    lower, upper : array_like
        The box's corners, one number per input.
    per_dim : int or array_like of int
        The cells per dimension (``cells``).

    Returns
    -------
    tuple of numpy.ndarray
        (lo, hi) of the outputs over each cell, (cells, n_out), in the order ``cells`` gives.
    """
    lo, hi = cells(lower, upper, per_dim)
    return evaluate(fn, lo, hi)


def cells_per_dim(dims: int, budget: int = 200_000, most: int = 512) -> int:
    """How many cells per dimension a grid over ``dims`` dimensions gets from a cell budget.

    Parameters
    ----------
    dims : int
        The dimensions gridded (0 counts as 1).
    budget : int
        The cells of the whole grid, about.
    most : int
        The most cells per dimension.

    Returns
    -------
    int
        budget^(1/dims), between 4 and ``most``.
    """
    return max(4, min(most, int(budget ** (1.0 / max(dims, 1)))))


def upper_abs(lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """The largest absolute value of each interval [lo, hi].

    Parameters
    ----------
    lo, hi : numpy.ndarray
        The intervals' ends.

    Returns
    -------
    numpy.ndarray
        max(|lo|, |hi|), elementwise.
    """
    return np.maximum(np.abs(lo), np.abs(hi))


# -- verified midpoint-radius linear algebra ----------------------------------------------------
# An interval matrix is a pair (mid, rad) with rad >= 0: every A with |A - mid| <= rad. numpy's
# products round to nearest in an unknown summation order (BLAS), and every such product obeys
# |fl(A B) - A B| <= gamma_k |A| |B| + k eta (k the inner dimension, gamma_k = k u / (1 - k u),
# eta the smallest subnormal: Higham, Accuracy and Stability, 3.5); the radii are computed in
# floating point too, so each is multiplied by (1 + ROUNDING_SLACK) once and padded by ETA.

UNIT = 2.0**-53
ETA = 2.0**-1074
ROUNDING_SLACK = 64 * UNIT
"""The relative pad that covers the rounding of a radius computed from a few dozen floating-point
operations (each rounds by at most 1 + u)."""


def gamma(k: int) -> float:
    """gamma_k = k u / (1 - k u), the bound of the relative error of a sum of k products.

    Parameters
    ----------
    k : int
        The number of rounded operations (the inner dimension of a product, plus one).

    Returns
    -------
    float
        gamma_k, rounded up a little.
    """
    return k * UNIT / (1 - k * UNIT) * (1 + 4 * UNIT)


def round_up(x: np.ndarray) -> np.ndarray:
    """A non-negative bound computed in floating point, made an upper bound of the exact value.

    Parameters
    ----------
    x : numpy.ndarray
        A non-negative quantity computed with at most a few dozen roundings.

    Returns
    -------
    numpy.ndarray
        x (1 + ROUNDING_SLACK) + ETA.
    """
    return np.asarray(x) * (1 + ROUNDING_SLACK) + ETA


def mid_rad(lo: np.ndarray, hi: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The midpoint-radius form of the intervals [lo, hi]: every point of [lo, hi] lies in
    [mid - rad, mid + rad].

    Parameters
    ----------
    lo, hi : numpy.ndarray
        The intervals' ends (lo <= hi).

    Returns
    -------
    tuple of numpy.ndarray
        (mid, rad), rad >= 0 and rounded up.
    """
    mid = 0.5 * lo + 0.5 * hi
    return mid, round_up(np.maximum(hi - mid, mid - lo))


def mr_matmul(a_mid: np.ndarray, a_rad: np.ndarray | None, b_mid: np.ndarray, b_rad: np.ndarray | None
              ) -> tuple[np.ndarray, np.ndarray]:
    """A verified product of midpoint-radius interval matrices (batched as numpy's matmul):
    every A B with |A - a_mid| <= a_rad, |B - b_mid| <= b_rad lies in mid +- rad.

    Parameters
    ----------
    a_mid, a_rad : numpy.ndarray
        The first factor, (..., n, k); a_rad None for a point matrix.
    b_mid, b_rad : numpy.ndarray
        The second factor, (..., k, m) (or (..., k) for a vector); b_rad None for a point.

    Returns
    -------
    tuple of numpy.ndarray
        (mid, rad): mid = fl(a_mid b_mid), rad >= |A B - mid| for every A, B of the factors.
    """
    k = a_mid.shape[-1]
    mid = a_mid @ b_mid
    abs_a, abs_b = np.abs(a_mid), np.abs(b_mid)
    rad = gamma(k + 2) * (abs_a @ abs_b) + (k + 1) * ETA
    if b_rad is not None:
        rad = rad + abs_a @ b_rad
    if a_rad is not None:
        rad = rad + a_rad @ (abs_b if b_rad is None else abs_b + b_rad)
    return mid, round_up(rad)


def verified_inverse(a: np.ndarray) -> tuple[np.ndarray, np.ndarray] | None:
    """An enclosure of the inverses of point matrices (batched): X = fl(inv(a)) and a radius
    with |inv(a) - X| <= rad, from the residual R = I - X a (Rump): where ||R||_inf < 1,
    E = inv(a) - X = R X + R E gives ||E||_inf <= ||R X||_inf / (1 - ||R||_inf) and entrywise
    |E_ij| <= |R X|_ij + (row sum of |R|)_i ||E||_inf.

    Parameters
    ----------
    a : numpy.ndarray
        (..., n, n) point matrices.

    Returns
    -------
    tuple of numpy.ndarray or None
        (X, rad), or None when some matrix is too ill-conditioned for the residual to prove it
        invertible (||R||_inf >= 1/2) or the inverse is not finite.
    """
    n = a.shape[-1]
    try:
        with np.errstate(all="ignore"):
            x = np.linalg.inv(a)
    except np.linalg.LinAlgError:  # exactly singular in floating point
        return None
    if not np.all(np.isfinite(x)):
        return None
    xa_mid, xa_rad = mr_matmul(x, None, a, None)
    eye = np.broadcast_to(np.eye(n), xa_mid.shape)
    r_mid = eye - xa_mid
    r_abs = round_up(np.abs(r_mid) + xa_rad)  # |R| <= this, entrywise
    row = round_up(r_abs.sum(axis=-1))  # (..., n)
    norm = row.max(axis=-1)
    if not np.all(norm < 0.5):
        return None
    rx = round_up(r_abs @ np.abs(x) + gamma(n + 2) * (r_abs @ np.abs(x)) + (n + 1) * ETA)
    rx_norm = round_up(rx.sum(axis=-1).max(axis=-1))
    e_norm = round_up(rx_norm / (1 - norm) * (1 + 4 * UNIT))
    rad = round_up(rx + row[..., :, None] * e_norm[..., None, None])
    return x, rad


__all__ = ["ETA", "ROUNDING_SLACK", "TWO_PI", "UNIT", "cells", "cells_per_dim", "enclose", "evaluate", "gamma",
           "mid_rad", "mr_matmul", "round_up", "upper_abs", "verified_inverse", "widen"]
