"""URDF arms: the chain's M, C, g (and the products C v, C w the loop uses) against Pinocchio
for UR5, Panda and Kinova, Property 1, the paper's arm written as URDF against the planar model,
the example's UR5 PD+ run against a Pinocchio RK4 loop, and one clear error for every URDF the
workbench refuses. Pinocchio (pin) and example-robot-data are in the [test] extra; tests that
need them are skipped without them."""
from __future__ import annotations

import importlib.metadata as metadata
import math
from pathlib import Path

import numpy as np
import pytest

from gainbench.sim import urdf as urdf_module
from gainbench.sim.config import RobotTable, ScenarioTable
from gainbench.sim.dynamics import build_dynamics
from gainbench.sim.errors import ConfigError
from gainbench.sim.robot import Friction, paper_two_link
from gainbench.sim.scenario import Scenario, plant_friction
from gainbench.sim.schema import validate
from gainbench.sim.urdf import URDF_BUILTINS, builtin_arm, builtin_arm_path, load_urdf_arm
from gainbench.sim.urdf_parse import parse_urdf

from support.optional import needs_robots
from support.plants import pd_plus_pinocchio_run, pin_model, pin_q

ROOT = Path(__file__).resolve().parents[2]
EXAMPLES = ROOT / "examples"
PLANAR = EXAMPLES / "planar_two_link.urdf"
TIPS = {"ur5": "tool0", "panda": "panda_hand_tcp", "kinova": "j2s6s200_end_effector"}
OFFSET = (0.01, -0.02, 0.05)
STATES = 25


@pytest.fixture(scope="module")
def pin():
    return pytest.importorskip("pinocchio")


# ----- Pinocchio, the oracle (tests/support/plants.py: pin_model, pin_q) --------------------------

def relative(got, want) -> float:
    got, want = np.asarray(got, float).reshape(np.shape(want)), np.asarray(want, float)
    return float(np.abs(got - want).max() / np.abs(want).max())


@needs_robots
@pytest.mark.parametrize("name", sorted(URDF_BUILTINS))
@pytest.mark.parametrize("payload", [0.0, 2.5])
def test_mass_coriolis_gravity_match_pinocchio(pin, name, payload):
    arm = builtin_arm(name, payload=(TIPS[name], OFFSET))
    dyn = build_dynamics(arm)
    model = pin_model(pin, arm, builtin_arm_path(name), payload)
    data = model.createData()
    rng = np.random.default_rng(13)
    worst = {"M": 0.0, "C": 0.0, "g": 0.0, "h": 0.0, "Cw": 0.0}
    for _ in range(STATES):
        q, v, w = rng.uniform(-np.pi, np.pi, arm.n), rng.uniform(-2, 2, arm.n), rng.uniform(-2, 2, arm.n)
        pq = pin_q(model, q)
        C = pin.computeCoriolisMatrix(model, data, pq, v)
        want = {"M": pin.crba(model, data, pq), "C": C, "g": pin.computeGeneralizedGravity(model, data, pq),
                "h": C @ v, "Cw": C @ w}
        got = {"M": dyn.M(q, payload), "C": dyn.C(q, v, payload), "g": dyn.g(q, payload), "h": dyn.h(q, v, payload),
               "Cw": dyn.Cw(q, v, w, payload)}
        for key in worst:
            worst[key] = max(worst[key], relative(got[key], want[key]))
    assert max(worst.values()) < 1e-10, worst


@needs_robots
@pytest.mark.parametrize("name", ["ur5", "panda"])
def test_property1_mdot_is_c_plus_ct(name):
    dyn = build_dynamics(builtin_arm(name, payload=(TIPS[name], OFFSET)))
    rng = np.random.default_rng(1)
    eps = 1e-6
    for _ in range(10):
        q, v, m = rng.uniform(-np.pi, np.pi, dyn.n), rng.uniform(-2, 2, dyn.n), rng.uniform(0, 3)
        Mdot = (np.array(dyn.M(q + eps * v, m)) - np.array(dyn.M(q - eps * v, m))) / (2 * eps)
        C = np.array(dyn.C(q, v, m))
        assert relative(C + C.T, Mdot) < 1e-7


