"""A reference's bounds kept in the bounds' disk store: a slow cycle's common period spans many
horizons (3 s of enclosures for the Panda's slow sinusoids), so a later certify reads them back,
number for number, keyed by the reference, the horizon and the cells; never read when the store
is off."""
from __future__ import annotations

import pytest

import gainbench.design.trajectory_bounds as tb
from gainbench.design.bounds_store import STORE_ENV
from gainbench.sim.trajectory import Sinusoids, paper_trajectory

SLOW = Sinusoids(offset=(0.0, 0.5), amplitude=((0.5,), (0.3,)), frequency=((0.4,), (0.5,)), phase=((0.0,), (0.1,)))


@pytest.fixture
def counted(tmp_path, monkeypatch):
    """The cache folder set to a fresh one, and a list that grows by one per computation."""
    monkeypatch.setenv("GAINBENCH_CACHE_DIR", str(tmp_path / "cache"))
    monkeypatch.delenv(STORE_ENV, raising=False)
    calls = []
    compute = tb._computed_trajectory_bounds

    def counting(*args):
        calls.append(args)
        return compute(*args)

    monkeypatch.setattr(tb, "_computed_trajectory_bounds", counting)
    return calls


def test_the_bounds_are_read_back_number_for_number(counted):
    first = tb.trajectory_bounds(SLOW, 10.0)
    again = tb.trajectory_bounds(SLOW, 10.0)
    assert len(counted) == 1 and again == first and all(isinstance(v, float) for v in again.values())
    assert first["velocity_norm"] > 0


def test_another_reference_horizon_or_cell_count_is_computed_afresh(counted):
    tb.trajectory_bounds(SLOW, 10.0)
    tb.trajectory_bounds(SLOW, 12.0)
    tb.trajectory_bounds(SLOW, 10.0, cells=5000)
    tb.trajectory_bounds(paper_trajectory(), 10.0)
    assert len(counted) == 4


def test_no_store_no_read(counted, monkeypatch):
    monkeypatch.setenv(STORE_ENV, "0")
    tb.trajectory_bounds(SLOW, 10.0)
    tb.trajectory_bounds(SLOW, 10.0)
    assert len(counted) == 2
