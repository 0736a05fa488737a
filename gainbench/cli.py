"""The command line: parses arguments, calls the packages' public functions, prints.

The rules (what "converged" means, when a campaign has nothing to do, which backend arguments
are valid, which compile cache is used) live in the library; this module only words them.
Each command imports the sub-packages it uses when it runs: they load CasADi, cvxpy or
matplotlib (seconds), which ``gainbench --help`` and the other commands should not wait for.
"""
from __future__ import annotations

import argparse
import ctypes
import json
import math
import os
import signal
import sys
import time
from dataclasses import replace
from pathlib import Path
from typing import Sequence

from . import __version__
from .sim.errors import ConfigError, EnvironmentFault, GainbenchError

__all__ = ["CERTIFY_EXIT", "VERDICT_MEANING", "build_parser", "main"]


def _say(text: str) -> None:
    """Print to stdout; once the reader has gone (`| head`), go on silently: the work a command
    does (a campaign, a report) must not stop because nobody reads its summary any more."""
    try:
        print(text, flush=True)
    except BrokenPipeError:
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())


def _simulate(args: argparse.Namespace) -> int:
    from .design.files import check_output_file, load_design
    from .sim.robot import Mass
    from .sim.scenario import shown_limits
    from .sim.schema import require
    from .sim.simulator import TAIL_TOLERANCE, Simulator, converged

    if args.plot:
        check_output_file(args.plot, "--plot", "PNG")
    design = load_design(args.file)
    scenario = design.scenario
    if args.payload is not None:
        require("--payload", Mass, args.payload, "a mass in kg, 0 to 1e5")
        scenario = replace(scenario, payload=args.payload)
    scenario, sources = shown_limits(scenario, design.robot)  # the robot file's limits, reported
    simulator = Simulator(design.closed_loop(scenario))
    start = time.perf_counter()
    result = simulator.run(design.theta)
    wall = time.perf_counter() - start
    if args.plot:
        from .reports.figures import figure1

        series = simulator.series(design.theta)
        fig = figure1([(design.name, series)], scenario.torque_limits)
        try:
            fig.savefig(args.plot)
        except ValueError:  # matplotlib writes no such format
            formats = sorted(fig.canvas.get_supported_filetypes())
            raise ConfigError("--plot", f"an image file name ending in one of {formats}", args.plot) from None
        except OSError as exc:  # the machine (a full disk, a read-only folder), not the input
            raise EnvironmentFault(f"cannot write {args.plot}: {exc.strerror or exc}") from None
    if args.json:
        # a peak after a non-finite torque is unknown (null), and JSON never holds NaN or Infinity
        peaks = [p if math.isfinite(u0) else None for p, u0 in zip(result.peak_torque, result.initial_torque)]
        out = {"design": design.name, "family": design.family.name, **result.to_dict(), "peak_torque": peaks,
               "converged": converged(result, TAIL_TOLERANCE), "tail_tolerance": TAIL_TOLERANCE,
               "torque_tolerance": design.scenario.torque_tolerance, "torque_allowed": design.scenario.allowed_torque(),
               "velocity_limits_from": sources["velocity"], "position_limits_from": sources["position"],
               "wall_ms": wall * 1e3, "compiled": simulator.compiled}
        excursion = out.pop("first_excursion")  # joint counted from 0: shown by name (number from 1) instead
        names = getattr(design.robot, "joints", None)
        out["first_position_excursion"] = None if excursion is None else {
            "joint": names[excursion[0]] if names else excursion[0] + 1, "time": excursion[1]}
        _say(json.dumps(out, indent=2, allow_nan=False))
    else:
        _say(_summary(design.name, design.family.name, result, wall, TAIL_TOLERANCE, scenario, sources,
                      getattr(design.robot, "joints", None)))
        if args.plot:
            _say(f"plot written to {args.plot}")
    return 0


class _WallLimit(BaseException):
    """``certify --wall-limit`` ran out: a BaseException, so no ``except Exception`` inside the
    library can turn it into a quieter number; it stops the command (exit 1)."""


def _count_flag(flag: str, value: int | None, most: int) -> int | None:
    """A work-budget flag's value, checked like the file's key it overrides."""
    if value is not None and not 0 <= value <= most:
        raise ConfigError(flag, f"a whole number from 0 to {most}", value)
    return value


