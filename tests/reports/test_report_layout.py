"""Issue 21, report layout: units in every table heading, every "-" cell explained under its
table, tail errors readable on log axes, waypoints as a table, robot-neutral wording outside the
paper's study, one colour per design in the report and in compare."""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from matplotlib.colors import to_hex
from matplotlib.table import Table
from matplotlib.text import Text

from gainbench.optimize.campaign import run_campaign
from gainbench.optimize.results import load_results
from gainbench.optimize.spec import load_campaign
from gainbench.reports.analysis import comparison_rows
from gainbench.reports.campaign_report import report_colours, report_pages, waypoint_table
from gainbench.reports.compare import compare_views, comparison_pages, design_roles
from gainbench.reports.figures import figure1, role_colours
from gainbench.optimize.tradeoffs import baseline_label, is_paper_study
from gainbench.reports.layout import DASH, dash_notes, section, section_pages

from support.campaign_files import small_campaign_text  # noqa: E402

ROOT = Path(__file__).resolve().parents[2]
WAYPOINTS = """[trajectory]
kind = "waypoints"
times = [0.0, 0.8, 1.6]
points = [[0.0, 0.0], [0.4, -0.3], [0.2, 0.25]]
"""
UNITLESS = {"design", "family", "parameter", "unit", "bounds", "scope", "times", "verdict", "scenario", "status",
            "feasible", "limits", "certificate", "SDP invariant set", "region invariant", "waypoint", "seed",
            "evaluations", "torque-limit factor", "best found", "paper", "baseline",
            "axis", "best", "the best is"}
"""Headings that name things rather than quantities (the gains' "unit" column carries theirs; the
title page's axis table carries each axis's unit in its name)."""


def _campaign(tmp, text: str, name: str):
    path = tmp / f"{name}.toml"
    path.write_text(text)
    return run_campaign(load_campaign(path), out=tmp / name, workers=1, progress=False).folder


@pytest.fixture(scope="module")
def paper_run(tmp_path_factory):
    """The paper's study (its robot on the paper trajectory), a small budget."""
    return _campaign(tmp_path_factory.mktemp("paper"), small_campaign_text(16), "paper")


@pytest.fixture(scope="module")
def neutral_run(tmp_path_factory):
    """The same robot and baselines on a waypoint trajectory: not the paper's study."""
    text = small_campaign_text(16).replace('[trajectory]\nkind = "paper"\n', WAYPOINTS)
    assert WAYPOINTS in text
    return _campaign(tmp_path_factory.mktemp("neutral"), text, "neutral")


def _tables(pages):
    for page in pages:
        for table in page.figure.findobj(Table):
            cells = table.get_celld()
            n_rows = 1 + max(r for r, _ in cells)
            n_cols = 1 + max(c for _, c in cells)
            grid = [[cells[r, c].get_text().get_text() for c in range(n_cols)] for r in range(n_rows)]
            yield page, grid[0], grid[1:]


def _page_text(pages, name: str) -> str:
    return "\n".join(t.get_text() for p in pages if p.name == name for t in p.figure.findobj(Text))


def test_every_table_heading_of_a_quantity_carries_its_unit(paper_run, neutral_run):
    seen = 0
    for folder in (paper_run, neutral_run):
        for _, header, _ in _tables(report_pages(load_results(folder))):
            for heading in header:
                flat = " ".join(heading.split())
                base = flat.split(" (")[0]
                if base in UNITLESS or flat.startswith(("best found", "paper (", "baseline (")):
                    continue
                seen += 1
                assert "[" in flat and flat.endswith("]") or "] (" in flat, flat
    assert seen > 20


def test_every_dash_cell_is_explained_under_its_table(paper_run, neutral_run):
    explained = 0
    for folder in (paper_run, neutral_run):
        pages = report_pages(load_results(folder))
        for page, header, rows in _tables(pages):
            text = " ".join(_page_text(pages, page.name).split())  # notes wrap onto indented lines
            for i, heading in enumerate(header):
                if any(row[i] == DASH for row in rows):
                    assert f"under {' '.join(heading.split())}, " in text, (page.name, heading)
                    explained += 1
    assert explained >= 3  # the tight mode has no SDP bound; the neutral run's baselines have none there either


def test_dash_notes_name_only_the_columns_with_a_dash():
    assert dash_notes(["a", "b [s]", "c"], [["1", "-", "2"], ["-", "3", "4"]], {"a": "none found"}) == [
        "'-' cells: under a, none found; under b [s], not computed."]
    assert dash_notes(["a"], [["1"]], {}) == []
    pages = section_pages("x", "X", [section("s", ["a"], [["-"]], dashes={"a": "no feasible design"})])
    assert "under a, no feasible design" in _page_text(pages, "x")


def test_a_non_paper_report_uses_neutral_words_and_names_its_baselines(neutral_run, paper_run):
    neutral = load_results(neutral_run)
    assert not is_paper_study(neutral.campaign.study) and is_paper_study(load_results(paper_run).campaign.study)
    pages = report_pages(neutral)
    text = "\n".join(t.get_text() for p in pages if p.name != "title" for t in p.figure.findobj(Text))
    for phrase in ("paper's Figure 1", "published gains", "paper's gains", "paper's linear_pd"):
        assert phrase not in text, phrase
    assert "Tracking performance" in text and "baseline paper_linear.toml" in text
    assert "baseline paper_nonlinear.toml" in text
    paper_text = "\n".join(t.get_text() for p in report_pages(load_results(paper_run)) for t in p.figure.findobj(Text))
    assert ("Tracking performance (the paper's Figure 1)" in paper_text
            and "the paper's gains (paper_linear.toml)" in paper_text)
    assert "the paper's published gains" in paper_text


