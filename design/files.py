"""Design files: a robot, a trajectory, a scenario and a controller (family + gains) in TOML.

``gainbench simulate`` and ``gainbench certify`` read them; campaigns export their best
designs in the same format. The file is declared once, as the pydantic model ``DesignFile``
(its JSON Schema is ``design_schema()``); the model builds the frozen ``Design``.
"""
from __future__ import annotations

import hashlib
import json
import tomllib
from dataclasses import dataclass
from pathlib import Path
from typing import Annotated, Any, Mapping

import numpy as np
from pydantic import BeforeValidator, ConfigDict, Field, model_serializer
from pydantic.json_schema import SkipJsonSchema

from ..sim.closed_loop import ClosedLoop
from ..sim.config import RobotTable, ScenarioTable, TrajectoryTable
from ..sim.errors import ConfigError
from ..sim.input_files import UnreadableFile, read_regular_file
from ..sim.robot import RobotSpec
from ..sim.scenario import Scenario
from ..sim.schema import Label, NonNegative, Positive, Strict, check_length, json_schema, validate
from ..sim.trajectory import Trajectory, check_finite

from .budgets import MODEL_REFINE_CELLS, SDP_SOLVES, TRANSIENT_PIECE_STEPS
from .bound_types import BoundsMode, HalfWidths, Region, UncertaintySet
from .families import FAMILIES, GainFamily, GainVector, Parameter, domain_schema, get_family

__all__ = [
    "MIN_HALF_WIDTH", "REFINE_CELLS_MAX", "SDP_SOLVES_MAX", "TRANSIENT_STEPS_MAX", "TIME_BUDGET_REPLACED", "CertificateSpec", "CertificateTable", "parse_certificate", "family_parameters",
    "family_rules", "ControllerTable", "DesignFile", "design_schema", "Design", "MAX_FILE_BYTES", "read_text",
    "check_output_file", "parse_toml", "read_toml", "parse_design", "check_reference", "content", "read_design",
    "load_design", "design_sha256",
]

MIN_HALF_WIDTH = 1e-12
"""The narrowest operating region taken, rad or rad/s per joint: far below any sensor's
resolution, and above the widths whose 1/width^2 overflows in the SDP's containment constraints
(1e-200 divided by zero there)."""


@dataclass(frozen=True)
class CertificateSpec:
    """The [certificate] table: the uncertainty set, the operating region, the bounds mode and the
    work budgets (counts, never seconds: the same certificate on every machine)."""

    uncertainty: UncertaintySet
    region: Region
    mode: str = "paper"
    kd_margin: float = 0.0  # require k_d1 > delta_C + kd_margin (N m s/rad)
    tolerance: float = 0.01  # refine each model bound to within this of its sampled value (relative)
    refine_cells: int = MODEL_REFINE_CELLS  # cells per refined model bound (design.refine)
    sdp_solves: int = SDP_SOLVES  # SDP solves of the ultimate bound at most (design.ultimate)
    transient_steps: int = TRANSIENT_PIECE_STEPS  # piece-steps of the validated transient at most (design.transient)


REFINE_CELLS_MAX = 100_000_000
"""The most cells per refined bound a file may ask for (hours of work on a 6-joint arm)."""
SDP_SOLVES_MAX = 100_000
TRANSIENT_STEPS_MAX = 10**8
"""The most SDP solves of the ultimate bound a file may ask for."""
TIME_BUDGET_REPLACED = ("certificate.refine_cells in its place (time_budget is replaced by refine_cells: cells per "
                        "refined bound; the work, not the seconds, is budgeted)")


def _removed_time_budget(value: Any) -> None:
    """Refuse the removed key ``time_budget``, naming its successor."""
    raise ValueError(TIME_BUDGET_REPLACED)