def _wall_limit(seconds: float | None) -> list[_WallLimit]:
    """Arm ``--wall-limit``: past it the command stops with exit 1, never with a result. Returns
    the list the limit's exception is put in when it fires: raised from inside a C call (ctypes,
    CasADi) it can come back wrapped in another exception, which the caller then replaces."""
    fired: list[_WallLimit] = []
    if seconds is None:
        return fired
    if not (math.isfinite(seconds) and seconds > 0):
        raise ConfigError("--wall-limit", "a positive number of seconds", seconds)

    def stop(signum, frame):
        fired.append(_WallLimit(f"certify stopped: --wall-limit {seconds:g} s reached before the certificate was "
                                "finished (a guard, not a budget: no result is given; the work budgets are "
                                "[certificate] refine_cells and sdp_solves)"))
        raise fired[0]
    signal.signal(signal.SIGALRM, stop)
    signal.setitimer(signal.ITIMER_REAL, seconds)
    return fired


def _certify(args: argparse.Namespace) -> int:
    from .design.certificate import certify
    from .design.files import REFINE_CELLS_MAX, SDP_SOLVES_MAX, TRANSIENT_STEPS_MAX, load_design

    refine_cells = _count_flag("--refine-cells", args.refine_cells, REFINE_CELLS_MAX)
    sdp_solves = _count_flag("--sdp-solves", args.sdp_solves, SDP_SOLVES_MAX)
    transient_steps = _count_flag("--transient-steps", args.transient_steps, TRANSIENT_STEPS_MAX)
    fired = _wall_limit(args.wall_limit)
    design = load_design(args.file)
    try:
        spec = design.certificate_spec()
    except ConfigError as exc:
        raise exc.in_file(args.file) from None
    if args.bounds:
        spec = replace(spec, mode=args.bounds)
    if refine_cells is not None:
        spec = replace(spec, refine_cells=refine_cells)
    if sdp_solves is not None:
        spec = replace(spec, sdp_solves=sdp_solves)
    if transient_steps is not None:
        spec = replace(spec, transient_steps=transient_steps)
    try:
        cert = certify(design, spec)
    except BaseException as exc:
        if fired and exc is not fired[0]:  # the limit's exception, wrapped by a C call it interrupted
            raise fired[0] from None
        raise
    finally:
        if args.wall_limit is not None:
            signal.setitimer(signal.ITIMER_REAL, 0)
    if args.json:
        _say(json.dumps({"design": design.name, "family": design.family.name, **cert.to_dict()}, indent=2,
                        allow_nan=False))
    else:
        _say(_certificate_text(design.name, design.family.name, cert))
    return CERTIFY_EXIT[cert.verdict]


CERTIFY_EXIT = {"proved": 0, "conditional": 3, "failed": 1}


def _certificate_text(name: str, family: str, cert) -> str:
    from .design.describe import transient_lines, ultimate_lines

    b, g, c = cert.bounds, cert.gains, cert.constants
    lines = [f"design {name} ({family}): {cert.verdict.upper()} ({cert.proved_by}, {g.scope} scope, bounds mode "
             f"{b.mode})"
             + (f" for {cert.time_scope}" if cert.time_scope else ""),
             f"  model: m1 {b.m1:.4g}  m2 {b.m2:.4g}  k_C {b.k_C:.4g}  k_C_delta {b.k_C_delta:.4g}  "
             f"delta_C {b.delta_C:.4g}  delta_M {b.delta_M:.4g}  delta_g {b.delta_g:.4g}  "
             f"k_qd1 {b.k_qd1:.4g}  k_qd2 {b.k_qd2:.4g}",
             f"  gains: k_p1 {g.k_p1:.4g}  k_p2 {g.k_p2:.4g}  k_d1 {g.k_d1:.4g}  k_d2 {g.k_d2:.4g}  "
             f"k_pii^m {_fmt(g.kp_min)}  k_pii^M {_fmt(g.kp_max)}",
             "  conditions:"]
    for cond in cert.conditions:
        lines.append(f"    [{'ok' if cond.holds else 'FAIL'}] {cond.name}: margin {cond.margin:.4g}")
    if c is not None:
        lines.append(f"  alpha {c.alpha:.4g}  rho {c.rho:.4g}  beta2 {c.beta2:.4g}  rate mu {c.mu:.4g} 1/s  "
                     f"epsilon {c.epsilon:.4g}  radius r {c.r:.4g}")
    lines += ultimate_lines(cert.ultimate, c.r if c is not None else None)
    lines += transient_lines(cert.transient)
    if g.scope == "global":
        lines.append("  region: not needed (global bounds)")
    else:
        lines.append(f"  region invariant: {'yes' if cert.region_invariant else 'NO'} (confinement ball radius "
                     f"{cert.confinement_radius:.4g})")
    if b.refinement:
        worst = max(b.refinement.items(), key=lambda item: item[1].tightness)
        lines.append(f"  refined bounds: {len(b.refinement)}, loosest {worst[0]} {worst[1].bound:.4g} against best found "
                     f"{worst[1].sampled:.4g} ({worst[1].tightness:.1%})")
        lines.append("  " + _work_line(b.refinement, cert.ultimate))
    lines += [f"  note: {note}" for note in cert.notes]
    lines.append(f"  verdict: {VERDICT_MEANING[cert.verdict]}")
    return "\n".join(lines)


