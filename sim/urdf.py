"""Serial arms described by URDF: the chain from a base link to a tip, its numbers, its limits.

A URDF arm is a fixed-base chain of revolute or continuous joints. Every fixed joint is merged
into the body it hangs from (its link's mass, centre of mass and inertia, exactly as Pinocchio
merges them), and so is every link beyond the tip or off the chain that hangs by fixed joints
(a flange, a hand). A joint listed in ``locked`` (a gripper's fingers) is held at 0 and merged
the same way. Other movable joints are refused, naming the joint: prismatic, planar and
floating ones (unsupported), a second movable branch, a link that is the child of two joints
(a closed chain), a mimic joint on the chain.

The built-in arms are the URDF files of the example-robot-data package (an optional extra,
``pip install 'gainbench[robots]'``): UR5, Panda (its two prismatic finger joints are locked at
0, fingers closed, their 2 x 0.015 kg merged into the hand) and Kinova Gen2 j2s6s200 (joints 1,
4 and 6 are continuous).
"""
from __future__ import annotations

import hashlib
import importlib.metadata as metadata
import json
from dataclasses import dataclass
from pathlib import Path

import casadi as ca
import numpy as np

from . import chain
from .chain import Body, PointLoad
from .errors import ConfigError
from .robot import GRAVITY_MAX, LENGTH_MAX, Friction, armature_line, check_armature, check_friction
from .urdf_parse import UrdfJoint, UrdfLink, UrdfModel, breaks_triangle, principal_moments, quoted, read_urdf

ARM_TYPES = ("revolute", "continuous")
MAX_JOINTS = 12
"""The most arm joints a chain may have: C's Christoffel symbols grow as n^3 and the compiled
loop with them (7 joints compile in seconds, 12 in minutes)."""
SNAP = 1e-14
"""Placement entries this close to 0 or +-1 are made exactly that: the round-off of cos(pi/2) in
an rpy, which the expressions could not fold away otherwise (Panda's M: 1169 -> 745 nodes)."""


@dataclass(frozen=True)
class UrdfPayload:
    """The payload's mount: a point at ``offset`` (m) in link ``link``'s frame; its mass is the
    scenario's. ``load`` is the same point on the body that carries it."""

    link: str
    offset: tuple[float, float, float]
    load: PointLoad


@dataclass(frozen=True)
class UrdfArm:
    """A fixed-base serial arm read from URDF (see the module's docstring).

    ``chain``: one Body per joint, base to tip; ``gravity``: a vector in the base link's frame
    (m/s^2); ``effort_limits`` (N m) and ``velocity_limits`` (rad/s) are the URDF's when every
    joint states one, else None; ``position_limits``: (lower, upper) per joint, rad (infinite
    for continuous joints); ``friction``: the URDF's damping and friction as viscous and
    Coulomb friction (None when all are zero); ``armature``: the reflected rotor inertia of
    each joint (kg m^2), added to M's diagonal in the plant and the nominal model alike, None
    for none (URDF has no element for it: the design file's ``robot.armature``).
    """

    name: str
    source: str
    base_link: str
    tip_link: str
    joints: tuple[str, ...]
    chain: tuple[Body, ...]
    payload: UrdfPayload | None = None
    gravity: tuple[float, float, float] = (0.0, 0.0, -9.81)
    effort_limits: tuple[float, ...] | None = None
    velocity_limits: tuple[float, ...] | None = None
    position_limits: tuple[tuple[float, float], ...] = ()
    friction: Friction | None = None
    locked: tuple[str, ...] = ()
    armature: tuple[float, ...] | None = None

    @property
    def n(self) -> int:
        return len(self.chain)

    def fingerprint(self) -> str:
        """SHA-256 of what the arm is (every body's numbers, the joints, limits, payload mount,
        gravity, friction), not of its file: a campaign whose URDF changed cannot be resumed,
        one whose URDF was only reformatted can."""
        def numbers(value):
            return [float(x) for x in np.ravel(np.asarray(value, float))]

        data = {"joints": list(self.joints), "base": self.base_link, "tip": self.tip_link,
                "bodies": [[b.joint, numbers(b.rotation), numbers(b.translation), numbers(b.axis), float(b.mass),
                            numbers(b.first_moment), numbers(b.inertia)] for b in self.chain],
                "payload": None if self.payload is None else [self.payload.link, numbers(self.payload.offset)],
                "gravity": numbers(self.gravity), "effort": None if self.effort_limits is None else numbers(self.effort_limits),
                "friction": None if self.friction is None else [numbers(self.friction.viscous),
                                                                numbers(self.friction.coulomb),
                                                                float(self.friction.smooth_velocity)],
                "locked": list(self.locked)}
        if self.armature is not None:  # absent when none: an arm without armature keeps its fingerprint
            data["armature"] = numbers(self.armature)
        return hashlib.sha256(json.dumps(data, sort_keys=True).encode()).hexdigest()

    def describe(self) -> list[str]:
        """Lines that describe the arm in a report: its source, chain, bodies, limits, payload."""
        lines = [f"{self.name}: {self.n} joints from {self.source} ({self.base_link} -> {self.tip_link}), gravity "
                 f"{list(self.gravity)} m/s^2 in the base frame"]
        for i, body in enumerate(self.chain):
            limits = f", effort {self.effort_limits[i]:g} N m" if self.effort_limits else ""
            lines.append(f"  joint {i + 1} {body.joint}: moves {body.mass:.4g} kg{limits}")
        if self.locked:
            lines.append(f"  held at 0: {', '.join(self.locked)}")
        if self.payload is not None:
            lines.append(f"  payload on {self.payload.link} at {list(self.payload.offset)} m")
        if self.friction is not None:
            lines.append(f"  friction: viscous {list(self.friction.viscous)}, Coulomb {list(self.friction.coulomb)}")
        if self.armature is not None:
            lines.append(armature_line(self.armature))
        return lines

    def __post_init__(self) -> None:
        if not 1 <= len(self.chain) <= MAX_JOINTS:
            raise ConfigError("robot", f"1 to {MAX_JOINTS} revolute or continuous joints between base_link "
                              f"{quoted(self.base_link)} and tip_link {quoted(self.tip_link)}", len(self.chain))
        g = np.asarray(self.gravity, dtype=float)
        if g.shape != (3,) or not np.linalg.norm(g) <= GRAVITY_MAX:
            raise ConfigError("robot.gravity", f"a vector [x, y, z] of at most {GRAVITY_MAX:g} m/s^2",
                              list(self.gravity))
        if self.friction is not None:
            check_friction(self.friction, self.n)
        check_armature(self.armature, self.n)


