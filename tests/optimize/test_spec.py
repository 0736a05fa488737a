"""Campaign files are validated completely before any work starts."""
from __future__ import annotations

import json
import re
from pathlib import Path

import numpy as np
import pytest

from gainbench.cli import main
from gainbench.optimize.spec import load_campaign
from gainbench.sim.errors import ConfigError

from support.campaign_files import small_campaign_text


def _load(tmp_path, text):
    path = tmp_path / "c.toml"
    path.write_text(text)
    return path, load_campaign(path)


def test_the_small_campaign_loads(small_campaign_file):
    c = load_campaign(small_campaign_file)
    assert [f.name for f in c.families] == ["linear_pd", "paper_nonlinear"]
    assert c.budget == 48 and c.seeds == (1, 2) and c.optimizer.name == "cmaes"
    linear = c.family("linear_pd")
    assert linear.baseline is not None and linear.kp_cap == (1000.0, 400.0)
    theta = linear.baseline.theta
    np.testing.assert_allclose(linear.decode(linear.encode(theta)), [theta], rtol=1e-12)
    assert len(c.config_hash) == 64


def test_paper_campaign_caps_admit_the_paper_gains():
    from gainbench.design.gain_bounds import gain_bounds
    c = load_campaign("examples/paper_campaign.toml")
    for search in c.families:
        g = gain_bounds(search.family, search.baseline.theta, c.study.certificate.region)
        assert all(v <= cap for v, cap in zip(g.kp_max, search.kp_cap))
        assert all(v <= cap for v, cap in zip(g.kd_max, search.kd_cap))


BAD = {
    "unknown_optimizer": (('name = "cmaes"', 'name = "pso"'), "optimizer.name"),
    "unknown_family": (('name = "linear_pd"', 'name = "pid"'), "family"),
    "zero_budget": (("budget = 48", "budget = 0"), "budget"),
    "inverted_bounds": (("[family.caps]\nkp_max = [1000.0, 400.0]\nkd_max = [150.0, 80.0]\n\n[[family]]",
                         "[family.bounds]\nkp = [500.0, 10.0]\n[family.caps]\nkp_max = [1000.0, 400.0]\n"
                         "kd_max = [150.0, 80.0]\n\n[[family]]"), "family[1].bounds.kp"),
    "bad_seeds": (("seeds = [1, 2]", "seeds = [1, 1]"), "seeds"),
    "unknown_key": (("budget = 48", "budget = 48\nbudgett = 3"), "budgett"),
    "robust_without_payloads": (('kind = "ise"', 'kind = "ise"\nrobust = "worst"'), "objective.payloads"),
    "bad_cap_length": (("kp_max = [1000.0, 400.0]", "kp_max = [1000.0]"), "family[1].caps.kp_max"),
    "wrong_baseline": (("paper_linear.toml", "paper_nonlinear.toml"), "family[1].baseline"),
}


@pytest.mark.parametrize("case", BAD)
def test_bad_campaigns_name_file_and_key(case, tmp_path, capsys):
    (old, new), key = BAD[case]
    text = small_campaign_text()
    assert old in text
    path = tmp_path / "bad.toml"
    path.write_text(text.replace(old, new, 1))
    with pytest.raises(ConfigError) as info:
        load_campaign(path)
    assert info.value.key.startswith(key) and info.value.file == str(path)
    assert main(["run", str(path), "--quiet", "--out", str(tmp_path / "out")]) == 2
    assert str(path) in capsys.readouterr().err
    assert not (tmp_path / "out").exists()  # nothing started


def test_the_realistic_campaign_loads():
    c = load_campaign("examples/realistic_campaign.toml")
    sc = c.study.scenario
    assert sc.sampling.rate == 250.0 and sc.sampling.delay and sc.noise.active and sc.friction is not None
    assert c.objective.noise_seeds == (1, 2, 3) and c.objective.robust == "worst"
    ideal = c.checks[0].scenario
    assert ideal.sampling is None and ideal.noise is None and ideal.friction is None


