"""The validated transient in the certificate: the verdict it proves, its budget, its JSON and CLI."""
from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path

import pytest

from gainbench.cli import main
from gainbench.design.certificate import certify
from gainbench.design.files import load_design, read_design

EXAMPLES = Path(__file__).resolve().parents[2] / "examples"


@pytest.fixture(scope="module")
def nonlinear():
    design = load_design(EXAMPLES / "paper_nonlinear.toml")
    return design, certify(design)


def test_the_paper_nonlinear_design_is_proved_from_where_it_starts(nonlinear):
    _, cert = nonlinear
    assert not cert.ultimate.contains_initial_error  # the SDP alone leaves it conditional
    assert cert.transient is not None and cert.transient.proved and cert.transient.covered == 1.0
    assert 0.3 < cert.transient.entry_time < 1.0
    assert cert.verdict == "proved"
    assert any("validated transient" in note and "PROVED" in note for note in cert.notes)


def test_the_json_carries_the_transient(nonlinear):
    _, cert = nonlinear
    block = json.loads(json.dumps(cert.to_dict(), allow_nan=False))["transient"]
    assert block["method"] and block["proved"] is True and block["steps"] > 0 and block["work"] >= block["steps"]
    assert block["tube"]["start"] and block["tube"]["entries"]
    assert json.loads(json.dumps(cert.to_dict()))["proved_by"] == cert.proved_by
    assert cert.proved_by == "Theorem 1, the SDP invariant set and the validated transient"
    assert len(block["widths"]) == 4 and block["entry_time"] == pytest.approx(cert.transient.entry_time)


def test_no_budget_means_no_transient_and_the_old_verdict(nonlinear):
    design, _ = nonlinear
    cert = certify(design, replace(design.certificate_spec(), transient_steps=0))
    assert cert.transient is None and cert.verdict == "conditional" and cert.proved_by == "Theorem 1"


def test_a_budget_too_small_is_not_proved_and_says_so(nonlinear):
    design, _ = nonlinear
    cert = certify(design, replace(design.certificate_spec(), transient_steps=500))
    assert cert.transient is not None and not cert.transient.proved and cert.transient.work <= 500
    assert cert.verdict == "conditional"
    assert any("not proved" in note and "budget" in note for note in cert.notes)


def test_a_design_the_sdp_proves_needs_no_transient():
    design = load_design(EXAMPLES / "paper_linear.toml")
    cert = certify(design)
    assert cert.verdict == "proved" and cert.transient is None
    assert cert.proved_by == "Theorem 1"  # its confinement set lies in the region


def test_certify_exits_0_and_the_budget_flag_is_checked(capsys):
    assert main(["certify", str(EXAMPLES / "paper_nonlinear.toml")]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert "PROVED (Theorem 1, the SDP invariant set and the validated transient, regional scope" in lines[0]
    assert any(line.startswith("  validated transient: every payload inside the SDP invariant set by t = ")
               for line in lines)
    assert main(["certify", str(EXAMPLES / "paper_nonlinear.toml"), "--transient-steps", "0"]) == 3
    assert main(["certify", str(EXAMPLES / "paper_nonlinear.toml"), "--transient-steps", "-1"]) == 2


def test_a_table_without_the_key_keeps_its_meaning(tmp_path):
    _, data = read_design(EXAMPLES / "paper_nonlinear.toml")
    assert "transient_steps" not in data["certificate"]
    text = (EXAMPLES / "paper_nonlinear.toml").read_text().replace("[certificate]\n", "[certificate]\ntransient_steps = 7\n")
    (tmp_path / "d.toml").write_text(text)
    design, data = read_design(tmp_path / "d.toml")
    assert data["certificate"]["transient_steps"] == 7 and design.certificate_spec().transient_steps == 7
