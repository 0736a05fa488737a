"""`gainbench export`: the folder it writes, the C it contains, the manifest and ros2_control file."""
from __future__ import annotations

import json
import re
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest

from gainbench.cli import main
from gainbench.design.certificate import certify
from gainbench.design.controller_c import c_number
from gainbench.design.controller_export import export_controller
from gainbench.design.files import load_design

from support.c_controller import STRICT_FLAGS, compile_controller, gcc

ROOT = Path(__file__).resolve().parents[2]
EXAMPLES = ROOT / "examples"
LIBM = {"sin", "cos", "tan", "sqrt", "fabs", "exp", "log", "pow", "tanh", "atan2", "fmin", "fmax", "floor", "ceil",
        "fmod", "asin", "acos", "atan", "sinh", "cosh", "erf", "log1p", "expm1", "hypot", "copysign", "remainder",
        "asinh", "acosh", "atanh", "sincos"}  # gcc joins sin(x) and cos(x) into glibc libm's sincos

def _compile_object(folder: Path) -> Path:
    obj = folder / "gainbench_controller.o"
    done = subprocess.run([gcc(), *STRICT_FLAGS, "-c", str(folder / "gainbench_controller.c"), "-o", str(obj)],
                          capture_output=True, text=True)
    assert done.returncode == 0, done.stderr
    return obj


def _symbols(obj: Path) -> list[tuple[str, str]]:
    out = subprocess.run(["nm", str(obj)], capture_output=True, text=True, check=True).stdout
    return [(line.split()[-2], line.split()[-1]) for line in out.splitlines() if line.strip()]


