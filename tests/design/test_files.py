"""Design files: the examples load, bad files are one clear error naming the 1-based key path, and
`gainbench schema design` prints a JSON Schema the examples satisfy."""
from __future__ import annotations

import json
import tomllib
from pathlib import Path

import pytest

from gainbench.cli import main
from gainbench.design.files import DesignFile, design_schema, load_design, parse_design
from gainbench.sim.errors import ConfigError

from support.json_schema import KNOWN, keywords, schema_errors

ROOT = Path(__file__).resolve().parents[2]
DESIGNS = sorted(p for p in (ROOT / "examples").glob("*.toml") if "campaign" not in p.name)
LINEAR = (ROOT / "examples" / "paper_linear.toml").read_text()
DATA_ROBOT = """name = "arm"
[[robot.links]]
length = 1.0
mass = 1.0
com = 0.5
inertia = 0.0833
[[robot.links]]
length = 1.0
mass = 1.0
com = 0.5
inertia = 0.0833
[robot.payload]
link = 2
position = 1.0"""
DATA = LINEAR.replace('builtin = "paper_two_link"', DATA_ROBOT)


@pytest.mark.parametrize("path", DESIGNS, ids=lambda p: p.name)
def test_every_example_loads(path):
    design = load_design(path)
    assert design.theta.size == design.family.n_params
    assert len(design.certificate_spec().region.error) == design.robot.n


def test_a_schema_key_for_editors_is_accepted():
    design = parse_design(tomllib.loads('"$schema" = "./design.schema.json"\n' + LINEAR))
    assert design.name == "paper_linear"


def _edit(old: str, new: str, text: str = LINEAR) -> str:
    assert old in text, old
    return text.replace(old, new, 1)


BAD = {
    "unknown key (top)": ("naem = 'x'\n" + LINEAR, "naem", "no such key here; known keys are"),
    "unknown key (robot)": (_edit('builtin = "paper_two_link"', 'builtin = "paper_two_link"\ngravity = 9.8'),
                            "robot.gravity", "known keys are ['armature', 'builtin']"),
    "unknown key (link)": (_edit("inertia = 0.0833\n[robot.payload]", "inertia = 0.0833\nlenght = 1.0\n[robot.payload]",
                                 DATA), "robot.links[2].lenght", "no such key"),
    "unknown key (trajectory)": (_edit('kind = "paper"', 'kind = "paper"\nscale = 2.0'), "trajectory.scale",
                                 "no such key"),
    "unknown key (scenario)": (_edit("dt = 0.001", "dt = 0.001\nsteps = 10"), "scenario.steps", "no such key"),
    "unknown key (controller)": (_edit('family = "linear_pd"', 'family = "linear_pd"\ngain = 1.0'), "controller.gain",
                                 "known keys are ['family', 'gains']"),
    "unknown key (gains)": (_edit("kd = [70.11, 14.6]", "kd = [70.11, 14.6]\nki = [1.0, 1.0]"), "controller.gains.ki",
                            "a parameter of linear_pd"),
    "unknown key (certificate)": (_edit('bounds = "paper"', 'bounds = "paper"\nmargin = 1.0'), "certificate.margin",
                                  "no such key"),
    "wrong type": (_edit("horizon = 10.0", 'horizon = "10"'), "scenario.horizon", "a number"),
    "wrong type (gains)": (_edit("kd = [70.11, 14.6]", 'kd = "fast"'), "controller.gains.kd", "a list"),
    "non-finite number": (_edit("dt = 0.001", "dt = nan"), "scenario.dt", "a finite number"),
    "non-finite gain": (_edit("kd = [70.11, 14.6]", "kd = [70.11, inf]"), "controller.gains.kd[2]", "a finite number"),
    "negative mass": (_edit("mass = 1.0\ncom = 0.5\ninertia = 0.0833\n[robot.payload]",
                            "mass = -1.0\ncom = 0.5\ninertia = 0.0833\n[robot.payload]", DATA),
                      "robot.links[2].mass", "a number >= 0.0"),
    "wrong vector length": (_edit("q0 = [0.0, 0.0]", "q0 = [0.0, 0.0, 0.0]"), "scenario.q0", "a list of 2 numbers"),
    "unknown trajectory kind": (_edit('kind = "paper"', 'kind = "spline"'), "trajectory.kind", "one of ['paper'"),
    "unknown family": (_edit('family = "linear_pd"', 'family = "pid"'), "controller.family", "one of ["),
    "gain vector of the wrong length": (_edit("kd = [70.11, 14.6]", "kd = [70.11]"), "controller.gains.kd",
                                        "a list of 2 numbers (one per joint)"),
    "com outside its link": (_edit("com = 0.5", "com = 1.5", DATA), "robot.links[1].com", "a distance in [0, 1.0]"),
    "payload on a missing link": (_edit("link = 2", "link = 3", DATA), "robot.payload.link", "a link number 1..2"),
    "region of the wrong length": (_edit("error_bound = [1.6, 1.6]", "error_bound = [1.6]"), "certificate.error_bound",
                                   "a list of 2 numbers"),
    "trajectory for 3 joints": (_edit('kind = "paper"', 'kind = "quintic"\nstart = [0, 0, 0]\ngoal = [1, 1, 1]\n'
                                                         "duration = 1.0"), "trajectory", "2 joint trajectories"),
    "missing table": (LINEAR.split("[controller]")[0], "controller", "the key is missing"),
}


