"""The scenario schema: the typed, validated models a scenario file is parsed into.

:class:`Scenario` is a whole plant and task; each section of the file is a model of its own
(:class:`World`, :class:`Obstacles` with the obstacle specs :data:`ObstacleSpec` and the random
generators :data:`GeneratorSpec`, :class:`LayoutSpec`, :class:`Uavs`, :class:`Flight`,
:class:`Targets`, :class:`Wind`, :class:`Battery`, :class:`Rewards`, :class:`Episode`,
:class:`Sensing`, :class:`Curriculum`). Every model is strict (pydantic, ``extra="forbid"``,
frozen). Reading a file, the checks across fields and those that need the plant (meshes load,
plugins resolve) are :mod:`fleet.envs.scenario`'s; this module imports nothing of the plant.

Units: lengths are grid cells (one cell = one metre of the plant model), angles in
degrees, wind speeds in km/h, time in environment steps.

Every number must be finite, and an integer key takes a whole number, never ``true``/``false``
or ``3.0``. The stated limits (:data:`MAX_GRID_CELLS` and the ``MAX_*`` constants below) keep
every array an episode allocates bounded; the world's grid is checked before anything is built.

Paths in a scenario (a mesh's ``file``; a ``file`` or ``*_file`` key in ``layout.params`` or
``wind.params``) are relative to the scenario file (the validation context's ``base_dir``) and
stored absolute, so a loaded scenario (and a run's ``config.json``) works from any directory.
"""

from __future__ import annotations

import copy
import math
import numbers
from collections.abc import Callable
from pathlib import Path
from typing import Annotated, Any, Literal, get_args

from pydantic import (
    AfterValidator,
    BaseModel,
    BeforeValidator,
    ConfigDict,
    Field,
    StrictBool,
    StrictFloat,
    ValidationInfo,
    field_validator,
    model_validator,
)

