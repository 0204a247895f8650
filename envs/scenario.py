"""Scenario files: one YAML file describes a whole plant and task.

A scenario is parsed into :class:`Scenario`, a strict, typed and validated object
(pydantic, ``extra="forbid"``). Anything wrong in the file raises
:class:`ScenarioError` whose message is one line naming the file, the key and what
is wrong, for example::

    scenarios/bad.yaml: targets.count: must be >= 1 (got 0)

Units: lengths are grid cells (one cell = one metre of the plant model), angles in
degrees, wind speeds in km/h, time in environment steps.

Every number must be finite, and an integer key takes a whole number, never ``true``/``false``
or ``3.0``. The stated limits (:data:`MAX_GRID_CELLS` and the ``MAX_*`` constants below) keep
every array an episode allocates bounded; the world's grid is checked before anything is built.

Paths in a scenario (a mesh's ``file``; a ``file`` or ``*_file`` key in ``layout.params`` or
``wind.params``) are relative to the scenario file and stored absolute when it is loaded, so a
loaded scenario (and a run's ``config.json``) works from any directory. Plugins named in
``layout.plugin`` and ``wind.model`` are resolved (and their parameters checked) at load too:
see :mod:`fleet.envs.plugins`.
"""

from __future__ import annotations

import copy
import math
import numbers
import reprlib
from collections.abc import Iterator
from importlib import resources
from pathlib import Path
from typing import Annotated, Any, Literal, get_args

import yaml
from pydantic import (
    AfterValidator,
    BaseModel,
    BeforeValidator,
    ConfigDict,
    Field,
    StrictBool,
    StrictFloat,
    ValidationError,
    ValidationInfo,
    field_validator,
    model_validator,
)

from .yaml_safe import YamlError, load_yaml

#: the most cells of the world's unit grid (X * Y * Z, each extent rounded up): 76 times the
#: paper's 100 x 100 x 22 plant; an episode's grids (clearance float32, free-space labels int32,
#: masks) then take about 160 MB per env copy
MAX_GRID_CELLS = 2**24
MAX_UAVS = 1_000
MAX_TARGETS = 1_000
#: the most obstacles one ``obstacles.random`` generator may draw per episode
MAX_RANDOM_OBSTACLES = 1_000
MAX_EPISODE_STEPS = 1_000_000
#: wind speeds (km/h): well above the strongest gust ever measured (408 km/h)
MAX_WIND_KMH = 500.0
#: the largest magnitude of a reward term (the paper's largest is 500)
MAX_REWARD = 1e6
#: the largest magnitude of any number of a scenario (a length in cells, a speed, an energy):
#: far beyond any plant, and small enough for every grid index computed from it
MAX_MAGNITUDE = 1e9
#: the largest seed (training.seed, every --seed): 32 bits, so that every seed derived from it
#: (torch's, each env copy's, the validation and evaluation ranges) stays far inside the 64
#: bits torch takes
MAX_SEED = 2**32 - 1


def _integer(value: Any) -> Any:
    """An integer key takes a whole number: not a bool (YAML's ``true`` is 1 to Python), not a
    float, not a string."""
    if isinstance(value, bool):
        raise ValueError("must be an integer, not true or false")
    if not isinstance(value, numbers.Integral):
        raise ValueError("must be an integer")
    return int(value)


def _bounded(value: float) -> float:
    if abs(value) > MAX_MAGNITUDE:
        raise ValueError(f"must be within ±{MAX_MAGNITUDE:g}")
    return value


Int = Annotated[int, BeforeValidator(_integer)]
#: an int or a float, never a bool or a string; finite (see _Strict) and within ±MAX_MAGNITUDE
Real = Annotated[StrictFloat, AfterValidator(_bounded)]
Positive = Annotated[Real, Field(gt=0)]
NonNegative = Annotated[Real, Field(ge=0)]
Vec3 = tuple[Real, Real, Real]
Range = tuple[Real, Real]
IntRange = tuple[Int, Int]
Reward = Annotated[Real, Field(ge=-MAX_REWARD, le=MAX_REWARD)]


class ScenarioError(ValueError):
    """A scenario file (or dict) is invalid. ``str(err)`` is one line: ``file: key: problem``."""

    def __init__(self, source: str, key: str, problem: str) -> None:
        self.source, self.key, self.problem = source, key, problem
        where = f"{key}: " if key else ""
        super().__init__(f"{source}: {where}{problem}")


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True, allow_inf_nan=False)


