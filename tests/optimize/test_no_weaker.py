"""at_least = "baseline" asks for every claim of the baseline's certificate, the SDP ultimate bound
included; the exported design is then no weaker on any of them, or it is the baseline itself."""
from __future__ import annotations

import json
from types import SimpleNamespace

import numpy as np
import pytest

from gainbench.design.certificate import Requirement, certify, meets
from gainbench.design.files import read_design
from gainbench.optimize.campaign import run_campaign
from gainbench.optimize.results import summary_table
from gainbench.optimize.spec import load_campaign
from gainbench.optimize.store import Store

from support.campaign_files import small_campaign_text


def _sdp(feasible=True, bound=(0.1, 0.2), holds=True):
    return SimpleNamespace(feasible=feasible, position_bound=bound if feasible else None,
                           contains_initial_error=holds, notes=("infeasible",))


def _cert(sdp, verdict="proved", mu=1.0, r=1.0):
    return SimpleNamespace(verdict=verdict, mu=mu, r=r, ultimate=sdp)


@pytest.mark.parametrize("from_start, holds, ok", [(True, True, True), (True, False, False), (False, False, True)])
def test_the_invariant_set_must_hold_the_initial_error_only_when_asked(from_start, holds, ok):
    requirement = Requirement(max_position_bound=(0.1, 0.2), position_from_start=from_start)
    assert meets(_cert(_sdp(holds=holds)), requirement)[0] is ok


def test_a_larger_bound_on_any_joint_or_no_bound_misses():
    requirement = Requirement(max_position_bound=(0.1, 0.2), position_from_start=False)
    ok, misses = meets(_cert(_sdp(bound=(0.05, 0.2001))), requirement)
    assert not ok and "joint 2: 0.2001 > 0.2" in misses[0]
    assert not meets(_cert(_sdp(feasible=False)), requirement)[0]


def test_stronger_keeps_the_smaller_bound_per_joint_and_the_containment_if_either_asks():
    a = Requirement(max_position_bound=(0.1, 0.5), position_from_start=False)
    b = Requirement(max_position_bound=(0.3, 0.2), position_from_start=True)
    both = a.stronger(b)
    assert both.max_position_bound == (0.1, 0.2) and both.position_from_start
    assert a.stronger(Requirement()).position_from_start is False
    assert "invariant set holding the initial error" in both.describe()


@pytest.fixture(scope="module")
def no_weaker(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("no_weaker")
    text = small_campaign_text(32).replace('kd_max = [150.0, 80.0]\n', 'kd_max = [150.0, 80.0]\n[family.require]\n'
                                                                       'at_least = "baseline"\n')
    path = tmp / "c.toml"
    path.write_text(text)
    campaign = load_campaign(path)
    return campaign, run_campaign(campaign, out=tmp / "out", workers=1)


def test_the_requirement_holds_every_claim_of_the_baseline(no_weaker):
    campaign, result = no_weaker
    with Store(result.folder / Store.FILE, readonly=True) as store:
        stored = json.loads(store.meta("requirements"))
    for search in campaign.families:
        baseline = certify(campaign.study.design(search.family, np.asarray(search.baseline.theta, float)),
                           campaign.study.certificate)
        req = stored[search.name]
        # the verdict as the screening judges it (Theorem 1 alone): the SDP's and the transient's upgrades are
        # checked on the finalists' full certificates
        theorem_only = certify(campaign.study.design(search.family, np.asarray(search.baseline.theta, float)),
                               campaign.study.certificate, ultimate=False)
        assert req["verdict"] == theorem_only.verdict
        assert req["min_mu"] == pytest.approx(baseline.mu, rel=1e-3) and req["max_r"] == pytest.approx(baseline.r, rel=1e-3)
        assert baseline.ultimate.feasible
        assert req["max_position_bound"] == pytest.approx(list(baseline.ultimate.position_bound), rel=1e-12)
        carried = baseline.transient is not None and baseline.transient.proved
        assert req["position_from_start"] == (baseline.ultimate.contains_initial_error or carried)


def test_the_exported_design_is_no_weaker_on_any_claim_or_is_the_baseline(no_weaker):
    campaign, result = no_weaker
    for outcome in result.families:
        best, base = outcome.best, outcome.baseline
        assert best is not None and base is not None and base.feasible
        search = campaign.family(outcome.name)
        design, _ = read_design(best.design_file)
        if best.kept_baseline:
            assert np.allclose(design.theta, search.baseline.theta) and best.record.objective == base.objective
            continue
        assert best.record.objective < base.objective
        cert = certify(design, campaign.study.certificate)
        baseline = certify(campaign.study.design(search.family, np.asarray(search.baseline.theta, float)),
                           campaign.study.certificate)
        assert cert.mu >= baseline.mu * (1 - 1e-9) and cert.r <= baseline.r * (1 + 1e-9)
        assert all(a <= b for a, b in zip(cert.ultimate.position_bound, baseline.ultimate.position_bound))


def test_a_quick_try_never_prints_nan_and_hands_over_a_design(no_weaker):
    _, result = no_weaker
    text = summary_table(result)
    assert "nan" not in text, text
    for outcome in result.families:
        assert outcome.best.design_file.is_file()
