"""Campaign files: a study, gain families with search bounds and hardware caps, an objective,
an optimiser, a budget, seeds and an output folder. Validated completely before any work.

The file is declared once, as the pydantic model ``CampaignFile`` (its JSON Schema is
``campaign_schema()``); ``parse_campaign`` builds the frozen ``Campaign`` from it.
"""
from __future__ import annotations

import hashlib
import json
import math
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Annotated, Any, Literal, Mapping, Optional, Union, get_args

import numpy as np
from pydantic import AfterValidator, ConfigDict, Field, Tag, create_model, model_serializer

from ..design.files import (CertificateSpec, CertificateTable, Design, check_reference, content, family_rules,
                            parse_toml, read_design, read_text)
from ..design.certificate import Requirement
from ..design.families import FAMILIES, GainFamily, Parameter, get_family
from ..sim.closed_loop import ClosedLoop
from ..sim.config import MOTION_LIMIT_KEYS, RobotTable, ScenarioTable, TrajectoryTable
from ..sim.errors import ConfigError, shorten
from ..sim.robot import Mass, RobotSpec
from ..sim.scenario import Scenario
from ..sim.schema import (Count, Label, NonNegative, Pair, Positive, Seed, Strict, check_length, distinct, json_schema,
                          removable, tagged, unknown_key, validate)
from ..sim.trajectory import Trajectory

ObjectiveKind = Literal["ise", "iae", "itae", "tail", "weighted"]
RobustKind = Literal["none", "worst", "mean"]
OBJECTIVES = get_args(ObjectiveKind)
ROBUST = get_args(RobustKind)
OPTIMIZERS = ("cmaes", "de")


@dataclass(frozen=True)
class Study:
    """The robot, reference, scenario and certificate set-up every candidate is judged on."""

    robot: RobotSpec
    trajectory: Trajectory
    scenario: Scenario
    certificate: CertificateSpec
    tables: Mapping[str, Any]  # the raw TOML tables, for exported design files

    def design(self, family: GainFamily, theta, name: str = "candidate") -> Design:
        """One candidate of this study as a Design (what ``certify`` and the simulator take)."""
        return Design(name, self.robot, self.trajectory, self.scenario, family, np.asarray(theta, float),
                      extra={"certificate": self.tables.get("certificate")})


@dataclass(frozen=True)
class Objective:
    """What to minimise: a metric (or a weighted sum), at the scenario's payload or over several
    payloads and measurement-noise seeds (worst case or mean)."""

    kind: str = "ise"
    weights: Mapping[str, float] = field(default_factory=dict)
    robust: str = "none"
    payloads: tuple[float, ...] = ()
    noise_seeds: tuple[int, ...] = ()


@dataclass(frozen=True)
class Pareto:
    """An epsilon-constraint sweep: the search rerun with the torque limits scaled by each factor."""

    scales: tuple[float, ...]
    budget: int
    seed: int

    def variant(self, scale: float) -> str:
        return f"pareto {scale:g}"


def pareto_envelope(points: list[tuple[float, object]]) -> list[tuple[float, object]]:
    """The non-dominated front of (limit factor, best record) points: a design found under
    tighter limits also meets looser ones, so each point keeps the best record at or below its
    factor.

    Parameters
    ----------
    points : list of tuple
        (limit factor, best record or None) per point of the sweep.

    Returns
    -------
    list of tuple
        (limit factor, best record at or below it, or None), by increasing factor.
    """
    out, best = [], None
    for scale, record in sorted(points, key=lambda p: p[0]):
        if record is not None and (best is None or record.objective < best.objective):
            best = record
        out.append((scale, best))
    return out


@dataclass(frozen=True)
class Check:
    """A scenario the best designs (and the baselines) are re-evaluated on after the search.

    ``swept_rate`` is the control rate (Hz) of a [sweep] point, None for a [[check]] table.
    """

    name: str
    scenario: Scenario
    swept_rate: float | None = None

    @property
    def rate(self) -> float | None:
        """The controller's sampling rate in Hz, None for continuous control."""
        return None if self.scenario.sampling is None else self.scenario.sampling.rate


