"""benchmarks/arm6_speed.py: its loops compute the closed loop they claim, and the script runs.

The Pinocchio tests are skipped where pin (and example-robot-data, which ships the UR5 URDF) is
missing. The gainbench rows are checked on the paper's two-link arm written as URDF, since
URDF arms are not in gainbench yet: the Python Pinocchio loop must then give gainbench's final
state, which checks the reference table, the feedforward and the payload placement at once.
"""
from __future__ import annotations

import importlib.util
import json
import sys
import tomllib
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[2]
SCRIPT = ROOT / "benchmarks" / "arm6_speed.py"
HAS_PIN = importlib.util.find_spec("pinocchio") is not None and importlib.util.find_spec("cmeel") is not None
needs_pin = pytest.mark.skipif(not HAS_PIN, reason="pin is not installed (pip install pin example-robot-data)")

# The paper's arm (sim/robot.py paper_two_link) in the x-z plane: joints about -y, so that with
# gravity -z it is the planar arm of gainbench (q1 from the horizontal, gravity along -y there).
PAPER_URDF = """<robot name="paper_two_link">
  <link name="base"/>
  <joint name="joint1" type="revolute"><parent link="base"/><child link="link1"/><origin xyz="0 0 0"/>
    <axis xyz="0 -1 0"/><limit effort="200" velocity="10" lower="-10" upper="10"/></joint>
  <link name="link1"><inertial><origin xyz="0.5 0 0"/><mass value="1"/>
    <inertia ixx="0.0833" ixy="0" ixz="0" iyy="0.0833" iyz="0" izz="0.0833"/></inertial></link>
  <joint name="motor2_mount" type="fixed"><parent link="link1"/><child link="motor2"/><origin xyz="1 0 0"/></joint>
  <link name="motor2"><inertial><origin xyz="0 0 0"/><mass value="0.5"/>
    <inertia ixx="0" ixy="0" ixz="0" iyy="0" iyz="0" izz="0"/></inertial></link>
  <joint name="joint2" type="revolute"><parent link="link1"/><child link="link2"/><origin xyz="1 0 0"/>
    <axis xyz="0 -1 0"/><limit effort="80" velocity="10" lower="-10" upper="10"/></joint>
  <link name="link2"><inertial><origin xyz="0.5 0 0"/><mass value="1"/>
    <inertia ixx="0.0833" ixy="0" ixz="0" iyy="0.0833" iyz="0" izz="0.0833"/></inertial></link>
  <joint name="tool0_mount" type="fixed"><parent link="link2"/><child link="tool0"/><origin xyz="1 0 0"/></joint>
  <link name="tool0"/>
</robot>
"""


def needs_the_wheel_headers(bench) -> None:
    """Skip unless the pin wheel, cmeel-eigen and cmeel-urdfdom-headers are all there."""
    try:
        bench.cmeel_prefix()
    except bench.Skipped as exc:
        pytest.skip(str(exc))


@pytest.fixture(scope="module")
def bench():
    spec = importlib.util.spec_from_file_location("arm6_speed", SCRIPT)
    module = importlib.util.module_from_spec(spec)
    sys.modules["arm6_speed"] = module  # dataclasses look their module up there
    spec.loader.exec_module(module)
    yield module
    sys.modules.pop("arm6_speed", None)


def test_the_builtin_table_is_gainbench_s_sinusoids(bench):
    """The numpy reference table equals gainbench's AD derivatives of the printed design file's trajectory."""
    from gainbench.sim.trajectory import Sinusoids

    spec = tomllib.loads(bench.builtin_design_toml())
    t = spec["trajectory"]
    trajectory = Sinusoids(tuple(t["offset"]), *(tuple(map(tuple, t[k])) for k in ("amplitude", "frequency", "phase")))
    steps = 37
    q, v, a = trajectory.evaluate(bench.half_step_times(bench.BUILTIN.dt, steps))
    np.testing.assert_allclose(bench.sinusoid_table(bench.BUILTIN, steps), np.hstack([q, v, a]), rtol=0, atol=1e-12)
    np.testing.assert_allclose(spec["scenario"]["q0"], q[0], rtol=0, atol=1e-15)  # starts on the reference
    assert spec["scenario"]["v0"] == [0.0] * 6 and np.allclose(v[0], 0.0)
    assert spec["controller"]["gains"] == {"kp": list(bench.BUILTIN.kp), "kd": list(bench.BUILTIN.kd)}


