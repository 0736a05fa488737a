"""Speed and accuracy of the compiled closed-loop simulator, measured side by side in one run.

The workbench's optimisers call the simulator tens of thousands of times, so its cost per run
decides what a campaign can afford. This script runs the 10 s paper scenario
(examples/paper_nonlinear.toml: two-link arm, trajectory (58), nonlinear PD+ of Section V) on
the same machine, in the same process, interleaved:

- the baseline: the closed-form numpy model a user would write for this arm
  (benchmarks/plain_numpy/paper_loop.py) under scipy's ``solve_ivp`` (RK45, rtol 1e-8,
  atol 1e-10); every ratio is against it;
- the generic numpy reference of the library (``sim.reference``: any planar chain, body
  Jacobians and dM/dq rebuilt at every call) under the same solver, for comparison;
- the compiled simulator (fixed-step RK4, dt = 1 ms, all metrics): one run, and a batch of 64
  (theta, payload) runs through CasADi's thread map, per simulation;
- the compiled simulator asked for what an ISE campaign needs (``metrics=("ise", "peak")``),
  against a hand-written C loop of the same model, controller and integrator that integrates
  the same (benchmarks/plain_c/paper_loop.c, ``paper_loop_ise``), and the all-metrics run
  against the C loop that integrates ISE, IAE and ITAE (``paper_loop_full``). The compiled
  loop reads the reference from a table computed once per Simulator, where these C loops
  evaluate it at every stage; ``paper_loop_ise_table`` is the C loop with the same table, the
  yardstick for the generated code itself;
- the compiled simulator at the first step (1, 1/2, 1/4 ms) that is more accurate than the
  baseline.

Every time is the median over the rounds of the mean of ``--runs`` calls; the compiled/plain C
ratio is the median of the per-round ratios. The model is checked first: the plain numpy model
against ``sim.reference`` and the compiled simulator (same ISE to 1e-8), the C loops against
the compiled ones (ISE to 1e-9). It also times the cold start (code generation + gcc on an
empty cache) and the warm start, and prints PASS/FAIL for each floor (FLOORS: one run >= 150x
and a batch >= 300x the baseline, ISE-only compiled <= 1.15x the plain C loop, the model checks,
better accuracy than the baseline at the finer step, a cached start that does not compile);
misses never change the exit status.

Run from the repository root:  python benchmarks/sim_speed.py [--json] [--repeats N] [--runs N]
"""
from __future__ import annotations

import argparse
import ctypes
import json
import os
import platform
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from dataclasses import replace
from pathlib import Path
from typing import Callable

ROOT = Path(__file__).resolve().parent.parent
for path in (ROOT, ROOT / "benchmarks"):
    if str(path) not in sys.path:
        sys.path.insert(0, str(path))

import casadi as ca  # noqa: E402
import numpy as np  # noqa: E402
import scipy  # noqa: E402

from plain_numpy import paper_loop as plain_numpy  # noqa: E402

DESIGN = ROOT / "examples" / "paper_nonlinear.toml"
PLAIN_C = ROOT / "benchmarks" / "plain_c" / "paper_loop.c"
PLAIN_C_FLAGS = ("-O3", "-fPIC", "-shared", "-fno-math-errno")
BATCH = 64
ISE_METRICS = ("ise", "peak")  # what an ISE campaign under torque limits needs
RK45 = {"method": "RK45", "rtol": 1e-8, "atol": 1e-10}
TRUTH = {"method": "DOP853", "rtol": 1e-10, "atol": 1e-12}

FLOORS = {  # name: (metric, comparison, bound)
    "single_ratio >= 150 (vs plain numpy)": ("single_ratio", ">=", 150.0),
    "batch_ratio >= 300 (vs plain numpy)": ("batch_ratio", ">=", 300.0),
    "ISE-only compiled / plain C <= 1.15": ("vs_plain_c", "<=", 1.15),
    "plain numpy ISE = sim.reference ISE to 1e-8": ("plain_vs_reference_ise", "<=", 1e-8),
    "plain numpy ISE = compiled ISE to 1e-8": ("plain_vs_compiled_ise", "<=", 1e-8),
    "plain C ISE = compiled ISE to 1e-9": ("plain_c_ise_rel_diff", "<=", 1e-9),
    "tabulated plain C ISE = compiled ISE to 1e-9": ("plain_c_table_ise_rel_diff", "<=", 1e-9),
}

