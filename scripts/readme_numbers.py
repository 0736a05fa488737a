"""Write the README's numbers from what the code produces, so the README cannot drift.

Every number in the README that comes from a run sits between two markers,
``<!-- numbers:NAME -->`` and ``<!-- /numbers:NAME -->``; this script regenerates those blocks:

- computed here, in seconds: ``paper-designs`` (simulate the paper's gains), ``compare`` (the
  paper's own comparison), ``certificates`` (Theorem 1 of the paper's designs, both bounds
  modes), ``ultimate-bound`` (their SDP ultimate bound against their simulated tail errors),
  ``families`` (every family's parameters, from the registry), ``tests`` (how many);
- computed here, in a minute or two on a cold cache (``--only ur5-certificate``): ``ur5-certificate``
  (the UR5 example's bounds, guaranteed against best found, with their cells), and
  ``panda-certificate`` (the same for the MJCF Panda on its slow cycle, two minutes cold);
- from a finished campaign folder (``--campaign DIR``): ``paper-campaign`` (its best designs
  and its report's page count); ``--campaign-block NAME=DIR`` writes the same table of another
  campaign into block NAME (``ur5-campaign``, ``panda-campaign``);
- from a benchmark's markdown output (``--insert NAME=FILE``): ``sim-speed``, ``campaign-speed``,
  ``certify-cpu`` (``benchmarks/certify_speed.py --cpu --markdown``), ``controller-speed``
  (``benchmarks/controller_speed.py --markdown``), ``transient-cpu``
  (``benchmarks/transient_cpu.py --markdown``).

``--check`` compares instead of writing and exits 1 naming each block that differs (the tests
use it). Run from the repository root:

    python scripts/readme_numbers.py [--campaign runs/paper_campaign] [--insert sim-speed=out.md] [--check]
"""
from __future__ import annotations

import argparse
import contextlib
import io
import re
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
README = ROOT / "README.md"
EXAMPLES = ROOT / "examples"
FAST = ("paper-designs", "compare", "certificates", "ultimate-bound", "families", "tests")


def _marker(name: str) -> re.Pattern:
    return re.compile(rf"(<!-- numbers:{re.escape(name)} -->\n)(.*?)(<!-- /numbers:{re.escape(name)} -->)", re.S)


def blocks(text: str) -> dict[str, str]:
    """Every numbers block of a README text, by name."""
    return {m.group(1): m.group(2) for m in re.finditer(r"<!-- numbers:([\w-]+) -->\n(.*?)<!-- /numbers:\1 -->", text, re.S)}


def _fmt_list(values, digits: int = 4) -> str:
    return ", ".join(f"{v:.{digits}f}" if digits else f"{v:g}" for v in values)


def paper_designs() -> str:
    from gainbench.design.files import load_design
    from gainbench.sim.simulator import Simulator

    rows = ["| design | ISE | tail max abs error (t >= 5 s), rad | peak torque, N m |", "| --- | --- | --- | --- |"]
    for name in ("paper_linear", "paper_nonlinear"):
        design = load_design(EXAMPLES / f"{name}.toml")
        r = Simulator(design.closed_loop()).run(design.theta)
        rows.append(f"| {name.replace('_', ' ')} | {r.ise:.4f} | {_fmt_list(r.tail_max_error)} | "
                    f"{', '.join(f'{p:.3f}' for p in r.peak_torque)} |")
    return "\n".join(rows) + "\n"


def _cli(*args: str) -> str:
    from gainbench.cli import main

    buffer = io.StringIO()
    with contextlib.redirect_stdout(buffer):
        main(list(args))
    return buffer.getvalue()


def compare() -> str:
    text = _cli("compare", str(EXAMPLES / "paper_linear.toml"), str(EXAMPLES / "paper_nonlinear.toml"))
    return "```\n" + text.rstrip("\n") + "\n```\n"


