"""The compile cache with the real simulator: reuse across processes, concurrent compiles, and the
no-compiler fallback. (Hostile caches: test_cache_security.py.)"""
from __future__ import annotations

import hashlib
import json
import os
import subprocess
import sys
import textwrap
from dataclasses import replace

import casadi as ca
import numpy as np
import pytest

from gainbench.sim.compile import load_compiled
from gainbench.sim.errors import CompileError, EnvironmentFault
from gainbench.sim.simulator import Simulator

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

CHILD = textwrap.dedent("""
    import json, sys
    from dataclasses import replace
    from gainbench.design.files import load_design
    from gainbench.sim.simulator import Simulator
    d = load_design({root!r} + "/examples/paper_linear.toml")
    s = Simulator(d.closed_loop(replace(d.scenario, horizon=1.0, tail_start=None)))
    print(json.dumps({{"compiled": s.compiled, "library": str(s.library), "ise": s.run(d.theta).ise}}))
""")


def _child(cache, extra_env=None):
    env = {**os.environ, "GAINBENCH_CACHE_DIR": str(cache), **(extra_env or {})}
    return subprocess.Popen([sys.executable, "-c", CHILD.format(root=ROOT)], env=env,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def _short(design):
    return design.closed_loop(replace(design.scenario, horizon=1.0, tail_start=None))


def test_a_second_process_reuses_the_library(tmp_path, monkeypatch, paper_linear):
    monkeypatch.setenv("GAINBENCH_CACHE_DIR", str(tmp_path))
    first = Simulator(_short(paper_linear))
    assert first.compiled and first.library.parent == tmp_path
    digest = hashlib.sha256(first.library.read_bytes()).hexdigest()
    record = first.library.with_name(first.library.name + ".sha256")
    assert record.read_text() == f"{digest}  {first.library.name}\n"
    again = Simulator(_short(paper_linear))
    assert not again.compiled and again.library == first.library
    out, err = _child(tmp_path).communicate(timeout=120)
    child = json.loads(out)
    assert child["compiled"] is False, err
    assert child["library"] == str(first.library)
    assert child["ise"] == first.run(paper_linear.theta).ise


def test_two_processes_compiling_at_once_both_succeed(tmp_path):
    procs = [_child(tmp_path) for _ in range(2)]
    results = [json.loads(p.communicate(timeout=180)[0]) for p in procs]
    assert all(p.returncode == 0 for p in procs)
    assert results[0]["library"] == results[1]["library"]
    assert results[0]["ise"] == results[1]["ise"]
    assert sorted(r["compiled"] for r in results) == [False, True]  # the second waited for the first's library
    leftovers = [f for f in os.listdir(tmp_path) if f.startswith(".tmp-")]
    assert leftovers == []


def test_the_key_covers_the_flags(tmp_path, monkeypatch):
    monkeypatch.setenv("GAINBENCH_CACHE_DIR", str(tmp_path))
    x = ca.SX.sym("x", 2)
    fn = ca.Function("tiny", [x], [3 * ca.sin(x) + x[0]])
    a = load_compiled(fn)
    b = load_compiled(fn, flags=("-O2", "-fPIC", "-shared"))
    assert a.key != b.key and a.library != b.library and b.compiled_now


def test_without_a_compiler_it_warns_and_still_simulates(tmp_path, monkeypatch, paper_linear):
    monkeypatch.setenv("GAINBENCH_CACHE_DIR", str(tmp_path))
    loop = paper_linear.closed_loop(replace(paper_linear.scenario, horizon=0.2, tail_start=None))
    compiled = Simulator(loop).run(paper_linear.theta)
    monkeypatch.setenv("CC", "")
    with pytest.warns(RuntimeWarning, match="no C compiler"):
        vm = Simulator(loop)
    assert vm.library is None
    np.testing.assert_allclose(vm.run(paper_linear.theta).final_state, compiled.final_state, atol=1e-12)
    with pytest.raises(CompileError, match="no C compiler"):
        Simulator(loop, require_compiler=True)


def test_a_broken_compiler_is_a_clear_error(tmp_path, monkeypatch, paper_linear):
    monkeypatch.setenv("GAINBENCH_CACHE_DIR", str(tmp_path))
    monkeypatch.setenv("CC", "false")
    with pytest.raises(CompileError, match="failed on the generated simulator") as info:
        Simulator(_short(paper_linear))
    assert isinstance(info.value, EnvironmentFault) and info.value.exit_code == 1  # the machine's fault
    assert [f for f in os.listdir(tmp_path) if f.startswith(".tmp-")] == []
