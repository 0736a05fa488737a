"""Read the parts of a URDF file that rigid-body dynamics needs: links' inertials and joints.

The standard library's ElementTree is enough for that, and ``sim`` depends on numpy, casadi and
scipy only: yourdfpy, the maintained parser on the package index, adds nothing the dynamics
uses, imports in 2 to 4 s (it pulls in trimesh) and returns joint damping as a string.
Visuals, collisions, meshes, transmissions and simulator tags are ignored. Every malformed
value is a ConfigError under the key that named the file (``robot.urdf`` or ``robot.builtin``),
naming the element of the URDF.

Robot files are checked as strictly as design files. Every number is an XML Schema double
(``xsd_double``: ``1_0``, hex, ``inf`` or ``Infinity`` and trailing junk are refused, though
Python's float() reads some of them) and finite (``INF`` and ``NaN`` are XML Schema doubles,
but no mass, inertia, origin, axis, limit, damping or friction may be one). Every inertia is
positive semi-definite, and a revolute joint's limit has lower <= upper. Whether an inertia is
one a body can have (``breaks_triangle``) is asked of the links an arm moves (sim/urdf.py): real
files give placeholder inertias to links no arm uses (a quadruped's base, a camera).

Conventions are the URDF specification's: a pose is xyz (m) then fixed-axis roll, pitch, yaw
(R = Rz(yaw) Ry(pitch) Rx(roll)); an inertia is about the centre of mass, in the inertial
frame; a joint's axis is in the joint frame (default x).
"""
from __future__ import annotations

import re
import xml.etree.ElementTree as ET
from collections import Counter
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .errors import ConfigError, shorten
from .input_files import read_robot_file
from .robot import INERTIA_MAX, LENGTH_MAX, MASS_MAX
from .schema import MAGNITUDE

MAX_URDF_BYTES = 16 * 2**20
"""The largest URDF file read (16 MiB; a real arm's file is 10 to 100 kB)."""
JOINT_TYPES = ("revolute", "continuous", "prismatic", "fixed", "floating", "planar")
"""The joint types of the URDF specification."""
NAME_SHOWN = 80  # characters of a link's or joint's name quoted in a message
TRIANGLE_RTOL = 1e-4
"""How far (relative to the sum of the principal moments) the largest principal moment of an
inertia may exceed the sum of the other two: rounding of a file's 4 to 7 significant digits, not
a body that cannot exist (the UR5, Panda and Kinova of example-robot-data meet the inequality
exactly; the issue's ixx = iyy = 0.01, izz = 5 breaks it by 99 %)."""
INERTIA_FLOOR = 1e-12
"""kg m^2: an absolute slack of the inertia checks, for inertias that are zero up to round-off."""
XSD_DOUBLE = re.compile(r"[+-]?(?:[0-9]+(?:\.[0-9]*)?|\.[0-9]+)(?:[eE][+-]?[0-9]+)?|[+-]?INF|NaN")
"""The lexical space of XML Schema's double (XSD 1.1, section 3.3.5): ASCII digits with an
optional sign, fraction and exponent, or INF, +INF, -INF, NaN (spelled exactly so)."""
XML_SPACE = re.compile(r"[ \t\r\n]+")
"""XML's white space, which separates the numbers of a list attribute such as xyz."""
DOUBLE_SPELLING = "XML Schema double(s): digits, an optional sign, fraction and exponent (no underscores or hex)"


def xsd_double(text: str) -> float:
    """The value of one XML Schema double.

    Parameters
    ----------
    text : str
        One number as a file writes it, without surrounding white space.

    Returns
    -------
    float
        Its value, infinite or NaN for INF, -INF and NaN (which callers refuse where a finite
        number is needed); ValueError when ``text`` is not in XML Schema's lexical space of
        double (``1_0``, ``0x10``, ``inf``, ``Infinity``, ``nan``, ``1.0abc`` and non-ASCII
        digits are not, though Python's float() reads several of them).
    """
    if XSD_DOUBLE.fullmatch(text) is None:
        raise ValueError(f"not an XML Schema double: {text!r}")
    return float(text)


