"""Write docs/guide/scenario-reference.md: every scenario key, from the pydantic schema.

    python scripts/scenario_reference.py           # (re)write the page
    python scripts/scenario_reference.py --check   # exit 1 when the page is stale

The page is built by walking the models of :class:`fleet.envs.scenario.Scenario` field by
field (recursively: nested models become dotted keys, lists of models and tagged unions their
own tables), with each field's type, default, bounds or choices and description. The
``training:`` section, a plain mapping in the scenario schema, is described by
:class:`fleet.settings.TrainSettings`, and its ``dqn:`` by the fields of
:class:`fleet.algorithms.DQNConfig`. A field's description is its own (``Field(description=...)``
or an attribute docstring); where the schema has none, :data:`NOTES` below stands in. The output
depends only on the code, never on the machine or the working directory.
"""

from __future__ import annotations

import argparse
import dataclasses
import re
import sys
import types
import typing
from pathlib import Path
from typing import Any, Literal, Union

import annotated_types as at
from pydantic import BaseModel
from pydantic.fields import FieldInfo
from pydantic_core import PydanticUndefined

ROOT = Path(__file__).resolve().parent.parent
PAGE = ROOT / "docs" / "guide" / "scenario-reference.md"
COMMAND = "python scripts/scenario_reference.py"

