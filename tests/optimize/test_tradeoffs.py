"""A best design against its baseline on every axis: the words of a comparison, the flags on the
axes where the best is worse, the warnings, gains on their search bounds and baselines named by
their file."""
from __future__ import annotations

import re
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from gainbench.optimize.campaign import run_campaign
from gainbench.optimize.evaluate import Evaluation
from gainbench.optimize.results import summary_table
from gainbench.optimize.spec import load_campaign
from gainbench.optimize.tradeoffs import (Standing, baseline_label, compare_standings, compared_with, direction,
                                          family_tradeoffs, gains_on_bounds, is_paper_study, say_change,
                                          tradeoff_lines)
from support.campaign_files import small_campaign_text

ROOT = Path(__file__).resolve().parents[2]
NEGATIVE = re.compile(r"-\d+(\.\d+)? ?%|% lower|-\d+(\.\d+)? x")


# -- the words ------------------------------------------------------------------------------

def test_a_comparison_reads_the_way_people_say_it():
    assert say_change(8.0, 1.0) == "8.0 x worse"
    assert say_change(0.887, 1.0) == "11.3 % better"
    assert say_change(1.2, 1.0) == "20.0 % worse"
    assert say_change(1.0, 1.0001) == "equal"
    assert say_change(3.0, 1.0, higher_is_better=True) == "3.0 x better"
    assert say_change(0.9, 1.0, higher_is_better=True) == "10.0 % worse"
    assert say_change(1.0, 8.0) == "8.0 x better"
    assert say_change(None, 1.0) == "not known"
    assert say_change(float("inf"), 928.0) == "worse"
    assert direction(0.0, 0.0) == "equal" and direction(1.0, 0.0) == "worse"
    assert compared_with(2.4, 1.0, "baseline a.toml") == "2.4 x worse than baseline a.toml"
    assert compared_with(1.0, 1.0, "baseline a.toml") == "equal to baseline a.toml"


def test_no_comparison_is_ever_a_negative_number():
    values = np.geomspace(1e-4, 1e4, 23)
    for a in values:
        for b in values:
            for higher in (False, True):
                words = say_change(float(a), float(b), higher)
                assert not NEGATIVE.search(words) and ("-" not in words), (a, b, words)
                assert words == "equal" or words.endswith(("better", "worse")), words


def test_a_ur5_like_comparison_says_8_x_worse_and_no_negative_lower():
    """The UR5 campaign's summary read "ISE -697.6 % lower" for a design 8 times worse."""
    nonlinear = Standing(8.0, (0.04, 0.08), (100.0, 50.0), "proved", 0.01, 10.0)
    linear = Standing(1.0, (0.01, 0.02), (100.0, 50.0), "proved", 0.01, 10.0)
    axes = compare_standings(nonlinear, linear, (150.0, 150.0))
    objective = axes[0]
    assert objective.words == "8.0 x worse" and objective.worse
    assert axes[1].words == "4.0 x worse" and axes[1].worse
    text = "\n".join(a.words for a in axes)
    assert not NEGATIVE.search(text) and "lower" not in text


# -- every axis -----------------------------------------------------------------------------

def _sdp(bound, holds=True):
    if bound is None:
        return {"feasible": False, "position_bound": None, "contains_initial_error": False}
    return {"feasible": True, "position_bound": list(bound), "contains_initial_error": holds}


def test_every_axis_on_which_the_best_is_worse_is_flagged():
    """Better objective and mu, but a weaker verdict, a larger radius, an SDP bound larger on one
    joint and a set that no longer holds q~(0): those four are flagged, and certified."""
    best = Standing(0.9, (0.03, 0.02), (150.0, 79.8), "conditional", 2e-4, 2.5e4, _sdp((0.53, 0.1), holds=False))
    base = Standing(1.0, (0.03, 0.02), (200.0, 80.0), "proved", 1e-4, 928.0, _sdp((0.0936, 0.215)))
    axes = {a.name: a for a in compare_standings(best, base, (200.0, 80.0))}
    worse = {name for name, a in axes.items() if a.worse}
    assert worse == {"verdict", "r", "SDP bound |q~_i|, rad", "q~(0) reaches the SDP set"}
    assert all(axes[name].certified for name in worse)
    assert axes["objective"].words == "10.0 % better"
    assert axes["mu, 1/s"].words == "2.0 x better"
    assert axes["SDP bound |q~_i|, rad"].words == "5.7 x worse (joint 1)"
    assert axes["tail error, rad"].verdict == "equal"
    assert axes["peak torque, N m (% of 200, 80)"].best == "150, 79.8 (75, 100 %)"


