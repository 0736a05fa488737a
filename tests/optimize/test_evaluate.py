"""Candidates are certified before they are simulated, and ranked feasibility first."""
from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from gainbench.optimize.evaluate import NON_FINITE_VIOLATION, Evaluation, Evaluator
from gainbench.optimize.spec import Objective, load_campaign


@pytest.fixture(scope="module")
def campaign(tmp_path_factory):
    from support.campaign_files import small_campaign_text
    path = tmp_path_factory.mktemp("c") / "small.toml"
    path.write_text(small_campaign_text())
    return load_campaign(path)


def _evaluator(campaign, family="paper_nonlinear", objective=None, baseline=True):
    """By default judged as a baseline (the paper's printed gains need the file's torque tolerance)."""
    return Evaluator(campaign.study, campaign.family(family), objective or campaign.objective, baseline=baseline)


def test_fitness_ranks_feasible_first_then_by_violation():
    feasible = [Evaluation((0,), obj, 0.0, True, "ok") for obj in (0.1, 5.0, 1e6)]
    infeasible = [Evaluation((0,), math.inf, v, False, "uncertified") for v in (1e-9, 0.5, 30.0)]
    fitness = [r.fitness for r in feasible + infeasible]
    assert fitness == sorted(fitness)
    assert max(r.fitness for r in feasible) < 1.0 < min(r.fitness for r in infeasible)


def test_uncertifiable_candidates_are_never_simulated(campaign, monkeypatch):
    ev = _evaluator(campaign)
    base = np.array(campaign.family("paper_nonlinear").baseline.theta)
    weak = base.copy()
    weak[5] = 1.0  # kd_num of joint 2: k_d1 = 1/2.89 < delta_C
    simulated = []
    real = ev.simulator.run_batch
    monkeypatch.setattr(ev.simulator, "run_batch", lambda th, p, **kw: simulated.append(len(th)) or real(th, p, **kw))
    good, bad = ev.evaluate([base, weak])
    assert good.feasible and good.status == "ok" and math.isfinite(good.objective)
    assert bad.status == "uncertified" and not bad.feasible and bad.violation > 0 and bad.metrics == {}
    assert bad.constraints["kd_over_delta_C"] < 0
    assert simulated == [1]  # only the certified one went to the simulator


def test_caps_and_torque_limits_are_constraints(campaign):
    ev = _evaluator(campaign)
    base = np.array(campaign.family("paper_nonlinear").baseline.theta)
    stiff = base.copy()
    stiff[2] = 0.05  # kp_off of joint 1: k_p11^M = 194.2/0.05 > the 1000 cap
    strong = base.copy()
    strong[0] = 199.0  # kp_num of joint 1: k_p11^M = 995 is within its cap, the t = 0 torque is not
    over, loud = ev.evaluate([stiff, strong])
    assert over.status == "over_cap" and over.constraints["kp_cap"] < 0 and not over.feasible
    assert loud.status == "ok" and not loud.feasible and loud.constraints["torque"] < 0
    assert loud.metrics["peak_torque"][0] > 200


def test_robust_worst_case_is_no_better_than_nominal(campaign):
    base = campaign.family("linear_pd").baseline.theta
    nominal = _evaluator(campaign, "linear_pd").evaluate([base])[0]
    worst = _evaluator(campaign, "linear_pd", Objective("ise", {}, "worst", (0.0, 0.5, 1.0))).evaluate([base])[0]
    mean = _evaluator(campaign, "linear_pd", Objective("ise", {}, "mean", (0.0, 0.5, 1.0))).evaluate([base])[0]
    assert worst.objective >= nominal.objective - 1e-12 and mean.objective <= worst.objective
    assert worst.metrics["payloads"] == [0.0, 0.5, 1.0]


def test_a_diverging_candidate_is_infeasible_not_a_crash(campaign):
    # a certified design cannot diverge, but a too-coarse integration step can: RK4 at 0.1 s
    study = replace(campaign.study, scenario=replace(campaign.study.scenario, dt=0.1))
    ev = Evaluator(study, campaign.family("paper_nonlinear"), campaign.objective)
    record = ev.evaluate([campaign.family("paper_nonlinear").baseline.theta])[0]
    assert record.status == "diverged" and not record.feasible and record.violation >= 1.0
    assert math.isinf(record.objective)