@pytest.mark.parametrize("case", BAD)
def test_bad_design_files_name_the_key(case, tmp_path):
    text, key, needle = BAD[case]
    path = tmp_path / "bad.toml"
    path.write_text(text)
    with pytest.raises(ConfigError) as info:
        load_design(path)
    message = str(info.value)
    assert info.value.key == key and info.value.file == str(path), message
    assert message.startswith(f"{path}: {key}: expected ") and needle in message and "\n" not in message


def test_a_long_value_is_shortened(tmp_path, capsys):
    path = tmp_path / "long.toml"
    path.write_text(_edit("horizon = 10.0", f'horizon = "{"x" * 10_000}"'))
    assert main(["simulate", str(path)]) == 2
    err = capsys.readouterr().err
    assert "scenario.horizon: expected a number, got 'xxx" in err and err.rstrip().endswith("...")
    assert len(err) < 300 + len(str(path))


def test_the_printed_schema_validates_the_examples(capsys):
    assert main(["schema", "design"]) == 0
    schema = json.loads(capsys.readouterr().out)
    assert schema == design_schema() and schema["$schema"].startswith("https://json-schema.org/")
    assert keywords(schema) <= KNOWN  # the fallback validator knows every keyword the schema uses
    for path in DESIGNS:
        data = tomllib.loads(path.read_text())
        assert schema_errors(schema, data) == [], path
        DesignFile.model_validate(data)


@pytest.mark.parametrize("old, new", [
    ("horizon = 10.0", "horizn = 10.0"),  # unknown key
    ("dt = 0.001", "dt = -0.001"),  # a negative step
    ('kind = "paper"', 'kind = "spline"'),  # unknown trajectory kind
    ("kd = [70.11, 14.6]", "kq = [70.11, 14.6]"),  # not a gain of linear_pd
])
def test_the_schema_refuses_what_the_loader_refuses(old, new):
    schema = design_schema()
    assert schema_errors(schema, tomllib.loads(_edit(old, new)))


@pytest.mark.parametrize("old, new", [
    ("kd = [70.11, 14.6]", "kd = [70.11, -14.6]"),  # a negative gain: outside the parameter's domain
    ("horizon = 10.0", "horizon = 1e308"),  # beyond the magnitude of any file number
    ('builtin = "paper_two_link"', DATA_ROBOT.replace("length = 1.0\nmass = 1.0", "length = 1.0\nmass = 1e6", 1)),
])
def test_the_schema_states_the_limits_the_loader_checks(old, new, tmp_path):
    assert schema_errors(design_schema(), tomllib.loads(_edit(old, new)))
    path = tmp_path / "bad.toml"
    path.write_text(_edit(old, new))
    with pytest.raises(ConfigError):
        load_design(path)


