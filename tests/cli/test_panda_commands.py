"""The Panda (7 joints, fingers held at 0) through every command (slow): simulate, certify (a
verdict with its reasons, within the time budget), a small campaign, its report and a
comparison, each a clean exit with every joint in the output."""
from __future__ import annotations

import json
import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
PANDA = ROOT / "examples" / "panda_linear.toml"


def _gainbench(*args: str, env: dict | None = None) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "gainbench", *args], capture_output=True, text=True, timeout=900,
                          env={**os.environ, **(env or {})})


def _campaign(tmp_path: Path) -> Path:
    """A short Panda campaign: the example's study, 2 s, linear PD+ searched around its gains."""
    design = PANDA.read_text()
    study = design[design.index("[robot]"):design.index("[controller]")]
    study = study.replace("horizon = 10.0", "horizon = 2.0").replace("[certificate]\n", "[certificate]\nrefine_cells = 20000\n")
    text = f'''name = "panda_small"
budget = 12
seeds = [1]
{study}
[objective]
kind = "ise"

[optimizer]
name = "cmaes"
popsize = 6

[[family]]
name = "linear_pd"
baseline = "{PANDA}"
[family.bounds]
kp = [50.0, 3000.0]
kd = [2.0, 200.0]
[family.caps]
kp_max = [3000.0, 3000.0, 3000.0, 3000.0, 600.0, 600.0, 300.0]
kd_max = [200.0, 200.0, 200.0, 200.0, 40.0, 40.0, 20.0]
'''
    path = tmp_path / "panda_small.toml"
    path.write_text(text)
    return path


@pytest.mark.slow
def test_the_panda_runs_through_every_command(tmp_path):
    from gainbench.sim.errors import ConfigError
    from gainbench.sim.urdf import robots_folder

    try:
        robots_folder()
    except ConfigError as exc:  # example-robot-data is an optional extra
        pytest.skip(f"no built-in Panda: {exc}")
    sim = _gainbench("simulate", str(PANDA), "--json")
    assert sim.returncode == 0, sim.stderr
    result = json.loads(sim.stdout)
    assert len(result["peak_torque"]) == 7 and all(p <= l for p, l in zip(result["peak_torque"], [87] * 4 + [12] * 3))

    short = tmp_path / "panda_short.toml"
    short.write_text(PANDA.read_text().replace("[certificate]\n", "[certificate]\nrefine_cells = 20000\n"))
    cert = _gainbench("certify", str(short), "--json")
    assert cert.returncode in (0, 1, 3), cert.stderr  # a verdict, never a crash
    verdict = json.loads(cert.stdout)
    assert verdict["verdict"] in ("failed", "conditional", "proved") and len(verdict["kp_min"]) == 7
    if verdict["verdict"] == "failed":  # the reasons are named, with the bound against its sample
        assert any(not c["holds"] for c in verdict["conditions"]) and "m1" in verdict["refinement"]

    campaign, out = _campaign(tmp_path), tmp_path / "run"
    run = _gainbench("run", str(campaign), "--out", str(out), "--quiet", "--workers", "1")
    assert run.returncode == 0, run.stderr[-3000:]
    assert (out / "report.pdf").is_file() and "best linear_pd" in run.stdout
    # the Panda's m1 is not proved positive within the budget (README, "Limits"), so every
    # candidate is uncertified, and the summary says there is no design rather than nothing
    assert "best linear_pd: none" in run.stdout or "best linear_pd: objective" in run.stdout
    report = _gainbench("report", str(out), "-o", str(tmp_path / "again.pdf"))
    assert report.returncode == 0, report.stderr
    best = out / "best_linear_pd.toml"
    compared = _gainbench("compare", str(short), str(best) if best.exists() else str(short), "-o",
                          str(tmp_path / "compare.pdf"))
    assert compared.returncode == 0, compared.stderr
    assert (tmp_path / "compare.pdf").stat().st_size > 10_000
    assert re.search(r"panda", compared.stdout + compared.stderr + run.stdout, re.I)
