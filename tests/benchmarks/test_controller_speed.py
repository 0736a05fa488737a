"""benchmarks/controller_speed.py runs with a tiny call count and prints the shape it promises (its
figures are timings, never asserted)."""
from __future__ import annotations

import importlib.util
import json
import re
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
SCRIPT = ROOT / "benchmarks" / "controller_speed.py"
PAPER = ROOT / "examples" / "paper_nonlinear.toml"

needs_gcc = pytest.mark.skipif(shutil.which("gcc") is None, reason="gcc is not installed")


@pytest.fixture(scope="module")
def bench():
    spec = importlib.util.spec_from_file_location("controller_speed", SCRIPT)
    module = importlib.util.module_from_spec(spec)
    sys.modules["controller_speed"] = module  # dataclasses look their module up there
    spec.loader.exec_module(module)
    yield module
    del sys.modules["controller_speed"]


@needs_gcc
def test_the_markdown_table_has_a_row_per_design(tmp_path):
    done = subprocess.run([sys.executable, str(SCRIPT), "--calls", "50", "--repeat", "1", "--markdown",
                           "--design", str(PAPER), "--design", str(ROOT / "examples" / "paper_linear.toml")],
                          capture_output=True, text=True, check=True, cwd=tmp_path)
    lines = done.stdout.splitlines()
    assert lines[0].startswith("| design | joints | gb_torque (ns/call) | gb_reference (ns/call) | share of 1 ms")
    rows = [line for line in lines[2:] if line.startswith("| paper_")]
    assert [row.split("|")[1].strip() for row in rows] == ["paper_nonlinear", "paper_linear"]
    for row in rows:
        cells = [c.strip() for c in row.strip("|").split("|")]
        assert cells[1] == "2"
        torque, reference = float(cells[2]), float(cells[3])
        assert torque > 0 and reference > 0
        share_1k, share_500 = (float(c.rstrip(" %")) for c in cells[4:6])
        assert share_1k == pytest.approx(2 * share_500, rel=0.05, abs=2e-3)  # 1 ms is half of 2 ms
    assert re.search(r"^50 calls per function and run", lines[-1])


@needs_gcc
def test_the_json_rows_carry_the_figures_and_shares(bench, tmp_path, capsys):
    assert bench.main(["--calls", "40", "--repeat", "2", "--json", "--design", str(PAPER)]) == 0
    out = json.loads(capsys.readouterr().out)
    (row,) = out["rows"]
    assert row["design"] == "paper_nonlinear" and row["joints"] == 2 and row["calls"] == 40 and not row["skipped"]
    cycle = row["torque_ns"] + row["reference_ns"]
    assert row["share_1khz"] == pytest.approx(cycle / 1e6) and row["share_500hz"] == pytest.approx(cycle / 2e6)
    assert out["periods_ns"] == {"1 kHz": 1e6, "500 Hz": 2e6}


def test_a_design_that_cannot_load_is_a_skipped_row(bench, tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text('name = "bad"\n[robot]\nbuiltin = "no_such_arm"\n')
    row = bench.measure(bad, 10, 1, tmp_path)
    assert row.skipped and row.torque_ns is None
    assert "skipped: " in bench.markdown([row])