Call = Callable[[], object]


def log(message: str, quiet: bool) -> None:
    """Progress to stderr (stdout is kept for the table or the JSON object)."""
    if not quiet:
        print(message, file=sys.stderr, flush=True)


def check_trajectory(design, times: tuple[float, ...] = (0.0, 0.37, 1.0, 2.5, 6.1, 10.0)) -> float:
    """Max |plain numpy - design trajectory| over q, v, a at a few times; asserts rounding level."""
    q_ref, v_ref, a_ref = design.trajectory.evaluate(np.array(times))
    worst = 0.0
    for i, t in enumerate(times):
        for mine, ref in zip(plain_numpy.reference(t), (q_ref[i], v_ref[i], a_ref[i])):
            worst = max(worst, float(np.max(np.abs(mine - ref))))
    assert worst < 1e-12, f"numpy trajectory (58) disagrees with the design's by {worst:.3e}"
    return worst


def plain_solve(design, settings: dict) -> tuple[np.ndarray, int]:
    """(final y, rhs evaluations) of the plain numpy model on the design's scenario."""
    sc = design.scenario
    y, sol = plain_numpy.simulate(design.theta, sc.payload, sc.payload_nominal, sc.steps * sc.dt, **settings)
    if not sol.success:
        raise RuntimeError(f"solve_ivp {settings['method']} failed: {sol.message}")
    return np.asarray(y, float), int(sol.nfev)


def reference_solve(design, settings: dict) -> tuple[np.ndarray, int]:
    """(final y, rhs evaluations) of the generic sim.reference model on the design's scenario."""
    from gainbench.sim.reference import simulate

    sc, theta, family = design.scenario, design.theta, design.family

    def feedback(e: np.ndarray, ed: np.ndarray) -> np.ndarray:
        return family.feedback_numpy(e, ed, theta)

    y, sol = simulate(design.robot, plain_numpy.reference, feedback, sc, sc.payload, sc.payload_nominal, **settings)
    if not sol.success:
        raise RuntimeError(f"solve_ivp {settings['method']} failed: {sol.message}")
    return np.asarray(y, float), int(sol.nfev)


def timed(fn: Call, runs: int) -> tuple[float, float]:
    """(wall seconds, CPU seconds of this thread) per call over ``runs`` back-to-back calls."""
    wall, cpu = time.perf_counter(), time.thread_time()
    for _ in range(runs):
        fn()
    return (time.perf_counter() - wall) / runs, (time.thread_time() - cpu) / runs


def interleaved(fns: dict[str, tuple[Call, int]], rounds: int,
                limits: dict[str, int] | None = None) -> tuple[dict[str, list[float]], dict[str, list[float]]]:
    """Per round, the (wall, thread CPU) seconds per call of each ``name: (fn, calls per round)``.
    The rounds alternate all functions, so a change of machine load hits them alike; ``limits``
    caps the rounds a slow function takes part in."""
    limits = limits or {}
    wall: dict[str, list[float]] = {name: [] for name in fns}
    cpu: dict[str, list[float]] = {name: [] for name in fns}
    for r in range(rounds):
        for name, (fn, runs) in fns.items():
            if r < limits.get(name, rounds):
                w, c = timed(fn, runs)
                wall[name].append(w)
                cpu[name].append(c)
    return wall, cpu


def median_ratio(a: list[float], b: list[float]) -> float:
    """Median over the rounds of a_i / b_i (pairs measured next to each other)."""
    return statistics.median(x / y for x, y in zip(a, b))


