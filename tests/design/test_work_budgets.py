"""Certificates budgeted in work (cells, SDP solves), never seconds; a bounds store that never
serves a bound computed with less work for a request of more, and says what it served."""
from __future__ import annotations

import math
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from gainbench.design.bound_types import UncertaintySet
from gainbench.design.certificate import certify
from gainbench.design.files import TIME_BUDGET_REPLACED, load_design, parse_certificate
from gainbench.design.model_bounds import clear_caches, model_bounds
from gainbench.design.refine import SymmetricMatrixFunction, extreme_eigenvalue
from gainbench.sim.errors import ConfigError

ROOT = Path(__file__).resolve().parents[2]
TABLE = {"error_bound": [0.5, 0.5], "velocity_error_bound": [1.0, 1.0]}


def _wavy() -> SymmetricMatrixFunction:
    """A 2 x 2 matrix over two angles whose smallest eigenvalue takes many cells to prove."""
    import casadi as ca

    return SymmetricMatrixFunction(lambda x: ca.vertcat(ca.horzcat(2 + ca.sin(3 * x[0]) * ca.cos(2 * x[1]), 0.9),
                                                        ca.horzcat(0.9, 1.5 + 0.5 * ca.cos(x[0] + x[1]))), 2)


BOXES = [(np.array([-math.pi, -math.pi]), np.array([math.pi, math.pi]))]


def test_the_bound_is_a_function_of_the_cell_budget_alone():
    fn = _wavy()
    runs = [extreme_eigenvalue(fn, BOXES, "min", 1e-4, max_cells=20_000) for _ in range(2)]
    assert runs[0] == runs[1]  # no clock anywhere: the same numbers every time, under any load
    r = runs[0]
    assert r.max_cells == 20_000 and r.cells <= 20_000 + 4096 and not r.from_cache
    assert r.bound <= r.sampled
    more = extreme_eigenvalue(fn, BOXES, "min", 1e-4, max_cells=400_000)
    assert more.bound >= r.bound  # more work, a bound no looser (mu is loosened later)


def test_a_zero_budget_evaluates_the_first_cells_only():
    fn = _wavy()
    r = extreme_eigenvalue(fn, BOXES, "min", 1e-4, max_cells=0, initial=4)
    assert r.cells == 16 and not r.converged and r.bound <= r.sampled


def test_time_budget_is_refused_naming_its_successor():
    from gainbench.sim.scenario import Scenario

    with pytest.raises(ConfigError) as err:
        parse_certificate({**TABLE, "time_budget": 3.0}, Scenario(), 2)
    text = str(err.value)
    assert text.startswith("certificate.time_budget: ") and "refine_cells" in text and "\n" not in text
    assert TIME_BUDGET_REPLACED in text


@pytest.mark.parametrize("key, value, expected", [("refine_cells", -1, "a whole number >= 0"),
                                                  ("refine_cells", 2.5, "a whole number"),
                                                  ("refine_cells", 10**9, "a whole number <= 100000000"),
                                                  ("sdp_solves", -3, "a whole number >= 0"),
                                                  ("sdp_solves", True, "a whole number")])
def test_bad_work_budgets_are_refused(key, value, expected):
    from gainbench.sim.scenario import Scenario

    with pytest.raises(ConfigError) as err:
        parse_certificate({**TABLE, key: value}, Scenario(), 2)
    assert str(err.value).startswith(f"certificate.{key}: expected {expected}")


def test_the_store_keys_on_the_budget_and_says_what_it_served(tmp_path, monkeypatch):
    monkeypatch.setenv("GAINBENCH_CACHE_DIR", str(tmp_path / "cache"))
    monkeypatch.delenv("GAINBENCH_BOUNDS_STORE", raising=False)
    d = load_design(ROOT / "examples" / "paper_linear.toml")
    u = UncertaintySet(0.0, 1.0, 0.5)

    def bounds(cells):
        clear_caches()  # only the disk store is left between calls
        return model_bounds(d.robot, d.trajectory, d.scenario, u, "tight", 0.01, cells)

    small = bounds(64)
    assert not any(r.from_cache for r in small.refinement.values())
    again = bounds(64)
    assert all(r.from_cache for r in again.refinement.values())
    assert {k: replace(r, from_cache=False) for k, r in again.refinement.items()} == small.refinement
    larger = bounds(200_000)  # more work asked for: never the bounds of 64 cells
    assert not any(r.from_cache for r in larger.refinement.values())
    assert all(r.max_cells == 200_000 for r in larger.refinement.values() if r.max_cells)
    weak, strong = small.refinement["k_C (payload 1)"], larger.refinement["k_C (payload 1)"]
    assert not weak.converged and strong.converged and strong.bound < weak.bound
    assert larger.k_C < small.k_C


def test_the_sdp_stops_on_its_count_of_solves(paper_linear):
    spec = paper_linear.certificate_spec()
    full = certify(paper_linear, spec).ultimate
    assert full.feasible and 0 < full.solves <= full.sdp_solves == spec.sdp_solves and not full.stopped_by_budget
    few = certify(paper_linear, replace(spec, sdp_solves=full.solves - 1)).ultimate
    assert few.stopped_by_budget and few.solves == full.solves - 1
    assert any("sdp_solves" in note for note in few.notes)
    none = certify(paper_linear, replace(spec, sdp_solves=0)).ultimate
    assert not none.feasible and none.solves == 0 and "sdp_solves" in none.notes[0]
    assert full.to_dict()["solves"] == full.solves and full.to_dict()["stopped_by_budget"] is False
