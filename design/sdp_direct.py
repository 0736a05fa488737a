"""A parametrised cvxpy problem re-solved by Clarabel without cvxpy's per-solve overhead.

cvxpy stays the modelling layer: the problem is written in cvxpy (DPP) and compiled once by
cvxpy's own solving chain into its parameter-to-matrix map (a ``ParamConeProg``). Each solve
then does only what ``Problem.solve(solver=cp.CLARABEL)`` does on its cached fast path, by
cvxpy's and Clarabel's own functions, in the same order and with the same data and settings:

1. every reduction of the chain updates its transformed parameters (``update_parameters``);
2. the Clarabel interface's ``apply`` evaluates the map at the parameters' values (A, b, q);
3. the data are checked for NaN and Inf as ``solving_chain`` checks them (ValueError);
4. the interface's ``solve_via_data`` builds the ``clarabel.DefaultSolver`` (or updates the
   previous one where Clarabel allows it, as cvxpy's warm start does) and solves;
5. the chain's ``invert`` recovers the variables' values (the symmetric ones rebuilt from their
   triangles, the attributed ones projected), skipping only the dual values, which nothing here
   reads, and the bookkeeping of ``Problem.unpack``.

What is skipped (the chain's cache checks, the duals, storing values on the cvxpy objects,
the solver statistics) changes no primal number, so the values are bit for bit those of
``problem.solve`` (``tests/design/test_sdp_direct.py`` checks it) at a fraction of its cost.
The statuses map as cvxpy maps Clarabel's.
"""
from __future__ import annotations

import threading
from dataclasses import dataclass

import cvxpy as cp
import numpy as np
import scipy.sparse as sp
from cvxpy import settings as cvx_settings
from cvxpy.reductions.solvers.conic_solvers.clarabel_conif import CLARABEL

ACCEPTED = (cp.OPTIMAL, cp.OPTIMAL_INACCURATE)
"""The statuses whose values count (as ``problem.status in (cp.OPTIMAL, cp.OPTIMAL_INACCURATE)``)."""


@dataclass(frozen=True)
class DirectResult:
    """One solve: cvxpy's status for it and, when the status carries a solution, the values of
    the variables asked for (by name), else None."""

    status: str
    values: dict | None

    @property
    def accepted(self) -> bool:
        """Whether the status is OPTIMAL or OPTIMAL_INACCURATE and the values are present."""
        return self.status in ACCEPTED and self.values is not None


class _PrimalOnly:
    """Clarabel's result without its dual vector: the chain's ``invert`` then recovers the
    primal values alone (the duals are all the per-solve cost of inverting)."""

    def __init__(self, result):
        self.status = result.status
        self.x = result.x
        self.z = None
        self.s = None
        self.obj_val = result.obj_val
        self.solve_time = result.solve_time
        self.iterations = result.iterations


def _check_finite(data: dict) -> None:
    """cvxpy's check of the solver data (``solving_chain._validate_problem_data``): no NaN
    anywhere, no Inf in the objective or the constraint matrix."""
    inf_allowed = {cvx_settings.B, cvx_settings.G, cvx_settings.LOWER_BOUNDS, cvx_settings.UPPER_BOUNDS}
    for key in (cvx_settings.P, cvx_settings.C, cvx_settings.Q, cvx_settings.A, cvx_settings.B, cvx_settings.F,
                cvx_settings.G, cvx_settings.LOWER_BOUNDS, cvx_settings.UPPER_BOUNDS):
        if key not in data or data[key] is None:
            continue
        value = data[key]
        values = value.data if sp.issparse(value) else value
        if key in inf_allowed:
            if np.any(np.isnan(values)):
                raise ValueError("Problem data contains NaN. Check your parameter values and constants.")
        elif not np.all(np.isfinite(values)):
            raise ValueError("Problem data contains NaN or Inf. Check your parameter values and constants.")


class DirectProblem:
    """A DPP cvxpy problem compiled once for Clarabel and re-solved directly.

    Parameters
    ----------
    problem : cvxpy.Problem
        The problem (DPP: its parameters enter affinely).
    variables : dict
        The variables whose values a solve returns, by name.
    """

    def __init__(self, problem: cp.Problem, variables: dict):
        self.problem = problem
        self.variables = dict(variables)
        self._chain = None  # compiled by the first solve, with the parameters' values set, as cvxpy does
        self._program = None
        self._inverse = None
        self._solver_cache: dict = {}  # cvxpy's per-problem solver cache (Clarabel's warm update)
        self.lock = threading.Lock()

    def _data(self) -> dict:
        """The solver data at the parameters' values: compiled on the first call (what
        ``problem.solve`` compiles on its first), then cvxpy's fast path of ``get_problem_data``."""
        if self._chain is None:
            data, chain, inverse = self.problem.get_problem_data(cp.CLARABEL, solver_opts={})
            if not isinstance(chain.solver, CLARABEL) or cvx_settings.PARAM_PROB not in data:
                raise ValueError("the problem did not compile to a parametrised Clarabel program")
            self._chain, self._program, self._inverse = chain, data[cvx_settings.PARAM_PROB], inverse
            return data
        for reduction in self._chain.reductions:
            reduction.update_parameters(self.problem)
        data, solver_inverse = self._chain.solver.apply(self._program)
        self._inverse = self._inverse[:-1] + [type(self._inverse[-1])(solver_inverse, self._chain.solver, {})]
        return data

    def solve(self) -> DirectResult:
        """Solve at the parameters' current values, as ``problem.solve(solver=cp.CLARABEL)`` would.

        Returns
        -------
        DirectResult
            cvxpy's status and, when it carries a solution, the variables' values.

        Raises
        ------
        ValueError
            When the data hold NaN or Inf (as cvxpy raises).
        cvxpy.error.SolverError
            When Clarabel fails (as cvxpy raises).
        """
        data = self._data()
        chain = self._chain
        _check_finite(data)
        result = chain.solver.solve_via_data(data, True, False, {}, self._solver_cache)
        solution = chain.invert(_PrimalOnly(result), self._inverse)
        if solution.status in cvx_settings.ERROR:
            raise cp.error.SolverError(f"Solver '{chain.solver.name()}' failed.")
        if solution.status not in cvx_settings.SOLUTION_PRESENT:
            return DirectResult(solution.status, None)
        values = {name: solution.primal_vars[var.id] for name, var in self.variables.items()}
        return DirectResult(solution.status, values)


__all__ = ["ACCEPTED", "DirectProblem", "DirectResult"]
