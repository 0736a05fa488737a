"""What Theorem 1 and the SDP certificate share: guaranteed enclosures of the gains, the potential, k_star.

Both certificates read the family's gains K_p(q~), K_d(q~, q~') only through this module:

- ``gain_hulls``: guaranteed hulls of [vec K_p; vec K_d; vec(K_d - K_d^T)] over a box of errors,
  for one parameter vector or a whole population, each output gridded over only the errors it
  depends on (``gain_groups``);
- the structure (15) test: each k_pii a function of q~_i alone (``kp_separable``), the
  off-diagonal part of K_p constant and symmetric on the box (``kp_structure``), within
  ``STRUCTURE_TOLERANCE`` and ``SYMMETRY_TOLERANCE``; K_d structurally diagonal
  (``diagonal_damping``) or norm-bounded by its coupling row sums (``kd_coupling_row_sums``);
- the potential U(q~) = int_0^q~ z^T K_p(z) dz at the initial error (``potentials_population``),
  a guaranteed upper bound;
- ``k_star`` and the confinement radius of Theorem 1's set (``confinement_radius``).
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache

import casadi as ca
import numpy as np

from .bound_types import ModelBounds
from .families import CASADI_OPS, GainFamily
from .interval import cells, cells_per_dim, evaluate, widen

STRUCTURE_TOLERANCE = 1e-9
"""Relative: an off-diagonal K_p entry whose hull is at most this wide (times 1 + |entry|) is constant,
and K_d entries (its asymmetry, its couplings) at most this large are zero."""
SYMMETRY_TOLERANCE = 1e-12
"""The largest |c_ij - c_ji| of K_p's constant couplings that still counts as symmetric."""


@lru_cache(maxsize=64)
def gain_enclosure_function(family: GainFamily) -> ca.Function:
    """The family's gains as one CasADi function, for interval evaluation.

    Parameters
    ----------
    family : GainFamily
        The family.

    Returns
    -------
    casadi.Function
        [e; ed; theta] -> [vec K_p; vec K_d; vec(K_d - K_d^T)] (column-major vec).
    """
    n = family.n_joints
    e, ed, th = ca.SX.sym("e", n), ca.SX.sym("ed", n), ca.SX.sym("theta", family.n_params)
    Kp, Kd = family.gains(e, ed, family.split(th), CASADI_OPS)
    Kp, Kd = ca.densify(ca.SX(Kp)), ca.densify(ca.SX(Kd))
    x = ca.vertcat(e, ed, th)
    out = ca.vertcat(ca.vec(Kp), ca.vec(Kd), ca.vec(Kd - Kd.T))
    return ca.Function("gains", [x], [out])


@dataclass(frozen=True)
class GainGroup:
    """Outputs of ``gain_enclosure_function`` that depend on the same errors, with a function of them alone."""

    dims: tuple[int, ...]  # the dimensions of (e, ed) they depend on
    function: ca.Function  # [e; ed; theta] -> those outputs
    index: np.ndarray  # their indices among the outputs


@lru_cache(maxsize=64)
def gain_groups(family: GainFamily) -> tuple[GainGroup, ...]:
    """The outputs of ``gain_enclosure_function`` grouped by the errors they depend on.

    A diagonal family's k_pii depends on e_i only and k_dii on (e_i, ed_i), so each is gridded
    over one or two dimensions instead of all 2n (4^12 cells for a 6-joint arm).

    Parameters
    ----------
    family : GainFamily
        The family.

    Returns
    -------
    tuple of GainGroup
        One group per set of errors (CasADi's sparsity: exact).
    """
    fn = gain_enclosure_function(family)
    n = family.n_joints
    x = ca.SX.sym("x", fn.size1_in(0))
    out = fn(x)
    pattern = ca.jacobian(out, x[:2 * n]).sparsity()
    rows, cols = pattern.get_triplet()
    uses: dict[int, set[int]] = {}
    for r, c in zip(rows, cols):
        uses.setdefault(r, set()).add(c)
    groups: dict[tuple[int, ...], list[int]] = {}
    for index in range(out.shape[0]):
        groups.setdefault(tuple(sorted(uses.get(index, ()))), []).append(index)
    return tuple(GainGroup(dims, ca.Function("g", [x], [out[idx]]), np.array(idx)) for dims, idx in groups.items())


