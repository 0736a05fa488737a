"""benchmarks/transient_cpu.py runs on a design with a small transient budget and prints the row it
promises: what the transient proved and its work, the same in both runs (its CPU seconds are
timings, never asserted)."""
from __future__ import annotations

import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
SCRIPT = ROOT / "benchmarks" / "transient_cpu.py"


def test_the_row_says_what_was_proved_and_that_both_runs_agree(tmp_path):
    text = (ROOT / "examples" / "paper_nonlinear.toml").read_text()
    design = tmp_path / "small_budget.toml"
    design.write_text(text.replace("[certificate]\n", "[certificate]\ntransient_steps = 3000\n", 1))
    done = subprocess.run([sys.executable, str(SCRIPT), "--design", str(design)], capture_output=True, text=True,
                          check=True, cwd=tmp_path)
    lines = done.stdout.splitlines()
    assert lines[0].startswith("| design | proved | entry time, s (first) | widths at entry")
    cells = [c.strip() for c in lines[2].strip("|").split("|")]
    assert cells[0].endswith("small_budget.toml")
    assert cells[1] == "no: the budget of 3000 piece-steps ran out" and cells[2] == "-" and cells[3] == "-"
    steps, work = int(cells[4]), int(cells[5].split()[0])
    assert 0 < steps <= work <= 3000
    assert float(cells[6].split()[0]) > 0 and cells[7].endswith("(met: 30 s)") and cells[8] == "yes"
