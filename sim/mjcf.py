"""Serial arms described by MJCF (MuJoCo's format), read with the ``mujoco`` package.

The file is compiled by MuJoCo (``mujoco.MjModel.from_xml_path``) and the compiled model's
fields are read, never the XML: MuJoCo resolves defaults classes, euler / quat / axisangle /
xyaxes frames, fullinertia and diaginertia, inertias inferred from geoms, degrees, and checks
that every inertia is physically realisable. The bodies at and below ``base_link`` become the
links of a UrdfModel (sim/urdf_parse.py) and their joints its joints, so ``sim.urdf``'s
``arm_from_model`` builds the arm and every dynamics and certificate path applies unchanged.

Conventions. A body's link frame is its MuJoCo frame moved to its joint's anchor (``jnt_pos``):
a hinge at ``jnt_pos`` in a body becomes a revolute joint whose origin is the body's pose then
that offset, and the body's inertial and its children are placed relative to that anchor. A
hinge's angle q is MuJoCo's qpos (a joint ``ref`` rotates the origin by -ref, so q = qpos and the
ranges keep their meaning). A limited hinge is ``revolute`` with its range, an unlimited one
``continuous``. A body without a joint is fixed to its parent. The joint's damping is the plant's
viscous friction and its frictionloss its Coulomb friction (as a URDF's damping and friction
are); its armature (reflected rotor inertia, kg m^2) is the arm's ``armature`` (added to M's
diagonal by ``sim.dynamics``), unless the caller gives its own. The torque
limit of a joint is the sum over the actuators that drive it (joint transmission) of |gear| times
the smaller magnitude of the ends of their forcerange, capped by the joint's
actuatorfrcrange; a joint with an actuator that is not force-limited, or with no actuator, has
none. Gravity is MuJoCo's ``opt.gravity``, expressed in the base body's frame (zero when the
model disables gravity).

Refused, with one line naming it: a base_link that is not fixed to the world; ball and free
joints below the base; a body with more than one joint; a slide joint that is not held at 0
(``locked``); a tendon or active equality constraint that acts on a joint that moves, or on a
body below the base; a joint spring (stiffness) or gravity compensation on the arm.
"""
from __future__ import annotations

import importlib
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from .errors import ConfigError
from .input_files import read_robot_file
from .robot import Friction, INERTIA_MAX, LENGTH_MAX, MASS_MAX
from .urdf import UrdfArm, arm_from_model
from .urdf_parse import Inertial, Limits, Pose, UrdfJoint, UrdfLink, UrdfModel, quoted

MUJOCO_EXTRA = "mujoco"
MAX_MJCF_BYTES = 16 * 2**20
"""The largest MJCF file read (16 MiB; Menagerie's arms are 5 to 30 kB)."""
WORLD = "world"
"""MuJoCo's name of the world body, the default base_link."""
KEY = "robot.mjcf"

@dataclass(frozen=True)
class MjcfArmData:
    """What an MJCF file gives beside the chain's links and joints.

    ``model``: the bodies at and below the base as a UrdfModel (the actuators' torque limits are
    its joints' efforts); ``armature``: (joint name, kg m^2) for every hinge and slide joint of the
    model; ``gravity``: m/s^2 in the base body's frame; ``base_link``: the base body's name.
    """

    model: UrdfModel
    armature: tuple[tuple[str, float], ...]
    gravity: tuple[float, float, float]
    base_link: str

    def armature_of(self, joints: tuple[str, ...]) -> tuple[float, ...]:
        """The armature (kg m^2) of the named joints, in their order.

        Parameters
        ----------
        joints : tuple of str
            Joint names of the model.

        Returns
        -------
        tuple of float
            Their armature.
        """
        table = dict(self.armature)
        return tuple(table[name] for name in joints)


def _mujoco():
    try:
        return importlib.import_module("mujoco")
    except ImportError:
        raise ConfigError(KEY, f"the mujoco package for MJCF arms: pip install 'gainbench[{MUJOCO_EXTRA}]'",
                          "not installed") from None


def _compile(path: Path):
    """MuJoCo's compiled model of a regular MJCF file of at most MAX_MJCF_BYTES."""
    raw = read_robot_file(path, KEY, "MJCF", MAX_MJCF_BYTES)
    mujoco = _mujoco()
    try:
        return mujoco.MjModel.from_xml_path(str(path))
    except ValueError as exc:
        raise ConfigError(KEY, f"an MJCF file that MuJoCo compiles ({path.name})", " ".join(str(exc).split())) from None


