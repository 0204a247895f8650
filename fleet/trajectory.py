"""The trajectory export (``fleet eval --export traj.json``): its format, stated once; its reader.

The format is the pydantic models below, in the style of the scenario schema: strict types,
finite numbers within ±``MAX_MAGNITUDE``, every key fleet writes named, and the vocabularies
(outcomes, crash kinds, obstacle shapes, target modes) taken from the env's own definitions.
Its JSON Schema (:func:`json_schema`) is written from them to
``docs/guide/trajectory.schema.json`` (``python -m fleet.trajectory FILE``; a test keeps it
current). What a JSON Schema cannot say is checked after the types (:func:`_episode_problem`):
each UAV's arrays agree in length, its positions lie in the world (the last may lie outside, by
less than one world side: a flight that left the world ends there), its assigned points, its
actions and the inspections index what exists.

Every reader (``fleet view``, ``scripts/failures.py``, :func:`fleet.replay.replay_exported`) goes
through :func:`read_export` or :func:`validate_export`; a damaged export is a
:class:`TrajectoryError`, one line that names the file and the key (``episodes[3].uavs[1].
positions[12][0]``, the episode and the UAV by their place in the file), like a scenario error.

Readable versions: :data:`EXPORT_VERSION` (1, every export fleet has written). Keys added since
the first export (``assigned``, ``battery``, ``inspected_at``, a mesh's ``vertices`` and
``faces``, ``action_offsets``, a UAV's ``point_oracle_length`` and ``point_oracle_turns``) are
optional, so an older export still opens.
"""

from __future__ import annotations

import dataclasses
import json
import sys
from pathlib import Path
from typing import Annotated, Any, Literal, get_args

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, StrictBool, ValidationError, field_validator

from fleet.envs.outcomes import CRASH_KINDS, OUTCOMES
from fleet.envs.scenario import format_error
from fleet.envs.schema import MAX_EPISODE_STEPS, MAX_MAGNITUDE, MAX_TARGETS, MAX_UAVS, Targets
from fleet.envs.shapes import SHAPES

EXPORT_FORMAT = "fleet-trajectories"
EXPORT_VERSION = 1
#: the largest export read (bytes): a hundred station episodes are about 40 MB
MAX_EXPORT_BYTES = 2**30
#: the most obstacles and mesh vertices of one scene, and characters of a name
MAX_OBSTACLES = 100_000
MAX_VERTICES = 10_000_000
MAX_TEXT = 200
#: how far inside the world a position must lie: rounding of its float coordinates
WORLD_TOLERANCE = 1e-6

SCHEMA_PATH = Path("docs/guide/trajectory.schema.json")


class TrajectoryError(ValueError):
    """An export that cannot be read. ``str(err)`` is one line: ``file: key: problem``."""

    def __init__(self, source: str, key: str, problem: str) -> None:
        self.source, self.key, self.problem = source, key, problem
        super().__init__(f"{source}: {key}: {problem}" if key else f"{source}: {problem}")


# ---------------------------------------------------------------------- value types
Num = Annotated[float, Field(strict=True, ge=-MAX_MAGNITUDE, le=MAX_MAGNITUDE)]
Count = Annotated[int, Field(strict=True, ge=0)]
Vec3 = tuple[Num, Num, Num]
Text = Annotated[str, Field(strict=True, max_length=MAX_TEXT)]
Fraction = Annotated[float, Field(strict=True, ge=0.0, le=1.0)]
Index = Annotated[int, Field(strict=True, ge=-1)]
Offset = Annotated[int, Field(strict=True, ge=-1_000, le=1_000)]
Outcome = Literal[OUTCOMES]  # type: ignore[valid-type]
#: UAVs are named as the env names its agents
AGENT_PATTERN = r"^uav_[0-9]{1,6}$"


class _Strict(BaseModel):
    """Every key named: an unknown key is an error."""

    model_config = ConfigDict(extra="forbid", allow_inf_nan=False, use_attribute_docstrings=True)


class _Open(BaseModel):
    """Keys beyond those named are kept unchecked (a caller's metadata, a newer env's keys)."""

    model_config = ConfigDict(extra="allow", allow_inf_nan=False, use_attribute_docstrings=True)


