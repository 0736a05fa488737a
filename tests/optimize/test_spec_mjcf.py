"""[robot] mjcf in a campaign file: relative to the campaign file, and the config hash holds the
arm by what its MJCF describes (its armature included). Skipped without mujoco."""
from __future__ import annotations

import re
from pathlib import Path

import pytest

from gainbench.optimize.spec import load_campaign

from support.campaign_files import small_campaign_text

pytest.importorskip("mujoco")

ARM = """<mujoco model="two">
  <worldbody>
    <body name="l1">
      <joint name="j1" axis="0 0 1" armature="0.01"/>
      <inertial pos="0.2 0 0" mass="1" diaginertia="0.01 0.01 0.01"/>
      <body name="l2" pos="0.4 0 0">
        <joint name="j2" axis="0 0 1"/>
        <inertial pos="0.1 0 0" mass="0.5" diaginertia="0.005 0.005 0.005"/>
        <body name="tip" pos="0.2 0 0"/>
      </body>
    </body>
  </worldbody>
</mujoco>
"""


def _campaign(tmp_path: Path, arm: str = ARM):
    (tmp_path / "arm.xml").write_text(arm)
    robot = '[robot]\nmjcf = "arm.xml"\n[robot.payload]\nlink = "tip"\n'
    text = small_campaign_text().replace('[robot]\nbuiltin = "paper_two_link"\n', robot)
    text = re.sub(r"baseline = .*\n", "", text)  # the paper's designs are for the built-in arm
    path = tmp_path / "campaign.toml"
    path.write_text(text)
    return load_campaign(path)


def test_a_campaigns_mjcf_arm_is_read_beside_it_and_hashed_by_its_numbers(tmp_path, monkeypatch):
    monkeypatch.chdir(Path(__file__).parent)  # not the campaign's folder
    base = _campaign(tmp_path)
    robot = base.study.robot
    assert robot.joints == ("j1", "j2") and robot.armature == (0.01, 0.0) and robot.payload.link == "tip"
    assert _campaign(tmp_path, ARM.replace("<worldbody>", "<!-- reformatted -->\n<worldbody>")).config_hash == \
        base.config_hash
    assert _campaign(tmp_path, ARM.replace('armature="0.01"', 'armature="0.02"')).config_hash != base.config_hash