def _base_dir(info: ValidationInfo) -> Path:
    """The folder relative paths are read from: the scenario file's (see scenario_from_dict)."""
    base = (info.context or {}).get("base_dir")
    return Path(base) if base else Path.cwd()


def _absolute(value: str, info: ValidationInfo) -> str:
    path = Path(value).expanduser()
    return str((path if path.is_absolute() else _base_dir(info) / path).resolve())


def _is_path_key(key: str) -> bool:
    return key == "file" or key.endswith("_file")


def _resolve_params(value: dict[str, Any], info: ValidationInfo) -> dict[str, Any]:
    """Plugin params: a ``file`` or ``*_file`` string value is a path relative to the file."""
    return {
        k: _absolute(v, info) if _is_path_key(k) and isinstance(v, str) else v
        for k, v in value.items()
    }


def _ordered(value: tuple[float, float], what: str = "range") -> tuple[float, float]:
    if value[0] > value[1]:
        raise ValueError(f"{what} must be [low, high] with low <= high")
    return value


class Region(_Strict):
    """An axis-aligned box ``low``..``high`` (inclusive); a flat side (low == high) is allowed."""

    low: Vec3
    high: Vec3

    @model_validator(mode="after")
    def _check(self) -> Region:
        if any(lo > hi for lo, hi in zip(self.low, self.high, strict=True)):
            raise ValueError(f"empty region: low {list(self.low)} > high {list(self.high)}")
        return self

    def contains(self, point: Vec3, margin: float = 0.0) -> bool:
        return all(
            lo - margin <= p <= hi + margin
            for p, lo, hi in zip(point, self.low, self.high, strict=True)
        )


class World(_Strict):
    """The flight volume ``[0, bounds]``; the paper's plant is 100 × 100 × 22."""

    bounds: Vec3 = (100.0, 100.0, 22.0)

    @field_validator("bounds")
    @classmethod
    def _positive(cls, v: Vec3) -> Vec3:
        if min(v) <= 0:
            raise ValueError("every extent must be > 0")
        shape = [math.ceil(b) for b in v]
        cells = math.prod(shape)
        if cells > MAX_GRID_CELLS:
            raise ValueError(
                f"the {' x '.join(map(str, shape))} grid has {cells:,} cells: "
                f"at most {MAX_GRID_CELLS:,} (2**24) are allowed"
            )
        return v


# ---------------------------------------------------------------- obstacles
class BoxSpec(_Strict):
    """A box: ``center``, full side lengths ``size``, rotated by ``yaw`` degrees about z."""

    shape: Literal["box"]
    center: Vec3
    size: tuple[Positive, Positive, Positive]
    yaw: Real = 0.0


class CylinderSpec(_Strict):
    """An upright cylinder (chimney, tower): base centre ``base`` (x, y, z0), ``radius``,
    ``height``."""

    shape: Literal["cylinder"]
    base: Vec3
    radius: Real = Field(gt=0)
    height: Real = Field(gt=0)


class CapsuleSpec(_Strict):
    """A capsule (power line) from ``start`` to ``end`` with ``radius``."""

    shape: Literal["capsule"]
    start: Vec3
    end: Vec3
    radius: Real = Field(gt=0)


class SphereSpec(_Strict):
    shape: Literal["sphere"]
    center: Vec3
    radius: Real = Field(gt=0)


class MeshSpec(_Strict):
    """A triangle mesh read from ``file`` (``.stl`` or ``.obj``, relative to the scenario file;
    needs trimesh: ``pip install "fleet-inspect[mesh]"``). Its vertices are multiplied by
    ``scale``, turned by ``yaw`` degrees about z, then moved by ``position`` (where the file's
    origin goes). ``kind`` names what it depicts (the drawing's colour)."""

    shape: Literal["mesh"]
    file: str
    position: Vec3 = (0.0, 0.0, 0.0)
    scale: Real = Field(1.0, gt=0)
    yaw: Real = 0.0
    kind: str = "structure"

    @field_validator("file")
    @classmethod
    def _file(cls, value: str, info: ValidationInfo) -> str:
        path = Path(_absolute(value, info))
        if path.suffix.lower() not in (".stl", ".obj"):
            raise ValueError("a mesh file must end in .stl or .obj")
        if not path.is_file():
            raise ValueError(f"no such file: {path}")
        return str(path)


ObstacleSpec = Annotated[
    BoxSpec | CylinderSpec | CapsuleSpec | SphereSpec | MeshSpec, Field(discriminator="shape")
]
#: the ``shape:`` names of :data:`ObstacleSpec`, each that of a shape class
#: (:data:`fleet.envs.shapes.SHAPES`, which builds the obstacle from its spec)
SHAPE_NAMES: tuple[str, ...] = tuple(
    get_args(spec.model_fields["shape"].annotation)[0]
    for spec in get_args(get_args(ObstacleSpec)[0])
)