def test_an_sdp_bound_not_proved_is_worse_than_a_proved_one():
    best = Standing(0.5, (0.03,), (1.0,), "conditional", 1.0, 1.0, _sdp(None))
    base = Standing(0.6, (0.03,), (1.0,), "conditional", 1.0, 1.0, _sdp((0.014,)))
    bound = {a.name: a for a in compare_standings(best, base)}["SDP bound |q~_i|, rad"]
    assert bound.worse and bound.best == "not proved" and bound.baseline == "0.014"
    assert {a.name: a for a in compare_standings(base, best)}["SDP bound |q~_i|, rad"].verdict == "better"
    assert {a.name: a for a in compare_standings(best, best)}["SDP bound |q~_i|, rad"].verdict == "equal"


# -- the family: warnings, bounds, the baseline's name ---------------------------------------

@pytest.fixture(scope="module")
def small(tmp_path_factory):
    path = tmp_path_factory.mktemp("small") / "small.toml"
    path.write_text(small_campaign_text(48).replace("seeds = [1, 2]", "seeds = [1]"))
    return load_campaign(path)


def _record(theta, objective, tail=(0.03, 0.12), peak=(150.0, 70.0)):
    return Evaluation(tuple(float(x) for x in theta), objective, 0.0, True, "ok",
                      metrics={"tail": max(tail), "tail_max_error": list(tail), "peak_torque": list(peak)})


def _certificate(verdict="proved", mu=1e-3, r=900.0, bound=(0.1, 0.2)):
    return {"verdict": verdict, "theorem": {"mu": mu, "r": r}, "mu": mu, "r": r, "ultimate_bound": _sdp(bound)}


def test_a_best_worse_than_its_baseline_warns(small):
    search = small.family("linear_pd")
    theta = search.decode(np.full(search.dim, 0.5))[0]
    worse = family_tradeoffs(search, small.study, _record(theta, 2.0), _certificate(),
                             _record(search.baseline.theta, 1.0), _certificate())
    assert worse.baseline == "the paper's gains (paper_linear.toml)"
    (warning,) = worse.warnings
    assert warning.startswith("WARNING: best linear_pd is worse than the paper's gains (paper_linear.toml) on "
                              "objective")
    assert "2.0 x worse" in warning
    weaker = family_tradeoffs(search, small.study, _record(theta, 0.5), _certificate(bound=(0.3, 0.2)),
                              _record(search.baseline.theta, 1.0), _certificate())
    assert weaker.warnings[0].startswith("WARNING:") and "SDP bound" in weaker.warnings[0]
    tail_only = family_tradeoffs(search, small.study, _record(theta, 0.5, tail=(0.3, 0.12)), _certificate(),
                                 _record(search.baseline.theta, 1.0), _certificate())
    assert tail_only.warnings == ("note: best linear_pd is worse than the paper's gains (paper_linear.toml) on "
                                  "tail error, rad (2.5 x worse)",)
    better = family_tradeoffs(search, small.study, _record(theta, 0.5), _certificate(mu=2e-3),
                              _record(search.baseline.theta, 1.0), _certificate())
    assert better.warnings == () and better.worse == ()
    infeasible = replace(_record(search.baseline.theta, 1.0), feasible=False, violation=0.01)
    assert family_tradeoffs(search, small.study, _record(theta, 0.5), None, infeasible, None).baseline == \
        "the paper's gains (paper_linear.toml) (infeasible)"
    lines = tradeoff_lines(worse)
    assert lines[0] == "  best linear_pd against the paper's gains (paper_linear.toml), every axis:"
    assert any("WORSE: 2.0 x worse" in line for line in lines)


def test_a_gain_on_its_search_bound_is_flagged(small):
    search = small.family("linear_pd")  # kp, kd: log-scaled, kp in [1, 2000]
    inside = search.decode(np.full(search.dim, 0.5))[0]
    assert gains_on_bounds(search, inside) == ()
    unit = np.full(search.dim, 0.5)
    unit[1], unit[2] = 1.0, 0.0
    edge = search.decode(unit)[0]
    flagged = gains_on_bounds(search, edge)
    assert flagged == (f"kp[2] = {search.upper[1]:.4g} on its upper search bound {search.upper[1]:.4g}",
                       f"kd[1] = {search.lower[2]:.4g} on its lower search bound {search.lower[2]:.4g}")
    assert gains_on_bounds(search, search.decode(np.where(unit == 1.0, 0.99, 0.5))[0]) == ()
    comparison = family_tradeoffs(search, small.study, _record(edge, 0.5), _certificate(),
                                  _record(search.baseline.theta, 1.0), _certificate())
    assert comparison.warnings == ("WARNING: best linear_pd has gains on their search bounds ([family.bounds]): "
                                   + "; ".join(flagged),)


