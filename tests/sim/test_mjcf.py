"""MJCF arms (sim/mjcf.py) against MuJoCo itself: the mass matrix (mj_fullM, armature included)
and the bias forces qfrc_bias = C(q, v) v + g(q) of a small arm written here (a defaults class,
euler / quat / axisangle frames, fullinertia and diaginertia, an off-axis inertial, a joint with
a jnt_pos offset and one with a ref, a rotated base) and of MuJoCo Menagerie's Panda (meshes
stripped, examples/menagerie_panda), to 1e-10; the joints' numbers read from the compiled
model; one clear line for every model the reader refuses. Skipped without mujoco."""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from gainbench.sim import mjcf as mjcf_module
from gainbench.sim.dynamics import build_dynamics
from gainbench.sim.errors import ConfigError
from gainbench.sim.mjcf import load_mjcf_arm, read_mjcf

mujoco = pytest.importorskip("mujoco")

PANDA = Path(__file__).resolve().parents[2] / "examples" / "menagerie_panda" / "panda.xml"
FINGERS = ("finger_joint1", "finger_joint2")
STATES = 25

ARM = """
<mujoco model="test_arm">
  <compiler angle="degree"/>
  <option gravity="0.3 -0.2 -9.7"/>
  <default>
    <default class="arm">
      <joint type="hinge" armature="0.05" damping="0.7" frictionloss="0.2" axis="0 0 1"/>
      <motor gear="2" forcerange="-40 50" forcelimited="true"/>
    </default>
  </default>
  <worldbody>
    <body name="stand" pos="0.1 0.2 0.3" euler="10 -20 30">
      <geom type="box" size="0.1 0.1 0.1" mass="5"/>
      <body name="base" pos="0 0 0.1" quat="0.9 0.1 -0.2 0.3" childclass="arm">
        <body name="l1" pos="0 0 0.2" euler="0 0 15">
          <joint name="j1" range="-170 170"/>
          <inertial pos="0.01 0.02 0.1" mass="2.0" fullinertia="0.03 0.04 0.02 0.001 -0.002 0.003"/>
          <body name="l2" pos="0.05 0 0.15" axisangle="1 0 0 90">
            <joint name="j2" pos="0.03 -0.01 0.02" axis="0 1 0.2" ref="20" range="-100 120"/>
            <inertial pos="0.2 0.01 -0.03" quat="0.8 0.2 0.1 -0.3" mass="1.5" diaginertia="0.02 0.015 0.01"/>
            <body name="l3" pos="0.4 0 0" quat="0.7 0 0.7 0.1">
              <joint name="j3" armature="0.02" damping="0.3"/>
              <inertial pos="0.15 -0.02 0.01" euler="5 10 -15" mass="1.0" diaginertia="0.01 0.008 0.006"/>
              <body name="flange" pos="0.3 0.01 0" euler="0 90 0">
                <geom type="sphere" size="0.03" pos="0.01 0.02 0.03" mass="0.2"/>
                <body name="l4" pos="0 0 0.05">
                  <joint name="j4" pos="0 0.01 0" axis="1 0.1 0" range="-45 45" actuatorfrcrange="-8 8"/>
                  <inertial pos="0.03 0.04 0.02" mass="0.4" fullinertia="0.002 0.003 0.004 0.0001 0.0002 -0.0003"/>
                  <body name="tool" pos="0 0 0.1"/>
                </body>
              </body>
            </body>
          </body>
        </body>
      </body>
    </body>
  </worldbody>
  <actuator>
    <motor class="arm" joint="j1"/>
    <motor class="arm" joint="j2" gear="3"/>
    <motor class="arm" joint="j2" gear="1" forcerange="-5 5"/>
    <motor class="arm" joint="j4" forcerange="-30 30"/>
  </actuator>
</mujoco>
"""


def _write(tmp_path: Path, text: str, name: str = "arm.xml") -> Path:
    path = tmp_path / name
    path.write_text(text)
    return path


def _full_mass_matrix(model, data) -> np.ndarray:
    """mj_fullM, whose signature changed (MuJoCo 3: (m, dst, qM); later: (m, d, dst))."""
    out = np.zeros((model.nv, model.nv))
    try:
        mujoco.mj_fullM(model, data, out)
    except TypeError:
        mujoco.mj_fullM(model, out, data.qM)
    return out


def _relative(got, want) -> float:
    got, want = np.asarray(got, float).reshape(np.shape(want)), np.asarray(want, float)
    return float(np.abs(got - want).max() / np.abs(want).max())


