"""The issue's acceptance test: `certify --json` gives the same numbers and verdicts cold and
warm (a fresh compile cache and bounds store, then the filled ones), on a quiet machine and with
both cores busy. Only the fields that say how a run went, not what it proved, may differ: the
SDP's ``solve_time`` (seconds, information) and each refined bound's ``from_cache``."""
from __future__ import annotations

import contextlib
import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
CASES = [("paper_nonlinear.toml", ()), ("paper_nonlinear.toml", ("--bounds", "tight")),
         ("three_link_linear.toml", ()), ("ur5_linear.toml", ())]
RUN_FACTS = {"solve_time", "from_cache"}  # how a run went; every other field is what it proved


def _proved(value):
    """The JSON without RUN_FACTS, at any depth."""
    if isinstance(value, dict):
        return {k: _proved(v) for k, v in value.items() if k not in RUN_FACTS}
    if isinstance(value, list):
        return [_proved(v) for v in value]
    return value


def _certify(file: str, flags: tuple[str, ...], cache: Path) -> tuple[dict, dict]:
    env = {**os.environ, "GAINBENCH_CACHE_DIR": str(cache)}
    env.pop("GAINBENCH_BOUNDS_STORE", None)
    done = subprocess.run([sys.executable, "-m", "gainbench", "certify", str(ROOT / "examples" / file), "--json",
                           *flags], capture_output=True, text=True, env=env, timeout=3600)
    assert done.returncode in (0, 1, 3), done.stderr
    raw = json.loads(done.stdout)
    return raw, _proved(raw)


@contextlib.contextmanager
def _busy_cores(count: int = 2):
    """``count`` child processes burning a CPU each, killed afterwards."""
    burners = [subprocess.Popen([sys.executable, "-c", "while True: pass"]) for _ in range(count)]
    try:
        yield
    finally:
        for p in burners:
            p.kill()
        for p in burners:
            p.wait()


@pytest.mark.slow
def test_certify_is_the_same_cold_warm_quiet_and_loaded(tmp_path):
    # each case and phase its own fresh folder: cold means no compiled library and no stored bound
    # (the paper and tight runs of one design share the mode-independent bounds otherwise)
    results = {case: [] for case in CASES}
    for i, case in enumerate(CASES):
        results[case] += [_certify(*case, tmp_path / f"quiet{i}"), _certify(*case, tmp_path / f"quiet{i}")]
    with _busy_cores():
        for i, case in enumerate(CASES):
            results[case] += [_certify(*case, tmp_path / f"loaded{i}"), _certify(*case, tmp_path / f"loaded{i}")]
    for case, runs in results.items():
        (cold, cold_proved), (warm, warm_proved) = runs[0], runs[1]
        for raw, proved in runs[1:]:
            assert proved == cold_proved, case
        assert not any(r["from_cache"] for r in cold["refinement"].values()), case
        assert all(r["from_cache"] for r in warm["refinement"].values()), case
        if cold["transient"] is not None:  # the validated transient: integrated cold, read back warm
            assert not cold["transient"]["from_cache"] and warm["transient"]["from_cache"], case
    verdicts = {case: runs[0][1]["verdict"] for case, runs in results.items()}
    assert verdicts[("ur5_linear.toml", ())] == "proved", verdicts  # the defaults prove the UR5
    assert verdicts[("paper_nonlinear.toml", ())] == "proved", verdicts  # by its validated transient
