"""Reports show the limits beyond torque beside the runs: peak velocity against its limit, peak
torque rate against its limit, the position range and first excursion, when the scenario states
them or the robot file has them (and no such table when neither does)."""
from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path

import pypdfium2 as pdfium
import pytest

from gainbench.cli import main
from gainbench.design.files import load_design
from gainbench.optimize.campaign import run_campaign
from gainbench.optimize.spec import load_campaign
from gainbench.reports.analysis import LIMIT_COLUMNS, Views, comparison_rows, motion_limit_cells, motion_limit_notes
from gainbench.reports.campaign_report import write_campaign_report
from gainbench.sim.urdf import load_urdf_arm

from support.campaign_files import small_campaign_text

ROOT = Path(__file__).resolve().parents[2]
EXAMPLES = ROOT / "examples"
LIMITS = ("velocity_limits = [2.5, 3.5]\ntorque_rate_limit = [1000.0, 250.0]\n"
          "position_limits = [[-1.0, 1.5], [-0.5, 4.0]]")


def _text(pdf_path: Path) -> str:
    pdf = pdfium.PdfDocument(str(pdf_path))
    return "\n".join(pdf[i].get_textpage().get_text_range() for i in range(len(pdf)))


def _views(scenario, robot=None, designs=("paper_linear", "paper_nonlinear")):
    loaded = [load_design(EXAMPLES / f"{name}.toml") for name in designs]
    first = loaded[0]
    builder = Views(robot or first.robot, first.trajectory, replace(scenario, horizon=2.0, tail_start=1.0), None, ())
    return [builder.view(d.name, d.family, d.theta) for d in loaded]


def test_the_table_shows_each_limit_and_which_joint_broke_it():
    design = load_design(EXAMPLES / "paper_linear.toml")
    sc = replace(design.scenario, velocity_limits=(2.5, 3.5), torque_rate_limit=(1000.0, 250.0),
                 position_limits=((-1.0, 1.5), (-0.5, 4.0)))
    views = _views(sc)
    columns, cells = motion_limit_cells(views)
    assert columns == list(LIMIT_COLUMNS) and [c[0] for c in cells] == ["paper_linear", "paper_nonlinear"]
    lin, nl = cells
    assert lin[2] == "held" and nl[2].startswith("EXCEEDED (joint 2: +")  # 5 rad/s against 3
    assert lin[4].startswith("EXCEEDED (joint 2: +")  # 295 N m/s against 250
    r = views[0].result
    assert lin[6] == f"EXCEEDED (joint 1 first, t = {r.first_excursion[1]:.3g} s)"
    assert lin[5].startswith("[0, ")  # q_1 starts at 0: never shown as -0
    notes = motion_limit_notes(views)
    assert notes[0] == ("limits: velocity 2.5, 3.5 rad/s (required); torque rate 1000, 250 N m/s (required); "
                        "position [-1, 1.5], [-0.5, 4] rad (required).")
    row = comparison_rows(views)[0]
    assert row["velocity_limits_ok"] is True and row["torque_rate_ok"] is False and row["position_limits_ok"] is False
    assert row["first_excursion"][0] == 0 and len(row["peak_velocity"]) == 2


def test_no_table_without_any_limit_and_the_robot_files_are_shown_not_required():
    design = load_design(EXAMPLES / "paper_linear.toml")
    assert motion_limit_cells(_views(design.scenario, designs=("paper_linear",))) is None
    arm = load_urdf_arm(EXAMPLES / "planar_two_link.urdf", payload=("tip", (0.0, 0.0, 0.0)))
    views = _views(design.scenario, robot=arm, designs=("paper_linear",))
    assert views[0].limit_sources == {"velocity": "robot", "position": None}
    columns, (cells,) = motion_limit_cells(views)
    assert cells[2] == "held" and cells[4] == "-" and cells[6] == "-"
    assert motion_limit_notes(views)[0] == "limits: velocity 10, 10 rad/s (the robot file's: shown, not required)."


def test_compare_writes_the_table_on_its_first_page(tmp_path, capsys):
    first = tmp_path / "limited.toml"
    first.write_text((EXAMPLES / "paper_linear.toml").read_text().replace("[scenario]\n", f"[scenario]\n{LIMITS}\n", 1))
    out = tmp_path / "compare.pdf"
    assert main(["compare", str(first), str(EXAMPLES / "paper_nonlinear.toml"), "-o", str(out), "--json"]) == 0
    data = json.loads(capsys.readouterr().out)
    lin, nl = data["designs"]
    assert nl["velocity_limits_ok"] is False and lin["velocity_limits_ok"] is True
    text = _text(out)
    assert "Limits beyond torque" in text and "EXCEEDED (joint 2: +" in text
    assert "limits: velocity 2.5, 3.5 rad/s (required)" in text


@pytest.mark.slow
def test_a_campaign_report_shows_the_required_limits(tmp_path):
    path = tmp_path / "limited.toml"
    path.write_text(small_campaign_text(16).replace("torque_tolerance = 0.0005", "torque_tolerance = 0.0005\n" + LIMITS))
    result = run_campaign(load_campaign(path), out=tmp_path / "out", workers=1, progress=False)
    assert result.families
    text = _text(write_campaign_report(tmp_path / "out"))
    assert "required velocity limits [2.5, 3.5] rad/s" in text and "required torque-rate limit [1000.0, 250.0]" in text
    assert "Limits beyond torque on the study's scenario" in text
    assert "velocity 2.5, 3.5 rad/s (required)" in text