def test_designs_the_pinocchio_loops_cannot_match_are_skipped_with_the_reason(bench, tmp_path):
    with pytest.raises(bench.Skipped, match="not found"):
        bench.design_case(tmp_path / "ur5_linear.toml", None)
    with pytest.raises(bench.Skipped, match="family paper_nonlinear"):
        bench.design_case(ROOT / "examples" / "paper_nonlinear.toml", None)
    bad = tmp_path / "bad.toml"
    bad.write_text('name = "x"\n[robot]\nbuiltin = "ur5"\n')
    with pytest.raises(bench.Skipped, match="gainbench cannot load"):
        bench.design_case(bad, None)


@pytest.mark.parametrize("change, reason", [
    ({"scenario": {"saturate": True, "torque_limits": [200.0, 80.0]}}, "torque saturation"),
    ({"scenario": {"disturbance": {"bias": [1.0, 0.0], "amplitude": [0.0, 0.0], "frequency": [0.0, 0.0],
                                   "phase": [0.0, 0.0]}}}, "a disturbance"),
    ({"scenario": {"friction": {"viscous": [0.1, 0.0], "coulomb": [0.0, 0.0]}}}, "friction"),
])
def test_closed_loops_with_what_pinocchio_loops_lack_are_skipped(bench, tmp_path, change, reason):
    import tomli_w

    data = tomllib.loads((ROOT / "examples" / "paper_linear.toml").read_text())
    for table, values in change.items():
        data[table].update(values)
    path = tmp_path / "design.toml"
    path.write_text(tomli_w.dumps(data))
    with pytest.raises(bench.Skipped, match=f"the design has {reason}, which the Pinocchio loops do not model"):
        bench.design_case(path, None)


def test_a_planar_gravity_is_not_taken_for_a_vector(bench, tmp_path):
    with pytest.raises(bench.Skipped, match="robot.gravity is 9.81, not the 3-vector"):
        bench.vector3(9.81, "robot.gravity", tmp_path / "d.toml")
    with pytest.raises(bench.Skipped, match="robot.payload.offset"):
        bench.vector3([0.0, "a", 1.0], "robot.payload.offset", tmp_path / "d.toml")
    assert bench.vector3([0, 0, -9.81], "robot.gravity", tmp_path).tolist() == [0.0, 0.0, -9.81]


@needs_pin
def test_the_cpp_library_is_cached_and_a_damaged_one_rebuilt(bench, tmp_path, monkeypatch):
    """The cache logic without g++: a hit returns 0 s; a library that no longer matches its
    SHA-256 record is built again; the folder above the cache must be safe too."""
    needs_the_wheel_headers(bench)
    builds = []

    def fake_compile(command, library):
        builds.append(command)
        library.write_bytes(b"library %d" % len(builds))
        return library

    monkeypatch.setattr(bench, "compile_to", fake_compile)
    cache = tmp_path / "gainbench" / "pinocchio_cpp"
    library, _ = bench.build_cpp(cache, quiet=True)
    assert bench.build_cpp(cache, quiet=True) == (library, 0.0) and len(builds) == 1
    library.write_bytes(b"damaged")
    assert bench.build_cpp(cache, quiet=True)[0] == library and len(builds) == 2
    assert library.read_bytes() == b"library 2"
    assert "-O3" in builds[0] and "-DPINOCCHIO_ENABLE_TEMPLATE_INSTANTIATION" in builds[0]
    (tmp_path / "gainbench").chmod(0o777)
    from gainbench.sim.errors import EnvironmentFault
    with pytest.raises(EnvironmentFault, match="unsafe compile cache"):
        bench.build_cpp(cache, quiet=True)