@dataclass(frozen=True)
class FamilySearch:
    """One family to search: the unit cube maps to [lower, upper] (log-scaled where flagged)."""

    family: GainFamily
    lower: np.ndarray
    upper: np.ndarray
    log_scale: np.ndarray
    kp_cap: tuple[float, ...] | None
    kd_cap: tuple[float, ...] | None
    baseline: Design | None = None
    requirement: Requirement = Requirement()  # the explicit part of [family.require]
    at_least_baseline: bool = False  # and at least the baseline's own certificate (resolved by the campaign)
    baseline_content: Mapping[str, Any] | None = None  # the baseline file as validated data (for the hash)
    baseline_file: str | None = None  # the baseline's file name as the campaign names it (read or not)

    @property
    def name(self) -> str:
        return self.family.name

    @property
    def dim(self) -> int:
        return self.lower.size

    def decode(self, unit: np.ndarray) -> np.ndarray:
        """Unit-cube points (rows) to parameter vectors."""
        u = np.clip(np.atleast_2d(unit), 0.0, 1.0)
        linear = self.lower + u * (self.upper - self.lower)
        with np.errstate(divide="ignore", invalid="ignore"):
            logs = np.exp(np.log(self.lower) + u * (np.log(self.upper) - np.log(self.lower)))
        return np.where(self.log_scale, logs, linear)

    def encode(self, theta: np.ndarray) -> np.ndarray:
        theta = np.atleast_2d(np.asarray(theta, float))
        span = np.where(self.upper > self.lower, self.upper - self.lower, 1.0)
        linear = (theta - self.lower) / span
        with np.errstate(divide="ignore", invalid="ignore"):
            logs = (np.log(theta) - np.log(self.lower)) / np.where(self.upper > self.lower,
                                                                   np.log(self.upper) - np.log(self.lower), 1.0)
        return np.clip(np.where(self.log_scale, logs, linear), 0.0, 1.0)


@dataclass(frozen=True)
class OptimizerSpec:
    """[optimizer]: which optimiser searches the unit cube of each family's parameters, and its settings."""

    name: str = "cmaes"
    popsize: int = 16
    sigma0: float = 0.25  # CMA-ES step size in the unit cube
    restarts: int = 3  # CMA-ES IPOP restarts (population doubles each time)
    refine: str = "local"  # CMA-ES: "local" ends with a pattern search from the run's best, "none" does not
    mutation: tuple[float, float] = (0.5, 1.0)  # DE
    recombination: float = 0.7  # DE


@dataclass(frozen=True)
class Campaign:
    """A validated campaign: the study, its objective, the families to search, the optimiser, the
    budget and seeds, the checks and the Pareto sweep, and the file it was read from."""

    name: str
    description: str
    study: Study
    objective: Objective
    optimizer: OptimizerSpec
    families: tuple[FamilySearch, ...]
    budget: int
    seeds: tuple[int, ...]
    output: Path
    text: str
    file: Path
    checks: tuple[Check, ...] = ()
    pareto: Pareto | None = None
    canonical: str = ""  # the validated file as canonical JSON, baselines by content (``canonical_json``)
    cache_dir: Path | None = None  # where this machine keeps compiled simulators: not what the campaign means

    def study_for(self, torque_scale: float = 1.0) -> Study:
        """The study of a run: a Pareto point scales the torque limits by ``torque_scale``."""
        scale = float(torque_scale)
        if scale == 1.0:
            return self.study
        sc = self.study.scenario
        return replace(self.study, scenario=replace(sc, torque_limits=tuple(l * scale for l in sc.torque_limits)))

    @property
    def config_hash(self) -> str:
        """What the campaign means, hashed: the validated file with every default filled in and each
        baseline design by its content, so editing a comment, reordering keys or writing 1.0 as
        1 keeps the hash (and ``--resume`` works), while any change of a value or of a baseline
        file's content changes it. The store compares it on resume."""
        return hashlib.sha256((self.canonical or self.text).encode()).hexdigest()

    def family(self, name: str) -> FamilySearch:
        return next(f for f in self.families if f.name == name)


# ----- the campaign file -----------------------------------------------------------------------

