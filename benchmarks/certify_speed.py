"""Certificate speed and bound tightness: the paper's arm, a 3-link and a 4-link planar arm.

For each arm and both bounds modes: the time of one Theorem 1 `certify` (model bounds, gain
bounds, SDP conditions, alpha and rho), the time of the SDP ultimate bound beside it (solved afresh),
and for every refined bound its guaranteed value against the best value found (dense random sampling and
the certificate's own multi-start local search, ``design.refine.best_found``: the truth lies between the
two, so their ratio is how loose the guarantee can be). Targets (issue "Certificates that mean what they
say"): the paper's arm under 0.5 s, a 3-link arm under 5 s, every bound within 10 % of its best found value.

With ``--kernels``: the CPU seconds (``time.process_time``) of one full ``certify`` (as the
command line runs it, the SDP ultimate bound included) of the paper's nonlinear arm (its own
paper bounds and tight ones), the 3-link arm and the UR5, with the branch and bound's affine
enclosures by the numpy interpreter (``design.affine``) and by the compiled kernel
(``design.affine_compiled``), side by side, and whether the two certificates are the same.

With ``--cpu``: the CPU seconds of one ``certify`` (the SDP ultimate bound included, as the
command line runs it) of the paper's nonlinear arm, the 3-link arm and the UR5 with their files'
own settings, cold and warm side by side, against the targets (issue 19): each run in a fresh
process, cold with an empty cache folder (the compiled kernels and the bounds store built anew),
warm with the folder the cold run filled. The CPU time is ``time.process_time`` of that process
plus its children's (the compiler's), from loading the design to the certificate; the imports
before it (Python's start-up cost of gainbench, numpy, scipy, CasADi and cvxpy, the same for
every design: cvxpy alone is about 1 s) are shown in a column of their own; the verdict and
whether the cold and warm certificates agree are printed beside it. ``--set KEY=VALUE`` (repeatable)
overrides a ``[certificate]`` key in temporary copies of the example files, e.g. a large budget
so that nothing stops early on a loaded machine.

Run from the repository root:  python benchmarks/certify_speed.py [--json] [--markdown] [--kernels]
[--cpu [--set KEY=VALUE ...] [--example FILE ...]]
"""
from __future__ import annotations

import argparse
import json
import math
import os
import re
import resource
import subprocess
import sys
import tempfile
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]


def four_link_design(three):
    """The 3-link example with a fourth, lighter link (a wrist) and a payload at its tip."""
    from gainbench.design.families import get_family
    from gainbench.sim.robot import Link, PayloadMount, PointMass
    from gainbench.sim.trajectory import Sinusoids

    robot = three.robot
    links = robot.links + (Link(0.3, 0.5, 0.15, 0.5 * 0.3**2 / 12),)
    masses = robot.point_masses + (PointMass(2, 0.4, 0.4, "motor 4"),)
    robot4 = replace(robot, name="four_link", links=links, point_masses=masses, payload=PayloadMount(3, 0.3))
    traj = three.trajectory
    traj4 = Sinusoids(traj.offset + (0.3,), traj.amplitude + ((0.2,),), traj.frequency + ((2.5,),), traj.phase + ((0.0,),))
    family = get_family(three.family.name, 4)
    theta = np.r_[three.theta[:3], 20.0, three.theta[3:], 2.0]
    scenario = replace(three.scenario, torque_limits=three.scenario.torque_limits + (10.0,))
    extra = {"certificate": {**three.extra["certificate"], "error_bound": [1.0] * 4, "velocity_error_bound": [10.0] * 4}}
    return replace(three, name="four_link_linear", robot=robot4, trajectory=traj4, family=family, theta=theta,
                   scenario=scenario, extra=extra)


