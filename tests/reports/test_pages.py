"""The report's pages: built without pyplot, picked by name, any number of joints, one colour
per design, legends for the bound and limit lines, rate ticks, every note, and no text on any
page overlapping another."""
from __future__ import annotations

import json
import subprocess
import sys
from itertools import combinations
from pathlib import Path
from types import SimpleNamespace
from unittest.mock import patch

import pytest
from matplotlib.legend import Legend
from matplotlib.table import Table
from matplotlib.text import Text

from gainbench.design.families import linear_pd
from gainbench.optimize.campaign import run_campaign
from gainbench.optimize.results import load_results
from gainbench.optimize.spec import load_campaign
from gainbench.reports.analysis import Views, comparison_rows
from gainbench.reports.campaign_report import gains_rows, report_colours, report_pages, robustness_page
from gainbench.reports.compare import compare_views, comparison_pages
from gainbench.reports.figures import design_colours, figure1
from gainbench.reports.layout import table_pages
from gainbench.sim.robot import Link, PayloadMount, RobotSpec
from gainbench.sim.scenario import Scenario
from gainbench.sim.trajectory import Quintic

from support.campaign_files import small_campaign_text  # noqa: E402

ROOT = Path(__file__).resolve().parents[2]
RATES = [1000.0, 500.0, 250.0, 125.0]
REALISM = f"""
[[check]]
name = "digital, noisy"
sampling = {{ rate = 250.0, delay = true }}
noise = {{ position_std = [1e-4, 1e-4], velocity_std = [1e-2, 1e-2], seed = 1 }}
friction = {{ viscous = [0.5, 0.3], coulomb = [1.0, 0.5], smooth_velocity = 0.01 }}

[sweep]
rates = {RATES}

[pareto]
torque_scales = [0.8]
budget = 8
"""


@pytest.fixture(scope="module")
def realism(tmp_path_factory):
    """A small campaign with a [[check]], a [sweep] of four rates and a [pareto] table."""
    tmp = tmp_path_factory.mktemp("realism")
    path = tmp / "realism.toml"
    path.write_text(small_campaign_text(24) + REALISM)
    return run_campaign(load_campaign(path), out=tmp / "out", workers=1, progress=False).folder


@pytest.fixture(scope="module")
def realism_pages(realism):
    data = load_results(realism)
    return data, report_pages(data)


@pytest.fixture(scope="module")
def three_link_views():
    """Two gain sets of a linear PD+ on a three-link arm (no certificate: the nominal payload)."""
    robot = RobotSpec(name="three", links=(Link(0.8, 2.0, 0.35, 0.12), Link(0.6, 1.5, 0.3, 0.05),
                                           Link(0.4, 0.7, 0.15, 0.01)), payload=PayloadMount(2, 0.4))
    family = linear_pd(3)
    scenario = Scenario(horizon=1.0, dt=1e-3, payload=0.8, payload_nominal=0.3, torque_limits=(150.0, 60.0, 20.0))
    builder = Views(robot, Quintic((0.0, 0.0, 0.0), (1.0, -0.5, 0.8), duration=0.8), scenario)
    stiff = family.theta({"kp": [400.0, 200.0, 80.0], "kd": [60.0, 30.0, 10.0]})
    soft = family.theta({"kp": [100.0, 50.0, 20.0], "kd": [20.0, 10.0, 4.0]})
    return [builder.view("stiff", family, stiff, sweep_points=2), builder.view("soft", family, soft, sweep_points=2)]


# -- what a page draws ----------------------------------------------------------------------

def _drawn(fig) -> tuple[list[Text], object]:
    """Every text artist the figure actually draws (visible, non-empty), and the renderer."""
    drawn, original = [], Text.draw

    def record(self, renderer):
        original(self, renderer)
        if self.get_visible() and self.get_text().strip():
            drawn.append(self)

    with patch.object(Text, "draw", record):
        fig.canvas.draw()
    return drawn, fig.canvas.get_renderer()


def _boxes(fig) -> list[tuple[str, object, str, bool]]:
    """(what, window extent, group, is a whole table) of every drawn text, legend and table.
    Texts of one legend are represented by the legend's box; cells of one table share a group."""
    texts, renderer = _drawn(fig)
    group = {}
    boxes = []
    for i, legend in enumerate(fig.findobj(Legend)):
        for t in [*legend.get_texts(), legend.get_title()]:
            group[id(t)] = None
        boxes.append((f"legend {i}", legend.get_window_extent(renderer), f"legend {i}", True))
    for i, table in enumerate(fig.findobj(Table)):
        for cell in table.get_celld().values():
            group[id(cell.get_text())] = f"table {i}"
        boxes.append((f"table {i}", table.get_window_extent(renderer), f"table {i}", True))
    for i, t in enumerate(texts):
        where = group.get(id(t), f"text {i}")
        if where is not None:
            boxes.append((t.get_text(), t.get_window_extent(renderer), where, False))
    return boxes