def _folder_name(value: str) -> str:
    if not 1 <= len(value) <= 100 or value in (".", "..") or "/" in value or "\\" in value or not value.isprintable():
        raise ValueError("a name of 1 to 100 printable characters without / or \\ (it names the default output folder)")
    return value


def _path_text(value: str) -> str:
    if not 1 <= len(value) <= 4096 or not value.isprintable():
        raise ValueError("a path of 1 to 4096 printable characters")
    return value


def _no_path_or_path(value: str) -> str:
    return value and _path_text(value)


FolderName = Annotated[str, AfterValidator(_folder_name)]
PathText = Annotated[str, AfterValidator(_path_text)]


class WeightsTable(Strict):
    """[objective.weights]: the weighted objective's weights (absent = 0)."""

    ise: NonNegative = 0.0
    iae: NonNegative = 0.0
    itae: NonNegative = 0.0
    tail: NonNegative = 0.0


class ObjectiveTable(Strict):
    """[objective]: what to minimise, at the scenario's payload or over several (robust)."""

    kind: ObjectiveKind = Field("ise", description="tail = the largest tail error; weighted = [objective.weights]")
    weights: WeightsTable = WeightsTable()
    robust: RobustKind = Field("none", description="worst case or mean over payloads and noise_seeds")
    payloads: list[Mass] = Field([], description="kg (at most 1e5)")
    noise_seeds: list[Seed] = Field([], description="seeds of the measurement noise, 0 .. 2**32 - 1")

    def build(self, scenario: Scenario) -> Objective:
        """The Objective; a robust one needs payloads or noise seeds, noise seeds need noise."""
        weights = {metric: w for metric, w in self.weights.model_dump().items() if w}
        if self.kind == "weighted" and not weights:
            raise ConfigError("objective.weights", "at least one positive weight among ise, iae, itae, tail")
        if self.robust != "none" and not self.payloads and not self.noise_seeds:
            raise ConfigError("objective.payloads", f"the payloads (kg) or noise_seeds to take the {self.robust} case over")
        if self.noise_seeds and (scenario.noise is None or not scenario.noise.active):
            raise ConfigError("objective.noise_seeds", "a [scenario.noise] table with non-zero noise to draw them for",
                              self.noise_seeds)
        robust = self.robust if (self.payloads or self.noise_seeds) else "none"
        return Objective(self.kind, weights, robust, tuple(self.payloads), tuple(self.noise_seeds))


PopSize = Annotated[int, Field(ge=4, le=10_000, description="candidates per generation")]
Restarts = Annotated[int, Field(ge=0, le=10, description="IPOP restarts (the population doubles each time)")]
DeConstant = Annotated[float, Field(ge=0.0, lt=2.0, allow_inf_nan=False)]


class CmaesTable(Strict):
    """[optimizer] name = "cmaes": pycma CMA-ES with IPOP restarts (the default)."""

    name: Literal["cmaes"] = "cmaes"
    popsize: PopSize = 16
    sigma0: Annotated[float, Field(gt=0.0, le=1.0, allow_inf_nan=False)] = Field(
        0.25, description="initial step in the unit cube of the parameters")
    restarts: Restarts = 3
    refine: Literal["local", "none"] = Field(
        "local", description='"local": the last fifth of each run\'s budget refines its best feasible design by a '
                             'bounded pattern search from it; "none": IPOP restarts only, to the end of the budget')

    def build(self) -> OptimizerSpec:
        return OptimizerSpec(name=self.name, popsize=self.popsize, sigma0=self.sigma0, restarts=self.restarts,
                             refine=self.refine)


class DeTable(Strict):
    """[optimizer] name = "de": scipy's differential evolution."""

    name: Literal["de"]
    popsize: PopSize = 16
    mutation: Annotated[list[DeConstant], Field(min_length=2, max_length=2)] = Field(
        [0.5, 1.0], description="dithering: the mutation constant is drawn from [min, max], each in [0, 2)")
    recombination: Annotated[float, Field(ge=0.0, le=1.0, allow_inf_nan=False)] = Field(
        0.7, description="crossover probability, in [0, 1]")

    def build(self) -> OptimizerSpec:
        return OptimizerSpec(name=self.name, popsize=self.popsize, mutation=tuple(self.mutation),
                             recombination=self.recombination)