# ----- frames ----------------------------------------------------------------------------------

def _rotation(quat: np.ndarray) -> np.ndarray:
    w, x, y, z = np.asarray(quat, float) / np.linalg.norm(quat)
    return np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                     [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                     [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]])


def _transform(R: np.ndarray, p) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = R, p
    return T


def _axis_angle(axis: np.ndarray, angle: float) -> np.ndarray:
    a = np.asarray(axis, float)
    K = np.array([[0, -a[2], a[1]], [a[2], 0, -a[0]], [-a[1], a[0], 0]])
    return np.eye(3) + np.sin(angle) * K + (1 - np.cos(angle)) * K @ K


def _rpy(R: np.ndarray) -> tuple[float, float, float]:
    """Fixed-axis roll, pitch, yaw of a rotation (R = Rz(yaw) Ry(pitch) Rx(roll))."""
    pitch = float(np.arctan2(-R[2, 0], np.hypot(R[0, 0], R[1, 0])))
    if np.hypot(R[0, 0], R[1, 0]) > 1e-9:
        return float(np.arctan2(R[2, 1], R[2, 2])), pitch, float(np.arctan2(R[1, 0], R[0, 0]))
    return float(np.arctan2(-R[1, 2], R[1, 1])), pitch, 0.0  # gimbal lock: yaw folded into roll


def _pose(T: np.ndarray) -> Pose:
    return Pose(tuple(float(x) for x in T[:3, 3]), _rpy(T[:3, :3]))  # type: ignore[arg-type]


# ----- the reader ------------------------------------------------------------------------------

