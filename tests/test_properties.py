"""Property-based tests (Hypothesis): drawn scenarios, drawn files, drawn episodes.

- **Scenario dicts** drawn from the schema: a valid plant (``conftest.base_dict()`` or
  ``tests/data/train_tiny.yaml``) with a few drawn perturbations (valid values, wrong types,
  bools for numbers, inf/nan, negative and huge numbers, unknown keys, deleted keys, nested
  garbage, extra obstacles, generators and curriculum stages) either loads or fails with a
  :class:`~fleet.envs.scenario.ScenarioError` whose message is one line naming the key; never
  another exception. The same through the YAML text path (``yaml.safe_dump``, then the real
  reader), and an env on a small loaded scenario resets (or says in one line why no layout fits).
- **Scenario files**: the corpus of nasty files of ``tests/test_bad_input.py`` (``CASES``, the
  regression corpus of issue 14; not repeated here) with drawn byte edits: one line, bounded time.
- **Episodes** on drawn small, valid scenarios (20-40 cells a side, a few obstacles) under drawn
  actions (random, omitted, for finished agents, greedy towards the goal): every observation in
  its space and finite, rewards finite, the PettingZoo bookkeeping consistent, every episode over
  within ``episode.max_steps``, ``state()`` in ``state_space``, ``scene()`` strict JSON, every
  reported arrival within ``targets.radius`` of a target (and every UAV within reach of a target
  left reported), and the same seed and actions giving the same episode.

CI runs a fixed, bounded set of examples: ``derandomize=True`` (the examples follow from the
test's code, no example database), ``deadline=None`` (a loaded machine is no failure), and
``max_examples`` per test below (about a minute in all on a busy 2-core machine). For a deeper
local search with fresh random examples: ``FLEET_FUZZ=20 pytest tests/test_properties.py``
(20 times the examples, not derandomized).

The bugs these properties found (a stage overriding ``uavs`` with no mapping, an unbounded
``curriculum.window``, a line break in a key, a key that is no string, a subnormal battery
capacity) are fixed; their minimal inputs stay at the end of this file as regression tests.
"""

from __future__ import annotations

import copy
import json
import math
import os
import re
import time
import typing
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import yaml
from conftest import base_dict
from hypothesis import HealthCheck, event, given, reject, settings
from hypothesis import strategies as st
from pydantic import BaseModel
from test_bad_input import CASES

from fleet.envs import HOVER, N_ACTIONS, OUTCOME_CODE, InspectionEnv
from fleet.envs.scenario import (
    MAX_MAGNITUDE,
    Scenario,
    ScenarioError,
    load_scenario,
    read_scenario_file,
    scenario_errors,
    scenario_from_dict,
)
from fleet.envs.yaml_safe import load_yaml

DATA = Path(__file__).resolve().parent / "data"
_FUZZ = int(os.environ.get("FLEET_FUZZ", "0") or 0)


def ci(max_examples: int) -> settings:
    """Bounded, deterministic settings for CI (see the module docstring)."""
    return settings(
        max_examples=max_examples * max(_FUZZ, 1),
        deadline=None,
        derandomize=not _FUZZ,
        database=None,
        print_blob=False,
        suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large],
    )


# ================================================================ the schema
def _models(annotation: Any) -> list[type[BaseModel]]:
    """The pydantic models inside a field's annotation (unions, lists, tuples, Annotated)."""
    if isinstance(annotation, type) and issubclass(annotation, BaseModel):
        return [annotation]
    return [m for arg in typing.get_args(annotation) for m in _models(arg)]


def _schema() -> tuple[set[str], set[Any], list[tuple[str, ...]]]:
    """Every field name of the scenario's models, every ``Literal`` value, and the dotted paths
    of every field reachable through nested models (not through lists)."""
    names: set[str] = set()
    literals: set[Any] = set()
    paths: list[tuple[str, ...]] = []

    def literal_values(annotation: Any) -> None:
        if typing.get_origin(annotation) is typing.Literal:
            literals.update(typing.get_args(annotation))
        for arg in typing.get_args(annotation):
            literal_values(arg)

    def walk(model: type[BaseModel], prefix: tuple[str, ...], through_lists: bool) -> None:
        for name, info in model.model_fields.items():
            if name == "source":
                continue
            names.add(name)
            literal_values(info.annotation)
            sub = _models(info.annotation)
            direct = isinstance(info.annotation, type) and sub
            if not through_lists:
                paths.append((*prefix, name))
            for m in sub:
                walk(m, (*prefix, name), through_lists or not direct)

    walk(Scenario, (), False)
    return names, literals, paths


FIELD_NAMES, LITERALS, SCHEMA_PATHS = _schema()
#: the schema's defaults (a key left out of a file has its default)
DEFAULTS = json.loads(json.dumps(Scenario.model_construct(name="defaults").model_dump()))
#: plugin and wind-model names that are safe to resolve (nothing unknown is imported)
PLUGIN_NAMES = [
    "random",
    "power_law",
    "field",
    "pipe_rack",
    "valley",
    "no_such_plugin",
    "fleet.no_such_module:f",
    "fleet.envs.scenario:MAX_UAVS",
    ":",
    "",
]
#: the start of the problem of a file-level error (no key to name)
FILE_LEVEL = (
    "a scenario must be a mapping",
    "not valid YAML",
    "not UTF-8",
    "the file is empty",
    "cannot read file",
    "nested deeper than",
    "more than ",
)