OptimizerTable = Annotated[Union[Annotated[CmaesTable, Tag("cmaes")], Annotated[DeTable, Tag("de")]],
                           Field(discriminator=tagged("name", OPTIMIZERS, default="cmaes"))]


class CapsTable(Strict):
    """[family.caps]: what the hardware tolerates."""

    kp_max: list[Positive] | None = Field(None, description="the k_pii^M of (16) per joint, N m/rad (positive)")
    kd_max: list[Positive] | None = Field(None, description="the largest k_dii per joint, N m s/rad (positive)")


class RequireTable(Strict):
    """[family.require]: the certificate quality every searched design of the family must have."""

    verdict: Literal["conditional", "proved"] | None = Field(None, description="the weakest verdict accepted")
    min_rate: Positive | None = Field(None, description="the rate mu of Theorem 1 at least this, 1/s")
    max_radius: Positive | None = Field(None, description="the ultimate-bound radius r at most this")
    damping_margin: NonNegative = Field(0.0, description="relative: k_d1 >= (1 + damping_margin) delta_C")
    at_least: Literal["baseline"] | None = Field(
        None, description='"baseline": no weaker than the baseline design\'s own certificate on any claim it makes '
                          '(its verdict or better, mu no smaller, r no larger, and, when the baseline has one, the SDP '
                          'ultimate bound no larger on any joint, its invariant set holding the initial error if the '
                          'baseline\'s does), computed when the campaign starts')
    max_position_bound: Union[Positive, list[Positive], None] = Field(
        None, description="rad: the SDP ultimate bound on |q~_i| at most this (one number for every joint, or one "
                          "per joint), proved from the design's own initial error; checked on the finalists")

    def build(self, n: int, key: str = "require") -> tuple[Requirement, bool]:
        position = self.max_position_bound
        if isinstance(position, list):
            check_length(f"{key}.max_position_bound", position, n)
        elif position is not None:
            position = [position] * n
        return (Requirement(self.verdict, self.min_rate or 0.0, self.max_radius or math.inf, self.damping_margin,
                            None if position is None else tuple(position)),
                self.at_least == "baseline")


def _bounds_by_family(schema: dict[str, Any]) -> None:
    schema["properties"]["name"]["examples"] = sorted(FAMILIES)
    pair = {"type": "array", "items": {"type": "number"}, "minItems": 2, "maxItems": 2}
    schema["allOf"] = family_rules("name", "bounds", pair, required=False)


class FamilyTable(Strict):
    """One [[family]] table: a gain family to search, its bounds, caps and baseline."""

    model_config = ConfigDict(json_schema_extra=_bounds_by_family)

    name: str = Field(description="a registered gain family")
    baseline: Annotated[str, AfterValidator(_no_path_or_path)] = Field(
        "", description="a design file to compare with, relative to this campaign file")
    bounds: dict[str, Pair] = Field({}, description="[lower, upper] for any parameter of the family")
    caps: CapsTable = CapsTable()
    require: RequireTable = RequireTable()


def _removable_scenario_field(name: str) -> tuple[Any, Any]:
    field_ = ScenarioTable.model_fields[name]
    kind = Annotated[(field_.annotation, *field_.metadata)] if field_.metadata else field_.annotation
    return Optional[removable(kind)], Field(None, description=field_.description)


class _CheckBase(Strict):
    """A [[check]] table's data leaves out the limits beyond torque it does not state, as
    [scenario]'s does (``sim.config.MOTION_LIMIT_KEYS``): the hash of a campaign with checks is
    what it was before those keys existed."""

    @model_serializer(mode="wrap")
    def _without_absent_motion_limits(self, handler):
        data = handler(self)
        if isinstance(data, dict):
            for key in MOTION_LIMIT_KEYS:
                if data.get(key, 0) is None:
                    data.pop(key)
        return data