@pytest.mark.parametrize("name", ["paper_campaign.toml", "realistic_campaign.toml"])
def test_every_example_campaign_loads(name):
    c = load_campaign(f"examples/{name}")
    assert [f.name for f in c.families] == ["linear_pd", "paper_nonlinear"]
    assert all(f.baseline is not None for f in c.families)  # relative to the campaign file
    assert [c.name for c in c.checks][-4:] == ["1000 Hz", "500 Hz", "250 Hz", "125 Hz"]


def _swap(old: str, new: str) -> str:
    text = small_campaign_text()
    assert old in text, old
    return text.replace(old, new, 1)


CAPS = "[family.caps]\nkp_max = [1000.0, 400.0]\nkd_max = [150.0, 80.0]\n\n[[family]]"
BAD_KEYS = {
    "unknown key (objective)": (_swap('kind = "ise"', 'kind = "ise"\nrobustness = "worst"'), "objective.robustness",
                                "no such key here; known keys are"),
    "unknown key (weights)": (_swap('kind = "ise"', 'kind = "weighted"\n[objective.weights]\nise = 1.0\nmse = 1.0'),
                              "objective.weights.mse", "known keys are ['iae', 'ise', 'itae', 'tail']"),
    "unknown key (optimizer)": (_swap("popsize = 8", "popsize = 8\nsigma = 0.3"), "optimizer.sigma",
                                "known keys are ['name', 'popsize', 'refine', 'restarts', 'sigma0']"),
    "a DE key for CMA-ES": (_swap("popsize = 8", "popsize = 8\nmutation = [0.5, 1.0]"), "optimizer.mutation",
                            "no such key"),
    "unknown key (family)": (_swap('name = "linear_pd"', 'name = "linear_pd"\nseeds = [1]'), "family[1].seeds",
                             "known keys are ['baseline', 'bounds', 'caps', 'name', 'require']"),
    "unknown key (caps)": (_swap("kd_max = [150.0, 80.0]", "kd_mx = [150.0, 80.0]"), "family[1].caps.kd_mx",
                           "no such key"),
    "unknown key (bounds)": (_swap(CAPS, "[family.bounds]\nkq = [1.0, 2.0]\n" + CAPS), "family[1].bounds.kq",
                             "known keys are ['kd', 'kp']"),
    "unknown key (check)": (small_campaign_text() + '\n[[check]]\nname = "x"\nsampl = 1\n', "check[1].sampl",
                            "no such key"),
    "unknown key (check sub-table)": (small_campaign_text() + '\n[[check]]\nname = "x"\n[check.sampling]\nrat = 1.0\n',
                                      "check[1].sampling.rat", "no such key"),
    "unknown key (sweep)": (small_campaign_text() + "\n[sweep]\nrates = [250.0]\nhold = true\n", "sweep.hold",
                            "known keys are ['delay', 'rates']"),
    "unknown key (pareto)": (small_campaign_text() + "\n[pareto]\ntorque_scales = [0.5]\nscales = 1\n", "pareto.scales",
                             "no such key"),
    "wrong type": (_swap("budget = 48", "budget = 48.0"), "budget", "a whole number"),
    "wrong type (seeds)": (_swap("seeds = [1, 2]", 'seeds = ["1"]'), "seeds[1]", "a whole number"),
    "non-finite number": (_swap("popsize = 8", "popsize = 8\nsigma0 = inf"), "optimizer.sigma0", "a finite number"),
    "negative cap": (_swap("kp_max = [1000.0, 400.0]", "kp_max = [1000.0, -400.0]"), "family[1].caps.kp_max[2]",
                     "a positive number"),
    "bounds pair": (_swap(CAPS, "[family.bounds]\nkp = [1.0, 2.0, 3.0]\n" + CAPS), "family[1].bounds.kp",
                    "at most 2 entries"),
    "log-scale bound at zero": (_swap(CAPS, "[family.bounds]\nkp = [0.0, 2.0]\n" + CAPS), "family[1].bounds.kp",
                                "a positive lower bound"),
    "unknown family (second)": (_swap('name = "paper_nonlinear"', 'name = "pid"'), "family[2].name", "one of ["),
    "cap vector length (second)": (
        small_campaign_text().rsplit("kp_max = [1000.0, 400.0]", 1)[0] + "kp_max = [1000.0]\nkd_max = [150.0, 80.0]\n",
        "family[2].caps.kp_max", "a list of 2 numbers (one per joint)"),
    "check with a bad rate": (small_campaign_text() + '\n[[check]]\nname = "x"\nsampling = { rate = -1.0 }\n',
                              "check[1].sampling.rate", "a positive number"),
    "check rate and step": (small_campaign_text() + '\n[[check]]\nname = "x"\nsampling = { rate = 300.0 }\n',
                            "check[1].dt", "a whole fraction of the control period"),
    "check vector length": (small_campaign_text() + '\n[[check]]\nname = "x"\nq0 = [0.0]\n', "check[1].q0",
                            "a list of 2 numbers (one per joint)"),
    "check names": (small_campaign_text() + '\n[[check]]\nname = "x"\n[[check]]\nname = "x"\n', "check",
                    "distinct check names"),
    "sweep rate": (small_campaign_text() + "\n[sweep]\nrates = [250.0, 0.0]\n", "sweep.rates[2]", "a positive number"),
    "pareto scale": (small_campaign_text() + "\n[pareto]\ntorque_scales = [0.5, 1.5]\n", "pareto.torque_scales[2]",
                     "a number < 1.0"),
    "weighted without weights": (_swap('kind = "ise"', 'kind = "weighted"'), "objective.weights", "at least one"),
    "unknown trajectory kind": (_swap('kind = "paper"', 'kind = "spline"'), "trajectory.kind", "one of ['paper'"),
    "negative payload": (_swap("payload = 1.0", "payload = -1.0"), "scenario.payload", "a number >= 0.0"),
}