def _worst_against_mujoco(path: Path, locked: tuple[str, ...] = (), **options) -> dict[str, float]:
    """The largest relative differences of the arm's own M (its armature included) and C v + g
    against MuJoCo's mass matrix and qfrc_bias (the chain's rows and columns; the locked joints at
    0, at rest)."""
    arm = load_mjcf_arm(path, locked=locked, **options)
    dyn = build_dynamics(arm)
    model = mujoco.MjModel.from_xml_path(str(path))
    data = mujoco.MjData(model)
    ids = [mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, name) for name in arm.joints]
    dofs, qpos = [int(model.jnt_dofadr[j]) for j in ids], [int(model.jnt_qposadr[j]) for j in ids]
    rng = np.random.default_rng(20)
    worst = {"M": 0.0, "bias": 0.0}
    for _ in range(STATES):
        q, v = rng.uniform(-np.pi, np.pi, arm.n), rng.uniform(-2, 2, arm.n)
        data.qpos[:], data.qvel[:] = 0.0, 0.0
        data.qpos[qpos], data.qvel[dofs] = q, v
        mujoco.mj_forward(model, data)
        M = np.asarray(dyn.M(q, 0.0))
        bias = np.asarray(dyn.h(q, v, 0.0)).ravel() + np.asarray(dyn.g(q, 0.0)).ravel()
        worst["M"] = max(worst["M"], _relative(M, _full_mass_matrix(model, data)[np.ix_(dofs, dofs)]))
        worst["bias"] = max(worst["bias"], _relative(bias, data.qfrc_bias[dofs]))
    return worst


# ----- against MuJoCo -------------------------------------------------------------------------

def test_a_small_arm_matches_mujocos_mass_matrix_and_bias_forces(tmp_path):
    worst = _worst_against_mujoco(_write(tmp_path, ARM), base_link="base")
    assert max(worst.values()) < 1e-10, worst


def test_the_arm_from_the_world_body_matches_too(tmp_path):
    """From the world body the stand is merged into a fixed base and gravity is the model's."""
    path = _write(tmp_path, ARM)
    worst = _worst_against_mujoco(path)
    assert max(worst.values()) < 1e-10, worst
    assert load_mjcf_arm(path).gravity == (0.3, -0.2, -9.7)


def test_menageries_panda_matches_mujoco_with_its_fingers_held_at_zero():
    worst = _worst_against_mujoco(PANDA, locked=FINGERS)
    assert max(worst.values()) < 1e-10, worst


def test_the_comparison_can_fail_without_the_armature(tmp_path):
    """The oracle sees the armature: an arm whose armature is overridden to 0 is visibly off, and
    the arm's own M carries the file's armature."""
    path = _write(tmp_path, ARM.replace('armature="0.05"', 'armature="0.5"'))
    own = load_mjcf_arm(path, base_link="base")
    bare = load_mjcf_arm(path, base_link="base", armature=(0.0,) * 4)
    model = mujoco.MjModel.from_xml_path(str(path))
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    q = np.array([data.qpos[model.jnt_qposadr[mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, j)]]
                  for j in own.joints])
    want = _full_mass_matrix(model, data)
    assert _relative(build_dynamics(bare).M(q, 0.0), want) > 1e-2
    assert _relative(build_dynamics(own).M(q, 0.0), want) < 1e-10
    assert own.armature == (0.5, 0.5, 0.02, 0.5) and bare.armature == (0.0,) * 4


def test_a_given_armature_overrides_the_files_and_none_in_the_file_is_none(tmp_path):
    path = _write(tmp_path, ARM)
    assert load_mjcf_arm(path, base_link="base", armature=(1.0, 2.0, 3.0, 4.0)).armature == (1.0, 2.0, 3.0, 4.0)
    with pytest.raises(ConfigError, match="robot.armature"):
        load_mjcf_arm(path, base_link="base", armature=(1.0, 2.0))
    without = _write(tmp_path, ARM.replace('armature="0.05" ', "").replace('armature="0.02" ', ""), "bare.xml")
    assert load_mjcf_arm(without, base_link="base").armature is None


# ----- the numbers read -----------------------------------------------------------------------

def test_the_joints_carry_the_compiled_models_numbers(tmp_path):
    arm = load_mjcf_arm(_write(tmp_path, ARM), base_link="base", tip_link="tool")
    assert arm.joints == ("j1", "j2", "j3", "j4")
    assert arm.armature == (0.05, 0.05, 0.02, 0.05)
    assert arm.friction.viscous == (0.7, 0.7, 0.3, 0.7) and arm.friction.coulomb == (0.2,) * 4
    # j1: 2 x min(40, 50); j2: 3 x 40 + 1 x 5; j3: no actuator; j4: 2 x 30 capped by actuatorfrcrange 8
    assert arm.effort_limits is None
    efforts = {j.name: j.limits.effort if j.limits else None for j in read_mjcf(_write(tmp_path, ARM), "base").model.joints}
    assert efforts == {"j1": 80.0, "j2": 125.0, "j3": None, "j4": 8.0, "flange_fixed": None, "tool_fixed": None}
    assert np.allclose(arm.position_limits[0], np.radians([-170, 170]), rtol=0, atol=1e-15)
    assert np.allclose(arm.position_limits[1], np.radians([-100, 120]), rtol=0, atol=1e-15)
    assert arm.position_limits[2] == (-np.inf, np.inf)