# ----- the tree --------------------------------------------------------------------------------

@dataclass(frozen=True)
class _Tree:
    """A URDF model as a tree: the joint above each link and the joints below it."""

    model: UrdfModel
    key: str
    links: dict[str, UrdfLink]
    above: dict[str, UrdfJoint]
    below: dict[str, list[UrdfJoint]]

    def fail(self, what: str, expected: str, got: object = None) -> ConfigError:
        return ConfigError(self.key, f"{what} of {self.model.source}: {expected}", got)

    def subtree(self, link: str) -> list[str]:
        """Links at and below ``link``, depth first in file order."""
        out, todo = [], [link]
        while todo:
            current = todo.pop()
            out.append(current)
            todo.extend(j.child for j in reversed(self.below.get(current, [])))
        return out

    def path(self, base: str, tip: str) -> list[UrdfJoint]:
        """The joints from base down to tip (tip below base)."""
        joints, link = [], tip
        while link != base:
            joints.append(self.above[link])
            link = self.above[link].parent
        return joints[::-1]


def _tree(model: UrdfModel, key: str) -> _Tree:
    """Check the model is one tree (every joint's links exist, no link has two parents, one
    root reaching every link) and index it."""
    links = {link.name: link for link in model.links}
    names = set(links)
    above, below = {}, {}
    for j in model.joints:
        for end in (j.parent, j.child):
            if end not in names:
                raise ConfigError(key, f"joint {quoted(j.name)} of {model.source}: links that the file defines", end)
        if j.child in above:
            raise ConfigError(key, f"joint {quoted(j.name)} of {model.source}: a tree of links (its child "
                              f"{quoted(j.child)} is already the child of joint {quoted(above[j.child].name)}: a "
                              "closed chain is not supported)", j.name)
        above[j.child] = j
        below.setdefault(j.parent, []).append(j)
    roots = [link.name for link in model.links if link.name not in above]
    if len(roots) != 1:
        raise ConfigError(key, f"{model.source}: one root link (a link that is no joint's child)", roots)
    tree = _Tree(model, key, links, above, below)
    reached = set(tree.subtree(roots[0]))
    if reached != names:
        cut = sorted(names - reached)
        raise ConfigError(key, f"{model.source}: every link connected to the root {quoted(roots[0])} (a loop of joints "
                          "is a closed chain, not supported)", cut[0])
    return tree