def build_plain_c(folder: Path) -> tuple[dict[str, Callable[..., np.ndarray]], float]:
    """Compile paper_loop.c into ``folder``; ({"ise", "full", "ise_table": call}, gcc seconds),
    where call(theta, ml, mn, dt, steps) -> x(4), integrals (2 or 6), peak(2); the table call
    takes the reference table (reference_table) as a last argument."""
    cc = shutil.which("gcc")
    if cc is None:
        raise RuntimeError("gcc not found: cannot build the plain C yardstick")
    library = folder / "paper_loop.so"
    start = time.perf_counter()
    subprocess.run([cc, *PLAIN_C_FLAGS, str(PLAIN_C), "-o", str(library), "-lm"], check=True,
                   capture_output=True, text=True)
    seconds = time.perf_counter() - start
    lib = ctypes.CDLL(str(library))
    dbl_p = ctypes.POINTER(ctypes.c_double)

    def entry(name: str, size: int, table: bool = False):
        fn = getattr(lib, name)
        fn.argtypes = [dbl_p, ctypes.c_double, ctypes.c_double, ctypes.c_double, ctypes.c_int] + [dbl_p] * (1 + table)
        fn.restype = None
        out = np.zeros(size)
        out_p = out.ctypes.data_as(dbl_p)

        def call(theta: np.ndarray, ml: float, mn: float, dt: float, steps: int, *tables: np.ndarray) -> np.ndarray:
            th = np.ascontiguousarray(theta, dtype=float)
            fn(th.ctypes.data_as(dbl_p), ml, mn, dt, steps, *[t.ctypes.data_as(dbl_p) for t in tables], out_p)
            return out
        return call

    return {"ise": entry("paper_loop_ise", 8), "full": entry("paper_loop_full", 12),
            "ise_table": entry("paper_loop_ise_table", 8, table=True)}, seconds


def reference_table(dt: float, steps: int) -> np.ndarray:
    """Trajectory (58) at t = i dt / 2, i = 0 .. 2 steps: the table paper_loop_ise_table reads."""
    return np.ascontiguousarray([np.concatenate(plain_numpy.reference(i * dt / 2)) for i in range(2 * steps + 1)])


def cold_and_warm_start(design, cache: Path) -> dict:
    """Constructor times of Simulator on an empty cache, again in-process, and in a fresh process."""
    from gainbench.sim.compile import cache_dir
    from gainbench.sim.simulator import Simulator

    previous = os.environ.get("GAINBENCH_CACHE_DIR")
    os.environ["GAINBENCH_CACHE_DIR"] = str(cache)  # read by Simulator at construction
    try:
        return _starts(design, cache, cache_dir, Simulator)
    finally:
        if previous is None:
            os.environ.pop("GAINBENCH_CACHE_DIR", None)
        else:
            os.environ["GAINBENCH_CACHE_DIR"] = previous


def _starts(design, cache: Path, cache_dir: Callable[[], Path], Simulator: type) -> dict:
    assert cache_dir() == cache and not any(cache.iterdir()), "cache is not the fresh, empty directory"
    start = time.perf_counter()
    sim = Simulator(design.closed_loop())
    cold = time.perf_counter() - start
    if not sim.compiled:
        raise RuntimeError("Simulator on an empty cache reports compiled=False")
    start = time.perf_counter()
    again = Simulator(design.closed_loop())
    warm = time.perf_counter() - start
    code = (
        "import json, sys, time\n"
        "from gainbench.design.files import load_design\n"
        "from gainbench.sim.simulator import Simulator\n"
        "d = load_design(sys.argv[1])\n"
        "t = time.perf_counter()\n"
        "s = Simulator(d.closed_loop())\n"
        "t = time.perf_counter() - t\n"
        "print(json.dumps({'start_seconds': s.start_seconds, 'compiled': s.compiled, 'constructor_s': t}))\n"
    )
    env = dict(os.environ, GAINBENCH_CACHE_DIR=str(cache))
    proc = subprocess.run([sys.executable, "-c", code, str(DESIGN)], env=env, cwd=str(ROOT),
                          capture_output=True, text=True, check=True)
    child = json.loads(proc.stdout.strip().splitlines()[-1])
    return {
        "simulator": sim,
        "compile_s": cold,
        "start_seconds_cold": sim.start_seconds,
        "gcc_s": sim.compile_seconds,
        "codegen_s": cold - sim.compile_seconds,
        "cached_start_s": float(child["start_seconds"]),
        "cached_constructor_s_subprocess": float(child["constructor_s"]),
        "cached_compiled_subprocess": bool(child["compiled"]),
        "cached_start_s_inprocess": again.start_seconds,
        "cached_constructor_s_inprocess": warm,
        "cached_compiled_inprocess": bool(again.compiled),
        "cache_files": sorted(p.name for p in cache.iterdir()),
    }