def test_the_panda_reads_menageries_armature_damping_and_force_ranges():
    arm = load_mjcf_arm(PANDA, locked=FINGERS)
    assert arm.joints == tuple(f"joint{i}" for i in range(1, 8))
    assert arm.armature == (0.1,) * 7
    assert arm.friction.viscous == (1.0,) * 7
    assert arm.effort_limits == (87.0,) * 4 + (12.0,) * 3
    assert arm.position_limits[3] == (-3.0718, -0.0698)
    assert arm.gravity == (0.0, 0.0, -9.81)
    assert arm.locked == FINGERS


def test_gravity_is_in_the_base_frame(tmp_path):
    arm = load_mjcf_arm(_write(tmp_path, ARM), base_link="base")
    model = mujoco.MjModel.from_xml_path(str(_write(tmp_path, ARM)))
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    base = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, "base")
    want = data.xmat[base].reshape(3, 3).T @ model.opt.gravity
    assert np.allclose(arm.gravity, want, rtol=0, atol=1e-14)
    off = load_mjcf_arm(_write(tmp_path, ARM.replace("<option ", '<option><flag gravity="disable"/></option><x ')
                               .replace('<x gravity="0.3 -0.2 -9.7"/>', "")), base_link="base")
    assert off.gravity == (0.0, 0.0, 0.0)


# ----- refused, one line each ------------------------------------------------------------------

REFUSED = [
    ("slide joint", ('<joint name="j3" armature="0.02" damping="0.3"/>',
                     '<joint name="j3" type="slide" axis="1 0 0"/>'), "joint 'j3'", "slide joints are not supported"),
    ("ball joint", ('<joint name="j3" armature="0.02" damping="0.3"/>', '<joint name="j3" type="ball"/>'),
     "joint 'j3'", "ball and free joints"),
    ("two joints", ('<joint name="j3" armature="0.02" damping="0.3"/>',
                    '<joint name="j3"/><joint name="j3b" axis="0 1 0"/>'), "body 'l3'", "at most one joint"),
    ("spring", ('<joint name="j3" armature="0.02" damping="0.3"/>', '<joint name="j3" stiffness="4"/>'),
     "joint 'j3' stiffness", "joint springs"),
    ("gravcomp", ('<body name="l3" pos="0.4 0 0"', '<body name="l3" gravcomp="1" pos="0.4 0 0"'),
     "body 'l3' gravcomp", "gravity compensation"),
    ("tendon", ("</worldbody>", '</worldbody><tendon><fixed name="couple"><joint joint="j1" coef="1"/>'
                '<joint joint="j3" coef="1"/></fixed></tendon>'), "tendon 'couple'", "tendons are not supported"),
    ("equality", ("</worldbody>", '</worldbody><equality><joint name="tie" joint1="j1" joint2="j3"/></equality>'),
     "equality constraint 'tie'", "no active equality constraint on the arm"),
    ("weld", ("</worldbody>", '</worldbody><equality><weld name="glue" body1="l2" body2="stand"/></equality>'),
     "equality constraint 'glue'", "no active equality constraint on the arm"),
]


@pytest.mark.parametrize("label, change, where, words", REFUSED, ids=[case[0] for case in REFUSED])
def test_what_the_chain_cannot_honour_is_one_line_naming_it(tmp_path, label, change, where, words):
    assert change[0] in ARM
    path = _write(tmp_path, ARM.replace(*change))
    with pytest.raises(ConfigError) as err:
        load_mjcf_arm(path, base_link="base")
    text = str(err.value)
    assert text.startswith("robot.mjcf: expected ") and where in text and words in text and "arm.xml" in text, text
    assert "\n" not in text


def test_a_spatial_tendon_through_an_arm_body_is_refused(tmp_path):
    text = ARM.replace('<body name="tool" pos="0 0 0.1"/>', '<body name="tool" pos="0 0 0.1"><site name="s1"/></body>')
    text = text.replace('<body name="stand"', '<site name="s0"/><body name="stand"').replace(
        "</worldbody>", '</worldbody><tendon><spatial name="cable"><site site="s0"/><site site="s1"/></spatial></tendon>')
    with pytest.raises(ConfigError, match="tendon 'cable'"):
        load_mjcf_arm(_write(tmp_path, text), base_link="base")


