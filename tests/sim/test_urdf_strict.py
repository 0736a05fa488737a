"""Robot files checked like design files (issue 20, item 4): a joint the arm uses with effort or
velocity <= 0, a revolute joint with lower > upper, a link of the arm whose inertia no body can
have, and a number that is not an XML Schema double are each refused with one line naming the
file, the element and what was expected; no message carries a raw control character. What real
files do and stays accepted (effort="0" off the arm, a point mass, a thin rod, rounding, XML
white space) is checked beside each refusal."""
from __future__ import annotations

import math
from pathlib import Path

import pytest

from gainbench.sim.errors import ConfigError, one_line
from gainbench.sim.urdf import URDF_BUILTINS, builtin_arm, load_urdf_arm
from gainbench.sim.urdf_parse import Inertial, Pose, breaks_triangle, parse_urdf, xsd_double

PLANAR = Path(__file__).resolve().parents[2] / "examples" / "planar_two_link.urdf"
TEXT = PLANAR.read_text()
LINK1_INERTIA = '<inertia ixx="0" ixy="0" ixz="0" iyy="0.0833" iyz="0" izz="0.0833"/>'


def _edit(old: str, new: str, text: str = TEXT) -> str:
    assert old in text, old
    return text.replace(old, new, 1)


def _load(text: str, tmp_path: Path, name: str = "arm.urdf", **options):
    file = tmp_path / name
    file.write_text(text)
    return load_urdf_arm(file, payload=("tip", (0.0, 0.0, 0.0)), **options)


def _refused(text: str, tmp_path: Path, *words: str, name: str = "arm.urdf") -> str:
    with pytest.raises(ConfigError) as caught:
        _load(text, tmp_path, name)
    message = str(caught.value)
    assert caught.value.key == "robot.urdf"
    assert message.isprintable() and len(message) < 1000, message
    assert all(word in message for word in words), message
    return message


def _revolute(lower: str, upper: str, text: str = TEXT) -> str:
    """joint1 made revolute with the given limit."""
    text = _edit('<joint name="joint1" type="continuous">', '<joint name="joint1" type="revolute">', text)
    return _edit('<limit effort="200" velocity="10"/>',
                 f'<limit lower="{lower}" upper="{upper}" effort="200" velocity="10"/>', text)


# ----- effort and velocity ----------------------------------------------------------------------

@pytest.mark.parametrize("old, new, field", [
    ('effort="200"', 'effort="0"', "effort"),
    ('effort="80"', 'effort="0.0"', "effort"),
    ('velocity="10"', 'velocity="0"', "velocity"),
    ('effort="200"', 'effort="-0"', "effort"),
])
def test_an_arm_joint_with_zero_effort_or_velocity_is_refused_naming_the_joint(old, new, field, tmp_path):
    joint = "joint1" if old != 'effort="80"' else "joint2"
    _refused(_edit(old, new), tmp_path, f"joint '{joint}' <limit> {field}", "arm.urdf",
             f"a positive {field} limit")


def test_a_negative_effort_stays_refused_anywhere_in_the_file(tmp_path):
    off_arm = _edit('<origin xyz="1 0 0"/>\n  </joint>\n  <link name="tip"/>',
                    '<origin xyz="1 0 0"/>\n    <limit effort="-1" velocity="0"/>\n  </joint>\n  <link name="tip"/>')
    _refused(off_arm, tmp_path, "joint 'tip_mount' <limit> effort", "[0, ")


def test_effort_zero_off_the_arm_is_ignored_as_before(tmp_path):
    """Real files give fixed joints (and locked fingers) <limit effort="0" velocity="0">."""
    fixed = _edit('<origin xyz="1 0 0"/>\n  </joint>\n  <link name="tip"/>',
                  '<origin xyz="1 0 0"/>\n    <limit effort="0" velocity="0" lower="0" upper="0"/>\n  </joint>\n'
                  '  <link name="tip"/>')
    arm = _load(fixed, tmp_path)
    assert arm.effort_limits == (200.0, 80.0) and arm.velocity_limits == (10.0, 10.0)


