"""`gainbench compare`: any designs side by side on the first design's scenario."""
from __future__ import annotations

import tomllib
from dataclasses import asdict
from pathlib import Path
from typing import TYPE_CHECKING, Sequence

from ..design.files import Design, check_output_file, load_design
from ..optimize.results import exported_certificates
from ..optimize.tradeoffs import Axis, FamilyTradeoffs, Standing, axis_rows, compare_standings, tradeoff_lines
from ..sim.errors import ConfigError, EnvironmentFault

from .analysis import (DesignView, Views, comparison_cells, comparison_rows, format_table, motion_limit_cells,
                       motion_limit_notes)

__all__ = ["COLUMNS", "STUDY_TABLES", "compare_designs", "compare_views", "design_roles", "comparison_pages",
           "row_standing", "against_first", "comparison_text"]

if TYPE_CHECKING:  # the PDF's modules (matplotlib) load only when a PDF is asked for
    from .layout import Page


COLUMNS = ("axis", "design", "first design", "the design is")
"""The columns of a design against the first one (``tradeoffs.axis_rows``)."""

STUDY_TABLES = ("robot", "trajectory", "scenario", "certificate")
"""The tables of a design file that make its study (what a campaign's exported file repeats)."""


def compare_designs(paths: Sequence[str | Path], output: str | Path | None = None) -> tuple[list[dict], Path | None]:
    """Simulate (and certify, where the first file has a [certificate] table) every design on the
    scenario of the first, a campaign's exported design reading the certificate its campaign
    stored when the study is the same (else certified here); returns the comparison rows and the PDF written (if asked for). A PDF
    path that cannot be a file is refused before any work.

    Parameters
    ----------
    paths : sequence of str or Path
        The design files; the first one's robot, trajectory, scenario and certificate are used.
    output : str or Path or None
        The PDF to write, or None for none.

    Returns
    -------
    rows : list of dict
        The comparison rows, one per design (see ``analysis.comparison_rows``), each with the
        design against the first on every axis (``against_first``).
    pdf : Path or None
        The PDF written, or None.
    """
    if output is not None:
        check_output_file(output, "-o", "PDF")
    views, first = compare_views(paths)
    rows = against_first(comparison_rows(views), first.scenario.torque_limits)
    pdf = None
    if output is not None:
        pdf = _write_pdf(views, rows, first, Path(output), [str(p) for p in paths])
    return rows, pdf


def compare_views(paths: Sequence[str | Path]) -> tuple[list[DesignView], Design]:
    """The DesignViews of the files on the first file's scenario, and the first design.

    Parameters
    ----------
    paths : sequence of str or Path
        The design files (at least one, all of the same robot).

    Returns
    -------
    views : list of DesignView
        One view per file, labelled by the design's name (the file's stem if the name repeats).
    first : Design
        The first file's design.
    """
    if len(paths) < 1:
        raise ConfigError("FILES", "at least one design file")
    designs = [load_design(p) for p in paths]
    first = designs[0]
    for path, d in zip(paths[1:], designs[1:]):
        if d.robot != first.robot:
            raise ConfigError("robot", f"the same robot as {paths[0]} ({first.robot.name}) to compare on one scenario",
                              d.robot.name, file=str(path))
    spec = first.certificate_spec() if (first.extra or {}).get("certificate") is not None else None
    views_builder = Views(first.robot, first.trajectory, first.scenario, spec, modes=(spec.mode,) if spec else ())
    labels = _labels(designs, paths)
    tables = _study_tables(paths[0]) if spec is not None else {}
    return [views_builder.view(label, d.family, d.theta, stored=exported_certificates(p, d, tables) if spec else None)
            for label, d, p in zip(labels, designs, paths)], first


def row_standing(row: dict) -> Standing:
    """A comparison row (``analysis.comparison_rows``) as a Standing: its ISE as the objective.

    Parameters
    ----------
    row : dict
        One design's comparison row.

    Returns
    -------
    Standing
        The design on every axis (no certificate claims when it was not certified).
    """
    return Standing(row["ise"], tuple(row["tail_max_error"]), tuple(row["peak_torque"]), row.get("verdict"),
                    row.get("mu"), row.get("r"), row.get("ultimate_bound"),
                    bool((row.get("transient") or {}).get("proved")))


def against_first(rows: list[dict], limits: Sequence[float] | None) -> list[dict]:
    """The rows, every one after the first with ``against``: that design against the first on
    every axis (``tradeoffs.compare_standings``, ISE as the objective), for the JSON and the table.

    Parameters
    ----------
    rows : list of dict
        The comparison rows, the reference design first.
    limits : sequence of float or None
        The torque limits of the scenario they ran on, N m.

    Returns
    -------
    list of dict
        The same rows, each with ``against``: None for the first, else {"design": the first's
        name, "axes": [{name, best, baseline, verdict, words, certified}], "worse": [axis names]}.
    """
    out = []
    for i, row in enumerate(rows):
        against = None
        if i > 0:
            axes = compare_standings(row_standing(row), row_standing(rows[0]), limits, objective="ISE")
            against = {"design": rows[0]["design"], "axes": [asdict(a) for a in axes],
                       "worse": [a.name for a in axes if a.worse]}
        out.append({**row, "against": against})
    return out


def _tradeoffs(row: dict) -> FamilyTradeoffs:
    against = row["against"]
    return FamilyTradeoffs(row["family"], row["design"], against["design"],
                           tuple(Axis(**axis) for axis in against["axes"]))