def _data_names(value: Any) -> set[str]:
    """Every key of every mapping inside ``value`` (and the dotted pieces of each)."""
    out: set[str] = set()
    stack = [value]
    while stack:
        v = stack.pop()
        if isinstance(v, dict):
            for k, child in v.items():
                out.add(str(k))
                out.update(str(k).split("."))
                stack.append(child)
        elif isinstance(v, list | tuple):
            stack.extend(v)
    return out


def assert_one_line(
    err: ScenarioError, data: Any = None, source: str | None = None, text: str | None = None
) -> None:
    """``err`` is one line ``source: key: problem`` whose key names a field: every dotted part
    of the key is a field of the schema, a key of the data or (a file that could not be read)
    a word of its ``text`` (``[i]`` indices aside)."""
    line = str(err)
    assert isinstance(err, ScenarioError), f"{type(err).__name__}: {line}"
    assert line.splitlines() == [line] and "\r" not in line, f"not one line: {line!r}"
    assert err.problem.strip(), line
    assert len(line) < 1000, f"{len(line)} characters: {line[:200]!r}…"
    if source is not None:
        assert err.source == source, line
    if not err.key:
        assert (
            err.problem.startswith(FILE_LEVEL)
            or not isinstance(data, dict)
            or "" in _all_keys(data)
        ), f"no key: {line!r}"  # the key '' is unknown
        return
    names = FIELD_NAMES | _data_names(data) | {"training", "dqn"}
    names |= {repr(n) for n in names}  # a key that is not printable is quoted
    non_str_key = isinstance(data, dict) and any(not isinstance(k, str) for k in _all_keys(data))
    for part in err.key.split("."):
        name = re.sub(r"\[-?\d+\]", "", part.removesuffix(" (a key)"))
        if name == "" and (non_str_key or part):
            continue  # a bare index: an item of a list, or a key that is no string
        if text is not None and name in text:
            continue
        assert name in names, f"key {err.key!r} ({name!r}) names no field: {line!r}"


def _all_keys(value: Any) -> list[Any]:
    out: list[Any] = []
    stack = [value]
    while stack:
        v = stack.pop()
        if isinstance(v, dict):
            out.extend(v)
            stack.extend(v.values())
        elif isinstance(v, list):
            stack.extend(v)
    return out


def assert_finite_numbers(value: Any, where: str = "") -> None:
    """Every number of a loaded scenario (float or int) is finite and within ±MAX_MAGNITUDE."""
    if isinstance(value, dict):
        for k, v in value.items():
            if k not in ("training", "params", "overrides"):  # free-form dicts, checked elsewhere
                assert_finite_numbers(v, f"{where}.{k}")
    elif isinstance(value, list | tuple):
        for i, v in enumerate(value):
            assert_finite_numbers(v, f"{where}[{i}]")
    elif isinstance(value, int | float) and not isinstance(value, bool):
        assert math.isfinite(value) and abs(value) <= MAX_MAGNITUDE, f"{where} = {value!r}"


# ---------------------------------------------------------------- drawn values
NASTY_NUMBERS = st.sampled_from(
    [
        0,
        -1,
        1,
        2,
        0.0,
        -0.0,
        0.5,
        -0.5,
        3.0,
        1e-300,
        5e-324,
        1e9,
        1e9 + 1,
        -1e9 - 1,
        1e30,
        1e300,
        -1e300,
        2**31,
        2**63,
        2**64,
        10**30,
        10**400,
        float("inf"),
        float("-inf"),
        float("nan"),
    ]
)
SCALARS = st.one_of(
    NASTY_NUMBERS,
    st.booleans(),
    st.none(),
    st.integers(-(10**12), 10**12),
    st.floats(allow_nan=True, allow_infinity=True),
    st.text(max_size=6),
    st.sampled_from([*sorted(map(str, LITERALS)), "", "1", "1e3", ".inf", "true", "null"]),
)
KEYS = st.one_of(st.text(max_size=6), st.sampled_from(sorted(FIELD_NAMES)), st.integers(-2, 2))
GARBAGE = st.recursive(
    SCALARS,
    lambda children: st.one_of(
        st.lists(children, max_size=4), st.dictionaries(KEYS, children, max_size=3)
    ),
    max_leaves=8,
)


def near(value: Any) -> st.SearchStrategy[Any]:
    """A plausible, often valid, replacement for ``value``."""
    if isinstance(value, bool):
        return st.booleans()
    if isinstance(value, int):
        return st.integers(value - 3, value + 3) | st.integers(0, max(2 * value + 2, 0))
    if isinstance(value, float):
        scale = min(abs(value), 1e300) if math.isfinite(value) and value else 1.0
        return st.floats(-2 * scale, 3 * scale, allow_nan=False) | st.floats(
            0, 2 * scale, allow_nan=False
        ).map(lambda v: round(v, 1))
    if (
        isinstance(value, list)
        and value
        and all(isinstance(v, int | float) and not isinstance(v, bool) for v in value)
    ):
        return st.tuples(*[near(float(v)) for v in value]).map(list)
    if isinstance(value, str):
        return st.sampled_from(sorted(map(str, LITERALS)) + PLUGIN_NAMES)
    return st.nothing()


