"""`gainbench simulate` shows the torque tolerance it held the limits to, and by how much a joint
exceeds them."""
from __future__ import annotations

import json
from pathlib import Path

import pytest

from gainbench.cli import main
from support.optional import needs_robots

ROOT = Path(__file__).resolve().parents[2]
LINEAR = (ROOT / "examples" / "paper_linear.toml").read_text()


def test_the_tolerance_is_shown_where_it_applies(capsys):
    assert main(["simulate", str(ROOT / "examples" / "paper_linear.toml")]) == 0
    out = capsys.readouterr().out
    assert "torque limits [200, 80] N m (tolerance 0.05 %: at most [200.1, 80.04] N m): held" in out, out


def test_an_exceeded_limit_names_the_joint_and_the_excess(tmp_path, capsys):
    path = tmp_path / "strict.toml"
    path.write_text(LINEAR.replace("torque_tolerance = 0.0005", "torque_tolerance = 0.0"))
    assert "torque_tolerance = 0.0" in path.read_text()
    assert main(["simulate", str(path)]) == 0
    out = capsys.readouterr().out
    line = next(x for x in out.splitlines() if "torque limits" in x)
    assert "EXCEEDED" in line and "joint 2: 80.0" in line and "> 80 N m by" in line, line
    assert main(["simulate", str(path), "--json"]) == 0
    data = json.loads(capsys.readouterr().out)
    assert data["torque_tolerance"] == 0.0 and data["torque_allowed"] == [200.0, 80.0]
    assert data["torque_limits_ok"] is False


# ----- the limits beyond torque ------------------------------------------------------------

MOTION_KEYS = ("peak_velocity", "velocity_limits", "velocity_limits_ok", "peak_torque_rate", "torque_rate_limit",
               "torque_rate_ok", "position_limits", "position_limits_ok", "first_position_excursion")


def _with_scenario(tmp_path, lines: str, text: str = LINEAR) -> Path:
    path = tmp_path / "limits.toml"
    path.write_text(text.replace("[scenario]\n", "[scenario]\n" + lines + "\n", 1))
    return path


def test_json_reports_the_limits_beyond_torque_null_when_there_are_none(capsys):
    assert main(["simulate", str(ROOT / "examples" / "paper_linear.toml"), "--json"]) == 0
    text = capsys.readouterr().out
    assert "NaN" not in text and "Infinity" not in text
    data = json.loads(text)
    assert all(key in data for key in MOTION_KEYS)
    assert len(data["peak_velocity"]) == 2 and min(data["peak_velocity"]) > 0
    assert len(data["peak_torque_rate"]) == 2 and min(data["peak_torque_rate"]) > 0
    for key in ("velocity_limits", "velocity_limits_ok", "torque_rate_limit", "torque_rate_ok", "position_limits",
                "position_limits_ok", "first_position_excursion", "velocity_limits_from", "position_limits_from"):
        assert data[key] is None, key


def test_json_and_summary_name_each_broken_limit(tmp_path, capsys):
    path = _with_scenario(tmp_path, "velocity_limits = [5.0, 2.0]\ntorque_rate_limit = [500.0, 1000.0]\n"
                                    "position_limits = [[-1.0, 1.0], [-0.5, 4.0]]")
    assert main(["simulate", str(path), "--json"]) == 0
    data = json.loads(capsys.readouterr().out)
    assert data["velocity_limits"] == [5.0, 2.0] and data["velocity_limits_ok"] is False
    assert data["velocity_limits_from"] == "scenario"
    assert data["torque_rate_limit"] == [500.0, 1000.0] and data["torque_rate_ok"] is False
    assert data["position_limits"] == [[-1.0, 1.0], [-0.5, 4.0]] and data["position_limits_ok"] is False
    first = data["first_position_excursion"]
    assert first["joint"] == 1 and 0 < first["time"] < 10  # the paper arm's joints have no names: numbers from 1
    assert data["peak_velocity"][1] > 2.0 and data["peak_torque_rate"][0] > 500.0
    assert main(["simulate", str(path)]) == 0
    out = capsys.readouterr().out
    velocity = next(x for x in out.splitlines() if "peak velocity" in x)
    assert "EXCEEDED (joint 2: " in velocity and "> 2 rad/s by" in velocity, velocity
    assert "peak torque rate" in velocity and "> 500 N m/s by" in velocity, velocity
    position = next(x for x in out.splitlines() if "position range" in x)
    assert f"EXCEEDED (joint 1 first left them at t = {first['time']:.6g} s)" in position, position


def test_robot_limits_on_the_planar_arm_exit_2_naming_the_key(tmp_path, capsys):
    path = _with_scenario(tmp_path, 'velocity_limits = "robot"')
    assert main(["simulate", str(path)]) == 2
    err = capsys.readouterr().err
    assert "scenario.velocity_limits" in err and "no joint velocity limits" in err, err


def test_a_urdf_arms_limits_are_shown_not_required(tmp_path, capsys):
    urdf = ROOT / "examples" / "planar_two_link.urdf"
    text = LINEAR.replace('builtin = "paper_two_link"', f'urdf = "{urdf}"\npayload = {{ link = "tip" }}')
    assert text != LINEAR
    path = tmp_path / "urdf.toml"
    path.write_text(text)
    assert main(["simulate", str(path), "--json"]) == 0
    data = json.loads(capsys.readouterr().out)
    assert data["velocity_limits"] == [10.0, 10.0] and data["velocity_limits_from"] == "robot"
    assert data["velocity_limits_ok"] is True
    assert data["position_limits"] is None  # the planar URDF's joints have no range
    path.write_text(text.replace("[scenario]\n", "[scenario]\nvelocity_limits = [1.0, 1.0]\n", 1))
    assert main(["simulate", str(path), "--json"]) == 0
    data = json.loads(capsys.readouterr().out)
    assert data["velocity_limits"] == [1.0, 1.0] and data["velocity_limits_from"] == "scenario"
    assert data["velocity_limits_ok"] is False


@pytest.mark.slow
@needs_robots
def test_a_ur5_design_reports_the_urdfs_velocity_and_position_limits(capsys):
    assert main(["simulate", str(ROOT / "examples" / "ur5_linear.toml"), "--json"]) == 0
    data = json.loads(capsys.readouterr().out)
    assert data["velocity_limits"] == [3.15] * 3 + [3.2] * 3 and data["velocity_limits_from"] == "robot"
    assert data["velocity_limits_ok"] is True and max(data["peak_velocity"]) < 3.15
    assert data["position_limits_from"] == "robot" and data["position_limits_ok"] is True
    assert data["first_position_excursion"] is None and data["torque_rate_limit"] is None
