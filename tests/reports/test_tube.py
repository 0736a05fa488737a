"""The validated transient's page: the stored tube holds the design's runs at the payload
interval's ends until their pieces enter the SDP invariant set, and only a design with a
transient gets the page."""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from gainbench.design.transient import entry_time_at
from gainbench.reports.compare import compare_views
from gainbench.reports.tube import transient_pages

EXAMPLES = Path(__file__).resolve().parents[2] / "examples"


@pytest.fixture(scope="module")
def views():
    return compare_views([str(EXAMPLES / "paper_nonlinear.toml"), str(EXAMPLES / "paper_linear.toml")])[0]


def test_the_runs_at_the_payload_ends_stay_in_the_stored_tube_until_they_enter(views):
    nonlinear = views[0]
    tube = nonlinear.tube
    assert tube is not None and [m for _, m, _ in nonlinear.transient_runs] == [0.0, 1.0]
    start, end = np.asarray(tube["start"]), np.asarray(tube["end"])
    lo, hi = np.asarray(tube["lo"]), np.asarray(tube["hi"])
    for _, payload, series in nonlinear.transient_runs:
        entered = entry_time_at(tube, payload)
        assert entered is not None and entered <= nonlinear.certificate["transient"]["entry_time"]
        errors = np.column_stack([series.error, series.velocity_error])
        checked = 0
        for k, t in enumerate(series.t):
            if t > entered + 1e-12:
                break
            window = np.nonzero((start <= t + 1e-12) & (t - 1e-12 <= end))[0]
            if window.size:  # a step time of the transient (the plant's steps between are not claimed)
                checked += 1
                w = window[0]
                assert np.all((lo[w] <= errors[k]) & (errors[k] <= hi[w])), (payload, t)
        assert checked > 100


def test_only_a_design_with_a_transient_gets_its_page(views):
    nonlinear, linear = views
    assert linear.tube is None and linear.transient_runs == ()
    pages = transient_pages(views)
    assert len(pages) == 1 and pages[0].name == "transient"
    title = pages[0].figure._suptitle.get_text()
    assert title.startswith("Validated transient of paper_nonlinear\nevery payload inside the SDP invariant set")