def test_baseline_label_is_the_paper_s_only_for_the_paper_s_study(neutral_run, paper_run):
    for folder, expected in ((neutral_run, "baseline paper_linear.toml"),
                             (paper_run, "the paper's gains (paper_linear.toml)")):
        data = load_results(folder)
        assert baseline_label(data.campaign.families[0], data.campaign.study, data.families[0].baseline.theta) == expected
    campaign = load_campaign(Path(neutral_run).parent / "neutral.toml")  # baselines loaded from their files
    assert baseline_label(campaign.families[1], campaign.study) == "baseline paper_nonlinear.toml"


def test_waypoints_are_a_table_with_a_column_per_joint(neutral_run):
    columns, rows = waypoint_table({"kind": "waypoints", "times": [0.0, 0.8, 1.6],
                                    "points": [[0.0, 0.0], [0.4, -0.3], [0.2, 0.25]]})
    assert columns == ["waypoint", "t [s]", "q_d,1 [rad]", "q_d,2 [rad]"]
    assert rows == [["1", "0", "0", "0"], ["2", "0.8", "0.4", "-0.3"], ["3", "1.6", "0.2", "0.25"]]
    assert waypoint_table({"kind": "paper"}) is None
    pages = report_pages(load_results(neutral_run))
    setup = [g for p, g, _ in _tables(pages) if p.name == "setup"]
    assert ["waypoint", "t [s]", "q_d,1 [rad]", "q_d,2 [rad]"] in setup
    assert "points = " not in _page_text(pages, "setup")  # no raw list dump


def test_error_panels_are_logarithmic_and_show_the_tail_and_sdp_bounds(paper_run):
    data = load_results(paper_run)
    figure = next(p.figure for p in report_pages(data) if p.name == "figure1")
    errors = [ax for ax in figure.axes if "error" in ax.get_title() and "norm" not in ax.get_title()]
    assert len(errors) == 2 and all(ax.get_yscale() == "log" for ax in errors)
    labels = [t.get_text() for legend in figure.legends for t in legend.get_texts()]
    assert "SDP ultimate bound on |q~i|" in labels  # the paper's linear gains have one
    for ax in errors:
        low, high = ax.get_ylim()
        tails = [seg[0][1] for coll in ax.collections for seg in coll.get_segments()]
        assert tails and all(low < y < high for y in tails)  # every tail bound inside the axis, not flattened
        assert low < 0.5 * min(tails)


def test_figure1_draws_an_sdp_bound_where_given():
    from gainbench.reports.analysis import Views
    from gainbench.design.files import load_design

    design = load_design(ROOT / "examples" / "paper_linear.toml")
    view = Views(design.robot, design.trajectory, design.scenario).view("d", design.family, design.theta,
                                                                          sweep_points=1)
    plain = figure1([("d", view.series)])
    drawn = figure1([("d", view.series)], sdp_bounds={"d": [0.3, 0.2]})
    dashdot = lambda fig: sorted(round(line.get_ydata()[0], 3) for ax in fig.axes for line in ax.get_lines()  # noqa: E731
                                 if line.get_linestyle() == "-.")
    assert dashdot(plain) == [] and dashdot(drawn) == [0.2, 0.3]


def test_role_colours_give_a_design_one_colour_whatever_else_is_shown():
    full = role_colours([("b1", "linear_pd", "best"), ("p1", "linear_pd", "baseline"),
                         ("b2", "paper_nonlinear", "best"), ("p2", "paper_nonlinear", "baseline")])
    assert len(set(full.values())) == 4
    alone = role_colours([("x", "paper_nonlinear", "baseline"), ("y", "linear_pd", "best")])
    assert alone == {"x": full["p2"], "y": full["b1"]}
    two = role_colours([("p", "linear_pd", "baseline"), ("q", "linear_pd", "baseline")])
    assert two["p"] == full["p1"] and two["q"] != two["p"]


def _legend_colours(fig) -> dict[str, str]:
    return {text.get_text(): to_hex(handle.get_color()) for legend in fig.legends
            for handle, text in zip(legend.legend_handles, legend.get_texts()) if hasattr(handle, "get_color")}


def test_the_same_design_has_the_same_colour_in_the_report_and_in_compare(paper_run):
    data = load_results(paper_run)
    colours = report_colours(data)
    exported = Path(paper_run) / "best_linear_pd.toml"
    assert exported.exists()
    paths = [str(exported), str(ROOT / "examples" / "paper_linear.toml")]
    views, first = compare_views(paths)
    assert design_roles(paths, views) == ["best", "baseline"]
    pages = comparison_pages(views, comparison_rows(views), first, paths)
    report = _legend_colours(next(p.figure for p in report_pages(data) if p.name == "figure1"))
    for page in (p for p in pages if p.name in ("figure1", "robustness")):
        compare = _legend_colours(page.figure)
        assert compare[views[0].label] == colours["best linear_pd"] == report["best linear_pd"]
        paper = "the paper's gains (paper_linear.toml)"
        assert compare["paper_linear"] == colours[paper] == report[paper]
    assert colours["best linear_pd"] != colours["the paper's gains (paper_linear.toml)"]
    assert np.unique(list(colours.values())).size == len(colours)