def machine_info() -> dict:
    cpu = platform.processor() or ""
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    gcc = shutil.which("gcc")
    gcc_version = subprocess.run([gcc, "--version"], capture_output=True, text=True).stdout.splitlines()[0] if gcc else None
    return {
        "nproc": os.cpu_count(),
        "affinity": len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else None,
        "cpu": cpu,
        "platform": platform.platform(),
        "python": platform.python_version(),
        "casadi": ca.__version__,
        "numpy": np.__version__,
        "scipy": scipy.__version__,
        "gcc": gcc_version,
    }


def check(value: float, op: str, bound: float) -> bool:
    return value >= bound if op == ">=" else value <= bound


def rel(a: float, b: float) -> float:
    return abs(a - b) / abs(b)


def model_checks(design, sim, ise_sim, plain_c: dict, table: np.ndarray, quiet: bool) -> dict:
    """The plain numpy model against sim.reference and the compiled simulator; the C loops
    against the compiled ones; the accuracy of each against a DOP853 solution."""
    sc, theta = design.scenario, design.theta
    log("checks: plain numpy and sim.reference (RK45), DOP853 truth, C loops ...", quiet)
    y_plain, nfev_plain = plain_solve(design, RK45)
    y_ref, nfev_ref = reference_solve(design, RK45)
    y_truth, _ = plain_solve(design, TRUTH)
    full, ise = sim.run(theta), ise_sim.run(theta)
    c_ise = plain_c["ise"](theta, sc.payload, sc.payload_nominal, sc.dt, sc.steps).copy()
    c_full = plain_c["full"](theta, sc.payload, sc.payload_nominal, sc.dt, sc.steps).copy()
    c_table = plain_c["ise_table"](theta, sc.payload, sc.payload_nominal, sc.dt, sc.steps, table).copy()
    x_sim = np.array(full.final_state)
    ise_truth = float(y_truth[4:6].sum())
    return {
        "plain_vs_reference_ise": rel(float(y_plain[4:6].sum()), float(y_ref[4:6].sum())),
        "plain_vs_reference_state": float(np.max(np.abs(y_plain[:4] - y_ref[:4]))),
        "plain_vs_compiled_ise": rel(float(y_plain[4:6].sum()), full.ise),
        "baseline_nfev": nfev_plain,
        "reference_nfev": nfev_ref,
        "ise_only_vs_full_ise": rel(ise.ise, full.ise),
        "plain_c_ise_rel_diff": rel(float(c_ise[4:6].sum()), ise.ise),
        "plain_c_state_diff": float(np.max(np.abs(c_ise[:4] - np.array(ise.final_state)))),
        "plain_c_table_ise_rel_diff": rel(float(c_table[4:6].sum()), ise.ise),
        "plain_c_full_state_diff": float(np.max(np.abs(c_full[:4] - x_sim))),
        "plain_c_peak_diff": float(np.max(np.abs(c_ise[6:8] - np.array(ise.peak_torque)))),
        "baseline_error": float(np.max(np.abs(y_plain[:4] - y_truth[:4]))),
        "compiled_error": float(np.max(np.abs(x_sim - y_truth[:4]))),
        "baseline_ise_rel_error": rel(float(y_plain[4:6].sum()), ise_truth),
        "compiled_ise_rel_error": rel(full.ise, ise_truth),
        "reference_ise": ise_truth,
        "reference_final_state": [float(v) for v in y_truth[:4]],
        "compiled_final_state": [float(v) for v in x_sim],
        "y_truth": y_truth,
    }