@needs_robots
def test_the_model_is_affine_in_the_payload():
    dyn = build_dynamics(builtin_arm("ur5", payload=("tool0", OFFSET)))
    q, v = np.linspace(-1, 1, 6), np.linspace(0.5, -0.5, 6)
    for f, args in ((dyn.M, (q,)), (dyn.g, (q,)), (dyn.C, (q, v))):
        F0, F1, F3 = (np.array(f(*args, m)) for m in (0.0, 1.0, 3.0))
        np.testing.assert_allclose(F3 - F0, 3 * (F1 - F0), atol=1e-12)
        assert not np.allclose(F1, F0)


@needs_robots
def test_builtin_arms_carry_their_urdf_limits_and_friction():
    ur5, panda, kinova = (builtin_arm(name) for name in ("ur5", "panda", "kinova"))
    assert (ur5.n, panda.n, kinova.n) == (6, 7, 6)
    assert ur5.effort_limits == (150.0, 150.0, 150.0, 28.0, 28.0, 28.0) and ur5.friction is None
    assert panda.effort_limits == (87.0,) * 4 + (12.0,) * 3
    assert panda.friction == Friction((0.003,) * 7, (0.0,) * 7)  # its <dynamics damping="0.003">
    assert panda.locked == ("panda_finger_joint1", "panda_finger_joint2")  # fingers held closed
    assert kinova.position_limits[0] == (-math.inf, math.inf)  # a continuous joint
    text = "\n".join(panda.describe())
    assert "panda_joint7" in text and "effort 12 N m" in text and "held at 0: panda_finger_joint1" in text


# ----- the paper's arm as URDF ----------------------------------------------------------------

def test_the_planar_arm_as_urdf_is_the_planar_model():
    arm = load_urdf_arm(PLANAR, payload=("tip", (0.0, 0.0, 0.0)))
    urdf, planar = build_dynamics(arm), build_dynamics(paper_two_link())
    rng = np.random.default_rng(5)
    for _ in range(20):
        q, v, w, m = rng.uniform(-np.pi, np.pi, 2), rng.uniform(-3, 3, 2), rng.uniform(-3, 3, 2), rng.uniform(0, 2)
        for name, args in (("M", (q, m)), ("C", (q, v, m)), ("g", (q, m)), ("christoffel", (q, m)), ("h", (q, v, m)),
                           ("Cw", (q, v, w, m))):
            want = np.array(getattr(planar, name)(*args))
            assert relative(getattr(urdf, name)(*args), want) < 1e-12, name
    assert arm.effort_limits == (200.0, 80.0)  # the paper's torque limits, as <limit effort>


def test_a_urdf_file_is_read_relative_to_its_toml_file():
    table = {"urdf": "planar_two_link.urdf", "payload": {"link": "tip"}, "name": "paper_as_urdf"}
    arm = validate(RobotTable, table, "robot").build(EXAMPLES)
    assert arm.name == "paper_as_urdf" and arm.joints == ("joint1", "joint2") and arm.payload.link == "tip"
    assert arm.gravity == (0.0, 0.0, -9.81)
    with pytest.raises(ConfigError) as info:
        validate(RobotTable, table, "robot").build(EXAMPLES / "missing")
    assert info.value.key == "robot.urdf" and "readable" in str(info.value)


def test_effort_limits_are_the_default_torque_limits():
    arm = load_urdf_arm(PLANAR, payload=("tip", (0.0, 0.0, 0.0)))
    assert validate(ScenarioTable, {}, "scenario").build(2, arm).torque_limits == (200.0, 80.0)
    assert validate(ScenarioTable, {"torque_limits": [1.0, 2.0]}, "scenario").build(2, arm).torque_limits == (1.0, 2.0)
    assert validate(ScenarioTable, {}, "scenario").build(2, paper_two_link()).torque_limits is None
    saturated = validate(ScenarioTable, {"saturate": True}, "scenario").build(2, arm)
    assert saturated.saturate and saturated.torque_limits == (200.0, 80.0)


def test_a_closed_loop_takes_the_effort_limits_the_scenario_leaves_out():
    from gainbench.design.families import linear_pd
    from gainbench.sim.closed_loop import ClosedLoop
    from gainbench.sim.trajectory import paper_trajectory

    arm = load_urdf_arm(PLANAR, payload=("tip", (0.0, 0.0, 0.0)))
    loop = ClosedLoop(arm, paper_trajectory(), linear_pd(2), Scenario(horizon=0.01))
    assert loop.scenario.torque_limits == (200.0, 80.0) and loop.block == 5
    assert loop.parameters(np.ones(4), 1.0, 0.5)[-2:].tolist() == [200.0, 80.0]


