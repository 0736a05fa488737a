"""The exported controller's cost per call (issue 22, item 4): ``gb_torque`` and ``gb_reference`` of
the paper's arm, the UR5 and the Panda against the budget of a 1 kHz and a 500 Hz control loop.

Each design file is exported (``gainbench export``'s work, without the certificate) into a folder of
its own, and a small C harness (``HARNESS``) is compiled with it by the flags the export promises to
build under (``gcc -std=c99 -Wall -Wextra -Werror -pedantic -O2``). The harness tabulates
``STATES`` states near the reference (the reference at times spread over the horizon, offsets of a
hundredth of a radian and a tenth of a rad/s), warms up, then times a fixed count of calls
(``--calls``, 10^5 by default) cycling through them with ``clock_gettime(CLOCK_MONOTONIC)``:
``gb_torque`` on the tabulated states, then ``gb_reference`` at times 1 ms apart. The work is
the fixed count; the report is ns per call (the median of ``--repeat`` runs of the harness) and
the share of a control period one cycle takes (one gb_reference and one gb_torque call, as a loop
calls them every period): of 1 ms (libfranka's 1 kHz) and 2 ms (UR's 500 Hz). The machine's load
average is printed beside them.

Run from the repository root:
  python benchmarks/controller_speed.py [--calls N] [--repeat N] [--markdown | --json] [--design FILE ...]
"""
from __future__ import annotations

import argparse
import json
import os
import platform
import re
import shutil
import statistics
import subprocess
import sys
import tempfile
from dataclasses import asdict, dataclass
from pathlib import Path

from gainbench.design.controller_c import STRICT_C_FLAGS

ROOT = Path(__file__).resolve().parents[1]
EXAMPLES = ROOT / "examples"
DESIGNS = ("paper_nonlinear.toml", "paper_linear.toml", "ur5_linear.toml", "panda_linear.toml",
           "panda_mjcf_linear.toml")
"""The paper's arm (both families), the UR5 and the Panda (URDF and MJCF)."""
FLAGS = STRICT_C_FLAGS  # the flags the export is written for (design.controller_c)
PERIODS_NS = {"1 kHz": 1e6, "500 Hz": 2e6}
STATES = 64

HARNESS = r"""/* controller_speed harness: times gb_torque and gb_reference over a fixed count of calls. */
#define _POSIX_C_SOURCE 199309L
#include <stdio.h>
#include <stdlib.h>
#include <time.h>
#include "gainbench_controller.h"

#define STATES 64
#define N GB_NUM_JOINTS

static double seconds(void)
{
    struct timespec now;
    clock_gettime(CLOCK_MONOTONIC, &now);
    return (double)now.tv_sec + 1e-9 * (double)now.tv_nsec;
}

static double q[STATES][N], v[STATES][N], q_d[STATES][N], v_d[STATES][N], a_d[STATES][N];

int main(int argc, char **argv)
{
    long calls = argc > 1 ? atol(argv[1]) : 100000L;
    double horizon = argc > 2 ? atof(argv[2]) : 10.0;
    double tau[N], r_q[N], r_v[N], r_a[N];
    double checksum = 0.0, start, torque_s, reference_s;
    long k, clipped = 0, refused = 0;
    int s, i, status;
    for (s = 0; s < STATES; ++s) {
        gb_reference(horizon * s / STATES, q_d[s], v_d[s], a_d[s]);
        for (i = 0; i < N; ++i) {
            q[s][i] = q_d[s][i] + 0.01 * (double)((7 * s + 3 * i) % 11 - 5) / 5.0;
            v[s][i] = v_d[s][i] + 0.1 * (double)((5 * s + 2 * i) % 7 - 3) / 3.0;
        }
    }
    for (k = 0; k < calls / 10 + 1; ++k) { /* warm-up */
        s = (int)(k % STATES);
        gb_torque(q[s], v[s], q_d[s], v_d[s], a_d[s], tau);
        checksum += tau[0];
    }
    start = seconds();
    for (k = 0; k < calls; ++k) {
        s = (int)(k % STATES);
        status = gb_torque(q[s], v[s], q_d[s], v_d[s], a_d[s], tau);
        clipped += status == 1;
        refused += status == -1;
        checksum += tau[k % N];
    }
    torque_s = seconds() - start;
    start = seconds();
    for (k = 0; k < calls; ++k) {
        gb_reference(1e-3 * (double)k, r_q, r_v, r_a);
        checksum += r_a[k % N];
    }
    reference_s = seconds() - start;
    printf("joints %d\ncalls %ld\ntorque_ns %.6g\nreference_ns %.6g\nclipped %ld\nrefused %ld\nchecksum %.17g\n",
           N, calls, 1e9 * torque_s / (double)calls, 1e9 * reference_s / (double)calls, clipped, refused, checksum);
    return refused != 0;
}
"""


class Skipped(Exception):
    """A row that cannot be measured here (no gcc, an optional extra missing); the message says why."""


@dataclass(frozen=True)
class Row:
    """One design's figures: ns per call (median over the runs) and the share of each period."""

    design: str
    joints: int
    calls: int
    torque_ns: float | None  # None: skipped
    reference_ns: float | None
    share_1khz: float | None
    share_500hz: float | None
    clipped: int
    skipped: str = ""


def _compiler() -> str:
    cc = shutil.which("gcc")
    if cc is None:
        raise Skipped("gcc is not installed")
    return cc