def _root(tree: _Tree) -> str:
    return next(link.name for link in tree.model.links if link.name not in tree.above)


def _check_link(tree: _Tree, key: str, link: str, within: str | None = None) -> None:
    if link not in tree.links:
        raise ConfigError(key, f"a link of {tree.model.source}", link)
    if within is not None and link not in tree.subtree(within):
        raise ConfigError(key, f"a link of {tree.model.source} below the base link {quoted(within)}", link)


def _movable(tree: _Tree, link: str, locked: frozenset[str]) -> list[UrdfJoint]:
    """The movable joints at and below ``link``, refusing unsupported ones that are not locked."""
    out = []
    for name in tree.subtree(link):
        for j in tree.below.get(name, []):
            if j.type == "fixed" or j.name in locked:
                continue
            if j.type not in ARM_TYPES:
                raise tree.fail(f"joint {quoted(j.name)}", "a revolute, continuous or fixed joint (prismatic, "
                                "planar and floating joints are not supported; list it in robot.locked_joints to hold "
                                "it at 0)", j.type)
            out.append(j)
    return out


def _first_movable(tree: _Tree, joint: UrdfJoint, moving: set[str]) -> UrdfJoint:
    """``joint`` when it moves, else the first moving joint below it."""
    if joint.name in moving:
        return joint
    return next(j for link in tree.subtree(joint.child) for j in tree.below.get(link, []) if j.name in moving)


def _default_chain(tree: _Tree, base: str, movable: list[UrdfJoint]) -> list[UrdfJoint]:
    """The movable joints below base when they form one path (no movable branch)."""
    moving = {j.name for j in movable}
    carrying = set()  # links with a moving joint below them
    for link in reversed(tree.subtree(base)):  # children before their parents
        if any(j.name in moving or j.child in carrying for j in tree.below.get(link, [])):
            carrying.add(link)
    joints, link = [], base
    while link in carrying:
        branches = [j for j in tree.below.get(link, []) if j.name in moving or j.child in carrying]
        if len(branches) > 1:
            first, second = (_first_movable(tree, j, moving) for j in branches[:2])
            raise tree.fail(f"joint {quoted(second.name)}", f"one serial chain (it branches off at link "
                            f"{quoted(link)}, beside joint {quoted(first.name)}): choose robot.tip_link or lock the "
                            "branch's joints in robot.locked_joints", second.name)
        if branches[0].name in moving:
            joints.append(branches[0])
        link = branches[0].child
    return joints


def _arm_joints(tree: _Tree, base: str, tip: str | None, locked: frozenset[str]) -> list[UrdfJoint]:
    """The arm's joints from base to tip (all movable joints below base when tip is None); every
    other movable joint below base must be locked."""
    movable = _movable(tree, base, locked)
    if tip is None:
        arm = _default_chain(tree, base, movable)
    else:
        arm = [j for j in tree.path(base, tip) if j.type != "fixed" and j.name not in locked]
        on_path = {j.name for j in arm}
        off = [j for j in movable if j.name not in on_path]
        if off:
            raise tree.fail(f"joint {quoted(off[0].name)}", f"a joint on the chain from {quoted(base)} to tip_link "
                            f"{quoted(tip)} (a movable joint off the chain or beyond the tip): lock it in "
                            "robot.locked_joints or choose another tip_link", off[0].name)
    for j in arm:
        if j.mimic is not None:
            raise tree.fail(f"joint {quoted(j.name)}", f"an independent joint (it mimics {quoted(j.mimic)}): lock it "
                            "in robot.locked_joints", j.name)
    return arm


# ----- the bodies ------------------------------------------------------------------------------

def _link_inertia(tree: _Tree, link: str) -> tuple[float, np.ndarray, np.ndarray]:
    """(m, h = m c, I about the link frame's origin) of a link, in its frame."""
    inertial = tree.links[link].inertial
    if inertial is None:
        return 0.0, np.zeros(3), np.zeros((3, 3))
    T = inertial.origin.matrix()
    R, c, m = T[:3, :3], T[:3, 3], inertial.mass
    return m, m * c, R @ inertial.matrix() @ R.T + m * (c @ c * np.eye(3) - np.outer(c, c))


def _moved(m: float, h: np.ndarray, I: np.ndarray, T: np.ndarray):
    """(m, h, I) given about frame B's origin, expressed about frame A's (T = A <- B)."""
    R, r = T[:3, :3], T[:3, 3]
    hR = R @ h
    I_A = R @ I @ R.T + m * (r @ r * np.eye(3) - np.outer(r, r)) + 2 * (hR @ r) * np.eye(3) \
        - np.outer(hR, r) - np.outer(r, hR)
    return m, hR + m * r, I_A