def certificates() -> str:
    from dataclasses import replace

    from gainbench.design.certificate import certify
    from gainbench.design.files import load_design

    rows = ["| design | bounds | delta_C | k_d1 | alpha | mu, 1/s | r | scope | verdict |",
            "| --- | --- | --- | --- | --- | --- | --- | --- | --- |"]
    for name in ("paper_linear", "paper_nonlinear"):
        design = load_design(EXAMPLES / f"{name}.toml")
        spec = design.certificate_spec()
        for mode in ("paper", "tight"):
            cert = certify(design, replace(spec, mode=mode))
            c = cert.constants
            verdict = cert.verdict
            rows.append(f"| {name.replace('_', ' ')} | {mode} | {cert.bounds.delta_C:.3g} | {cert.gains.k_d1:.3g} | "
                        f"{c.alpha:.2g} | {c.mu:.2g} | {c.r:.3g} | {cert.scope} | {verdict} |" if c else
                        f"| {name.replace('_', ' ')} | {mode} | {cert.bounds.delta_C:.3g} | {cert.gains.k_d1:.3g} | "
                        f"- | - | - | {cert.scope} | {verdict} |")
    return "\n".join(rows) + "\n"


def ultimate_bound() -> str:
    """The SDP ultimate bound of the paper's designs against their simulated tail errors."""
    from gainbench.design.certificate import certify
    from gainbench.design.files import load_design
    from gainbench.sim.simulator import Simulator

    rows = ["| design | simulated tail max \\|q~_i\\|, t >= 5 s | SDP ultimate bound \\|q~_i\\| | bound / tail | "
            "invariant set \\|q~_i\\| <= | holds q~(0) | in the region | verdict | Theorem 1's r |",
            "| --- | --- | --- | --- | --- | --- | --- | --- | --- |"]
    for name in ("paper_linear", "paper_nonlinear"):
        design = load_design(EXAMPLES / f"{name}.toml")
        tail = Simulator(design.closed_loop()).run(design.theta).tail_max_error
        cert = certify(design)
        u = cert.ultimate
        listed = lambda xs, f=".3g": ", ".join(f"{x:{f}}" for x in xs)  # noqa: E731
        rows.append(f"| {name.replace('_', ' ')} | {listed(tail)} | {listed(u.position_bound)} | "
                    f"{listed([b / t for b, t in zip(u.position_bound, tail)], '.2g')} | "
                    f"{listed(u.invariant_position_bound)} | {'yes' if u.contains_initial_error else 'no'} | "
                    f"{'yes' if u.invariant_set_inside else 'no'} | {cert.verdict} | {cert.r:.3g} |")
    return "\n".join(rows) + "\n"


def example_certificate(example: str) -> str:
    """An example's certificate under the default work budgets: each bound, guaranteed against the
    best found (the truth lies between), with the cells it took, from ``certify --json``."""
    import json

    data = json.loads(_cli("certify", str(EXAMPLES / example), "--json"))
    labels = {"k_C (no payload, last body symmetric)": "k_C (the arm without payload, last body symmetric)"}
    rows = [f"`certify examples/{example}`: {data['verdict']} ({data['scope']}, {data['time_scope']}).", "",
            "| bound | guaranteed | best found | tightness | cells |", "| --- | --- | --- | --- | --- |"]
    for name, r in data["refinement"].items():
        if r["cells"]:
            cells = f"{r['cells']:,}".replace(",", " ") + ("" if r["max_cells"] else " (first cells)")
        else:
            cells = "armature floor" if name == "m1" else "from the parts"
        percent = 100 * r["tightness"]
        rows.append(f"| {labels.get(name, name)} | {r['bound']:.4g} | {r['sampled']:.4g} | "
                    f"{percent:.2g} % | {cells} |" if percent < 10 else
                    f"| {labels.get(name, name)} | {r['bound']:.4g} | {r['sampled']:.4g} | {percent:.0f} % | {cells} |")
    rows.append(f"\nk_d1 {data['k_d1']:.4g} against delta_C {data['delta_C']:.4g} N m s/rad.")
    return "\n".join(rows) + "\n"


def ur5_certificate() -> str:
    """The UR5 example's certificate (``example_certificate``)."""
    return example_certificate("ur5_linear.toml")


