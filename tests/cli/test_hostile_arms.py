"""Issue 10 re-audited on the surfaces that landed after it: URDF arms, waypoints trajectories,
the SDP ultimate bound and max_position_bound. Through the CLI, as a user runs it: every bad
input is exit 2 with one line naming the file and the key, every accepted one ends in a verdict
(never a positive certificate with a number that is not finite), and nothing blocks."""
from __future__ import annotations

import json
import math
import os
import re
import shutil
import signal
from pathlib import Path

import pytest

from gainbench.cli import main
from gainbench.design import certificate

from support.campaign_files import small_campaign_text

ROOT = Path(__file__).resolve().parents[2]
URDF = ROOT / "examples" / "planar_two_link.urdf"
DESIGN = """name = "urdf_arm"
[robot]
urdf = "{urdf}"
[robot.payload]
link = "tip"
{trajectory}
[scenario]
horizon = 0.05
tail_start = 0.02
q0 = [0.0, 0.0]
payload = 1.0
payload_nominal = 0.5
[certificate]
payload_min = 0.0
payload_max = 1.0
error_bound = {region}
velocity_error_bound = [10.0, 10.0]
refine_cells = 4096
[controller]
family = "linear_pd"
[controller.gains]
kp = {kp}
kd = [70.11, 14.6]
"""
PAPER = '[trajectory]\nkind = "paper"\n'
SECONDS = 60  # a hang guard: every certify here ends in seconds; one that runs past this is stuck


def _design(tmp_path: Path, urdf: str = "planar_two_link.urdf", trajectory: str = PAPER,
            region: str = "[1.6, 1.6]", kp: str = "[197.06, 41.94]", extra: str = "") -> Path:
    shutil.copy(URDF, tmp_path / "planar_two_link.urdf")
    file = tmp_path / "arm.toml"
    file.write_text(DESIGN.format(urdf=urdf, trajectory=trajectory, region=region, kp=kp) + extra)
    return file


def _guarded(argv: list[str]) -> int:
    """``main(argv)``, stopped with a TimeoutError if it uses more than SECONDS of CPU (a hang,
    not a speed: ITIMER_PROF counts this process's CPU time, which a loaded machine does not
    inflate as it does the wall clock)."""
    def expire(signum, frame):
        raise TimeoutError(f"{argv[0]} ran past {SECONDS} s of CPU")
    previous = signal.signal(signal.SIGPROF, expire)
    signal.setitimer(signal.ITIMER_PROF, SECONDS)
    try:
        return main(argv)
    finally:
        signal.setitimer(signal.ITIMER_PROF, 0)
        signal.signal(signal.SIGPROF, previous)


def _refused(capsys, argv: list[str], key: str) -> str:
    """exit 2 and one line ``gainbench: error: FILE: KEY: expected ...``, within SECONDS."""
    code = _guarded(argv)
    err = capsys.readouterr().err
    assert code == 2, err
    lines = err.splitlines()
    assert len(lines) == 1 and re.match(rf"gainbench: error: \S+: {re.escape(key)}: expected ", lines[0]), err
    return lines[0]


@pytest.mark.parametrize("command", ["simulate", "certify"])
def test_a_urdf_that_is_a_fifo_is_refused_without_blocking(command, tmp_path, capsys):
    os.mkfifo(tmp_path / "fifo.urdf")
    line = _refused(capsys, [command, str(_design(tmp_path, urdf="fifo.urdf"))], "robot.urdf")
    assert "a regular URDF file" in line


def test_a_urdf_path_with_a_nul_byte_is_refused(tmp_path, capsys):
    _refused(capsys, ["certify", str(_design(tmp_path, urdf="a\\u0000b.urdf"))], "robot.urdf")


def test_locking_a_fixed_joint_is_refused(tmp_path, capsys):
    file = _design(tmp_path)
    file.write_text(file.read_text().replace("[robot.payload]", 'locked_joints = ["tip_mount"]\n[robot.payload]'))
    _refused(capsys, ["simulate", str(file)], "robot.locked_joints")


def _waypoints(count: int) -> str:
    points = ", ".join(f"[{0.1 * (k % 3)}, {0.1 * (k % 2)}]" for k in range(count))
    times = ", ".join(f"{k * 0.05 / count!r}" for k in range(count))
    return f'[trajectory]\nkind = "waypoints"\npoints = [{points}]\ntimes = [{times}]\n'


