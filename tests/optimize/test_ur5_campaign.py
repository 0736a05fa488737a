"""The UR5 pick-and-place campaign end to end (slow): `gainbench run examples/ur5_campaign.toml`
with a small GAINBENCH_BUDGET finds a design of each family, certified at least conditionally
(linear PD+: proved, global), inside the URDF's effort limits, and ends in its PDF report."""
from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]


@pytest.mark.slow
def test_the_ur5_campaign_runs_certifies_and_reports(tmp_path):
    import pypdfium2 as pdfium

    from gainbench.optimize.results import load_results

    try:
        from gainbench.sim.urdf import robots_folder

        robots_folder()
    except Exception as exc:  # noqa: BLE001 - example-robot-data is an optional extra
        pytest.skip(f"no built-in UR5: {exc}")
    out = tmp_path / "run"
    proc = subprocess.run([sys.executable, "-m", "gainbench", "run", str(ROOT / "examples" / "ur5_campaign.toml"),
                           "--out", str(out), "--quiet"], capture_output=True, text=True, timeout=900,
                          env={**os.environ, "GAINBENCH_BUDGET": "24"})
    assert proc.returncode == 0, proc.stderr[-3000:]
    # no timed assertion (it flakes on a shared machine): the subprocess timeout guards against a runaway,
    # and the README's figure comes from a full run
    data = load_results(out)
    verdicts = {f.name: f.certificate.get("verdict") for f in data.families}
    assert verdicts["linear_pd"] == "proved" and verdicts["paper_nonlinear"] in ("conditional", "proved"), verdicts
    for f in data.families:
        record = f.best.record
        assert record.feasible and f.certificate.get("meets_requirement")
        assert all(peak <= limit for peak, limit in zip(record.metrics["peak_torque"], (150, 150, 150, 28, 28, 28)))
    pdf = out / "report.pdf"
    document = pdfium.PdfDocument(str(pdf))
    text = "\n".join(document[i].get_textpage().get_text_range() for i in range(len(document)))
    assert "ur5: 6 joints" in text and "shoulder_pan_joint" in text and "effort 150 N m" in text
    assert "joint 6 torque" in text and "proved" in text
