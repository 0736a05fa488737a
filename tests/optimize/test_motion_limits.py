"""Campaigns require the limits beyond torque as they require torque limits: a candidate whose run
passes a velocity, torque-rate or position limit of the scenario is infeasible, by its relative
miss, and says which joint in words; a campaign that requires none compiles none of them and
keeps its configuration hash."""
from __future__ import annotations

import json
import math

import numpy as np
import pytest

from gainbench.optimize.evaluate import Evaluator, infeasible_reasons, motion_violation
from gainbench.optimize.spec import load_campaign
from gainbench.sim.errors import ConfigError

from support.campaign_files import small_campaign_text

LIMITS = "torque_tolerance = 0.0005\nvelocity_limits = [{v1}, {v2}]\ntorque_rate_limit = [{r1}, {r2}]\n" \
         "position_limits = [[-1.0, {p1}], [-1.0, 4.0]]"


def _campaign(tmp_path, **limits):
    values = dict(v1=100.0, v2=100.0, r1=1e6, r2=1e6, p1=4.0) | limits
    path = tmp_path / "limits.toml"
    path.write_text(small_campaign_text().replace("torque_tolerance = 0.0005", LIMITS.format(**values)))
    return load_campaign(path)


def _judge(campaign, baseline: bool = True):
    search = campaign.family("linear_pd")
    evaluator = Evaluator(campaign.study, search, campaign.objective, baseline=baseline)
    return evaluator, evaluator.evaluate([np.asarray(search.baseline.theta, float)])[0]


@pytest.fixture(scope="module")
def loose(tmp_path_factory):
    """The small campaign with limits its baseline holds: its peaks, to set tight limits from."""
    return _judge(_campaign(tmp_path_factory.mktemp("loose")))


def test_the_keys_reach_the_study_and_the_compiled_metrics(loose):
    evaluator, record = loose
    sc = evaluator.study.scenario
    assert sc.velocity_limits == (100.0, 100.0) and sc.torque_rate_limit == (1e6, 1e6)
    assert sc.position_limits == ((-1.0, 4.0), (-1.0, 4.0))
    assert evaluator.metrics == ("ise", "peak", "tail", "velocity", "torque_rate", "position")
    assert record.feasible and infeasible_reasons(record) == ()
    assert record.constraints["velocity"] == record.constraints["torque_rate"] == record.constraints["position"] == 0
    assert len(record.metrics["peak_velocity"]) == 2 and record.metrics["first_excursion"] is None
    assert record.metrics["position_lower"] == [-1.0, -1.0] and record.metrics["position_upper"] == [4.0, 4.0]
    # what the store keeps: numbers, or flat lists of numbers (null where not finite)
    assert all(v is None or isinstance(v, (int, float)) or all(x is None or isinstance(x, (int, float)) for x in v)
               for v in record.metrics.values())
    json.dumps(record.metrics, allow_nan=False)


def test_a_campaign_without_them_compiles_none_and_keeps_its_hash(tmp_path):
    path = tmp_path / "plain.toml"
    path.write_text(small_campaign_text())
    campaign = load_campaign(path)
    evaluator = Evaluator(campaign.study, campaign.family("linear_pd"), campaign.objective)
    assert evaluator.metrics == ("ise", "peak", "tail")
    canonical = json.loads(campaign.canonical)
    assert not {"velocity_limits", "torque_rate_limit", "position_limits"} & set(canonical["scenario"])


@pytest.mark.parametrize("which", ["velocity", "torque_rate", "position"])
def test_a_candidate_that_breaks_a_limit_is_infeasible_and_says_which_joint(tmp_path, loose, which):
    _, base = loose
    peak_v, peak_r = base.metrics["peak_velocity"], base.metrics["peak_torque_rate"]
    high = base.metrics["position_max"]
    tight = {"velocity": dict(v2=round(peak_v[1] / 1.25, 3)), "torque_rate": dict(r1=round(peak_r[0] / 1.5, 1)),
             "position": dict(p1=round(high[0] - 0.2, 3))}[which]
    evaluator, record = _judge(_campaign(tmp_path, **tight))
    assert not record.feasible and record.status == "ok"
    miss = -record.constraints[which]
    assert miss > 0 and record.violation == pytest.approx(miss)
    reasons = infeasible_reasons(record)
    if which == "velocity":
        limit = tight["v2"]
        assert miss == pytest.approx(peak_v[1] / limit - 1, rel=1e-9)
        assert f"joint 2 velocity {peak_v[1]:.4g} rad/s > {limit:.4g} rad/s by {miss * 100:.3g} %" in reasons, reasons
    elif which == "torque_rate":
        limit = tight["r1"]
        assert miss == pytest.approx(peak_r[0] / limit - 1, rel=1e-9)
        assert f"joint 1 torque rate {peak_r[0]:.4g} N m/s > {limit:.4g} N m/s by {miss * 100:.3g} %" in reasons
    else:
        upper = tight["p1"]
        assert miss == pytest.approx((high[0] - upper) / (upper + 1.0), rel=1e-9)  # over the range's width
        joint, at = record.metrics["first_excursion"]
        assert joint == 0 and 0 < at < 2.0
        assert any(r.startswith(f"joint 1 position {high[0]:.4g} rad > {upper:.4g} rad by")
                   and f"first out of its limits at t = {at:.4g} s" in r for r in reasons), reasons
    # the limits are held exactly: the torque tolerance (baselines) does not forgive them, nor does
    # a searched design get more (the torque margin does not tighten them)
    assert _judge(_campaign(tmp_path, **tight), baseline=False)[1].constraints[which] == pytest.approx(-miss)


def test_a_violation_is_the_relative_miss_summed_over_joints():
    metrics = {"peak_velocity": [3.0, 4.0], "velocity_limits": [2.0, 2.0],
               "peak_torque_rate": [None, 1.0], "torque_rate_limit": [1.0, 1.0],
               "position_min": [-2.0, 0.0], "position_max": [0.0, 0.0], "position_lower": [-1.0, None],
               "position_upper": [1.0, None]}
    miss = motion_violation(metrics)
    assert miss["velocity"] == pytest.approx(0.5 + 1.0)
    assert miss["torque_rate"] == math.inf  # an unknown peak proves nothing
    assert miss["position"] == pytest.approx(0.5)  # 1 rad past a 2 rad range; joint 2 has no limits
    assert motion_violation({"peak_torque": [1.0]}) == {}


def test_robot_limits_on_the_planar_arm_name_the_key(tmp_path):
    path = tmp_path / "robot.toml"
    path.write_text(small_campaign_text().replace("torque_tolerance = 0.0005",
                                                  'torque_tolerance = 0.0005\nvelocity_limits = "robot"'))
    with pytest.raises(ConfigError) as info:
        load_campaign(path)
    assert info.value.key == "scenario.velocity_limits"
