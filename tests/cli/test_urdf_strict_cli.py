"""Robot files checked like design files, through the CLI (issue 20, item 4): each refused URDF is
exit 2 and exactly one line ``gainbench: error: DESIGN: robot.urdf: expected ...`` naming the URDF
file and its element, with no traceback, and a joint name or a file name holding a newline cannot
forge a second ``gainbench: error:`` line."""
from __future__ import annotations

import re
from pathlib import Path

import pytest

from gainbench.cli import main

ROOT = Path(__file__).resolve().parents[2]
URDF = ROOT / "examples" / "planar_two_link.urdf"
TEXT = URDF.read_text()
DESIGN = """name = "urdf_arm"
[robot]
urdf = {urdf}
[robot.payload]
link = "tip"
[trajectory]
kind = "paper"
[scenario]
horizon = 0.01
tail_start = 0.005
q0 = [0.0, 0.0]
payload = 1.0
payload_nominal = 0.5
[controller]
family = "linear_pd"
[controller.gains]
kp = [197.06, 41.94]
kd = [70.11, 14.6]
"""
FORGED = "gainbench: error: forged"


def _design(tmp_path: Path, urdf_text: str, urdf_name: str = "arm.urdf", design_name: str = "arm.toml") -> Path:
    (tmp_path / urdf_name).write_text(urdf_text)
    file = tmp_path / design_name
    file.write_text(DESIGN.format(urdf=repr(urdf_name).replace("'", '"')))  # a TOML basic string
    return file


def _refused(capsys, file: Path) -> str:
    """exit 2, one line on stderr naming the design file and robot.urdf, no traceback."""
    code = main(["simulate", str(file)])
    captured = capsys.readouterr()
    assert code == 2, captured.err
    lines = captured.err.splitlines()
    assert len(lines) == 1 and lines[0].startswith("gainbench: error: "), captured.err
    assert "Traceback" not in captured.err and captured.err.endswith("\n") and captured.err.count("\n") == 1
    assert re.match(r"gainbench: error: .*arm.*\.toml: robot\.urdf: expected ", lines[0]), lines[0]
    return lines[0]


CASES = {
    "effort 0": (('effort="200"', 'effort="0"'), ["joint 'joint1' <limit> effort", "positive effort"]),
    "velocity 0": (('velocity="10"', 'velocity="0"'), ["joint 'joint1' <limit> velocity", "positive velocity"]),
    "lower above upper": (('<joint name="joint1" type="continuous">', '<joint name="joint1" type="revolute">'),
                          ["joint 'joint1' <limit>", "lower at most upper"]),
    "triangle inequality": (('ixx="0" ixy="0" ixz="0" iyy="0.0833" iyz="0" izz="0.0833"',
                             'ixx="0.01" ixy="0" ixz="0" iyy="0.01" iyz="0" izz="5"'),
                            ["link 'link1' <inertial> inertia", "triangle inequality"]),
    "underscore": (('<mass value="1.0"/>', '<mass value="1_0"/>'), ["link 'link1' <inertial> mass", "XML Schema"]),
    "hex": (('<axis xyz="0 0 1"/>', '<axis xyz="0 0 0x1"/>'), ["joint 'joint1' axis xyz", "XML Schema"]),
}


@pytest.mark.parametrize("case", CASES)
def test_a_refused_urdf_is_exit_2_and_one_line_naming_file_and_element(case, tmp_path, capsys):
    (old, new), words = CASES[case]
    text = TEXT.replace(old, new, 1)
    if case == "lower above upper":
        text = text.replace('<limit effort="200" velocity="10"/>',
                            '<limit lower="1" upper="-1" effort="200" velocity="10"/>', 1)
    assert text != TEXT
    line = _refused(capsys, _design(tmp_path, text))
    assert "of arm.urdf" in line and all(word in line for word in words), line


def test_the_example_urdf_still_simulates(tmp_path, capsys):
    assert main(["simulate", str(_design(tmp_path, TEXT))]) == 0, capsys.readouterr().err


def test_a_joint_name_with_a_newline_cannot_forge_a_second_error_line(tmp_path, capsys):
    text = TEXT.replace('"joint1"', f'"joint1&#10;{FORGED}"').replace('effort="200"', 'effort="0"')
    line = _refused(capsys, _design(tmp_path, text))
    assert "joint1\\ngainbench: error: forged" in line


def test_a_urdf_file_name_with_a_newline_cannot_forge_a_second_error_line(tmp_path, capsys):
    line = _refused(capsys, _design(tmp_path, TEXT.replace('effort="200"', 'effort="0"'),
                                    urdf_name=f"arm\n{FORGED}.urdf"))
    assert "of arm\\ngainbench: error: forged.urdf" in line


def test_a_design_file_name_with_a_newline_cannot_forge_a_second_error_line(tmp_path, capsys):
    line = _refused(capsys, _design(tmp_path, TEXT.replace('velocity="10"', 'velocity="0"'),
                                    design_name=f"arm\r\n{FORGED}.toml"))
    assert "arm\\r\\ngainbench: error: forged.toml: robot.urdf" in line