#: descriptions of the schema's fields that carry none of their own, by ``Class.field``
#: (a ``Field(description=...)`` in the schema wins over these)
NOTES: dict[str, str] = {
    "Scenario.name": "The scenario's name; a file without one takes its file name.",
    "Scenario.description": "Free text about the plant and the task.",
    "Scenario.geo": "Where the plant lies on Earth, for `fleet plan` (the section below); "
    "no part of an episode.",
    "World.bounds": "Extent `[x, y, z]` of the flight volume `[0, bounds]`, cells; at most 2**24 "
    "cells in all.",
    "Obstacles.fixed": "Obstacles of every episode, one entry each, picked by `shape:` (tables "
    "below).",
    "Obstacles.random": "Generators the `random` layout draws each episode, picked by `kind:` "
    "(tables below).",
    "BoxSpec.center": "Centre of the box, cells.",
    "BoxSpec.size": "Full side lengths along x, y, z (before the yaw), cells.",
    "BoxSpec.yaw": "Turn about z, degrees.",
    "CylinderSpec.base": "Centre of the bottom face (x, y, z0), cells.",
    "CylinderSpec.radius": "Cells.",
    "CylinderSpec.height": "Cells, from `base` up.",
    "CapsuleSpec.start": "One end of the axis (a power line's), cells.",
    "CapsuleSpec.end": "The other end of the axis, cells.",
    "CapsuleSpec.radius": "Cells.",
    "SphereSpec.center": "Centre, cells.",
    "SphereSpec.radius": "Cells.",
    "MeshSpec.file": "An `.stl` or `.obj` file, relative to the scenario file (stored absolute "
    "once loaded).",
    "MeshSpec.position": "Where the file's origin goes, cells.",
    "MeshSpec.scale": "Factor on the vertices.",
    "MeshSpec.yaw": "Turn about z after scaling, degrees.",
    "MeshSpec.kind": "What the mesh depicts (the drawing's colour).",
    "BuildingsGen.count": "`[lo, hi]`: how many buildings an episode has.",
    "BuildingsGen.footprint": "`[lo, hi]` of each side length, cells.",
    "BuildingsGen.height": "`[lo, hi]`, cells.",
    "BuildingsGen.region": "Rectangle in the ground plane that holds the centres.",
    "BuildingsGen.yaw": "`[lo, hi]` of the turn about z, degrees.",
    "ChimneysGen.count": "`[lo, hi]`: how many chimneys an episode has.",
    "ChimneysGen.radius": "`[lo, hi]`, cells.",
    "ChimneysGen.height": "`[lo, hi]`, cells.",
    "ChimneysGen.region": "Rectangle in the ground plane that holds the centres.",
    "PowerLinesGen.count": "`[lo, hi]`: how many spans an episode has.",
    "PowerLinesGen.span": "`[lo, hi]` of the distance between a span's two towers, cells.",
    "PowerLinesGen.tower_radius": "Radius of each tower (a cylinder), cells.",
    "PowerLinesGen.line_height": "`[lo, hi]` of the line's height, cells.",
    "PowerLinesGen.line_radius": "Radius of the line (a capsule), cells.",
    "PowerLinesGen.region": "Rectangle in the ground plane that holds the spans.",
    "Region.low": "Low corner (x, y, z), cells.",
    "Region.high": "High corner (x, y, z), cells, inclusive; equal to `low` on an axis gives a "
    "flat side.",
    "Region2D.low": "Low corner (x, y), cells.",
    "Region2D.high": "High corner (x, y), cells, inclusive.",
    "LayoutSpec.plugin": "`random` (draws `obstacles.random`), a registered layout plugin "
    "(`fleet scenarios list`) or `module:function`.",
    "LayoutSpec.params": "Keyword arguments of the plugin, checked against its signature when "
    "the file is loaded; a `file` or `*_file` value is a path relative to the scenario file.",
    "Uavs.count": "N, the number of UAVs (agents `uav_0` … `uav_{N-1}`).",
    "Uavs.radius": "Radius of each UAV's sphere, cells.",
    "Uavs.step": "Cells per axis per move: an action moves (−1, 0, +1)³ × `step`.",
    "Uavs.start": "Region the starts are drawn in (cell centres with clearance).",
    "Uavs.positions": "Fixed starts, one per UAV, instead of `start`.",
    "Uavs.separation": "Least distance between two starts, cells.",
    "Uavs.mutual_collisions": "`false`: UAVs pass through each other (the paper's code).",
    "Targets.mode": "`common`: every UAV flies to the same target; `shared`: the fleet covers "
    "`count` points, each counted once, for whoever gets there first.",
    "Targets.assignment": "Shared mode: `matching` matches the flying UAVs to the points left at "
    "least total distance, again when a point is inspected or a flight ends (UAVs left over "
    "hold as spares); `nearest` sends every UAV to its nearest point left, every step.",
    "Targets.count": "K, the number of inspection points.",
    "Targets.region": "Region the points are drawn in.",
    "Targets.points": "Fixed points instead of `region`.",
    "Targets.radius": "Inspection radius: a UAV this near its point inspects it, cells.",
    "Targets.clearance": "Least clearance of a point from the obstacles, cells.",
    "Targets.near_structures": "When set, points lie within this band beyond `clearance`: on the "
    "structures, cells.",
    "Targets.min_start_distance": "Least distance of a point from the starts, cells.",
    "Gusts.sigma_kmh": "Standard deviation of the gusts (an Ornstein–Uhlenbeck process on the "
    "wind vector, on top of every model), km/h.",
    "Gusts.tau_steps": "Correlation time of the gusts, steps.",
    "Wind.model": "`power_law`, `field` (a gridded field from a file: `params: {file: "
    "field.npz, scale: 1.0}`), a registered wind plugin or `module:factory`.",
    "Wind.params": "Keyword arguments of the model; a `file` or `*_file` value is a path "
    "relative to the scenario file.",
    "Wind.speed_kmh": "`power_law`: speed at `reference_height`, km/h (the paper: 30).",
    "Wind.speed_jitter_kmh": "`power_law`: the base speed is drawn again each episode with this "
    "spread, km/h.",
    "Wind.direction_deg": "`power_law`: where the wind blows to, degrees from +x "
    "counter-clockwise; `null` = random each episode.",
    "Wind.reference_height": "`power_law`: the height of `speed_kmh`, cells.",
    "Wind.shear_exponent": "`power_law`: speed × (z / `reference_height`) ** `shear_exponent`.",
    "Wind.vertical_kmh": "`power_law`: updraft, km/h.",
    "Wind.gusts": "Gusts on top of every model.",
    "Wind.drift_gain": "Cells of drift per step per km/h of wind.",
    "Battery.capacity": "Energy at the start of a flight.",
    "Battery.hover": "Energy per step.",
    "Battery.horizontal": "Energy per cell flown horizontally.",
    "Battery.climb": "Energy per cell up.",
    "Battery.descend": "Energy per cell down.",
    "Battery.headwind": "Energy per km/h of wind against the motion, per cell flown.",
    "Battery.wind_hover": "Energy per km/h of wind the UAV holds against, per step.",
    "Rewards.climb_weight": "× \\|z − z_target\\| each step (a penalty when negative).",
    "Rewards.target_weight": "× (d_prev − d): the progress towards the target each step.",
    "Rewards.distance": "How `d` is measured: `euclidean` (the paper: a straight line), "
    "`geodesic` (the moves around the obstacles, a grid search at reset) or `octile` (the "
    "shortest flight on the 26-move lattice through free space, the oracle's metric).",
    "Rewards.proximity_scaling": "Multiply the progress term by d0 / d (the paper's code), "
    "capped at `proximity_cap`.",
    "Rewards.proximity_cap": "Largest factor of `proximity_scaling`.",
    "Rewards.reach": "When the UAV reaches its target.",
    "Rewards.crash": "When the UAV crashes.",
    "Rewards.timeout": "At the step limit.",
    "Rewards.battery_empty": "When the battery runs out.",
    "Rewards.idle": "Each step the UAV did not move.",
    "Rewards.step": "Each step: a time cost (0 in the paper).",
    "Rewards.energy": "Per unit of battery used (0 in the paper).",
    "Rewards.turn": "Each step whose commanded move differs from the last one; the first move "
    "is free (0 in the paper).",
    "Rewards.length": "Per cell of the commanded move (√2 or √3 for a diagonal; 0 in the paper).",
    "Rewards.separation": "× Σ max(0, 1 − d / `separation_radius`) over the flying teammates "
    "within `separation_radius` (0 in the paper).",
    "Rewards.separation_radius": "Cells.",
    "Rewards.team": "`true`: every flying UAV gets the fleet's mean reward.",
    "Episode.max_steps": "Step limit of an episode.",
    "Sensing.neighbors": "k: how many nearest other UAVs each observation lists.",
    "Sensing.ray_range": "Cells the 26 range rays look ahead.",
    "Sensing.clearance_range": "The clearance sensor saturates at this distance, cells.",
    "Sensing.neighbor_range": "Scale of the neighbours' offsets, cells.",
    "Sensing.occupancy_margin": "A cell reads as blocked (occupancy slice, rays, action mask) "
    "when its centre lies within `uavs.radius + 0.5 + occupancy_margin` of an obstacle, cells.",
    "Curriculum.window": "Episodes in the moving window of the promotion rule.",
    "Curriculum.stages": "Stages played in order (table below); none = the scenario as written.",
    "TrainSettings.quality_success": 'The success rate of the bar of "time to quality" (see '
    "`quality_crashed`).",
    "Stage.name": "The stage's name (progress line, metrics).",
    "Stage.promote_at": "Success rate over `curriculum.window` that promotes to the next stage "
    "(the paper's code: 0.8).",
    "Stage.overrides": "Keys merged into the scenario for this stage (nested keys merge, lists "
    "replace).",
}