def _snapped(values: np.ndarray) -> np.ndarray:
    out = values.copy()
    for target in (0.0, 1.0, -1.0):
        out[np.abs(out - target) < SNAP] = target
    return out


def _tuple(values: np.ndarray):
    values = np.asarray(values, dtype=float)
    return tuple(_tuple(row) for row in values) if values.ndim > 1 else tuple(float(v) for v in values)


def _bodies(tree: _Tree, base: str, arm: list[UrdfJoint]) -> tuple[list[Body], dict[str, tuple[int, np.ndarray]]]:
    """One Body per arm joint with every link it carries merged in, and where each link below
    base sits: (body index, -1 for the base, and the 4x4 transform body <- link)."""
    index = {j.name: i for i, j in enumerate(arm)}
    parts = [[0.0, np.zeros(3), np.zeros((3, 3))] for _ in arm]
    placements: list[np.ndarray] = [np.eye(4)] * len(arm)
    where: dict[str, tuple[int, np.ndarray]] = {base: (-1, np.eye(4))}
    for link in tree.subtree(base):  # depth first: a link's parent is placed before it
        body, T = where[link]
        if body >= 0:
            m, h, I = _moved(*_link_inertia(tree, link), T)
            parts[body][0] += m
            parts[body][1] = parts[body][1] + h
            parts[body][2] = parts[body][2] + I
        for j in tree.below.get(link, []):
            T_joint = T @ j.origin.matrix()
            if j.name in index:
                placements[index[j.name]] = _snapped(T_joint)
                where[j.child] = (index[j.name], np.eye(4))
            else:  # fixed, or locked at 0
                where[j.child] = (body, T_joint)
    bodies = [Body(j.name, _tuple(P[:3, :3]), _tuple(P[:3, 3]), _tuple(np.asarray(j.axis)), float(m), _tuple(h),
                   _tuple(0.5 * (I + I.T)))
              for j, P, (m, h, I) in zip(arm, placements, parts)]
    return bodies, where


def _check_masses(tree: _Tree, bodies: list[Body]) -> None:
    """M(q) must be positive definite: at q = 0 it is checked numerically (a massless last body,
    or one whose mass lies on its own axis, makes M singular at every q)."""
    M = np.array(ca.evalf(chain.mass_matrix(tuple(bodies), np.zeros(len(bodies)))), dtype=float)
    eig = np.linalg.eigvalsh(M)
    if not eig.min() > 1e-12 * max(1.0, eig.max()):
        weakest = int(np.argmin(np.abs(np.diag(M))))
        raise tree.fail(f"joint {quoted(bodies[weakest].joint)}", "an arm whose every joint moves some inertia (the "
                        "mass matrix at q = 0 is singular: a massless body?)", f"eigenvalues {eig.tolist()}")


def _check_limits(tree: _Tree, arm: list[UrdfJoint]) -> None:
    """An arm joint's <limit> states a positive effort and velocity when it states them (a zero
    would be read as no limit, or would stop the joint; off the arm, fixed and locked joints often
    carry effort="0", which is ignored)."""
    for j in arm:
        for field, unit in (("effort", "N m"), ("velocity", "rad/s")):
            value = None if j.limits is None else getattr(j.limits, field)
            if value is not None and not value > 0:
                raise tree.fail(f"joint {quoted(j.name)} <limit> {field}", f"a positive {field} limit ({unit}) on a "
                                "joint the arm uses", value)


def _check_inertias(tree: _Tree, where: dict[str, tuple[int, np.ndarray]]) -> None:
    """Every link an arm body carries has an inertia a body can have (the triangle inequality of
    its principal moments); links fixed to the base or outside the chain are not used."""
    for link, (body, _) in where.items():
        inertial = tree.links[link].inertial
        if body >= 0 and inertial is not None and breaks_triangle(inertial):
            keys = ("ixx", "ixy", "ixz", "iyy", "iyz", "izz")
            raise tree.fail(f"link {quoted(link)} <inertial> inertia", "an inertia a body can have: principal "
                            "moments that satisfy the triangle inequality (each at most the sum of the other two)",
                            {**dict(zip(keys, inertial.inertia)),
                             "principal moments": [float(f"{m:.6g}") for m in principal_moments(inertial)]})


# ----- the arm ---------------------------------------------------------------------------------