def sampled_extremes(design, samples: int = 50_000, seed: int = 0) -> dict[str, float]:
    """Dense random sampling of the quantities the refined bounds enclose (the truth is between)."""
    import casadi as ca

    from gainbench.sim.dynamics import build_dynamics

    robot, spec = design.robot, design.certificate_spec()
    lo_m, hi_m = spec.uncertainty.payload_min, spec.uncertainty.payload_max
    dev = spec.uncertainty.max_deviation
    n = robot.n
    dyn = build_dynamics(robot)
    rng = np.random.default_rng(seed)
    Q = rng.uniform(-math.pi, math.pi, (samples, n))
    Y = rng.standard_normal((samples, n))
    Y /= np.linalg.norm(Y, axis=1)[:, None]
    M = lambda m: np.array(dyn.M.map(samples)(Q.T, m)).T.reshape(samples, n, n)  # noqa: E731
    q, y = ca.SX.sym("q", n), ca.SX.sym("y", n)

    def coriolis(fn):
        v = fn(q, y) @ y
        return float(np.sqrt(np.array(ca.Function("c", [q, y], [ca.dot(v, v)]).map(samples)(Q.T, Y.T)).max()))

    g_B = np.array(dyn.g.map(samples)(Q.T, 1.0)).T - np.array(dyn.g.map(samples)(Q.T, 0.0)).T
    return {
        "m1": float(np.linalg.eigvalsh(M(lo_m))[:, 0].min()),
        "m2": float(np.linalg.eigvalsh(M(hi_m))[:, -1].max()),
        "delta_M": dev * float(np.linalg.eigvalsh(M(1.0) - M(0.0))[:, -1].max()),
        "delta_g": dev * float(np.linalg.norm(g_B, axis=1).max()),
        f"k_C (payload {lo_m:g})": coriolis(lambda q, y: dyn.C(q, y, lo_m)),
        f"k_C (payload {hi_m:g})": coriolis(lambda q, y: dyn.C(q, y, hi_m)),
        "k_C_delta": dev * coriolis(lambda q, y: dyn.C(q, y, 1.0) - dyn.C(q, y, 0.0)),
    }


def measure(design) -> dict:
    from gainbench.design import model_bounds as bounds
    from gainbench.design.certificate import certify

    spec = design.certificate_spec()
    rows = {}
    for mode in ("paper", "tight"):
        bounds.clear_caches()  # every bound computed afresh (the disk store is off: main sets its variable)
        start = time.perf_counter()
        cert = certify(design, replace(spec, mode=mode), ultimate=False)  # Theorem 1 alone (the SDP: README)
        rows[mode] = {"seconds": time.perf_counter() - start, "verdict": cert.verdict, "delta_C": cert.bounds.delta_C,
                      "m1": cert.bounds.m1, "refinement": cert.bounds.refinement}
    sdp = _time_sdp(design, spec)
    sampled = sampled_extremes(design)
    tight = rows["tight"]["refinement"]
    table = []
    for name, value in sampled.items():
        if name in tight:
            bound = tight[name].bound
            # the best of dense sampling and the refinement's multi-start local search
            value = min(value, tight[name].sampled) if name == "m1" else max(value, tight[name].sampled)
            table.append({"bound_name": name, "guaranteed": bound, "sampled": value,
                          "ratio": bound / value if value else math.nan, "cells": tight[name].cells,
                          "converged": tight[name].converged})
    return {"design": design.name, "joints": design.robot.n,
            "certify_seconds": {m: rows[m]["seconds"] for m in rows}, "verdict": {m: rows[m]["verdict"] for m in rows},
            "sdp": sdp, "bounds": table}


def _time_sdp(design, spec) -> dict:
    """The SDP ultimate bound (design.ultimate) in the spec's own bounds mode, solved afresh
    (cvxpy's compilation of the problem's shape included for the first arm of each size)."""
    from gainbench.design.certificate import certify
    from gainbench.design.ultimate import forget_solved, ultimate_bound

    cert = certify(design, spec, ultimate=False)
    forget_solved()
    start = time.perf_counter()
    result = ultimate_bound(design, spec, cert.bounds, cert.gains)
    return {"seconds": time.perf_counter() - start, "feasible": result.feasible,
            "position_bound": list(result.position_bound) if result.feasible else None}


KERNEL_CASES = (("paper_nonlinear.toml", None), ("paper_nonlinear.toml", "tight"), ("three_link_linear.toml", None),
                ("ur5_linear.toml", None))
"""The examples ``--kernels`` certifies, each with its bounds mode (None: the file's own)."""