def _leaves(value: Any, prefix: tuple = ()) -> list[tuple]:
    """Paths (keys and list indices) of every node of ``value`` but the root."""
    out = []
    if isinstance(value, dict):
        for k, v in value.items():
            out.append((*prefix, k))
            out += _leaves(v, (*prefix, k))
    elif isinstance(value, list):
        for i, v in enumerate(value):
            out.append((*prefix, i))
            out += _leaves(v, (*prefix, i))
    return out


def _get(data: Any, path: tuple) -> Any:
    for p in path:
        try:
            data = data[p]
        except (KeyError, IndexError, TypeError):
            return None
    return data


def _set(data: dict, path: tuple, value: Any) -> None:
    """``data`` at ``path`` = ``value``; missing or non-mapping parents become mappings (an index
    into something that is no list of that length is dropped)."""
    node: Any = data
    for p in path[:-1]:
        if isinstance(node, list):
            if not isinstance(p, int) or not -len(node) <= p < len(node):
                return
            if not isinstance(node[p], dict | list):
                node[p] = {}
            node = node[p]
        else:
            if not isinstance(node.get(p), dict | list):
                node[p] = {}
            node = node[p]
    last = path[-1]
    if isinstance(node, list):
        if isinstance(last, int) and -len(node) <= last < len(node):
            node[last] = value
    else:
        node[last] = value


def _delete(data: dict, path: tuple) -> None:
    parent = _get(data, path[:-1]) if len(path) > 1 else data
    if isinstance(parent, dict):
        parent.pop(path[-1], None)
    elif isinstance(parent, list) and isinstance(path[-1], int) and path[-1] < len(parent):
        del parent[path[-1]]


VEC3 = st.lists(st.floats(-5, 45, allow_nan=False), min_size=3, max_size=3)
POS = st.floats(0.1, 8, allow_nan=False)
OBSTACLE_SPECS = st.one_of(
    st.fixed_dictionaries(
        {"shape": st.just("box"), "center": VEC3, "size": st.lists(POS, min_size=3, max_size=3)},
        optional={"yaw": st.floats(-360, 360)},
    ),
    st.fixed_dictionaries(
        {"shape": st.just("cylinder"), "base": VEC3, "radius": POS, "height": POS}
    ),
    st.fixed_dictionaries({"shape": st.just("capsule"), "start": VEC3, "end": VEC3, "radius": POS}),
    st.fixed_dictionaries({"shape": st.just("sphere"), "center": VEC3, "radius": POS}),
    st.fixed_dictionaries(
        {
            "shape": st.just("mesh"),
            "file": st.sampled_from(["no_such.stl", "x.txt", str(DATA / "train_tiny.yaml")]),
        }
    ),
)
PAIR = st.lists(st.floats(0, 30, allow_nan=False), min_size=2, max_size=2)
GENERATORS = st.fixed_dictionaries(
    {
        "kind": st.sampled_from(["buildings", "chimneys", "power_lines"]),
        "count": st.lists(st.integers(0, 3), min_size=2, max_size=2),
    },
    optional={
        "region": st.fixed_dictionaries({"low": PAIR, "high": PAIR}),
        "height": PAIR,
        "footprint": PAIR,
        "radius": PAIR,
        "span": PAIR,
    },
)
STAGES = st.lists(
    st.fixed_dictionaries(
        {"name": st.sampled_from(["easy", "mid", "full"])},
        optional={
            "promote_at": st.floats(0, 1.5),
            "overrides": st.one_of(
                st.dictionaries(
                    st.sampled_from(["wind", "uavs", "episode", "targets", "training", "nope"]),
                    GARBAGE,
                    max_size=2,
                ),
                st.fixed_dictionaries(
                    {"wind": st.fixed_dictionaries({"speed_kmh": st.floats(0, 600)})}
                ),
                st.fixed_dictionaries(
                    {"uavs": st.fixed_dictionaries({"count": st.integers(1, 3)})}
                ),
            ),
        },
    ),
    max_size=2,
)


@st.composite
def perturbation(draw, data: dict) -> tuple[str, tuple, Any]:
    """One change to ``data``: (op, path, value)."""
    paths = sorted({*map(tuple, SCHEMA_PATHS), *_leaves(data)}, key=repr)
    op = draw(
        st.sampled_from(
            ["near"] * 4
            + ["garbage", "nasty", "delete", "unknown_key", "obstacle", "generator", "stages"]
        )
    )
    if op == "obstacle":
        return "append", ("obstacles", "fixed"), draw(OBSTACLE_SPECS)
    if op == "generator":
        return "append", ("obstacles", "random"), draw(GENERATORS)
    if op == "stages":
        return "set", ("curriculum", "stages"), draw(STAGES)
    path = draw(st.sampled_from(paths))
    if op == "delete":
        return "delete", path, None
    if op == "unknown_key":
        return "set", (*path[:-1], draw(KEYS)), draw(GARBAGE)
    if op == "near":  # a value near the current one, or near the default of a key left out
        current = _get(data, path)
        current = _get(DEFAULTS, path) if current is None else current
        strategy = near(current) if current is not None else st.nothing()
        if not strategy.is_empty:
            return "set", path, draw(strategy)
    return "set", path, draw(NASTY_NUMBERS if op == "nasty" else GARBAGE)


def _apply(data: dict, change: tuple[str, tuple, Any]) -> None:
    op, path, value = change
    if op == "delete":
        _delete(data, path)
    elif op == "append":
        items = _get(data, path)
        if isinstance(items, list):
            items.append(value)
        else:
            _set(data, path, [value])
    else:
        _set(data, path, value)