def _work_line(refinement: dict, ultimate) -> str:
    """The work the certificate spent, and which bounds came from the bounds store."""
    refined = {name: r for name, r in refinement.items() if r.max_cells}
    cells = sum(r.cells for r in refined.values())
    open_ = [name for name, r in refined.items() if not r.converged]
    cached = [name for name, r in refinement.items() if r.from_cache]
    text = f"work: {cells} cells over {len(refined)} refinements"
    text += f" ({', '.join(open_)} not converged)" if open_ else " (all converged)"
    if ultimate is not None and ultimate.sdp_solves:
        text += f"; SDP {ultimate.solves} of {ultimate.sdp_solves} solves" + (
            " (stopped by the budget)" if ultimate.stopped_by_budget else "")
    return text + (f"; from the bounds store: {', '.join(cached)}" if cached else "; nothing from the bounds store")


VERDICT_MEANING = {
    "proved": "every condition holds and the conclusion is valid where it is claimed (exit 0)",
    "conditional": "the conditions hold on the region, but the region is not shown invariant: the conclusion holds "
                   "only while the errors stay in it (exit 3)",
    "failed": "a condition fails (exit 1)",
}


def _export(args: argparse.Namespace) -> int:
    from .design.controller_export import export_controller

    done = export_controller(args.file, args.out, certificate=not args.no_certificate)
    cert = done.certificate
    files = [done.header, done.source, done.manifest] + ([done.ros2_params] if done.ros2_params else [])
    lines = [f"exported {args.file} (design sha256 {done.design_sha256[:12]}) to {done.folder}:",
             *(f"  {path.name}" for path in files)]
    if cert.verdict is None:
        lines.append(f"certificate: {cert.note}")
    else:
        bound = ("SDP bound |q~| <= (" + ", ".join(f"{b:.4g}" for b in cert.sdp_position_bound) + ") rad"
                 if cert.sdp_position_bound is not None else "no SDP bound")
        mu = "-" if cert.mu is None else f"{cert.mu:.4g} 1/s"
        r = "-" if cert.r is None else f"{cert.r:.4g}"
        lines.append(f"certificate: {cert.verdict} (mu {mu}, r {r}, {bound}) for payloads "
                     f"[{cert.payload_interval[0]:g}, {cert.payload_interval[1]:g}] kg")
    if not done.sampled:
        lines.append(f"note: designed in continuous time; a robot samples it: add [scenario.sampling] rate = "
                     f"{done.sample_rate:g} (Hz) to the design file and simulate it to see the sampled loop")
    lines.append(f"build: gcc -std=c99 -O2 -c {done.source} -o gainbench_controller.o  (link with -lm)")
    _say("\n".join(lines))
    return 0