def test_the_built_in_arms_state_positive_limits():
    for name in URDF_BUILTINS:
        arm = builtin_arm(name)
        assert arm.effort_limits is not None and min(arm.effort_limits) > 0, name
        assert arm.velocity_limits is not None and min(arm.velocity_limits) > 0, name


# ----- position limits --------------------------------------------------------------------------

def test_a_revolute_joint_with_lower_above_upper_is_refused(tmp_path):
    message = _refused(_revolute("1", "-1"), tmp_path, "joint 'joint1' <limit>", "arm.urdf", "lower at most upper")
    assert "'lower': '1'" in message and "'upper': '-1'" in message


def test_a_revolute_joint_off_the_arm_with_lower_above_upper_is_refused_too():
    side = ('<joint name="side" type="revolute"><parent link="base"/><child link="side_link"/><axis xyz="0 0 1"/>'
            '<limit lower="0.5" upper="0.25" effort="1" velocity="1"/></joint><link name="side_link"/>')
    with pytest.raises(ConfigError, match="expected joint 'side' <limit> of t.urdf: lower at most upper"):
        parse_urdf(_edit("</robot>", side + "</robot>"), "robot.urdf", "t.urdf")


def test_equal_limits_and_a_continuous_joint_keep_their_meaning(tmp_path):
    assert _load(_revolute("-1", "1"), tmp_path).position_limits[0] == (-1.0, 1.0)
    assert _load(_revolute("0", "0"), tmp_path).position_limits[0] == (-math.inf, math.inf)  # as before
    continuous = _edit('<limit effort="200" velocity="10"/>', '<limit lower="1" upper="-1" effort="200" velocity="10"/>')
    assert _load(continuous, tmp_path).position_limits[0] == (-math.inf, math.inf)  # no range: ignored


# ----- inertia ----------------------------------------------------------------------------------

def _inertia(ixx: str, iyy: str, izz: str, ixy: str = "0") -> str:
    return f'<inertia ixx="{ixx}" ixy="{ixy}" ixz="0" iyy="{iyy}" iyz="0" izz="{izz}"/>'


def test_the_issues_inertia_that_breaks_the_triangle_inequality_is_refused(tmp_path):
    message = _refused(_edit(LINK1_INERTIA, _inertia("0.01", "0.01", "5")), tmp_path,
                       "link 'link1' <inertial> inertia", "arm.urdf", "triangle inequality")
    assert "principal moments" in message and "5.0" in message


def test_a_triangle_breaking_inertia_in_a_fixed_link_the_arm_carries_is_refused(tmp_path):
    motor = '<inertia ixx="0" ixy="0" ixz="0" iyy="0" iyz="0" izz="0"/>'
    _refused(_edit(motor, _inertia("1e-4", "1e-4", "1e-3")), tmp_path, "link 'motor2' <inertial> inertia")


def test_a_rotated_triangle_breaking_inertia_is_refused():
    # ixx = iyy = 0.5 with ixy = 0.45: principal moments 0.05, 0.95 and izz = 1.2 > 1.0
    inertial = Inertial(1.0, Pose(), (0.5, 0.45, 0.0, 0.5, 0.0, 1.2))
    assert breaks_triangle(inertial)
    assert not breaks_triangle(Inertial(1.0, Pose(), (0.5, 0.45, 0.0, 0.5, 0.0, 0.99)))


def test_a_placeholder_inertia_on_a_link_no_arm_moves_is_ignored(tmp_path):
    """Real files give a quadruped's base or a camera ixx = iyy = 0, izz > 0; the arm never uses it."""
    base = _edit('<link name="base"/>', f'<link name="base"><inertial><mass value="1e-6"/>{_inertia("0", "0", "3e-6")}'
                 '</inertial></link>')
    assert _load(base, tmp_path).n == 2