def kernel_rows(cases=KERNEL_CASES) -> list[dict]:
    """One row per case: certify's CPU seconds with numpy's affine enclosures and with the
    compiled kernel's, and whether the two certificates agree (verdict, gains, every model
    bound and refined bound)."""
    from gainbench.design import affine, refine
    from gainbench.design.affine_compiled import kernel_library
    from gainbench.design.files import load_design

    start = time.process_time()
    kernel_library()  # built or loaded from the cache once, not inside a timed run
    rows = [{"case": "compiled kernel: build or cache load", "cpu_seconds": time.process_time() - start}]
    for name, mode in cases:
        design = load_design(ROOT / "examples" / name)
        spec = design.certificate_spec()
        spec = spec if mode is None else replace(spec, mode=mode)
        _cpu_certify(design, spec)  # warm-up: imports, CasADi graphs, the SDP's compilation
        compiled = refine.affine_enclose_compiled
        refine.affine_enclose_compiled = affine.affine_enclose  # the numpy path
        try:
            numpy_seconds, numpy_cert = _cpu_certify(design, spec)
        finally:
            refine.affine_enclose_compiled = compiled
        compiled_seconds, compiled_cert = _cpu_certify(design, spec)
        rows.append({"case": f"{name} ({spec.mode} bounds)", "numpy_cpu_seconds": numpy_seconds,
                     "compiled_cpu_seconds": compiled_seconds, "speedup": numpy_seconds / compiled_seconds,
                     "verdict": compiled_cert.verdict, "same": _fingerprint(numpy_cert) == _fingerprint(compiled_cert)})
    return rows


def _cpu_certify(design, spec):
    """certify's CPU seconds and result, every bound and the SDP computed afresh."""
    from gainbench.design import model_bounds
    from gainbench.design.certificate import certify
    from gainbench.design.ultimate import forget_solved

    model_bounds.clear_caches()
    forget_solved()
    start = time.process_time()
    cert = certify(design, spec)
    return time.process_time() - start, cert


def _fingerprint(cert) -> tuple:
    """What a certificate says, without the seconds it took."""
    b = cert.bounds
    values = tuple((k, v) for k, v in vars(b).items() if k != "refinement")
    refined = tuple((k, r.bound, r.cells) for k, r in sorted(b.refinement.items()))
    ultimate = None if cert.ultimate is None else (cert.ultimate.feasible, repr(cert.ultimate.position_bound))
    return cert.verdict, repr(values), refined, repr(cert.constants), repr(cert.gains), ultimate


def kernel_markdown(rows: list[dict]) -> str:
    lines = ["| certify of | numpy affine, CPU s | compiled kernel, CPU s | speedup | verdict | same certificate |",
             "| --- | --- | --- | --- | --- | --- |"]
    for r in rows:
        if "numpy_cpu_seconds" not in r:
            lines.append(f"| {r['case']} | | {r['cpu_seconds']:.2f} | | | |")
            continue
        lines.append(f"| {r['case']} | {r['numpy_cpu_seconds']:.2f} | {r['compiled_cpu_seconds']:.2f} | "
                     f"{r['speedup']:.1f}x | {r['verdict']} | {'yes' if r['same'] else 'NO'} |")
    return "\n".join(lines)


CPU_CASES = (("paper arm", "paper_nonlinear.toml", 1.0, None), ("three-link arm", "three_link_linear.toml", 3.0, None),
             ("UR5", "ur5_linear.toml", 30.0, 1.0))
"""(label, example, cold target, warm target) of ``--cpu``: CPU seconds on a 2-core machine
(issue 19; the UR5's aim is 10 s cold); None: no target of its own."""
MORE_CPU_CASES = (("MJCF Panda", "panda_mjcf_slow.toml", None, None),
                  ("URDF Panda with armature", "panda_armature_slow.toml", None, None))
"""Cases ``--cpu`` times only when named by ``--example`` (about two minutes cold each)."""