class Region2D(_Strict):
    """A rectangle in the ground plane: ``low`` = (x, y), ``high`` = (x, y)."""

    low: tuple[Real, Real]
    high: tuple[Real, Real]

    @model_validator(mode="after")
    def _check(self) -> Region2D:
        if any(lo > hi for lo, hi in zip(self.low, self.high, strict=True)):
            raise ValueError(f"empty region: low {list(self.low)} > high {list(self.high)}")
        return self


ObstacleCount = tuple[
    Annotated[Int, Field(ge=0, le=MAX_RANDOM_OBSTACLES)],
    Annotated[Int, Field(ge=0, le=MAX_RANDOM_OBSTACLES)],
]
Sizes = tuple[Positive, Positive]


class BuildingsGen(_Strict):
    """Random box buildings standing on the ground: ``count`` in [lo, hi], side lengths
    ``footprint`` [lo, hi], ``height`` [lo, hi], centres in ``region``, yaw in ``yaw`` [lo, hi]."""

    kind: Literal["buildings"]
    count: ObstacleCount
    footprint: Sizes = (2.0, 20.0)
    height: Sizes = (9.0, 13.0)
    region: Region2D = Region2D(low=(10.0, 10.0), high=(90.0, 90.0))
    yaw: Range = (0.0, 0.0)

    _r = field_validator("count", "footprint", "height", "yaw")(_ordered)


class ChimneysGen(_Strict):
    """Random chimneys (upright cylinders on the ground)."""

    kind: Literal["chimneys"]
    count: ObstacleCount
    radius: Sizes = (1.0, 2.5)
    height: Sizes = (14.0, 20.0)
    region: Region2D = Region2D(low=(10.0, 10.0), high=(90.0, 90.0))

    _r = field_validator("count", "radius", "height")(_ordered)


class PowerLinesGen(_Strict):
    """Random power-line spans: two towers (cylinders) joined by a line (capsule) at
    ``line_height``; spans ``span`` [lo, hi] long, in ``region``."""

    kind: Literal["power_lines"]
    count: ObstacleCount
    span: tuple[NonNegative, NonNegative] = (15.0, 35.0)
    tower_radius: Real = Field(0.6, gt=0)
    line_height: Sizes = (8.0, 14.0)
    line_radius: Real = Field(0.15, gt=0)
    region: Region2D = Region2D(low=(10.0, 10.0), high=(90.0, 90.0))

    _r = field_validator("count", "span", "line_height")(_ordered)


GeneratorSpec = Annotated[BuildingsGen | ChimneysGen | PowerLinesGen, Field(discriminator="kind")]


class Obstacles(_Strict):
    """Fixed obstacles (``fixed``, part of every episode) plus random ones drawn each episode
    by the ``random`` layout (``random``)."""

    fixed: list[ObstacleSpec] = []
    random: list[GeneratorSpec] = []


class LayoutSpec(_Strict):
    """Who adds each episode's obstacles to ``obstacles.fixed`` (and may propose candidate
    targets): ``plugin`` is a registered layout (``random``, the default, draws
    ``obstacles.random``; others come from the ``fleet.layouts`` entry points: ``fleet scenarios
    list``) or ``module:function``; ``params`` are its keyword arguments."""

    plugin: str = Field("random", min_length=1)
    params: dict[str, Any] = {}

    @field_validator("params")
    @classmethod
    def _paths(cls, value: dict[str, Any], info: ValidationInfo) -> dict[str, Any]:
        return _resolve_params(value, info)


# ---------------------------------------------------------------- agents, targets
class Uavs(_Strict):
    """The fleet: ``count`` UAVs of ``radius`` moving ``step`` cells per axis per step,
    starting in ``start`` (or at fixed ``positions``) at least ``separation`` apart.
    ``mutual_collisions: false`` lets UAVs pass through each other (the paper's code)."""

    count: Int = Field(1, ge=1, le=MAX_UAVS)
    radius: Real = Field(0.4, gt=0)
    step: Real = Field(1.0, gt=0)
    start: Region = Region(low=(15.0, 10.0, 3.0), high=(30.0, 90.0, 7.0))
    positions: list[Vec3] | None = None
    separation: Real = Field(3.0, ge=0)
    mutual_collisions: StrictBool = True