def _run(args: argparse.Namespace) -> int:
    from .optimize.campaign import run_campaign
    from .optimize.results import summary_table
    from .optimize.spec import load_campaign
    from .progress import campaign_progress

    campaign = load_campaign(args.file)
    budget = _budget(args.budget)
    out = Path(args.out or campaign.output)
    if args.resume and not (out / "campaign.sqlite").exists():
        raise ConfigError("--resume", f"an output folder holding a campaign to continue; nothing to resume in {out}",
                          str(out))
    start = time.perf_counter()
    progress = campaign_progress(args.quiet)
    try:
        result = run_campaign(campaign, out=out, workers=args.workers, backend=args.backend,
                              scheduler=args.scheduler, resume=args.resume, progress=progress, budget=budget)
    except KeyboardInterrupt:
        print(f"gainbench: interrupted; whole generations are stored in {out}: continue with --resume",
              file=sys.stderr)
        return 130
    if result.nothing_to_do:
        _say(f"campaign {campaign.name} in {out} is already finished; nothing to do "
             f"(`gainbench report {out}` rebuilds its report)")
        return 0
    _say(summary_table(result))
    _say(f"campaign {campaign.name}: {time.perf_counter() - start:.1f} s, results in {out}")
    if not args.no_report:
        from .reports.campaign_report import write_campaign_report  # matplotlib: only when a report is written

        if not args.quiet:
            print("[report] writing the PDF report", file=sys.stderr)
        report = write_campaign_report(result.folder, result.folder / "report.pdf")
        _say(f"report written to {report}")
    return 0


def _budget(value: int | None) -> int | None:
    """--budget, else $GAINBENCH_BUDGET, else None (the campaign's own budgets)."""
    if value is None:
        text = os.environ.get("GAINBENCH_BUDGET", "").strip()
        if not text:
            return None
        try:
            value = int(text)
        except ValueError:
            raise ConfigError("GAINBENCH_BUDGET", "a positive whole number of evaluations per run", text) from None
    if value < 1:
        raise ConfigError("--budget", "a positive whole number of evaluations per run", value)
    return value


def _cache(args: argparse.Namespace) -> int:
    """``cache info``: the folder and what it holds; ``cache clear``: remove gainbench's files."""
    from .design.bounds_store import clear_store, stored_held
    from .sim.cache_files import checked_cache_dir
    from .sim.compile import cache_dir, clear_compiled, compiled_held

    folder = cache_dir()
    if args.action == "info":
        if not folder.exists():
            _say(f"cache folder {folder}: does not exist yet (nothing compiled or stored)")
            return 0
        checked_cache_dir(folder)
        libraries, bounds = compiled_held(folder), stored_held(folder)
        _say(f"cache folder {folder}\n"
             f"  compiled libraries: {libraries.files} ({_size(libraries.bytes)} with their records)\n"
             f"  stored bounds: {bounds.files} ({_size(bounds.bytes)})\n"
             f"  total: {_size(libraries.bytes + bounds.bytes)}")
        return 0
    if not folder.exists():
        _say(f"cache folder {folder}: does not exist; nothing to clear")
        return 0
    checked_cache_dir(folder)
    libraries, bounds = clear_compiled(folder), clear_store(folder)
    _say(f"cache folder {folder}: removed {libraries} compiled libraries (with their records) and {bounds} stored "
         "bounds")
    return 0


def _size(count: int) -> str:
    """A byte count in words: 512 B, 3.4 kB, 12.1 MB."""
    for unit, scale in (("MB", 1e6), ("kB", 1e3)):
        if count >= scale:
            return f"{count / scale:.1f} {unit}"
    return f"{count} B"


def _report(args: argparse.Namespace) -> int:
    """Write the report; a damaged store's report (of its intact parts) is written, then the
    damage is an error (exit 2), so neither a reader nor a script takes it for a whole one."""
    from .optimize.store import PARTIAL_REPORT, damaged
    from .reports.campaign_report import write_report

    written = write_report(args.run_dir, args.output, args.figures)
    if written.damage:
        raise damaged(written.store, written.damage, PARTIAL_REPORT.format(pdf=written.pdf))
    _say(f"report written to {written.pdf}")
    if written.figures is not None:
        _say(f"figures written to {written.figures}: {', '.join(p.name for p in written.pngs) or 'none (no page to draw)'}")
    return 0