class CertificateTable(Strict):
    """[certificate]: what Theorem 1 is checked against."""

    payload_min: NonNegative | None = Field(None, description="kg (default: the smaller of the scenario's payloads)")
    payload_max: NonNegative | None = Field(None, description="kg (default: the larger of the scenario's payloads)")
    error_bound: HalfWidths = Field(description="rad, |q~_i| on the operating region, per joint")
    velocity_error_bound: HalfWidths = Field(description="rad/s, |q~'_i| on the operating region, per joint")
    bounds: BoundsMode = Field("paper", description="paper: the paper's recipe; tight: as close to the suprema as guaranteed")
    kd_margin: NonNegative = Field(0.0, description="require k_d1 > delta_C + kd_margin, N m s/rad")
    tolerance: Positive = Field(0.01, description="refine every model bound (m1, m2, k_C, delta_M, delta_g) until it "
                                                  "is within this fraction of its sampled value")
    refine_cells: Annotated[int, Field(ge=0, le=REFINE_CELLS_MAX)] = Field(
        MODEL_REFINE_CELLS, description="cells per refined model bound (a count of work, not seconds: the same bound "
                                        "on every machine; guaranteed whatever it is, only looser when it runs out; "
                                        "0: the first cells only)")
    sdp_solves: Annotated[int, Field(ge=0, le=SDP_SOLVES_MAX)] = Field(
        SDP_SOLVES, description="SDP solves of the ultimate bound at most (a count of work, not seconds; what was "
                                "proved when they run out is the result)")
    transient_steps: Annotated[int, Field(ge=0, le=TRANSIENT_STEPS_MAX)] | None = Field(
        None, description="piece-steps of the validated transient at most (one payload piece advanced one step is "
                          "one; a count of work, not seconds; 0: no transient; default "
                          f"{TRANSIENT_PIECE_STEPS})")
    time_budget: SkipJsonSchema[Annotated[None, BeforeValidator(_removed_time_budget)]] = None

    @model_serializer(mode="wrap")
    def _without_absent_transient(self, handler):
        """A table without ``transient_steps`` means what it meant before the key existed: its hash stays."""
        data = handler(self)
        if self.transient_steps is None and isinstance(data, dict):
            data.pop("transient_steps", None)
        return data

    def build(self, scenario: Scenario, n: int) -> CertificateSpec:
        """The spec for an n-joint robot; the payload interval defaults to actual..nominal."""
        low = min(scenario.payload, scenario.payload_nominal)
        high = max(scenario.payload, scenario.payload_nominal)
        uncertainty = UncertaintySet(low if self.payload_min is None else self.payload_min,
                                     high if self.payload_max is None else self.payload_max, scenario.payload_nominal)
        for key in ("error_bound", "velocity_error_bound"):
            widths = getattr(self, key)
            check_length(f"certificate.{key}", widths, n)
            for i, width in enumerate(widths):
                if width < MIN_HALF_WIDTH:
                    raise ConfigError(f"certificate.{key}[{i + 1}]", f"a half-width of at least {MIN_HALF_WIDTH:g}",
                                      width)
        if not uncertainty.payload_min <= scenario.payload <= uncertainty.payload_max:
            raise ConfigError("certificate.payload_max", f"an interval containing the actual payload {scenario.payload}",
                              [uncertainty.payload_min, uncertainty.payload_max])
        return CertificateSpec(uncertainty, Region(tuple(self.error_bound), tuple(self.velocity_error_bound)),
                               self.bounds, self.kd_margin, self.tolerance, self.refine_cells, self.sdp_solves,
                               TRANSIENT_PIECE_STEPS if self.transient_steps is None else self.transient_steps)


def parse_certificate(data: Mapping[str, Any] | None, scenario: Scenario, n: int) -> CertificateSpec:
    """Read a [certificate] table (as parsed from TOML) for a scenario of an n-joint robot.

    Parameters
    ----------
    data : mapping or None
        The [certificate] table; None (no table) is a ConfigError.
    scenario : Scenario
        The design's scenario: its payloads (kg) are the default payload interval.
    n : int
        Number of joints.

    Returns
    -------
    CertificateSpec
        The validated uncertainty set, operating region (rad, rad/s) and bounds mode.
    """
    if data is None:
        raise ConfigError("certificate", "a [certificate] table with error_bound and velocity_error_bound "
                          "(the operating region) to certify against")
    return validate(CertificateTable, data, "certificate").build(scenario, n)


