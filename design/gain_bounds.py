"""Guaranteed gain bounds (16)-(18) and Properties 4-5 of a gain family on the operating region.

From the gains' hulls over the region (``design.enclosures.gain_hulls``): k_pii^m, k_pii^M, the
matrices K_p^m, K_p^M with K_p's constant couplings, k_p1, k_p2, Gershgorin's k_d1 and k_d2, and
whether structure (15) holds; globally, from the family's analytic bounds, when it has positive
ones and an uncoupled damping.
"""
from __future__ import annotations

import math

import numpy as np

from ..sim.errors import ConfigError

from .bound_types import GainBounds, Region
from .enclosures import (STRUCTURE_TOLERANCE, GainMatrices, gain_hulls, kd_coupling_row_sums, kp_separable,
                         kp_structure)
from .families import GainFamily


def gain_bounds_population(family: GainFamily, thetas, region: Region, budget: int = 256) -> list[GainBounds]:
    """Gain bounds of many parameter vectors in vectorised interval evaluations.

    Every bound is guaranteed whatever the budget; more cells only make it tighter. The
    enclosures of a group's cells are joined into one hull per output, which Gershgorin's bound
    for k_d1 then combines: valid, as every output's hull holds on the whole region.

    Parameters
    ----------
    family : GainFamily
        The family.
    thetas : array_like
        Parameter vectors, one per row.
    region : Region
        The operating region.
    budget : int
        Cells of each group's grid per candidate (``design.enclosures.gain_groups``).

    Returns
    -------
    list of GainBounds
        One per parameter vector.
    """
    n = family.n_joints
    if len(region.error) != n or len(region.velocity_error) != n:
        raise ConfigError("certificate.error_bound", f"{n} half-widths (one per joint)", list(region.error))
    thetas = np.atleast_2d(np.asarray(thetas, float))
    lo, hi = gain_hulls(family, thetas, np.concatenate([region.error, region.velocity_error]), budget)
    return _reduce(family, thetas, GainMatrices.of(lo, hi, n))


def gain_bounds(family: GainFamily, theta, region: Region, budget: int = 120_000) -> GainBounds:
    """k_pii^m, k_pii^M, K_p^m, K_p^M, k_p1, k_p2, k_d1, k_d2 over the region (or globally).

    Parameters
    ----------
    family : GainFamily
        The family.
    theta : array_like
        Its parameter vector.
    region : Region
        The operating region.
    budget : int
        Cells of each group's grid.

    Returns
    -------
    GainBounds
        The bounds.
    """
    return gain_bounds_population(family, [theta], region, budget)[0]


def _eigenvalue(K: np.ndarray, which: int) -> float:
    """The smallest (``which`` = 0) or largest (-1) eigenvalue of a symmetric K; NaN when K has a
    non-finite entry (numpy returns garbage, even 0, for a matrix holding NaN)."""
    if not np.all(np.isfinite(K)):
        return math.nan
    return float(np.linalg.eigvalsh(K)[which]) if K.shape[0] > 1 else float(K[0, 0])


def _reduce(family: GainFamily, thetas: np.ndarray, hulls: GainMatrices) -> list[GainBounds]:
    """Reduce the gains' hulls (candidates x n x n) to each candidate's GainBounds."""
    n, P = family.n_joints, thetas.shape[0]
    structure = kp_structure(hulls.kp_lo, hulls.kp_hi)
    diag = np.arange(n)
    kp_min = hulls.kp_lo[:, diag, diag]  # P x n
    kp_max = hulls.kp_hi[:, diag, diag]
    kd_max = hulls.kd_hi[:, diag, diag]
    kd_offdiag = kd_coupling_row_sums(hulls.kd_lo, hulls.kd_hi)  # P x n
    k_d1 = (hulls.kd_lo[:, diag, diag] - kd_offdiag).min(axis=1)
    k_d2 = (hulls.kd_hi[:, diag, diag] + kd_offdiag).max(axis=1)
    off = ~np.eye(n, dtype=bool)
    kd_coupled = np.where(off, np.maximum(np.abs(hulls.kd_lo), np.abs(hulls.kd_hi)), 0.0).reshape(P, -1).max(
        axis=1) > STRUCTURE_TOLERANCE
    separable = kp_separable(family)
    out = []
    for i in range(P):
        notes = [] if separable else ["a k_pii depends on another error than q~_i: not structure (15)"]
        if not structure.constant[i]:
            notes.append("off-diagonal entries of K_p vary with the error: not structure (15)")
        if not structure.symmetric[i]:
            notes.append("K_p is not symmetric")
        if hulls.kd_asymmetry[i] > STRUCTURE_TOLERANCE:
            notes.append("K_d is not symmetric")
        p_min, p_max, d_max, d1, d2 = kp_min[i], kp_max[i], kd_max[i], float(k_d1[i]), float(k_d2[i])
        scope, scope_note = "regional", "bounds (16) and k_d1 hold on the operating region only"
        if family.global_bounds is not None:
            g = [np.asarray(v, float) for v in family.global_bounds(family.split(thetas[i]))]
            if np.all(g[0] > 0) and np.all(g[2] > 0) and not kd_coupled[i]:
                scope = "global"
                scope_note = "bounds (16) and Property 5 hold for all errors (family's analytic bounds)"
                p_min, p_max, d_max = g[0], g[1], g[3]
                d1, d2 = float(g[2].min()), float(g[3].max())
            else:
                scope_note = "the family's global bounds are not positive for these parameters: regional only"
        couplings = structure.couplings[i]
        Kp_m = couplings + np.diag(p_min)
        Kp_M = couplings + np.diag(p_max)
        out.append(GainBounds(
            scope=scope, kp_min=tuple(p_min.tolist()), kp_max=tuple(p_max.tolist()), kd_max=tuple(d_max.tolist()),
            Kp_m=Kp_m, Kp_M=Kp_M, couplings=couplings,
            k_p1=_eigenvalue(Kp_m, 0), k_p2=_eigenvalue(Kp_M, -1),
            k_d1=d1, k_d2=d2,
            structure_ok=bool(separable and structure.holds[i] and hulls.kd_asymmetry[i] <= STRUCTURE_TOLERANCE),
            structure_note="; ".join(notes) or "structure (15) holds", scope_note=scope_note,
        ))
    return out


__all__ = ["gain_bounds", "gain_bounds_population"]