@pytest.mark.parametrize("content, key, needle", [
    (b"\x89PNG\r\n\x1a\n\x00\x00\xff binary", "(encoding)", "byte 0x89 on line 1, not UTF-8"),
    (LINEAR.replace("paper_linear", "caf\xe9", 1).encode("latin-1"), "(encoding)", "byte 0xe9 on line 3"),
    (b"a = " + b"[" * 5000 + b"]" * 5000, "(syntax)", "nesting too deep"),
    (b"a = " + b"{b = " * 3000 + b"1" + b"}" * 3000, "(syntax)", "nesting too deep"),
])
def test_unreadable_bytes_are_one_error_naming_the_file(tmp_path, content, key, needle):
    path = tmp_path / "bad.toml"
    path.write_bytes(content)
    with pytest.raises(ConfigError) as info:
        load_design(path)
    assert info.value.key == key and info.value.file == str(path) and needle in str(info.value), str(info.value)


@pytest.mark.parametrize("name", ["", "x" * 101, "two\\nlines"])
def test_a_design_name_is_a_short_printable_label(tmp_path, name):
    path = tmp_path / "named.toml"
    path.write_text(_edit('name = "paper_linear"', f'name = "{name}"'))
    with pytest.raises(ConfigError, match="name: expected a label of 1 to 100 printable characters"):
        load_design(path)


def test_a_byte_order_mark_is_accepted(tmp_path):
    path = tmp_path / "bom.toml"
    path.write_bytes(b"\xef\xbb\xbf" + LINEAR.encode())
    assert load_design(path).name == "paper_linear"


def test_a_file_larger_than_the_limit_or_a_directory_is_refused(tmp_path):
    from gainbench.design.files import MAX_FILE_BYTES

    big = tmp_path / "big.toml"
    with big.open("wb") as stream:  # sparse: no 16 MiB written
        stream.truncate(MAX_FILE_BYTES + 1)
    with pytest.raises(ConfigError, match=r"\(file\): expected a TOML file of at most 16 MiB"):
        load_design(big)
    with pytest.raises(ConfigError, match=r"\(file\): expected a readable TOML file, got 'Is a directory'"):
        load_design(tmp_path)


def test_a_reference_with_a_pole_on_the_grid_is_refused_at_load(tmp_path):
    path = tmp_path / "pole.toml"
    path.write_text(_edit('kind = "paper"            # eq. (58)', 'kind = "expression"\nq = ["0.1*t", "1/(t - 2)"]'))
    with pytest.raises(ConfigError) as info:
        load_design(path)
    assert info.value.key == "trajectory.q[2]" and "q = inf at t = 2 s" in str(info.value)


def test_the_content_of_a_design_ignores_comments_and_spelling(tmp_path):
    from gainbench.design.files import read_design

    a, b = tmp_path / "a.toml", tmp_path / "b.toml"
    a.write_text(LINEAR)
    b.write_text("# a comment\n" + LINEAR.replace("horizon = 10.0", "horizon = 10").replace("# s, fixed-step RK4", ""))
    assert read_design(a)[1] == read_design(b)[1]
    b.write_text(LINEAR.replace("horizon = 10.0", "horizon = 9.0"))
    assert read_design(a)[1] != read_design(b)[1]


@pytest.mark.parametrize("kind", ["fifo", "nul", "device"])
def test_a_design_file_that_is_no_regular_file_is_refused_without_blocking(kind, tmp_path):
    """A FIFO would block the open for ever, a NUL byte in the path is no path, a device is no
    TOML file: each is one ConfigError naming the file (the reader URDF files share)."""
    import os
    import signal

    from gainbench.design.files import load_design

    if kind == "fifo":
        path = tmp_path / "design.toml"
        os.mkfifo(path)
    else:
        path = tmp_path / "a\x00b.toml" if kind == "nul" else Path("/dev/zero")
    expected = {"fifo": "a FIFO", "nul": "NUL byte", "device": "a device"}[kind]
    signal.signal(signal.SIGALRM, lambda *_: pytest.fail("the read blocked"))
    signal.alarm(10)
    try:
        with pytest.raises(ConfigError, match=rf"\(file\): expected a readable TOML file, got .*{expected}"):
            load_design(path)
    finally:
        signal.alarm(0)