#: sections whose schema is a plain mapping, described by another model: key -> (module, name)
SUBSTITUTES: dict[str, tuple[str, str]] = {
    "training": ("fleet.settings", "TrainSettings"),
    "training.dqn": ("fleet.algorithms", "DQNConfig"),
}

_NONE = type(None)


# ---------------------------------------------------------------------- text
def clean(text: str | None) -> str:
    """A docstring or help text as Markdown: RST roles and double backticks to code spans."""
    if not text:
        return ""
    text = re.sub(r":[a-z]+:`~?([^`]+)`", r"`\1`", text)
    text = text.replace("``", "`")
    paragraphs = [" ".join(p.split()) for p in re.split(r"\n\s*\n", text.strip())]
    return "\n\n".join(p for p in paragraphs if p)


def first_paragraph(text: str | None) -> str:
    return clean(text).split("\n\n")[0]


def cell(text: str) -> str:
    """``text`` fit for one table cell."""
    text = " ".join(text.split())
    return re.sub(r"(?<!\\)\|", r"\\|", text)


def number(value: Any) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, float):
        if value.is_integer() and abs(value) < 1e5:
            return str(int(value)) if abs(value) >= 1 or value == 0 else repr(value)
        text = f"{value:g}"
        return re.sub(r"e\+?(-?)0*(\d)", r"e\1\2", text)
    return str(value)


