"""Scenario files: reading, validating and checking one YAML file that describes a plant and task.

A scenario is parsed into :class:`~fleet.envs.schema.Scenario`, a strict, typed and validated
object (the models are :mod:`fleet.envs.schema`'s; they are re-exported here, so
``from fleet.envs.scenario import Scenario, load_scenario, ScenarioError`` works). Anything wrong
in the file raises :class:`ScenarioError` whose message is one line naming the file, the key and
what is wrong, for example::

    scenarios/bad.yaml: targets.count: must be >= 1 (got 0)

Beyond the schema, a scenario is checked across its fields (a start region outside the world,
a stage that changes the number of UAVs), its meshes must load, and the plugins named in
``layout.plugin`` and ``wind.model`` must resolve and take their parameters (see
:mod:`fleet.envs.plugins`). Relative paths are read from the scenario file's folder (see
:mod:`fleet.envs.schema`).
"""

from __future__ import annotations

import math
import reprlib
from collections.abc import Iterator
from importlib import resources
from pathlib import Path
from typing import Any

import yaml
from pydantic import ValidationError

from . import schema
from .geometry import MeshError, load_mesh
from .plugins import plugin_errors
from .schema import (
    MAX_EPISODE_STEPS,
    MAX_GRID_CELLS,
    MAX_MAGNITUDE,
    MAX_RANDOM_OBSTACLES,
    MAX_REWARD,
    MAX_SEED,
    MAX_TARGETS,
    MAX_UAVS,
    MAX_WIND_KMH,
    SHAPE_NAMES,
    Battery,
    BoxSpec,
    BuildingsGen,
    CapsuleSpec,
    ChimneysGen,
    Curriculum,
    CylinderSpec,
    Episode,
    GeneratorSpec,
    Gusts,
    Int,
    LayoutSpec,
    MeshSpec,
    NonNegative,
    Obstacles,
    ObstacleSpec,
    Positive,
    PowerLinesGen,
    Range,
    Real,
    Region,
    Region2D,
    Reward,
    Rewards,
    Scenario,
    ScenarioError,
    Sensing,
    SphereSpec,
    Stage,
    Targets,
    Uavs,
    Vec3,
    Wind,
    World,
    deep_merge,
)
from .yaml_safe import YamlError, load_yaml

__all__ = [
    "MAX_EPISODE_STEPS",
    "MAX_GRID_CELLS",
    "MAX_MAGNITUDE",
    "MAX_RANDOM_OBSTACLES",
    "MAX_REWARD",
    "MAX_SEED",
    "MAX_TARGETS",
    "MAX_UAVS",
    "MAX_WIND_KMH",
    "SCENARIO_PACKAGE",
    "SHAPE_NAMES",
    "Battery",
    "BoxSpec",
    "BuildingsGen",
    "CapsuleSpec",
    "ChimneysGen",
    "Curriculum",
    "CylinderSpec",
    "Episode",
    "GeneratorSpec",
    "Gusts",
    "Int",
    "LayoutSpec",
    "MeshSpec",
    "NonNegative",
    "ObstacleSpec",
    "Obstacles",
    "Positive",
    "PowerLinesGen",
    "Range",
    "Real",
    "Region",
    "Region2D",
    "Reward",
    "Rewards",
    "Scenario",
    "ScenarioError",
    "Sensing",
    "SphereSpec",
    "Stage",
    "Targets",
    "Uavs",
    "Vec3",
    "Wind",
    "World",
    "as_scenario",
    "format_error",
    "load_scenario",
    "read_scenario_file",
    "read_yaml",
    "scenario_errors",
    "scenario_from_dict",
    "scenario_path",
    "shipped_scenarios",
]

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
    merged = deep_merge(scn.model_dump(exclude={"source", "curriculum"}), stage.overrides)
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
    ):  # resolving imports only the plugins the file names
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
    for i, spec in meshes:
        try:
            load_mesh(spec.file)
        except MeshError as exc:
            yield ScenarioError(scn.source, f"obstacles.fixed[{i}].file", str(exc))


schema.install_stage_loader(scenario_from_dict)  # Scenario.at_stage validates a stage as a file