_CHILD = r"""
import json, resource, sys, time
start = time.process_time()
kids = resource.getrusage(resource.RUSAGE_CHILDREN)
from gainbench.design.certificate import certify
from gainbench.design.files import load_design
imported = time.process_time()
design = load_design(sys.argv[1])
cert = certify(design, design.certificate_spec())
after = resource.getrusage(resource.RUSAGE_CHILDREN)
children = (after.ru_utime - kids.ru_utime) + (after.ru_stime - kids.ru_stime)
b = cert.bounds
fingerprint = {"verdict": repr(cert.verdict),
               "model bounds": repr(tuple((k, v) for k, v in vars(b).items() if k != "refinement")),
               "refined bounds": repr(tuple((k, r.bound, r.cells) for k, r in sorted(b.refinement.items()))),
               "constants": repr(cert.constants), "gains": repr(cert.gains),
               "SDP bound": repr(None if cert.ultimate is None else (cert.ultimate.feasible,
                                                                     cert.ultimate.position_bound))}
print(json.dumps({"cpu_seconds": time.process_time() - imported + children, "compiler_seconds": children,
                  "import_seconds": imported - start,
                  "verdict": cert.verdict, "fingerprint": fingerprint}))
"""
"""One certify in a fresh process: its CPU seconds (the compiler's included), verdict and what it says."""


def with_certificate_keys(text: str, keys: dict[str, str]) -> str:
    """A design file's text with ``[certificate]`` keys set (replaced where present, else added
    at the table's top); values are TOML literals."""
    lines = text.splitlines()
    start = next((i for i, line in enumerate(lines) if line.strip() == "[certificate]"), None)
    if start is None:
        return text + "\n[certificate]\n" + "".join(f"{k} = {v}\n" for k, v in keys.items())
    end = next((i for i in range(start + 1, len(lines)) if lines[i].lstrip().startswith("[")), len(lines))
    body = [line for line in lines[start + 1:end]
            if not any(re.match(rf"\s*{re.escape(k)}\s*=", line) for k in keys)]
    return "\n".join(lines[:start + 1] + [f"{k} = {v}" for k, v in keys.items()] + body + lines[end:]) + "\n"


def _child_certify(path: Path, cache: Path) -> dict:
    env = {**os.environ, "GAINBENCH_CACHE_DIR": str(cache)}
    env.pop("GAINBENCH_BOUNDS_STORE", None)  # the store is part of what warm means
    done = subprocess.run([sys.executable, "-c", _CHILD, str(path)], capture_output=True, text=True, env=env,
                          cwd=ROOT)
    if done.returncode != 0:
        raise RuntimeError(f"certify of {path.name} failed:\n{done.stderr[-3000:]}")
    return json.loads(done.stdout.strip().splitlines()[-1])


def cpu_rows(keys: dict[str, str] | None = None, cases=CPU_CASES) -> list[dict]:
    """One row per example: certify's CPU seconds cold (empty cache folder) and warm (the folder
    the cold run filled), each in a fresh process, with the targets, the verdict and whether
    the two certificates agree."""
    rows = []
    with tempfile.TemporaryDirectory(prefix="gainbench-cpu-") as tmp:
        for label, name, cold_target, warm_target in cases:
            path = ROOT / "examples" / name
            if keys:
                path = Path(tmp) / name
                path.write_text(with_certificate_keys((ROOT / "examples" / name).read_text(), keys))
            cache = Path(tmp) / f"cache-{Path(name).stem}"
            cold = _child_certify(path, cache)
            warm = _child_certify(path, cache)
            rows.append({"case": label, "example": name, "import_cpu_seconds": warm["import_seconds"],
                         "cold_cpu_seconds": cold["cpu_seconds"],
                         "cold_compiler_seconds": cold["compiler_seconds"], "warm_cpu_seconds": warm["cpu_seconds"],
                         "cold_target": cold_target, "warm_target": warm_target, "verdict": cold["verdict"],
                         "same": cold["fingerprint"] == warm["fingerprint"],
                         "differs": [k for k, v in cold["fingerprint"].items() if warm["fingerprint"][k] != v]})
    return rows