def flow(value: Any) -> str:
    """``value`` as YAML flow text (what a scenario file would say)."""
    if isinstance(value, BaseModel):
        value = value.model_dump()
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        value = dataclasses.asdict(value)
    if value is None:
        return "null"
    if isinstance(value, (bool, int, float)):
        return number(value) if not isinstance(value, float) else repr(value)
    if isinstance(value, str):
        return value if value else '""'
    if isinstance(value, (list, tuple)):
        return "[" + ", ".join(flow(v) for v in value) + "]"
    if isinstance(value, dict):
        return "{" + ", ".join(f"{k}: {flow(v)}" for k, v in value.items()) + "}"
    return str(value)


# ---------------------------------------------------------------------- types and bounds
def strip(tp: Any) -> tuple[Any, list[Any]]:
    """``tp`` without ``Annotated``, and the metadata it carried (FieldInfo's flattened)."""
    meta: list[Any] = []
    while typing.get_origin(tp) is typing.Annotated:
        args = typing.get_args(tp)
        tp = args[0]
        for m in args[1:]:
            meta.extend(m.metadata if isinstance(m, FieldInfo) else [m])
    return tp, meta


def bounds(meta: list[Any]) -> str:
    """The bounds in ``meta`` (annotated_types) as text: ``> 0``, ``[0, 1]``, ``≥ 1``."""
    low = high = None
    extra = []
    for m in meta:
        if isinstance(m, at.Ge):
            low = ("[", m.ge)
        elif isinstance(m, at.Gt):
            low = ("(", m.gt)
        elif isinstance(m, at.Le):
            high = ("]", m.le)
        elif isinstance(m, at.Lt):
            high = (")", m.lt)
        elif isinstance(m, at.MinLen) and m.min_length == 1:
            extra.append("not empty")
        elif isinstance(m, at.MinLen):
            extra.append(f"at least {m.min_length} items")
        elif isinstance(m, at.MaxLen):
            extra.append(f"at most {m.max_length} items")
    parts = []
    if low and high:
        parts.append(f"{low[0]}{number(low[1])}, {number(high[1])}{high[0]}")
    elif low:
        parts.append(f"{'≥' if low[0] == '[' else '>'} {number(low[1])}")
    elif high:
        parts.append(f"{'≤' if high[0] == ']' else '<'} {number(high[1])}")
    return ", ".join(parts + extra)


def plural(name: str) -> str:
    return f"{name}s" if name in ("integer", "number", "string", "bool", "mapping") else name


def is_model(tp: Any) -> bool:
    return isinstance(tp, type) and (issubclass(tp, BaseModel) or dataclasses.is_dataclass(tp))


def union_args(tp: Any) -> tuple[Any, ...] | None:
    if typing.get_origin(tp) in (Union, types.UnionType):
        return typing.get_args(tp)
    return None


def describe_type(tp: Any) -> tuple[str, str]:
    """``(type, bounds or choices)`` of an annotation, as the page shows them."""
    tp, meta = strip(tp)
    if tp is Any:
        return "any", bounds(meta)
    args = union_args(tp)
    if args is not None:
        rest = [a for a in args if a is not _NONE]
        kinds = [describe_type(a) for a in rest]
        text = " or ".join(k[0] for k in kinds) + (" or null" if _NONE in args else "")
        return text, "; ".join(k[1] for k in kinds if k[1])
    origin = typing.get_origin(tp)
    if origin is Literal:
        choices = typing.get_args(tp)
        if len(choices) == 1:
            return f"`{flow(choices[0])}`", ""
        return "choice", ", ".join(f"`{flow(c)}`" for c in choices)
    if origin is tuple:
        items = typing.get_args(tp)
        if len(items) == 2 and items[1] is Ellipsis:
            name, bound = describe_type(items[0])
            return f"list of {plural(name)}", f"each {bound}" if bound else ""
        kinds = [describe_type(i) for i in items]
        names = {k[0] for k in kinds}
        bound = {k[1] for k in kinds}
        name = f"[{len(items)} {next(iter(names))}s]" if len(names) == 1 else "tuple"
        return name, (f"each {next(iter(bound))}" if len(bound) == 1 and "" not in bound else "")
    if origin is list:
        (item,) = typing.get_args(tp)
        name, bound = describe_type(item)
        return f"list of {plural(name)}", ", ".join(b for b in (bound, bounds(meta)) if b)
    if origin is dict or tp is dict:
        return "mapping", bounds(meta)
    if is_model(tp):
        return "mapping", ""
    names = {bool: "bool", int: "integer", float: "number", str: "string"}
    return names.get(tp, getattr(tp, "__name__", str(tp))), bounds(meta)