def _compare(args: argparse.Namespace) -> int:
    from .reports.analysis import json_ready
    from .reports.compare import compare_designs, comparison_text

    rows, pdf = compare_designs(args.files, args.output)
    if args.json:  # non-finite numbers (a diverged design's ISE) are null: JSON has no Infinity
        _say(json.dumps({"designs": json_ready(rows), "pdf": str(pdf) if pdf else None}, indent=2, allow_nan=False))
    else:
        _say(comparison_text(rows))
        if pdf:
            _say(f"comparison written to {pdf}")
    return 0


def _schema(args: argparse.Namespace) -> int:
    """Print the JSON Schema of a file kind, for editors and validators."""
    if args.kind == "design":
        from .design.files import design_schema as schema
    else:
        from .optimize.spec import campaign_schema as schema
    print(json.dumps(schema(), indent=2))
    return 0


def _fmt(values) -> str:
    return "[" + ", ".join(f"{v:.4g}" for v in values) + "]"


def _summary(name: str, family: str, r, wall: float, tail_tolerance: float | None = None, scenario=None,
             sources: dict | None = None, joints: Sequence[str] | None = None) -> str:
    """The run in words that follow from its numbers: "converged" as ``sim.simulator.converged``
    decides it with ``tail_tolerance`` rad (default ``TAIL_TOLERANCE``); a peak torque after a
    non-finite one is unknown (nan), never the 0 a NaN-blind maximum gives; the torque limits with
    the tolerance they were held to (``scenario``'s), and by how much a joint exceeds them; the
    peak velocity and torque rate and the position range against their limits (``sources`` says
    which limits are the robot file's: shown, not required), the first excursion by joint name
    (``joints``) or number."""
    from .sim.scenario import limit_misses  # loaded already: ``r`` is its result
    from .sim.simulator import TAIL_TOLERANCE, converged

    def joint(i: int) -> str:
        return f"joint {joints[i]}" if joints else f"joint {i + 1}"

    def verdict(ok, misses, unit: str, source: str | None) -> str:
        held = "held" if ok else "EXCEEDED" + (" (" + "; ".join(
            f"{joint(m.joint)}: {m.value:.4g} > {m.limit:.4g} {unit} by {m.relative * 100:.3g} %" for m in misses) + ")"
            if misses else "")
        return held + (" (the robot file's limits: shown, not required)" if source == "robot" else "")

    def motion(label: str, peaks, limits, ok, unit: str, source: str | None) -> str:
        text = f"{label} {_fmt(peaks)} {unit}"
        if limits is None:
            return text + " (no limits)"
        return text + f", limits {_fmt(limits)} {unit}: " + verdict(ok, limit_misses(peaks, limits), unit, source)

    def position() -> str:
        ranges = ", ".join(f"[{lo + 0.0:.4g}, {hi + 0.0:.4g}]" for lo, hi in zip(r.position_min, r.position_max))
        text = f"position range {ranges} rad"
        if r.position_limits is None:
            return text + " (no limits)"
        text += ", limits " + ", ".join(f"[{lo:.4g}, {hi:.4g}]" for lo, hi in r.position_limits) + " rad: "
        if r.position_limits_ok:
            held = "held"
        elif r.first_excursion is not None:
            held = f"EXCEEDED ({joint(r.first_excursion[0])} first left them at t = {r.first_excursion[1]:.6g} s)"
        else:
            held = "EXCEEDED"
        return text + held + (" (the robot file's limits: shown, not required)"
                              if (sources or {}).get("position") == "robot" else "")

    tolerance = TAIL_TOLERANCE if tail_tolerance is None else tail_tolerance
    tail = max(r.tail_max_error)
    peaks = [p if math.isfinite(u0) else math.nan for p, u0 in zip(r.peak_torque, r.initial_torque)]
    if r.diverged:
        state = "DIVERGED (the error passed the scenario's divergence_limit or became non-finite)"
    elif converged(r, tolerance):
        state = f"converged (tail error {tail:.4g} rad <= {tolerance:g} rad)"
    else:
        state = f"did not converge (tail error {tail:.4g} rad > {tolerance:g} rad)"
    lines = [
        f"design {name} ({family}), payload {r.payload} kg (nominal {r.payload_nominal} kg), "
        f"horizon {r.horizon} s, dt {r.dt} s",
        f"  ISE {r.ise:.6g}   IAE {r.iae:.6g}   ITAE {r.itae:.6g}",
        f"  initial torque {_fmt(r.initial_torque)} N m   peak torque {_fmt(peaks)} N m",
        f"  torque limits {_torque_limits_text(r, scenario)}",
        *([] if not r.peak_velocity else [
            "  " + motion("peak velocity", r.peak_velocity, r.velocity_limits, r.velocity_limits_ok, "rad/s",
                          (sources or {}).get("velocity")) + "   "
            + motion("peak torque rate", r.peak_torque_rate, r.torque_rate_limit, r.torque_rate_ok, "N m/s", None)]),
        *([] if not r.position_min else ["  " + position()]),
        f"  tail max |error| (t >= {r.tail_start} s) {_fmt(r.tail_max_error)} rad   final |error| {_fmt(r.final_error)} rad",
        f"  {state}; simulated in {wall * 1e3:.2f} ms",
    ]
    return "\n".join(lines)