BASES = {"hand_built": base_dict(), "train_tiny": load_yaml((DATA / "train_tiny.yaml").read_text())}


@st.composite
def scenario_dicts(draw) -> dict:
    """A valid base plant with 0-4 drawn perturbations (each drawn on the dict so far)."""
    data = copy.deepcopy(BASES[draw(st.sampled_from(sorted(BASES)))])
    for _ in range(draw(st.integers(0, 4))):
        _apply(data, draw(perturbation(data)))
    return data


def _small(scn: Scenario) -> bool:
    """Small enough to build an env on in a test: a few thousand cells, a few UAVs."""
    return (
        math.prod(math.ceil(b) for b in scn.world.bounds) <= 64_000
        and scn.uavs.count <= 8
        and scn.targets.count <= 8
    )


def _outcome(fn, *args) -> tuple[str, Any]:
    try:
        return "ok", fn(*args)
    except ScenarioError as err:
        return "error", err


@pytest.mark.slow
@ci(max_examples=600)
@given(data=scenario_dicts())
def test_drawn_scenario_dict_loads_or_fails_with_one_line(data):
    before = repr(data)
    kind, result = _outcome(scenario_from_dict, data)
    assert repr(data) == before, "the caller's dict was changed"
    errors = scenario_errors(data)
    for err in errors:
        assert_one_line(err, data, "<dict>")
    if kind == "error":
        event("refused")
        assert_one_line(result, data, "<dict>")
        assert errors and str(errors[0]) == str(result), (errors, result)  # validate == load
        return
    event("loaded")
    assert isinstance(result, Scenario)
    assert_finite_numbers(result.model_dump())
    if errors:  # scenario_from_dict does not merge the curriculum's stages; validate does
        assert all(e.key.startswith("curriculum.stages[") for e in errors), errors
        return
    if not _small(result) or any(o.shape == "mesh" for o in result.obstacles.fixed):
        return
    try:  # a loaded scenario builds an env and flies, or says in one line why no layout fits
        env = InspectionEnv(result)
        obs, _ = env.reset(seed=0)
        assert_in_spaces(env, obs, "reset")
        for t in range(3):
            if env.agents:
                obs, rewards, *_ = env.step(dict.fromkeys(env.agents, 13 + t))
                assert_in_spaces(env, obs, f"step {t + 1}")
                assert all(math.isfinite(r) for r in rewards.values()), rewards
    except ScenarioError as err:
        event("env: " + err.problem.split(":")[0])
        assert_one_line(err, data, "<dict>")
        return
    event("env flew")


def _roundtrips(data: dict) -> bool:
    """``yaml.safe_dump`` then the fleet reader gives ``data`` back (it would not for a string
    such as '1e3', a float to the YAML 1.2 reader but plain text to the 1.1 dumper)."""
    try:
        return repr(load_yaml(yaml.safe_dump(data, sort_keys=False))) == repr(data)
    except Exception:  # the dumper's own limits are no concern of fleet's
        return False


@pytest.mark.slow
@ci(max_examples=300)
@given(data=scenario_dicts())
def test_drawn_scenario_as_yaml_text_loads_or_fails_with_one_line(tmp_path_factory, data):
    path = tmp_path_factory.getbasetemp() / "drawn.yaml"
    path.write_text(yaml.safe_dump(data, sort_keys=False), encoding="utf-8")
    kind, result = _outcome(load_scenario, path)
    event("refused" if kind == "error" else "loaded")
    if kind == "error":
        assert_one_line(result, data, str(path))
    else:
        assert isinstance(result, Scenario)
        assert_finite_numbers(result.model_dump())
    if _roundtrips(data) and "name" in data:  # the file path agrees with the dict path
        errors = scenario_errors(data)
        assert (kind == "ok") == (not errors), (result, errors)
        if errors:  # the same key (a path in the problem is read from another folder)
            assert result.key == errors[0].key, (result, errors[0])


# ---------------------------------------------------------------- drawn files
CORPUS = sorted(CASES)
EDIT_BYTES = st.one_of(
    st.binary(max_size=4),
    st.sampled_from(
        [
            b"\n",
            b": ",
            b"- ",
            b"[",
            b"]",
            b"{",
            b"}",
            b",",
            b"&a ",
            b"*a",
            b"*l9",
            b"<<: ",
            b".inf",
            b".nan",
            b"true",
            b"null",
            b"~",
            b"!!python/object ",
            b"\t",
            b"\x00",
            b"\xff",
            b"\xe9",
            b"\xef\xbb\xbf",
            b"'",
            b'"',
            b"#",
            b"1e400",
            b"-1",
            b"---\n",
            b"...\n",
            b"? ",
        ]
    ),
)


def load_yaml_or_none(text: bytes) -> Any:
    try:
        return load_yaml(text.decode("utf-8-sig"))
    except Exception:  # refused by the reader: fleet's one line is checked by the test
        return None


@st.composite
def corpus_files(draw) -> tuple[str, bytes]:
    """A file of the nasty-input corpus (tests/test_bad_input.py) with 0-4 byte edits."""
    case = draw(st.sampled_from(CORPUS))
    text = CASES[case][0].encode()
    for _ in range(draw(st.integers(0, 4))):
        at = draw(st.integers(0, len(text)))
        cut = draw(st.integers(0, 8))
        text = text[:at] + draw(EDIT_BYTES) + text[at + cut :]
    return case, text


