"""`[robot] mjcf` through the CLI (issue 20, item 2): the example Panda read from MJCF simulates,
its torque limits (the actuators' forceranges) reported by ``simulate --json``; a bad MJCF path, a
slide joint on the chain and a missing mujoco package are exit 2 and one line. ``simulate --json``
reports the limits in force (``torque_limits``) for every arm."""
from __future__ import annotations

import json
import re
from pathlib import Path

import pytest

from gainbench.cli import main
from gainbench.sim import mjcf as mjcf_module

ROOT = Path(__file__).resolve().parents[2]
EXAMPLE = ROOT / "examples" / "panda_mjcf_linear.toml"
LINEAR = (ROOT / "examples" / "paper_linear.toml").read_text()
ARM = """<mujoco model="two">
  <worldbody>
    <body name="l1" pos="0 0 0.1">
      <joint name="j1" axis="0 0 1" armature="0.01"/>
      <inertial pos="0.2 0 0" mass="1" diaginertia="0.01 0.01 0.01"/>
      <body name="l2" pos="0.4 0 0">
        <joint name="j2" axis="0 1 0"/>
        <inertial pos="0.1 0 0" mass="0.5" diaginertia="0.005 0.005 0.005"/>
        <body name="tip" pos="0.2 0 0"/>
      </body>
    </body>
  </worldbody>
  <actuator>
    <motor joint="j1" forcerange="-30 30"/>
    <motor joint="j2" forcerange="-20 20"/>
  </actuator>
</mujoco>
"""
DESIGN = """name = "mjcf_arm"
[robot]
mjcf = "{mjcf}"
[robot.payload]
link = "tip"
[trajectory]
kind = "quintic"
start = [0.0, 0.0]
goal = [0.02, -0.01]
duration = 0.2
[scenario]
horizon = 0.4
tail_start = 0.3
payload = 0.5
payload_nominal = 0.5
[controller]
family = "linear_pd"
[controller.gains]
kp = [100.0, 50.0]
kd = [20.0, 10.0]
"""


def _design(tmp_path: Path, arm: str = ARM, mjcf: str = "arm.xml") -> Path:
    (tmp_path / "arm.xml").write_text(arm)
    file = tmp_path / "design.toml"
    file.write_text(DESIGN.format(mjcf=mjcf))
    return file


def _refused(capsys, file: Path) -> str:
    """exit 2 and exactly one line on stderr naming the design file and robot.mjcf."""
    code = main(["simulate", str(file)])
    captured = capsys.readouterr()
    assert code == 2, captured.err
    lines = captured.err.splitlines()
    assert len(lines) == 1 and "Traceback" not in captured.err, captured.err
    assert re.match(r"gainbench: error: .*design\.toml: robot\.mjcf: expected ", lines[0]), lines[0]
    return lines[0]


pytest.importorskip("mujoco")


def test_the_mjcf_panda_example_simulates_with_its_actuators_torque_limits(capsys):
    assert main(["simulate", str(EXAMPLE), "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["design"] == "panda_mjcf_linear"
    assert out["torque_limits"] == [87.0] * 4 + [12.0] * 3
    assert out["torque_limits_ok"] is True and out["converged"] is True


def test_a_small_mjcf_arm_relative_to_the_design_file_reports_its_limits(tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(ROOT)  # the MJCF is found beside the design file, not in the working folder
    assert main(["simulate", str(_design(tmp_path)), "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["torque_limits"] == [30.0, 20.0] and out["torque_limits_ok"] is True


def test_the_scenarios_torque_limits_replace_the_actuators(tmp_path, capsys):
    file = _design(tmp_path)
    file.write_text(file.read_text().replace("[scenario]\n", "[scenario]\ntorque_limits = [5.0, 4.0]\n"))
    assert main(["simulate", str(file), "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["torque_limits"] == [5.0, 4.0]


def test_simulate_json_reports_the_limits_in_force(tmp_path, capsys):
    """A planar arm has none unless [scenario] gives them."""
    short = LINEAR.replace("horizon = 10.0", "horizon = 0.02").replace("tail_start = 5.0", "tail_start = 0.01")
    assert "torque_limits = [200.0, 80.0]\n" in short
    (tmp_path / "limited.toml").write_text(short)
    assert main(["simulate", str(tmp_path / "limited.toml"), "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["torque_limits"] == [200.0, 80.0]
    (tmp_path / "plain.toml").write_text(short.replace("torque_limits = [200.0, 80.0]\n", ""))
    assert main(["simulate", str(tmp_path / "plain.toml"), "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["torque_limits"] is None


def test_a_missing_mjcf_file_is_one_line(tmp_path, capsys):
    line = _refused(capsys, _design(tmp_path, mjcf="nowhere.xml"))
    assert "a readable MJCF file" in line and "nowhere.xml" in line


def test_a_slide_joint_on_the_chain_is_one_line(tmp_path, capsys):
    line = _refused(capsys, _design(tmp_path, ARM.replace('<joint name="j2" axis="0 1 0"/>',
                                                          '<joint name="j2" type="slide" axis="1 0 0"/>')))
    assert "joint 'j2'" in line and "slide joints are not supported" in line and "robot.locked_joints" in line


def test_without_mujoco_the_extra_is_named_in_one_line(tmp_path, capsys, monkeypatch):
    def missing(name):
        raise ImportError(name)

    monkeypatch.setattr(mjcf_module.importlib, "import_module", missing)
    line = _refused(capsys, _design(tmp_path))
    assert "pip install 'gainbench[mujoco]'" in line
