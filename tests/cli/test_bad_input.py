"""Every bad input in a design or campaign file ends in exit 2 and one line
`gainbench: error: FILE: KEY: expected ..., got ...`, never a traceback; and the words a command
prints follow from its numbers (converged, nan, null)."""
from __future__ import annotations

import json
import math
from dataclasses import replace
from pathlib import Path

import pytest

from gainbench.cli import main

from support.campaign_files import small_campaign_text

ROOT = Path(__file__).resolve().parents[2]
LINEAR = (ROOT / "examples" / "paper_linear.toml").read_text()
NONLINEAR = (ROOT / "examples" / "paper_nonlinear.toml").read_text()
BINARY = b"\x89PNG\r\n\x1a\n\x00\x00\xff\xfe not a TOML file"
LATIN1 = LINEAR.replace('name = "paper_linear"', 'name = "caf\xe9"').encode("latin-1")
RUN = ["--workers", "1", "--quiet", "--no-report"]
ARM = """name = "arm"
gravity = {gravity}
[[robot.links]]
length = {length}
mass = {mass}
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


def _design(old: str, new: str, text: str = LINEAR) -> str:
    assert old in text, old
    return text.replace(old, new, 1)


def _campaign(old: str, new: str) -> str:
    text = small_campaign_text(budget=8)
    assert old in text, old
    return text.replace(old, new, 1)


def _arm(gravity: float = 9.81, length: float = 1.0, mass: float = 1.0) -> str:
    return _design('builtin = "paper_two_link"', ARM.format(gravity=gravity, length=length, mass=mass))


def _expression(formula: str) -> str:
    return _design('kind = "paper"            # eq. (58)', f'kind = "expression"\nq = ["0.1*sin(t)", "{formula}"]')


def _last_family_bounds(table: str) -> str:
    head, tail = small_campaign_text(budget=8).rsplit("[family.caps]", 1)
    return f"{head}[family.bounds]\n{table}\n[family.caps]{tail}"


# (command, file content, key named in the message, words of the message)
CASES = {
    # 1. bytes that are not UTF-8 text
    "simulate binary": ("simulate", BINARY, "(encoding)", "byte 0x89 on line 1"),
    "certify binary": ("certify", BINARY, "(encoding)", "UTF-8 text"),
    "compare binary": ("compare", BINARY, "(encoding)", "UTF-8 text"),
    "run binary": ("run", BINARY, "(encoding)", "UTF-8 text"),
    "simulate latin-1": ("simulate", LATIN1, "(encoding)", "byte 0xe9 on line 3"),
    "certify latin-1": ("certify", LATIN1, "(encoding)", "byte 0xe9 on line 3"),
    "compare latin-1": ("compare", LATIN1, "(encoding)", "byte 0xe9 on line 3"),
    "run latin-1": ("run", _campaign('name = "small"', 'name = "sm\xe9ll"').encode("latin-1"), "(encoding)",
                    "byte 0xe9 on line 2"),
    # 2. numbers that overflow or cannot be stored
    "horizon 1e308": ("simulate", _design("horizon = 10.0", "horizon = 1e308"), "scenario.horizon", "<= 1e+12"),
    "horizon of 400 digits": ("simulate", _design("horizon = 10.0", "horizon = " + "9" * 400), "scenario.horizon",
                              "does not even fit a 64-bit float"),
    "horizon 2**63": ("simulate", _design("horizon = 10.0", "horizon = 9223372036854775808"), "scenario.horizon",
                      "<= 1e+12, got 9223372036854775808"),
    "gains 1e308": ("simulate", _design("kp = [197.06, 41.94]", "kp = [1e308, 41.94]"), "controller.gains.kp[1]",
                    "<= 1e+12"),
    "gains of 400 digits": ("certify", _design("kd = [70.11, 14.6]", f"kd = [70.11, {'9' * 400}]"),
                            "controller.gains.kd[2]", "does not even fit a 64-bit float"),
    "seeds 2**63": ("run", _campaign("seeds = [1, 2]", "seeds = [9223372036854775808]"), "seeds[1]",
                    "a whole number <= 4294967295"),
    "budget of 400 digits": ("run", _campaign("budget = 8", "budget = " + "9" * 400), "budget",
                             "a whole number <= 1000000000"),
    "noise seed 2**64": ("simulate", _design("tail_start = 5.0", "tail_start = 5.0\nsampling = { rate = 1000.0 }\n"
                                             "noise = { position_std = [1e-4, 1e-4], seed = 18446744073709551616 }"),
                         "scenario.noise.seed", "a whole number <= 4294967295"),
    # 3. caps that divide
    "zero caps": ("run", _campaign("kp_max = [1000.0, 400.0]", "kp_max = [0.0, 0.0]"), "family[1].caps.kp_max[1]",
                  "a positive number"),
    # 4. bounds outside a parameter's domain
    "negative kd_vel bounds": ("run", _last_family_bounds("kd_vel = [-5.0, -1.0]"), "family[2].bounds.kd_vel",
                               "lower >= 0 (kd_vel, velocity softening of k_dii, makes no sense otherwise)"),
    "zero kp_off bounds": ("run", _last_family_bounds("kp_off = [0.0, 1.0]"), "family[2].bounds.kp_off",
                           "lower >= 1e-09 (kp_off, offset of k_pii"),
    "negative gain in a design": ("certify", _design("kd_vel = [0.07, 0.07]", "kd_vel = [0.07, -0.07]", NONLINEAR),
                                  "controller.gains.kd_vel", "numbers >= 0 (kd_vel"),
    # 5. trajectory formulas
    "1/0": ("simulate", _expression("1/0"), "trajectory.q[2]", "at t = 0 s"),  # inf, or nan before CasADi 3.7
    "10.0**400": ("simulate", _expression("10.0**400"), "trajectory.q[2]", "q = inf at t = 0 s"),
    "sin(t, t)": ("simulate", _expression("sin(t, t)"), "trajectory.q[2]", "sin(...) with one argument"),
    "min(t)": ("simulate", _expression("min(t)"), "trajectory.q[2]", "min(...) with two or more arguments"),
    "unknown name": ("simulate", _expression("omega*t"), "trajectory.q[2]", "only t, pi, e and functions"),
    "long formula": ("simulate", _expression("+".join(["t"] * 1500)), "trajectory.q[2]", "at most 2000 characters"),
    "deep formula": ("simulate", _expression("cos(" * 60 + "t" + ")" * 60), "trajectory.q[2]",
                     "nested at most 50 levels deep"),
    "a pole everywhere": ("certify", _expression("1/(t-t)"), "trajectory.q[2]", "at t = 0 s"),
    "a pole at t = 3": ("compare", _expression("1/(t-3)"), "trajectory.q[2]", "q = inf at t = 3 s"),
    "a pole in a campaign": ("run", _campaign('kind = "paper"', 'kind = "expression"\nq = ["t", "log(t - 1)"]'),
                             "trajectory.q[2]", "q = nan at t = 0 s"),
    # 6. implausible robots, absurd gains at certify
    "kp 1e308 at certify": ("certify", _design("kp = [197.06, 41.94]", "kp = [1e308, 1e308]"), "controller.gains.kp[1]",
                            "<= 1e+12"),
    "gravity 1e308": ("certify", _arm(gravity=1e308), "robot.gravity", "a number <= 1000.0"),
    "a link of 1e6 m": ("certify", _arm(length=1e6), "robot.links[1].length", "a number <= 100.0"),
    "a link of 1e6 kg": ("simulate", _arm(mass=1e6), "robot.links[1].mass", "a number <= 100000.0"),
    "a payload of 1e6 kg": ("certify", _design("payload = 1.0 ", "payload = 1e6 "), "scenario.payload",
                            "a number <= 100000.0"),
}


def _run(command: str, path: Path, tmp_path: Path) -> list[str]:
    if command == "run":
        return ["run", str(path), "--out", str(tmp_path / "out"), *RUN]
    return [command, str(path)]


def _one_error_line(capsys, code: int) -> str:
    err = capsys.readouterr().err
    lines = [line for line in err.splitlines() if line.strip()]
    assert code == 2 and "Traceback" not in err and len(lines) == 1, err
    assert lines[0].startswith("gainbench: error: ")
    return lines[0]


@pytest.mark.parametrize("case", CASES)
def test_a_bad_input_is_exit_2_and_one_line_naming_file_and_key(case, tmp_path, capsys):
    command, content, key, words = CASES[case]
    path = tmp_path / "input.toml"
    (path.write_bytes if isinstance(content, bytes) else path.write_text)(content)
    line = _one_error_line(capsys, main(_run(command, path, tmp_path)))
    assert line.startswith(f"gainbench: error: {path}: {key}: expected "), line
    assert words in line, line
    assert not (tmp_path / "out").exists()  # a refused campaign starts nothing


def test_a_campaign_whose_baseline_is_not_utf8(tmp_path, capsys):
    baseline = tmp_path / "baseline.toml"
    baseline.write_bytes(LATIN1)
    path = tmp_path / "campaign.toml"
    path.write_text(small_campaign_text(budget=8).replace(str(ROOT / "examples" / "paper_linear.toml"), str(baseline)))
    line = _one_error_line(capsys, main(["run", str(path), "--out", str(tmp_path / "out"), *RUN]))
    assert line.startswith(f"gainbench: error: {path}: family[1].baseline: expected a valid design file ({baseline}: "
                           "(encoding): expected UTF-8 text"), line


def test_compare_refuses_a_directory_as_its_pdf_before_any_work(tmp_path, capsys, monkeypatch):
    import gainbench.reports.compare as module

    monkeypatch.setattr(module, "compare_views", lambda paths: pytest.fail("simulated before checking -o"))
    line = _one_error_line(capsys, main(["compare", str(ROOT / "examples" / "paper_linear.toml"), "-o", str(tmp_path)]))
    assert line == f"gainbench: error: -o: expected a PDF file to write, not a directory, got '{tmp_path}'"
    missing = tmp_path / "no" / "such" / "folder" / "c.pdf"
    line = _one_error_line(capsys, main(["compare", str(ROOT / "examples" / "paper_linear.toml"), "-o", str(missing)]))
    assert "-o: expected a PDF file in an existing folder" in line


# ----- 7. words that follow from the numbers --------------------------------------------------

SHORT = {"horizon = 10.0": "horizon = 2.0", "tail_start = 5.0": "tail_start = 1.0"}


def _short(text: str, **gains: str) -> str:
    for old, new in {**SHORT, **gains}.items():
        text = _design(old, new, text)
    return text


@pytest.mark.parametrize("gains", [("kp = [0.0, 0.0]", "kd = [0.0, 0.0]"), ("kp = [1e-6, 1e-6]", "kd = [1e-6, 1e-6]")],
                         ids=["zero", "tiny"])
def test_zero_or_tiny_gains_do_not_converge(tmp_path, capsys, gains):
    path = tmp_path / "weak.toml"
    path.write_text(_short(LINEAR, **{"kp = [197.06, 41.94]": gains[0], "kd = [70.11, 14.6]": gains[1]}))
    assert main(["simulate", str(path)]) == 0
    out = capsys.readouterr().out
    assert "did not converge (tail error " in out and "rad > 0.25 rad)" in out and " converged" not in out
    assert main(["simulate", str(path), "--json"]) == 0
    data = json.loads(capsys.readouterr().out)
    assert data["converged"] is False and data["tail_tolerance"] == 0.25 and max(data["tail_max_error"]) > 0.25


def test_the_paper_design_converges_within_the_stated_tolerance(capsys):
    assert main(["simulate", str(ROOT / "examples" / "paper_linear.toml")]) == 0
    assert "converged (tail error 0.128 rad <= 0.25 rad)" in capsys.readouterr().out


def test_a_diverged_design_prints_no_nan_or_infinity_in_json(tmp_path, capsys):
    path = tmp_path / "stiff.toml"  # gains no RK4 step of 1 ms can follow: the run diverges
    path.write_text(_short(LINEAR, **{"kp = [197.06, 41.94]": "kp = [1e12, 1e12]"}))
    for command in (["simulate", str(path), "--json"], ["compare", str(path), "--json"]):
        assert main(command) == 0
        out = capsys.readouterr().out
        assert "NaN" not in out and "Infinity" not in out
        data = json.loads(out)
        row = data["designs"][0] if "designs" in data else data
        assert row["diverged"] is True and row["ise"] is None and row["tail_max_error"] == [None, None]
    assert row["time_into_band"] == [None, None]  # a non-finite error is in no band
    assert main(["simulate", str(path)]) == 0
    assert "DIVERGED" in capsys.readouterr().out


def test_a_nan_torque_prints_as_nan_not_as_a_zero_peak(paper_linear, linear_sim):
    from gainbench.cli import _summary

    result = linear_sim.run(paper_linear.theta)
    broken = replace(result, initial_torque=(math.nan, result.initial_torque[1]), peak_torque=(0.0, 80.0),
                     diverged=True)
    text = _summary("d", "linear_pd", broken, 1e-3)
    assert "initial torque [nan, 80.01] N m   peak torque [nan, 80] N m" in text and "DIVERGED" in text


@pytest.mark.parametrize("option, value, words", [
    ("--plot", "{tmp}", "--plot: expected a PNG file to write, not a directory"),
    ("--plot", "{tmp}/no/such/folder/plot.png", "--plot: expected a PNG file in an existing folder"),
    ("--plot", "{tmp}/plot.txt", "--plot: expected an image file name ending in one of ["),
    ("--payload", "nan", "--payload: expected a mass in kg, 0 to 1e5, got nan"),
    ("--payload", "1e308", "--payload: expected a mass in kg, 0 to 1e5, got 1e+308"),
])
def test_bad_simulate_options_are_one_line(tmp_path, capsys, option, value, words):
    path = tmp_path / "short.toml"
    path.write_text(_short(LINEAR))
    line = _one_error_line(capsys, main(["simulate", str(path), option, value.format(tmp=tmp_path)]))
    assert line.startswith(f"gainbench: error: {words}"), line


@pytest.mark.parametrize("command, content", [
    ("simulate", _design("horizon = 10.0", "horizon = 10.0\n" + "h" * 10_000 + " = 1.0")),
    ("certify", _design("kd = [70.11, 14.6]", "kd = [70.11, 14.6]\n" + "k" * 10_000 + " = [1.0, 1.0]")),
    ("run", _campaign("payload_nominal = 0.5", "payload_nominal = 0.5\npayload_nom" + "a" * 10_000 + " = 0.5")),
    ("run", _campaign(str(ROOT / "examples" / "paper_linear.toml"), "/" + "d" * 4000 + "/linear.toml")),
], ids=["scenario key", "gain key", "campaign key", "baseline path"])
def test_a_very_long_key_or_path_gives_a_short_line(tmp_path, capsys, command, content):
    path = tmp_path / "long.toml"
    path.write_text(content)
    line = _one_error_line(capsys, main(_run(command, path, tmp_path)))
    assert len(line) < 1000 + len(str(path)) and "..." in line, line