@pytest.mark.slow
@ci(max_examples=300)
@given(drawn=corpus_files())
def test_edited_corpus_files_fail_with_one_line_in_bounded_time(tmp_path_factory, drawn):
    case, text = drawn
    path = tmp_path_factory.getbasetemp() / "edited.yaml"
    path.write_bytes(text)
    t0 = time.monotonic()
    raw = load_yaml_or_none(text)
    kind, result = _outcome(load_scenario, path)
    event("refused" if kind == "error" else "loaded")
    words = text.decode("utf-8", errors="replace")
    try:  # `fleet scenarios validate` prints every error: each one line
        raw = read_scenario_file(path)
    except ScenarioError as err:
        assert_one_line(err, None, str(path), words)
        raw = None
    else:
        for err in scenario_errors(raw, source=str(path)):
            assert_one_line(err, raw, str(path))
    if kind == "error":
        assert_one_line(result, raw, str(path), words)
    else:
        assert_finite_numbers(result.model_dump())
    assert time.monotonic() - t0 < 20, f"{case}: {time.monotonic() - t0:.1f} s"


# ================================================================ episodes
FLOAT = dict(allow_nan=False, allow_infinity=False)


def _f(lo: float, hi: float) -> st.SearchStrategy[float]:
    return st.floats(lo, hi, **FLOAT)


@st.composite
def small_scenario_dicts(draw, easy: bool = False) -> dict:
    """A small, valid scenario: starts on the left, targets on the right, a few obstacles in
    the middle band, drawn wind, battery, rewards, sensing and an optional curriculum.
    ``easy``: targets nearer, long enough episodes, light wind, a full battery (a greedy flight
    often arrives)."""
    x, y = draw(st.integers(20, 40)), draw(st.integers(20, 40))
    z = draw(st.integers(8, 16))
    bounds = [x + draw(st.sampled_from([0.0, 0.0, 0.5, 0.25])), float(y), float(z)]
    n = draw(st.integers(1, 4))
    step = draw(st.sampled_from([0.5, 1.0, 1.0, 1.5, 2.0]))
    mode = draw(st.sampled_from(["common", "shared"]))
    count = 1 if mode == "common" else draw(st.integers(1, 5))
    mid = {"low": [0.35 * x, 2.0], "high": [0.6 * x, y - 2.0]}
    fixed = draw(
        st.lists(
            st.one_of(
                st.builds(
                    lambda c, s, yaw: {"shape": "box", "center": c, "size": s, "yaw": yaw},
                    st.tuples(_f(0.35 * x, 0.6 * x), _f(2, y - 2), _f(0, z)).map(list),
                    st.tuples(_f(0.5, 4), _f(0.5, 4), _f(0.5, 6)).map(list),
                    _f(0, 90),
                ),
                st.builds(
                    lambda c, r: {"shape": "sphere", "center": c, "radius": r},
                    st.tuples(_f(0.35 * x, 0.6 * x), _f(2, y - 2), _f(1, z - 1)).map(list),
                    _f(0.3, 3),
                ),
                st.builds(
                    lambda b, r, h: {"shape": "cylinder", "base": b, "radius": r, "height": h},
                    st.tuples(_f(0.35 * x, 0.6 * x), _f(2, y - 2), st.just(0.0)).map(list),
                    _f(0.3, 2),
                    _f(1, z),
                ),
                st.builds(
                    lambda a, b, r: {"shape": "capsule", "start": a, "end": b, "radius": r},
                    st.tuples(_f(0.4 * x, 0.55 * x), _f(2, y - 2), _f(1, z - 1)).map(list),
                    st.tuples(_f(0.4 * x, 0.55 * x), _f(2, y - 2), _f(1, z - 1)).map(list),
                    _f(0.1, 0.8),
                ),
            ),
            max_size=2,
        )
    )
    generators = draw(
        st.lists(
            st.sampled_from(["buildings", "chimneys", "power_lines"]).map(
                lambda kind: {
                    "kind": kind,
                    "count": [0, 2],
                    "region": mid,
                    **{
                        "buildings": {"footprint": [1.0, 4.0], "height": [2.0, z - 2.0]},
                        "chimneys": {"radius": [0.5, 1.5], "height": [2.0, z - 1.0]},
                        "power_lines": {"span": [2.0, 8.0], "line_height": [2.0, z - 3.0]},
                    }[kind],
                }
            ),
            max_size=2,
        )
    )
    start = {"low": [1.0, 1.0, 1.0], "high": [0.3 * x, y - 1.0, z - 1.0]}
    region = {
        "low": [(0.4 if easy else 0.65) * x, 1.0, 1.0],
        "high": [(0.6 if easy else 1.0) * x - 1.0, y - 1.0, z - 1.0],
    }
    uavs = {
        "count": n,
        "radius": draw(_f(0.2, 0.6)),
        "step": step,
        "start": start,
        "separation": draw(_f(0.0, 2.0)),
        "mutual_collisions": draw(st.booleans()),
    }
    targets = {
        "mode": mode,
        "count": count,
        "region": region,
        "assignment": draw(st.sampled_from(["matching", "nearest"])),
        "radius": draw(_f(0.5, 2.5)),
        "clearance": draw(_f(0.0, 1.5)),
        "min_start_distance": draw(_f(0.0, 0.1 * x)),
    }
    if not fixed and not generators and draw(st.booleans()):  # fixed starts and targets
        uavs["positions"] = [[1.5 + 2 * i, 1.5 + 2 * i, 2.5] for i in range(n)]
        targets["points"] = [[x - 2.5, y - 2.5 - 3 * k, z / 2] for k in range(count)]
    scenario = {
        "name": "drawn",
        "world": {"bounds": bounds},
        "obstacles": {"fixed": fixed, "random": generators},
        "uavs": uavs,
        "targets": targets,
        "wind": {
            "speed_kmh": draw(_f(0, 15 if easy else 60)),
            "speed_jitter_kmh": draw(_f(0, 10)),
            "direction_deg": draw(st.none() | _f(0, 360)),
            "reference_height": draw(_f(1, 20)),
            "shear_exponent": draw(_f(0, 0.5)),
            "vertical_kmh": draw(_f(-5, 5)),
            "drift_gain": draw(_f(0, 0.05)),
            "gusts": {"sigma_kmh": draw(_f(0, 10)), "tau_steps": draw(_f(1, 40))},
        },
        "battery": {"capacity": draw(_f(200 if easy else 5, 400)), "hover": draw(_f(0, 1))},
        "rewards": {
            "distance": draw(st.sampled_from(["euclidean", "geodesic"])),
            "proximity_scaling": draw(st.booleans()),
            "team": draw(st.booleans()),
            "separation": draw(_f(-5, 0)),
            "separation_radius": draw(_f(0.5, 5)),
            "energy": draw(_f(-1, 0)),
            "step": draw(_f(-1, 0)),
            "reach": draw(_f(0, 500)),
            "crash": draw(_f(-500, 0)),
        },
        "episode": {"max_steps": draw(st.integers(40 if easy else 1, 60))},
        "sensing": {
            "neighbors": draw(st.integers(0, 4)),
            "ray_range": draw(st.integers(1, 8)),
            "clearance_range": draw(_f(1, 10)),
            "neighbor_range": draw(_f(1, 30)),
            "occupancy_margin": draw(_f(0, 1)),
        },
    }
    stages = draw(
        st.lists(
            st.sampled_from(
                [
                    {},
                    {"wind": {"speed_kmh": 0.0}},
                    {"episode": {"max_steps": 5}},
                    {"obstacles": {"random": []}},
                    {"targets": {"count": 1, "mode": "common"}},
                ]
            ),
            max_size=2,
        )
    )
    if stages:
        if "points" in targets:  # fixed points must match the count
            stages = [s for s in stages if "targets" not in s]
        scenario["curriculum"] = {
            "stages": [{"name": f"s{i}", "overrides": o} for i, o in enumerate(stages)]
        }
    return scenario