def measure(repeats: int, runs: int, baseline_repeats: int, quiet: bool) -> dict:
    from gainbench.design.files import load_design
    from gainbench.sim.simulator import Simulator

    design = load_design(DESIGN)
    sc, theta = design.scenario, design.theta
    traj_err = check_trajectory(design)
    log(f"numpy trajectory (58) matches the design's to {traj_err:.1e}", quiet)

    with tempfile.TemporaryDirectory(prefix="gainbench-bench-") as tmp:
        tmp_path = Path(tmp)
        cache = tmp_path / "cache"
        cache.mkdir(mode=0o700)
        log("cold start: code generation + gcc on an empty cache ...", quiet)
        starts = cold_and_warm_start(design, cache)
        sim = starts.pop("simulator")
        ise_sim = Simulator(design.closed_loop(), metrics=ISE_METRICS)
        plain_c, plain_c_gcc_s = build_plain_c(tmp_path)
        table = reference_table(sc.dt, sc.steps)
        checks = model_checks(design, sim, ise_sim, plain_c, table, quiet)
        y_truth = checks.pop("y_truth")

        thetas = np.repeat(theta[None, :], BATCH, axis=0)
        payloads = np.linspace(0.0, 1.0, BATCH)
        batch_results = sim.run_batch(thetas, payloads)  # warm-up: builds the thread map
        check_payload = sim.run(theta, payload=float(payloads[17]))
        batch_vs_single = float(np.max(np.abs(np.array(batch_results[17].final_state) - np.array(check_payload.final_state))))
        threads = min(sim.threads, BATCH)
        log(f"timing, {repeats} interleaved rounds of: the plain numpy baseline once "
            f"(the generic reference in the first {baseline_repeats}), {runs} runs of each compiled and C loop, "
            f"one run_batch({BATCH}) on {threads} thread(s) ...", quiet)
        args = (theta, sc.payload, sc.payload_nominal, sc.dt, sc.steps)
        times, cpu = interleaved({
            "baseline": (lambda: plain_solve(design, RK45), 1),
            "reference": (lambda: reference_solve(design, RK45), 1),
            "single": (lambda: sim.run(theta), runs),
            "batch": (lambda: sim.run_batch(thetas, payloads), 1),
            "ise_single": (lambda: ise_sim.run(theta), runs),
            "plain_c": (lambda: plain_c["ise"](*args), runs),
            "plain_c_full": (lambda: plain_c["full"](*args), runs),
            "plain_c_table": (lambda: plain_c["ise_table"](*args, table), runs),
        }, repeats, limits={"reference": baseline_repeats})
        accurate = accurate_configuration(design, y_truth, checks["baseline_error"], thetas, payloads, times["baseline"],
                                          repeats, runs, quiet)

    ms = {name: statistics.median(values) * 1e3 for name, values in times.items()}
    out = {
        "baseline_ms": ms["baseline"],
        "reference_ms": ms["reference"],
        "single_ms": ms["single"],
        "batch_ms_per_sim": ms["batch"] / BATCH,
        "ise_single_ms": ms["ise_single"],
        "plain_c_ms": ms["plain_c"],
        "plain_c_full_ms": ms["plain_c_full"],
        "plain_c_table_ms": ms["plain_c_table"],
        "reference_ratio": ms["baseline"] / ms["reference"],
        "single_ratio": ms["baseline"] / ms["single"],
        "batch_ratio": ms["baseline"] / (ms["batch"] / BATCH),
        "ise_single_ratio": ms["baseline"] / ms["ise_single"],
        "plain_c_ratio": ms["baseline"] / ms["plain_c"],
        "plain_c_full_ratio": ms["baseline"] / ms["plain_c_full"],
        "plain_c_table_ratio": ms["baseline"] / ms["plain_c_table"],
        "vs_plain_c_table": median_ratio(times["ise_single"], times["plain_c_table"]),
        "vs_plain_c": median_ratio(times["ise_single"], times["plain_c"]),
        "vs_plain_c_full": median_ratio(times["single"], times["plain_c_full"]),
        "vs_plain_c_rounds": [a / b for a, b in zip(times["ise_single"], times["plain_c"])],
        "vs_plain_c_cpu": median_ratio(cpu["ise_single"], cpu["plain_c"]),
        "vs_plain_c_full_cpu": median_ratio(cpu["single"], cpu["plain_c_full"]),
        **starts,
        **checks,
        "plain_c_gcc_s": plain_c_gcc_s,
        "batch_vs_single_diff": batch_vs_single,
        "trajectory_check_error": traj_err,
        "threads": threads,
        "batch_size": BATCH,
        "timing": {"rows": f"median over {repeats} interleaved rounds of the mean of {runs} runs "
                           f"(baseline: 1 run a round, generic reference: 1 run in {baseline_repeats} rounds)",
                   "compiled/plain C": "median over the rounds of the per-round ratio (wall; and thread CPU time)"},
        "scenario": {"horizon_s": sc.steps * sc.dt, "dt": sc.dt, "steps": sc.steps,
                     "payload": sc.payload, "payload_nominal": sc.payload_nominal},
        "machine": machine_info(),
        **accurate,
    }
    out["floors"] = floors(out)
    return out


