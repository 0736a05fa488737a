"""`gainbench simulate` shows the torque tolerance it held the limits to, and by how much a joint
exceeds them."""
from __future__ import annotations

import json
from pathlib import Path

from gainbench.cli import main

ROOT = Path(__file__).resolve().parents[2]
LINEAR = (ROOT / "examples" / "paper_linear.toml").read_text()


def test_the_tolerance_is_shown_where_it_applies(capsys):
    assert main(["simulate", str(ROOT / "examples" / "paper_linear.toml")]) == 0
    out = capsys.readouterr().out
    assert "torque limits [200, 80] N m (tolerance 0.05 %: at most [200.1, 80.04] N m): held" in out, out


def test_an_exceeded_limit_names_the_joint_and_the_excess(tmp_path, capsys):
    path = tmp_path / "strict.toml"
    path.write_text(LINEAR.replace("torque_tolerance = 0.0005", "torque_tolerance = 0.0"))
    assert "torque_tolerance = 0.0" in path.read_text()
    assert main(["simulate", str(path)]) == 0
    out = capsys.readouterr().out
    line = next(x for x in out.splitlines() if "torque limits" in x)
    assert "EXCEEDED" in line and "joint 2: 80.0" in line and "> 80 N m by" in line, line
    assert main(["simulate", str(path), "--json"]) == 0
    data = json.loads(capsys.readouterr().out)
    assert data["torque_tolerance"] == 0.0 and data["torque_allowed"] == [200.0, 80.0]
    assert data["torque_limits_ok"] is False