@st.composite
def envs(draw, easy: bool = False) -> InspectionEnv:
    """An env on a drawn small scenario, at a drawn curriculum stage (or as written)."""
    data = draw(small_scenario_dicts(easy))
    errors = scenario_errors(data)
    assert not errors, f"the strategy drew an invalid scenario: {errors[0]}"
    scn = scenario_from_dict(data)
    stage = (
        draw(st.none() | st.integers(0, len(scn.curriculum.stages) - 1))
        if scn.curriculum.stages
        else None
    )
    return InspectionEnv(scn, stage=stage)


GREEDY, OMIT = -2, -1
#: per step, one entry per agent: an action, OMIT (no action: it hovers) or GREEDY (towards its
#: goal); actions are sent for finished agents too (they are ignored)
PLANS = st.lists(
    st.lists(st.one_of(st.integers(0, 26), st.just(OMIT), st.just(GREEDY)), min_size=4, max_size=4),
    min_size=0,
    max_size=60,
)


def _greedy(env: InspectionEnv, i: int) -> int:
    """The action whose move points at UAV ``i``'s nearest target not yet inspected."""
    pos, targets = env.positions[i], env.targets
    left = targets[~env.inspected] if not env.inspected.all() else targets
    goal = left[np.argmin(np.linalg.norm(left - pos, axis=1))]
    d = np.where(np.abs(goal - pos) > 0.25, np.sign(goal - pos), 0).astype(int)
    return int((d[0] + 1) * 9 + (d[1] + 1) * 3 + (d[2] + 1))


def _actions(env: InspectionEnv, row: list[int], policy: str, t: int) -> dict[str, int]:
    out = {}
    for i, agent in enumerate(env.possible_agents):
        a = row[i % len(row)] if row else GREEDY
        if policy == "greedy" or (policy == "mixed" and t % 2 == 0):
            a = GREEDY
        if a == OMIT:
            continue
        if agent in env.agents:
            out[agent] = _greedy(env, i) if a == GREEDY else a
        elif a >= 0:
            out[agent] = a  # an action for a finished agent: ignored
    return out


def fly(env: InspectionEnv, seed: int, plan: list[list[int]], policy: str, check=None):
    """One episode from ``reset(seed)`` with ``plan`` (then hovering) until every flight has
    ended; ``check(env, before, result)`` after each step. Returns the trace: what reset and
    every step returned, the states and the scenes."""
    obs, infos = env.reset(seed=seed)
    trace = [(obs, infos, env.state(), env.scene())]
    max_steps = env.scenario.episode.max_steps
    for t in range(max_steps):
        if not env.agents:
            break
        before = {
            "agents": list(env.agents),
            "inspected": env.inspected,
            "outcome": {a: env.agent_info(a)["outcome"] for a in env.possible_agents},
            "inspected_by": {a: env.agent_info(a)["inspected"] for a in env.possible_agents},
            "t": t,
        }
        actions = _actions(env, plan[t] if t < len(plan) else [13], policy, t)
        result = env.step(actions)
        if check is not None:
            check(env, before, result)
        trace.append((*result, env.state(), env.scene()))
    assert not env.agents, f"still flying after max_steps={max_steps}: {env.agents}"
    return trace


