"""The SDP ultimate bound's direct solves (design.sdp_direct) against cvxpy's own ``problem.solve``.

Every solve of a certify of the paper's linear design (invariant and ultimate stages, feasible
and infeasible lambdas) is solved both ways on the same parameter values: the solver data, the
statuses and every variable's value must agree bit for bit.
"""
from __future__ import annotations

import os
import warnings

import cvxpy as cp
import numpy as np
import pytest

from gainbench.design import sdp_direct
from gainbench.design.bounds_store import STORE_ENV
from gainbench.design.certificate import certify
from gainbench.design.sdp_direct import DirectProblem, assign
from gainbench.design.ultimate import forget_solved


def _same(a, b) -> bool:
    a, b = np.asarray(a), np.asarray(b)
    return a.shape == b.shape and a.dtype == b.dtype and a.tobytes() == b.tobytes()


@pytest.fixture(scope="module")
def both_ways(paper_linear):
    """(direct status, cvxpy status, values agree, data agree, fast layout used) per solve."""
    rows = []
    direct_solve = DirectProblem.solve

    def solve_both(self):
        result = direct_solve(self)
        data = self.solver_data()  # the same parameters again: the data the solve used
        reference, _ = self._chain.solver.apply(self._program)  # cvxpy's own evaluation of the map
        same_data = (_same(data["c"], reference["c"]) and _same(data["b"], reference["b"])
                     and _same(data["A"].indices, reference["A"].indices)
                     and _same(data["A"].indptr, reference["A"].indptr) and _same(data["A"].data, reference["A"].data))
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", UserWarning)
                self.problem.solve(solver=cp.CLARABEL)
            status = self.problem.status
        except cp.error.SolverError:
            status = "solver error"
        values = result.values is None or all(_same(result.values[k], v.value) for k, v in self.variables.items())
        rows.append((result.status, status, values, same_data, self._layout is not None))
        return result

    forget_solved()
    DirectProblem.solve = solve_both
    before = os.environ.get(STORE_ENV)
    os.environ[STORE_ENV] = "0"  # solved here, not read back from the disk store
    try:
        certify(paper_linear, paper_linear.certificate_spec())
    finally:
        DirectProblem.solve = direct_solve
        forget_solved()
        if before is None:
            os.environ.pop(STORE_ENV)
        else:
            os.environ[STORE_ENV] = before
    return rows


def _direct_path_supported() -> bool:
    """Whether this cvxpy's internals are the ones the direct path reads (its first solve equals
    ``problem.solve`` bit for bit); otherwise every solve is ``problem.solve``'s."""
    x = cp.Variable(2, name="x")
    a = cp.Parameter(2, name="a")
    direct = DirectProblem(cp.Problem(cp.Minimize(cp.sum(x)), [x >= a]), {"x": x})
    assign(a, np.array([1.0, -2.0]))
    direct.solve()
    return bool(direct.direct)


needs_direct = pytest.mark.skipif(not _direct_path_supported(),
                                  reason=f"cvxpy {cp.__version__}: the direct path does not apply, problem.solve serves")


def test_a_cvxpy_whose_internals_differ_gets_problem_solve(monkeypatch):
    """The direct path fails on another cvxpy (here: its data evaluation raises): the first
    solve notices, returns cvxpy's own result, and every later solve is cvxpy's."""
    x = cp.Variable(name="x")
    a = cp.Parameter(name="a")
    direct = DirectProblem(cp.Problem(cp.Minimize(x), [x >= a]), {"x": x})

    def broken(self):
        raise AttributeError("'ParamConeProg' object has no attribute 'q'")
    monkeypatch.setattr(DirectProblem, "solver_data", broken)
    assign(a, 1.0)
    first = direct.solve()
    assert direct.direct is False and first.accepted and abs(float(first.values["x"]) - 1.0) < 1e-6
    assign(a, 3.0)
    assert abs(float(direct.solve().values["x"]) - 3.0) < 1e-6


@needs_direct
def test_every_solve_matches_cvxpy_bit_for_bit(both_ways):
    assert len(both_ways) > 20
    for direct, cvxpy_status, values, data, fast in both_ways:
        assert fast  # the direct evaluation of the map, not cvxpy's apply
        assert data
        assert direct == cvxpy_status
        assert values


@needs_direct
def test_feasible_and_infeasible_solves_are_both_compared(both_ways):
    statuses = {row[0] for row in both_ways}
    assert cp.OPTIMAL in statuses
    assert cp.INFEASIBLE in statuses


def test_only_optimal_statuses_are_accepted():
    assert sdp_direct.DirectResult(cp.OPTIMAL_INACCURATE, {}).accepted
    assert not sdp_direct.DirectResult(cp.USER_LIMIT, {}).accepted
    assert not sdp_direct.DirectResult(cp.INFEASIBLE, None).accepted


def test_an_infeasible_problem_has_no_values():
    x = cp.Variable(name="x")
    a = cp.Parameter(name="a")
    direct = DirectProblem(cp.Problem(cp.Minimize(x), [x >= a, x <= 0]), {"x": x})
    assign(a, 1.0)
    result = direct.solve()
    assert result.status == cp.INFEASIBLE and result.values is None and not result.accepted
    assign(a, -1.0)
    result = direct.solve()
    assert result.accepted and abs(float(result.values["x"]) + 1.0) < 1e-6


def test_assign_validates_a_changed_value_and_skips_an_unchanged_one():
    p = cp.Parameter(nonneg=True)
    assign(p, 2.0)
    held = p.value
    assign(p, 2.0)
    assert p.value is held  # the same bits: not set again
    with pytest.raises(ValueError):
        assign(p, -1.0)  # cvxpy's own validation
    m = cp.Parameter((2, 2))
    assign(m, np.eye(2))
    assign(m, 2 * np.eye(2))
    assert _same(m.value, 2 * np.eye(2))