# ---------------------------------------------------------------------- the scene
class Obstacle(_Open):
    """One obstacle as ``env.scene()`` writes it (:meth:`fleet.envs.shapes.Obstacle.to_dict`):
    the fields every shape has, then its shape's own (a mesh's ``file``, ``scale``,
    ``position``), each checked against the shape's class."""

    shape: Text = Field(json_schema_extra={"examples": ["box", "cylinder", "capsule"]})
    """A registered obstacle shape (fleet.envs.shapes.SHAPES: box, cylinder, capsule, sphere,
    mesh, and any a plugin registers)."""
    center: Vec3
    sizes: list[Num] = Field(min_length=1, max_length=3)
    yaw: Num = 0.0
    """Degrees about z."""
    kind: Text = ""
    """What it depicts (building, tower, line, ...; plugins name their own): shown as text."""
    axis: Vec3 | None = None
    """A capsule's unit direction."""
    vertices: list[Vec3] | None = Field(None, max_length=MAX_VERTICES)
    """A mesh's vertices (V, 3), world coordinates."""
    faces: list[tuple[Count, Count, Count]] | None = Field(None, max_length=MAX_VERTICES)
    """A mesh's triangles (F, 3), indices into ``vertices``."""

    @field_validator("shape")
    @classmethod
    def _registered(cls, value: str) -> str:
        if value not in SHAPES:
            known = ", ".join(sorted(SHAPES))
            raise ValueError(f"unknown obstacle shape (known: {known})")
        return value


class Target(_Strict):
    position: Vec3
    inspected: StrictBool = False
    """Inspected by the end of the episode."""


class SceneUavs(_Open):
    radius: Annotated[Num, Field(gt=0)] = 0.4
    starts: list[Vec3] | None = None
    positions: list[Vec3] | None = None
    """Final positions."""
    alive: list[StrictBool] | None = None
    assigned: list[Index] | None = None


class Scene(_Open):
    """``env.scene()`` at the episode's end (cells)."""

    scenario: Text | None = None
    bounds: tuple[
        Annotated[Num, Field(gt=0)], Annotated[Num, Field(gt=0)], Annotated[Num, Field(gt=0)]
    ]
    """The world's box, from the origin (cells)."""
    obstacles: list[Obstacle] = Field(default_factory=list, max_length=MAX_OBSTACLES)
    targets: list[Target] = Field(default_factory=list, max_length=MAX_TARGETS)
    target_radius: Annotated[Num, Field(ge=0)] = 1.0
    target_mode: Literal[get_args(Targets.model_fields["mode"].annotation)] | None = None  # type: ignore[valid-type]
    assignment: Text | None = None
    uavs: SceneUavs | None = None
    wind_kmh: Vec3 | None = None
    """The episode's base wind (km/h)."""
    step: Count | None = None


# ---------------------------------------------------------------------- flights and episodes
class Uav(_Strict):
    """One UAV's flight: its positions (T, 3), the T - 1 actions between them, the point it was
    assigned at each position, its outcome, and the flight's numbers."""

    agent: Annotated[str, Field(strict=True, pattern=AGENT_PATTERN)]
    outcome: Outcome | None = None
    """How the flight ended (None: still flying when the record ends)."""
    crash: Text | None = Field(None, json_schema_extra={"examples": ["obstacle", "ground"]})
    """The crash kind of a crashed flight (fleet.envs.outcomes.CRASH_KINDS), else None."""
    return_: Num = Field(0.0, alias="return")
    energy: Num = 0.0
    positions: list[Vec3] = Field(min_length=1, max_length=MAX_EPISODE_STEPS + 1)
    actions: list[Count] = Field(default_factory=list, max_length=MAX_EPISODE_STEPS)
    """The action of each move (an index into ``action_offsets``); empty: not recorded."""
    assigned: list[Index] = Field(default_factory=list, max_length=MAX_EPISODE_STEPS + 1)
    """The point (index into the scene's targets) assigned at each position; -1: none."""
    battery: list[Fraction] | None = Field(None, max_length=MAX_EPISODE_STEPS + 1)
    """The battery fraction at each position (a replayed export)."""
    length: Num | None = None
    turns: Count | None = None
    first_leg_steps: Count | None = None
    first_leg_length: Num | None = None
    first_leg_turns: Count | None = None
    oracle_length: Num | None = None
    oracle_turns: Count | None = None
    point_oracle_length: Num | None = None
    """The oracle's shortest flight from the start to the point this UAV inspected first."""
    point_oracle_turns: Count | None = None

    model_config = ConfigDict(populate_by_name=True)

    @field_validator("crash")
    @classmethod
    def _crash_kind(cls, value: str | None) -> str | None:
        if value is not None and value not in CRASH_KINDS[1:]:
            known = ", ".join(k for k in CRASH_KINDS if k)
            raise ValueError(f"unknown crash kind (known: {known})")
        return value


