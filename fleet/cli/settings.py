"""``fleet settings SCENARIO``: every setting a run of SCENARIO would use, and where it came from.

Each row is one setting's key, its value and its source:

- ``default``: the code's default (the field's, in :mod:`fleet.settings` or the scenario schema);
- ``scenario``: written in the scenario file;
- ``stage N``: curriculum stage N overrides it (a row per overriding stage, under the file's);
- ``command line``: an option given to ``fleet settings`` (the options of ``fleet train``).

The rows are found by walking the models themselves (:class:`fleet.settings.TrainSettings` with
its nested sections, :class:`fleet.settings.EvalSettings` and the scenario's schema), so a field
added to any of them shows up here without a change to this module.

Registered in :func:`fleet.cli.build_parser` by :func:`add_settings_parser`.
"""

from __future__ import annotations

import argparse
import json
from collections.abc import Iterator
from dataclasses import dataclass, field
from typing import Any

from pydantic import BaseModel
from pydantic_core import to_jsonable_python

from fleet.cli.common import add_train_options, shown, train_overrides
from fleet.envs.scenario import Scenario, load_scenario, read_scenario_file
from fleet.settings import LEGACY_RULE_KEYS, EvalSettings, TrainSettings, resolve_settings

#: a key's path: field names, and list indices (``obstacles.random[0].count``)
KeyPath = tuple[str | int, ...]


class _Missing:
    def __repr__(self) -> str:
        return "MISSING"


#: no value: a field without a default, or a key that the file or a curriculum stage lacks
MISSING: Any = _Missing()
#: keys shown elsewhere or not settings: the scenario's ``training:`` (the training rows), its
#: ``source`` (not a key) and each stage's ``overrides`` (the stage rows)
_SKIP = {("training",), ("source",)}
#: refused keys: ``training.dqn.learner`` (the learner is set at the top of ``training:``) and
#: the greedy rule's old ``dqn:`` names (now ``training.greedy:``)
_SKIP_TRAINING = {("dqn", "learner")} | {("dqn", old) for old in LEGACY_RULE_KEYS}
BUDGET = ("steps", "episodes")  # a budget on the command line replaces the file's (both keys)
NOTES = """\
sources: default = the code's default; scenario = written in the file; stage N = curriculum
stage N overrides it (training flies each stage in turn, the evaluation the last one);
command line = an option given here; — = no such key there (a list left empty, or emptied).
"code default: X" marks a value that differs from the code's default.
The code's defaults are the paper's neutral values; each shipped scenario writes its own tuned
values in its file. single_uav's values are not the code's defaults because fleet_inspection
and paper_fleet15 were tuned on other values and must train exactly as before."""


@dataclass
class Row:
    """One setting: ``key`` (dotted) in ``section``, its ``value``, ``source`` and the code's
    ``default`` (MISSING: none), and ``stages``: (stage, name, value) of each curriculum stage
    that overrides it (value MISSING: the stage has no such key)."""

    section: str
    key: str
    value: Any
    source: str
    default: Any = MISSING
    stages: list[tuple[int, str, Any]] = field(default_factory=list)

    @property
    def differs(self) -> bool:
        return (
            self.source != "default"
            and self.default is not MISSING
            and (self.value != self.default)
        )

    def to_json(self) -> dict[str, Any]:
        out: dict[str, Any] = {"section": self.section, "key": self.key}
        out |= {"absent": True} if self.value is MISSING else {"value": self.value}
        out["source"] = self.source
        if self.default is not MISSING:
            out["default"] = self.default
        if self.stages:
            out["stages"] = [
                {"stage": i, "name": name}
                | ({"absent": True} if value is MISSING else {"value": value})
                for i, name, value in self.stages
            ]
        return out


