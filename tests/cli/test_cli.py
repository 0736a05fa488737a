"""`gainbench simulate`: JSON output, plots, and clear errors with exit code 2 on bad input."""
from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from gainbench.cli import main

ROOT = Path(__file__).resolve().parents[2]
LINEAR = (ROOT / "examples" / "paper_linear.toml").read_text()
JSON_KEYS = {"horizon", "dt", "payload", "ise", "iae", "itae", "initial_torque", "peak_torque",
             "tail_max_error", "final_error", "torque_limits_ok"}


def test_json_output_matches_the_simulator(capsys, paper_nonlinear, nonlinear_sim):
    assert main(["simulate", str(ROOT / "examples" / "paper_nonlinear.toml"), "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert JSON_KEYS <= set(out)
    expected = nonlinear_sim.run(paper_nonlinear.theta)
    assert out["ise"] == expected.ise and out["peak_torque"] == list(expected.peak_torque)
    assert out["horizon"] == 10.0 and out["dt"] == 0.001 and out["torque_limits_ok"] is True


def test_payload_option_and_plot(tmp_path, capsys):
    png = tmp_path / "fig.png"
    assert main(["simulate", str(ROOT / "examples" / "paper_linear.toml"), "--json", "--payload", "0.5",
                 "--plot", str(png)]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["payload"] == 0.5 and out["payload_nominal"] == 0.5
    assert max(out["tail_max_error"]) < 1e-3  # exact model: no steady error
    assert png.stat().st_size > 20_000 and png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def _write(tmp_path, text, name="design.toml"):
    path = tmp_path / name
    path.write_text(text)
    return path


BAD_INPUTS = {
    "malformed": (LINEAR.replace("[scenario]", "[scenario"), ["(syntax)", "valid TOML"]),
    "unknown_key": (LINEAR.replace("horizon = 10.0", "horizon = 10.0\nhorizn = 3.0"), ["scenario.horizn", "no such key"]),
    "short_gains": (LINEAR.replace("kp = [197.06, 41.94]", "kp = [197.06]"), ["controller.gains.kp", "2 numbers"]),
    "missing_table": (LINEAR.split("[controller]")[0], ["controller", "missing"]),
    "unknown_family": (LINEAR.replace('family = "linear_pd"', 'family = "pid"'), ["controller.family", "pid"]),
    "negative_mass": (LINEAR.replace('builtin = "paper_two_link"', "[[robot.links]]\nlength = 1.0\nmass = -1.0\n"
                                     "com = 0.5\ninertia = 0.1\n[[robot.links]]\nlength = 1.0\nmass = 1.0\n"
                                     "com = 0.5\ninertia = 0.1\n[robot.payload]\nlink = 2\nposition = 1.0"),
                      ["robot.links[1].mass", ">= 0.0"]),
    "bad_dt": (LINEAR.replace("dt = 0.001", "dt = -0.001"), ["scenario.dt", "positive"]),
    "wrong_q0": (LINEAR.replace("q0 = [0.0, 0.0]", "q0 = [0.0]"), ["scenario.q0", "2 numbers"]),
}


@pytest.mark.parametrize("case", BAD_INPUTS)
def test_bad_input_names_file_and_key(case, tmp_path, capsys):
    text, needles = BAD_INPUTS[case]
    path = _write(tmp_path, text)
    assert main(["simulate", str(path)]) == 2
    err = capsys.readouterr().err
    assert str(path) in err
    for needle in needles:
        assert needle in err, err


def test_missing_file(tmp_path, capsys):
    assert main(["simulate", str(tmp_path / "nope.toml")]) == 2
    assert "nope.toml" in capsys.readouterr().err


def test_negative_payload_option(capsys):
    assert main(["simulate", str(ROOT / "examples" / "paper_linear.toml"), "--payload", "-1"]) == 2
    assert "--payload" in capsys.readouterr().err


def test_a_real_process_exits_2_without_traceback(tmp_path):
    path = _write(tmp_path, BAD_INPUTS["short_gains"][0])
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    proc = subprocess.run([sys.executable, "-m", "gainbench", "simulate", str(path)], capture_output=True,
                          text=True, env=env, timeout=120)
    assert proc.returncode == 2
    assert "Traceback" not in proc.stderr and "controller.gains.kp" in proc.stderr


CERT_KEYS = {"k_C", "k_C_delta", "delta_C", "delta_M", "delta_g", "m1", "m2", "k_qd1", "k_qd2", "k_p1", "k_p2",
             "k_d1", "k_d2", "alpha", "rho", "mu", "epsilon", "r", "conditions", "conditions_hold", "verdict", "scope",
             "region_invariant", "bounds_mode"}


@pytest.mark.parametrize("mode", ["paper", "tight"])
def test_certify_json(capsys, mode):
    # without the validated transient (issue 23 proves it from its start) the regional certificate is conditional
    assert main(["certify", str(ROOT / "examples" / "paper_nonlinear.toml"), "--json", "--bounds", mode,
                 "--transient-steps", "0"]) == 3
    out = json.loads(capsys.readouterr().out)
    assert out["verdict"] == "conditional"
    assert CERT_KEYS <= set(out)
    assert out["bounds_mode"] == mode and out["conditions_hold"] is True and "certified" not in out and out["scope"] == "regional"
    assert out["region_invariant"] is False
    assert all({"name", "holds", "margin"} <= set(c) for c in out["conditions"])
    assert mode in out["methods"]["delta_C"]


def test_certify_text_says_when_the_region_is_not_invariant(capsys):
    assert main(["certify", str(ROOT / "examples" / "paper_nonlinear.toml"), "--transient-steps", "0"]) == 3
    text = capsys.readouterr().out
    assert text.startswith("design paper_nonlinear (paper_nonlinear): CONDITIONAL")
    assert "region invariant: NO" in text and "exit 3" in text


def test_certify_exit_codes_follow_the_verdict(tmp_path, capsys):
    assert main(["certify", str(ROOT / "examples" / "paper_linear.toml")]) == 0
    strict = tmp_path / "strict.toml"
    strict.write_text((ROOT / "examples" / "paper_linear.toml").read_text().replace(
        'bounds = "paper"', 'bounds = "paper"\nkd_margin = 50.0'))
    assert main(["certify", str(strict)]) == 1
    assert "FAILED" in capsys.readouterr().out


CERT_BAD = {
    "no_table": (LINEAR.split("# Theorem 1")[0] + LINEAR.split("bounds = \"paper\"")[1].split("\n", 1)[1],
                 ["certificate", "[certificate] table"]),
    "inverted_interval": (LINEAR.replace("payload_min = 0.0", "payload_min = 2.0"), ["certificate.payload_min", "at most"]),
    "negative_mass": (LINEAR.replace("payload_min = 0.0", "payload_min = -1.0"), ["certificate.payload_min", ">= 0.0"]),
    "empty_region": (LINEAR.replace("error_bound = [1.6, 1.6]", "error_bound = []"), ["certificate.error_bound"]),
    "zero_region": (LINEAR.replace("velocity_error_bound = [10.0, 10.0]", "velocity_error_bound = [0.0, 10.0]"),
                    ["certificate.velocity_error_bound", "positive"]),
    "bad_mode": (LINEAR.replace('bounds = "paper"', 'bounds = "loose"'), ["certificate.bounds", "paper"]),
}


@pytest.mark.parametrize("case", CERT_BAD)
def test_certify_bad_input(case, tmp_path, capsys):
    text, needles = CERT_BAD[case]
    path = _write(tmp_path, text)
    assert main(["certify", str(path)]) == 2
    err = capsys.readouterr().err
    assert str(path) in err
    for needle in needles:
        assert needle in err, err