def floors(out: dict) -> dict[str, bool]:
    """Every floor the project promises, and whether it held in this run."""
    result = {name: check(out[key], op, bound) for name, (key, op, bound) in FLOORS.items()}
    dt_ms = out["accurate_dt"] * 1e3
    result[f"at dt = {dt_ms:g} ms: compiled_error < baseline_error"] = out["accurate_error"] < out["baseline_error"]
    result["cached start does not compile"] = not (out["cached_compiled_subprocess"] or out["cached_compiled_inprocess"])
    return result


def accurate_configuration(design, y_truth, baseline_error: float, thetas, payloads, baseline_times: list[float],
                           repeats: int, runs: int, quiet: bool) -> dict:
    """The speed-up at better accuracy than the baseline.

    Fixed-step RK4 at 1 ms is about 5x less accurate on the final velocity than RK45 at
    rtol 1e-8 (the start of the paper's run is violent: k_p11(0) = 971 N m/rad). Halving the
    step divides RK4's error by about 16, so the first step in 1, 1/2, 1/4 ms that beats the
    baseline's error is timed too, single and batched: that is the fair speed-up.
    """
    from gainbench.sim.simulator import Simulator

    for dt in (1e-3, 5e-4, 2.5e-4, 1.25e-4):
        sim = Simulator(design.closed_loop(replace(design.scenario, dt=dt)))
        result = sim.run(design.theta)
        error = float(np.max(np.abs(np.array(result.final_state) - y_truth[:4])))
        log(f"dt = {dt * 1e3:g} ms: final-state error {error:.2e} (baseline {baseline_error:.2e})", quiet)
        if error < baseline_error:
            break
    sim.run_batch(thetas, payloads)
    times, _ = interleaved({"single": (lambda: sim.run(design.theta), runs),
                         "batch": (lambda: sim.run_batch(thetas, payloads), 1)}, repeats)
    single_ms = statistics.median(times["single"]) * 1e3
    batch_ms = statistics.median(times["batch"]) / len(payloads) * 1e3
    baseline_ms = statistics.median(baseline_times) * 1e3
    ise_truth = float(y_truth[4:6].sum())
    return {
        "accurate_dt": dt,
        "accurate_error": error,
        "accurate_ise_rel_error": rel(result.ise, ise_truth),
        "accurate_single_ms": single_ms,
        "accurate_batch_ms_per_sim": batch_ms,
        "accurate_single_ratio": baseline_ms / single_ms,
        "accurate_batch_ratio": baseline_ms / batch_ms,
    }