class _Reader:
    """Turns one compiled MjModel into MjcfArmData; errors name the file and the element."""

    def __init__(self, mujoco, model, source: str, base: str, locked: frozenset[str]):
        self.mj, self.m, self.source, self.locked = mujoco, model, source, locked
        self.base = self.body_id(base)
        parent = model.body_parentid
        self.below = [b for b in range(model.nbody) if b != self.base and self.above(b, self.base, parent)]
        self.subtree = {self.base, *self.below}

    def name(self, kind, index: int) -> str:
        return self.mj.mj_id2name(self.m, kind, index) or ""

    def body_name(self, b: int) -> str:
        return self.name(self.mj.mjtObj.mjOBJ_BODY, b) or f"body{b}"

    def joint_name(self, j: int) -> str:
        return self.name(self.mj.mjtObj.mjOBJ_JOINT, j) or f"joint{j}"

    def fail(self, what: str, expected: str, got: object = None) -> ConfigError:
        return ConfigError(KEY, f"{what} of {self.source}: {expected}", got)

    @staticmethod
    def above(b: int, ancestor: int, parent) -> bool:
        while b != 0 and b != ancestor:
            b = int(parent[b])
        return b == ancestor

    def body_id(self, name: str) -> int:
        b = self.mj.mj_name2id(self.m, self.mj.mjtObj.mjOBJ_BODY, name)
        if b < 0:
            raise ConfigError("robot.base_link", f"a body of {self.source}", name)
        return int(b)

    def moves(self, j: int) -> bool:
        """Whether joint j moves a body below the base (it is below the base and not held at 0)."""
        return int(self.m.jnt_bodyid[j]) in self.below and self.joint_name(j) not in self.locked

    # -- checks

    def check_base(self) -> None:
        b = self.base
        while b != 0:
            if self.m.body_jntnum[b] > 0 or self.m.body_mocapid[b] >= 0:
                raise ConfigError("robot.base_link", f"a body of {self.source} fixed to the world (body "
                                  f"{quoted(self.body_name(b))} has a joint or is a mocap body)",
                                  self.body_name(self.base))
            b = int(self.m.body_parentid[b])

    def check_joints(self) -> None:
        m, mj = self.m, self.mj
        for b in self.below:
            if m.body_jntnum[b] > 1:
                raise self.fail(f"body {quoted(self.body_name(b))}", "at most one joint in a body",
                                int(m.body_jntnum[b]))
            if m.body_gravcomp[b] != 0:
                raise self.fail(f"body {quoted(self.body_name(b))} gravcomp", "0 (gravity compensation is not "
                                "supported)", float(m.body_gravcomp[b]))
        for j in range(m.njnt):
            if int(m.jnt_bodyid[j]) not in self.below:
                continue
            kind, where = int(m.jnt_type[j]), f"joint {quoted(self.joint_name(j))}"
            if kind in (int(mj.mjtJoint.mjJNT_FREE), int(mj.mjtJoint.mjJNT_BALL)):
                raise self.fail(where, "a hinge joint (ball and free joints are not supported: choose a base_link "
                                "below it)", "ball" if kind == int(mj.mjtJoint.mjJNT_BALL) else "free")
            if kind == int(mj.mjtJoint.mjJNT_SLIDE) and self.moves(j):
                raise self.fail(where, "a hinge joint (slide joints are not supported; list it in "
                                "robot.locked_joints to hold it at 0)", "slide")
            if self.moves(j) and m.jnt_stiffness[j] != 0:
                raise self.fail(f"{where} stiffness", "0 (joint springs are not supported)", float(m.jnt_stiffness[j]))
            if self.moves(j) and m.jnt_actgravcomp[j]:
                raise self.fail(f"{where} actuatorgravcomp", "false (gravity compensation is not supported)", True)

    def tendon_objects(self, t: int) -> tuple[set[int], set[int]]:
        """(joints, bodies) a tendon passes through."""
        m, wrap, joints, bodies = self.m, self.mj.mjtWrap, set(), set()
        for w in range(m.tendon_adr[t], m.tendon_adr[t] + m.tendon_num[t]):
            kind, obj = int(m.wrap_type[w]), int(m.wrap_objid[w])
            if kind == int(wrap.mjWRAP_JOINT):
                joints.add(obj)
            elif kind == int(wrap.mjWRAP_SITE):
                bodies.add(int(m.site_bodyid[obj]))
            elif kind in (int(wrap.mjWRAP_SPHERE), int(wrap.mjWRAP_CYLINDER)):
                bodies.add(int(m.geom_bodyid[obj]))
            elif kind not in (int(wrap.mjWRAP_NONE), int(wrap.mjWRAP_PULLEY)):
                bodies |= set(self.below)  # a wrap this reader does not know: assume it reaches the arm
        return joints, bodies

    def acts(self, joints: set[int], bodies: set[int]) -> bool:
        return any(self.moves(j) for j in joints) or any(b in self.below for b in bodies)

    def check_constraints(self) -> None:
        m, eq = self.m, self.mj.mjtEq
        for t in range(m.ntendon):
            if self.acts(*self.tendon_objects(t)):
                name = self.name(self.mj.mjtObj.mjOBJ_TENDON, t) or f"tendon{t}"
                raise self.fail(f"tendon {quoted(name)}", "no tendon on the arm (tendons are not supported; hold "
                                "its joints at 0 in robot.locked_joints or choose another base_link)", name)
        for e in range(m.neq):
            if not m.eq_active0[e]:
                continue
            kind, ends = int(m.eq_type[e]), [int(m.eq_obj1id[e]), int(m.eq_obj2id[e])]
            joints, bodies = set(), set()
            if kind == int(eq.mjEQ_JOINT):
                joints = {j for j in ends if j >= 0}
            elif kind == int(eq.mjEQ_TENDON):
                for t in (t for t in ends if t >= 0):
                    more_joints, more_bodies = self.tendon_objects(t)
                    joints |= more_joints
                    bodies |= more_bodies
            elif kind in (int(eq.mjEQ_CONNECT), int(eq.mjEQ_WELD)) and int(m.eq_objtype[e]) == int(self.mj.mjtObj.mjOBJ_SITE):
                bodies = {int(m.site_bodyid[s]) for s in ends if s >= 0}
            elif kind in (int(eq.mjEQ_CONNECT), int(eq.mjEQ_WELD)):
                bodies = {b for b in ends if b >= 0}
            else:  # flex and any later kind: refused whenever the arm has one
                bodies = set(self.below)
            if self.acts(joints, bodies):
                name = self.name(self.mj.mjtObj.mjOBJ_EQUALITY, e) or f"equality{e}"
                raise self.fail(f"equality constraint {quoted(name)}", "no active equality constraint on the arm "
                                "(not supported; hold its joints at 0 in robot.locked_joints, or make it inactive)", name)

    # -- numbers

    def bounded(self, where: str, values, limit: float):
        values = np.asarray(values, float)
        if not np.all(np.abs(values) <= limit):  # NaN fails the comparison
            raise self.fail(where, f"finite numbers of magnitude at most {limit:g}", values.tolist())
        return values

    def anchor(self, b: int) -> np.ndarray:
        """The link frame's origin in body b's frame: its joint's jnt_pos (0 without a joint)."""
        if b == self.base or self.m.body_jntnum[b] == 0:
            return np.zeros(3)
        j = int(self.m.body_jntadr[b])
        return self.bounded(f"joint {quoted(self.joint_name(j))} pos", self.m.jnt_pos[j], LENGTH_MAX)

    def link(self, b: int) -> UrdfLink:
        m, name = self.m, self.body_name(b)
        where = f"body {quoted(name)}"
        mass = float(self.bounded(f"{where} mass", m.body_mass[b], MASS_MAX))
        com = self.bounded(f"{where} inertial pos", m.body_ipos[b], LENGTH_MAX) - self.anchor(b)
        principal = self.bounded(f"{where} inertia", m.body_inertia[b], INERTIA_MAX)
        R = _rotation(m.body_iquat[b])
        I = R @ np.diag(principal) @ R.T
        inertia = (I[0, 0], I[0, 1], I[0, 2], I[1, 1], I[1, 2], I[2, 2])
        return UrdfLink(name, Inertial(mass, Pose(tuple(float(x) for x in com)),  # type: ignore[arg-type]
                                       tuple(float(x) for x in inertia)))  # type: ignore[arg-type]

    def efforts(self) -> dict[int, float | None]:
        """Each hinge's torque limit from the actuators that drive it (None: unlimited)."""
        m, out = self.m, {}
        for a in range(m.nu):
            if int(m.actuator_trntype[a]) not in (int(self.mj.mjtTrn.mjTRN_JOINT), int(self.mj.mjtTrn.mjTRN_JOINTINPARENT)):
                continue
            j = int(m.actuator_trnid[a, 0])
            if j in out and out[j] is None:
                continue
            if not m.actuator_forcelimited[a]:
                out[j] = None
                continue
            name = self.name(self.mj.mjtObj.mjOBJ_ACTUATOR, a) or f"actuator{a}"
            low, high = (float(x) for x in m.actuator_forcerange[a])
            if not low < 0 < high:
                raise self.fail(f"actuator {quoted(name)} forcerange", "a range with 0 inside it", [low, high])
            out[j] = out.get(j, 0.0) + abs(float(m.actuator_gear[a, 0])) * min(-low, high)
        for j, effort in out.items():
            if effort is not None and m.jnt_actfrclimited[j]:
                low, high = (float(x) for x in m.jnt_actfrcrange[j])
                out[j] = min(effort, max(0.0, min(-low, high)))
        return out

    def joint(self, b: int, efforts: dict[int, float | None]) -> UrdfJoint:
        m = self.m
        parent, name = int(m.body_parentid[b]), self.body_name(b)
        where = f"body {quoted(name)}"
        placed = _transform(_rotation(m.body_quat[b]), self.bounded(f"{where} pos", m.body_pos[b], LENGTH_MAX))
        T = _transform(np.eye(3), -self.anchor(parent)) @ placed @ _transform(np.eye(3), self.anchor(b))
        if m.body_jntnum[b] == 0:
            return UrdfJoint(f"{name}_fixed", "fixed", self.body_name(parent), name, _pose(T), (0.0, 0.0, 1.0), None)
        j = int(m.body_jntadr[b])
        axis, ref = np.asarray(m.jnt_axis[j], float), float(m.qpos0[m.jnt_qposadr[j]])
        dof = int(m.jnt_dofadr[j])
        effort = efforts.get(j)
        if int(m.jnt_type[j]) == int(self.mj.mjtJoint.mjJNT_HINGE):
            T = T @ _transform(_axis_angle(axis, -ref), np.zeros(3))
            limited = bool(m.jnt_limited[j])
            kind = "revolute" if limited else "continuous"
            low, high = (float(x) for x in m.jnt_range[j]) if limited else (None, None)
        else:  # a slide held at 0
            T = T @ _transform(np.eye(3), -ref * axis)
            kind, low, high = "prismatic", None, None
        limits = None if effort is None and low is None else Limits(low, high, effort, None)
        return UrdfJoint(self.joint_name(j), kind, self.body_name(parent), name, _pose(T),
                         tuple(float(x) for x in axis), limits,  # type: ignore[arg-type]
                         float(m.dof_damping[dof]), float(m.dof_frictionloss[dof]))

    def gravity(self) -> tuple[float, float, float]:
        if self.m.opt.disableflags & int(self.mj.mjtDisableBit.mjDSBL_GRAVITY):
            return (0.0, 0.0, 0.0)
        R, b = np.eye(3), self.base
        while b != 0:  # the base is fixed to the world: its frame is the product of body_quat
            R = _rotation(self.m.body_quat[b]) @ R
            b = int(self.m.body_parentid[b])
        g = R.T @ np.asarray(self.m.opt.gravity, float)
        return tuple(float(x) for x in g)  # type: ignore[return-value]

    def data(self) -> MjcfArmData:
        self.check_base()
        self.check_joints()
        self.check_constraints()
        order = [self.base, *self.below]  # MuJoCo numbers bodies depth first: parents first
        links = tuple(self.link(b) for b in order)
        names = [link.name for link in links]
        if len(set(names)) != len(names):
            twice = next(n for n in names if names.count(n) > 1)
            raise self.fail("body names", "each body named once (unnamed bodies are called body<id>)", twice)
        efforts = self.efforts()
        joints = tuple(self.joint(b, efforts) for b in self.below)
        armature = tuple((self.joint_name(int(self.m.body_jntadr[b])),
                          float(self.m.dof_armature[self.m.jnt_dofadr[self.m.body_jntadr[b]]]))
                         for b in self.below if self.m.body_jntnum[b] == 1)
        name = self.name(self.mj.mjtObj.mjOBJ_MODEL, 0)
        model = UrdfModel(name, links, joints, self.source)
        return MjcfArmData(model, armature, self.gravity(), self.body_name(self.base))