def _limits(arm: list[UrdfJoint], field: str) -> tuple[float, ...] | None:
    values = [getattr(j.limits, field) if j.limits is not None else None for j in arm]
    return tuple(values) if all(v is not None and v > 0 for v in values) else None


def _position_limits(arm: list[UrdfJoint]) -> tuple[tuple[float, float], ...]:
    out = []
    for j in arm:
        lim = j.limits
        if j.type == "continuous" or lim is None or lim.lower is None or lim.upper is None or lim.lower >= lim.upper:
            out.append((-np.inf, np.inf))
        else:
            out.append((lim.lower, lim.upper))
    return tuple(out)


def _friction(arm: list[UrdfJoint]) -> Friction | None:
    viscous, coulomb = tuple(j.damping for j in arm), tuple(j.friction for j in arm)
    return Friction(viscous, coulomb) if any(viscous) or any(coulomb) else None


def _payload(tree: _Tree, where: dict, link: str, offset) -> UrdfPayload:
    _check_link(tree, "robot.payload.link", link)
    offset = tuple(float(x) for x in offset)
    if len(offset) != 3 or not all(abs(x) <= LENGTH_MAX for x in offset):
        raise ConfigError("robot.payload.offset", f"[x, y, z] in m, each at most {LENGTH_MAX:g}", list(offset))
    if link not in where or where[link][0] < 0:
        raise ConfigError("robot.payload.link", f"a link of {tree.model.source} that the arm's joints move (not the "
                          "base, nor a link outside the chain's tree)", link)
    body, T = where[link]
    point = (T @ np.array([*offset, 1.0]))[:3]
    return UrdfPayload(link, offset, PointLoad(body, _tuple(point)))


def arm_from_model(model: UrdfModel, key: str, name: str | None = None, base_link: str | None = None,
                   tip_link: str | None = None, locked: tuple[str, ...] = (), payload: tuple | None = None,
                   gravity=(0.0, 0.0, -9.81), friction: Friction | None = None,
                   armature: tuple[float, ...] | None = None) -> UrdfArm:
    """The UrdfArm of a parsed URDF: the chain from ``base_link`` (default: the root) to
    ``tip_link`` (default: the end of the only chain of movable joints), ``locked`` joints held
    at 0, the payload mount ``(link, offset)``, gravity in the base frame, and ``friction``
    replacing the URDF's damping and friction when given, and ``armature`` (kg m^2 per joint)
    on M's diagonal.

    Parameters
    ----------
    model : UrdfModel
        The parsed URDF.
    key : str
        The configuration key that named the file, for the messages.
    name : str or None
        The arm's name; None for the URDF's.
    base_link : str or None
        The chain's fixed base link.
    tip_link : str or None
        The chain's last link.
    locked : tuple of str
        Movable joints held at 0 rad.
    payload : tuple or None
        The payload mount ``(link, offset)`` (offset in m, in that link's frame), or None.
    gravity : tuple of float
        Gravity's acceleration in the base frame (m/s^2).
    friction : Friction or None
        The joints' friction; None for the URDF's damping and friction.
    armature : tuple of float or None
        The reflected rotor inertia per joint (kg m^2); None for none.

    Returns
    -------
    UrdfArm
        The arm.
    """
    tree = _tree(model, key)
    joints = {item.name: item for item in model.joints}
    for j in locked:
        if j not in joints:
            raise ConfigError("robot.locked_joints", f"joints of {model.source}", j)
        if joints[j].type == "fixed":
            raise ConfigError("robot.locked_joints", f"movable joints of {model.source} (joint {quoted(j)} is fixed: "
                              "it is merged already)", j)
    base = _root(tree) if base_link is None else base_link
    _check_link(tree, "robot.base_link", base)
    if tip_link is not None:
        _check_link(tree, "robot.tip_link", tip_link, within=base)
    arm = _arm_joints(tree, base, tip_link, frozenset(locked))
    if not 1 <= len(arm) <= MAX_JOINTS:
        raise ConfigError("robot.tip_link" if tip_link else key, f"1 to {MAX_JOINTS} revolute or continuous joints "
                          f"in the chain below {quoted(base)} of {model.source}", len(arm))
    _check_limits(tree, arm)
    bodies, where = _bodies(tree, base, arm)
    _check_inertias(tree, where)
    _check_masses(tree, bodies)
    tip = tip_link or arm[-1].child
    return UrdfArm(
        name=name or _label(model), source=model.source, base_link=base, tip_link=tip,
        joints=tuple(j.name for j in arm), chain=tuple(bodies),
        payload=None if payload is None else _payload(tree, where, *payload), gravity=tuple(float(x) for x in gravity),
        effort_limits=_limits(arm, "effort"), velocity_limits=_limits(arm, "velocity"),
        position_limits=_position_limits(arm), friction=friction if friction is not None else _friction(arm),
        locked=tuple(locked), armature=None if armature is None else tuple(float(a) for a in armature))


