"""Affine enclosures, numpy interpreter against compiled kernel, on the certificate's functions.

For the paper's arm, the 3-link arm and the UR5 (example-robot-data): M(q) (the m1/m2
refinement's function), the Coriolis operator ||C(q, x) x||^2 / |x|^4 (k_C in few dimensions),
the Gram matrix W W^T of the Christoffel symbols (k_C of the UR5) and |g(q)|^2. Each is enclosed
over the same seeded batch of boxes by ``design.affine.affine_enclose`` and by
``design.affine_compiled.affine_enclose_compiled``; the script prints the CPU time of each
(``time.process_time``, best of ``--repeat``), their ratio, and whether the two enclosures are
bit for bit the same. The kernel's one-time build (or cache load) is timed separately.

Run from the repository root:  python benchmarks/affine_speed.py [--boxes 4096] [--repeat 3] [--json]
"""
from __future__ import annotations

import argparse
import json
import math
import time
from pathlib import Path

import casadi as ca
import numpy as np

ROOT = Path(__file__).resolve().parents[1]
ARMS = {"paper": "paper_nonlinear.toml", "three_link": "three_link_linear.toml", "ur5": "ur5_linear.toml"}


def certificate_functions(arm: str) -> dict[str, ca.Function]:
    """The SX functions the certificate encloses for ``arm`` (a key of ARMS), by name."""
    from gainbench.design.files import load_design
    from gainbench.design.refine import SymmetricMatrixFunction
    from gainbench.sim.dynamics import build_dynamics, christoffel

    robot = load_design(ROOT / "examples" / ARMS[arm]).robot
    n, dyn = robot.n, build_dynamics(robot)

    def coriolis_square(z):
        q, x = z[:n], z[n:]
        v = dyn.C(q, x, 1.0) @ x
        r = ca.dot(x, x)
        return ca.dot(v, v) / (r * r)

    def gram(q):
        c = christoffel(dyn.M(q, 0.0), q)
        W = ca.vertcat(*[ca.horzcat(*[c[i][j][k] for i in range(n) for j in range(n)]) for k in range(n)])
        return W @ W.T

    def gravity_square(q):
        g = dyn.g(q, 1.0)
        return ca.dot(g, g)

    return {"M": SymmetricMatrixFunction(lambda q: dyn.M(q, 1.0), n).value,
            "coriolis": SymmetricMatrixFunction(coriolis_square, 2 * n).value,
            "gram": SymmetricMatrixFunction(gram, n).value,
            "g": SymmetricMatrixFunction(gravity_square, n).value}


def random_boxes(fn: ca.Function, boxes: int, width: float, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """``boxes`` seeded boxes of the given width about centres in [-pi, pi]."""
    rng = np.random.default_rng(seed)
    centre = rng.uniform(-math.pi, math.pi, (boxes, fn.nnz_in(0)))
    return centre - 0.5 * width, centre + 0.5 * width


def identical(a, b) -> bool:
    """The two enclosures are the same numbers (NaN nowhere; -0.0 equals 0.0)."""
    return all(np.array_equal(getattr(a, k), getattr(b, k)) for k in ("centre", "coefficients", "radius"))


def cpu(call, repeat: int) -> tuple[float, object]:
    """The best CPU time of ``repeat`` calls, and the last result."""
    best, out = math.inf, None
    for _ in range(repeat):
        start = time.process_time()
        out = call()
        best = min(best, time.process_time() - start)
    return best, out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--boxes", type=int, default=4096, help="boxes per enclosure (refine's batch)")
    parser.add_argument("--width", type=float, default=0.2, help="box width in rad")
    parser.add_argument("--repeat", type=int, default=3)
    parser.add_argument("--arms", default=",".join(ARMS), help="comma-separated, of " + ", ".join(ARMS))
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args()

    from gainbench.design.affine import affine_enclose
    from gainbench.design.affine_compiled import affine_enclose_compiled, program

    x = ca.SX.sym("x")
    start = time.process_time()
    affine_enclose_compiled(ca.Function("warm", [x], [ca.sin(x)]), np.zeros((1, 1)), np.ones((1, 1)))
    kernel_seconds = time.process_time() - start
    rows = []
    for arm in args.arms.split(","):
        try:
            functions = certificate_functions(arm)
        except Exception as exc:  # noqa: BLE001 - the UR5 needs the optional example-robot-data
            print(f"{arm}: skipped ({exc})")
            continue
        for name, fn in functions.items():
            lo, hi = random_boxes(fn, args.boxes, args.width, seed=0)
            compiled = program(fn) is not None
            t_numpy, a = cpu(lambda: affine_enclose(fn, lo, hi), args.repeat)
            t_c, b = cpu(lambda: affine_enclose_compiled(fn, lo, hi), args.repeat)
            rows.append({"arm": arm, "function": name, "inputs": fn.nnz_in(0), "outputs": fn.nnz_out(0),
                         "instructions": fn.n_instructions(), "compiled": compiled, "numpy_s": t_numpy,
                         "compiled_s": t_c, "ratio": t_numpy / t_c if t_c > 0 else math.inf,
                         "identical": identical(a, b)})
    if args.json:
        print(json.dumps({"kernel_build_or_load_s": kernel_seconds, "boxes": args.boxes, "rows": rows}, indent=1))
        return
    print(f"kernel build or cache load: {kernel_seconds:.3f} s CPU (this process; gcc runs in a child)")
    print(f"{args.boxes} boxes of width {args.width} rad, CPU s (best of {args.repeat})")
    print(f"{'arm':<11}{'function':<10}{'in':>4}{'out':>5}{'instr':>7}{'numpy s':>10}{'C s':>9}{'ratio':>8}  identical")
    for r in rows:
        print(f"{r['arm']:<11}{r['function']:<10}{r['inputs']:>4}{r['outputs']:>5}{r['instructions']:>7}"
              f"{r['numpy_s']:>10.3f}{r['compiled_s']:>9.4f}{r['ratio']:>8.1f}  {r['identical']}"
              + ("" if r["compiled"] else "  (no affine rule for an op: numpy)"))


if __name__ == "__main__":
    main()