def test_constraints_on_joints_held_at_zero_are_accepted():
    """Menagerie's Panda couples its fingers by a tendon and an equality: held at 0, they are
    welded and the constraints act on nothing that moves; moving, they are refused."""
    assert load_mjcf_arm(PANDA, locked=FINGERS).n == 7
    with pytest.raises(ConfigError, match="joint 'finger_joint1'.*slide joints are not supported"):
        load_mjcf_arm(PANDA)


def test_a_base_that_moves_or_is_missing_is_refused(tmp_path):
    path = _write(tmp_path, ARM)
    with pytest.raises(ConfigError, match=r"robot.base_link: expected a body of arm.xml fixed to the world \(body 'l2' has a joint"):
        load_mjcf_arm(path, base_link="l2")
    with pytest.raises(ConfigError, match="robot.base_link: expected a body of arm.xml, got 'nowhere'"):
        load_mjcf_arm(path, base_link="nowhere")


def test_a_free_body_under_the_world_asks_for_a_base_below_it(tmp_path):
    text = ARM.replace("<worldbody>", '<worldbody><body name="cube"><freejoint name="loose"/>'
                       '<geom type="box" size="0.1 0.1 0.1"/></body>')
    with pytest.raises(ConfigError, match="joint 'loose'.*choose a base_link below it"):
        load_mjcf_arm(_write(tmp_path, text))
    assert load_mjcf_arm(_write(tmp_path, text), base_link="base").n == 4


def test_a_file_mujoco_cannot_compile_or_read_is_one_line(tmp_path):
    with pytest.raises(ConfigError) as err:
        load_mjcf_arm(_write(tmp_path, ARM.replace('mass="2.0"', 'mass="-2.0"')))
    assert str(err.value).startswith("robot.mjcf: expected an MJCF file that MuJoCo compiles (arm.xml)")
    assert "\n" not in str(err.value)
    with pytest.raises(ConfigError, match="robot.mjcf: expected a readable MJCF file"):
        load_mjcf_arm(tmp_path / "missing.xml")
    with pytest.raises(ConfigError, match="robot.mjcf: expected a regular MJCF file"):
        load_mjcf_arm(tmp_path)


def test_without_mujoco_the_extra_is_named(monkeypatch, tmp_path):
    def missing(name):
        raise ImportError(name)

    monkeypatch.setattr(mjcf_module.importlib, "import_module", missing)
    with pytest.raises(ConfigError, match=r"pip install 'gainbench\[mujoco\]'"):
        load_mjcf_arm(_write(tmp_path, ARM))


# ----- against Pinocchio's MJCF reader ----------------------------------------------------------

@pytest.mark.parametrize("case", ["arm", "panda"])
def test_m_c_g_match_pinocchios_mjcf_reader(tmp_path, case):
    """Pinocchio (crba adds its model.armature) reads the same file. Its universe is the first
    body under the world (that body's placement in the world is dropped), so the arm is taken
    from that body, with its gravity in that body's frame."""
    pin = pytest.importorskip("pinocchio")
    path, base, locked = (_write(tmp_path, ARM), "stand", ()) if case == "arm" else (PANDA, "link0", FINGERS)
    arm = load_mjcf_arm(path, base_link=base, locked=locked)
    dyn = build_dynamics(arm)
    model = pin.buildModelFromMJCF(str(path))
    lock = [model.getJointId(name) for name in model.names[1:] if name not in arm.joints]
    if lock:
        model = pin.buildReducedModel(model, lock, np.zeros(model.nq))
    assert tuple(model.names[1:]) == arm.joints and tuple(model.armature) == arm.armature
    model.gravity.linear = np.array(arm.gravity)
    data = model.createData()
    rng = np.random.default_rng(21)
    worst = {"M": 0.0, "C": 0.0, "g": 0.0}
    for _ in range(STATES):
        q, v = rng.uniform(-np.pi, np.pi, arm.n), rng.uniform(-2, 2, arm.n)
        M = pin.crba(model, data, q)
        want = {"M": np.triu(M) + np.triu(M, 1).T, "C": pin.computeCoriolisMatrix(model, data, q, v),
                "g": pin.computeGeneralizedGravity(model, data, q)}
        got = {"M": np.asarray(dyn.M(q, 0.0)), "C": dyn.C(q, v, 0.0), "g": dyn.g(q, 0.0)}
        for key in worst:
            worst[key] = max(worst[key], _relative(got[key], want[key]))
    assert max(worst.values()) < 1e-10, worst