class Episode(_Strict):
    episode: Count
    seed: Count
    """The seed of ``env.reset(seed=...)``: it and the actions replay the flights."""
    steps: Count
    targets_inspected: Count | None = None
    targets: Count | None = None
    """How many points the episode had."""
    scene: Scene
    uavs: list[Uav] = Field(min_length=1, max_length=MAX_UAVS)
    inspected_at: list[tuple[Count, Count] | None] | None = Field(None, max_length=MAX_TARGETS)
    """For each of the scene's targets: [step, uav index] of its inspection, or None."""


class TrajectoryExport(_Open):
    """A trajectory export: what ``fleet eval --export`` writes and ``fleet view`` reads. Keys
    beside these are the caller's metadata, kept as they are."""

    format: Literal["fleet-trajectories"]
    version: int = Field(strict=True, json_schema_extra={"enum": [EXPORT_VERSION]})
    """The format's version: 1."""
    run: Text | None = None
    scenario: Text | None = None
    learner: Text | None = None
    policy: Text | None = None
    train_seed: Count | None = None
    eval_seed: Count | None = None
    oracle: StrictBool | None = None
    uav_step: Num | None = None
    action_offsets: list[tuple[Offset, Offset, Offset]] | None = Field(None, max_length=1_000)
    """The move (steps per axis) of each action."""
    episodes: list[Episode] = Field(default_factory=list)

    @field_validator("version")
    @classmethod
    def _known_version(cls, value: int) -> int:
        if value != EXPORT_VERSION:
            raise ValueError(
                f"unknown version (this fleet reads version {EXPORT_VERSION}; a newer fleet "
                "wrote it?)"
            )
        return value


# ---------------------------------------------------------------------- checks across keys
def _shape_problem(o: Obstacle) -> tuple[str, str] | None:
    """``(key, problem)`` of an obstacle's own keys: one its shape class does not have, or a
    value of a type the field does not take (None: fine)."""
    fields = {f.name: f for f in dataclasses.fields(SHAPES[o.shape])}
    for key, value in (o.model_extra or {}).items():
        name = key if key.isidentifier() else repr(key[:40])
        if key not in fields:
            return name, f"unknown key (shape {o.shape} has no such field)"
        if not _plain_ok(value, fields[key].default):
            return name, f"not a value of its type (got {str(value)[:40]!r})"
    return None


def _plain_ok(value: Any, default: Any) -> bool:
    """Whether ``value`` is of the kind of a shape field whose default is ``default``."""
    if isinstance(default, str):
        return isinstance(value, str) and len(value) <= 4096
    if isinstance(default, tuple):
        return isinstance(value, list) and len(value) <= 16 and all(_finite(v) for v in value)
    return _finite(value)


def _finite(v: Any) -> bool:
    return (
        isinstance(v, int | float)
        and not isinstance(v, bool)
        and abs(float(v)) <= MAX_MAGNITUDE  # NaN compares False
    )


def _uav_problem(u: Uav, bounds: np.ndarray, n_targets: int, n_actions: int) -> str | None:
    """``key: problem`` of a UAV's arrays that disagree or point at nothing (None: fine)."""
    n = len(u.positions)
    if u.actions and len(u.actions) != n - 1:
        return f"actions: {len(u.actions)} actions for {n} positions (one fewer expected)"
    for key in ("assigned", "battery"):
        values = getattr(u, key)
        if values and len(values) != n:
            return f"{key}: {len(values)} values for {n} positions"
    bad = next((k for k, a in enumerate(u.actions) if a >= n_actions), None)
    if bad is not None:
        return f"actions[{bad}]: no action {u.actions[bad]} (there are {n_actions})"
    bad = next((k for k, g in enumerate(u.assigned) if g >= n_targets), None)
    if bad is not None:
        return f"assigned[{bad}]: no point {u.assigned[bad]} (the scene has {n_targets})"
    return _world_problem(np.asarray(u.positions, dtype=float), bounds)


def _world_problem(pos: np.ndarray, bounds: np.ndarray) -> str | None:
    """Positions outside the world's box: every one but the last (a flight that left the world
    ends outside it, by less than one world side)."""
    margin = np.where(np.arange(len(pos))[:, None] == len(pos) - 1, bounds.max(), 0.0)
    margin = margin + WORLD_TOLERANCE
    outside = ((pos < -margin) | (pos > bounds + margin)).any(axis=1)
    if not outside.any():
        return None
    k = int(outside.argmax())
    where = [round(float(v), 3) for v in pos[k]]
    box = [round(float(v), 3) for v in bounds]
    return f"positions[{k}]: {where} is outside the world (0 to {box})"