def markdown(out: dict) -> str:
    """The README's speed table, its accuracy and start-up lines and the floors, from one run."""
    dt_ms = out["accurate_dt"] * 1e3
    rows = [
        ("baseline: the plain closed-form numpy model (`benchmarks/plain_numpy/`), `solve_ivp` RK45 rtol 1e-8",
         out["baseline_ms"], "1"),
        ("the generic numpy reference (`sim.reference`), same solver", out["reference_ms"], f"{out['reference_ratio']:.3f}x"),
        ("compiled simulator, one run, dt 1 ms, all metrics", out["single_ms"], f"{out['single_ratio']:.0f}x"),
        (f"compiled simulator, batch of {out['batch_size']} (theta, payload) pairs on {out['threads']} threads, per run",
         out["batch_ms_per_sim"], f"{out['batch_ratio']:.0f}x"),
        ("compiled simulator, one run, `metrics=(\"ise\", \"peak\")` (what an ISE campaign compiles)",
         out["ise_single_ms"], f"{out['ise_single_ratio']:.0f}x"),
        ("hand-written C RK4 loop of the same model and controller, x + ISE + peaks only (`benchmarks/plain_c/`, -O3)",
         out["plain_c_ms"], f"{out['plain_c_ratio']:.0f}x"),
        ("the same C loop reading the reference from a precomputed table, as the compiled loop does",
         out["plain_c_table_ms"], f"{out['plain_c_table_ratio']:.0f}x"),
        (f"compiled simulator at dt {dt_ms:g} ms (more accurate than the baseline), one run", out["accurate_single_ms"],
         f"{out['accurate_single_ratio']:.0f}x"),
        (f"the same, batch of {out['batch_size']}, per run", out["accurate_batch_ms_per_sim"], f"{out['accurate_batch_ratio']:.0f}x"),
    ]
    lines = ["| what | time per simulation | speed-up over the plain baseline |", "| --- | --- | --- |"]
    lines += [f"| {a} | {b:.4g} ms | {c} |" for a, b, c in rows]
    lines += ["",
              f"The ISE-only compiled run takes {out['vs_plain_c']:.2f} times the hand-written C loop's time "
              f"({out['timing']['rows']}); {out['vs_plain_c_table']:.2f} times the C loop that also tabulates its "
              f"reference; the all-metrics one {out['vs_plain_c_full']:.2f} times the C loop that integrates every "
              f"metric. Final-state error against `solve_ivp` DOP853 (rtol 1e-10): baseline "
              f"{out['baseline_error']:.1e}, compiled at 1 ms {out['compiled_error']:.1e} (RK4's own error), at "
              f"{dt_ms:g} ms {out['accurate_error']:.1e}. Start-up: {out['compile_s']:.2f} s on an empty cache "
              f"({out['gcc_s']:.2f} s of it gcc), {out['cached_start_s']:.2f} s in a fresh process that finds the "
              "library in the cache.", "",
              "Floors: " + "; ".join(f"{name} {'met' if ok else 'MISSED'}" for name, ok in out["floors"].items()) + "."]
    return "\n".join(lines)


def floor_lines(out: dict) -> list[str]:
    return [f"{'PASS' if ok else 'FAIL'}  {name}" for name, ok in out["floors"].items()]