# ----- friction --------------------------------------------------------------------------------

def _chain(joints: int = 2, **extra) -> str:
    """A URDF chain of ``joints`` revolute joints about z, links of 1 kg 0.5 m along x. ``extra``
    puts text in a joint (``joint2="<dynamics .../>"``) or after the last link (``tail``)."""
    parts = ['<robot name="chain">', '<link name="base"/>']
    for i in range(1, joints + 1):
        parts += [f'<joint name="j{i}" type="revolute"><parent link="{"base" if i == 1 else f"l{i - 1}"}"/>'
                  f'<child link="l{i}"/><origin xyz="{0.5 if i > 1 else 0} 0 0"/><axis xyz="0 0 1"/>'
                  f'<limit lower="-3" upper="3" effort="{10 * i}" velocity="2"/>{extra.get(f"joint{i}", "")}</joint>',
                  f'<link name="l{i}"><inertial><origin xyz="0.25 0 0"/><mass value="1"/>'
                  '<inertia ixx="0.001" ixy="0" ixz="0" iyy="0.02" iyz="0" izz="0.02"/></inertial></link>']
    return "\n".join(parts + [extra.get("tail", ""), "</robot>"])


def _arm(text: str, **options):
    return urdf_module.arm_from_model(parse_urdf(text, "robot.urdf", "test.urdf"), "robot.urdf", **options)


def test_urdf_damping_and_friction_become_the_plant_friction():
    arm = _arm(_chain(joint1='<dynamics damping="0.5" friction="1.5"/>', joint2='<dynamics damping="0.25"/>'))
    assert arm.friction == Friction((0.5, 0.25), (1.5, 0.0))
    assert plant_friction(arm, Scenario()) == arm.friction
    own = Friction((0.0, 0.0), (0.0, 0.0))
    assert plant_friction(arm, Scenario(friction=own)) == own  # the scenario says otherwise
    smooth = Friction((0.1, 0.1), (0.2, 0.2), 0.01)
    assert _arm(_chain(joint1='<dynamics damping="0.5"/>'), friction=smooth).friction == smooth
    assert _arm(_chain()).friction is None


# ----- what is refused, and how ---------------------------------------------------------------

def _massless_tip() -> str:
    text = _chain()
    start = text.index('<link name="l2">')
    return text[:start] + '<link name="l2"/>' + text[text.index("</link>", start) + len("</link>"):]


FINGER = ('<joint name="slider" type="prismatic"><parent link="l2"/><child link="finger"/><axis xyz="0 1 0"/>'
          '<limit lower="0" upper="0.04" effort="10" velocity="0.1"/></joint>'
          '<link name="finger"><inertial><mass value="0.1"/><inertia ixx="1e-5" ixy="0" ixz="0" iyy="1e-5" iyz="0" '
          'izz="1e-5"/></inertial></link>')
BRANCH = ('<joint name="side" type="revolute"><parent link="l1"/><child link="side_link"/><axis xyz="0 0 1"/>'
          '<limit lower="-1" upper="1" effort="1" velocity="1"/></joint>'
          '<link name="side_link"><inertial><mass value="0.1"/><inertia ixx="1e-4" ixy="0" ixz="0" iyy="1e-4" '
          'iyz="0" izz="1e-4"/></inertial></link>')
TWO_PARENTS = '<joint name="loop" type="fixed"><parent link="base"/><child link="l2"/></joint>'
LAUGHS = ('<?xml version="1.0"?><!DOCTYPE lolz [<!ENTITY lol "lollollollollollollollollollol">'
          + "".join(f'<!ENTITY lol{i} "{("&lol%s;" % (i - 1 if i > 1 else "")) * 10}">' for i in range(1, 9))
          + ']><robot name="r"><link name="&lol8;"/></robot>')