def _episode_problem(ep: Episode, n_actions: int) -> tuple[str, str] | None:
    """``(key, problem)`` of the first check across keys that ``ep`` fails (None: none)."""
    scene = ep.scene
    for j, o in enumerate(scene.obstacles):
        if (o.vertices is None) != (o.faces is None):
            return f"scene.obstacles[{j}]", "vertices and faces come together"
        if o.faces and o.vertices is not None and max(max(f) for f in o.faces) >= len(o.vertices):
            return f"scene.obstacles[{j}].faces", f"an index beyond its {len(o.vertices)} vertices"
        found = _shape_problem(o)
        if found:
            return f"scene.obstacles[{j}].{found[0]}", found[1]
    bounds, n_targets = np.asarray(scene.bounds, dtype=float), len(scene.targets)
    for i, u in enumerate(ep.uavs):
        problem = _uav_problem(u, bounds, n_targets, n_actions)
        if problem:
            key, _, text = problem.partition(": ")
            return f"uavs[{i}].{key}", text
    if ep.inspected_at is not None:
        if len(ep.inspected_at) != n_targets:
            return "inspected_at", f"{len(ep.inspected_at)} entries for {n_targets} targets"
        for k, at in enumerate(ep.inspected_at):
            if at is not None and at[1] >= len(ep.uavs):
                return f"inspected_at[{k}]", f"no UAV {at[1]} (the episode has {len(ep.uavs)})"
    return None


# ---------------------------------------------------------------------- reading
def validate_export(data: Any, source: str) -> TrajectoryExport:
    """``data`` (parsed JSON) as a trajectory export; :class:`TrajectoryError` naming
    ``source`` and the first bad key otherwise."""
    if not isinstance(data, dict) or data.get("format") != EXPORT_FORMAT:
        raise TrajectoryError(
            source,
            "",
            f'not a trajectory export (no "format": "{EXPORT_FORMAT}"; write one with '
            "fleet eval RUN --export FILE)",
        )
    try:
        export = TrajectoryExport.model_validate(data)
    except ValidationError as exc:
        key, problem = format_error(dict(exc.errors()[0]))
        raise TrajectoryError(source, key, problem) from None
    n_actions = len(export.action_offsets) if export.action_offsets else 27
    for k, ep in enumerate(export.episodes):
        found = _episode_problem(ep, n_actions)
        if found:
            raise TrajectoryError(source, f"episodes[{k}].{found[0]}", found[1])
    return export


def read_export(path: Path | str) -> TrajectoryExport:
    """The trajectory export in the file ``path``, validated; :class:`TrajectoryError` (one
    line) when it is none, or is damaged."""
    path = Path(path)
    try:
        size = path.stat().st_size
        if path.is_dir():
            raise TrajectoryError(str(path), "", "is a folder, not a trajectory export")
        if size > MAX_EXPORT_BYTES:
            raise TrajectoryError(str(path), "", f"{size} bytes, more than an export holds")
        data = json.loads(path.read_bytes())
    except FileNotFoundError:
        raise TrajectoryError(str(path), "", "no such file") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise TrajectoryError(str(path), "", f"cannot read it ({exc})") from None
    except json.JSONDecodeError as exc:
        raise TrajectoryError(str(path), "", f"not JSON ({exc.msg}, line {exc.lineno})") from None
    except RecursionError:
        raise TrajectoryError(str(path), "", "not JSON (nested too deeply)") from None
    return validate_export(data, str(path))


# ---------------------------------------------------------------------- the JSON Schema
def json_schema() -> dict[str, Any]:
    """The JSON Schema of the export (draft 2020-12), as pydantic writes it from the models."""
    schema = TrajectoryExport.model_json_schema(by_alias=True)
    return {
        "$schema": "https://json-schema.org/draft/2020-12/schema",
        **schema,
    }


def schema_text() -> str:
    """:func:`json_schema` as the committed file holds it."""
    return json.dumps(json_schema(), indent=1, sort_keys=True, ensure_ascii=False) + "\n"


if __name__ == "__main__":  # python -m fleet.trajectory docs/guide/trajectory.schema.json
    Path(sys.argv[1] if len(sys.argv) > 1 else SCHEMA_PATH).write_text(schema_text())
