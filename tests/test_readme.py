"""The README cannot drift: its numbers are what the code produces, and its commands run verbatim.

- Every ``<!-- numbers:NAME -->`` block equals what ``scripts/readme_numbers.py`` computes now
  (the campaign's block after running the campaign, in the slow test).
- Every ```sh block after the two set-up commands runs, in the order written, on a copy of the
  repository, with the virtual environment's commands on PATH (as after `. .venv/bin/activate`)
  and ``GAINBENCH_BUDGET`` (documented in the README) standing in a short campaign for the long
  one. A command that the README says exits non-zero carries a comment ``# exits N``.
- Every ```python block runs after them, in the same copy.
"""
from __future__ import annotations

import os
import re
import shutil
import subprocess
import sys
import sysconfig
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
README = ROOT / "README.md"
SCRIPT = ROOT / "scripts" / "readme_numbers.py"


def _blocks(kind: str) -> list[str]:
    return re.findall(rf"```{kind}\n(.*?)```", README.read_text(), re.S)


def _tour_commands() -> list[tuple[str, int]]:
    """(command, expected exit code) of every runnable shell line, set-up blocks excluded."""
    commands = []
    for block in _blocks("sh"):
        for line in block.splitlines():
            line = line.strip()
            if not line or line.startswith("#"):
                continue
            if line.startswith("python3 -m venv"):
                continue  # the two set-up commands: this environment is already set up
            expected = re.search(r"#\s*exits\s+(\d+)", line)
            commands.append((line, int(expected.group(1)) if expected else 0))
    return commands


def test_readme_has_the_two_set_up_commands_and_a_tour():
    setup = [line for block in _blocks("sh") for line in block.splitlines() if line.startswith("python3 -m venv")]
    assert len(setup) == 2
    assert "gainbench run examples/paper_campaign.toml" in setup[0] and "pytest --run-slow" in setup[1]
    ci = (ROOT / ".ci" / "run").read_text()
    assert setup[1] in ci, ".ci/run must run exactly the README's test command"
    assert len(_tour_commands()) >= 5 and _blocks("python")


def test_readme_numbers_are_what_the_code_produces():
    out = subprocess.run([sys.executable, str(SCRIPT), "--check"], cwd=ROOT, capture_output=True, text=True)
    assert out.returncode == 0, out.stderr


def _copy_of_the_repository(tmp_path: Path) -> Path:
    files = subprocess.run(["git", "ls-files", "-co", "--exclude-standard"], cwd=ROOT, capture_output=True,
                           text=True, check=True).stdout.split()
    copy = tmp_path / "repo"
    for name in files:
        source = ROOT / name
        if source.is_file():
            target = copy / name
            target.parent.mkdir(parents=True, exist_ok=True)
            shutil.copy2(source, target)
    return copy


def _layered_venv(copy: Path) -> Path:
    """A virtual environment for the copy, layered over this one (its site folder added by a
    .pth line, so its own .pth files, cmeel's included, apply), with the copy installed
    editable. The tour's own ``pip install -e`` lines then install into it: they must never
    re-point this environment's editable install at the copy."""
    venv = copy / ".venv"
    subprocess.run([sys.executable, "-m", "venv", "--without-pip", str(venv)], check=True)
    site = subprocess.run([str(venv / "bin" / "python"), "-c", "import sysconfig; print(sysconfig.get_path('purelib'))"],
                          capture_output=True, text=True, check=True).stdout.strip()
    ours = sysconfig.get_path("purelib")  # this interpreter's
    # processed after the copy's own editable finder (names sort), so gainbench is the copy's
    (Path(site) / "zz_tour_base.pth").write_text(f"import site; site.addsitedir({ours!r})\n")
    (venv / "bin" / "pip").write_text(f"#!/bin/sh\nexec {venv / 'bin' / 'python'} -m pip \"$@\"\n")
    (venv / "bin" / "pip").chmod(0o755)
    subprocess.run([str(venv / "bin" / "pip"), "install", "-q", "--no-deps", "-e", str(copy)],
                   check=True, capture_output=True)
    return venv


@pytest.mark.slow
def test_the_tour_runs_verbatim_in_order(tmp_path):
    copy = _copy_of_the_repository(tmp_path)
    ours = Path(__import__("gainbench").__file__).resolve()
    bin_dir = _layered_venv(copy) / "bin"
    env = {**os.environ, "PATH": f"{bin_dir}{os.pathsep}{os.environ['PATH']}", "GAINBENCH_BUDGET": "160",
           "VIRTUAL_ENV": str(bin_dir.parent), "MPLBACKEND": "Agg"}
    main_job = next(line for block in _blocks("sh") for line in block.splitlines() if line.startswith("python3 -m venv"))
    first = main_job.split("&&")[-1].strip().replace(".venv/bin/", "")
    commands = [(first, 0)] + _tour_commands()
    for command, expected in commands:
        out = subprocess.run(command, shell=True, cwd=copy, env=env, capture_output=True, text=True, timeout=900)
        assert out.returncode == expected, f"`{command}` exited {out.returncode}:\n{out.stdout[-2000:]}\n{out.stderr[-3000:]}"
        assert "Traceback" not in out.stderr, f"`{command}`:\n{out.stderr[-3000:]}"
    for index, code in enumerate(_blocks("python")):
        out = subprocess.run([str(bin_dir / "python"), "-c", code], cwd=copy, env=env, capture_output=True, text=True,
                             timeout=900)
        assert out.returncode == 0, f"python block {index + 1} failed:\n{out.stderr[-3000:]}"
    where = subprocess.run([sys.executable, "-c", "import gainbench; print(gainbench.__file__)"], capture_output=True,
                           text=True, check=True).stdout.strip()
    assert Path(where).resolve() == ours, "the tour re-pointed the test environment's gainbench at its copy"


@pytest.mark.slow
def test_readme_paper_campaign_numbers_are_what_the_campaign_gives(tmp_path):
    """The full paper campaign (as the README's main command runs it), then its README block."""
    out = tmp_path / "paper_campaign"
    run = subprocess.run([sys.executable, "-m", "gainbench", "run", str(ROOT / "examples" / "paper_campaign.toml"),
                          "--out", str(out), "--workers", "1", "--quiet"], cwd=tmp_path, capture_output=True, text=True,
                         env={k: v for k, v in os.environ.items() if k != "GAINBENCH_BUDGET"}, timeout=1800)
    assert run.returncode == 0, run.stderr[-3000:]
    check = subprocess.run([sys.executable, str(SCRIPT), "--only", "--campaign", str(out), "--check"], cwd=ROOT,
                           capture_output=True, text=True)
    assert check.returncode == 0, check.stderr
