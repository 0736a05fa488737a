"""The SDP ultimate bound kept in the bounds' disk store: read back number for number, marked as
read, keyed by its inputs and budget (a bound solved with fewer SDP solves is never served for
more), and never read when the store is off."""
from __future__ import annotations

import json
from dataclasses import replace

import numpy as np
import pytest

from gainbench.design.bounds_store import STORE_ENV
from gainbench.design.certificate import certify
from gainbench.design.files import load_design
from gainbench.design.model_bounds import clear_caches
from gainbench.design.ultimate import UltimateBound, forget_solved

from support.campaign_files import ROOT


@pytest.fixture
def fresh_cache(tmp_path, monkeypatch):
    monkeypatch.setenv("GAINBENCH_CACHE_DIR", str(tmp_path / "cache"))
    monkeypatch.delenv(STORE_ENV, raising=False)
    forget_solved()
    clear_caches()  # nothing computed earlier in this process: the model bounds too go through the store
    yield tmp_path / "cache"
    forget_solved()
    clear_caches()


def _same(a: UltimateBound, b: UltimateBound) -> None:
    left, right = a.to_dict(), b.to_dict()
    left.pop("from_cache"), right.pop("from_cache")
    assert json.dumps(left) == json.dumps(right)  # every number bit for bit
    assert len(a.stages) == len(b.stages)
    for s, t in zip(a.stages, b.stages):
        assert (s.kind, s.level, s.start, s.start_level) == (t.kind, t.level, t.start, t.start_level)
        for name in ("S", "mu", "Q_lo", "Q_hi"):
            assert np.array_equal(getattr(s.solution, name), getattr(t.solution, name))
        for name in ("M_lo", "M_hi", "Kp_m", "Kp_M", "kd_lo", "kd_hi", "omega"):
            assert np.array_equal(getattr(s.bounds, name), getattr(t.bounds, name))
        assert s.bounds.box == t.bounds.box and s.bounds.methods == t.bounds.methods
        assert [d.tolist() for d in s.bounds.damping_vertices] == [d.tolist() for d in t.bounds.damping_vertices]


def test_a_record_reads_back_number_for_number(fresh_cache):
    design = load_design(ROOT / "examples" / "paper_nonlinear.toml")
    u = certify(design).ultimate
    assert u.feasible and u.stages and not u.from_cache
    back = UltimateBound.from_record(json.loads(json.dumps(u.to_record())))
    assert back.from_cache
    _same(u, back)
    assert np.array_equal(back.invariant_matrix, u.invariant_matrix)
    assert back.ultimate_level == u.ultimate_level


def test_a_later_process_reads_the_stored_bound(fresh_cache):
    design = load_design(ROOT / "examples" / "paper_linear.toml")
    solved = certify(design).ultimate
    assert not solved.from_cache and solved.solves > 0
    forget_solved()  # as a new process would start: the model bounds too come from the disk store now
    clear_caches()
    read = certify(design).ultimate
    assert read.from_cache
    _same(solved, read)


def test_another_budget_is_solved_afresh(fresh_cache):
    design = load_design(ROOT / "examples" / "paper_linear.toml")
    spec = design.certificate_spec()
    small = certify(design, replace(spec, sdp_solves=12)).ultimate
    forget_solved()
    large = certify(design, spec).ultimate
    assert not large.from_cache and not small.from_cache
    assert large.solves > small.solves


def test_no_store_no_read(fresh_cache, monkeypatch):
    design = load_design(ROOT / "examples" / "paper_linear.toml")
    certify(design)
    forget_solved()
    monkeypatch.setenv(STORE_ENV, "0")
    assert not certify(design).ultimate.from_cache