@lru_cache(maxsize=64)
def kp_separable(family: GainFamily) -> bool:
    """Whether every k_pii is a function of q~_i alone, as (14)-(15) have it: then K_p(q~) q~ is
    a gradient (the potential of Theorem 1's V and of the SDP's exists). A k_p11 that depends on
    q~_2 or on a velocity error is not structure (15), whatever its bounds.

    Parameters
    ----------
    family : GainFamily
        The family.

    Returns
    -------
    bool
        True when each k_pii depends on q~_i at most (CasADi's sparsity: exact).
    """
    n = family.n_joints
    for group in gain_groups(family):
        for out in group.index:
            if out < n * n and out % (n + 1) == 0 and not set(group.dims) <= {out // (n + 1)}:
                return False
    return True


@lru_cache(maxsize=64)
def diagonal_damping(family: GainFamily) -> bool:
    """Whether K_d's off-diagonal entries are structurally zero.

    Parameters
    ----------
    family : GainFamily
        The family.

    Returns
    -------
    bool
        True when every off-diagonal entry of K_d is the symbolic zero (CasADi sparsity: exact).
    """
    n = family.n_joints
    e, ed, th = ca.SX.sym("e", n), ca.SX.sym("ed", n), ca.SX.sym("theta", family.n_params)
    _, Kd = family.gains(e, ed, family.split(th), CASADI_OPS)
    Kd = ca.SX(Kd)
    return all(Kd[i, j].is_zero() for i in range(n) for j in range(n) if i != j)


def gain_hulls(family: GainFamily, thetas, half_widths, budget: int = 256) -> tuple[np.ndarray, np.ndarray]:
    """Guaranteed hulls of the gains over the box |(q~, q~')| <= half_widths, for many parameter vectors.

    Each group of outputs (``gain_groups``) is gridded over the errors it depends on, with
    about ``budget`` cells per candidate; every hull is guaranteed whatever the budget, more
    cells only make it tighter.

    Parameters
    ----------
    family : GainFamily
        The family.
    thetas : array_like
        Parameter vectors, one per row (or one vector).
    half_widths : array_like
        The box: the n position half-widths, then the n velocity half-widths.
    budget : int
        Cells per group and candidate, about.

    Returns
    -------
    tuple of numpy.ndarray
        (lo, hi), each candidates x outputs of ``gain_enclosure_function``.
    """
    n = family.n_joints
    thetas = np.atleast_2d(np.asarray(thetas, float))
    P = thetas.shape[0]
    box = np.asarray(half_widths, float)
    size = gain_enclosure_function(family).numel_out(0)
    hull_lo, hull_hi = np.full((P, size), np.inf), np.full((P, size), -np.inf)
    for group in gain_groups(family):
        per = cells_per_dim(len(group.dims), budget, most=256) if group.dims else 1
        counts = [per if d in group.dims else 1 for d in range(2 * n)]
        cell_lo, cell_hi = cells(-box, box, counts)
        count = cell_lo.shape[0]
        lo = np.hstack([np.tile(cell_lo, (P, 1)), np.repeat(thetas, count, axis=0)])
        hi = np.hstack([np.tile(cell_hi, (P, 1)), np.repeat(thetas, count, axis=0)])
        out_lo, out_hi = evaluate(group.function, lo, hi)
        hull_lo[:, group.index] = out_lo.reshape(P, count, -1).min(axis=1)
        hull_hi[:, group.index] = out_hi.reshape(P, count, -1).max(axis=1)
    return hull_lo, hull_hi


@dataclass(frozen=True)
class GainMatrices:
    """Gain hulls as matrices (candidates x n x n, K[i, j] the entry of row i and column j)."""

    kp_lo: np.ndarray
    kp_hi: np.ndarray
    kd_lo: np.ndarray
    kd_hi: np.ndarray
    kd_asymmetry: np.ndarray  # per candidate: the largest |(K_d - K_d^T)_ij| on the box

    @classmethod
    def of(cls, lo: np.ndarray, hi: np.ndarray, n: int) -> "GainMatrices":
        """The matrices of ``gain_hulls``' outputs.

        Parameters
        ----------
        lo, hi : numpy.ndarray
            Hulls, candidates x outputs.
        n : int
            The number of joints.

        Returns
        -------
        GainMatrices
            The hulls of K_p and K_d, and K_d's asymmetry.
        """
        nn = n * n

        def matrix(block):  # column-major vec back to matrices
            return np.swapaxes(block.reshape(block.shape[0], n, n), 1, 2)

        asym = np.maximum(np.abs(lo[:, 2 * nn:]), np.abs(hi[:, 2 * nn:])).max(axis=1, initial=0.0)
        return cls(matrix(lo[:, :nn]), matrix(hi[:, :nn]), matrix(lo[:, nn:2 * nn]), matrix(hi[:, nn:2 * nn]), asym)


@dataclass(frozen=True)
class KpStructure:
    """The off-diagonal part of K_p on a box: its constant value, and whether structure (15) holds."""

    couplings: np.ndarray  # candidates x n x n: the midpoints of the off-diagonal hulls, 0 on the diagonal
    constant: np.ndarray  # per candidate: every off-diagonal hull is at most STRUCTURE_TOLERANCE wide
    symmetric: np.ndarray  # per candidate: the couplings are symmetric within SYMMETRY_TOLERANCE

    @property
    def holds(self) -> np.ndarray:
        """Per candidate: constant and symmetric couplings."""
        return self.constant & self.symmetric


def kp_structure(kp_lo: np.ndarray, kp_hi: np.ndarray) -> KpStructure:
    """Whether K_p's off-diagonal entries are constant and symmetric on the box (structure (15)).

    Parameters
    ----------
    kp_lo, kp_hi : numpy.ndarray
        The hulls of K_p, candidates x n x n.

    Returns
    -------
    KpStructure
        The couplings and the two tests, per candidate. Non-finite hulls fail both tests.
    """
    n = kp_lo.shape[-1]
    off = ~np.eye(n, dtype=bool)
    with np.errstate(invalid="ignore", over="ignore"):  # infinite gains stay non-finite, checked later
        couplings = np.where(off, 0.5 * (kp_hi + kp_lo), 0.0)
        spread = np.where(off, kp_hi - kp_lo, 0.0)
        constant = np.all(spread <= STRUCTURE_TOLERANCE * (1 + np.abs(couplings)), axis=(-2, -1))
        symmetric = np.all(np.abs(couplings - np.swapaxes(couplings, -2, -1)) <= SYMMETRY_TOLERANCE, axis=(-2, -1))
    return KpStructure(couplings, constant, symmetric)


def kd_coupling_row_sums(kd_lo: np.ndarray, kd_hi: np.ndarray) -> np.ndarray:
    """The row sums of |off-diagonal K_d| on the box: K_d = D + O with ||O|| <= the largest one,
    and Gershgorin's bound k_d1 >= min_i (k_dii - row sum i).

    Parameters
    ----------
    kd_lo, kd_hi : numpy.ndarray
        The hulls of K_d, ... x n x n.

    Returns
    -------
    numpy.ndarray
        ... x n: sum over j != i of max |k_dij|.
    """
    n = kd_lo.shape[-1]
    off = ~np.eye(n, dtype=bool)
    return np.where(off, np.maximum(np.abs(kd_lo), np.abs(kd_hi)), 0.0).sum(axis=-1)


def potentials_population(family: GainFamily, thetas: np.ndarray, e0: np.ndarray, cells_per_joint: int = 128
                          ) -> np.ndarray:
    """Guaranteed upper bounds of int_0^e0 z^T K_p(z) dz for many parameter vectors at once.

    Each joint's integral int_0^e0_i s k_pii(s) ds is bounded by an upper Riemann sum over
    cells of [0, e0_i]: sup_cell k_pii (interval arithmetic on the family's own gains) times
    int_cell |s| ds; the constant couplings add 1/2 e0^T K_off e0 exactly.

    Parameters
    ----------
    family : GainFamily
        The family (of structure (15): each k_pii a function of q~_i).
    thetas : numpy.ndarray
        Parameter vectors, one per row.
    e0 : numpy.ndarray
        The initial position error q~(0).
    cells_per_joint : int
        Cells of each joint's Riemann sum.

    Returns
    -------
    numpy.ndarray
        One bound of U(e0) per parameter vector.
    """
    thetas = np.atleast_2d(np.asarray(thetas, float))
    n, P = family.n_joints, thetas.shape[0]
    fn = gain_enclosure_function(family)
    total = np.zeros(P)
    edges = np.linspace(0.0, 1.0, cells_per_joint + 1)
    for i in range(n):
        if e0[i] == 0:
            continue
        a, b = np.minimum(edges[:-1] * e0[i], edges[1:] * e0[i]), np.maximum(edges[:-1] * e0[i], edges[1:] * e0[i])
        weight = 0.5 * np.abs(b**2 - a**2)  # int over the cell of |s| ds (a cell never straddles 0)
        lo = np.zeros((cells_per_joint, 2 * n))
        hi = np.zeros((cells_per_joint, 2 * n))
        lo[:, i], hi[:, i] = a, b
        boxes_lo = np.hstack([np.tile(lo, (P, 1)), np.repeat(thetas, cells_per_joint, axis=0)])
        boxes_hi = np.hstack([np.tile(hi, (P, 1)), np.repeat(thetas, cells_per_joint, axis=0)])
        _, out_hi = evaluate(fn, boxes_lo, boxes_hi)
        k_hi = out_hi[:, i + n * i].reshape(P, cells_per_joint)
        total += (k_hi * weight[None, :]).sum(axis=1)
    zeros = np.zeros(n)
    for index, theta in enumerate(thetas):
        Kp0 = family.gain_matrices(zeros, zeros, theta)[0]
        off = np.asarray(Kp0, float) - np.diag(np.diag(Kp0))
        total[index] += 0.5 * float(e0 @ off @ e0)
    return total


@dataclass(frozen=True)
class PotentialBound:
    """Guaranteed upper bounds of the potential's diagonal part sum_i int_0^e_i s k_pii(s) ds over
    boxes of errors, from tables of cumulative upper Riemann sums (``potential_bound``): entry k of
    ``positive[i]`` bounds U_i on [0, k step], of ``negative[i]`` on [-k step, 0]. The constant
    couplings' 1/2 e^T K_off e are not included (``couplings``: exact, for the caller to add)."""

    step: float
    positive: np.ndarray  # (n, cells + 1)
    negative: np.ndarray  # (n, cells + 1)
    couplings: np.ndarray  # (n, n): K_p's constant off-diagonal part

    def upper(self, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
        """Upper bounds of the diagonal part of U over boxes of errors.

        Parameters
        ----------
        lo, hi : numpy.ndarray
            The boxes of q~, (boxes, n).

        Returns
        -------
        numpy.ndarray
            One bound per box (inf where a box reaches past the tables).
        """
        cells = self.positive.shape[1] - 1
        total = np.zeros(lo.shape[0])
        for i in range(lo.shape[1]):
            reach = []
            sides = ((self.positive[i], np.maximum(hi[:, i], 0.0)), (self.negative[i], np.maximum(-lo[:, i], 0.0)))
            for table, end in sides:
                k = np.ceil(end / self.step * (1 + 4 * np.finfo(float).eps))
                inside = k <= cells
                reach.append(np.where(inside, table[np.minimum(k, cells).astype(int)], np.inf))
            total = total + np.maximum(*reach)
        return total * (1 + 4 * lo.shape[1] * np.finfo(float).eps)


def potential_bound(family: GainFamily, theta, reach, cells: int = 16_384) -> PotentialBound:
    """The tables of ``PotentialBound`` for one parameter vector, up to |q~_i| <= reach_i.

    Each cell's share of int s k_pii(s) ds is at most sup_cell k_pii (interval arithmetic on the
    family's own gains, widened for rounding) times int_cell |s| ds; a point inside a cell adds
    at most the positive part of that; the running maximum makes each entry a bound over the
    whole interval [0, k step], and the floating-point sums are padded by gamma_cells.

    Parameters
    ----------
    family : GainFamily
        The family (of structure (15): each k_pii a function of q~_i alone).
    theta : array_like
        The parameter vector.
    reach : array_like
        The largest |q~_i| the tables cover (rad), per joint.
    cells : int
        Cells per joint and side.

    Returns
    -------
    PotentialBound
        The tables (one common step: max reach / cells).
    """
    theta = np.asarray(theta, float)
    n = family.n_joints
    step = float(np.max(reach)) / cells
    if not (math.isfinite(step) and step > 0):
        raise ValueError(f"the potential's tables need a finite positive reach, not {list(reach)}")
    fn = gain_enclosure_function(family)
    edges = np.arange(cells + 1) * step
    tables = {}
    u = np.finfo(float).eps / 2
    for side, sign in (("positive", 1.0), ("negative", -1.0)):
        out = np.zeros((n, cells + 1))
        for i in range(n):
            a, b = np.minimum(sign * edges[:-1], sign * edges[1:]), np.maximum(sign * edges[:-1], sign * edges[1:])
            lo = np.zeros((cells, 2 * n + theta.size))
            hi = np.zeros((cells, 2 * n + theta.size))
            lo[:, i], hi[:, i] = a, b
            lo[:, 2 * n:], hi[:, 2 * n:] = theta, theta
            k_lo, k_hi = widen(*evaluate(fn, lo, hi))
            k_hi = k_hi[:, i + n * i]
            weight = 0.5 * np.abs(b**2 - a**2) * (1 + 8 * u)
            share = k_hi * weight
            share = np.where(share > 0, share * (1 + 4 * u), share * (1 - 4 * u))
            before = np.concatenate([[0.0], np.cumsum(share)[:-1]])
            slack = (cells + 2) * u * np.concatenate([[0.0], np.cumsum(np.abs(share))[:-1]])
            inside = before + slack + np.maximum(share, 0.0)
            out[i, 1:] = np.maximum.accumulate(np.maximum(inside, 0.0)) * (1 + 4 * u)
            if not np.all(np.isfinite(out[i])):
                out[i, ~np.isfinite(out[i])] = np.inf
        tables[side] = out
    Kp0 = np.asarray(family.gain_matrices(np.zeros(n), np.zeros(n), theta)[0], float)
    return PotentialBound(step, tables["positive"], tables["negative"], Kp0 - np.diag(np.diag(Kp0)))


def k_star(b: ModelBounds, k_d2):
    """Theorem 1's k* = k_d2 + k_C k_qd1 + k_fd2 + delta_C: the largest damping-like gain.

    Parameters
    ----------
    b : ModelBounds
        The model bounds.
    k_d2 : float or numpy.ndarray
        The largest damping gain (any array shape: the result broadcasts).

    Returns
    -------
    float or numpy.ndarray
        k*, in the shape of ``k_d2``.
    """
    return k_d2 + b.k_C * b.k_qd1 + b.k_fd2 + b.delta_C


def confinement_radius(V0, epsilon, mu, c_lo):
    """The radius sqrt(max(V0, eps / mu) / c_lo) of the ball Theorem 1 confines the errors to.

    V <= max(V0, eps / mu) for all t, and V >= c_lo ||(q~, q~')||^2.

    Parameters
    ----------
    V0, epsilon, mu, c_lo : float or numpy.ndarray
        The constants of (27)-(57) (arrays broadcast).

    Returns
    -------
    float or numpy.ndarray
        The radius; inf where mu is not positive.
    """
    with np.errstate(all="ignore"):
        return np.sqrt(np.where(mu > 0, np.maximum(V0, epsilon / mu), np.inf) / c_lo)


__all__ = ["GainGroup", "GainMatrices", "KpStructure", "PotentialBound", "potential_bound", "STRUCTURE_TOLERANCE",
           "SYMMETRY_TOLERANCE",
           "confinement_radius", "diagonal_damping", "gain_enclosure_function", "gain_groups", "gain_hulls",
           "k_star", "kd_coupling_row_sums", "kp_separable", "kp_structure", "potentials_population"]