def cpu_markdown(rows: list[dict]) -> str:
    def met(value, target):
        return "" if target is None else f" ({'met' if value <= target else 'MISSED'}: {target:g} s)"
    lines = ["| certify of | cold, CPU s (compiler) | warm, CPU s | verdict | cold = warm | imports, CPU s |",
             "| --- | --- | --- | --- | --- | --- |"]
    for r in rows:
        lines.append(f"| {r['case']} ({r['example']}) | {r['cold_cpu_seconds']:.2f} "
                     f"({r['cold_compiler_seconds']:.2f}){met(r['cold_cpu_seconds'], r['cold_target'])} | "
                     f"{r['warm_cpu_seconds']:.2f}{met(r['warm_cpu_seconds'], r['warm_target'])} | {r['verdict']} | "
                     f"{'yes' if r['same'] else 'NO: ' + ', '.join(r['differs'])} | {r['import_cpu_seconds']:.2f} |")
    return "\n".join(lines)


def markdown(results: list[dict]) -> str:
    lines = ["| arm | certify, paper bounds | certify, tight bounds | verdict (tight) | loosest bound / best found "
             "| SDP ultimate bound (own mode) |",
             "| --- | --- | --- | --- | --- | --- |"]
    for r in results:
        worst = max(r["bounds"], key=lambda b: abs(b["ratio"] - 1))
        sdp = r["sdp"]
        lines.append(f"| {r['design']} ({r['joints']} joints) | {r['certify_seconds']['paper']:.2f} s | "
                     f"{r['certify_seconds']['tight']:.2f} s | {r['verdict']['tight']} | "
                     f"{worst['bound_name']}: {worst['ratio']:.3f} | {sdp['seconds']:.2f} s, "
                     f"{'feasible' if sdp['feasible'] else 'infeasible'} |")
    lines += ["", "| arm | bound | guaranteed | best found | ratio |", "| --- | --- | --- | --- | --- |"]
    for r in results:
        for b in r["bounds"]:
            lines.append(f"| {r['design']} | {b['bound_name']} | {b['guaranteed']:.4g} | {b['sampled']:.4g} | "
                         f"{b['ratio']:.3f} |")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    from gainbench.design.bounds_store import STORE_ENV

    os.environ[STORE_ENV] = "0"  # time the computation, not the bounds store
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    parser.add_argument("--markdown", action="store_true", help="print the README's tables")
    parser.add_argument("--kernels", action="store_true",
                        help="certify's CPU seconds with numpy's affine enclosures against the compiled kernel's")
    parser.add_argument("--cpu", action="store_true",
                        help="certify's CPU seconds, cold and warm, of the paper arm, the 3-link arm and the UR5")
    parser.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                        help="with --cpu: a [certificate] key for the examples (a TOML value), e.g. refine_cells=8000000")
    parser.add_argument("--example", action="append", default=[], metavar="FILE",
                        help="with --cpu: only these examples (e.g. ur5_linear.toml, or panda_mjcf_slow.toml, "
                             "panda_armature_slow.toml); the paper arm, the 3-link arm and the UR5 by default")
    args = parser.parse_args(argv)
    if args.cpu:
        keys = dict(item.split("=", 1) for item in args.set)
        cases = [c for c in CPU_CASES + MORE_CPU_CASES
                 if c[1] in args.example or (not args.example and c in CPU_CASES)]
        rows = cpu_rows({k.strip(): v.strip() for k, v in keys.items()}, cases)
        print(json.dumps(rows, indent=2) if args.json else cpu_markdown(rows))
        return 0
    if args.kernels:
        rows = kernel_rows()
        print(json.dumps(rows, indent=2) if args.json else kernel_markdown(rows))
        return 0
    from gainbench.design.files import load_design

    paper = load_design(ROOT / "examples" / "paper_linear.toml")
    three = load_design(ROOT / "examples" / "three_link_linear.toml")
    results = [measure(d) for d in (paper, three, four_link_design(three))]
    if args.json:
        print(json.dumps(results, indent=2))
    elif args.markdown:
        print(markdown(results))
    else:
        print(markdown(results))
        checks = [("paper arm under 0.5 s (tight)", results[0]["certify_seconds"]["tight"] < 0.5),
                  ("3-link under 5 s (tight)", results[1]["certify_seconds"]["tight"] < 5.0),
                  ("every bound within 10 %", all(abs(b["ratio"] - 1) <= 0.10 for r in results for b in r["bounds"]))]
        for label, ok in checks:
            print(f"{'MET   ' if ok else 'MISSED'} {label}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