@pytest.mark.parametrize("case", BAD_KEYS)
def test_bad_campaign_keys_are_named_from_1(case, tmp_path):
    text, key, needle = BAD_KEYS[case]
    path = tmp_path / "bad.toml"
    path.write_text(text)
    with pytest.raises(ConfigError) as info:
        load_campaign(path)
    message = str(info.value)
    assert info.value.key == key, message
    assert message.startswith(f"{path}: {key}: expected ") and needle in message and "\n" not in message


def test_the_optimizer_table_is_tagged_by_name(tmp_path):
    _, de = _load(tmp_path, _swap("popsize = 8", "popsize = 8\nmutation = [0.4, 0.9]\nrecombination = 0.5").replace(
        'name = "cmaes"', 'name = "de"'))
    assert (de.optimizer.name, de.optimizer.mutation, de.optimizer.recombination) == ("de", (0.4, 0.9), 0.5)
    _, default = _load(tmp_path, _swap('name = "cmaes"\n', ""))
    assert default.optimizer.name == "cmaes" and default.optimizer.popsize == 8 and default.optimizer.sigma0 == 0.25


def test_the_printed_schema_validates_the_examples(capsys):
    import tomllib

    from gainbench.optimize.spec import CampaignFile, campaign_schema
    from support.json_schema import KNOWN, keywords, schema_errors

    assert main(["schema", "campaign"]) == 0
    schema = json.loads(capsys.readouterr().out)
    assert schema == campaign_schema() and keywords(schema) <= KNOWN
    for name in ("paper_campaign.toml", "realistic_campaign.toml"):
        data = tomllib.loads(Path("examples", name).read_text())
        assert schema_errors(schema, data) == [], name
        CampaignFile.model_validate(data)
    data = tomllib.loads(small_campaign_text())
    assert schema_errors(schema, data) == []
    for change in ({"budgett": 3}, {"seeds": [1, 1]}, {"optimizer": {"name": "pso"}},
                   {"family": [{"name": "linear_pd", "bounds": {"kp_num": [1.0, 2.0]}}]}):
        assert schema_errors(schema, {**data, **change}), change


ROOT = Path(__file__).resolve().parents[2]


def _swap_last(old: str, new: str) -> str:
    """The small campaign with the last ``old`` (the second family's) replaced."""
    head, tail = small_campaign_text().rsplit(old, 1)
    return head + new + tail