@pytest.mark.parametrize("ixx, iyy, izz, accepted", [
    ("0", "0", "0", True),  # a point mass (the example's motor), or a massless dummy link
    ("0", "0.0833", "0.0833", True),  # a thin rod: the inequality holds with equality
    ("0", "0.0833", "0.08330001", True),  # the same rod with the rounding of a 7-digit file
    ("0.0416", "0.0417", "0.0833", True),  # a flat plate rounded to 3 digits (1 part in 833)
    ("0", "0.0833", "0.0834", False),  # 6e-4 of the trace: a body that cannot exist
    ("0.01", "0.02", "0.0302", False),
])
def test_the_triangle_inequality_allows_rounding_only(ixx, iyy, izz, accepted, tmp_path):
    text = _edit(LINK1_INERTIA, _inertia(ixx, iyy, izz))
    if accepted:
        assert _load(text, tmp_path).n == 2
    else:
        _refused(text, tmp_path, "link 'link1' <inertial> inertia", "triangle inequality")


def test_a_massless_dummy_link_with_zero_inertia_stays_accepted(tmp_path):
    dummy = _edit('<link name="tip"/>', '<link name="tip"><inertial><mass value="0"/>'
                  f'{_inertia("0", "0", "0")}</inertial></link>')
    assert _load(dummy, tmp_path).chain[1].mass == pytest.approx(1.0)


def test_the_real_arms_inertias_load():
    for name in URDF_BUILTINS:
        assert builtin_arm(name).n >= 6, name


# ----- numbers ----------------------------------------------------------------------------------

@pytest.mark.parametrize("text, value", [
    ("1", 1.0), ("+1.0", 1.0), ("-0", 0.0), ("1.", 1.0), (".5", 0.5), ("1e3", 1e3), ("1.5E-3", 1.5e-3),
    ("007", 7.0), ("-.5e+1", -5.0), ("INF", math.inf), ("-INF", -math.inf), ("+INF", math.inf),
])
def test_xml_schema_doubles_are_read(text, value):
    assert xsd_double(text) == value


@pytest.mark.parametrize("text", [
    "1_0", "1_000.5", "0x10", "0x1p3", "inf", "-inf", "Infinity", "infinity", "+Inf", "nan", "NAN", "nan(1)",
    "1.0abc", "1e", "e3", ".", "+", "", "1..0", "1e5.5", "1,5", "\u0661", "\uff11", "1\u00a0", " 1", "1 ",
    "--1", "1e+-3", "0b1", "1j",
])
def test_what_is_no_xml_schema_double_is_refused(text):
    with pytest.raises(ValueError):
        xsd_double(text)
    assert math.isnan(xsd_double("NaN"))


PLACES = {
    "mass": ('<mass value="1.0"/>', '<mass value="{}"/>', "link 'link1' <inertial> mass value"),
    "inertia": ('iyy="0.0833"', 'iyy="{}"', "link 'link1' <inertial> inertia iyy"),
    "origin": ('<origin xyz="0.5 0 0"/>', '<origin xyz="0.5 {} 0"/>', "link 'link1' <inertial> origin xyz"),
    "axis": ('<axis xyz="0 0 1"/>', '<axis xyz="0 {} 1"/>', "joint 'joint1' axis xyz"),
    "effort": ('effort="200"', 'effort="{}"', "joint 'joint1' <limit> effort"),
    "damping": ('<limit effort="200" velocity="10"/>', '<limit effort="200" velocity="10"/><dynamics damping="{}"/>',
                "joint 'joint1' <dynamics> damping"),
}
SPELLINGS = ["1_0", "0x10", "inf", "Infinity", "nan", "1.0abc", "\u0661"]


@pytest.mark.parametrize("place", PLACES)
@pytest.mark.parametrize("spelling", SPELLINGS)
def test_a_number_that_is_no_xml_schema_double_is_refused_everywhere(place, spelling, tmp_path):
    old, new, where = PLACES[place]
    _refused(_edit(old, new.format(spelling)), tmp_path, where, "arm.urdf", "XML Schema double")