def family_parameters() -> dict[str, tuple[Parameter, ...]]:
    """The parameters of every registered family, for the JSON Schema's per-family hints (keys
    do not depend on the number of joints; a family that cannot be built for two is left out).

    Returns
    -------
    dict
        Family name -> its ``Parameter`` records, in name order.
    """
    out = {}
    for name, factory in sorted(FAMILIES.items()):
        try:
            out[name] = factory(2).parameters
        except Exception:  # noqa: BLE001 - a user family: only its hints are lost
            continue
    return out


def _parameter_schema(p: Parameter, value: dict) -> dict:
    """The ``value`` schema (an array of numbers) of one parameter, its items limited to the
    parameter's domain (a positive offset, a non-negative gain) and the domain in its words."""
    words = {"positive": "positive", "non-negative": "non-negative"}.get(p.domain)
    description = ", ".join(part for part in (p.doc, p.unit, words) if part)
    return {**value, "items": {**value["items"], **domain_schema(p.domain)}, "description": description}


def family_rules(name_key: str, table_key: str, value: Any, required: bool) -> list[dict]:
    """JSON Schema ``if``/``then`` rules: when ``name_key`` names a registered family, the table
    ``table_key`` takes exactly that family's parameter keys, each a ``value`` schema whose
    numbers lie in the parameter's domain.

    Parameters
    ----------
    name_key : str
        The property holding the family name (``"family"``).
    table_key : str
        The property holding the parameters (``"gains"``).
    value : dict
        The schema of one parameter's value (an array schema with ``items``).
    required : bool
        Whether every parameter of the family must be given.

    Returns
    -------
    list of dict
        One ``{"if": ..., "then": ...}`` rule per registered family.
    """
    rules = []
    for name, parameters in family_parameters().items():
        table = {"type": "object", "additionalProperties": False,
                 "properties": {p.key: _parameter_schema(p, value) for p in parameters}}
        if required:
            table["required"] = [p.key for p in parameters]
        rules.append({"if": {"properties": {name_key: {"const": name}}, "required": [name_key]},
                      "then": {"properties": {table_key: table}}})
    return rules


def _gains_by_family(schema: dict[str, Any]) -> None:
    schema["properties"]["family"]["examples"] = sorted(FAMILIES)
    schema["allOf"] = family_rules("family", "gains", {"type": "array", "items": {"type": "number"}}, required=True)


class ControllerTable(Strict):
    """[controller]: a gain family and its parameters ([controller.gains])."""

    model_config = ConfigDict(json_schema_extra=_gains_by_family)

    family: str = Field(description="a registered gain family (design.families.register_family adds one)")
    gains: dict[str, GainVector] = Field(description="the family's parameters, lists with one value per joint "
                                                     "(per pair of joints for couplings)")


class DesignFile(Strict):
    """A design file: one controller on one robot, trajectory and scenario."""

    schema_: str | None = Field(None, alias="$schema", title="$schema", description="a JSON Schema for editors; ignored")
    name: Label = Field("design", description="shown in tables and reports (1 to 100 printable characters)")
    description: str = ""
    robot: RobotTable
    trajectory: TrajectoryTable
    scenario: ScenarioTable = ScenarioTable()
    controller: ControllerTable
    certificate: CertificateTable | None = None


def design_schema() -> dict[str, Any]:
    """The JSON Schema of design files (``gainbench schema design``).

    Returns
    -------
    dict
        The JSON Schema of ``DesignFile``, with per-family rules for the gains.
    """
    return json_schema(DesignFile)