LIMITS = {
    "zero caps": (_swap("kp_max = [1000.0, 400.0]", "kp_max = [0.0, 0.0]"), "family[1].caps.kp_max[1]",
                  "a positive number"),
    "infinite cap": (_swap("kd_max = [150.0, 80.0]", "kd_max = [inf, 80.0]"), "family[1].caps.kd_max[1]",
                     "a finite number"),
    "a negative velocity softening": (_swap_last("[family.caps]", "[family.bounds]\nkd_vel = [-5.0, -1.0]\n"
                                                                   "[family.caps]"),
                                      "family[2].bounds.kd_vel", "lower >= 0 (kd_vel, velocity softening of k_dii"),
    "a zero offset": (_swap_last("[family.caps]", "[family.bounds]\nkd_off = [0.0, 1.0]\n[family.caps]"),
                      "family[2].bounds.kd_off", "lower >= 1e-09 (kd_off, offset of k_dii"),
    "a negative gain bound": (_swap(CAPS, "[family.bounds]\nkd = [-1.0, 1.0]\n" + CAPS), "family[1].bounds.kd",
                              "lower >= 0 (kd, derivative gain k_dii"),
    "huge bounds": (_swap(CAPS, "[family.bounds]\nkp = [1.0, 1e308]\n" + CAPS), "family[1].bounds.kp[2]",
                    "a number <= 1e+12"),
    "seed 2**63": (_swap("seeds = [1, 2]", "seeds = [9223372036854775808]"), "seeds[1]", "a whole number <= 4294967295"),
    "seed 2**32": (_swap("seeds = [1, 2]", "seeds = [4294967296]"), "seeds[1]", "a whole number <= 4294967295"),
    "a 400-digit budget": (_swap("budget = 48", "budget = " + "9" * 400), "budget", "a whole number <= 1000000000"),
    "a huge population": (_swap("popsize = 8", "popsize = 100000000"), "optimizer.popsize", "a whole number <= 10000"),
    "too many restarts": (_swap("popsize = 8", "popsize = 8\nrestarts = 64"), "optimizer.restarts",
                          "a whole number <= 10"),
    "a step beyond the unit cube": (_swap("popsize = 8", "popsize = 8\nsigma0 = 5.0"), "optimizer.sigma0",
                                    "a number <= 1.0"),
    "DE mutation beyond scipy's": (_swap('name = "cmaes"', 'name = "de"\nmutation = [0.5, 2.5]'), "optimizer.mutation[2]",
                                   "a number < 2.0"),
    "DE recombination": (_swap('name = "cmaes"', 'name = "de"\nrecombination = 1.5'), "optimizer.recombination",
                         "a number <= 1.0"),
    "noise seed 2**40": (_swap('kind = "ise"', 'kind = "ise"\nrobust = "worst"\nnoise_seeds = [1099511627776]'),
                         "objective.noise_seeds[1]", "a whole number <= 4294967295"),
    "pareto seed": (small_campaign_text() + "\n[pareto]\ntorque_scales = [0.5]\nseed = -1\n", "pareto.seed",
                    "a whole number >= 0"),
    "a name with a slash": (_swap('name = "small"', 'name = "../elsewhere"'), "name", "without / or \\"),
    "a name with a NUL": (_swap('name = "small"', 'name = "a\\u0000b"'), "name", "printable characters"),
    "an output with a NUL": (_swap('output = "unused"', 'output = "a\\u0000b"'), "output", "printable characters"),
    "a pole in the reference": (_swap('kind = "paper"', 'kind = "expression"\nq = ["1/(t - 1)", "t"]'),
                                "trajectory.q[1]", "q = inf at t = 1 s"),
    "a 1e6 kg payload": (_swap("payload = 1.0", "payload = 1e6"), "scenario.payload", "a number <= 100000.0"),
    "an endless refinement budget": (_swap("velocity_error_bound = [10.0, 10.0]", "velocity_error_bound = [10.0, 10.0]"
                                           "\nrefine_cells = 1000000000000"), "certificate.refine_cells",
                                     "a whole number <= 100000000"),
    "a check name of 100 000 characters": (small_campaign_text() + f'\n[[check]]\nname = "{"x" * 100_000}"\n',
                                           "check[1].name", "a label of 1 to 100 printable characters"),
}


@pytest.mark.parametrize("case", LIMITS)
def test_values_beyond_their_limits_are_refused_at_parse_time(case, tmp_path):
    text, key, needle = LIMITS[case]
    path = tmp_path / "bad.toml"
    path.write_text(text)
    with pytest.raises(ConfigError) as info:
        load_campaign(path)
    message = str(info.value)
    assert info.value.key == key and message.startswith(f"{path}: {key}: expected ") and needle in message, message