class Targets(_Strict):
    """Inspection targets. ``mode: common``: every UAV must reach the same target;
    ``mode: shared``: the fleet covers ``count`` points together, each counts once.
    ``assignment`` (shared mode): which point each UAV flies to, ``matching`` (a minimum-distance
    matching of the flying UAVs to the points left, made again when a point is inspected or a
    flight ends) or ``nearest`` (every UAV to its nearest point left, every step); see
    :mod:`fleet.envs.allocation`."""

    mode: Literal["common", "shared"] = "common"
    assignment: Literal["nearest", "matching"] = "matching"
    count: Int = Field(1, ge=1, le=MAX_TARGETS)
    region: Region = Region(low=(60.0, 10.0, 3.0), high=(90.0, 90.0, 15.0))
    points: list[Vec3] | None = None
    radius: Real = Field(1.5, gt=0)
    clearance: Real = Field(2.0, ge=0)
    near_structures: Real | None = Field(None, gt=0)
    min_start_distance: Real = Field(20.0, ge=0)


class Gusts(_Strict):
    """Gusts: an Ornstein–Uhlenbeck process on the wind vector, std ``sigma_kmh``,
    correlation time ``tau_steps``."""

    sigma_kmh: Real = Field(5.0, ge=0, le=MAX_WIND_KMH)
    tau_steps: Real = Field(20.0, gt=0)


class Wind(_Strict):
    """Wind: ``model`` (``power_law``, the default; ``field``: a gridded field from a file,
    ``params: {file: field.npz, scale: 1.0}``; or a plugin from the ``fleet.wind`` entry points,
    or ``module:factory``) with ``params`` (its keyword arguments), plus gusts and drift.

    ``power_law``: ``speed_kmh`` at ``reference_height`` blowing toward ``direction_deg`` (from
    +x, counter-clockwise; ``null`` = random each episode), scaled with height by the power law
    ``(z / reference_height) ** shear_exponent``, plus ``vertical_kmh`` (updraft).
    ``speed_jitter_kmh`` redraws the base speed each episode. Every model gets the ``gusts`` on
    top, and ``drift_gain`` turns km/h into cells of drift per step."""

    model: str = Field("power_law", min_length=1)
    params: dict[str, Any] = {}
    speed_kmh: Real = Field(30.0, ge=0, le=MAX_WIND_KMH)
    speed_jitter_kmh: Real = Field(0.0, ge=0, le=MAX_WIND_KMH)
    direction_deg: Real | None = None
    reference_height: Real = Field(10.0, ge=0.1)
    shear_exponent: Real = Field(0.14, ge=0, le=1)
    vertical_kmh: Real = Field(0.0, ge=-MAX_WIND_KMH, le=MAX_WIND_KMH)
    gusts: Gusts = Gusts()
    drift_gain: Real = Field(0.01, ge=0, le=1)

    @field_validator("params")
    @classmethod
    def _paths(cls, value: dict[str, Any], info: ValidationInfo) -> dict[str, Any]:
        return _resolve_params(value, info)


class Battery(_Strict):
    """Battery: ``capacity`` energy units; each step costs ``hover`` plus ``horizontal`` per
    cell flown horizontally, ``climb`` per cell up, ``descend`` per cell down and
    ``headwind`` per (km/h of wind against the motion × cell flown) plus ``wind_hover`` per km/h
    of wind the UAV holds against."""

    capacity: Real = Field(300.0, ge=1e-3)
    hover: Real = Field(0.5, ge=0)
    horizontal: Real = Field(0.6, ge=0)
    climb: Real = Field(1.2, ge=0)
    descend: Real = Field(0.2, ge=0)
    headwind: Real = Field(0.01, ge=0)
    wind_hover: Real = Field(0.01, ge=0)


