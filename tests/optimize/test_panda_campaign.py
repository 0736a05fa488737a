"""The Panda campaign end to end (slow): `gainbench run examples/panda_campaign.toml` searches linear
PD+ gains for MuJoCo Menagerie's Panda (MJCF, armature, a wrist off its axis) on a slow cycle and
finds a design proved by Theorem 1, inside the actuators' torque limits, and ends in its report."""
from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

from support.optional import needs_mujoco

ROOT = Path(__file__).resolve().parents[2]


@pytest.mark.slow
@needs_mujoco
def test_the_panda_campaign_finds_a_proved_design(tmp_path):
    from gainbench.optimize.results import load_results

    out = tmp_path / "run"
    proc = subprocess.run([sys.executable, "-m", "gainbench", "run", str(ROOT / "examples" / "panda_campaign.toml"),
                           "--out", str(out), "--quiet"], capture_output=True, text=True, timeout=1500)
    assert proc.returncode == 0, proc.stderr[-3000:]
    (family,) = load_results(out).families
    record = family.best.record
    assert family.certificate.get("verdict") == "proved" and family.certificate.get("meets_requirement")
    assert record.feasible
    assert all(peak <= limit * (1 + 1e-9) for peak, limit in zip(record.metrics["peak_torque"], (87,) * 4 + (12,) * 3))
    assert (out / "report.pdf").stat().st_size > 10_000