def _overlaps(fig, slack: float = 1.0) -> list[str]:
    """Pairs of boxes that overlap by more than ``slack`` px both ways, and boxes off the page."""
    boxes, page = _boxes(fig), fig.bbox
    found = []
    for (a, ba, ga, whole_a), (b, bb, gb, whole_b) in combinations(boxes, 2):
        if ga == gb and (whole_a or whole_b):
            continue  # a table and its own cells
        width = min(ba.x1, bb.x1) - max(ba.x0, bb.x0)
        height = min(ba.y1, bb.y1) - max(ba.y0, bb.y0)
        if width > slack and height > slack:
            found.append(f"{a!r} overlaps {b!r}")
    for what, box, _, _ in boxes:
        if box.x0 < -slack or box.y0 < -slack or box.x1 > page.x1 + slack or box.y1 > page.y1 + slack:
            found.append(f"{what!r} is off the page")
    return found


def _legend_colours(fig) -> dict[str, str]:
    from matplotlib.colors import to_hex
    out = {}
    for legend in fig.legends:
        for handle, text in zip(legend.legend_handles, legend.get_texts()):
            if hasattr(handle, "get_color"):
                out[text.get_text()] = to_hex(handle.get_color())
    return out


def _texts(fig) -> list[str]:
    return [t.get_text() for t in _drawn(fig)[0]]


# -- the tests ------------------------------------------------------------------------------

def test_no_pyplot_is_imported_to_write_a_report(realism, tmp_path):
    code = ("import sys\n"
            "from gainbench.reports.campaign_report import write_campaign_report\n"
            "from gainbench.reports import compare, figures, layout\n"
            f"write_campaign_report({str(realism)!r}, {str(tmp_path / 'r.pdf')!r}, figures={str(tmp_path / 'f')!r})\n"
            "print('matplotlib.pyplot' in sys.modules)\n")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=tmp_path, check=True)
    assert out.stdout.strip() == "False"
    assert sorted(p.name for p in (tmp_path / "f").iterdir()) == ["convergence.png", "figure1.png", "robustness.png"]


def test_pages_are_named_and_every_page_function_has_its_page(realism_pages):
    """Small tables share a page: the gains sit under the set-up, the runs under the
    certificates, the control-rate sweep under the re-checks (issue 21: no half-empty pages)."""
    _, pages = realism_pages
    names = list(dict.fromkeys(p.name for p in pages))
    assert names == ["title", "setup", "certificates", "figure1", "convergence", "robustness",
                     "transient", "checks", "rate_sweep", "pareto", "provenance"]
    assert len(pages) == len(names)


def test_no_text_overlaps_on_any_page(realism_pages):
    _, pages = realism_pages
    problems = {f"page {i + 1} ({p.name})": found for i, p in enumerate(pages) if (found := _overlaps(p.figure))}
    assert not problems, json.dumps(problems, indent=1)


def test_a_long_table_continues_on_the_next_page_with_its_notes_below():
    rows = [[f"design {i}", f"{i * 0.1:.3f}", "a long cell text " * 2] for i in range(90)]
    notes = [f"note {i}: " + "a long note that has to be wrapped because it is wider than the page " * 3
             for i in range(12)]
    pages = table_pages("long", "A long table", ["design", "value", "text"], rows, notes=notes)
    assert len(pages) >= 3 and {p.name for p in pages} == {"long"}
    text = "\n".join(t for p in pages for t in _texts(p.figure))
    assert all(f"design {i}" in text for i in range(90)) and all(f"note {i}:" in text for i in range(12))
    assert pages[-1].figure.findobj(Table), "the notes stay with the table's last rows"
    for page in pages:
        assert not _overlaps(page.figure)


def test_figure1_and_robustness_show_every_joint_of_a_three_link_arm(three_link_views):
    views = three_link_views
    fig = figure1([(v.label, v.series) for v in views], (150.0, 60.0, 20.0))
    titles = [ax.get_title() for ax in fig.axes]
    for joint in (1, 2, 3):
        assert any(f"joint {joint} error" in t for t in titles), titles
        assert any(f"joint {joint} torque" in t for t in titles), titles
    assert len(fig.axes) == 1 + 2 * 3
    legend = _texts(fig)
    assert any("tail bound" in t for t in legend) and "torque limit" in legend
    assert not _overlaps(fig)
    colours = design_colours([v.label for v in views])
    robustness = robustness_page(views, (150.0, 60.0, 20.0), colours)[0].figure
    assert [f"peak |u{j}|" in " ".join(ax.get_title() for ax in robustness.axes) for j in (1, 2, 3)] == [True] * 3
    assert "torque limit" in _texts(robustness) and not _overlaps(robustness)