def _export(design_file: Path, folder: Path) -> tuple[int, float]:
    """Export ``design_file`` into ``folder``; return its joints and horizon (s)."""
    from gainbench.design.controller_export import export_controller
    from gainbench.design.files import load_design
    from gainbench.sim.errors import ConfigError

    try:
        design = load_design(design_file)
        export_controller(design_file, folder, certificate=False)
    except (ConfigError, ImportError) as exc:  # e.g. a builtin arm of a missing optional extra
        raise Skipped(str(exc).splitlines()[0]) from None
    return design.robot.n, design.scenario.horizon


def _parse(text: str) -> dict[str, float]:
    return {key: float(value) for key, value in re.findall(r"^(\w+) (\S+)$", text, re.MULTILINE)}


def measure(design_file: Path, calls: int, repeat: int, work: Path) -> Row:
    """Export, build the harness and run it ``repeat`` times with ``calls`` calls.

    Parameters
    ----------
    design_file : Path
        The design file.
    calls : int
        Calls of each function per run.
    repeat : int
        Runs of the harness (the median is reported).
    work : Path
        A folder for the export and the harness.

    Returns
    -------
    Row
        The figures, or a row that says why it was skipped.
    """
    name = design_file.stem
    try:
        cc = _compiler()
        folder = work / name
        joints, horizon = _export(design_file, folder)
        (folder / "harness.c").write_text(HARNESS)
        build = subprocess.run([cc, *FLAGS, "harness.c", "gainbench_controller.c", "-o", "harness", "-lm"],
                               cwd=folder, capture_output=True, text=True, check=False)
        if build.returncode or build.stderr.strip():
            raise RuntimeError(f"gcc failed on {name}:\n{build.stderr}")
        runs = []
        for _ in range(repeat):
            done = subprocess.run([str(folder / "harness"), str(calls), repr(horizon)], capture_output=True,
                                  text=True, check=True)
            runs.append(_parse(done.stdout))
    except Skipped as exc:
        return Row(name, 0, calls, None, None, None, None, 0, str(exc))
    torque = statistics.median(r["torque_ns"] for r in runs)
    reference = statistics.median(r["reference_ns"] for r in runs)
    cycle = torque + reference
    return Row(name, joints, calls, torque, reference, cycle / PERIODS_NS["1 kHz"], cycle / PERIODS_NS["500 Hz"],
               int(runs[0]["clipped"]))


def markdown(rows: list[Row]) -> str:
    """The README's table.

    Parameters
    ----------
    rows : list of Row
        The figures.

    Returns
    -------
    str
        A Markdown table, a line of what was skipped and the machine.
    """
    lines = ["| design | joints | gb_torque (ns/call) | gb_reference (ns/call) | share of 1 ms (1 kHz) "
             "| share of 2 ms (500 Hz) |", "|---|---:|---:|---:|---:|---:|"]
    for r in rows:
        if r.skipped:
            lines.append(f"| {r.design} | skipped: {r.skipped} | | | | |")
        else:
            lines.append(f"| {r.design} | {r.joints} | {r.torque_ns:.0f} | {r.reference_ns:.0f} "
                         f"| {100 * r.share_1khz:.3f} % | {100 * r.share_500hz:.3f} % |")
    load = ", ".join(f"{x:.2f}" for x in os.getloadavg())
    lines.append("")
    lines.append(f"{rows[0].calls if rows else 0} calls per function and run, median of the runs; "
                 f"{machine()}, load average {load}.")
    return "\n".join(lines)


def machine() -> str:
    """The processor, its count and the compiler, in one line.

    Returns
    -------
    str
        E.g. ``AMD EPYC, nproc 2, gcc 12.2.0``.
    """
    cpu = platform.processor() or platform.machine()
    try:
        found = re.search(r"^model name\s*:\s*(.+)$", Path("/proc/cpuinfo").read_text(), re.MULTILINE)
        cpu = found.group(1).strip() if found else cpu
    except OSError:
        pass
    cc = shutil.which("gcc")
    version = subprocess.run([cc, "-dumpfullversion"], capture_output=True, text=True).stdout.strip() if cc else "none"
    return f"{cpu}, nproc {os.cpu_count()}, gcc {version}"


def main(argv: list[str] | None = None) -> int:
    """Run the benchmark.

    Parameters
    ----------
    argv : list of str or None
        Command-line arguments (default: sys.argv[1:]).

    Returns
    -------
    int
        The exit status (0).
    """
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--calls", type=int, default=100_000, help="calls of each function per run (default 10^5)")
    parser.add_argument("--repeat", type=int, default=5, help="runs of each harness; the median is shown")
    parser.add_argument("--design", action="append", type=Path, default=[], metavar="FILE",
                        help="a design file to measure (repeatable; default: the examples named in DESIGNS)")
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    parser.add_argument("--markdown", action="store_true", help="print the README's table (the default)")
    args = parser.parse_args(argv)
    if args.calls < 1 or args.repeat < 1:
        parser.error("--calls and --repeat must be at least 1")
    files = args.design or [EXAMPLES / name for name in DESIGNS]
    with tempfile.TemporaryDirectory(prefix="gainbench-controller-speed-") as tmp:
        rows = [measure(Path(f), args.calls, args.repeat, Path(tmp)) for f in files]
    if args.json:
        print(json.dumps({"rows": [asdict(r) for r in rows], "periods_ns": PERIODS_NS, "machine": machine(),
                          "load_average": os.getloadavg()}, indent=2))
    else:
        print(markdown(rows))
    return 0


if __name__ == "__main__":
    sys.exit(main())