def quoted(name: str) -> str:
    """A link's or joint's name as messages quote it (a pasted 10 000-character name is cut).

    Parameters
    ----------
    name : str
        The name.

    Returns
    -------
    str
        The name in single quotes, cut to NAME_SHOWN characters.
    """
    return f"'{shorten(name, NAME_SHOWN)}'"


@dataclass(frozen=True)
class Pose:
    """An origin: translation xyz (m) and fixed-axis roll, pitch, yaw (rad)."""

    xyz: tuple[float, float, float] = (0.0, 0.0, 0.0)
    rpy: tuple[float, float, float] = (0.0, 0.0, 0.0)

    def matrix(self) -> np.ndarray:
        """The 4x4 homogeneous transform parent <- child."""
        r, p, y = self.rpy
        cr, sr, cp, sp, cy, sy = np.cos(r), np.sin(r), np.cos(p), np.sin(p), np.cos(y), np.sin(y)
        T = np.eye(4)
        T[:3, :3] = [[cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
                     [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
                     [-sp, cp * sr, cp * cr]]
        T[:3, 3] = self.xyz
        return T


@dataclass(frozen=True)
class Inertial:
    """A link's mass (kg), centre-of-mass frame and inertia about the centre of mass
    (ixx, ixy, ixz, iyy, iyz, izz, kg m^2, in that frame)."""

    mass: float
    origin: Pose
    inertia: tuple[float, float, float, float, float, float]

    def matrix(self) -> np.ndarray:
        ixx, ixy, ixz, iyy, iyz, izz = self.inertia
        return np.array([[ixx, ixy, ixz], [ixy, iyy, iyz], [ixz, iyz, izz]])


def principal_moments(inertial: Inertial) -> tuple[float, float, float]:
    """The principal moments of an inertia, ascending.

    Parameters
    ----------
    inertial : Inertial
        A link's inertial.

    Returns
    -------
    tuple of float
        The eigenvalues of its inertia matrix (kg m^2), smallest first.
    """
    return tuple(float(m) for m in np.linalg.eigvalsh(inertial.matrix()))  # type: ignore[return-value]


def breaks_triangle(inertial: Inertial) -> bool:
    """Whether an inertia is one no body can have: its largest principal moment exceeds the sum of
    the other two by more than rounding (TRIANGLE_RTOL of their sum, and INERTIA_FLOOR).

    Parameters
    ----------
    inertial : Inertial
        A link's inertial (positive semi-definite, as the parser checks).

    Returns
    -------
    bool
        True for an inertia that breaks the triangle inequality (ixx = iyy = 0.01, izz = 5); False
        for every mass distribution's, a point mass's zero inertia and a thin rod's included.
    """
    low, mid, high = principal_moments(inertial)
    return high > low + mid + TRIANGLE_RTOL * (low + mid + high) + INERTIA_FLOOR


@dataclass(frozen=True)
class UrdfLink:
    """A <link>: its name and its <inertial>, None when it has none."""

    name: str
    inertial: Inertial | None


@dataclass(frozen=True)
class Limits:
    """A joint's <limit>: position range (rad), effort (N m) and velocity (rad/s); None when absent."""

    lower: float | None = None
    upper: float | None = None
    effort: float | None = None
    velocity: float | None = None


@dataclass(frozen=True)
class UrdfJoint:
    """A <joint>: its type, parent and child links, origin, unit axis, limits, and the damping
    (N m s/rad) and friction (N m) of its <dynamics>."""

    name: str
    type: str
    parent: str
    child: str
    origin: Pose
    axis: tuple[float, float, float]
    limits: Limits | None
    damping: float = 0.0
    friction: float = 0.0
    mimic: str | None = None  # the joint this one follows, when it has a <mimic>


@dataclass(frozen=True)
class UrdfModel:
    """The links and joints of a URDF file, in file order; ``source`` names it in messages."""

    name: str
    links: tuple[UrdfLink, ...]
    joints: tuple[UrdfJoint, ...]
    source: str



class _Reader:
    """Turns one URDF document into a UrdfModel; errors name ``key`` and the element."""

    def __init__(self, key: str, source: str):
        self.key, self.source = key, source

    def fail(self, where: str, expected: str, got: object) -> ConfigError:
        return ConfigError(self.key, f"{where} of {self.source}: {expected}", got)

    def attribute(self, element: ET.Element, name: str, where: str) -> str:
        value = element.get(name)
        if value is None:
            raise self.fail(where, f"a '{name}' attribute", None)
        return value

    def numbers(self, text: str, count: int, where: str, limit: float = MAGNITUDE) -> tuple[float, ...]:
        """``count`` finite numbers of magnitude at most ``limit``, XML Schema doubles separated by
        XML white space (INF and NaN are refused with the numbers too large)."""
        words = XML_SPACE.split(text.strip(" \t\r\n"))
        try:
            values = tuple(xsd_double(word) for word in words)
        except ValueError:
            raise self.fail(where, f"{count} number(s) written as {DOUBLE_SPELLING}", text) from None
        if len(values) != count or not all(abs(v) <= limit for v in values):  # NaN fails the comparison
            raise self.fail(where, f"{count} finite number(s) of magnitude at most {limit:g}", text)
        return values

    def number(self, element: ET.Element, name: str, where: str, default: float | None = None,
               low: float = -MAGNITUDE, high: float = MAGNITUDE) -> float | None:
        text = element.get(name)
        if text is None:
            return default
        (value,) = self.numbers(text, 1, f"{where} {name}")
        if not low <= value <= high:
            raise self.fail(f"{where} {name}", f"a number in [{low:g}, {high:g}]", text)
        return value

    def pose(self, element: ET.Element | None, where: str) -> Pose:
        if element is None:
            return Pose()
        xyz = self.numbers(element.get("xyz", "0 0 0"), 3, f"{where} origin xyz", LENGTH_MAX)
        rpy = self.numbers(element.get("rpy", "0 0 0"), 3, f"{where} origin rpy", 1e3)
        return Pose(xyz, rpy)  # type: ignore[arg-type]

    def inertial(self, element: ET.Element | None, where: str) -> Inertial | None:
        if element is None:
            return None
        where = f"{where} <inertial>"
        mass_el, inertia_el = element.find("mass"), element.find("inertia")
        mass = 0.0 if mass_el is None else self.number(mass_el, "value", f"{where} mass", 0.0, 0.0, MASS_MAX)
        keys = ("ixx", "ixy", "ixz", "iyy", "iyz", "izz")
        inertia = (0.0,) * 6 if inertia_el is None else tuple(
            self.number(inertia_el, k, f"{where} inertia", 0.0, -INERTIA_MAX, INERTIA_MAX) for k in keys)
        result = Inertial(mass, self.pose(element.find("origin"), where), inertia)  # type: ignore[arg-type]
        if np.linalg.eigvalsh(result.matrix()).min() < -INERTIA_FLOOR * max(1.0, np.abs(inertia).max()):
            raise self.fail(f"{where} inertia", "a positive semi-definite inertia matrix", dict(zip(keys, inertia)))
        return result

    def link(self, element: ET.Element) -> UrdfLink:
        name = self.attribute(element, "name", "a <link>")
        return UrdfLink(name, self.inertial(element.find("inertial"), f"link {quoted(name)}"))

    def axis(self, element: ET.Element | None, where: str, fixed: bool) -> tuple[float, float, float]:
        """The unit axis (a fixed joint's is ignored, and may be zero)."""
        if element is None:
            return (1.0, 0.0, 0.0)
        xyz = np.array(self.numbers(element.get("xyz", "1 0 0"), 3, f"{where} axis xyz"))
        norm = float(np.linalg.norm(xyz))
        if fixed:
            return tuple(float(c) for c in xyz)  # type: ignore[return-value]
        if not norm > 1e-9:
            raise self.fail(f"{where} axis xyz", "a non-zero axis", element.get("xyz"))
        return tuple(float(c) for c in xyz / norm)  # type: ignore[return-value]

    def limits(self, element: ET.Element | None, where: str) -> Limits | None:
        if element is None:
            return None
        where = f"{where} <limit>"
        return Limits(self.number(element, "lower", where), self.number(element, "upper", where),
                      self.number(element, "effort", where, low=0.0), self.number(element, "velocity", where, low=0.0))

    def joint(self, element: ET.Element) -> UrdfJoint:
        name = self.attribute(element, "name", "a <joint>")
        where = f"joint {quoted(name)}"
        kind = self.attribute(element, "type", where)
        if kind not in JOINT_TYPES:
            raise self.fail(f"{where} type", f"one of {list(JOINT_TYPES)}", kind)
        ends = {}
        for tag in ("parent", "child"):
            end = element.find(tag)
            if end is None:
                raise self.fail(where, f"a <{tag} link=...> element", None)
            ends[tag] = self.attribute(end, "link", f"{where} <{tag}>")
        dynamics, mimic = element.find("dynamics"), element.find("mimic")
        damping = 0.0 if dynamics is None else self.number(dynamics, "damping", f"{where} <dynamics>", 0.0, low=0.0)
        friction = 0.0 if dynamics is None else self.number(dynamics, "friction", f"{where} <dynamics>", 0.0, low=0.0)
        follows = None if mimic is None else self.attribute(mimic, "joint", f"{where} <mimic>")
        limit = element.find("limit")
        limits = self.limits(limit, where)
        if kind == "revolute" and limits is not None and limits.lower is not None and limits.upper is not None \
                and limits.lower > limits.upper:
            raise self.fail(f"{where} <limit>", "lower at most upper (rad)",
                            {"lower": limit.get("lower"), "upper": limit.get("upper")})
        return UrdfJoint(name, kind, ends["parent"], ends["child"], self.pose(element.find("origin"), where),
                         self.axis(element.find("axis"), where, kind == "fixed"), limits, damping, friction, follows)

    def model(self, root: ET.Element) -> UrdfModel:
        if root.tag != "robot":
            raise self.fail("the document", "a <robot> root element (a URDF; xacro files must be expanded first)",
                            root.tag)
        links = tuple(self.link(e) for e in root.findall("link"))
        joints = tuple(self.joint(e) for e in root.findall("joint"))
        for kind, items in (("link", links), ("joint", joints)):
            twice = sorted(name for name, count in Counter(item.name for item in items).items() if count > 1)
            if twice:
                raise self.fail(f"{kind} names", f"each {kind} named once", twice[0])
        return UrdfModel(root.get("name", ""), links, joints, self.source)


def parse_urdf(text: str, key: str, source: str) -> UrdfModel:
    """The UrdfModel of URDF text; ``key`` (the configuration key that named it) and ``source``
    (its file name) go into the messages.

    Parameters
    ----------
    text : str
        The URDF document.
    key : str
        The configuration key that named it.
    source : str
        Its file name.

    Returns
    -------
    UrdfModel
        The model; ConfigError for a document that is no valid URDF.
    """
    reader = _Reader(key, source)
    try:
        root = ET.fromstring(text)
    except ET.ParseError as exc:
        raise reader.fail("the document", "well-formed XML", str(exc)) from None
    return reader.model(root)


def read_urdf(path: Path, key: str) -> UrdfModel:
    """Read and parse a URDF file (a regular file of at most MAX_URDF_BYTES, UTF-8).

    Parameters
    ----------
    path : pathlib.Path
        The URDF file.
    key : str
        The configuration key that named it, for the messages.

    Returns
    -------
    UrdfModel
        The model.
    """
    raw = read_robot_file(path, key, "URDF", MAX_URDF_BYTES)
    try:
        text = raw.decode("utf-8-sig")
    except UnicodeDecodeError:
        raise ConfigError(key, "a URDF file in UTF-8", str(path)) from None
    return parse_urdf(text, key, path.name)

__all__ = ["xsd_double", "quoted", "Pose", "Inertial", "principal_moments", "breaks_triangle", "UrdfLink", "Limits",
           "UrdfJoint", "UrdfModel", "parse_urdf", "read_urdf"]