def panda_certificate() -> str:
    """The MJCF Panda's certificate on its slow cycle (``example_certificate``)."""
    return example_certificate("panda_mjcf_slow.toml")


def families() -> str:
    from gainbench.design.families import FAMILIES

    rows = []
    for name, factory in FAMILIES.items():
        family = factory(2)
        rows.append(f"**`{name}`**: {family.description}\n")
        rows.append("| parameter | meaning | unit | per | default search bounds | scale |")
        rows.append("| --- | --- | --- | --- | --- | --- |")
        for p in family.parameters:
            rows.append(f"| `{p.key}` | {p.doc} | {p.unit or '-'} | {'joint' if p.per == 'joint' else 'pair i < j'} | "
                        f"[{p.lower:g}, {p.upper:g}] | {'log' if p.log_scale else 'linear'} |")
        rows.append("")
    return "\n".join(rows)


def tests() -> str:
    out = subprocess.run([sys.executable, "-m", "pytest", "--collect-only", "-q", "--run-slow"], cwd=ROOT,
                         capture_output=True, text=True)
    total = int(re.search(r"(\d+) tests? collected", out.stdout).group(1))
    slow = subprocess.run([sys.executable, "-m", "pytest", "--collect-only", "-q", "--run-slow", "-m", "slow"],
                          cwd=ROOT, capture_output=True, text=True)
    marked = int(re.search(r"(\d+)/\d+ tests? collected", slow.stdout).group(1))
    return f"The suite has {total} tests, {marked} of them marked `slow`.\n"


def _figure(x: float, decimals: int) -> str:
    """``decimals`` decimals, or three significant digits when they would show fewer."""
    return f"{x:.{decimals}f}" if abs(x) >= 10.0 ** (3 - decimals - 1) else f"{x:.3g}"


def paper_campaign(folder: Path) -> str:
    import pypdfium2

    from gainbench.optimize.results import baseline_of, load_results, tradeoffs_of
    from gainbench.optimize.tradeoffs import axis_rows

    result = load_results(folder)
    rows = []
    for f in result.families:
        if f.best is None:
            rows += [f"**{f.name}**: no feasible design found.", ""]
            continue
        cert = f.best.certificate
        if f.best.kept_baseline:
            rows.append(f"**{f.name}**: exported {baseline_of(result, f)}, kept ({cert.get('verdict')}, "
                        f"{cert.get('scope')}): {f.best.kept_baseline}.")
        else:
            rows.append(f"**{f.name}**: exported its best design, ISE {_figure(f.best.record.metrics['ise'], 4)} "
                        f"(seed {f.best.seed}), {cert.get('verdict')}, {cert.get('scope')}"
                        + ("" if cert.get("meets_requirement", True) else
                           f"; misses its requirement: {'; '.join(cert.get('requirement_misses', []))}") + ".")
        comparison = tradeoffs_of(result, f)
        if f.baseline is None:  # nothing to set it beside: its own numbers
            m, sdp = f.best.record.metrics, cert.get("ultimate_bound") or {}
            bound = ", ".join(f"{b:.3g}" for b in sdp["position_bound"]) if sdp.get("feasible") else "not proved"
            rows += ["", "| ISE | tail max error, rad | peak torque, N m | mu, 1/s | r | SDP bound, rad |",
                     "| --- | --- | --- | --- | --- | --- |",
                     f"| {m['ise']:.4g} | {m['tail']:.3g} | {', '.join(f'{p:.1f}' for p in m['peak_torque'])} | "
                     f"{cert.get('mu', 0):.3g} | {cert.get('r', float('inf')):.3g} | {bound} |"]
        elif comparison is not None and comparison.axes:
            design = "best searched" if f.best.kept_baseline else "best"
            rows += ["", f"| axis | {design} | {comparison.baseline} | the {design} design is |",
                     "| --- | --- | --- | --- |"]
            rows += [f"| {' | '.join(c.replace('|', chr(92) + '|') for c in cells)} |" for cells in axis_rows(comparison)]
        rows.append("")
    pages = len(pypdfium2.PdfDocument(str(folder / "report.pdf")))
    rows.append(f"Its report (`runs/{folder.name}/report.pdf`) has {pages} pages.")
    if result.checks:
        names = list(dict.fromkeys(check for _, _, check, _ in result.checks))
        rows += ["", "ISE of each design on the campaign's re-check scenarios (a one-sample delay in every sampled case; "
                 "in parentheses where the design is infeasible there, e.g. over a torque limit):", "",
                 "| design | " + " | ".join(names) + " |", "| --- |" + " --- |" * len(names)]
        table: dict[str, dict[str, str]] = {}
        for family, design, check, record in result.checks:
            outcome = result.outcome(family)
            label = baseline_of(result, outcome) if design == "baseline" else f"optimised {family}"
            ise = record.metrics.get("ise")
            table.setdefault(label, {})[check] = f"{ise:.4f}" if ise is not None and record.feasible else (
                f"({ise:.4f})" if ise is not None else "-")
        for label, cells in sorted(table.items()):
            rows.append(f"| {label} | " + " | ".join(cells.get(name, "-") for name in names) + " |")
    for family, points in (result.pareto or {}).items():
        front = ", ".join(f"{p.objective:.3f}" if p else "none" for _, p in points)
        scales = ", ".join(f"{s:g}" for s, _ in points)
        rows.append(f"\nPareto front of {family} (best ISE with the torque limits scaled by {scales}): {front}.")
    return "\n".join(rows) + "\n"