def _reset_or_reject(env: InspectionEnv, seed: int) -> None:
    try:
        env.reset(seed=seed)
    except ScenarioError as err:  # a drawn layout no draw could solve: one line, then skip
        assert_one_line(err)
        event("no layout")
        reject()


def assert_in_spaces(env: InspectionEnv, obs: dict, where: str) -> None:
    for agent, o in obs.items():
        space = env.observation_space(agent)
        assert o.dtype == np.float32 and o.shape == space.shape, (where, agent, o.dtype, o.shape)
        assert np.isfinite(o).all(), f"{where}: {agent}: non-finite observation {o}"
        assert space.contains(o), f"{where}: {agent}: outside {space}: {o.min()}..{o.max()}"
    state = env.state()
    assert state.dtype == np.float32 and np.isfinite(state).all(), where
    assert env.state_space.contains(state), f"{where}: state outside {env.state_space}"


def check_step(env: InspectionEnv, before: dict, result) -> None:
    """Spaces, finite values and PettingZoo's bookkeeping after one step."""
    obs, rewards, terminations, truncations, infos = result
    t, acting, max_steps = before["t"] + 1, before["agents"], env.scenario.episode.max_steps
    where = f"step {t}"
    for name, d in (
        ("obs", obs),
        ("rewards", rewards),
        ("terminations", terminations),
        ("truncations", truncations),
        ("infos", infos),
    ):
        assert list(d) == acting, f"{where}: {name} for {list(d)}, acting {acting}"
    assert_in_spaces(env, obs, where)
    for agent in acting:
        r, info = rewards[agent], infos[agent]
        assert isinstance(r, float) and math.isfinite(r), f"{where}: {agent}: reward {r!r}"
        assert isinstance(terminations[agent], bool) and isinstance(truncations[agent], bool)
        outcome = info["outcome"]
        assert info["step"] == t and 0.0 <= info["battery"] <= 1.0, (where, info)
        scalars = {k: v for k, v in info.items() if k != "action_mask"}
        assert all(isinstance(v, int | float) and math.isfinite(v) for v in scalars.values()), info
        mask = info["action_mask"]
        assert mask.dtype == np.int8 and mask.shape == (N_ACTIONS,) and mask[HOVER] == 1, mask
        assert set(np.unique(mask)) <= {0, 1}, mask
        assert truncations[agent] == (outcome == OUTCOME_CODE["timeout"]), (where, info)
        assert terminations[agent] == (outcome not in (0, OUTCOME_CODE["timeout"])), info
        assert not (terminations[agent] and truncations[agent])
        if outcome == OUTCOME_CODE["timeout"]:
            assert t == max_steps, f"{where}: timeout before max_steps={max_steps}"
    assert env.agents == [a for a in acting if not (terminations[a] or truncations[a])]
    if t >= max_steps:
        assert env.agents == [], f"{where}: flying beyond max_steps={max_steps}"


@pytest.mark.slow
@ci(max_examples=200)
@given(
    env=envs(),
    seed=st.integers(0, 2**32 - 1),
    plan=PLANS,
    policy=st.sampled_from(["random", "mixed", "greedy"]),
)
def test_random_episodes_stay_in_their_spaces_and_end_within_max_steps(env, seed, plan, policy):
    _reset_or_reject(env, seed)
    trace = fly(env, seed, plan, policy, check=check_step)
    obs, infos, _, _ = trace[0]
    assert list(obs) == list(infos) == env.possible_agents
    assert_in_spaces(env, obs, "reset")
    assert 1 <= len(trace) - 1 <= env.scenario.episode.max_steps
    event(f"steps: {'max' if len(trace) - 1 == env.scenario.episode.max_steps else 'fewer'}")


def _strict_json(scene: dict) -> dict:
    text = json.dumps(scene, allow_nan=False)  # strict JSON: no NaN or Infinity either
    return json.loads(text)


@pytest.mark.slow
@ci(max_examples=100)
@given(
    env=envs(),
    seed=st.integers(0, 2**32 - 1),
    plan=PLANS,
    policy=st.sampled_from(["random", "mixed", "greedy"]),
)
def test_scene_always_serialises(env, seed, plan, policy):
    _reset_or_reject(env, seed)

    def check(env, before, result):
        scene = _strict_json(env.scene())
        assert scene["step"] == before["t"] + 1
        assert np.allclose(scene["uavs"]["positions"], env.positions)
        assert len(scene["targets"]) == len(env.targets)

    trace = fly(env, seed, plan, policy, check=check)
    _strict_json(trace[0][-1])