@dataclass(frozen=True)
class Design:
    """Everything needed to simulate (and certify) one controller on one robot."""

    name: str
    robot: RobotSpec
    trajectory: Trajectory
    scenario: Scenario
    family: GainFamily
    theta: np.ndarray
    description: str = ""
    extra: Mapping[str, Any] | None = None  # tables other packages read (e.g. [certificate])

    def closed_loop(self, scenario: Scenario | None = None) -> ClosedLoop:
        return ClosedLoop(self.robot, self.trajectory, self.family, scenario or self.scenario)

    def certificate_spec(self) -> CertificateSpec:
        return parse_certificate((self.extra or {}).get("certificate"), self.scenario, self.robot.n)


MAX_FILE_BYTES = 16 * 2**20
"""The largest design or campaign file read (16 MiB): a TOML file of a workbench is a few KB, and a
device or a wrong file named by mistake must not be read without end."""


def read_text(path: str | Path) -> str:
    """The text of a TOML file: readable, at most MAX_FILE_BYTES, UTF-8 (a byte-order mark is
    allowed); anything else is a ConfigError naming the file.

    Parameters
    ----------
    path : str or Path
        The file to read.

    Returns
    -------
    str
        The decoded text.
    """
    path = Path(path)
    try:
        raw = read_regular_file(path, MAX_FILE_BYTES)
    except UnreadableFile as exc:
        raise ConfigError("(file)", "a readable TOML file", str(exc), file=str(path)) from None
    if len(raw) > MAX_FILE_BYTES:
        raise ConfigError("(file)", f"a TOML file of at most {MAX_FILE_BYTES // 2**20} MiB", "a larger file",
                          file=str(path))
    try:
        return raw.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        line = raw.count(b"\n", 0, exc.start) + 1
        raise ConfigError("(encoding)", "UTF-8 text (TOML files are UTF-8)",
                          f"byte 0x{raw[exc.start]:02x} on line {line}, not UTF-8", file=str(path)) from None


def check_output_file(path: str | Path, option: str, kind: str) -> Path:
    """Refuse an output file path (``option`` names where it came from, ``kind`` what is written:
    PDF, PNG) that names a directory or lies in a folder that does not exist, before any work.

    Parameters
    ----------
    path : str or Path
        The file to be written.
    option : str
        Where the path came from (a command-line option), for the error message.
    kind : str
        What is written (``"PDF"``, ``"PNG"``), for the error message.

    Returns
    -------
    Path
        ``path`` as a Path, unchanged.
    """
    path = Path(path)
    if path.is_dir():
        raise ConfigError(option, f"a {kind} file to write, not a directory", str(path))
    if not path.parent.is_dir():
        raise ConfigError(option, f"a {kind} file in an existing folder ({path.parent} is not one)", str(path))
    return path


def parse_toml(text: str, path: str | Path) -> dict:
    """Parse TOML text read from ``path``; malformed (or absurdly nested) TOML is a ConfigError.

    Parameters
    ----------
    text : str
        The TOML text.
    path : str or Path
        The file it was read from, named in errors.

    Returns
    -------
    dict
        The parsed tables.
    """
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError("(syntax)", "valid TOML", str(exc), file=str(path)) from None
    except RecursionError:
        raise ConfigError("(syntax)", "valid TOML with arrays and tables nested a few levels deep",
                          "nesting too deep to read", file=str(path)) from None


def read_toml(path: str | Path) -> dict:
    """Parse a TOML file; a missing, unreadable, non-UTF-8 or malformed file is a ConfigError naming it.

    Parameters
    ----------
    path : str or Path
        The file to read.

    Returns
    -------
    dict
        The parsed tables.
    """
    return parse_toml(read_text(path), path)


