"""The command line: parses arguments and calls the packages' public functions."""
from __future__ import annotations

import argparse
import json
import sys
import time
from typing import Sequence

from sim.errors import GainbenchError


def _simulate(args: argparse.Namespace) -> int:
    from dataclasses import replace

    from design.files import load_design
    from sim.errors import ConfigError
    from sim.simulator import Simulator

    design = load_design(args.file)
    scenario = design.scenario
    if args.payload is not None:
        if not args.payload >= 0:
            raise ConfigError("--payload", "a non-negative mass in kg", args.payload)
        scenario = replace(scenario, payload=args.payload)
    simulator = Simulator(design.closed_loop(scenario))
    start = time.perf_counter()
    result = simulator.run(design.theta)
    wall = time.perf_counter() - start
    if args.plot:
        from reports.figures import figure1

        series = simulator.series(design.theta)
        fig = figure1([(design.name, series)], scenario.torque_limits)
        fig.savefig(args.plot)
    if args.json:
        out = {"design": design.name, "family": design.family.name, **result.to_dict(),
               "wall_ms": wall * 1e3, "compiled": simulator.compiled}
        print(json.dumps(out, indent=2))
    else:
        print(_summary(design.name, design.family.name, result, wall))
        if args.plot:
            print(f"plot written to {args.plot}")
    return 0


def _fmt(values) -> str:
    return "[" + ", ".join(f"{v:.4g}" for v in values) + "]"


def _summary(name: str, family: str, r, wall: float) -> str:
    lines = [
        f"design {name} ({family}), payload {r.payload} kg (nominal {r.payload_nominal} kg), "
        f"horizon {r.horizon} s, dt {r.dt} s",
        f"  ISE {r.ise:.6g}   IAE {r.iae:.6g}   ITAE {r.itae:.6g}",
        f"  initial torque {_fmt(r.initial_torque)} N m   peak torque {_fmt(r.peak_torque)} N m",
        f"  torque limits {_fmt(r.torque_limits) if r.torque_limits else 'none'}: "
        f"{'held' if r.torque_limits_ok else 'EXCEEDED'}",
        f"  tail max |error| (t >= {r.tail_start} s) {_fmt(r.tail_max_error)} rad   final |error| {_fmt(r.final_error)} rad",
        f"  {'DIVERGED' if r.diverged else 'converged'}; simulated in {wall * 1e3:.2f} ms",
    ]
    return "\n".join(lines)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="gainbench", description="Gain design workbench for PD+ robot controllers.")
    sub = parser.add_subparsers(dest="command", required=True)
    sim = sub.add_parser("simulate", help="simulate one design file")
    sim.add_argument("file", help="design TOML file (robot, trajectory, scenario, controller)")
    sim.add_argument("--json", action="store_true", help="print one JSON object of metrics")
    sim.add_argument("--payload", type=float, help="actual payload mass in kg (overrides the file)")
    sim.add_argument("--plot", metavar="OUT.png", help="write the Figure 1 panels of this run")
    sim.set_defaults(run=_simulate)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return args.run(args)
    except GainbenchError as exc:
        print(f"gainbench: error: {exc}", file=sys.stderr)
        return exc.exit_code
    except KeyboardInterrupt:
        print("gainbench: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