# ---------------------------------------------------------------------- fields
@dataclasses.dataclass(frozen=True)
class Field:
    """One field of a model, whatever kind of model (pydantic or dataclass) it comes from."""

    name: str
    annotation: Any
    default: Any  # PydanticUndefined: required
    description: str
    extra_bounds: str = ""


def _dataclass_bounds(meta: Any) -> str:
    parts = []
    low = next(((s, meta[k]) for k, s in (("ge", "≥"), ("gt", ">")) if k in meta), None)
    high = meta.get("le")

    def show(v: Any) -> str:
        return f"`{v}`" if isinstance(v, str) else number(v)

    if "max_len" in meta:
        parts.append(f"at most {meta['max_len']} items")
        if low and high is not None:
            parts.append(f"each [{show(low[1])}, {show(high)}]")
        return ", ".join(parts)
    if low and high is not None:
        parts.append(f"{'[' if low[0] == '≥' else '('}{show(low[1])}, {show(high)}]")
    elif low:
        parts.append(f"{low[0]} {show(low[1])}")
    elif high is not None:
        parts.append(f"≤ {show(high)}")
    return ", ".join(parts)


def fields_of(model: type, path: str) -> list[Field]:
    """The documented fields of a pydantic model or a dataclass, in their order."""
    out = []
    if dataclasses.is_dataclass(model):
        hints = typing.get_type_hints(model)
        for f in dataclasses.fields(model):
            default = f.default
            if default is dataclasses.MISSING and f.default_factory is not dataclasses.MISSING:
                default = f.default_factory()
            default = PydanticUndefined if default is dataclasses.MISSING else default
            out.append(
                Field(
                    f.name,
                    hints[f.name],
                    default,
                    first_paragraph(f.metadata.get("help")),
                    _dataclass_bounds(f.metadata),
                )
            )
        return out
    for name, info in model.model_fields.items():
        if info.exclude:
            continue
        annotation = (
            typing.Annotated[(info.annotation, *info.metadata)]
            if info.metadata
            else (info.annotation)
        )
        default = info.default
        if default is PydanticUndefined and info.default_factory is not None:
            default = info.default_factory()
        text = info.description or NOTES.get(f"{model.__name__}.{name}", "")
        out.append(Field(name, annotation, default, first_paragraph(text)))
    return out


def substitute(path: str) -> type | None:
    target = SUBSTITUTES.get(path)
    if target is None:
        return None
    module = __import__(target[0], fromlist=[target[1]])
    return getattr(module, target[1])


# ---------------------------------------------------------------------- the page
@dataclasses.dataclass
class Section:
    title: str
    intro: str
    rows: list[tuple[str, str, str, str, str]]


def walk(model: type, path: str, instance: Any, sections: list[Section], title: str) -> None:
    """Add the section of ``model`` at key ``path`` (and the sections below it)."""
    section = Section(title, clean(model.__doc__) if model.__doc__ else "", [])
    sections.append(section)
    later: list[tuple[type, str, Any, str]] = []
    _rows(model, path, instance, section, later)
    for sub, sub_path, sub_instance, sub_title in later:
        walk(sub, sub_path, sub_instance, sections, sub_title)


def _rows(model: type, path: str, instance: Any, section: Section, later: list) -> None:
    for f in fields_of(model, path):
        key = f"{path}.{f.name}" if path else f.name
        if key == "training.dqn.learner":
            continue  # set at the top of training:, not in dqn:
        if key in SUBSTITUTES:
            sub = substitute(key)
            if sub is not None:
                later.append((sub, key, None, f"`{key}:`"))
                continue
        default = getattr(instance, f.name) if instance is not None else f.default
        tp, _meta = strip(f.annotation)
        if is_model(tp):  # a nested model: its fields as dotted keys here
            _rows(tp, key, default if default is not PydanticUndefined else None, section, later)
            continue
        items = _listed_models(tp)
        if items:
            for item in items:
                tag = _tag(item)
                title = f"`{key}[]`" + (f": `{tag[0]}: {tag[1]}`" if tag else "")
                later.append((item, f"{key}[]", None, title))
        kind, bound = describe_type(f.annotation)
        bound = ", ".join(b for b in (bound, f.extra_bounds) if b)
        shown = "required" if default is PydanticUndefined else f"`{flow(default)}`"
        if items:
            kind = "list (tables below)"
        section.rows.append((f"`{key}`", kind, shown, bound, f.description))


