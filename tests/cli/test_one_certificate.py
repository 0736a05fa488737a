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


def test_work_budget_flags_override_the_file_and_json_shows_the_work(tmp_path, monkeypatch, capsys):
    """--refine-cells and --sdp-solves override [certificate]; --json shows per refined bound the
    cells spent, whether it converged and whether it came from the store, and the SDP's solves."""
    import json

    from gainbench.cli import main
    from gainbench.design.model_bounds import clear_caches

    monkeypatch.setenv("GAINBENCH_CACHE_DIR", str(tmp_path / "cache"))
    monkeypatch.delenv("GAINBENCH_BOUNDS_STORE", raising=False)
    clear_caches()
    design = str(ROOT / "examples" / "paper_linear.toml")
    main(["certify", design, "--json", "--bounds", "tight", "--refine-cells", "64", "--sdp-solves", "3"])
    out = json.loads(capsys.readouterr().out)
    k_C = out["refinement"]["k_C (payload 1)"]  # needs more than 64 cells (m1 converges in 26)
    assert k_C["max_cells"] == 64 and k_C["cells"] >= 1 and k_C["converged"] is False and k_C["from_cache"] is False
    assert "seconds" not in k_C
    sdp = out["ultimate_bound"]
    assert sdp["sdp_solves"] == 3 and sdp["solves"] <= 3 and sdp["stopped_by_budget"] is True
    clear_caches()
    main(["certify", design, "--json", "--bounds", "tight", "--refine-cells", "64", "--sdp-solves", "3"])
    again = json.loads(capsys.readouterr().out)
    assert again["refinement"]["k_C (payload 1)"]["from_cache"] is True
    assert again["refinement"]["k_C (payload 1)"]["bound"] == k_C["bound"]
    clear_caches()
    main(["certify", design, "--bounds", "tight", "--refine-cells", "64", "--sdp-solves", "3"])
    text = capsys.readouterr().out
    assert "from the bounds store: m1" in text and "SDP 3 of 3 solves (stopped by the budget)" in text


def test_bad_work_budget_flags_and_a_removed_key_exit_2(tmp_path, capsys):
    from gainbench.cli import main

    design = str(ROOT / "examples" / "paper_linear.toml")
    assert main(["certify", design, "--refine-cells", "-1"]) == 2
    assert "--refine-cells: expected a whole number from 0 to 100000000" in capsys.readouterr().err
    assert main(["certify", design, "--sdp-solves", "-1"]) == 2
    capsys.readouterr()
    old = tmp_path / "old.toml"
    old.write_text((ROOT / "examples" / "paper_linear.toml").read_text().replace(
        "[certificate]\n", "[certificate]\ntime_budget = 3.0\n"))
    assert main(["certify", str(old)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "certificate.time_budget" in err[0] and "refine_cells" in err[0]


def test_the_wall_limit_stops_with_exit_1_and_no_result(tmp_path, monkeypatch, capsys):
    """--wall-limit is a guard: past it certify gives no number at all (exit 1, naming it)."""
    from gainbench.cli import main
    from gainbench.design.model_bounds import clear_caches

    monkeypatch.setenv("GAINBENCH_BOUNDS_STORE", "0")
    clear_caches()
    endless = tmp_path / "endless.toml"  # a tolerance no bound reaches: the 10^8 cells are all spent
    endless.write_text((ROOT / "examples" / "three_link_linear.toml").read_text().replace(
        "[certificate]\n", "[certificate]\ntolerance = 1e-12\n"))
    code = main(["certify", str(endless), "--json", "--refine-cells", "100000000", "--wall-limit", "0.5"])
    captured = capsys.readouterr()
    assert code == 1 and captured.out == ""
    assert "--wall-limit 0.5 s" in captured.err
    assert main(["certify", str(ROOT / "examples" / "paper_linear.toml"), "--wall-limit", "-1"]) == 2


def test_the_wall_limit_wrapped_by_a_c_call_still_stops_with_exit_1(monkeypatch, capsys):
    """The limit's exception raised inside a ctypes call comes back as a ctypes.ArgumentError
    (seen once in CI): certify still stops with exit 1 and the limit's message, no traceback."""
    import ctypes
    import time

    import gainbench.design.certificate as certificate
    from gainbench import cli

    def interrupted_in_c(design, spec):
        try:
            time.sleep(30)  # the alarm fires here
        except cli._WallLimit as exc:
            raise ctypes.ArgumentError(f"argument 2: {type(exc).__name__}: {exc}") from None
        raise AssertionError("the wall limit did not fire")

    monkeypatch.setattr(certificate, "certify", interrupted_in_c)
    code = cli.main(["certify", str(ROOT / "examples" / "paper_linear.toml"), "--wall-limit", "0.2"])
    captured = capsys.readouterr()
    assert code == 1 and captured.out == ""
    assert "--wall-limit 0.2 s" in captured.err and "ArgumentError" not in captured.err