@pytest.mark.parametrize("place", PLACES)
@pytest.mark.parametrize("spelling", ["INF", "-INF", "NaN"])
def test_infinite_and_nan_doubles_are_refused_everywhere(place, spelling, tmp_path):
    old, new, where = PLACES[place]
    _refused(_edit(old, new.format(spelling)), tmp_path, where, "arm.urdf", "finite number")


def test_underscores_were_read_as_ten_and_now_are_refused(tmp_path):
    assert float("1_0") == 10.0  # what the file would have meant to Python
    _refused(_edit('<mass value="1.0"/>', '<mass value="1_0"/>'), tmp_path, "mass value", "XML Schema double")


def test_xml_white_space_around_and_between_numbers_is_accepted(tmp_path):
    spaced = _edit('<mass value="1.0"/>', '<mass value="  1.0\t"/>')
    spaced = _edit('<origin xyz="0.5 0 0"/>', '<origin xyz=" 0.5\t 0&#10;0 "/>', spaced)
    assert _load(spaced, tmp_path).chain == _load(TEXT, tmp_path).chain


def test_a_non_breaking_space_between_numbers_is_refused(tmp_path):
    _refused(_edit('<origin xyz="0.5 0 0"/>', '<origin xyz="0.5\u00a00 0"/>'), tmp_path, "origin xyz",
             "XML Schema double")


# ----- one line ---------------------------------------------------------------------------------

FORGED = "gainbench: error: forged"


@pytest.mark.parametrize("control", ["&#10;", "&#13;", "&#9;", "&#x9b;2K", "\x7f", "\u2028", "\u202e", "\x85"])
def test_a_joint_name_with_a_control_character_cannot_forge_a_second_line(control, tmp_path):
    text = TEXT.replace('"joint1"', f'"joint1{control}{FORGED}"').replace('effort="200"', 'effort="0"')
    message = _refused(text, tmp_path, "<limit> effort", FORGED)
    assert len(message.splitlines()) == 1 and "\x9b" not in message and "\x7f" not in message


def test_xml_refuses_an_escape_character_in_a_name_by_itself(tmp_path):
    _refused(TEXT.replace('"joint1"', '"joint1&#27;[2K"'), tmp_path, "well-formed XML")


@pytest.mark.parametrize("control, shown", [("\n", "\\n"), ("\r", "\\r"), ("\x1b[2K", "\\x1b[2K")])
def test_a_file_name_with_a_control_character_cannot_forge_a_second_line(control, shown, tmp_path):
    message = _refused(_edit('effort="200"', 'effort="0"'), tmp_path, f"arm{shown}{FORGED}.urdf",
                       name=f"arm{control}{FORGED}.urdf")
    assert len(message.splitlines()) == 1


def test_a_link_name_with_a_newline_in_an_inertia_message_is_one_line(tmp_path):
    text = TEXT.replace('"link1"', f'"link1&#10;{FORGED}"').replace(LINK1_INERTIA, _inertia("0.01", "0.01", "5"), 1)
    message = _refused(text, tmp_path, "triangle inequality", "link1\\n" + FORGED)
    assert len(message.splitlines()) == 1


def test_every_config_error_is_one_line():
    error = ConfigError("robot.urdf", f"joint 'a\nb' of x\r.urdf: a\ttab \x1b[31m red", "c\nd", file=f"d\n{FORGED}")
    assert str(error).isprintable() and len(str(error).splitlines()) == 1
    assert str(error) == ("d\\ngainbench: error: forged: robot.urdf: expected joint 'a\\nb' of x\\r.urdf: "
                          "a\\ttab \\x1b[31m red, got 'c\\nd'")
    assert one_line("plain é ü 1 m/s^2") == "plain é ü 1 m/s^2"
    assert str(error.moved("robot", "check[1].robot")).count("\n") == 0
