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
import warnings
from dataclasses import dataclass

import clarabel
import cvxpy as cp
import numpy as np
import scipy.sparse as sp
from cvxpy import settings as cvx_settings
from cvxpy.lin_ops import lin_op as lo
from cvxpy.reductions.solvers.conic_solvers.clarabel_conif import CLARABEL, dims_to_solver_cones
from cvxpy.reductions.solvers.conic_solvers.conic_solver import ConicSolver

CONSTANT_ID = lo.CONSTANT_ID

_INTERNALS = (AttributeError, KeyError, TypeError, IndexError, ValueError, NotImplementedError)
"""What cvxpy internals of another version raise on the direct path (then ``problem.solve`` serves)."""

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


def assign(param: cp.Parameter, value) -> None:
    """Set a parameter's value, skipping the set (and cvxpy's validation of it) when the value
    already held is the same, bit for bit: a line search changes one number between solves.

    Parameters
    ----------
    param : cvxpy.Parameter
        The parameter.
    value : float or numpy.ndarray
        Its new value (validated by cvxpy when it differs from the held one).

    Returns
    -------
    None
    """
    held = param.value
    if held is not None:
        old, new = np.asarray(held), np.asarray(value)
        if (old.dtype == new.dtype == np.float64 and old.shape == new.shape and old.tobytes() == new.tobytes()):
            return
    param.value = value