class Rewards(_Strict):
    """Rewards of the paper's Algorithm 2. Each step: ``climb_weight * |z - z_target|``
    (a penalty when negative) + ``target_weight * (d_prev - d)`` (times ``d0 / d``, capped at
    ``proximity_cap``, when ``proximity_scaling``), ``idle`` when the UAV did not move, and
    ``step`` on every step (a time cost; 0 in the paper), ``energy`` per unit of battery
    used in the step (0 in the paper), ``turn`` each step whose commanded move differs from
    the last one (0 in the paper, which counts these rotations; the first move is free),
    ``length`` per cell of the commanded move (0 in the paper; a diagonal move covers √2 or √3
    cells, so the shortest flight pays least),
    ``separation * sum_j max(0, 1 - d_j / separation_radius)``
    over the flying teammates j within ``separation_radius`` (0 in the paper; a penalty for
    flying close to a teammate); then
    ``reach``, ``crash``, ``timeout`` or ``battery_empty`` at the end. ``team: true`` gives every
    UAV the fleet's mean reward. ``distance``: ``euclidean`` (the paper) measures ``d`` in a
    straight line; ``geodesic`` counts the moves around the obstacles
    (:mod:`fleet.envs.navigation`); ``octile`` is the length of the shortest flight on the
    UAV's 26-move lattice through free space (:func:`fleet.envs.kinematics.octile`): a move
    along such a flight gains its full length, a sideways one loses at once (the straight line
    barely notices a sideways move far from the goal)."""

    climb_weight: Reward = -0.07
    target_weight: Reward = 2.0
    distance: Literal["euclidean", "geodesic", "octile"] = "euclidean"
    proximity_scaling: StrictBool = False
    proximity_cap: Real = Field(5.0, ge=1, le=MAX_REWARD)
    reach: Reward = 500.0
    crash: Reward = -500.0
    timeout: Reward = -30.0
    battery_empty: Reward = -30.0
    idle: Reward = -1.0
    step: Reward = 0.0
    energy: Reward = 0.0
    turn: Real = Field(0.0, ge=-MAX_REWARD, le=0)
    length: Real = Field(0.0, ge=-MAX_REWARD, le=0)
    separation: Real = Field(0.0, ge=-MAX_REWARD, le=0)
    separation_radius: Real = Field(3.0, gt=0)
    team: StrictBool = False


class Episode(_Strict):
    max_steps: Int = Field(200, ge=1, le=MAX_EPISODE_STEPS)


class Sensing(_Strict):
    """``neighbors``: how many nearest other UAVs each observation lists; ``clearance_range``:
    the clearance sensor saturates at this distance; ``neighbor_range`` scales their offsets;
    ``ray_range``: how many cells the 26 range rays look ahead; ``occupancy_margin``: a cell
    reads as blocked (occupancy, rays and the ``mask_blocked`` action mask) when its centre lies
    within ``uavs.radius + 0.5 + occupancy_margin`` of an obstacle. At 0 a free cell's centre
    keeps the UAV clear, but a UAV anywhere in it, drifted by the wind, may not be."""

    neighbors: Int = Field(3, ge=0, le=MAX_UAVS)
    ray_range: Int = Field(8, ge=1, le=32)
    clearance_range: Real = Field(8.0, gt=0)
    neighbor_range: Real = Field(20.0, gt=0)
    occupancy_margin: Real = Field(0.0, ge=0, le=4)


class Stage(_Strict):
    """One curriculum stage: the scenario with ``overrides`` merged in (nested keys merge,
    lists are replaced; each stage starts from the file's own values, so a stage without
    overrides is the scenario as written). Training promotes to the next stage when the
    success rate over the curriculum window reaches ``promote_at``."""

    name: str
    promote_at: Real = Field(0.8, gt=0, le=1)
    overrides: dict[str, Any] = {}


class Curriculum(_Strict):
    window: Int = Field(100, ge=1, le=1_000_000)
    stages: list[Stage] = []


class Scenario(_Strict):
    """A whole plant and task. See README "Scenario format" for every key."""

    name: str
    description: str = ""
    world: World = World()
    obstacles: Obstacles = Obstacles()
    layout: LayoutSpec = LayoutSpec()
    uavs: Uavs = Uavs()
    targets: Targets = Targets()
    wind: Wind = Wind()
    battery: Battery = Battery()
    rewards: Rewards = Rewards()
    episode: Episode = Episode()
    sensing: Sensing = Sensing()
    curriculum: Curriculum = Curriculum()
    training: dict[str, Any] = {}
    source: str = Field("<dict>", exclude=True)

    @property
    def n_agents(self) -> int:
        return self.uavs.count

    @property
    def n_stages(self) -> int:
        return max(1, len(self.curriculum.stages))

    def at_stage(self, stage: int) -> Scenario:
        """This scenario with the overrides of curriculum stage ``stage`` merged in."""
        if not self.curriculum.stages:
            return self
        if not 0 <= stage < len(self.curriculum.stages):
            raise ScenarioError(self.source, "curriculum.stages", f"no stage {stage}")
        overrides = self.curriculum.stages[stage].overrides
        if not overrides:
            return self
        data = _deep_merge(self.model_dump(exclude={"source"}), overrides)
        try:
            return scenario_from_dict(data, source=self.source)
        except ScenarioError as err:
            key = f"curriculum.stages[{stage}].overrides.{err.key}"
            raise ScenarioError(self.source, key, err.problem) from None

    @property
    def final(self) -> Scenario:
        """The scenario at its last curriculum stage (the full difficulty)."""
        return self.at_stage(len(self.curriculum.stages) - 1) if self.curriculum.stages else self