def test_too_many_waypoints_are_refused_before_the_certificate_runs_for_minutes(tmp_path, capsys, monkeypatch):
    def never(*args, **kwargs):
        raise AssertionError("the certificate ran on a refused trajectory")

    monkeypatch.setattr(certificate, "certify", never)  # the refusal comes from reading the file
    line = _refused(capsys, ["certify", str(_design(tmp_path, trajectory=_waypoints(1000)))], "trajectory.points")
    assert "2 to 50 waypoints" in line


@pytest.mark.parametrize("width", ["1e-200", "5e-324"])
def test_a_region_narrower_than_1e_12_is_refused(width, tmp_path, capsys):
    """1e-200 divided by zero in the SDP's containment constraints (design/ultimate.py)."""
    _refused(capsys, ["certify", str(_design(tmp_path, region=f"[{width}, {width}]"))], "certificate.error_bound[1]")


def _finite(value) -> bool:
    if isinstance(value, dict):
        return all(_finite(v) for v in value.values())
    if isinstance(value, list):
        return all(_finite(v) for v in value)
    return not isinstance(value, float) or math.isfinite(value)


@pytest.mark.parametrize("case", ["kp 1e12", "friction 1e12", "region 1e-9", "payload up to 1e5"])
def test_absurd_certificate_data_ends_in_a_verdict_with_finite_numbers(case, tmp_path, capsys):
    file = {"kp 1e12": lambda: _design(tmp_path, kp="[1e12, 1e12]"),
            "friction 1e12": lambda: _design(tmp_path, extra="[scenario.friction]\nviscous = [1e12, 1e12]\n"
                                                             "coulomb = [1e12, 1e12]\n"),
            "region 1e-9": lambda: _design(tmp_path, region="[1e-9, 1e-9]"),
            "payload up to 1e5": lambda: _design(tmp_path, extra="")}[case]()
    if case == "payload up to 1e5":
        file.write_text(file.read_text().replace("payload_max = 1.0", "payload_max = 1e5"))
    code = _guarded(["certify", str(file), "--json"])
    out = json.loads(capsys.readouterr().out)
    assert code in (0, 1, 3)
    if out["verdict"] == "proved":
        assert _finite({k: v for k, v in out.items() if k != "ultimate_bound"}) and out["r"] is not None
    bound = out["ultimate_bound"]
    if bound["feasible"]:
        assert all(math.isfinite(b) for b in bound["position_bound"])


@pytest.mark.parametrize("value, key", [("[0.1, nan]", "max_position_bound"), ("-1.0", "max_position_bound"),
                                        ("[0.1]", "max_position_bound"), ('"0.1"', "max_position_bound")])
def test_a_bad_max_position_bound_is_refused_by_run(value, key, tmp_path, capsys):
    text = small_campaign_text(4)
    at = text.index('[[family]]\nname = "paper_nonlinear"')
    file = tmp_path / "c.toml"
    file.write_text(text[:at] + f"[family.require]\n{key} = {value}\n" + text[at:])
    _refused(capsys, ["run", str(file), "--budget", "2", "--out", str(tmp_path / "out")],
             f"family[1].require.{key}")


def test_max_position_bound_with_a_sampled_controller_is_a_clear_miss(tmp_path, capsys):
    """The SDP models the continuous controller: not applicable, so the requirement is not met
    (said in the summary), and the campaign still ends. Wide torque limits so the tiny search
    finds a feasible design that Theorem 1 proves (all-time reference bounds: delta_C 2.2)."""
    text = small_campaign_text(4).replace("horizon = 2.0", "horizon = 0.2").replace(
        "torque_limits = [200.0, 80.0]", "torque_limits = [5000.0, 5000.0]").replace(
        "torque_tolerance = 0.0005\n", "torque_tolerance = 0.0005\n[scenario.sampling]\nrate = 500.0\n")
    at = text.index('[[family]]\nname = "paper_nonlinear"')
    file = tmp_path / "c.toml"
    file.write_text(text[:at] + "[family.require]\nmax_position_bound = 0.5\n")
    code = main(["run", str(file), "--budget", "2", "--workers", "1", "--quiet", "--no-report",
                 "--out", str(tmp_path / "out")])
    out = capsys.readouterr().out
    assert code == 0
    assert re.search(r"MISSES its requirement \(no SDP ultimate bound proved \(not applicable: a sampled", out), out