CheckTable = create_model(
    "CheckTable", __base__=_CheckBase,
    __doc__='One [[check]] table: a name and [scenario] keys that replace the study\'s ("none" removes one).',
    name=(Label, Field(description="shown in the summary and the report (1 to 100 printable characters)")),
    **{name: _removable_scenario_field(name) for name in ScenarioTable.model_fields},
)


class SweepTable(Strict):
    """[sweep]: the study's scenario re-checked, sampled at each rate."""

    rates: list[Positive] = Field(description="control rates, Hz")
    delay: bool = Field(True, description="one-sample computation delay")


class ParetoTable(Strict):
    """[pareto]: the search rerun with the torque limits scaled by each factor."""

    torque_scales: Annotated[list[Annotated[float, Field(gt=0.0, lt=1.0, allow_inf_nan=False)]], Field(min_length=1)]
    budget: Count | None = Field(None, description="evaluations per point (default: the campaign's budget)")
    seed: Seed | None = Field(None, description="0 .. 2**32 - 1; default: the first of the campaign's seeds")


class CampaignFile(Strict):
    """A campaign file: the study, the families to search, objective, optimiser, budget, seeds."""

    schema_: str | None = Field(None, alias="$schema", title="$schema", description="a JSON Schema for editors; ignored")
    name: FolderName = Field(description="1 to 100 printable characters without / or \\ (the default output folder)")
    description: str = ""
    output: PathText | None = Field(None, description="output folder, relative to where the campaign runs "
                                                      "(default runs/NAME)")
    cache_dir: PathText | None = Field(None, description="compile cache folder, relative to this file (used when "
                                                         "neither --cache-dir nor $GAINBENCH_CACHE_DIR is given; "
                                                         "not part of the configuration hash)")
    budget: Count = Field(description="evaluations per (family, seed) run, in whole generations")
    seeds: distinct(Annotated[list[Seed], Field(min_length=1)]) = Field(
        description="one run per seed and family, each 0 .. 2**32 - 1")
    robot: RobotTable
    trajectory: TrajectoryTable
    scenario: ScenarioTable
    certificate: CertificateTable
    objective: ObjectiveTable = ObjectiveTable()
    optimizer: OptimizerTable = CmaesTable()
    family: Annotated[list[FamilyTable], Field(min_length=1)]
    check: list[CheckTable] = []  # type: ignore[valid-type]
    sweep: SweepTable | None = None
    pareto: ParetoTable | None = None


def campaign_schema() -> dict[str, Any]:
    """The JSON Schema of campaign files (``gainbench schema campaign``).

    Returns
    -------
    dict
        The JSON Schema.
    """
    return json_schema(CampaignFile)


def _scenario(table: Mapping[str, Any], robot, where: str) -> Scenario:
    """A scenario table read for a check or a sweep point: its errors are named under ``where``."""
    try:
        return validate(ScenarioTable, table, "scenario").build(robot.n, robot)
    except ConfigError as exc:
        raise exc.moved("scenario", where) from None


def _checks(spec: CampaignFile, data: Mapping[str, Any], robot) -> list[Check]:
    """[[check]] tables (scenario keys that replace the study's; "none" removes one) and [sweep]
    rates (the study's scenario sampled at each rate, Hz)."""
    base = data.get("scenario", {})
    out: list[Check] = []
    for i, raw in enumerate(data.get("check", []), start=1):
        merged = {**base, **{key: value for key, value in raw.items() if key != "name"}}
        merged = {key: value for key, value in merged.items() if value != "none"}
        out.append(Check(raw["name"], _scenario(merged, robot, f"check[{i}]")))
    if spec.sweep is not None:
        for rate in spec.sweep.rates:
            sampling = {**base.get("sampling", {}), "rate": rate, "delay": spec.sweep.delay}
            out.append(Check(f"{rate:g} Hz", _scenario({**base, "sampling": sampling}, robot, "sweep"), swept_rate=rate))
    names = [c.name for c in out]
    if len(set(names)) != len(names):
        raise ConfigError("check", "distinct check names", names)
    return out