def _deep_merge(base: dict[str, Any], over: dict[str, Any]) -> dict[str, Any]:
    out = copy.deepcopy(base)
    for key, value in over.items():
        if isinstance(value, dict) and isinstance(out.get(key), dict):
            out[key] = _deep_merge(out[key], value)
        else:
            out[key] = copy.deepcopy(value)
    return out


# ---------------------------------------------------------------- loading
_TAGS = (*SHAPE_NAMES, "buildings", "chimneys", "power_lines")


def _format_loc(loc: tuple[Any, ...]) -> str:
    parts: list[str] = []
    for item in loc:
        if isinstance(item, int):
            parts.append(f"[{item}]")
        elif item in _TAGS:
            continue  # discriminator tags pydantic inserts into the path
        elif item == "[key]":  # pydantic's place for a mapping's key (not its value)
            parts.append(" (a key)")
        else:
            parts.append(("." if parts else "") + _key_text(str(item)))
    return "".join(parts)


def _key_text(key: str) -> str:
    """A key as it reads in a one-line message: quoted when it holds a line break or is
    not printable (``repr``), as written otherwise."""
    return key if key.isprintable() else repr(key)


def format_error(err: dict[str, Any]) -> tuple[str, str]:
    key = _format_loc(tuple(err["loc"]))
    kind, msg = err["type"], err["msg"]
    if kind == "extra_forbidden":
        return key, "unknown key"
    if kind == "missing":
        return key, "required key is missing"
    if kind == "union_tag_invalid":
        return key, msg.replace("Input tag", "unknown value").split(" found using")[
            0
        ] + f" (expected one of {err.get('ctx', {}).get('expected_tags', '?')})"
    msg = msg.removeprefix("Value error, ")
    if (
        "input" in err
        and kind != "model_type"
        and "got " not in msg
        and not isinstance(err["input"], dict)
    ):  # a dict: a model's own check names it
        msg = f"{msg} (got {_short_repr(err['input'])})"
    return key, msg


_REPR = reprlib.Repr()
_REPR.maxlevel, _REPR.maxlist, _REPR.maxtuple, _REPR.maxdict = 2, 6, 6, 4
_REPR.maxstring = _REPR.maxother = 60


def _short_repr(value: Any) -> str:
    """``repr`` cut to a few dozen characters, in time bounded however large ``value`` is."""
    return _REPR.repr(value)


def _context(source: str) -> dict[str, Any]:
    """Validation context: relative paths are read from the scenario file's folder (from the
    working directory for a dict whose ``source`` is not a file, such as ``<dict>``)."""
    path = Path(source)
    return {"base_dir": str(path.resolve().parent) if path.is_file() else None}


def scenario_from_dict(data: dict[str, Any], source: str = "<dict>") -> Scenario:
    """Validate a dict into a :class:`Scenario`; raises :class:`ScenarioError`."""
    if not isinstance(data, dict):
        raise ScenarioError(source, "", "a scenario must be a mapping of keys")
    try:
        scn = Scenario.model_validate({**data, "source": source}, context=_context(source))
    except ValidationError as exc:
        key, problem = format_error(exc.errors()[0])
        raise ScenarioError(source, key, problem) from None
    _cross_check(scn)
    return scn


def scenario_errors(data: dict[str, Any], source: str = "<dict>") -> list[ScenarioError]:
    """Every error in ``data`` (not only the first), each as a :class:`ScenarioError`: the
    schema's, then (when the schema holds) every cross check's, the plugins' (they must
    resolve and take the given params) and each curriculum stage's."""
    if not isinstance(data, dict):
        return [ScenarioError(source, "", "a scenario must be a mapping of keys")]
    try:
        scn = Scenario.model_validate({**data, "source": source}, context=_context(source))
    except ValidationError as exc:
        return [ScenarioError(source, *format_error(e)) for e in exc.errors()]
    errors = list(_cross_errors(scn))
    if errors or "curriculum" not in data:  # a stage (see below) is checked without its stages
        return errors
    for i, stage in enumerate(scn.curriculum.stages):
        if stage.overrides:
            errors += _stage_errors(scn, i)
    return errors