def generate(names: list[str], campaign: Path | None, inserts: dict[str, Path]) -> dict[str, str]:
    makers = {"paper-designs": paper_designs, "compare": compare, "certificates": certificates,
              "ultimate-bound": ultimate_bound, "ur5-certificate": ur5_certificate,
              "panda-certificate": panda_certificate,
              "families": families, "tests": tests}
    out = {}
    for name in names:
        if name in makers:
            out[name] = makers[name]()
        elif name == "paper-campaign" and campaign is not None:
            out[name] = paper_campaign(campaign)
    for name, file in inserts.items():
        out[name] = file.read_text().rstrip("\n") + "\n"
    return out


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--only", nargs="*", default=list(FAST), help=f"blocks to compute (default: {' '.join(FAST)})")
    parser.add_argument("--campaign", type=Path, help="a finished paper-campaign folder: also write paper-campaign")
    parser.add_argument("--campaign-block", action="append", default=[], metavar="NAME=DIR",
                        help="a finished campaign folder's table of best designs into block NAME")
    parser.add_argument("--insert", action="append", default=[], metavar="NAME=FILE",
                        help="put FILE's text (a benchmark's markdown table) into block NAME")
    parser.add_argument("--check", action="store_true", help="compare, do not write; exit 1 when a block differs")
    parser.add_argument("--readme", type=Path, default=README)
    args = parser.parse_args(argv)
    inserts = dict(item.split("=", 1) for item in args.insert)
    names = list(args.only) + (["paper-campaign"] if args.campaign else [])
    fresh = generate(names, args.campaign, {k: Path(v) for k, v in inserts.items()})
    for item in args.campaign_block:
        name, folder = item.split("=", 1)
        fresh[name] = paper_campaign(Path(folder))
    text = args.readme.read_text()
    current = blocks(text)
    missing = [name for name in fresh if name not in current]
    if missing:
        print(f"README has no block for {missing}", file=sys.stderr)
        return 1
    if args.check:
        differ = [name for name, body in fresh.items() if current[name] != body]
        for name in differ:
            print(f"README block {name!r} differs from what the code produces:\n--- README\n{current[name]}"
                  f"--- code\n{fresh[name]}", file=sys.stderr)
        return 1 if differ else 0
    for name, body in fresh.items():
        text = _marker(name).sub(lambda m: m.group(1) + body + m.group(3), text)
    args.readme.write_text(text)
    print(f"wrote {', '.join(fresh)} into {args.readme}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