def read_mjcf(path: str | Path, base_link: str | None = None, locked: tuple[str, ...] = ()) -> MjcfArmData:
    """The bodies at and below ``base_link`` of an MJCF file as a UrdfModel, with the joints'
    armature and gravity in the base frame (see the module's docstring); errors name ``robot.mjcf``.

    Parameters
    ----------
    path : str or pathlib.Path
        The MJCF file (its includes and assets are resolved by MuJoCo, relative to it).
    base_link : str or None
        The body the arm is fixed to; None for the world body.
    locked : tuple of str
        Joints held at 0 (a gripper's slide joints), merged into the body they hang from.

    Returns
    -------
    MjcfArmData
        The model, its armature and gravity; ConfigError for a file the workbench cannot honour.
    """
    path = Path(path)
    model = _compile(path)
    reader = _Reader(_mujoco(), model, path.name, WORLD if base_link is None else base_link, frozenset(locked))
    return reader.data()


def load_mjcf_arm(path: str | Path, name: str | None = None, base_link: str | None = None,
                  tip_link: str | None = None, locked: tuple[str, ...] = (), payload: tuple | None = None,
                  gravity=None, friction: Friction | None = None,
                  armature: tuple[float, ...] | None = None) -> UrdfArm:
    """The arm of an MJCF file, its joints' armature on M's diagonal; the options are
    ``arm_from_model``'s, and each None takes the file's value.

    Parameters
    ----------
    path : str or pathlib.Path
        The MJCF file.
    name : str or None
        The arm's name; None for the model's.
    base_link : str or None
        The body the arm is fixed to; None for the world body.
    tip_link : str or None
        The chain's last body; None for the end of the only chain of moving joints.
    locked : tuple of str
        Joints held at 0.
    payload : tuple or None
        The payload mount ``(body, offset)`` (offset in m, in the body's link frame), or None.
    gravity : sequence of float or None
        Gravity in the base frame (m/s^2); None for the model's.
    friction : Friction or None
        The joints' friction; None for the model's damping and frictionloss.
    armature : tuple of float or None
        The joints' armature (kg m^2 each); None for the model's (none when all of it is 0).

    Returns
    -------
    UrdfArm
        The arm; its ``armature`` is the file's joint armature unless ``armature`` is given.
    """
    data = read_mjcf(path, base_link, locked)
    arm = arm_from_model(data.model, KEY, name=name, base_link=data.base_link, tip_link=tip_link, locked=locked,
                         payload=payload, gravity=data.gravity if gravity is None else gravity, friction=friction)
    if armature is None:
        own = data.armature_of(arm.joints)
        armature = own if any(own) else None
    return arm if armature is None else replace(arm, armature=tuple(float(a) for a in armature))

__all__ = ["MjcfArmData", "read_mjcf", "load_mjcf_arm"]