def table(out: dict) -> str:
    m, dt_ms = out["machine"], out["accurate_dt"] * 1e3
    rows = [
        ("baseline: plain numpy model, solve_ivp RK45 1e-8/1e-10", out["baseline_ms"], "1", f"nfev {out['baseline_nfev']}"),
        ("generic numpy reference (sim.reference), same solver", out["reference_ms"], f"{out['reference_ratio']:.3f}x",
         f"nfev {out['reference_nfev']}"),
        ("compiled simulator, one run, all metrics", out["single_ms"], f"{out['single_ratio']:.1f}x", ""),
        (f"compiled simulator, run_batch({out['batch_size']}), per sim", out["batch_ms_per_sim"], f"{out['batch_ratio']:.1f}x",
         f"{out['threads']} threads"),
        ("compiled simulator, one run, metrics=('ise', 'peak')", out["ise_single_ms"], f"{out['ise_single_ratio']:.1f}x",
         f"compiled / plain C = {out['vs_plain_c']:.3f}"),
        ("plain C loop, x + ISE + peak (paper_loop_ise)", out["plain_c_ms"], f"{out['plain_c_ratio']:.1f}x", ""),
        ("plain C loop, x + ISE/IAE/ITAE + peak (paper_loop_full)", out["plain_c_full_ms"], f"{out['plain_c_full_ratio']:.1f}x",
         f"all-metrics compiled / this = {out['vs_plain_c_full']:.3f}"),
        ("plain C loop, x + ISE + peak, reference tabulated (paper_loop_ise_table)", out["plain_c_table_ms"],
         f"{out['plain_c_table_ratio']:.1f}x", f"ISE-only compiled / this = {out['vs_plain_c_table']:.3f}"),
        (f"compiled simulator at dt {dt_ms:g} ms, one run", out["accurate_single_ms"], f"{out['accurate_single_ratio']:.1f}x", ""),
        (f"compiled simulator at dt {dt_ms:g} ms, run_batch({out['batch_size']}), per sim", out["accurate_batch_ms_per_sim"],
         f"{out['accurate_batch_ratio']:.1f}x", ""),
    ]
    width = max(len(r[0]) for r in rows)
    lines = [f"Paper scenario: {out['scenario']['horizon_s']:g} s, dt {out['scenario']['dt']:g} s, "
             f"{out['scenario']['steps']} RK4 steps",
             f"machine: {m['cpu']}, nproc {m['nproc']}, Python {m['python']}, CasADi {m['casadi']}, {m['gcc']}",
             f"timing: {out['timing']['rows']}", "",
             f"{'what':<{width}}  {'time per simulation':>19}  {'vs baseline':>11}"]
    lines += [f"{a:<{width}}  {b:16.4f} ms  {c:>11}  {d}" for a, b, c, d in rows]
    lines += [
        "",
        f"cold start (empty cache): {out['compile_s']:.3f} s total constructor, of which gcc {out['gcc_s']:.3f} s",
        f"warm start: {out['cached_start_s']:.4f} s in a fresh process (compiled={out['cached_compiled_subprocess']}), "
        f"{out['cached_constructor_s_inprocess']:.4f} s in-process (compiled={out['cached_compiled_inprocess']})",
        "",
        f"model checks: plain numpy vs sim.reference ISE {out['plain_vs_reference_ise']:.1e} relative, state "
        f"{out['plain_vs_reference_state']:.1e}; plain numpy (RK45) vs compiled (RK4 1 ms) ISE {out['plain_vs_compiled_ise']:.1e}",
        f"plain C vs compiled: ISE {out['plain_c_ise_rel_diff']:.1e} relative (tabulated {out['plain_c_table_ise_rel_diff']:.1e}), "
        f"state {out['plain_c_state_diff']:.1e}, "
        f"peak {out['plain_c_peak_diff']:.1e}; full loop state {out['plain_c_full_state_diff']:.1e}; "
        f"ISE-only vs all-metrics ISE {out['ise_only_vs_full_ise']:.1e}",
        f"compiled / plain C in thread CPU time (insensitive to other load): ISE-only {out['vs_plain_c_cpu']:.3f}, "
        f"all metrics {out['vs_plain_c_full_cpu']:.3f}; wall per round (ISE-only): "
        + " ".join(f"{r:.3f}" for r in out["vs_plain_c_rounds"]),
        f"run_batch vs run (payload sweep entry): max |dx| = {out['batch_vs_single_diff']:.3e}",
        "errors vs solve_ivp DOP853 rtol=1e-10 atol=1e-12:",
        f"  final state max |dx|: baseline {out['baseline_error']:.3e}, compiled {out['compiled_error']:.3e}, "
        f"compiled at {dt_ms:g} ms {out['accurate_error']:.3e}",
        f"  ISE relative:         baseline {out['baseline_ise_rel_error']:.3e}, compiled {out['compiled_ise_rel_error']:.3e}, "
        f"compiled at {dt_ms:g} ms {out['accurate_ise_rel_error']:.3e}",
        "",
    ]
    return "\n".join(lines + floor_lines(out))


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--json", action="store_true", help="print one JSON object to stdout")
    parser.add_argument("--markdown", action="store_true", help="print the README's table")
    parser.add_argument("--repeats", type=int, default=9, help="interleaved timing rounds; medians are kept (default 9)")
    parser.add_argument("--runs", type=int, default=20, help="runs of each fast loop per round (default 20)")
    parser.add_argument("--baseline-repeats", type=int, default=2,
                        help="rounds that also time the slow generic reference (default 2)")
    args = parser.parse_args(argv)
    if min(args.repeats, args.runs, args.baseline_repeats) < 1:
        parser.error("--repeats, --runs and --baseline-repeats must be at least 1")
    out = measure(args.repeats, args.runs, min(args.baseline_repeats, args.repeats), quiet=False)
    if args.json:
        print(json.dumps(out, indent=2))
        for line in floor_lines(out):
            print(line, file=sys.stderr)
    elif args.markdown:
        print(markdown(out))
    else:
        print(table(out))
    return 0


if __name__ == "__main__":
    sys.exit(main())