def _label(model: UrdfModel) -> str:
    """The URDF's robot name when it is a label (1 to 100 printable characters), else its file's."""
    name = model.name
    return name if 1 <= len(name) <= 100 and name.isprintable() else Path(model.source).stem[:100] or "urdf_arm"


def load_urdf_arm(path: str | Path, **options) -> UrdfArm:
    """The arm of a URDF file (``options`` as for ``arm_from_model``); errors name ``robot.urdf``.

    Parameters
    ----------
    path : str or pathlib.Path
        The URDF file.
    **options
        Keywords of ``arm_from_model``.

    Returns
    -------
    UrdfArm
        The arm.
    """
    return arm_from_model(read_urdf(Path(path), "robot.urdf"), "robot.urdf", **options)


# ----- built-in arms ---------------------------------------------------------------------------

@dataclass(frozen=True)
class BuiltinArm:
    """A URDF of example-robot-data: its path in the package's robots folder, the joints held at 0."""

    path: str
    locked: tuple[str, ...] = ()
    description: str = ""


URDF_BUILTINS = {
    "ur5": BuiltinArm("ur_description/urdf/ur5_robot.urdf", description="Universal Robots UR5, 6 joints, tool0 flange"),
    "panda": BuiltinArm("panda_description/urdf/panda.urdf", ("panda_finger_joint1", "panda_finger_joint2"),
                        "Franka Emika Panda, 7 joints; fingers locked closed (held at 0)"),
    "kinova": BuiltinArm("kinova_description/robots/kinova.urdf",
                         description="Kinova Gen2 j2s6s200, 6 joints (1, 4, 6 continuous)"),
}
ROBOTS_EXTRA = "robots"
ROBOTS_FOLDER = "cmeel.prefix/share/example-robot-data/robots"


def robots_folder() -> Path:
    """The robots folder of the installed example-robot-data package (it ships plain files; no
    loader module and no download are needed).

    Returns
    -------
    pathlib.Path
        The folder; ConfigError if the package is not installed.
    """
    try:
        dist = metadata.distribution("example-robot-data")
    except metadata.PackageNotFoundError:
        raise ConfigError("robot.builtin", f"the example-robot-data package for the built-in URDF arms: "
                          f"pip install 'gainbench[{ROBOTS_EXTRA}]'", "not installed") from None
    return Path(str(dist.locate_file(ROBOTS_FOLDER)))


def builtin_arm_path(name: str) -> Path:
    """The URDF file of a built-in arm.

    Parameters
    ----------
    name : str
        A key of ``URDF_BUILTINS``; another raises ConfigError.

    Returns
    -------
    pathlib.Path
        The URDF file.
    """
    if name not in URDF_BUILTINS:
        raise ConfigError("robot.builtin", f"one of {sorted(URDF_BUILTINS)}", name)
    path = robots_folder() / URDF_BUILTINS[name].path
    if not path.is_file():
        raise ConfigError("robot.builtin", f"example-robot-data with {URDF_BUILTINS[name].path} (reinstall "
                          f"'gainbench[{ROBOTS_EXTRA}]')", str(path))
    return path


def builtin_arm(builtin: str, **options) -> UrdfArm:
    """A built-in URDF arm; ``options`` as for ``arm_from_model`` (its locked joints are added).

    Parameters
    ----------
    builtin : str
        A key of ``URDF_BUILTINS``.
    **options
        Keywords of ``arm_from_model``.

    Returns
    -------
    UrdfArm
        The arm.
    """
    path = builtin_arm_path(builtin)
    locked = tuple(dict.fromkeys(URDF_BUILTINS[builtin].locked + tuple(options.pop("locked", ()))))
    model = read_urdf(path, "robot.builtin")
    return arm_from_model(model, "robot.builtin", name=options.pop("name", None) or builtin, locked=locked, **options)

__all__ = ["UrdfPayload", "UrdfArm", "arm_from_model", "load_urdf_arm", "BuiltinArm", "URDF_BUILTINS",
           "robots_folder", "builtin_arm_path", "builtin_arm"]