def _stage_errors(scn: Scenario, i: int) -> list[ScenarioError]:
    """The errors of curriculum stage ``i`` as merged, under ``curriculum.stages[i].overrides``;
    a valid stage must fly as many UAVs as the scenario (one set of agents for the whole run)."""
    stage, source = scn.curriculum.stages[i], scn.source
    merged = _deep_merge(scn.model_dump(exclude={"source", "curriculum"}), stage.overrides)
    key = f"curriculum.stages[{i}].overrides"
    errors = [
        ScenarioError(source, f"{key}.{e.key}", e.problem) for e in scenario_errors(merged, source)
    ]
    if errors:
        return errors
    count = merged["uavs"]["count"]  # valid as merged: a mapping with a count
    if count != scn.uavs.count:
        errors.append(
            ScenarioError(
                source,
                f"{key}.uavs.count",
                (
                    f"stage '{stage.name}' flies {count} UAVs, the scenario {scn.uavs.count}: "
                    f"a stage cannot change the number of UAVs"
                ),
            )
        )
    return errors


#: the package whose data are the shipped scenarios (the repository's ``scenarios/`` folder)
SCENARIO_PACKAGE = "fleet.scenarios"


def shipped_scenarios() -> dict[str, Path]:
    """The shipped scenario files by name (the file's stem), sorted by name: the ``*.yaml``
    package data of :data:`SCENARIO_PACKAGE`, found with :mod:`importlib.resources` (from a
    wheel too; the package is installed unpacked, as pip does)."""
    files = [
        f
        for f in resources.files(SCENARIO_PACKAGE).iterdir()
        if f.name.endswith(".yaml") and f.is_file()
    ]
    return {f.name.removesuffix(".yaml"): Path(str(f)) for f in sorted(files, key=lambda f: f.name)}


def scenario_path(scenario: str | Path) -> str | Path:
    """The file a scenario argument names (``fleet train SCENARIO``, :func:`load_scenario`,
    ``fleet.envs.make``): a file that exists wins, as given; otherwise a bare name (no folder,
    ``.yaml`` optional) is a shipped scenario (:func:`shipped_scenarios`), and an unknown one
    is a one-line :class:`ScenarioError` listing the shipped names. Any other path is returned
    as given (reading it says what is wrong)."""
    text = str(scenario)
    if Path(scenario).is_file() or text in ("", "..") or Path(text).name != text:
        return scenario
    shipped = shipped_scenarios()
    name = text.removesuffix(".yaml")
    if name not in shipped:
        raise ScenarioError(
            text,
            "",
            f"no such file, and no shipped scenario of that name (shipped: {', '.join(shipped)})",
        )
    return shipped[name]


def load_scenario(path: str | Path) -> Scenario:
    """Read and validate a scenario YAML file, or a shipped scenario by name (see
    :func:`scenario_path`); any problem is a one-line :class:`ScenarioError`, the first of
    :func:`scenario_errors` (``fleet scenarios validate`` prints all of them)."""
    path = scenario_path(path)
    data = read_scenario_file(path)
    errors = scenario_errors(data, source=str(path))
    if errors:
        raise errors[0]
    return scenario_from_dict(data, source=str(path))


def read_scenario_file(path: str | Path) -> Any:
    """The parsed YAML of a scenario file, not yet validated (``name`` defaults to the file's
    stem); an unreadable, empty or non-YAML file is a one-line :class:`ScenarioError`."""
    path = Path(path)
    source = str(path)
    try:
        data = read_yaml(path)
    except YamlError as exc:
        raise ScenarioError(source, exc.key, exc.problem) from None
    if data is None:
        raise ScenarioError(source, "", "the file is empty")
    if isinstance(data, dict) and "name" not in data:
        data = {**data, "name": path.stem}
    return data


def read_yaml(path: Path) -> Any:
    """The YAML document in ``path`` (UTF-8, see :func:`fleet.envs.yaml_safe.load_yaml`); every
    problem is a :class:`YamlError`."""
    try:
        raw = path.read_bytes()
    except OSError as exc:
        raise YamlError("", f"cannot read file ({exc.strerror})") from None
    try:
        text = raw.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        line = raw[: exc.start].count(b"\n") + 1
        raise YamlError(
            "", f"not UTF-8 text (byte 0x{raw[exc.start]:02x} at line {line})"
        ) from None
    try:
        return load_yaml(text)
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        where = f" at line {mark.line + 1}" if mark else ""
        raise YamlError("", f"not valid YAML{where}") from None


def as_scenario(scenario: Scenario | str | Path) -> Scenario:
    return scenario if isinstance(scenario, Scenario) else load_scenario(scenario)


# ---------------------------------------------------------------- cross checks
def _inside_world(scn: Scenario, point: Vec3) -> bool:
    return all(0.0 <= p <= b for p, b in zip(point, scn.world.bounds, strict=True))


