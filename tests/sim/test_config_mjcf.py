"""[robot] mjcf (sim/config.py MjcfRobotTable): the keys it shares with [robot] urdf
(SerialArmTable), a path relative to the TOML file, the MJCF's gravity and armature unless the
table gives them, the actuators' forceranges as the default torque limits, bad values refused with
their key. Skipped without mujoco."""
from __future__ import annotations

from pathlib import Path

import pytest

from gainbench.design.files import load_design
from gainbench.sim.config import MjcfRobotTable, RobotTable, SerialArmTable, ScenarioTable, UrdfRobotTable
from gainbench.sim.errors import ConfigError
from gainbench.sim.schema import validate

pytest.importorskip("mujoco")

ROOT = Path(__file__).resolve().parents[2]
PANDA = ROOT / "examples" / "menagerie_panda"
FINGERS = ["finger_joint1", "finger_joint2"]


def _table(**keys) -> MjcfRobotTable:
    table = validate(RobotTable, {"mjcf": "panda.xml", "locked_joints": FINGERS, **keys})
    assert type(table) is MjcfRobotTable
    return table


def test_the_serial_arm_keys_are_declared_once_for_urdf_and_mjcf():
    shared = set(SerialArmTable.model_fields)
    assert {"name", "base_link", "tip_link", "locked_joints", "payload", "friction", "armature"} <= shared
    assert shared <= set(UrdfRobotTable.model_fields) and shared <= set(MjcfRobotTable.model_fields)
    assert issubclass(UrdfRobotTable, SerialArmTable) and issubclass(MjcfRobotTable, SerialArmTable)
    assert "only if given" in MjcfRobotTable.model_fields["armature"].description


def test_a_relative_mjcf_is_beside_the_toml_file_and_its_numbers_are_the_arms(monkeypatch, tmp_path):
    monkeypatch.chdir(tmp_path)
    arm = _table().build(PANDA)
    assert arm.n == 7 and arm.armature == (0.1,) * 7 and arm.gravity == (0.0, 0.0, -9.81)
    assert arm.effort_limits == (87.0,) * 4 + (12.0,) * 3 and arm.friction.viscous == (1.0,) * 7
    with pytest.raises(ConfigError, match="robot.mjcf: expected a readable MJCF file"):
        _table().build(None)  # the working folder has no panda.xml
    assert _table(mjcf=str(PANDA / "panda.xml")).build(None).n == 7


def test_the_tables_armature_gravity_friction_and_payload_replace_the_files():
    arm = _table(armature=[0.3] * 7, gravity=[0.0, 0.0, -1.62], friction={"viscous": [0.5] * 7, "coulomb": [0.1] * 7},
                 payload={"link": "hand", "offset": [0.0, 0.0, 0.1]}, name="moon_panda").build(PANDA)
    assert arm.armature == (0.3,) * 7 and arm.gravity == (0.0, 0.0, -1.62) and arm.name == "moon_panda"
    assert arm.friction.viscous == (0.5,) * 7 and arm.friction.coulomb == (0.1,) * 7
    assert arm.payload.link == "hand"
    assert _table(tip_link="link4", locked_joints=FINGERS + ["joint5", "joint6", "joint7"]).build(PANDA).n == 4
    assert _table(base_link="link0").build(PANDA).n == 7
    with pytest.raises(ConfigError, match="robot.base_link: expected a body of panda.xml fixed to the world"):
        _table(base_link="link2").build(PANDA)


def test_the_actuators_forceranges_are_the_default_torque_limits():
    arm = _table().build(PANDA)
    assert validate(ScenarioTable, {}).build(arm.n, arm).torque_limits == (87.0,) * 4 + (12.0,) * 3
    assert validate(ScenarioTable, {"torque_limits": [1.0] * 7}).build(arm.n, arm).torque_limits == (1.0,) * 7
    design = load_design(ROOT / "examples" / "panda_mjcf_linear.toml")
    assert design.scenario.torque_limits == (87.0,) * 4 + (12.0,) * 3 and design.robot.armature == (0.1,) * 7


@pytest.mark.parametrize("keys, where", [
    ({"mjcf": 3}, "robot.mjcf"), ({"armature": [-1.0] * 7}, "robot.armature"),
    ({"gravity": [0.0, -9.81]}, "robot.gravity"), ({"urdf": "arm.urdf"}, "robot.urdf"),
    ({"builtin": "panda"}, "robot.builtin"), ({"mass": 1.0}, "robot.mass"),
])
def test_bad_mjcf_tables_name_their_key(keys, where):
    with pytest.raises(ConfigError) as err:
        validate(RobotTable, {"mjcf": "panda.xml", **keys}, "robot")
    assert str(err.value).startswith(where), str(err.value)


def test_a_wrong_length_armature_or_an_unknown_locked_joint_is_refused_when_built():
    with pytest.raises(ConfigError, match="robot.armature"):
        _table(armature=[0.1] * 6).build(PANDA)
    with pytest.raises(ConfigError, match="robot.locked_joints"):
        _table(locked_joints=FINGERS + ["nope"]).build(PANDA)