def _bounded(family: GainFamily, table: FamilyTable, key: str) -> tuple[Parameter, ...]:
    """The family's parameters with the table's [lower, upper] bounds (checked by Parameter)."""
    unknown = sorted(set(table.bounds) - set(family.keys))
    if unknown:
        raise unknown_key(f"{key}.bounds.{unknown[0]}", list(family.keys), unknown[0])
    out = []
    for p in family.parameters:
        if p.key in table.bounds:
            try:
                p = replace(p, lower=table.bounds[p.key][0], upper=table.bounds[p.key][1])
            except ConfigError as exc:
                raise exc.moved("bounds", f"{key}.bounds") from None
        out.append(p)
    return tuple(out)


def _baseline(table: FamilyTable, key: str, family: GainFamily, study: Study, base: Path
              ) -> tuple[Design, dict[str, Any]]:
    """The [[family]]'s baseline design file (relative to the campaign file) and its content."""
    try:
        baseline, content = read_design((base / table.baseline).resolve())
    except ConfigError as exc:
        inner = ConfigError(exc.key, exc.expected, exc.got, shorten(exc.file, 120) if exc.file else None)
        raise ConfigError(f"{key}.baseline", f"a valid design file ({shorten(str(inner), 400)})", table.baseline) from None
    if baseline.family.name != family.name or baseline.robot != study.robot:
        raise ConfigError(f"{key}.baseline", f"a {family.name} design for the study's robot", table.baseline)
    return baseline, content


def _per_entry(parameters: tuple[Parameter, ...], n: int, attr: str, dtype: type) -> np.ndarray:
    """One attribute of every parameter, repeated for each of its entries (the theta layout)."""
    return np.concatenate([np.full(p.length(n), getattr(p, attr), dtype) for p in parameters])


def _search(table: FamilyTable, key: str, study: Study, base: Path, load_baselines: bool = True) -> FamilySearch:
    """One [[family]] table (``key`` is its place, ``family[2]``) as a FamilySearch."""
    n = study.robot.n
    family = get_family(table.name, n, key=f"{key}.name")
    parameters = _bounded(family, table, key)
    lower, upper = _per_entry(parameters, n, "lower", float), _per_entry(parameters, n, "upper", float)
    log_scale = _per_entry(parameters, n, "log_scale", bool)
    for cap in ("kp_max", "kd_max"):
        if getattr(table.caps, cap) is not None:
            check_length(f"{key}.caps.{cap}", getattr(table.caps, cap), n)
    kp_cap, kd_cap = (tuple(c) if c is not None else None for c in (table.caps.kp_max, table.caps.kd_max))
    baseline, content = _baseline(table, key, family, study, base) if table.baseline and load_baselines else (None, None)
    requirement, at_least = table.require.build(n, f"{key}.require")
    if at_least and not table.baseline:
        raise ConfigError(f"{key}.require.at_least", "a baseline design file in this [[family]] to be as strong as",
                          "baseline")
    return FamilySearch(family, lower, upper, log_scale, kp_cap, kd_cap, baseline, requirement, at_least, content,
                        Path(table.baseline).name if table.baseline else None)


def canonical_json(spec: CampaignFile, families: tuple[FamilySearch, ...], robot=None) -> str:
    """The campaign as canonical JSON: the validated file (defaults filled in, ``$schema`` left
    out, keys sorted, numbers as floats or integers as declared) with each loaded baseline path
    replaced by that design file's own validated content, and a URDF arm by what its file
    describes (``fingerprint``), so editing the URDF changes the hash.

    Parameters
    ----------
    spec : CampaignFile
        The validated campaign file.
    families : tuple of FamilySearch
        Its families, in the file's order, with their baselines loaded.
    robot : Robot or None
        The robot built from the file (a URDF arm adds its fingerprint).

    Returns
    -------
    str
        The JSON text (its hash identifies the campaign).
    """
    data = content(spec)
    data.pop("cache_dir", None)  # a machine's setting, not the campaign's meaning
    if hasattr(robot, "fingerprint"):
        data["robot"]["model_sha256"] = robot.fingerprint()
    for table, search in zip(data["family"], families):
        if search.baseline_content is not None:
            table["baseline"] = search.baseline_content
    return json.dumps(data, sort_keys=True, separators=(",", ":"), allow_nan=False)