def _cross_check(scn: Scenario) -> None:
    """Raise the first of :func:`_cross_errors`."""
    for err in _cross_errors(scn):
        raise err


def _cross_errors(scn: Scenario) -> Iterator[ScenarioError]:
    """Every problem the schema alone cannot see, in the order of the file's keys."""
    src, bounds = scn.source, scn.world.bounds
    fail = lambda key, msg: ScenarioError(src, key, msg)  # noqa: E731
    u, t = scn.uavs, scn.targets
    for name, region in (("uavs.start", u.start), ("targets.region", t.region)):
        if not (_inside_world(scn, region.low) and _inside_world(scn, region.high)):
            yield fail(
                name,
                f"region {list(region.low)}..{list(region.high)} is outside the "
                f"world {list(bounds)}",
            )
    if u.positions is not None:
        if len(u.positions) != u.count:
            yield fail("uavs.positions", f"{len(u.positions)} positions for {u.count} UAVs")
        for i, p in enumerate(u.positions):
            if not _inside_world(scn, p):
                yield fail(f"uavs.positions[{i}]", f"{list(p)} is outside the world {list(bounds)}")
    if t.points is not None:
        if len(t.points) != t.count:
            yield fail("targets.points", f"{len(t.points)} points for count {t.count}")
        for i, p in enumerate(t.points):
            if not _inside_world(scn, p):
                yield fail(f"targets.points[{i}]", f"{list(p)} is outside the world {list(bounds)}")
    if t.mode == "common" and t.count != 1:
        yield fail("targets.count", "mode 'common' has exactly one target (count: 1)")
    if u.step * 2 > min(bounds):
        yield fail("uavs.step", f"step {u.step} is too large for the world {list(bounds)}")
    if u.radius * 2 >= u.step * 4:
        yield fail("uavs.radius", "radius must be below twice the step length")
    yield from _start_distance_errors(scn)
    for i, st in enumerate(scn.curriculum.stages):
        bad = set(st.overrides) - set(Scenario.model_fields) - {"source"}
        fixed = sorted({"curriculum", "training"} & set(st.overrides))
        if bad or fixed:
            key = sorted(bad)[0] if bad else fixed[0]
            yield fail(f"curriculum.stages[{i}].overrides.{key}", "unknown or not overridable key")
    yield from _mesh_errors(scn)
    if (
        scn.layout.plugin != "random"
        or scn.wind.model != "power_law"
        or scn.layout.params
        or scn.wind.params
    ):
        from .plugins import plugin_errors  # imports only what the file names

        yield from plugin_errors(scn)


def _start_distance_errors(scn: Scenario) -> Iterator[ScenarioError]:
    """``targets.min_start_distance`` beyond the farthest a point of ``targets.region`` can be
    from ``uavs.start`` (or ``uavs.positions``): no layout could ever place a target."""
    t, u = scn.targets, scn.uavs
    if t.points is not None or scn.layout.plugin != "random" or t.min_start_distance == 0:
        return  # fixed targets ignore the distance; a plugin may propose targets of its own
    starts = (
        [(p, p) for p in u.positions] if u.positions is not None else [(u.start.low, u.start.high)]
    )
    farthest = max(_farthest(lo, hi, t.region.low, t.region.high) for lo, hi in starts)
    if t.min_start_distance > farthest:
        yield ScenarioError(
            scn.source,
            "targets.min_start_distance",
            (
                f"{t.min_start_distance:g} is more than any point of targets.region can be from "
                f"the UAVs' starts (at most {farthest:.1f})"
            ),
        )


def _farthest(lo_a: Vec3, hi_a: Vec3, lo_b: Vec3, hi_b: Vec3) -> float:
    """The largest distance between a point of box a and a point of box b."""
    return math.dist(
        (0.0, 0.0, 0.0),
        [max(hb - la, ha - lb) for la, ha, lb, hb in zip(lo_a, hi_a, lo_b, hi_b, strict=True)],
    )


def _mesh_errors(scn: Scenario) -> Iterator[ScenarioError]:
    """Every mesh must load (trimesh installed, a readable file with triangles)."""
    meshes = [(i, o) for i, o in enumerate(scn.obstacles.fixed) if isinstance(o, MeshSpec)]
    if not meshes:
        return
    from .geometry import MeshError, load_mesh

    for i, spec in meshes:
        try:
            load_mesh(spec.file)
        except MeshError as exc:
            yield ScenarioError(scn.source, f"obstacles.fixed[{i}].file", str(exc))