def _torque_limits_text(r, scenario) -> str:
    """The limits, the tolerance they were held to, and held / by how much each joint exceeds."""
    if not r.torque_limits:
        return "none"
    tolerance = scenario.torque_tolerance if scenario is not None else 0.0
    allowed = (scenario.allowed_torque() if scenario is not None else None) or r.torque_limits
    text = _fmt(r.torque_limits) + " N m"
    if tolerance:
        text += f" (tolerance {tolerance * 100:g} %: at most {_fmt(allowed)} N m)"
    if r.torque_limits_ok:
        return text + ": held"
    over = [f"joint {j}: {p:.6g} > {a:.6g} N m by {(p / a - 1) * 100:.3g} %"
            for j, (p, a) in enumerate(zip(r.peak_torque, allowed), 1) if not p <= a]
    return text + ": EXCEEDED" + (f" ({'; '.join(over)})" if over else "")


def build_parser() -> argparse.ArgumentParser:
    """The ``gainbench`` argument parser, one sub-command per job.

    Returns
    -------
    argparse.ArgumentParser
        Each sub-command's namespace holds ``run``, the function that carries it out.
    """
    parser = argparse.ArgumentParser(prog="gainbench", description="Gain design workbench for PD+ robot controllers.")
    parser.add_argument("--version", action="version", version=f"gainbench {__version__}")
    cache = argparse.ArgumentParser(add_help=False)
    cache.add_argument("--cache-dir", metavar="DIR",
                       help="compile cache folder, yours and not writable by others (default: $GAINBENCH_CACHE_DIR, "
                            "else the campaign's cache_dir, else ~/.cache/gainbench)")
    sub = parser.add_subparsers(dest="command", required=True)
    sim = sub.add_parser("simulate", help="simulate one design file", parents=[cache])
    sim.add_argument("file", help="design TOML file (robot, trajectory, scenario, controller)")
    sim.add_argument("--json", action="store_true", help="print one JSON object of metrics")
    sim.add_argument("--payload", type=float, help="actual payload mass in kg (overrides the file)")
    sim.add_argument("--plot", metavar="OUT.png", help="write the Figure 1 panels of this run")
    sim.set_defaults(run=_simulate)
    cert = sub.add_parser("certify", help="check Theorem 1 for one design file (exit 0 proved, 3 conditional, 1 failed)",
                          parents=[cache])
    cert.add_argument("file", help="design TOML file with a [certificate] table")
    cert.add_argument("--bounds", choices=("paper", "tight"), help="bounds mode (default: the file's, else paper)")
    cert.add_argument("--json", action="store_true", help="print one JSON object")
    cert.add_argument("--refine-cells", type=int, metavar="N",
                      help="cells per refined model bound (overrides the file's [certificate] refine_cells)")
    cert.add_argument("--sdp-solves", type=int, metavar="N",
                      help="SDP solves of the ultimate bound at most (overrides the file's [certificate] sdp_solves)")
    cert.add_argument("--transient-steps", type=int, metavar="N",
                      help="piece-steps of the validated transient at most (overrides the file's [certificate] "
                           "transient_steps; 0: none)")
    cert.add_argument("--wall-limit", type=float, metavar="SECONDS",
                      help="stop with exit 1 and no result after SECONDS of wall time (a guard: results never "
                           "depend on time)")
    cert.set_defaults(run=_certify)
    exp = sub.add_parser("export", help="write a design's controller as C99 (gb_reference, gb_torque), a manifest "
                         "and ros2_control parameters", parents=[cache])
    exp.add_argument("file", help="design TOML file")
    exp.add_argument("--out", required=True, metavar="DIR", help="folder to write into (created if missing)")
    exp.add_argument("--no-certificate", action="store_true",
                     help="do not certify the design for the manifest (its certificate then says not computed)")
    exp.set_defaults(run=_export)
    run = sub.add_parser("run", help="run (or resume) an optimisation campaign", parents=[cache])
    run.add_argument("file", help="campaign TOML file")
    run.add_argument("--out", help="output folder (overrides the campaign's)")
    run.add_argument("--workers", type=int, help="worker processes (default: all cores; 1 = in this process)")
    run.add_argument("--backend", choices=("loky", "dask"), default="loky", help="where evaluations run")
    run.add_argument("--scheduler", metavar="ADDRESS", help="dask.distributed scheduler (default: a local cluster)")
    run.add_argument("--resume", action="store_true", help="continue the campaign stored in the output folder")
    run.add_argument("--quiet", action="store_true", help="no progress display")
    run.add_argument("--budget", type=int, metavar="N",
                     help="cap every run at N evaluations, for a quick try (default: $GAINBENCH_BUDGET, else the file's)")
    run.add_argument("--no-report", action="store_true", help="do not write report.pdf at the end")
    run.set_defaults(run=_run)
    rep = sub.add_parser("report", help="write the PDF report of a stored campaign", parents=[cache])
    rep.add_argument("run_dir", help="the campaign's output folder")
    rep.add_argument("-o", "--output", help="PDF file (default RUN_DIR/report.pdf)")
    rep.add_argument("--figures", metavar="DIR", help="also write the figures as PNG files into DIR")
    rep.set_defaults(run=_report)
    cmp_ = sub.add_parser("compare", help="compare design files side by side on the first one's scenario",
                          parents=[cache])
    cmp_.add_argument("files", nargs="+", help="design TOML files (the same robot)")
    cmp_.add_argument("-o", "--output", help="also write a PDF with the Figure 1 panels overlaid")
    cmp_.add_argument("--json", action="store_true", help="print one JSON object")
    cmp_.set_defaults(run=_compare)
    cch = sub.add_parser("cache", help="show or clear the compile cache folder (compiled libraries, stored bounds)",
                         parents=[cache])
    cch.add_argument("action", choices=("info", "clear"),
                     help="info: the folder, its libraries and stored bounds; clear: remove them")
    cch.set_defaults(run=_cache)
    sch = sub.add_parser("schema", help="print the JSON Schema of design or campaign files (for editors)")
    sch.add_argument("kind", choices=("design", "campaign"), help="which file kind")
    sch.set_defaults(run=_schema)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Run the command ``argv`` names and say what happened.

    Parameters
    ----------
    argv : sequence of str or None
        The arguments after ``gainbench``; default ``sys.argv[1:]``.

    Returns
    -------
    int
        The exit status: 0 done, 1 the machine failed (or a certificate failed), 2 bad input,
        3 a conditional certificate, 130 interrupted.
    """
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        if getattr(args, "cache_dir", None):
            from .sim.compile import use_cache_dir  # CasADi: only for the commands given --cache-dir

            use_cache_dir(args.cache_dir)  # checked now, before any work; worker processes inherit it
        code = args.run(args)
        sys.stdout.flush()
        return code
    except GainbenchError as exc:
        print(f"gainbench: error: {exc}", file=sys.stderr)
        return exc.exit_code
    except _WallLimit as exc:
        print(f"gainbench: error: {exc}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        print("gainbench: interrupted", file=sys.stderr)
        return 130
    except (SystemError, ctypes.ArgumentError) as exc:  # Ctrl-C inside a CasADi or ctypes call comes back wrapped
        if not isinstance(exc.__cause__ or exc.__context__, KeyboardInterrupt):
            raise
        print("gainbench: interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:
        # the reader went away (`gainbench ... | head`): stop quietly, and keep Python from
        # complaining again when it flushes stdout at exit
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
        return 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