def test_a_damping_margin_keeps_designs_off_the_stability_boundary(campaign):
    from dataclasses import replace as dc_replace

    base = np.array(campaign.family("linear_pd").baseline.theta)
    edge = base.copy()
    edge[3] = 2.25  # kd of joint 2 just above delta_C = 2.22
    plain = _evaluator(campaign, "linear_pd").evaluate([edge])[0]
    study = dc_replace(campaign.study, certificate=dc_replace(campaign.study.certificate, kd_margin=1.0))
    strict = Evaluator(study, campaign.family("linear_pd"), campaign.objective).evaluate([edge])[0]
    assert plain.status == "ok"
    assert strict.status == "uncertified" and strict.constraints["kd_over_delta_C"] == pytest.approx(2.25 - 2.2215 - 1.0, abs=1e-3)


def test_the_torque_tolerance_is_for_baselines_only(campaign):
    """The paper's gains put the t = 0 torque 0.01-0.05 % over the limits (rounded digits): as a
    baseline they count; a searched design must meet the limits exactly."""
    base = campaign.family("paper_nonlinear").baseline.theta
    as_baseline = _evaluator(campaign).evaluate([base])[0]
    as_candidate = _evaluator(campaign, baseline=False).evaluate([base])[0]
    assert as_baseline.feasible and not as_candidate.feasible
    assert as_candidate.constraints["torque"] < 0 and max(as_candidate.metrics["peak_torque"]) > 200.0


def test_a_certificate_requirement_is_a_screening_constraint(campaign):
    from gainbench.design.certificate import Requirement, certify

    search = campaign.family("linear_pd")
    base = np.array(search.baseline.theta)
    paper = certify(campaign.study.design(search.family, base), campaign.study.certificate)
    edge = base.copy()
    edge[3] = 2.3  # kd of joint 2 just above delta_C: a tiny rate mu
    required = Requirement.as_strong_as(paper)
    judge = Evaluator(campaign.study, search, campaign.objective, requirement=required, baseline=True)
    ok, weak = judge.evaluate([base * [1, 1, 1.01, 1.01], edge])
    assert ok.constraints["requirement"] == 0 and ok.constraints["rate_mu"] >= paper.mu
    assert weak.status == "uncertified" and weak.constraints["requirement"] < 0 and weak.metrics == {}
    relative = Evaluator(campaign.study, search, campaign.objective, requirement=Requirement(damping_margin=2.0))
    assert relative.evaluate([edge])[0].constraints["damping_margin"] < 0


@pytest.mark.parametrize("bad", [-3.0, math.nan, math.inf, 1e308])
def test_non_finite_numbers_make_a_finite_ordered_infeasible_record(campaign, bad):
    """A parameter no parser would pass (a negative velocity softening gives NaN margins, an
    overflowing numerator infinite bounds): the record stays storable and ranks below every
    candidate whose miss was measured."""
    ev = _evaluator(campaign, baseline=False)
    family = campaign.family("paper_nonlinear")
    theta = np.array(family.baseline.theta, float)
    theta[-1] = bad  # the last entry: kd_vel of joint 2
    record = ev.evaluate([theta])[0]
    assert math.isfinite(record.fitness) and math.isfinite(record.violation)
    assert not record.feasible and record.status != "ok"

    def finite_or_none(value):
        if isinstance(value, dict):
            return all(finite_or_none(v) for v in value.values())
        if isinstance(value, list):
            return all(finite_or_none(v) for v in value)
        return value is None or isinstance(value, str) or math.isfinite(value)
    assert finite_or_none(record.constraints) and finite_or_none(record.metrics)
    measured = ev.evaluate([np.array(family.baseline.theta, float) * [1, 1, 1, 1, 0.01, 0.01, 1, 1, 1, 1]])[0]
    assert measured.status == "uncertified" and measured.violation < NON_FINITE_VIOLATION
    if record.violation == NON_FINITE_VIOLATION:
        assert measured.fitness < record.fitness
