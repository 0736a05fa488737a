"""One certificate everywhere: every option of the [certificate] table gives the same verdict
through `gainbench certify`, `gainbench compare --json` and the report's views."""
from __future__ import annotations

import contextlib
import io
import json
from pathlib import Path

import pytest

from gainbench.cli import main

ROOT = Path(__file__).resolve().parents[2]

OPTIONS = [
    ("paper_linear", {}),
    ("paper_linear", {"kd_margin": 50.0}),  # k_d1 = 14.6 < delta_C + 50: fails everywhere
    ("paper_linear", {"bounds": "tight"}),
    ("paper_linear", {"payload_min": 0.4, "payload_max": 1.2}),
    ("paper_nonlinear", {}),
    ("paper_nonlinear", {"kd_margin": 1.0}),
    ("paper_nonlinear", {"error_bound": [3.0, 3.0]}),  # a wider region: k_d1 falls below delta_C
    ("paper_nonlinear", {"velocity_error_bound": [5.0, 5.0], "bounds": "tight"}),
]


def _with_certificate(tmp_path: Path, name: str, changes: dict) -> Path:
    import tomllib

    import tomli_w

    data = tomllib.loads((ROOT / "examples" / f"{name}.toml").read_text())
    data["certificate"].update(changes)
    path = tmp_path / f"{name}.toml"
    path.write_text(tomli_w.dumps(data))
    return path


def _json(*args) -> tuple[int, dict]:
    out = io.StringIO()
    with contextlib.redirect_stdout(out):
        code = main(list(args))
    return code, json.loads(out.getvalue())


@pytest.mark.parametrize("name, changes", OPTIONS, ids=[f"{n}-{'-'.join(c) or 'file'}" for n, c in OPTIONS])
def test_certify_compare_and_report_agree(tmp_path, name, changes):
    from gainbench.design.files import load_design
    from gainbench.reports.analysis import Views

    path = _with_certificate(tmp_path, name, changes)
    _, cert = _json("certify", str(path), "--json")
    _, compared = _json("compare", str(path), "--json")
    design = load_design(path)
    spec = design.certificate_spec()
    view = Views(design.robot, design.trajectory, design.scenario, spec).view(design.name, design.family, design.theta)
    assert compared["designs"][0]["verdict"] == cert["verdict"] == view.verdict
    assert view.certificate["r"] == pytest.approx(cert["r"]) if cert["r"] is not None else True
    if "kd_margin" in changes and name == "paper_linear":
        assert cert["verdict"] == "failed"  # the option is not dropped on any path
