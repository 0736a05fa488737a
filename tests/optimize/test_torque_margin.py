"""[scenario] torque_margin: searched designs keep a fraction of each limit free, baselines are held
to the limits within the tolerance, and an infeasible candidate says which limit and by how much."""
from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from gainbench.optimize.evaluate import Evaluator, infeasible_reasons
from gainbench.optimize.spec import load_campaign
from gainbench.sim.errors import ConfigError
from gainbench.sim.scenario import Scenario

from support.campaign_files import small_campaign_text


@pytest.fixture(scope="module")
def campaign(tmp_path_factory):
    path = tmp_path_factory.mktemp("c") / "small.toml"
    path.write_text(small_campaign_text().replace("torque_tolerance = 0.0005", "torque_tolerance = 0.0005\n"
                                                                                "torque_margin = 0.1"))
    return load_campaign(path)


def test_allowed_torque_is_the_one_rule_for_given_and_searched_designs():
    sc = Scenario(torque_limits=(200.0, 80.0), torque_tolerance=0.001, torque_margin=0.25)
    assert sc.allowed_torque() == pytest.approx((200.2, 80.08))
    assert sc.allowed_torque(searched=True) == pytest.approx((150.0, 60.0))
    assert Scenario().allowed_torque(searched=True) is None


@pytest.mark.parametrize("margin", [1.0, 1.5, -0.1])
def test_a_margin_outside_zero_to_one_is_refused_by_name(margin):
    with pytest.raises(ConfigError, match="scenario.torque_margin"):
        Scenario(torque_limits=(1.0,), torque_margin=margin)


def test_the_campaign_file_key_reaches_the_scenario(campaign):
    assert campaign.study.scenario.torque_margin == 0.1


def test_searched_designs_keep_the_margin_free_and_say_which_joint_missed(campaign):
    search = campaign.family("linear_pd")
    base = np.asarray(search.baseline.theta, float)
    searched = Evaluator(campaign.study, search, campaign.objective).evaluate([base])[0]
    as_baseline = Evaluator(campaign.study, search, campaign.objective, baseline=True).evaluate([base])[0]
    assert as_baseline.feasible and infeasible_reasons(as_baseline) == ()
    assert not searched.feasible and searched.metrics["torque_allowed"] == pytest.approx([180.0, 72.0])
    reasons = infeasible_reasons(searched)
    peak1 = searched.metrics["peak_torque"][0]
    assert any(r.startswith("joint 1: peak torque") and "180 N m allowed" in r and "(the limit 200 N m less its 10 % torque_margin)" in r
               and f"by {peak1 - 180:.3g} N m" in r for r in reasons), reasons
    # a gentler design keeps 10 % free on both joints and is feasible
    gentle = Evaluator(campaign.study, search, campaign.objective).evaluate([base * np.array([0.5, 0.5, 1, 1])])[0]
    assert gentle.feasible
    assert all(p <= 0.9 * limit for p, limit in zip(gentle.metrics["peak_torque"], (200.0, 80.0)))


def test_the_reasons_name_an_uncertified_candidate_s_failing_condition(campaign):
    search = campaign.family("paper_nonlinear")
    weak = np.asarray(search.baseline.theta, float).copy()
    weak[5] = 1.0  # kd_num of joint 2: k_d1 far below delta_C
    record = Evaluator(campaign.study, search, campaign.objective).evaluate([weak])[0]
    assert record.status == "uncertified"
    assert any("condition" in r and "fails" in r for r in infeasible_reasons(record)), infeasible_reasons(record)


def test_the_margin_does_not_enter_the_model_bounds(campaign):
    from gainbench.design.model_bounds import model_bounds

    spec = campaign.study.certificate
    study = campaign.study
    args = (study.robot, study.trajectory)
    with_margin = model_bounds(*args, study.scenario, spec.uncertainty, spec.mode, spec.tolerance, spec.refine_cells)
    without = model_bounds(*args, replace(study.scenario, torque_margin=0.0), spec.uncertainty, spec.mode,
                           spec.tolerance, spec.refine_cells)
    assert with_margin == without
