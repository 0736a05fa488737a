"""``gainbench export``: one design file's controller as a folder a robot's real-time loop can use.

The folder holds ``gainbench_controller.h`` and ``.c`` (design.controller_c), ``manifest.json``
and, for linear PD+, ``ros2_control_params.yaml`` (design.controller_manifest). Everything is
computed before anything is written, and each file replaces its old version in one step, so a
failed export leaves the folder as it was.
"""
from __future__ import annotations

import json
import os
from dataclasses import dataclass
from pathlib import Path

from ..sim.version import GAINBENCH_VERSION
from ..sim.errors import ConfigError, EnvironmentFault
from .certificate import certify
from .controller_c import HEADER_NAME, SOURCE_NAME, c_sources, controller_terms
from .controller_manifest import (MANIFEST_NAME, ROS2_HEADER, ROS2_PARAMS_NAME, CertificateSummary, certificate_summary,
                                  manifest, ros2_params)
from .files import Design, design_sha256, read_design

__all__ = ["ExportedController", "export_controller"]


@dataclass(frozen=True)
class ExportedController:
    """The files one export wrote, the design's hash and what the manifest says of its certificate."""

    folder: Path
    header: Path
    source: Path
    manifest: Path
    ros2_params: Path | None
    design_sha256: str
    certificate: CertificateSummary
    sample_rate: float  # Hz: the sampled design's rate, else 1 / dt of its continuous-time simulation
    sampled: bool


def _about(design: Design, design_file: str, sha256: str) -> list[str]:
    sampling = design.scenario.sampling
    rate = (f"sampled at {sampling.rate:g} Hz" if sampling is not None else
            f"continuous-time, simulated with RK4 steps of {design.scenario.dt:g} s")
    return [f"design {design.name} ({design.family.name}) from {design_file}",
            f"design sha256 {sha256}",
            f"exported by gainbench {GAINBENCH_VERSION}; designed {rate}",
            "units: s, rad, rad/s, rad/s^2, N m; arrays in the joint order of manifest.json"]


def _write(path: Path, text: str) -> None:
    """Replace ``path`` by ``text`` in one step (a partial file is never left under its name)."""
    tmp = path.with_name(path.name + ".tmp")
    try:
        tmp.write_text(text)
        os.replace(tmp, path)
    except OSError as exc:
        tmp.unlink(missing_ok=True)
        raise EnvironmentFault(f"cannot write {path}: {exc.strerror or exc}") from None


def _folder(out_dir: str | Path) -> Path:
    folder = Path(out_dir)
    if folder.exists() and not folder.is_dir():
        raise ConfigError("--out", "a folder to write the controller into (it is created if missing)", str(folder))
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise EnvironmentFault(f"cannot create the folder {folder}: {exc.strerror or exc}") from None
    return folder


def export_controller(design_file: str | Path, out_dir: str | Path, certificate: bool = True) -> ExportedController:
    """Export one design's controller: C99 sources, manifest and (linear PD+) ros2_control parameters.

    Parameters
    ----------
    design_file : str or Path
        The design file (TOML), as ``gainbench simulate`` reads it.
    out_dir : str or Path
        The folder to write into (created when missing; files of an earlier export are replaced).
    certificate : bool
        Whether to certify the design for the manifest (``gainbench certify``'s work, with the
        bounds store); False writes a manifest whose certificate says it was not computed.

    Returns
    -------
    ExportedController
        The files written and what the manifest states.

    Raises
    ------
    ConfigError
        A bad design file (naming file and key) or an ``out_dir`` that is a file.
    """
    design, data = read_design(design_file)
    sha256 = design_sha256(design, data)
    name = Path(design_file).name
    loop = design.closed_loop()
    scenario = loop.scenario
    rate = scenario.sampling.rate if scenario.sampling is not None else 1.0 / scenario.dt
    macros = {"GB_SAMPLE_RATE_HZ": repr(float(rate)), "GB_SATURATES": "1" if scenario.saturate else "0",
              "GB_DESIGN_SHA256": f'"{sha256}"', "GB_GAINBENCH_VERSION": f'"{GAINBENCH_VERSION}"'}
    sources = c_sources(controller_terms(loop, design.theta), _about(design, name, sha256), macros)
    try:
        spec = design.certificate_spec()
    except ConfigError as exc:
        raise exc.in_file(str(design_file)) from None
    interval = (spec.uncertainty.payload_min, spec.uncertainty.payload_max)
    cert = certify(design, spec) if certificate else None
    summary = certificate_summary(cert, interval, "" if certificate else "not computed (export --no-certificate)")
    params = ros2_params(design, sha256, rate)
    text = json.dumps(manifest(design, name, sha256, summary, params is not None), indent=2, allow_nan=False) + "\n"

    folder = _folder(out_dir)
    paths = {key: folder / file for key, file in (("header", HEADER_NAME), ("source", SOURCE_NAME),
                                                  ("manifest", MANIFEST_NAME), ("ros2", ROS2_PARAMS_NAME))}
    _write(paths["header"], sources.header)
    _write(paths["source"], sources.source)
    if params is not None:
        _write(paths["ros2"], params)
    elif paths["ros2"].is_file() and paths["ros2"].read_text(errors="replace").startswith(ROS2_HEADER):
        paths["ros2"].unlink()  # an earlier export's gains, which this design's controller is not
    _write(paths["manifest"], text)
    return ExportedController(folder, paths["header"], paths["source"], paths["manifest"],
                              paths["ros2"] if params is not None else None, sha256, summary, rate,
                              scenario.sampling is not None)