def _consistent(study: Study, law: GainFamily, scenario: Scenario, where: str) -> None:
    """Joint counts and the payload mount of one scenario, checked where the simulator checks them."""
    try:
        ClosedLoop(study.robot, study.trajectory, law, scenario)
    except ConfigError as exc:
        raise exc.moved("scenario", where) from None


def _finite_reference(trajectory: Trajectory, scenarios: list[Scenario]) -> None:
    """The reference is finite on the grid of every scenario it is simulated on (each distinct
    grid checked once: the checks of a campaign mostly share the study's)."""
    for scenario in {(sc.steps, sc.plant_dt): sc for sc in scenarios}.values():
        check_reference(trajectory, scenario)


def parse_campaign(data: Mapping[str, Any], text: str, file: Path, load_baselines: bool = True) -> Campaign:
    """Build a Campaign; ``load_baselines=False`` skips reading baseline design files (reports
    read a stored campaign whose baselines are in its store, wherever the files are now).

    Parameters
    ----------
    data : mapping
        The campaign file's parsed TOML.
    text : str
        The file's text, kept with the campaign.
    file : pathlib.Path
        The file's path (relative robot and baseline paths are beside it).
    load_baselines : bool
        Whether to read the baseline design files.

    Returns
    -------
    Campaign
        The campaign; ConfigError names the first bad key.
    """
    spec = validate(CampaignFile, data)
    robot = spec.robot.build(Path(file).parent)  # a relative robot.urdf lies beside the campaign file
    scenario = spec.scenario.build(robot.n, robot)
    tables = {key: data[key] for key in ("robot", "trajectory", "scenario", "certificate") if key in data}
    study = Study(robot, spec.trajectory.build(), scenario, spec.certificate.build(scenario, robot.n), tables)
    objective = spec.objective.build(scenario)
    checks = tuple(_checks(spec, data, robot))
    families = tuple(_search(table, f"family[{i}]", study, file.parent, load_baselines)
                     for i, table in enumerate(spec.family, start=1))
    names = [f.name for f in families]
    if len(set(names)) != len(names):
        raise ConfigError("family", "each family at most once", names)
    _consistent(study, families[0].family, scenario, "scenario")
    for i, check in enumerate(checks, start=1):
        _consistent(study, families[0].family, check.scenario, "sweep" if check.swept_rate else f"check[{i}]")
    _finite_reference(study.trajectory, [scenario, *(c.scenario for c in checks)])
    pareto = None
    if spec.pareto is not None:
        if scenario.torque_limits is None:
            raise ConfigError("pareto", "torque limits in [scenario] to scale")
        p = spec.pareto
        pareto = Pareto(tuple(sorted(p.torque_scales)), p.budget or spec.budget, spec.seeds[0] if p.seed is None else p.seed)
    # the output folder is relative to where the campaign is run from, like any command's output
    return Campaign(spec.name, spec.description, study, objective, spec.optimizer.build(), families, spec.budget,
                    tuple(spec.seeds), Path(spec.output or f"runs/{spec.name}"), text, file, checks, pareto,
                    canonical_json(spec, families, study.robot),
                    None if spec.cache_dir is None else (Path(file).parent / Path(spec.cache_dir).expanduser()))


def load_campaign(path: str | Path) -> Campaign:
    """Read and validate a campaign file; every error names the file and the key.

    Parameters
    ----------
    path : str or pathlib.Path
        The campaign file.

    Returns
    -------
    Campaign
        The campaign.
    """
    path = Path(path)
    text = read_text(path)
    data = parse_toml(text, path)
    try:
        return parse_campaign(data, text, path.resolve())
    except ConfigError as exc:
        raise exc.in_file(str(path)) from None

__all__ = ["Study", "Objective", "Pareto", "pareto_envelope", "Check", "FamilySearch", "OptimizerSpec", "Campaign",
           "WeightsTable", "ObjectiveTable", "CmaesTable", "DeTable", "CapsTable", "RequireTable", "FamilyTable",
           "SweepTable", "ParetoTable", "CampaignFile", "campaign_schema", "canonical_json", "parse_campaign",
           "load_campaign"]
