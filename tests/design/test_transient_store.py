"""The validated transient kept in the bounds' disk store: read back number for number and marked
as read, keyed by its budget (a transient run with less work is never served for more), and
never read when the store is off."""
from __future__ import annotations

import json

import numpy as np
import pytest

from gainbench.design.bounds_store import STORE_ENV
from gainbench.design.certificate import certify
from gainbench.design.model_bounds import clear_caches
from gainbench.design.transient import Transient, stored_transient
from gainbench.design.ultimate import forget_solved


@pytest.fixture
def fresh_cache(tmp_path, monkeypatch):
    monkeypatch.setenv("GAINBENCH_CACHE_DIR", str(tmp_path / "cache"))
    monkeypatch.delenv(STORE_ENV, raising=False)
    forget_solved()
    clear_caches()
    yield tmp_path / "cache"
    forget_solved()
    clear_caches()


def _same(a: Transient, b: Transient) -> None:
    left, right = a.to_dict(), b.to_dict()
    assert left.pop("from_cache") != right.pop("from_cache")
    assert json.dumps(left) == json.dumps(right)  # every number bit for bit, the stored tube too
    for name in ("tube_times", "tube_lo", "tube_hi"):
        assert np.array_equal(getattr(a, name), getattr(b, name)) and getattr(a, name).shape == getattr(b, name).shape
    assert a.entries == b.entries and a.widths == b.widths


def test_a_stored_transient_reads_back_and_a_smaller_budget_is_not_served(fresh_cache, paper_nonlinear):
    stage = certify(paper_nonlinear, ultimate=True).ultimate.invariant
    spec = paper_nonlinear.certificate_spec()
    small = stored_transient(paper_nonlinear, stage, budget=4_000, spec=spec)
    assert not small.from_cache and not small.proved
    again = stored_transient(paper_nonlinear, stage, budget=4_000, spec=spec)
    assert again.from_cache
    _same(small, again)
    more = stored_transient(paper_nonlinear, stage, budget=8_000, spec=spec)
    assert not more.from_cache and more.work > small.work
    record = Transient.from_record(json.loads(json.dumps(small.to_record())))
    _same(small, record)


def test_a_refused_transient_reads_back_with_its_empty_tube(fresh_cache, paper_nonlinear):
    refused = stored_transient(paper_nonlinear, None)
    back = stored_transient(paper_nonlinear, None)
    assert not refused.proved and back.from_cache and back.tube_lo.shape == refused.tube_lo.shape == (0, 4)
    assert back.reason == refused.reason


def test_no_store_no_read(fresh_cache, monkeypatch, paper_nonlinear):
    stored_transient(paper_nonlinear, None)
    monkeypatch.setenv(STORE_ENV, "0")
    assert not stored_transient(paper_nonlinear, None).from_cache