def _listed_models(tp: Any) -> list[type]:
    """The models of a ``list[Model]`` or ``list[A | B]`` annotation, else []."""
    if typing.get_origin(tp) is not list:
        return []
    (item,) = typing.get_args(tp)
    item, _ = strip(item)
    args = union_args(item) or (item,)
    return [a for a in args if is_model(a)]


def _tag(model: type) -> tuple[str, str] | None:
    """``(key, value)`` of a tagged union member: its field typed as a single Literal."""
    if not (isinstance(model, type) and issubclass(model, BaseModel)):
        return None
    for name, info in model.model_fields.items():
        tp, _ = strip(info.annotation)
        if typing.get_origin(tp) is Literal and len(typing.get_args(tp)) == 1:
            return name, str(typing.get_args(tp)[0])
    return None


HEADER = f"""# Scenario reference

<!-- generated by `{COMMAND}` from the pydantic schema: do not edit by hand -->

Every key of a scenario file, from the schema that validates it
(`fleet.envs.scenario.Scenario`; the `training:` section from `fleet.settings.TrainSettings`,
its `dqn:` from `fleet.algorithms.DQNConfig`). Every key is optional unless its default says
*required*. Units: cells (one cell is one unit of the paper's 100 × 100 × 22 plant), degrees,
km/h, steps. Every number must be finite and within ±1e9; integers are whole numbers (not
`true`, not `1.0`). How a file is put together: [Scenario format](scenario-format.md).
Regenerate this page with `{COMMAND}`.

"""


def render() -> str:
    """The whole page, as Markdown."""
    from fleet.envs.scenario import Scenario

    sections: list[Section] = []
    top = Section("Top level", "", [])
    sections.append(top)
    later: list[tuple[type, str, Any, str]] = []
    for f in fields_of(Scenario, ""):
        tp, _ = strip(f.annotation)
        if f.name in SUBSTITUTES:
            sub = substitute(f.name)
            if sub is not None:
                later.append((sub, f.name, None, f"`{f.name}:`"))
                continue
        if is_model(tp):
            instance = f.default if f.default is not PydanticUndefined else None
            later.append((tp, f.name, instance, f"`{f.name}:`"))
            continue
        optional = [a for a in union_args(tp) or () if a is not _NONE]
        if len(optional) == 1 and is_model(optional[0]):  # an optional section (geo:)
            later.append((optional[0], f.name, None, f"`{f.name}:` (optional)"))
        kind, bound = describe_type(f.annotation)
        shown = "required" if f.default is PydanticUndefined else f"`{flow(f.default)}`"
        top.rows.append((f"`{f.name}`", kind, shown, bound, f.description))
    for model, path, instance, title in later:
        walk(model, path, instance, sections, title)

    index = ", ".join(f"[{s.title.replace('`', '')}](#{_anchor(s.title)})" for s in sections[1:])
    lines = [HEADER.rstrip("\n"), "", f"Sections: {index}.", ""]
    for s in sections:
        lines += [f"## {s.title}", ""]
        if s.intro:
            lines += [s.intro, ""]
        lines += [
            "| key | type | default | bounds / choices | description |",
            "|:---|:---|:---|:---|:---|",
        ]
        lines += ["| " + " | ".join(cell(c) for c in row) + " |" for row in s.rows]
        lines.append("")
    return "\n".join(lines)


def _anchor(title: str) -> str:
    """The anchor a Git host gives the heading ``## title``."""
    text = title.lower().replace("`", "")
    text = re.sub(r"[^\w\- ]", "", text)
    return text.replace(" ", "-")


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--check", action="store_true", help="exit 1 when the page is stale")
    args = parser.parse_args(argv)
    page = render()
    if args.check:
        if not PAGE.is_file() or PAGE.read_text(encoding="utf-8") != page:
            print(f"{PAGE.relative_to(ROOT)} is stale: run {COMMAND}", file=sys.stderr)
            return 1
        return 0
    PAGE.parent.mkdir(parents=True, exist_ok=True)
    PAGE.write_text(page, encoding="utf-8")
    print(f"wrote {PAGE.relative_to(ROOT)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