REFUSED = {
    "prismatic joint": (_chain(tail=FINGER), {}, "robot.urdf", ["'slider'", "prismatic", "locked_joints"]),
    "floating joint": (_chain(tail=FINGER.replace('"prismatic"', '"floating"')), {}, "robot.urdf", ["'slider'"]),
    "branch": (_chain(tail=BRANCH), {}, "robot.urdf", ["'side'", "branches off at link 'l1'", "'j2'"]),
    "branch off the chosen chain": (_chain(tail=BRANCH), {"tip_link": "l2"}, "robot.urdf", ["'side'", "off the chain"]),
    "joint beyond the tip": (_chain(3), {"tip_link": "l2"}, "robot.urdf", ["'j3'", "beyond the tip"]),
    "closed chain": (_chain(tail=TWO_PARENTS), {}, "robot.urdf", ["'loop'", "closed chain"]),
    "mimic joint on the chain": (_chain(joint2='<mimic joint="j1"/>'), {}, "robot.urdf", ["'j2'", "mimics 'j1'"]),
    "missing tip link": (_chain(), {"tip_link": "tool0"}, "robot.tip_link", ["a link of test.urdf", "tool0"]),
    "missing base link": (_chain(), {"base_link": "world"}, "robot.base_link", ["world"]),
    "tip above the base": (_chain(), {"base_link": "l1", "tip_link": "base"}, "robot.tip_link", ["below the base"]),
    "missing payload link": (_chain(), {"payload": ("tool0", (0, 0, 0))}, "robot.payload.link", ["tool0"]),
    "payload on the base": (_chain(), {"payload": ("base", (0, 0, 0))}, "robot.payload.link", ["joints move"]),
    "payload offset": (_chain(), {"payload": ("l2", (0, 0, 1e3))}, "robot.payload.offset", ["at most 100"]),
    "locked joint not in the file": (_chain(), {"locked": ("finger",)}, "robot.locked_joints", ["finger"]),
    "joint to a missing link": (_chain(tail='<joint name="x" type="fixed"><parent link="l2"/><child link="nowhere"/>'
                                       '</joint>'), {}, "robot.urdf", ["'x'", "nowhere"]),
    "two roots": (_chain(tail='<link name="floating_part"/>'), {}, "robot.urdf", ["one root link"]),
    "no movable joint": (_chain(1).replace('type="revolute"', 'type="fixed"'), {}, "robot.urdf", ["1 to 12"]),
    "massless last body": (_massless_tip(), {}, "robot.urdf", ["'j2'", "singular"]),
    "unknown joint type": (_chain().replace('name="j2" type="revolute"', 'name="j2" type="ball"'), {}, "robot.urdf",
                           ["'j2' type", "ball"]),
    "not a number": (_chain().replace('<origin xyz="0.5 0 0"/>', '<origin xyz="0.5 zero 0"/>', 1), {}, "robot.urdf",
                     ["'j2' origin xyz", "3 number"]),
    "two numbers for three": (_chain().replace('<axis xyz="0 0 1"/>', '<axis xyz="0 1"/>', 1), {}, "robot.urdf",
                              ["'j1' axis xyz"]),
    "NaN mass": (_chain().replace('<mass value="1"/>', '<mass value="nan"/>', 1), {}, "robot.urdf", ["mass"]),
    "negative mass": (_chain().replace('<mass value="1"/>', '<mass value="-1"/>', 1), {}, "robot.urdf",
                      ["mass value", "[0, 100000]"]),
    "impossible inertia": (_chain().replace('ixx="0.001"', 'ixx="-0.5"', 1), {}, "robot.urdf",
                           ["positive semi-definite"]),
    "zero axis": (_chain().replace('<axis xyz="0 0 1"/>', '<axis xyz="0 0 0"/>', 1), {}, "robot.urdf",
                  ["non-zero axis"]),
    "link named twice": (_chain().replace('<link name="l2">', '<link name="l1">'), {}, "robot.urdf", ["named once"]),
    "malformed XML": (_chain()[:-5], {}, "robot.urdf", ["well-formed XML"]),
    "not a URDF": ("<sdf version='1.6'/>", {}, "robot.urdf", ["<robot> root", "xacro"]),
    "billion laughs": (LAUGHS, {}, "robot.urdf", ["well-formed XML"]),
    "thirteen joints": (_chain(13), {}, "robot.urdf", ["1 to 12"]),
    "a 10 000-character name": (_chain(tail=FINGER.replace('name="slider"', f'name="{"s" * 10_000}"')), {},
                                "robot.urdf", ["prismatic", "sss..."]),
    "gravity of 1000 g": (_chain(), {"gravity": (0.0, 0.0, -1e4)}, "robot.gravity", ["at most 1000"]),
}