def comparison_text(rows: list[dict]) -> str:
    """The comparison for the terminal: the table (``analysis.format_table``), then every design
    after the first against the first on every axis, the axes where it is worse flagged.

    Parameters
    ----------
    rows : list of dict
        The rows ``compare_designs`` returns.

    Returns
    -------
    str
        The text.
    """
    lines = [format_table(rows)]
    for row in rows:
        if row.get("against"):
            lines += ["", *tradeoff_lines(_tradeoffs(row), "", COLUMNS, warnings=False)]
    return "\n".join(lines)


def _study_tables(path: str | Path) -> dict:
    """The robot, trajectory, scenario and certificate tables of a design file (already read
    once by ``load_design``): the study a campaign's stored certificates must be of to be used."""
    data = tomllib.loads(Path(path).read_text())
    return {key: data[key] for key in STUDY_TABLES if key in data}


def _labels(designs, paths) -> list[str]:
    labels, seen = [], set()
    for d, p in zip(designs, paths):
        label = d.name if d.name not in seen else Path(p).stem
        seen.add(label)
        labels.append(label)
    return labels


def design_roles(paths: Sequence[str | Path], views: Sequence[DesignView]) -> list[str]:
    """The colour role of each design file (``figures.role_colours``): "best" for a campaign's
    exported best design (its description as ``optimize.export.write_design`` writes it: "best
    <family> design of campaign ..."), "baseline" for any other file, so a design has the colour
    it has in its campaign's report.

    Parameters
    ----------
    paths : sequence of str or Path
        The design files, in the order of ``views``.
    views : sequence of DesignView
        Their views (each with its ``family``).

    Returns
    -------
    list of str
        One role per file.
    """
    roles = []
    for path, view in zip(paths, views):
        try:
            description = str(tomllib.loads(Path(path).read_text()).get("description", ""))
        except (OSError, UnicodeDecodeError, tomllib.TOMLDecodeError):
            description = ""
        roles.append("best" if description.startswith(f"best {view.family.name} design of campaign ") else "baseline")
    return roles


def _write_pdf(views: list[DesignView], rows: list[dict], first: Design, output: Path, paths: list[str]) -> Path:
    from .campaign_report import write_pdf

    try:
        return write_pdf(comparison_pages(views, rows, first, paths), output,
                         {"Title": "gainbench comparison", "Author": "gainbench"})
    except OSError as exc:  # the machine (a full disk, a read-only folder), not the input
        raise EnvironmentFault(f"cannot write {output}: {exc.strerror or exc}") from None


def comparison_pages(views: list[DesignView], rows: list[dict], first: Design, paths: Sequence[str]) -> list[Page]:
    """The comparison table, Figure 1 overlaid and the payload sweep, one colour per design.

    Parameters
    ----------
    views : list of DesignView
        The designs compared.
    rows : list of dict
        Their comparison rows.
    first : Design
        The design whose scenario they were simulated on (its torque limits, N m, are drawn).
    paths : sequence of str
        The design files, named in the table's notes.

    Returns
    -------
    list of Page
        The table's pages, then Figure 1, the robustness page and the validated transients' tubes.
    """
    from .figures import figure1, robustness_figure, role_colours, sdp_bounds
    from .layout import LANDSCAPE, Flow, plot_page
    from .tube import transient_pages

    limits = first.scenario.torque_limits
    colours = role_colours([(v.label, v.family.name, role) for v, role in zip(views, design_roles(paths, views))])
    columns, cells = comparison_cells(rows, family=True)
    notes = [f"all designs simulated on the scenario of {paths[0]} (payload {first.scenario.payload} kg, "
             f"nominal {first.scenario.payload_nominal} kg, horizon {first.scenario.horizon} s)",
             "files: " + ", ".join(paths)]
    flow = Flow("comparison", "Design comparison", LANDSCAPE)
    flow.table(columns, cells, keep_with=sum(flow.height_of(n, gap=4.0) for n in notes))
    for note in notes:
        flow.text(note, gap=4.0)
    limits_table = motion_limit_cells(views)
    if limits_table is not None:
        limit_notes = motion_limit_notes(views)
        flow.heading("Limits beyond torque")
        flow.table(*limits_table, keep_with=sum(flow.height_of(n, gap=4.0) for n in limit_notes))
        for note in limit_notes:
            flow.text(note, gap=4.0)
    versus = [[row["design"], *cells] for row in rows if row.get("against") for cells in axis_rows(_tradeoffs(row))]
    if versus:
        legend = ("Lower is better on every axis but mu (higher) and the verdict (proved > conditional > failed); tail "
                  "error: the largest joint's; peak torque: the largest share of a joint's limit; SDP bound: joint by "
                  f"joint, the worst joint's change shown; WORSE: the design is worse than {rows[0]['design']} there.")
        flow.heading(f"Every design against {rows[0]['design']}, every axis")
        flow.table(["design", COLUMNS[0], "value", rows[0]["design"], COLUMNS[3]], versus,
                   keep_with=flow.height_of(legend, gap=4.0))
        flow.text(legend, gap=4.0)
    return [
        *flow.pages,
        *plot_page("figure1", figure1([(v.label, v.series) for v in views], limits, colours,
                                      sdp_bounds=sdp_bounds(views))),
        *plot_page("robustness", robustness_figure(views, limits, colours)),
        *transient_pages(views),
    ]