@pytest.fixture(scope="module")
def paper_linear(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("paper_linear")
    export_controller(EXAMPLES / "paper_linear.toml", out)
    return out


def test_the_folder_holds_the_two_c_files_the_manifest_and_ros2_params(paper_linear):
    names = sorted(p.name for p in paper_linear.iterdir())
    assert names == ["gainbench_controller.c", "gainbench_controller.h", "manifest.json", "ros2_control_params.yaml"]


def test_the_header_declares_exactly_the_api(paper_linear):
    header = (paper_linear / "gainbench_controller.h").read_text()
    assert "#define GB_NUM_JOINTS 2\n" in header
    declarations = re.findall(r"^int gb_\w+\([^;]*\);", header, flags=re.M | re.S)
    assert [" ".join(d.split()) for d in declarations] == [
        "int gb_reference(double t, double q_d[], double v_d[], double a_d[]);",
        "int gb_torque(const double q[], const double v[], const double q_d[], const double v_d[], "
        "const double a_d[], double tau[]);"]


def test_both_files_carry_the_design_hash_and_the_version(paper_linear):
    from gainbench import __version__

    sha = json.loads((paper_linear / "manifest.json").read_text())["design"]["sha256"]
    assert re.fullmatch(r"[0-9a-f]{64}", sha)
    for name in ("gainbench_controller.h", "gainbench_controller.c"):
        text = (paper_linear / name).read_text()
        assert f"design sha256 {sha}" in text and f"gainbench {__version__}" in text


def test_the_c_compiles_strictly_and_has_no_writable_globals_and_needs_only_libm(paper_linear, tmp_path):
    folder = tmp_path / "c"
    shutil.copytree(paper_linear, folder)
    symbols = _symbols(_compile_object(folder))
    exported = sorted(name for kind, name in symbols if kind == "T")
    assert exported == ["gb_reference", "gb_torque"]
    writable = [(kind, name) for kind, name in symbols if kind in "BbDdCGgSs"]
    assert writable == []  # no .data, .bss or common symbols: nothing a call could write but the caller's arrays
    undefined = {name for kind, name in symbols if kind == "U"}
    assert undefined <= LIBM, undefined - LIBM  # no malloc, no printf: libm only


def test_every_family_and_robot_kind_compiles_strictly(tmp_path):
    for example in ("paper_nonlinear", "three_link_linear"):
        out = tmp_path / example
        export_controller(EXAMPLES / f"{example}.toml", out, certificate=False)
        _compile_object(out)


def test_the_hash_names_what_the_design_means(tmp_path):
    text = (EXAMPLES / "paper_linear.toml").read_text()
    same = tmp_path / "same.toml"
    same.write_text("# a comment changes nothing\n" + text.replace("kp = [197.06, 41.94]", "kp = [197.060, 41.94]"))
    other = tmp_path / "other.toml"
    other.write_text(text.replace("kp = [197.06, 41.94]", "kp = [197.07, 41.94]"))
    assert "kp = [197.06, 41.94]" in text
    hashes = [export_controller(path, tmp_path / path.stem, certificate=False).design_sha256
              for path in (EXAMPLES / "paper_linear.toml", same, other)]
    assert hashes[0] == hashes[1] != hashes[2]


def test_the_manifest_states_the_certificate_gainbench_certify_gives(paper_linear):
    data = json.loads((paper_linear / "manifest.json").read_text())
    design = load_design(EXAMPLES / "paper_linear.toml")
    cert = certify(design, design.certificate_spec())
    stated = data["certificate"]
    assert stated["verdict"] == cert.verdict == "proved"
    assert stated["mu_per_s"] == pytest.approx(cert.mu, rel=1e-12)
    assert stated["r"] == pytest.approx(cert.r, rel=1e-12)
    assert stated["sdp_position_bound_rad"] == pytest.approx(list(cert.ultimate.position_bound), rel=1e-12)
    assert stated["payload_interval_kg"] == [0.0, 1.0]
    assert data["payload"]["nominal_kg"] == 0.5
    assert [j["name"] for j in data["joints"]] == ["joint1", "joint2"]
    assert [j["torque_limit_nm"] for j in data["joints"]] == [200.0, 80.0]
    assert data["control"]["sample_rate_hz"] == 1000.0 and data["control"]["sampled"] is False
    assert data["units"]["torque"] == "N m"


def test_ros2_params_carry_the_linear_gains_on_the_effort_interface(paper_linear):
    text = (paper_linear / "ros2_control_params.yaml").read_text()
    assert "command_interfaces:\n      - effort" in text
    assert "joint1: {p: 197.06, d: 70.11, i: 0.0" in text and "joint2: {p: 41.94, d: 14.6, i: 0.0" in text
    assert "feedforward (9)" in text and "must come from the model" in text


def test_a_nonlinear_export_has_no_ros2_params_and_removes_a_stale_one(paper_linear, tmp_path):
    folder = tmp_path / "reused"
    shutil.copytree(paper_linear, folder)
    mine = folder / "notes.txt"
    mine.write_text("mine")
    done = export_controller(EXAMPLES / "paper_nonlinear.toml", folder, certificate=False)
    assert done.ros2_params is None and not (folder / "ros2_control_params.yaml").exists()
    assert mine.read_text() == "mine"  # what the export did not write is left alone
    manifest = json.loads((folder / "manifest.json").read_text())
    assert manifest["design"]["family"] == "paper_nonlinear" and manifest["files"]["ros2_control"] is None
    assert manifest["certificate"]["verdict"] is None and "not computed" in manifest["certificate"]["note"]


def test_c_numbers_read_back_exactly():
    rng = np.random.default_rng(3)
    for value in [*rng.normal(size=50) * 10.0 ** rng.integers(-300, 300, 50), 0.1, 1.0, -0.0, 5e-324]:
        assert float(c_number(value)) == value
    assert c_number(float("inf")) == "HUGE_VAL" and c_number(float("nan")) == "NAN"


def test_the_command_writes_the_folder_and_says_what_it_proved(tmp_path, capsys):
    assert main(["export", str(EXAMPLES / "paper_linear.toml"), "--out", str(tmp_path / "out")]) == 0
    said = capsys.readouterr().out
    assert "certificate: proved" in said and "ros2_control_params.yaml" in said
    assert (tmp_path / "out" / "gainbench_controller.c").is_file()


def test_an_out_that_is_a_file_is_refused_and_kept(tmp_path, capsys):
    target = tmp_path / "taken"
    target.write_text("keep me")
    assert main(["export", str(EXAMPLES / "paper_linear.toml"), "--out", str(target), "--no-certificate"]) == 2
    err = capsys.readouterr().err
    assert "--out" in err and "folder" in err and "Traceback" not in err
    assert target.read_text() == "keep me"


def test_a_bad_design_file_is_refused_before_anything_is_written(tmp_path, capsys):
    bad = tmp_path / "bad.toml"
    bad.write_text((EXAMPLES / "paper_linear.toml").read_text().replace("kp = [197.06, 41.94]", "kp = [197.06]"))
    out = tmp_path / "out"
    assert main(["export", str(bad), "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert "bad.toml" in err and "kp" in err
    assert not out.exists()


TRAJECTORIES = {
    "quintic": 'kind = "quintic"\nstart = [0.1, -0.2]\ngoal = [1.0, 0.5]\nduration = 2.0\nt0 = 0.5',
    "waypoints": 'kind = "waypoints"\npoints = [[0.0, 0.0], [0.5, -0.4], [1.0, 0.3]]\ntimes = [0.0, 1.0, 2.5]',
    "expression": 'kind = "expression"\nq = ["0.25*pi + 0.5*(1 - cos(0.5*pi*t))", "sin(t)**2 - 0.1*t"]',
}


@pytest.mark.parametrize("kind", sorted(TRAJECTORIES))
def test_every_trajectory_kind_gives_the_same_reference_in_c(tmp_path, kind):
    text = (EXAMPLES / "paper_linear.toml").read_text()
    start, end = text.index("[trajectory]"), text.index("[scenario]")
    design_file = tmp_path / f"{kind}.toml"
    design_file.write_text(text[:start] + "[trajectory]\n" + TRAJECTORIES[kind] + "\n\n" + text[end:])
    out = tmp_path / "out"
    export_controller(design_file, out, certificate=False)
    controller = compile_controller(out, 2)
    trajectory = load_design(design_file).trajectory
    times = np.concatenate([np.linspace(-1.0, 12.0, 400), [0.0, 0.5, 1.0, 2.5, 3.0]])
    expected = trajectory.evaluate(times)
    got = np.array([controller.reference(t) for t in times]).transpose(1, 0, 2)
    for which in range(3):
        np.testing.assert_allclose(got[which], expected[which], rtol=1e-13, atol=1e-13)


def test_the_manifest_gives_the_required_limits_and_the_robot_files_shown(tmp_path):
    required = tmp_path / "required.toml"
    text = (EXAMPLES / "paper_linear.toml").read_text()
    required.write_text(text.replace("[scenario]\n", "[scenario]\nvelocity_limits = [3.0, 4.0]\n"
                                     "torque_rate_limit = [1000.0, 900.0]\nposition_limits = [[-1.0, 2.0], [-3.0, 3.0]]\n"))
    export_controller(required, tmp_path / "out", certificate=False)
    data = json.loads((tmp_path / "out" / "manifest.json").read_text())
    assert [j["velocity_limit_rad_s"] for j in data["joints"]] == [3.0, 4.0]
    assert [j["torque_rate_limit_nm_s"] for j in data["joints"]] == [1000.0, 900.0]
    assert [j["position_limits_rad"] for j in data["joints"]] == [[-1.0, 2.0], [-3.0, 3.0]]
    assert data["limits"]["required_in_the_design"] == ["position", "torque_rate", "velocity"]
    assert data["limits"]["velocity_from"] == "scenario"
