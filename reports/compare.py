"""`gainbench compare`: any designs side by side on the first design's scenario."""
from __future__ import annotations

import tomllib
from pathlib import Path
from typing import TYPE_CHECKING, Sequence

from ..design.files import Design, check_output_file, load_design
from ..optimize.results import exported_certificates
from ..sim.errors import ConfigError, EnvironmentFault

from .analysis import DesignView, Views, comparison_cells, comparison_rows

__all__ = ["STUDY_TABLES", "compare_designs", "compare_views", "design_roles", "comparison_pages"]

if TYPE_CHECKING:  # the PDF's modules (matplotlib) load only when a PDF is asked for
    from .layout import Page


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
        The comparison rows, one per design (see ``analysis.comparison_rows``).
    pdf : Path or None
        The PDF written, or None.
    """
    if output is not None:
        check_output_file(output, "-o", "PDF")
    views, first = compare_views(paths)
    rows = comparison_rows(views)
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
        The table's pages, then Figure 1 and the robustness page.
    """
    from .figures import figure1, robustness_figure, role_colours, sdp_bounds
    from .layout import plot_page, table_pages

    limits = first.scenario.torque_limits
    colours = role_colours([(v.label, v.family.name, role) for v, role in zip(views, design_roles(paths, views))])
    columns, cells = comparison_cells(rows, family=True)
    notes = [f"all designs simulated on the scenario of {paths[0]} (payload {first.scenario.payload} kg, "
             f"nominal {first.scenario.payload_nominal} kg, horizon {first.scenario.horizon} s)",
             "files: " + ", ".join(paths)]
    return [
        *table_pages("comparison", "Design comparison", columns, cells, notes=notes),
        *plot_page("figure1", figure1([(v.label, v.series) for v in views], limits, colours,
                                      sdp_bounds=sdp_bounds(views))),
        *plot_page("robustness", robustness_figure(views, limits, colours)),
    ]
