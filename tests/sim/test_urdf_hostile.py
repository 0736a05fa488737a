"""Hostile URDF files and paths (issue 10, re-audited for URDF arms): every one is a ConfigError
under ``robot.urdf`` (or the key that named the bad part), quickly; none blocks, none is read
past its size limit, none expands entities."""
from __future__ import annotations

import contextlib
import os
import signal
from pathlib import Path

import pytest

from gainbench.sim.errors import ConfigError
from gainbench.sim.urdf import load_urdf_arm

PLANAR = Path(__file__).resolve().parents[2] / "examples" / "planar_two_link.urdf"
TEXT = PLANAR.read_text()
SECONDS = 10  # any case using more CPU than this is a hang (each takes milliseconds; 100 000 links about 3 s)


@contextlib.contextmanager
def time_limit(seconds: int = SECONDS):
    """A hang guard on the process's CPU time (ITIMER_PROF), not the wall clock: a loop that
    never ends burns CPU, while a loaded machine only makes the wall clock run ahead."""
    def expire(signum, frame):
        raise TimeoutError(f"ran past {seconds} s of CPU")
    previous = signal.signal(signal.SIGPROF, expire)
    signal.setitimer(signal.ITIMER_PROF, seconds)
    try:
        yield
    finally:
        signal.setitimer(signal.ITIMER_PROF, 0)
        signal.signal(signal.SIGPROF, previous)


def _edit(old: str, new: str) -> str:
    assert old in TEXT, old
    return TEXT.replace(old, new, 1)


def _laughs() -> str:
    entities = '<!ENTITY l0 "lol">' + "".join(f'<!ENTITY l{i} "{f"&l{i - 1};" * 10}">' for i in range(1, 10))
    return f'<?xml version="1.0"?><!DOCTYPE r [{entities}]><robot name="&l9;"><link name="a"/></robot>'


def _chain(links: int) -> str:
    body = "".join(f'<link name="l{i}"/><joint name="j{i}" type="fixed"><parent link="l{i}"/><child link="l{i + 1}"/>'
                   "</joint>" for i in range(links))
    return f'<robot name="r">{body}<link name="l{links}"/></robot>'


HOSTILE_TEXTS = {
    "empty": b"",
    "binary": bytes(range(256)) * 4,
    "utf-16": TEXT.encode("utf-16"),
    "not xml": b"hello world",
    "truncated": TEXT[: len(TEXT) // 2].encode(),
    "billion laughs": _laughs().encode(),
    "quadratic blowup": (f'<?xml version="1.0"?><!DOCTYPE r [<!ENTITY a "{"x" * 50_000}">]>'
                         f'<robot name="{"&a;" * 50_000}"/>').encode(),
    "external entity": b'<?xml version="1.0"?><!DOCTYPE r [<!ENTITY x SYSTEM "file:///etc/passwd">]>'
                       b'<robot name="&x;"><link name="a"/></robot>',
    "parameter entity": b'<?xml version="1.0"?><!DOCTYPE r [<!ENTITY % p SYSTEM "file:///etc/passwd"> %p;]><robot/>',
    "deep nesting": ('<robot name="r">' + "<a>" * 100_000 + "</a>" * 100_000 + "</robot>").encode(),
    "100 000 fixed links": _chain(100_000).encode(),
    "not a robot": TEXT.replace("<robot", "<robo").replace("</robot>", "</robo>").encode(),
    "mass nan": _edit('<mass value="1.0"/>', '<mass value="nan"/>').encode(),
    "mass 1e308": _edit('<mass value="1.0"/>', '<mass value="1e308"/>').encode(),
    "mass negative": _edit('<mass value="1.0"/>', '<mass value="-1"/>').encode(),
    "mass of a million digits": _edit('<mass value="1.0"/>', f'<mass value="{"1" * 1_000_000}"/>').encode(),
    "inertia not positive semi-definite": _edit('ixx="0" ixy="0"', 'ixx="1" ixy="5"').encode(),
    "inertia negative diagonal": _edit('ixx="0" ixy="0"', 'ixx="-1" ixy="0"').encode(),
    "origin of two numbers": _edit('<origin xyz="1 0 0"/>\n    <axis', '<origin xyz="1 2"/>\n    <axis').encode(),
    "origin nan": _edit('<origin xyz="1 0 0"/>\n    <axis', '<origin xyz="nan 0 0"/>\n    <axis').encode(),
    "rpy 1e308": _edit('rpy="1.5707963267948966 0 0"', 'rpy="1e308 0 0"').encode(),
    "axis zero": _edit('<axis xyz="0 0 1"/>', '<axis xyz="0 0 0"/>').encode(),
    "axis nan": _edit('<axis xyz="0 0 1"/>', '<axis xyz="nan 0 1"/>').encode(),
    "effort negative": _edit('effort="200"', 'effort="-1"').encode(),
    "velocity nan": _edit('velocity="10"', 'velocity="nan"').encode(),
    "damping negative": _edit('<limit effort="200" velocity="10"/>',
                              '<limit effort="200" velocity="10"/><dynamics damping="-1"/>').encode(),
    "duplicate link": _edit('<link name="tip"/>', '<link name="tip"/><link name="tip"/>').encode(),
    "duplicate joint": _edit('<joint name="tip_mount"', '<joint name="joint2"').encode(),
    "joint to a missing link": _edit('<child link="tip"/>', '<child link="nope"/>').encode(),
    "two parents": _edit('<child link="tip"/>', '<child link="link2"/>').encode(),
}


@pytest.mark.parametrize("name", HOSTILE_TEXTS)
def test_a_hostile_urdf_text_is_one_config_error(name, tmp_path):
    file = tmp_path / "arm.urdf"
    file.write_bytes(HOSTILE_TEXTS[name])
    with time_limit(), pytest.raises(ConfigError) as caught:
        load_urdf_arm(file, payload=("tip", (0.0, 0.0, 0.0)))
    assert caught.value.key == "robot.urdf"
    assert "\n" not in str(caught.value) and len(str(caught.value)) < 1000


def _fifo(tmp_path: Path) -> Path:
    os.mkfifo(tmp_path / "fifo.urdf")
    return tmp_path / "fifo.urdf"


def _loop(tmp_path: Path) -> Path:
    os.symlink(tmp_path / "loop.urdf", tmp_path / "loop.urdf")
    return tmp_path / "loop.urdf"


HOSTILE_PATHS = {
    "a FIFO (would block the open for ever)": _fifo,
    "a symlink loop": _loop,
    "a directory": lambda tmp_path: tmp_path,
    "missing": lambda tmp_path: tmp_path / "nope.urdf",
    "under a file": lambda tmp_path: Path(__file__) / "arm.urdf",
    "a NUL byte": lambda tmp_path: tmp_path / "a\x00b.urdf",
    "/dev/zero": lambda tmp_path: Path("/dev/zero"),
    "/dev/urandom": lambda tmp_path: Path("/dev/urandom"),
    "/dev/null": lambda tmp_path: Path("/dev/null"),
}


@pytest.mark.parametrize("name", HOSTILE_PATHS)
def test_a_urdf_path_that_is_no_regular_file_is_refused_without_blocking(name, tmp_path):
    with time_limit(), pytest.raises(ConfigError, match="robot.urdf: expected a (readable|regular) URDF file"):
        load_urdf_arm(HOSTILE_PATHS[name](tmp_path))


def test_locking_a_fixed_joint_is_refused():
    with pytest.raises(ConfigError, match="robot.locked_joints: expected movable joints.*'tip_mount' is fixed"):
        load_urdf_arm(PLANAR, locked=("tip_mount",))
