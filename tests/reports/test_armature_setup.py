"""The set-up page shows a robot's armature, planar or URDF."""
from __future__ import annotations

from dataclasses import replace
from pathlib import Path

from gainbench.reports.campaign_report import _robot_lines
from gainbench.sim.robot import paper_two_link
from gainbench.sim.urdf import load_urdf_arm

PLANAR_URDF = Path(__file__).resolve().parents[2] / "examples" / "planar_two_link.urdf"


def test_the_setup_page_shows_a_planar_arms_armature():
    lines = _robot_lines(replace(paper_two_link(), armature=(0.1, 0.05)))
    assert "  armature (rotor inertia on M's diagonal): [0.1, 0.05] kg m^2" in lines
    assert not any("armature" in line for line in _robot_lines(paper_two_link()))


def test_the_setup_page_shows_a_urdf_arms_armature():
    arm = load_urdf_arm(PLANAR_URDF, armature=(0.2, 0.3))
    assert "  armature (rotor inertia on M's diagonal): [0.2, 0.3] kg m^2" in _robot_lines(arm)
    assert not any("armature" in line for line in _robot_lines(load_urdf_arm(PLANAR_URDF)))
