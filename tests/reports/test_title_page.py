"""The title page and `gainbench compare` show each design against its baseline on every axis,
flag the axes where it is worse, and say comparisons the way people say them."""
from __future__ import annotations

import json
import re
from dataclasses import replace
from pathlib import Path

import pytest
from matplotlib.text import Text

from gainbench.cli import main
from gainbench.optimize.campaign import run_campaign
from gainbench.optimize.spec import load_campaign
from gainbench.reports.campaign_report import _title_page, _verdict
from support.campaign_files import small_campaign_text

ROOT = Path(__file__).resolve().parents[2]
NEGATIVE = re.compile(r"-\d+(\.\d+)? ?%|% lower|-\d+(\.\d+)? x")


def _texts(pages) -> str:
    """Every text of the pages, the tables' cells included."""
    texts = [t.get_text() for page in pages for t in page.figure.findobj(Text)]
    texts += [cell.get_text().get_text() for page in pages for ax in page.figure.axes for table in ax.tables
              for cell in table.get_celld().values()]
    return "\n".join(texts)


@pytest.fixture(scope="module")
def tiny(tmp_path_factory):
    """48 evaluations on the paper's arm: the best linear design is worse than the paper's, which
    the campaign therefore keeps as its exported design."""
    tmp = tmp_path_factory.mktemp("title")
    (tmp / "tiny.toml").write_text(small_campaign_text(48).replace("seeds = [1, 2]", "seeds = [1]"))
    return run_campaign(load_campaign(tmp / "tiny.toml"), out=tmp / "out", workers=1, progress=False)


def test_the_title_page_names_tail_error_and_the_sdp_bound(tiny):
    pages = _title_page(tiny)
    assert len(pages) == 1
    text = _texts(pages)
    for needle in ("Best against baseline, every axis",
                   "best searched linear_pd against the paper's gains (paper_linear.toml)",
                   "tail error, rad", "SDP bound |q~_i|, rad", "q~(0) reaches the SDP set", "mu, 1/s",
                   "peak torque, N m (% of 200, 80)", "verdict", "Warnings"):
        assert needle in text, needle
    assert "WORSE: " in text  # this tiny search's best is worse than the paper's gains
    assert ("WARNING: the search found no design better than the paper's gains (paper_linear.toml) under the "
            "requirement; best searched linear_pd is worse on objective") in " ".join(text.split())
    assert not NEGATIVE.search(text)


def test_a_ur5_like_verdict_says_8_x_worse_never_a_negative_lower(tiny):
    """The UR5 campaign's title page read "paper_nonlinear vs linear_pd: ISE -697.6 % lower"."""
    linear = tiny.outcome("linear_pd")
    linear = replace(linear, best=replace(linear.best, kept_baseline=""))  # its best searched design exported
    record = linear.best.record
    metrics = {**record.metrics, "ise": record.metrics["ise"] * 8, "tail": record.metrics["tail"] * 3}
    worse = replace(linear.best, family="paper_nonlinear",
                    stored=replace(linear.best.stored, record=replace(record, metrics=metrics)))
    nonlinear = replace(tiny.outcome("paper_nonlinear"), best=worse)
    lines = _verdict(replace(tiny, families=(linear, nonlinear)))
    assert "best paper_nonlinear against best linear_pd: ISE 8.0 x worse, tail error 3.0 x worse" in lines
    assert not any(NEGATIVE.search(line) or "lower" in line for line in lines)


def test_a_non_paper_title_page_never_says_the_paper_s_gains(tiny):
    study = replace(tiny.campaign.study, tables={**tiny.campaign.study.tables, "trajectory": {"kind": "sinusoids"}})
    text = _texts(_title_page(replace(tiny, campaign=replace(tiny.campaign, study=study))))
    assert "paper's gains" not in text and "best searched linear_pd against baseline paper_linear.toml" in text


def test_compare_shows_every_design_against_the_first_on_every_axis(capsys, tmp_path):
    files = [str(ROOT / "examples" / "paper_linear.toml"), str(ROOT / "examples" / "paper_nonlinear.toml")]
    assert main(["compare", *files]) == 0
    out = capsys.readouterr().out
    assert "paper_nonlinear against paper_linear, every axis:" in out
    # the validated transient proves the nonlinear design as the SDP proves the linear one (issue 23): the
    # trade-off left is Theorem 1's rate and radius
    for axis, words in (("ISE", "35.0 % better"), ("verdict", "equal"), ("q~(0) reaches the SDP set", "equal"),
                        ("SDP bound |q~_i|, rad", "6.7 x better (joint 1)")):
        assert re.search(rf"^{re.escape(axis)} .* {re.escape(words)}$", out, re.M), (axis, words)
    assert "paper_nonlinear is worse than paper_linear on: mu, 1/s; r" in out.splitlines()
    assert not NEGATIVE.search(out)
    assert main(["compare", *files, "--json"]) == 0
    first, second = json.loads(capsys.readouterr().out)["designs"]
    assert first["against"] is None
    assert second["against"]["design"] == "paper_linear"
    assert second["against"]["worse"] == ["mu, 1/s", "r"]
    assert [a["name"] for a in second["against"]["axes"]][:3] == ["ISE", "tail error, rad",
                                                                 "peak torque, N m (% of 200, 80)"]