def add_settings_parser(sub) -> None:
    """Add ``settings`` to the ``fleet`` sub-command parsers."""
    p = sub.add_parser(
        "settings",
        help="every setting a run would use, with its source",
        description="Print every setting that fleet train SCENARIO (with the same options) "
        "would use: the training settings, the evaluation settings and every scenario key, "
        "each with its value and its source: default (the code's), scenario (written in the "
        "file), stage N (a curriculum stage overrides it) or command line.",
    )
    p.add_argument("scenario", help="scenario YAML file or shipped scenario name")
    add_train_options(p)
    p.add_argument("--json", action="store_true", help="print JSON instead of a table")
    p.set_defaults(func=cmd_settings)


def cmd_settings(args: argparse.Namespace) -> int:
    scenario = load_scenario(args.scenario)
    overrides = train_overrides(args)
    settings = resolve_settings(scenario, overrides)
    rows = settings_rows(scenario, settings, overrides)
    if args.json:
        doc = {
            "scenario": scenario.name,
            "file": scenario.source,
            "settings": [r.to_json() for r in rows],
        }
        print(json.dumps(doc, indent=2))
    else:
        print(render_table(scenario, settings, rows))
    return 0


# ---------------------------------------------------------------------- walking the models
def _jsonable(value: Any) -> Any:
    return to_jsonable_python(value)


def _is_models(value: Any) -> bool:
    """A non-empty list of models (``obstacles.random``): walked item by item."""
    return (
        isinstance(value, (list, tuple))
        and bool(value)
        and (all(isinstance(v, BaseModel) for v in value))
    )


def leaves(
    obj: BaseModel, defaults: BaseModel | None = None, path: KeyPath = ()
) -> Iterator[tuple[KeyPath, Any, Any]]:
    """``(path, value, default)`` of every setting under the model ``obj``, in field order.
    A nested model is walked field by field, a list of models item by item; ``defaults`` is
    the default of ``obj`` itself where its parent field has one (a region's low and high),
    else each field's own default counts."""
    for name, info in type(obj).model_fields.items():
        if info.exclude:
            continue
        value = getattr(obj, name)
        if defaults is not None:
            default = getattr(defaults, name)
        else:
            default = MISSING if info.is_required() else info.get_default(call_default_factory=True)
        here = (*path, name)
        if isinstance(value, BaseModel):
            yield from leaves(value, default if isinstance(default, BaseModel) else None, here)
        elif _is_models(value):
            for i, item in enumerate(value):
                yield from leaves(item, None, (*here, i))
        else:
            yield here, _jsonable(value), MISSING if default is MISSING else _jsonable(default)


def written(data: Any, path: KeyPath, *, lists_replace: bool = False) -> bool:
    """Whether the parsed YAML ``data`` writes the key ``path``: itself, or a key above it in a
    short form (a non-mapping value). With ``lists_replace`` (a stage's overrides, which
    replace a list whole) a list written above the key writes it too."""
    node = data
    for part in path:
        if isinstance(node, dict):
            if part not in node:
                return False
            node = node[part]
        elif isinstance(node, list) and not lists_replace and isinstance(part, int):
            if part >= len(node):
                return False
            node = node[part]
        else:
            return True
    return True


def dotted(path: KeyPath) -> str:
    """``("obstacles", "random", 0, "count")`` -> ``obstacles.random[0].count``."""
    out = ""
    for part in path:
        out += f"[{part}]" if isinstance(part, int) else (f".{part}" if out else part)
    return out


# ---------------------------------------------------------------------- the rows
def settings_rows(
    scenario: Scenario, settings: TrainSettings, overrides: dict[str, Any]
) -> list[Row]:
    """Every setting of a run of ``scenario`` with ``settings`` (resolved from its
    ``training:`` and the command line's ``overrides``): training, evaluation, scenario."""
    return (
        training_rows(settings, overrides)
        + eval_rows()
        + scenario_rows(scenario, read_scenario_file(scenario.source))
    )


def _set_in(model: BaseModel, path: KeyPath) -> bool:
    """Whether every field along ``path`` was given (not defaulted) when ``model`` was made."""
    for part in path:
        if not isinstance(model, BaseModel) or part not in model.model_fields_set:
            return False
        model = getattr(model, part)
    return True