def test_tables_list_every_joint_of_a_three_link_arm(three_link_views):
    rows = comparison_rows(three_link_views)
    pages = comparison_pages(three_link_views, rows, SimpleNamespace(scenario=Scenario(torque_limits=(1.0, 1.0, 1.0))),
                             ["a.toml"])
    cells = _texts(pages[0].figure)
    peak = ", ".join(f"{p:.1f}" for p in rows[0]["peak_torque"])
    assert peak.count(",") == 2 and peak in cells
    family = linear_pd(3)
    theta = family.theta({"kp": [1.0, 2.0, 3.0], "kd": [4.0, 5.0, 6.0]})
    outcome = SimpleNamespace(name="linear_pd", family=family, best=SimpleNamespace(record=SimpleNamespace(theta=theta)),
                              baseline=None)
    assert [r[1] for r in gains_rows([outcome])] == ["kp[1]", "kp[2]", "kp[3]", "kd[1]", "kd[2]", "kd[3]"]


def _line_colours(fig) -> list[tuple[str, str]]:
    from matplotlib.colors import to_hex
    return [(line.get_label(), to_hex(line.get_color())) for ax in fig.axes for line in ax.get_lines()]


def test_a_design_keeps_its_colour_on_every_page(realism_pages):
    data, pages = realism_pages
    colours = report_colours(data)
    seen = set()
    for page in pages:
        for label, colour in [*_legend_colours(page.figure).items(), *_line_colours(page.figure)]:
            if label in colours:
                assert colour == colours[label], (page.name, label)
                seen.add(page.name)
    assert {"figure1", "robustness", "rate_sweep"} <= seen


def test_compare_keeps_one_colour_per_design(tmp_path):
    paths = [str(ROOT / "examples" / "paper_linear.toml"), str(ROOT / "examples" / "paper_nonlinear.toml")]
    views, first = compare_views(paths)
    pages = comparison_pages(views, comparison_rows(views), first, paths)
    by_page = [_legend_colours(p.figure) for p in pages if p.name in ("figure1", "robustness")]
    assert by_page[0]["paper_linear"] == by_page[1]["paper_linear"] != by_page[0]["paper_nonlinear"]
    assert by_page[0]["paper_nonlinear"] == by_page[1]["paper_nonlinear"]
    for page in pages:
        assert not _overlaps(page.figure), page.name


def test_the_rate_axis_is_labelled_with_the_rates(realism_pages):
    _, pages = realism_pages
    sweep = next(p.figure for p in pages if p.name == "rate_sweep")
    sweep.canvas.draw()
    for ax in sweep.axes:
        assert [t.get_text() for t in ax.get_xticklabels()] == [f"{r:g}" for r in sorted(RATES)]


def test_every_check_has_its_note_and_the_pareto_runs_are_listed(realism_pages):
    data, pages = realism_pages
    checks = "\n".join(t for p in pages if p.name in ("checks", "sweep") for t in _texts(p.figure))
    assert len(data.campaign.checks) == 5
    for check in data.campaign.checks:
        assert f"{check.name}: " in checks, check.name
    provenance = [t for p in pages if p.name == "provenance" for t in _texts(p.figure)]
    assert any(t.startswith("Pareto runs") for t in provenance)
    assert "torque-limit factor" in provenance and "0.8" in provenance
    pareto_runs = [r for r in data.runs if r.variant]
    # the factor column of each Pareto run, and any run whose wall time prints as 0.8 s
    by_wall = sum(f"{r.wall_s:.1f}" == "0.8" for r in data.runs)
    assert pareto_runs and provenance.count("0.8") == len(pareto_runs) + by_wall


def test_the_gains_table_of_a_six_joint_arm_has_a_row_per_parameter():
    family = linear_pd(6)
    theta = family.theta({"kp": [1.0, 2.0, 3.0, 4.0, 5.0, 6.0], "kd": [7.0, 8.0, 9.0, 10.0, 11.0, 12.0]})
    outcome = SimpleNamespace(name="linear_pd", family=family, best=SimpleNamespace(record=SimpleNamespace(theta=theta)),
                              baseline=None)
    assert gains_rows([outcome]) == [["linear_pd", "kp", "N m/rad", "1, 2, 3, 4, 5, 6", "-"],
                                     ["linear_pd", "kd", "N m s/rad", "7, 8, 9, 10, 11, 12", "-"]]