def test_the_paper_s_gains_only_when_they_are_the_paper_s(small, tmp_path):
    assert is_paper_study(small.study)
    for search, file in zip(small.families, ("paper_linear.toml", "paper_nonlinear.toml")):
        assert baseline_label(search, small.study) == f"the paper's gains ({file})"
    search = small.family("linear_pd")
    edited = np.array(search.baseline.theta) * 1.01  # not the published digits
    assert baseline_label(search, small.study, edited) == "baseline paper_linear.toml"
    other = replace(small.study, tables={**small.study.tables, "trajectory": {"kind": "sinusoids"}})
    assert baseline_label(search, other) == "baseline paper_linear.toml"
    assert baseline_label(replace(search, baseline_file=None), small.study) == "no baseline"


THREE_LINK = """
budget = 16
seeds = [1]
"""


def test_a_user_s_three_link_baseline_is_named_by_its_file(tmp_path):
    """A user's own campaign: its baseline is its file, never "the paper's gains"."""
    design = (ROOT / "examples" / "three_link_linear.toml").read_text()
    text = design.split("[controller]")[0].replace('name = "three_link_linear"', 'name = "mine"' + THREE_LINK)
    (tmp_path / "my_baseline.toml").write_text(design)
    path = tmp_path / "mine.toml"
    path.write_text(text + '\n[[family]]\nname = "linear_pd"\nbaseline = "my_baseline.toml"\n')
    campaign = load_campaign(path)
    search = campaign.family("linear_pd")
    assert search.baseline_file == "my_baseline.toml" and not is_paper_study(campaign.study)
    assert baseline_label(search, campaign.study) == "baseline my_baseline.toml"
    comparison = family_tradeoffs(search, campaign.study, _record(search.baseline.theta, 27.0, peak=(1, 1, 1),
                                                                  tail=(1, 1, 1)), None,
                                  _record(search.baseline.theta, 1.0, peak=(1, 1, 1), tail=(1, 1, 1)), None)
    assert comparison.warnings[0].startswith("WARNING: best linear_pd is worse than baseline my_baseline.toml on "
                                             "objective (27.0 x worse)")
    assert all("paper" not in line for line in tradeoff_lines(comparison))


# -- a campaign's summary -------------------------------------------------------------------

@pytest.fixture(scope="module")
def tiny(small, tmp_path_factory):
    """48 evaluations on the paper's arm: the best linear design found is worse than the paper's."""
    return run_campaign(small, out=tmp_path_factory.mktemp("tiny") / "out", workers=1, progress=False)


def test_a_campaign_whose_best_is_worse_than_its_baseline_warns(tiny):
    text = summary_table(tiny)
    assert "best searched linear_pd against the paper's gains (paper_linear.toml), every axis:" in text
    warning = next(line for line in text.splitlines() if line.startswith("WARNING: the search found no design"))
    assert ("better than the paper's gains (paper_linear.toml) under the requirement; best searched linear_pd is "
            "worse on objective" in warning and warning.endswith("the baseline is exported instead"))
    for axis in ("objective", "tail error, rad", "peak torque, N m", "verdict", "mu, 1/s", "r ",
                 "SDP bound |q~_i|, rad", "q~(0) reaches the SDP set"):
        assert f"    {axis}" in text, axis
    assert not NEGATIVE.search(text)


def test_a_ur5_like_summary_prints_no_negative_lower(tiny):
    """The baseline scoring 8 times better than the best: "8.0 x worse", never "-697.6 %"."""
    linear = tiny.outcome("linear_pd")
    linear = replace(linear, best=replace(linear.best, kept_baseline=""))  # its best searched design exported
    base = replace(linear.baseline, objective=linear.best.record.objective / 8)
    shown = replace(tiny, families=tuple(replace(linear, baseline=base) if f.name == "linear_pd" else f
                                         for f in tiny.families))
    text = summary_table(shown)
    assert f"8.0 x worse than the paper's gains (paper_linear.toml) ({base.objective:.5g})" in text
    assert not NEGATIVE.search(text) and "lower" not in text


def test_a_summary_outside_the_paper_s_study_never_says_the_paper_s_gains(tiny):
    study = replace(tiny.campaign.study, tables={**tiny.campaign.study.tables, "trajectory": {"kind": "sinusoids"}})
    text = summary_table(replace(tiny, campaign=replace(tiny.campaign, study=study)))
    assert "paper's" not in text and "baseline paper_linear.toml" in text
