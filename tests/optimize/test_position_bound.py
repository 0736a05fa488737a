"""A campaign may require the SDP ultimate bound (max_position_bound): parsed per joint, checked
on the finalists best first, the first that meets it exported (and re-checked, reported)."""
from __future__ import annotations

import re

import pytest

from gainbench.optimize.campaign import run_campaign
from gainbench.optimize.spec import load_campaign
from gainbench.optimize.store import Store
from gainbench.sim.errors import ConfigError

from support.campaign_files import small_campaign_text


def _linear_only(tmp_path, require: str, budget: int = 32, name: str = "c.toml", baseline: bool = True):
    text = small_campaign_text(budget)
    text = text[:text.index('[[family]]\nname = "paper_nonlinear"')] + require
    if not baseline:  # no baseline to keep: the finalists alone decide
        text = "\n".join(line for line in text.splitlines() if not line.startswith("baseline = "))
    path = tmp_path / name
    path.write_text(text)
    return load_campaign(path)


@pytest.mark.parametrize("value, expected", [("0.5", (0.5, 0.5)), ("[0.2, 0.4]", (0.2, 0.4))])
def test_max_position_bound_is_one_number_or_one_per_joint(tmp_path, value, expected):
    campaign = _linear_only(tmp_path, f"[family.require]\nmax_position_bound = {value}\n")
    assert campaign.families[0].requirement.max_position_bound == expected


@pytest.mark.parametrize("value", ["[0.2]", "[0.2, -0.1]", "0.0"])
def test_a_bad_max_position_bound_names_its_key(tmp_path, value):
    with pytest.raises(ConfigError, match=r"family\[1\]\.require\.max_position_bound"):
        _linear_only(tmp_path, f"[family.require]\nmax_position_bound = {value}\n")


@pytest.mark.slow
def test_finalists_are_tried_best_first_until_one_meets_the_bound(tmp_path):
    from gainbench.design.certificate import certify
    from gainbench.optimize.campaign import LEADERS

    campaign = _linear_only(tmp_path, "", name="free.toml")
    free = run_campaign(campaign, out=tmp_path / "free", workers=1)
    with Store(free.folder / Store.FILE, readonly=True) as store:
        ranked = store.ranked("linear_pd", LEADERS)  # the first finalists, best first
    study, family = campaign.study, campaign.families[0].family
    bounds = [certify(study.design(family, e.record.theta), study.certificate).ultimate for e in ranked]
    joint2 = [b.position_bound[1] if b.feasible and b.contains_initial_error else float("inf") for b in bounds]
    later = next((i for i in range(1, len(joint2)) if joint2[i] < min(joint2[:i])), None)
    if later is None:
        pytest.skip(f"no finalist after the first has a smaller SDP bound: {joint2}")
    limit = (joint2[later] + min(joint2[:later])) / 2  # the best fails it, finalist `later` meets it
    result = run_campaign(_linear_only(tmp_path, f"[family.require]\nmax_position_bound = [10.0, {limit!r}]\n",
                                       name="bound.toml", baseline=False), out=tmp_path / "bound", workers=1)
    chosen = result.best["linear_pd"]
    assert chosen.record.theta == ranked[later].record.theta
    assert chosen.certificate["meets_requirement"] and chosen.certificate["finalists_tried"] == later + 1
    assert chosen.certificate["ultimate_bound"]["position_bound"][1] <= limit

    impossible = run_campaign(_linear_only(tmp_path, "[family.require]\nmax_position_bound = 1e-6\n",
                                           name="impossible.toml"), out=tmp_path / "impossible", workers=1)
    cert = impossible.best["linear_pd"].certificate
    assert not cert["meets_requirement"] and impossible.best["linear_pd"].record.theta == ranked[0].record.theta
    assert any(re.search(r"SDP ultimate bound over max_position_bound|initial error", m)
               for m in cert["requirement_misses"])