def parse_design(data: Mapping[str, Any], folder: Path | None = None) -> Design:
    """Build a Design from parsed TOML; errors name the key path. ``folder``: where a relative
    ``robot.urdf`` lies (the design file's folder).

    Parameters
    ----------
    data : mapping
        The parsed design file.
    folder : Path or None
        Where a relative ``robot.urdf`` lies (the design file's folder); None for the working folder.

    Returns
    -------
    Design
        The validated design (its [certificate] table, if any, validated too).
    """
    return _build_design(validate(DesignFile, data), data, folder)


def _build_design(spec: DesignFile, data: Mapping[str, Any], folder: Path | None = None) -> Design:
    robot = spec.robot.build(folder)
    trajectory = spec.trajectory.build()
    scenario = spec.scenario.build(robot.n, robot)  # a URDF arm's effort limits are the default limits
    family = get_family(spec.controller.family, robot.n)
    theta = family.theta(spec.controller.gains)
    extra = {"certificate": data["certificate"]} if spec.certificate is not None else {}
    design = Design(spec.name, robot, trajectory, scenario, family, theta, spec.description, extra)
    design.closed_loop()  # cross-checks joint counts and the payload mount
    check_reference(trajectory, scenario)
    if spec.certificate is not None:
        design.certificate_spec()  # validate it now, with everything else
    return design


def check_reference(trajectory: Trajectory, scenario: Scenario, where: str = "trajectory") -> None:
    """Refuse a reference that is not finite (or beyond MAGNITUDE) on the grid the scenario
    simulates: a pole, a log of a negative number, an overflow anywhere in [0, horizon].

    Parameters
    ----------
    trajectory : Trajectory
        The reference q_d(t) (rad).
    scenario : Scenario
        Gives the horizon (steps x plant_dt, s) and the grid step plant_dt (s).
    where : str
        The key path named in the error.
    """
    check_finite(trajectory, scenario.steps * scenario.plant_dt, scenario.plant_dt, where)


def content(model: Strict) -> dict[str, Any]:
    """A validated file as plain data, every default filled in and the editor-only ``$schema``
    left out: what the file means, not how it is written (comments, order, spelling of numbers).

    Parameters
    ----------
    model : Strict
        A validated file model (``DesignFile`` or a campaign file's model).

    Returns
    -------
    dict
        Its JSON-compatible data, by alias, without ``$schema``.
    """
    return model.model_dump(mode="json", by_alias=True, exclude={"schema_"})


def read_design(path: str | Path) -> tuple[Design, dict[str, Any]]:
    """Read and validate a design file: the Design and its ``content`` (for hashing a campaign
    by what its baseline files mean).

    Parameters
    ----------
    path : str or Path
        The design file.

    Returns
    -------
    tuple of (Design, dict)
        The design and the file's ``content``.
    """
    data = read_toml(path)
    try:
        spec = validate(DesignFile, data)
        return _build_design(spec, data, Path(path).parent), content(spec)
    except ConfigError as exc:
        raise exc.in_file(str(path)) from None


def design_sha256(design: Design, data: Mapping[str, Any]) -> str:
    """The SHA-256 that names a design by what it means: its file's ``content`` (every default
    filled in, comments and spelling left out) and, for an arm read from a robot file, that
    model's own fingerprint (the file a design names can change under it).

    Parameters
    ----------
    design : Design
        The design (its robot's ``fingerprint``, when it has one).
    data : Mapping
        The design file's ``content`` (``read_design``).

    Returns
    -------
    str
        64 hexadecimal digits.
    """
    meaning = {"design": dict(data)}
    if hasattr(design.robot, "fingerprint"):
        meaning["robot_model_sha256"] = design.robot.fingerprint()
    text = json.dumps(meaning, sort_keys=True, separators=(",", ":"), allow_nan=False)
    return hashlib.sha256(text.encode()).hexdigest()


def load_design(path: str | Path) -> Design:
    """Read and validate a design file.

    Parameters
    ----------
    path : str or Path
        The design file (TOML).

    Returns
    -------
    Design
        The validated design; errors are ConfigErrors naming the file and key.
    """
    return read_design(path)[0]
