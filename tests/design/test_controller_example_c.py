"""examples/c/main.c, the README's C program, builds beside an export with the command the README
gives (and the strict flags), runs, and prints what gb_torque returns through ctypes."""
from __future__ import annotations

import re
import subprocess
from pathlib import Path

import numpy as np
import pytest

from support.c_controller import STRICT_FLAGS, compile_controller, export_folder, gcc
from support.optional import needs_robots

ROOT = Path(__file__).resolve().parents[2]
MAIN = ROOT / "examples" / "c" / "main.c"


def _build_and_run(folder: Path, flags: tuple[str, ...]) -> str:
    """``gcc FLAGS -I exported examples/c/main.c exported/gainbench_controller.c -lm -o controller_demo``
    (the README's command, from the repository root) and the program's output."""
    program = folder.parent / f"controller_demo{len(flags)}"
    command = [gcc(), *flags, "-I", str(folder), str(MAIN.relative_to(ROOT)), str(folder / "gainbench_controller.c"),
               "-lm", "-o", str(program)]
    build = subprocess.run(command, cwd=ROOT, capture_output=True, text=True, check=False)
    assert build.returncode == 0 and not build.stderr.strip(), f"{' '.join(command)}:\n{build.stderr}"
    return subprocess.run([str(program)], capture_output=True, text=True, check=True).stdout


def _torques(text: str, heading: str) -> tuple[int, np.ndarray]:
    block = text.split(f"{heading}: status ")[1]
    status = int(block.split("\n", 1)[0])
    values = re.findall(r"^  tau\[\d+\] = (\S+) N m$", block.split(": status ")[0], re.MULTILINE)
    return status, np.array([float(v) for v in values])


@pytest.mark.parametrize("example", ["paper_nonlinear", pytest.param("ur5_linear", marks=needs_robots)])
def test_the_c_example_prints_the_exported_controllers_torque(tmp_path, example):
    folder = export_folder(ROOT / "examples" / f"{example}.toml", tmp_path / "export")
    n = int(re.search(r"#define GB_NUM_JOINTS (\d+)", (folder / "gainbench_controller.h").read_text()).group(1))
    readme_build = _build_and_run(folder, ("-std=c99", "-O2"))  # the README's command
    assert _build_and_run(folder, STRICT_FLAGS) == readme_build
    assert readme_build.startswith(f"{n} joints, designed for 1000 Hz\n")
    controller = compile_controller(folder, n)
    q_d, v_d, a_d = controller.reference(0.5)
    want_status, want = controller.torque(q_d - 0.01, v_d, q_d, v_d, a_d)
    status, tau = _torques(readme_build, "at t = 0.5 s")
    assert status == want_status == 0 and tau.shape == (n,)
    np.testing.assert_array_equal(tau, want)  # %.17g reads back exactly
    status, tau = _torques(readme_build, "with q[0] = NaN")
    assert status == -1 and (tau == 0.0).all() and tau.shape == (n,)


def test_the_readme_shows_what_the_c_example_prints(tmp_path):
    folder = export_folder(ROOT / "examples" / "paper_nonlinear.toml", tmp_path / "export")
    readme = (ROOT / "README.md").read_text()
    shown = readme.split("<!-- output:controller-demo -->\n```text\n", 1)[1].split("```", 1)[0]
    assert _build_and_run(folder, ("-std=c99", "-O2")) == shown
