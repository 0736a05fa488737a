"""The validated transient's CPU time and what it proves (issue 23: under 30 s of CPU for the
paper's nonlinear design).

For each design file (default: the paper's nonlinear example): in a fresh process, the SDP
certificate without the transient (``[certificate] transient_steps = 0``) gives the invariant
stage; then ``design.transient.validated_transient`` runs with the file's own budget, timed by
``time.process_time`` plus its children's (a compiler's, if it ran). Twice, each in a fresh
process: first with an empty cache folder, then with the folder the first run filled. The
transient has no kernel of its own: it evaluates its expressions with the affine kernel of
``design.affine_compiled``, which the certificate before it has already built (that compile is
in ``benchmarks/certify_speed.py --cpu``'s cold column), so both runs should cost the same.
Printed beside the CPU: whether it is proved, the entry time (the last payload piece's, and the
first's), the widths of the enclosure at entry, the steps and piece-steps, and whether the two
runs agree to the bit (the work is counted in piece-steps, never seconds).

Run from the repository root:  python benchmarks/transient_cpu.py [--markdown] [--json] [--design FILE ...]
"""
from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
TARGET_CPU_SECONDS = 30.0
"""Issue 23's target for the paper's nonlinear design, CPU seconds on a 2-core machine."""

_CHILD = r"""
import json, resource, sys, time
from dataclasses import replace
from gainbench.design.certificate import certify
from gainbench.design.files import load_design
from gainbench.design.budgets import TRANSIENT_PIECE_STEPS
from gainbench.design.transient import validated_transient
design = load_design(sys.argv[1])
spec = design.certificate_spec()
cert = certify(design, replace(spec, transient_steps=0))
stage = cert.ultimate.invariant if cert.ultimate is not None else None
kids = resource.getrusage(resource.RUSAGE_CHILDREN)
start = time.process_time()
tr = validated_transient(design, stage, budget=spec.transient_steps or TRANSIENT_PIECE_STEPS, spec=spec)
after = resource.getrusage(resource.RUSAGE_CHILDREN)
children = (after.ru_utime - kids.ru_utime) + (after.ru_stime - kids.ru_stime)
print(json.dumps({"cpu_seconds": time.process_time() - start + children, "compiler_seconds": children,
                  "verdict_without": cert.verdict, **tr.to_dict()}))
"""


def _child(path: Path, cache: Path) -> dict:
    env = {**os.environ, "GAINBENCH_CACHE_DIR": str(cache)}
    env.pop("GAINBENCH_BOUNDS_STORE", None)
    done = subprocess.run([sys.executable, "-c", _CHILD, str(path)], capture_output=True, text=True, env=env, cwd=ROOT)
    if done.returncode != 0:
        raise RuntimeError(f"the transient of {path} failed:\n{done.stderr[-3000:]}")
    return json.loads(done.stdout.strip().splitlines()[-1])


def rows(designs: list[Path]) -> list[dict]:
    """One row per design: the transient twice, each in a fresh process (a fresh cache folder,
    then the one it filled)."""
    out = []
    with tempfile.TemporaryDirectory(prefix="gainbench-transient-") as tmp:
        for k, path in enumerate(designs):
            cache = Path(tmp) / f"cache-{k}"
            first, again = _child(path, cache), _child(path, cache)
            same = {key: value for key, value in first.items() if "seconds" not in key} == \
                   {key: value for key, value in again.items() if "seconds" not in key}
            out.append({"design": str(path.relative_to(ROOT) if path.is_relative_to(ROOT) else path),
                        "first": first, "again": again, "same": same})
    return out


def markdown(results: list[dict]) -> str:
    lines = ["| design | proved | entry time, s (first) | widths at entry: q~ rad, q~' rad/s | steps | piece-steps "
             "(order 1) | CPU s, fresh cache (compiler) | CPU s, again | same numbers |",
             "| --- | --- | --- | --- | --- | --- | --- | --- | --- |"]
    for r in results:
        c, w = r["first"], r["again"]
        entry = f"{c['entry_time']:.3f} ({c['first_entry']:.3f})" if c["proved"] else "-"
        widths = ", ".join(f"{x:.3g}" for x in c["widths"]) if c["widths"] else "-"
        worst = max(c["cpu_seconds"], w["cpu_seconds"])
        met = f" ({'met' if worst <= TARGET_CPU_SECONDS else 'MISSED'}: {TARGET_CPU_SECONDS:g} s)"
        lines.append(f"| {r['design']} | {'yes' if c['proved'] else 'no: ' + c['reason']} | {entry} | {widths} | "
                     f"{c['steps']} | {c['work']} ({c['order1_steps']}) | {c['cpu_seconds']:.2f} "
                     f"({c['compiler_seconds']:.2f}) | {w['cpu_seconds']:.2f}{met} | {'yes' if r['same'] else 'NO'} |")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--design", action="append", type=Path, help="a design file (repeatable)")
    parser.add_argument("--markdown", action="store_true", help="a markdown table (the default)")
    parser.add_argument("--json", action="store_true", help="every figure as JSON instead")
    args = parser.parse_args(argv)
    designs = [p.resolve() for p in (args.design or [ROOT / "examples" / "paper_nonlinear.toml"])]
    results = rows(designs)
    if args.json:
        print(json.dumps(results, indent=2))
    else:
        print(markdown(results))
    return 0


if __name__ == "__main__":
    sys.exit(main())