def test_a_baseline_that_is_not_utf8_names_the_baseline_key(tmp_path):
    baseline = tmp_path / "latin1.toml"
    baseline.write_bytes((ROOT / "examples" / "paper_linear.toml").read_text().replace("paper_linear", "caf\xe9", 1)
                         .encode("latin-1"))
    text = small_campaign_text().replace(str(ROOT / "examples" / "paper_linear.toml"), str(baseline))
    with pytest.raises(ConfigError) as info:
        _load(tmp_path, text)
    assert info.value.key == "family[1].baseline" and "(encoding)" in str(info.value) and "0xe9" in str(info.value)


def _hash(tmp_path, text: str) -> str:
    return _load(tmp_path, text)[1].config_hash


def test_the_config_hash_is_of_what_the_file_means(tmp_path):
    """Comments, key order, 1 written as 1.0 and defaults written out keep the hash; any value changes it."""
    text = small_campaign_text()
    same = ["# a comment added\n" + text.replace("horizon = 2.0", "horizon = 2  # s"),
            text.replace('[objective]\nkind = "ise"', '[objective]\nkind = "ise"\nrobust = "none"'),
            text.replace("payload = 1.0\npayload_nominal = 0.5", "payload_nominal = 0.5\npayload = 1.0")]
    different = [text.replace("horizon = 2.0", "horizon = 2.5"), text.replace("seeds = [1, 2]", "seeds = [2, 1]"),
                 text.replace("budget = 48", "budget = 49")]
    base = _hash(tmp_path, text)
    assert all(_hash(tmp_path, t) == base for t in same)
    assert len({base, *(_hash(tmp_path, t) for t in different)}) == 1 + len(different)


def test_the_config_hash_holds_baselines_by_content(tmp_path):
    linear = (ROOT / "examples" / "paper_linear.toml").read_text()
    baseline = tmp_path / "baseline.toml"
    text = small_campaign_text().replace(str(ROOT / "examples" / "paper_linear.toml"), str(baseline))
    baseline.write_text(linear)
    base = _hash(tmp_path, text)
    baseline.write_text("# only a comment more\n" + linear)
    assert _hash(tmp_path, text) == base
    moved = tmp_path / "moved.toml"
    moved.write_text(linear)
    assert _hash(tmp_path, text.replace(str(baseline), str(moved))) == base  # the content, not the path
    baseline.write_text(linear.replace("kp = [197.06, 41.94]", "kp = [197.06, 41.95]"))
    assert _hash(tmp_path, text) != base


def test_a_comment_edit_does_not_block_resume(tmp_path, capsys):
    path = tmp_path / "c.toml"
    path.write_text(small_campaign_text(budget=8))
    out = str(tmp_path / "out")
    assert main(["run", str(path), "--out", out, "--workers", "1", "--quiet", "--no-report"]) == 0
    path.write_text("# tuned later, comment only\n" + small_campaign_text(budget=8))
    capsys.readouterr()
    assert main(["run", str(path), "--out", out, "--workers", "1", "--quiet", "--no-report", "--resume"]) == 0
    assert "already finished" in capsys.readouterr().out


def test_the_config_hash_holds_a_urdf_arm_by_what_its_file_describes(tmp_path):
    """Reformatting the URDF keeps the hash (and --resume); changing a mass changes it."""
    urdf = (ROOT / "examples" / "planar_two_link.urdf").read_text()
    (tmp_path / "arm.urdf").write_text(urdf)
    robot = '[robot]\nurdf = "arm.urdf"\n[robot.payload]\nlink = "tip"\n'
    text = small_campaign_text().replace('[robot]\nbuiltin = "paper_two_link"\n', robot)
    text = re.sub(r"baseline = .*\n", "", text)  # the paper's designs are for the built-in arm
    base = _hash(tmp_path, text)
    (tmp_path / "arm.urdf").write_text(urdf.replace("<robot ", "<!-- reformatted -->\n<robot  "))
    assert _hash(tmp_path, text) == base
    (tmp_path / "arm.urdf").write_text(urdf.replace('<mass value="1.0"/>', '<mass value="1.01"/>', 1))
    assert _hash(tmp_path, text) != base