class _Layout:
    """The compiled map's fixed structure, for evaluating it without cvxpy's sparse bookkeeping:
    the parameter vector's slots, the reduced tensor (CSR, as cvxpy multiplies it by the vector),
    the constraint matrix's CSC pattern and the objective's tensor (CSR with sorted indices: its
    matrix-vector product sums each entry's terms in the order cvxpy's sparse product does)."""

    def __init__(self, program, solver: CLARABEL):
        program.reduced_A.cache(False)
        indices, indptr, shape = program.reduced_A.problem_data_index
        self.slots = [(program.id_to_param[pid], col, program.param_id_to_size[pid])
                      for pid, col in program.param_id_to_col.items() if pid != CONSTANT_ID]
        self.constant = program.param_id_to_col[CONSTANT_ID]
        self.size = program.total_param_size + 1
        self.tensor = program.reduced_A.reduced_mat
        columns = shape[1] - 1  # the last column is b
        self.split = int(indptr[columns])
        self.A_indices, self.A_indptr = indices[:self.split], indptr[:columns + 1]
        self.A_shape = (shape[0], columns)
        self.b_rows = indices[self.split:]
        q = sp.csr_array(program.q)
        q.sort_indices()
        self.q = q
        self.x_size = program.x.size
        self.dims = program.cone_dims
        self.lower, self.upper = program.lower_bounds, program.upper_bounds
        P = sp.csc_array((self.x_size, self.x_size))  # no quadratic objective, as the interface builds it
        self.P = sp.triu(P).tocsc()
        self.cones = dims_to_solver_cones(self.dims)

    @staticmethod
    def applies(program) -> bool:
        """Whether the program has the structure this layout evaluates (else cvxpy's own
        ``apply`` is used): no quadratic objective, no parametrised variable bounds, a reduced
        tensor without kept zeros, the offset in the last column."""
        reduced = program.reduced_A
        reduced.cache(False)
        return (program.P is None and program.lb_tensor is None and program.ub_tensor is None
                and reduced.mapping_nonzero is None and reduced.problem_data_index is not None
                and CONSTANT_ID in program.param_id_to_col)

    def data(self) -> tuple[dict, float]:
        """The solver data (as ``ConicSolver.apply`` returns them) at the parameters' values,
        and the objective's constant."""
        vec = np.zeros(self.size)
        for param, col, size in self.slots:
            vec[col:col + size] = np.array(param.value).flatten(order="F")
        vec[self.constant] = 1
        flat = self.tensor @ vec
        A = sp.csc_array((-flat[:self.split], self.A_indices, self.A_indptr), shape=self.A_shape)
        b = np.zeros(self.A_shape[0])
        np.add.at(b, self.b_rows, flat[self.split:])
        q = self.q @ vec
        data = {cvx_settings.C: q[:self.x_size], cvx_settings.A: A, cvx_settings.B: b,
                ConicSolver.DIMS: self.dims, cvx_settings.LOWER_BOUNDS: self.lower,
                cvx_settings.UPPER_BOUNDS: self.upper}
        return data, float(q[self.x_size])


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
        self._layout: _Layout | None = None
        self._inverse = None
        self._solver_cache: dict = {}  # cvxpy's per-problem solver cache (Clarabel's warm update)
        self._direct: bool | None = None  # decided by the first solve
        self.lock = threading.Lock()

    def _compile(self) -> dict:
        """The compilation ``problem.solve`` makes on its first call (solver options {} as it
        passes them), and its solver data."""
        data, chain, inverse = self.problem.get_problem_data(cp.CLARABEL, solver_opts={})
        if not isinstance(chain.solver, CLARABEL) or cvx_settings.PARAM_PROB not in data:
            raise ValueError("the problem did not compile to a parametrised Clarabel program")
        self._chain, self._program, self._inverse = chain, data[cvx_settings.PARAM_PROB], inverse
        self._layout = _Layout(self._program, chain.solver) if _Layout.applies(self._program) else None
        return data

    def solver_data(self) -> dict:
        """The solver data at the parameters' current values: compiled on the first call, then
        cvxpy's fast path of ``get_problem_data`` (reductions' parameters updated, the map
        evaluated), with cvxpy's NaN and Inf check.

        Returns
        -------
        dict
            What the Clarabel interface's ``solve_via_data`` receives (c, A, b, the cone dims).

        Raises
        ------
        ValueError
            When the data hold NaN, or Inf outside b.
        """
        if self._chain is None:
            data = self._compile()
        else:
            for reduction in self._chain.reductions:
                reduction.update_parameters(self.problem)
            if self._layout is not None:
                data, offset = self._layout.data()
                inner = dict(self._inverse[-1].inverse_data)
                inner[cvx_settings.OFFSET] = offset
            else:
                data, inner = self._chain.solver.apply(self._program)
            self._inverse = self._inverse[:-1] + [type(self._inverse[-1])(inner, self._chain.solver, {})]
        _check_finite(data)
        return data

    def _clarabel(self, data: dict):
        """Clarabel's result on the data, as the interface's ``solve_via_data`` gets it with
        warm start on (the previous solver updated in place where Clarabel allows it)."""
        layout = self._layout
        if layout is None:
            return self._chain.solver.solve_via_data(data, True, False, {}, self._solver_cache)
        A, b, q = data[cvx_settings.A], data[cvx_settings.B], data[cvx_settings.C]
        solver = self._solver_cache.get("CLARABEL")
        if solver is not None and hasattr(solver, "update") and solver.is_data_update_allowed():
            settings = CLARABEL.parse_solver_opts(False, {}, solver.get_settings())
            try:
                solver.update(P=layout.P, q=q, A=A, b=b, settings=settings)
            except Exception:  # noqa: BLE001 - as cvxpy: a changed pattern means a new solver
                solver = None
        else:
            solver = None
        if solver is None:
            solver = clarabel.DefaultSolver(layout.P, q, A, b, layout.cones, CLARABEL.parse_solver_opts(False, {}))
        result = solver.solve()
        self._solver_cache["CLARABEL"] = solver
        return result

    def _solve_direct(self) -> DirectResult:
        """The direct path: the solver data, Clarabel, the chain's ``invert``."""
        data = self.solver_data()
        solution = self._chain.invert(_PrimalOnly(self._clarabel(data)), self._inverse)
        if solution.status in cvx_settings.ERROR:
            raise cp.error.SolverError(f"Solver '{self._chain.solver.name()}' failed.")
        if solution.status not in cvx_settings.SOLUTION_PRESENT:
            return DirectResult(solution.status, None)
        values = {name: solution.primal_vars[var.id] for name, var in self.variables.items()}
        return DirectResult(solution.status, values)

    def _solve_cvxpy(self) -> DirectResult:
        """cvxpy's own ``problem.solve(solver=cp.CLARABEL)`` and the variables' values."""
        with warnings.catch_warnings():  # an inaccurate solution is checked like any other
            warnings.simplefilter("ignore", UserWarning)
            self.problem.solve(solver=cp.CLARABEL)
        status = self.problem.status
        if status not in cvx_settings.SOLUTION_PRESENT:
            return DirectResult(status, None)
        values = {name: var.value for name, var in self.variables.items()}
        return DirectResult(status, None if any(v is None for v in values.values()) else values)

    @property
    def direct(self) -> bool | None:
        """Whether solves take the direct path: None before the first solve, then True when its
        first result equalled ``problem.solve``'s bit for bit, False when it did not (another
        cvxpy's internals): then every solve is ``problem.solve``'s."""
        return self._direct

    def solve(self) -> DirectResult:
        """Solve at the parameters' current values, as ``problem.solve(solver=cp.CLARABEL)`` would.

        The first solve takes both paths and keeps the direct one only if it gives cvxpy's own
        status and values bit for bit (the direct path reads cvxpy internals, which differ
        between cvxpy versions); every later solve takes the path so chosen.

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
        if self._direct is None:
            try:
                trial = self._solve_direct()
            except cp.error.SolverError:
                trial = None
            except _INTERNALS:  # another cvxpy's internals (or data cvxpy itself refuses: decided below)
                trial = None
            reference = self._solve_cvxpy()
            self._direct = trial is not None and _identical(trial, reference)
            return reference
        return self._solve_direct() if self._direct else self._solve_cvxpy()


def _identical(a: DirectResult, b: DirectResult) -> bool:
    """The same status and the same values, bit for bit."""
    if a.status != b.status or (a.values is None) != (b.values is None):
        return False
    if a.values is None:
        return True
    return a.values.keys() == b.values.keys() and all(
        np.asarray(a.values[k], float).tobytes() == np.asarray(b.values[k], float).tobytes()
        and np.shape(a.values[k]) == np.shape(b.values[k]) for k in a.values)


__all__ = ["ACCEPTED", "DirectProblem", "DirectResult", "assign"]