def check_arrivals(env: InspectionEnv, before: dict, result) -> None:
    """A reported arrival is within ``targets.radius`` of a target; a UAV still flying is
    within reach of no target left."""
    _, _, _, _, infos = result
    pos, targets = env.positions, env.targets
    r2 = env.scenario.targets.radius**2 * (1 + 1e-9)
    d2 = ((pos[:, None, :] - targets[None]) ** 2).sum(axis=2)  # (N, K)
    newly = env.inspected & ~before["inspected"]
    reached = OUTCOME_CODE["reached"]
    for i, agent in enumerate(env.possible_agents):
        if agent not in before["agents"]:
            continue
        info = infos[agent]
        if env.scenario.targets.mode == "common" and info["outcome"] == reached:
            event("arrival")
            assert d2[i, 0] <= r2, (
                f"{agent} reported reached {math.sqrt(d2[i, 0]):.3f} from "
                f"the target (radius {env.scenario.targets.radius})"
            )
        gained = info["inspected"] - before["inspected_by"][agent]
        if gained and env.scenario.targets.mode == "shared":
            event("inspection")
            near = np.count_nonzero(newly & (d2[i] <= r2))
            assert near >= gained, (
                f"{agent} inspected {gained} targets, {near} newly inspected ones within radius"
            )
        if info["outcome"] == reached and env.scenario.targets.mode == "shared":
            assert env.inspected.all(), f"{agent} reached, targets left {~env.inspected}"
    for agent in env.agents:  # still flying: nothing left within reach
        i = env.possible_agents.index(agent)
        left = (
            ~env.inspected
            if env.scenario.targets.mode == "shared"
            else np.ones(len(targets), dtype=bool)
        )
        assert not (d2[i][left] <= env.scenario.targets.radius**2 * (1 - 1e-9)).any(), (
            f"{agent} is within the radius of a target left and still flying"
        )


@pytest.mark.slow
@ci(max_examples=200)
@given(
    env=st.one_of(envs(easy=True), envs()),
    seed=st.integers(0, 2**32 - 1),
    plan=PLANS,
    policy=st.sampled_from(["greedy", "greedy", "mixed"]),
)
def test_a_reported_arrival_is_within_the_target_radius(env, seed, plan, policy):
    _reset_or_reject(env, seed)
    fly(env, seed, plan, policy, check=check_arrivals)


def _same(a: Any, b: Any, where: str = "") -> None:
    """Exactly equal, arrays bitwise."""
    if isinstance(a, np.ndarray):
        assert isinstance(b, np.ndarray) and a.dtype == b.dtype and np.array_equal(a, b), where
    elif isinstance(a, dict):
        assert isinstance(b, dict) and list(a) == list(b), (where, list(a), list(b))
        for k in a:
            _same(a[k], b[k], f"{where}.{k}")
    elif isinstance(a, list | tuple):
        assert type(a) is type(b) and len(a) == len(b), where
        for i, (x, y) in enumerate(zip(a, b, strict=True)):
            _same(x, y, f"{where}[{i}]")
    else:
        assert a == b and type(a) is type(b), f"{where}: {a!r} != {b!r}"


@pytest.mark.slow
@ci(max_examples=100)
@given(
    env=envs(),
    seed=st.integers(0, 2**32 - 1),
    plan=PLANS,
    policy=st.sampled_from(["random", "mixed", "greedy"]),
)
def test_the_same_seed_gives_the_same_episode(env, seed, plan, policy):
    _reset_or_reject(env, seed)
    first = fly(env, seed, plan, policy)
    twin = InspectionEnv(env.base_scenario, stage=env.stage)
    _same(first, fly(twin, seed, plan, policy), "a second env")
    _same(first, fly(env, seed, plan, policy), "the same env, reset again")


@pytest.mark.parametrize("name", sorted(BASES))
def test_the_bases_are_valid(name):
    """The property tests start from valid plants (else every draw is a refusal)."""
    assert scenario_errors(copy.deepcopy(BASES[name])) == []


# ================================================================ found by the properties
# Minimal inputs of the bugs the properties above found (issue 14), fixed since.
@pytest.mark.parametrize("uavs", [[], 0, None, "x"])
def test_a_stage_overriding_uavs_with_no_mapping_is_one_line(uavs):
    data = {
        **base_dict(),
        "curriculum": {"stages": [{"name": "easy", "overrides": {"uavs": uavs}}]},
    }
    errors = scenario_errors(data)
    assert [e.key for e in errors] == ["curriculum.stages[0].overrides.uavs"], errors
    assert_one_line(errors[0], data, "<dict>")


def test_curriculum_window_is_bounded():
    data = {**base_dict(), "curriculum": {"window": 2**63}}
    assert scenario_errors(data), "curriculum.window 2**63 is accepted"


@pytest.mark.parametrize("key", ["bad\nkey", "\r"])
def test_a_line_break_in_an_unknown_key_stays_one_line(tmp_path, key):
    path = tmp_path / "key.yaml"
    path.write_text(yaml.safe_dump({**base_dict(), "battery": {key: 1}}), encoding="utf-8")
    with pytest.raises(ScenarioError) as exc:
        load_scenario(path)
    line = str(exc.value)
    assert line.splitlines() == [line], line


def test_a_key_that_is_no_string_in_params_names_no_internal_location():
    with pytest.raises(ScenarioError) as exc:
        scenario_from_dict({**base_dict(), "layout": {"params": {0: 1}}})
    assert "[key]" not in exc.value.key, str(exc.value)


def test_a_subnormal_battery_capacity_is_refused():
    try:
        scn = scenario_from_dict({**base_dict(), "battery": {"capacity": 1e-310}})
    except ScenarioError:
        return  # refused at validation: fixed
    env = InspectionEnv(scn)
    env.reset(seed=0)
    obs, *_ = env.step({"uav_0": 13})
    assert np.isfinite(obs["uav_0"]).all() and env.observation_space("uav_0").contains(obs["uav_0"])