@pytest.mark.parametrize("case", REFUSED)
def test_a_refused_urdf_is_one_clear_error(case):
    text, options, key, words = REFUSED[case]
    with pytest.raises(ConfigError) as info:
        _arm(text, **options)
    assert info.value.key == key
    message = str(info.value)
    assert len(message) < 600 and all(word in message for word in words), message


def test_locking_a_branch_or_a_finger_merges_it_at_zero():
    fingers = _arm(_chain(tail=FINGER), locked=("slider",))
    branch = _arm(_chain(tail=BRANCH), tip_link="l2", locked=("side",))
    assert fingers.joints == branch.joints == ("j1", "j2")
    assert fingers.chain[1].mass == pytest.approx(1.1) and branch.chain[0].mass == pytest.approx(1.1)


def test_a_missing_or_unreadable_urdf_file_is_a_config_error(tmp_path):
    with pytest.raises(ConfigError) as info:
        load_urdf_arm(tmp_path / "arm.urdf")
    assert info.value.key == "robot.urdf" and "readable" in str(info.value)
    (tmp_path / "latin1.urdf").write_bytes(_chain().replace("chain", "ch\xe4in").encode("latin-1"))
    with pytest.raises(ConfigError, match="UTF-8"):
        load_urdf_arm(tmp_path / "latin1.urdf")


def test_a_urdf_file_of_more_than_16_mib_is_not_read(tmp_path):
    big = tmp_path / "big.urdf"
    with big.open("wb") as stream:
        stream.truncate(17 * 2**20)  # sparse: no disk written
    with pytest.raises(ConfigError, match="at most 16 MiB"):
        load_urdf_arm(big)


def test_builtin_arms_without_the_extra_name_it(monkeypatch):
    def missing(name):
        raise metadata.PackageNotFoundError(name)

    monkeypatch.setattr(urdf_module.metadata, "distribution", missing)
    with pytest.raises(ConfigError) as info:
        validate(RobotTable, {"builtin": "ur5"}, "robot").build()
    assert info.value.key == "robot.builtin" and "pip install 'gainbench[robots]'" in str(info.value)


@pytest.mark.parametrize("table, key, words", [
    ({"builtin": "ur6"}, "robot.builtin", ["paper_two_link", "'ur5'", "'panda'", "'kinova'"]),
    ({"builtin": "ur5", "urdf": "arm.urdf"}, "robot", ["exactly one of builtin"]),
    ({"urdf": "arm.urdf", "links": []}, "robot.links", ["no such key"]),
    ({"builtin": "ur5", "gravity": [0.0, -9.81]}, "robot.gravity", ["at least 3"]),
    ({"builtin": "ur5", "payload": {"link": "tool0", "offset": [0.0, 0.0, "5 cm"]}}, "robot.payload.offset[3]",
     ["a number"]),
])
def test_bad_urdf_robot_tables_name_the_key(table, key, words):
    with pytest.raises(ConfigError) as info:
        validate(RobotTable, table, "robot")
    assert info.value.key == key and all(word in str(info.value) for word in words), str(info.value)


# ----- a PD+ run of the UR5 against Pinocchio -------------------------------------------------

@needs_robots
def test_a_ur5_pd_plus_run_matches_a_pinocchio_rk4_loop(pin):
    """The example's 10 s (compiling its loop takes about 3 s, Pinocchio's loop 1 s)."""
    from gainbench.design.files import load_design
    from gainbench.sim.simulator import Simulator

    design = load_design(EXAMPLES / "ur5_linear.toml")
    result = Simulator(design.closed_loop()).run(design.theta)
    assert result.torque_limits == (150.0, 150.0, 150.0, 28.0, 28.0, 28.0) and result.torque_limits_ok
    assert max(result.tail_max_error) < 0.01  # it tracks
    want = pd_plus_pinocchio_run(pin, design, builtin_arm_path("ur5"), design.scenario.horizon)
    assert np.abs(np.array(result.final_state) - want).max() < 1e-8