def training_rows(settings: TrainSettings, overrides: dict[str, Any]) -> list[Row]:
    """A row per training setting: ``training.KEY`` and ``training.SECTION.KEY``."""
    cli = {k for k, v in overrides.items() if v is not None}
    if cli & set(BUDGET):
        cli |= set(BUDGET)
    rows = []
    for path, value, default in leaves(settings):
        if path in _SKIP_TRAINING:
            continue
        if path[0] in cli:
            source = "command line"
        elif _set_in(settings, path):
            source = "scenario"
        else:
            source = "default"
        section = dotted(("training", *path[:-1]))
        rows.append(Row(section, dotted(("training", *path)), value, source, default))
    return rows


def eval_rows() -> list[Row]:
    """A row per ``fleet eval`` setting (its options; the code's defaults)."""
    return [
        Row("eval", dotted(("eval", *path)), value, "default", default)
        for path, value, default in leaves(EvalSettings())
    ]


def scenario_rows(scenario: Scenario, data: Any) -> list[Row]:
    """A row per key of ``scenario`` (parsed from the YAML ``data``), each curriculum stage's
    value under the keys it overrides."""
    rows: dict[KeyPath, Row] = {}

    def section(path: KeyPath) -> str:
        return str(path[0]) if len(path) > 1 else "scenario"

    for path, value, default in leaves(scenario):
        if path[:1] in _SKIP or (path[0] == "curriculum" and "overrides" in path):
            continue
        source = "scenario" if written(data, path) else "default"
        rows[path] = Row(section(path), dotted(path), value, source, default)
    for i, stage in enumerate(scenario.curriculum.stages):
        if not stage.overrides:
            continue
        flown = {p: v for p, v, _ in leaves(scenario.at_stage(i))}
        for path in [*rows, *(p for p in flown if p not in rows)]:
            if not written(stage.overrides, path, lists_replace=True):
                continue
            if path not in rows:
                if any(p[: len(path)] == path for p in rows):
                    continue  # a list the file fills and this stage empties: on its items' rows
                rows[path] = Row(section(path), dotted(path), MISSING, "default")
            rows[path].stages.append((i, stage.name, flown.get(path, MISSING)))
    return list(rows.values())


# ---------------------------------------------------------------------- the table
#: longer values are cut in the table (``--json`` has them whole)
LONGEST = 48


def _cell(value: Any) -> str:
    if value is MISSING:
        return "—"
    text = '""' if value == "" else shown(value)
    return text if len(text) <= LONGEST else text[: LONGEST - 1] + "…"


def render_table(scenario: Scenario, settings: TrainSettings, rows: list[Row]) -> str:
    """``rows`` as an aligned table, grouped by section, with a header and the notes."""
    lines = [
        f"fleet settings: {scenario.name} ({scenario.source}), learner {settings.learner}, "
        f"seed {settings.seed}"
    ]
    if scenario.curriculum.stages and not settings.curriculum:
        lines.append(
            "curriculum off: training flies the file as written (the evaluation flies the "
            "last stage)"
        )
    table: list[tuple[str, ...]] = [("setting", "value", "source", "")]
    last = None
    for row in rows:
        if row.section != last:
            table.append((row.section,))
            last = row.section
        name = row.key.removeprefix(row.section + ".") if row.section != "scenario" else row.key
        note = f"code default: {_cell(row.default)}" if row.differs else ""
        table.append((f"  {name}", _cell(row.value), row.source, note))
        for i, stage_name, value in row.stages:
            table.append((f"    stage {i} ({stage_name})", _cell(value), f"stage {i}", ""))
    width = [min(max(len(r[c]) for r in table if len(r) > 1), cap) for c, cap in ((0, 36), (1, 28))]
    lines.append("")
    for r in table:
        if len(r) == 1:
            lines.append(r[0])
            continue
        key, value, source, note = r
        text = f"{key.ljust(width[0])}  {value.ljust(width[1])}  {source.ljust(12)}  {note}"
        lines.append(text.rstrip())
    return "\n".join([*lines, "", NOTES])