from .geo import Geo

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
    """The folder relative paths are read from: the validation context's ``base_dir``."""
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
    spares: Literal["hold", "land"] = Field(
        "hold",
        description="What a spare (a flying UAV that no point is left for, `matching`) does: "
        "`hold` its position, or `land`: where the column below it is clear (an FCL sweep of "
        "its descent) its flight ends at once with the outcome `landed` (a success), charged "
        "the battery of its descent to the ground; above a structure it first flies to the "
        "nearest spot whose column is clear (a `landing` crash if there is none).",
    )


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
    """Rewards of the paper's Algorithm 2. Each step: ``climb_weight * |z - z_target|`` (a penalty
    when negative) + ``target_weight * (d_prev - progress_discount * d)`` (times ``d0 / d``, capped
    at ``proximity_cap``, when ``proximity_scaling``; ``progress_discount`` 1 is the paper's term,
    the learner's γ makes it potential-based shaping), ``idle`` when the UAV did not move, and
    ``step`` on every step (a time cost; 0 in the paper), ``energy`` per unit of battery used in the
    step (0 in the paper), ``turn`` each step whose commanded move differs from the last one (0 in
    the paper, which counts these rotations; the first move is free), ``length`` per cell of the
    commanded move (0 in the paper; a diagonal move covers √2 or √3 cells, so the shortest flight
    pays least), ``separation * sum_j max(0, 1 - d_j / separation_radius)`` over the flying
    teammates j within ``separation_radius`` (0 in the paper; a penalty for flying close to a
    teammate); then ``reach``, ``crash``, ``timeout`` or ``battery_empty`` at the end. ``team:
    true`` gives every UAV the fleet's mean reward. ``distance``: ``euclidean`` (the paper) measures
    ``d`` in a straight line; ``geodesic`` counts the moves around the obstacles
    (:mod:`fleet.envs.navigation`); ``octile`` is the length of the shortest flight on the UAV's
    26-move lattice through free space (:func:`fleet.envs.kinematics.octile`): a move along such a
    flight gains its full length, a sideways one loses at once (the straight line barely notices a
    sideways move far from the goal)."""

    climb_weight: Reward = -0.07
    target_weight: Reward = 2.0
    distance: Literal["euclidean", "geodesic", "octile"] = "euclidean"
    proximity_scaling: StrictBool = False
    proximity_cap: Real = Field(5.0, ge=1, le=MAX_REWARD)
    progress_discount: Real = Field(
        1.0,
        ge=0,
        le=1,
        description=(
            "γ_p in the progress term ``target_weight · (d_prev − γ_p d)``: 1 is the paper's "
            "term. Set to the learner's ``dqn.gamma`` it is potential-based shaping (Ng, Harada "
            "& Russell, ICML 1999, with the potential ``−target_weight · d``): it still pays "
            "every cell of progress, but no longer decides which flight is best, so a diagonal "
            "that gains more straight-line distance now is no longer worth a detour."
        ),
    )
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
    keeps the UAV clear, but a UAV anywhere in it, drifted by the wind, may not be.
    ``teammate_mask_cells``: the env's action mask (``infos[agent]["action_mask"]``) rules out
    the moves that end within this many cells of a teammate the observation lists, at its
    position or where its last move takes it next (0 = no teammate part)."""

    neighbors: Int = Field(3, ge=0, le=MAX_UAVS)
    ray_range: Int = Field(8, ge=1, le=32)
    clearance_range: Real = Field(8.0, gt=0)
    neighbor_range: Real = Field(20.0, gt=0)
    occupancy_margin: Real = Field(0.0, ge=0, le=4)
    teammate_mask_cells: Real = Field(
        1.5,
        ge=0,
        le=10,
        description="Cells: the env's action mask rules out the moves ending within this of a "
        "listed teammate (at its position or where its last move takes it; 0 = no teammate "
        "part). fleet's learners apply it where `training.dqn.mask_teammates` is the same.",
    )


class Flight(_Strict):
    """How far one decision flies. ``macro_cells: 1`` (the default, the paper's): a decision is
    one move of one cell. ``macro_cells: k > 1``: a decision is a *macro-move*, the commanded
    move repeated for up to ``k`` cells. Each cell is a physics step of its own (wind drift,
    battery drain, the FCL sweep, the step limit and the reward terms, summed over the cells),
    so a macro-move into a wall crashes at the wall. The move stops early, for the whole fleet,
    after the cell where a flight ends, a point is inspected or the assignment changes; where a
    UAV came level with its goal's coordinate on an axis it was closing (one more cell would
    overshoot);
    where a UAV came within ``stop_clearance`` cells of an obstacle, the ground or the world's
    edge it flies towards (with ``stop_drift``, also of an obstacle that the cell it actually
    flew, wind drift included, closed on); or where
    two UAVs came within ``stop_separation`` cells of each other, closing (where
    ``uavs.mutual_collisions`` is on). ``infos[agent]["cells"]`` is
    the number of cells the step flew; the learners discount a transition by γ^cells.

    ``asynchronous: true`` lets each UAV fly its own macro-moves (the asynchronous macro-action
    setting of Xiao, Hoffman & Amato, CoRL 2019): every env step flies one cell for everybody,
    a UAV's macro-move ends on its own events only (it inspected a point, its goal changed, it
    came level with its goal on an axis, an obstacle, the ground or the edge ahead within
    ``stop_clearance`` (with ``stop_drift``, an obstacle the drift closes on), a teammate
    closing within ``stop_separation``, or ``macro_cells`` cells flown) and the others fly on.
    ``infos[agent]["decides"]`` says whether the UAV's next action is read; the actions of the
    others are ignored (they fly their move on)."""

    macro_cells: Int = Field(
        1,
        ge=1,
        le=32,
        description="Cells one decision flies at most (1 = one cell per decision, the paper).",
    )
    stop_clearance: Real = Field(
        2.0,
        ge=0,
        le=32,
        description="A macro-move stops where a UAV's clearance to an obstacle ahead of it "
        "falls below this (cells).",
    )
    stop_drift: bool = Field(
        False,
        description="A macro-move also stops where the cell it actually flew (wind drift "
        "included) closed on an obstacle within `stop_clearance` (false: only an obstacle ahead "
        "of the commanded move stops it).",
    )
    stop_separation: Real = Field(
        3.0,
        ge=0,
        le=32,
        description="A macro-move stops where two flying UAVs close in within this (cells; "
        "with `uavs.mutual_collisions`).",
    )
    asynchronous: bool = Field(
        False,
        description="Each UAV flies its own macro-moves: an env step is one cell, a UAV's move "
        'ends on its own events and the others fly on; `infos[agent]["decides"]` marks the '
        "UAVs whose next action is read (false: a macro-move stops for the whole fleet).",
    )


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
    flight: Flight = Flight()
    targets: Targets = Targets()
    wind: Wind = Wind()
    battery: Battery = Battery()
    rewards: Rewards = Rewards()
    episode: Episode = Episode()
    sensing: Sensing = Sensing()
    curriculum: Curriculum = Curriculum()
    training: dict[str, Any] = {}
    geo: Geo | None = None
    source: str = Field("<dict>", exclude=True)

    @property
    def n_agents(self) -> int:
        return self.uavs.count

    @property
    def n_stages(self) -> int:
        return max(1, len(self.curriculum.stages))

    def at_stage(self, stage: int) -> Scenario:
        """This scenario with the overrides of curriculum stage ``stage`` merged in, validated and
        checked as a file is (by the loader, :func:`fleet.envs.scenario.scenario_from_dict`)."""
        if not self.curriculum.stages:
            return self
        if not 0 <= stage < len(self.curriculum.stages):
            raise ScenarioError(self.source, "curriculum.stages", f"no stage {stage}")
        overrides = self.curriculum.stages[stage].overrides
        if not overrides:
            return self
        if _stage_loader is None:  # importing fleet.envs imports the loader: not seen through it
            raise RuntimeError("no scenario loader installed (import fleet.envs.scenario)")
        data = deep_merge(self.model_dump(exclude={"source"}), overrides)
        try:
            return _stage_loader(data, self.source)
        except ScenarioError as err:
            key = f"curriculum.stages[{stage}].overrides.{err.key}"
            raise ScenarioError(self.source, key, err.problem) from None

    @property
    def final(self) -> Scenario:
        """The scenario at its last curriculum stage (the full difficulty)."""
        return self.at_stage(len(self.curriculum.stages) - 1) if self.curriculum.stages else self


def deep_merge(base: dict[str, Any], over: dict[str, Any]) -> dict[str, Any]:
    """``base`` with ``over`` merged in (a copy): nested mappings merge, anything else is
    replaced (a curriculum stage's ``overrides``)."""
    out = copy.deepcopy(base)
    for key, value in over.items():
        if isinstance(value, dict) and isinstance(out.get(key), dict):
            out[key] = deep_merge(out[key], value)
        else:
            out[key] = copy.deepcopy(value)
    return out


#: ``(data, source) -> Scenario``: how :meth:`Scenario.at_stage` validates a stage's merged data.
#: The loader installs its :func:`fleet.envs.scenario.scenario_from_dict` when it is imported (the
#: schema, then the checks across fields and those that need the plant), which this module cannot
#: import without a cycle.
_stage_loader: Callable[[dict[str, Any], str], Scenario] | None = None


def install_stage_loader(loader: Callable[[dict[str, Any], str], Scenario]) -> None:
    """Make ``loader`` the validation of :meth:`Scenario.at_stage` (see ``_stage_loader``)."""
    global _stage_loader
    _stage_loader = loader
