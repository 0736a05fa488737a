"""The matrix conditions of Theorem 1 as semidefinite programs (cvxpy).

``psd_margin`` returns the largest t with K - t I >= 0, so a condition reports by how much it
holds or fails, not just whether.
"""
from __future__ import annotations

from functools import lru_cache

import cvxpy as cp
import numpy as np

__all__ = ["psd_margin"]


def _solve(problem: cp.Problem) -> None:
    try:
        problem.solve(solver=cp.CLARABEL)
    except (cp.error.SolverError, ValueError):
        problem.solve(solver=cp.SCS, eps=1e-9)
    if problem.status not in (cp.OPTIMAL, cp.OPTIMAL_INACCURATE):
        raise RuntimeError(f"SDP solver status: {problem.status}")


@lru_cache(maxsize=16)
def _margin_problem(n: int) -> tuple[cp.Problem, cp.Parameter, cp.Variable]:
    """One parametrised SDP per size, compiled once and re-solved for every matrix (DPP)."""
    K = cp.Parameter((n, n), symmetric=True)
    t = cp.Variable()
    return cp.Problem(cp.Maximize(t), [K - t * np.eye(n) >> 0]), K, t


def psd_margin(K: np.ndarray) -> float:
    """max t such that sym(K) - t I is positive semidefinite (= lambda_min, solved as an SDP).

    Parameters
    ----------
    K : numpy.ndarray
        A square matrix; only its symmetric part (K + K^T)/2 counts.

    Returns
    -------
    float
        The margin t, in K's units: positive when sym(K) > 0, by how much it holds or fails.

    Raises
    ------
    RuntimeError
        If neither Clarabel nor SCS reaches an optimal status.
    """
    K = np.asarray(K, float)
    problem, parameter, t = _margin_problem(K.shape[0])
    parameter.value = 0.5 * (K + K.T)
    _solve(problem)
    return float(t.value)