@needs_pin
def test_the_exact_model_tracks_and_the_wrong_payload_does_not(bench):
    """With nominal = actual payload, zero initial error stays zero up to RK4's error: the
    feedforward (9) and the reference table are aligned. The 1.5 kg error leaves a real one."""
    case = bench.builtin_case(0.1)
    exact = bench.python_loop(replace(case, payload=case.payload_nominal))()
    wrong = bench.python_loop(case)()
    error = lambda x: float(np.max(np.abs(x[:6] - case.table[-1, :6])))  # noqa: E731
    assert error(exact) < 1e-9
    assert error(wrong) > 1e-4
    assert np.max(np.abs(exact[6:] - case.table[-1, 6:12])) < 1e-8


@needs_pin
def test_the_python_loop_gives_gainbench_s_final_state_on_the_paper_arm(bench, tmp_path, monkeypatch):
    urdf = tmp_path / "paper_two_link.urdf"
    urdf.write_text(PAPER_URDF)
    monkeypatch.setattr(bench, "urdf_of", lambda robot, path: urdf)
    out = bench.measure(ROOT / "examples" / "paper_linear.toml", 1.0, 1, cpp=False, gainbench=True,
                        cache=tmp_path / "cpp", quiet=True)
    rows = {r["key"]: r for r in out["rows"]}
    assert out["case"]["source"] == "examples/paper_linear.toml" and out["case"]["steps"] == 1000
    assert out["checks"]["gainbench_vs_python"] < 1e-10
    assert out["checks"]["batch_vs_single"] == 0.0  # the batch's last run has the case's payload
    assert rows["cpp"]["skipped"] == "--no-cpp"
    assert all(rows[k]["ms"] > 0 for k in ("python", "single", "batch"))
    assert out["floors"]["compiled single run >= 3x faster than the C++ Pinocchio loop"] is None


@needs_pin
def test_the_script_runs_and_prints_its_tables(bench, capsys):
    args = ["--horizon", "0.02", "--repeat", "2", "--no-cpp", "--no-gainbench", "--quiet"]
    assert bench.main([*args, "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    rows = {r["key"]: r for r in out["rows"]}
    assert out["case"]["steps"] == 20 and len(rows["python"]["rounds_ms"]) == 2
    assert rows["python"]["vs_python"] == 1.0 and rows["single"]["skipped"] == "--no-gainbench"
    assert bench.main([*args, "--markdown"]) == 0
    text = capsys.readouterr().out
    assert text.startswith("| what | time per 0.02 s run |")
    assert "| gainbench compiled closed loop, one run | skipped: --no-gainbench | | |" in text
    assert bench.main([*args]) == 0
    assert "skipped: --no-cpp" in capsys.readouterr().out


@needs_pin
def test_bad_arguments_exit_2(bench, capsys, tmp_path):
    for args in (["--repeat", "0"], ["--horizon", "-1"], ["--design", str(tmp_path / "missing.toml")]):
        with pytest.raises(SystemExit) as exc:
            bench.main(args)
        assert exc.value.code == 2
    capsys.readouterr()


@needs_pin
@pytest.mark.slow
def test_the_cpp_loop_builds_once_and_agrees_with_the_python_loop(bench, tmp_path):
    """g++ (about 20 s) into a fresh cache; a second build is a cache hit; the C++ and Python
    loops end in the same state to 1e-9; a missing frame is refused with C++'s own message."""
    needs_the_wheel_headers(bench)
    cache = tmp_path / "cpp"
    library, seconds = bench.build_cpp(cache, quiet=True)
    assert seconds > 0 and library.is_file()
    assert bench.build_cpp(cache, quiet=True) == (library, 0.0)
    case = bench.builtin_case(0.2)
    loop = bench.CppLoop(library, case)
    try:
        cpp = loop.run()
    finally:
        loop.close()
    python = bench.python_loop(case)()
    assert np.max(np.abs(cpp - python)) < bench.AGREEMENT
    assert np.max(np.abs(cpp - case.x0)) > 0.1  # it moved
    with pytest.raises(bench.Skipped, match="no frame named tool9"):
        bench.CppLoop(library, replace(case, frame="tool9"))
