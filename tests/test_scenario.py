"""Scenario files: every shipped YAML loads, every bad file gives one clear line."""

from __future__ import annotations

import textwrap
from pathlib import Path

import pytest
import yaml
from conftest import SCENARIO_DIR, SCENARIO_FILES, make_scenario

import fleet.envs.scenario as scenario_module
from fleet.envs import InspectionEnv, schema
from fleet.envs.scenario import Scenario, ScenarioError, load_scenario, scenario_errors


# ---------------------------------------------------------------- shipped files
def test_scenario_dir_is_not_empty():
    names = {p.stem for p in SCENARIO_FILES}
    assert {"single_uav", "fleet_inspection"} <= names


def test_every_scenario_loads(scenario_path: Path):
    scn = load_scenario(scenario_path)
    assert isinstance(scn, Scenario)
    assert scn.name == scenario_path.stem
    assert scn.source == str(scenario_path)
    assert scn.n_agents == scn.uavs.count >= 1


def test_every_curriculum_stage_resolves(scenario_path: Path):
    scn = load_scenario(scenario_path)
    for i in range(len(scn.curriculum.stages)):
        staged = scn.at_stage(i)
        assert isinstance(staged, Scenario)
        assert staged.n_agents == scn.n_agents  # a stage never changes the agent set
        assert staged.source == scn.source
    assert scn.n_stages == max(1, len(scn.curriculum.stages))


def test_curriculum_stages_apply_their_overrides():
    scn = load_scenario(SCENARIO_DIR / "single_uav.yaml")
    assert len(scn.curriculum.stages) == 3
    first = scn.at_stage(0)
    assert first.wind.speed_kmh == 10.0
    assert first.wind.gusts.sigma_kmh == 1.0
    assert first.wind.shear_exponent == scn.wind.shear_exponent  # nested keys merge
    assert first.obstacles.random == []  # lists are replaced: the open plant has no buildings
    assert scn.at_stage(1).obstacles.random[0].count == (3, 6)
    assert scn.at_stage(2) == scn  # an empty override is the file as written
    assert scn.final == scn.at_stage(2)
    with pytest.raises(ScenarioError, match="no stage 3"):
        scn.at_stage(3)


def test_env_builds_at_every_stage(scenario_path: Path):
    scn = load_scenario(scenario_path)
    for stage in range(len(scn.curriculum.stages)):
        env = InspectionEnv(scn, stage=stage)
        obs, _ = env.reset(seed=stage)
        assert set(obs) == set(env.possible_agents)


# ---------------------------------------------------------------- bad files
GOOD = """\
name: tiny
world: {bounds: [40, 40, 20]}
uavs: {count: 1, start: {low: [2, 2, 2], high: [8, 38, 6]}}
targets: {region: {low: [30, 2, 2], high: [38, 38, 10]}, min_start_distance: 0}
"""

BAD_FILES = {
    "unknown_top_key": (GOOD + "colour: red\n", "colour", "unknown key"),
    "unknown_nested_key": (GOOD + "wind: {sped_kmh: 30}\n", "wind.sped_kmh", "unknown key"),
    "wrong_type": (
        GOOD.replace("count: 1,", "count: many,"),
        "uavs.count",
        "integer",
    ),
    "target_outside_world": (
        GOOD.replace("min_start_distance: 0}", "min_start_distance: 0, points: [[55, 5, 5]]}"),
        "targets.points[0]",
        "outside the world",
    ),
    "empty_start_region": (
        GOOD.replace("low: [2, 2, 2], high: [8, 38, 6]", "low: [9, 2, 2], high: [8, 38, 6]"),
        "uavs.start",
        "empty region",
    ),
    "no_targets": (
        GOOD.replace("min_start_distance: 0}", "min_start_distance: 0, count: 0}"),
        "targets.count",
        "greater than or equal to 1",
    ),
    "common_mode_many_targets": (
        GOOD.replace("min_start_distance: 0}", "min_start_distance: 0, count: 3}"),
        "targets.count",
        "common",
    ),
    "unknown_obstacle_shape": (
        GOOD + "obstacles: {fixed: [{shape: cone, center: [5, 5, 5], radius: 1}]}\n",
        "obstacles.fixed[0]",
        "cone",
    ),
    "obstacle_missing_key": (
        GOOD + "obstacles: {fixed: [{shape: box, center: [20, 20, 5]}]}\n",
        "obstacles.fixed[0].size",
        "required key is missing",
    ),
    "unknown_generator": (
        GOOD + "obstacles: {random: [{kind: trees, count: [1, 2]}]}\n",
        "obstacles.random[0]",
        "trees",
    ),
    "bad_override_key": (
        GOOD + "curriculum: {stages: [{name: a, overrides: {wnd: {speed_kmh: 3}}}]}\n",
        "curriculum.stages[0].overrides.wnd",
        "unknown",
    ),
    "bad_nested_override_key": (
        GOOD + "curriculum: {stages: [{name: a}, {name: b, overrides: {wind: {sped_kmh: 3}}}]}\n",
        "curriculum.stages[1].overrides.wind.sped_kmh",
        "unknown key",
    ),
    "bad_override_value": (
        GOOD + "curriculum: {stages: [{name: a, overrides: {uavs: {count: 0}}}]}\n",
        "curriculum.stages[0].overrides.uavs.count",
        "greater than or equal to 1",
    ),
    "override_of_curriculum": (
        GOOD + "curriculum: {stages: [{name: a, overrides: {curriculum: {window: 3}}}]}\n",
        "curriculum.stages[0].overrides.curriculum",
        "not overridable",
    ),
}


def _assert_one_line(err: ScenarioError, path: Path, key: str | None) -> str:
    msg = str(err)
    assert "\n" not in msg, msg
    assert msg.startswith(f"{path}: "), msg
    assert path.name in msg
    if key is not None:
        assert err.key == key, msg
        assert f": {key}: " in msg, msg
    return msg


@pytest.mark.parametrize("case", sorted(BAD_FILES))
def test_bad_file_gives_one_line_error(tmp_path: Path, case: str):
    text, key, problem = BAD_FILES[case]
    path = tmp_path / f"{case}.yaml"
    path.write_text(text)
    with pytest.raises(ScenarioError) as info:
        load_scenario(path)
    msg = _assert_one_line(info.value, path, key)
    assert problem in msg, msg


def test_good_base_file_loads(tmp_path: Path):
    """The base of the bad files is itself valid, so each bad file has exactly its own fault."""
    path = tmp_path / "tiny.yaml"
    path.write_text(GOOD)
    assert load_scenario(path).name == "tiny"


def test_invalid_yaml(tmp_path: Path):
    path = tmp_path / "broken.yaml"
    path.write_text("name: broken\nuavs: {count: 2\nwind: [1, 2\n")
    with pytest.raises(ScenarioError) as info:
        load_scenario(path)
    msg = _assert_one_line(info.value, path, None)
    assert "not valid YAML" in msg


def test_missing_file(tmp_path: Path):
    path = tmp_path / "nowhere.yaml"
    with pytest.raises(ScenarioError) as info:
        load_scenario(path)
    msg = _assert_one_line(info.value, path, None)
    assert "cannot read" in msg


@pytest.mark.parametrize("text", ["", "\n# only a comment\n"], ids=["empty", "comment_only"])
def test_empty_file(tmp_path: Path, text: str):
    path = tmp_path / "empty.yaml"
    path.write_text(text)
    with pytest.raises(ScenarioError) as info:
        load_scenario(path)
    msg = _assert_one_line(info.value, path, None)
    assert "empty" in msg


def test_file_that_is_not_a_mapping(tmp_path: Path):
    path = tmp_path / "list.yaml"
    path.write_text("- 1\n- 2\n")
    with pytest.raises(ScenarioError) as info:
        load_scenario(path)
    _assert_one_line(info.value, path, None)


@pytest.mark.parametrize(
    ("override", "key"),
    [
        ({"uavs": {"positions": [[500.0, 1.0, 1.0]]}}, "uavs.positions[0]"),  # a cross check
        ({"layout": {"plugin": "no_such_layout"}}, "layout.plugin"),  # a plugin check
    ],
    ids=["cross-check", "plugin"],
)
def test_a_stage_is_checked_as_a_file_is(override, key):
    """A hand-built scenario's stages are not checked when it is built; at_stage checks the
    merged stage with the loader's checks, those beyond the schema included."""
    scn = make_scenario(curriculum={"stages": [{"name": "s", "overrides": override}]})
    with pytest.raises(ScenarioError) as info:
        scn.at_stage(0)
    assert info.value.key == f"curriculum.stages[0].overrides.{key}"


def test_the_loader_re_exports_the_schema():
    """``fleet.envs.scenario`` is the loader; the models are ``fleet.envs.schema``'s, the same
    objects under both names."""
    exported = {name: getattr(scenario_module, name) for name in scenario_module.__all__}
    shared = {name for name in exported if hasattr(schema, name)}
    assert {"Scenario", "ScenarioError", "Wind", "Targets", "Int", "Real", "MAX_SEED"} <= shared
    assert all(exported[name] is getattr(schema, name) for name in shared)
    assert not hasattr(schema, "load_scenario") and not hasattr(schema, "IntRange")


def test_scenario_error_is_a_value_error():
    with pytest.raises(ValueError):
        make_scenario(uavs={"count": 0})


def test_scenario_errors_lists_every_problem(tmp_path: Path):
    path = tmp_path / "many.yaml"
    path.write_text(
        textwrap.dedent(
            """\
            name: many
            colour: red
            uavs: {count: many, radius: -1}
            wind: {sped_kmh: 30}
            """
        )
    )
    data = yaml.safe_load(path.read_text())
    errors = scenario_errors(data, source=str(path))
    keys = {e.key for e in errors}
    assert {"colour", "uavs.count", "uavs.radius", "wind.sped_kmh"} <= keys, keys
    for err in errors:
        assert isinstance(err, ScenarioError)
        _assert_one_line(err, path, err.key)
    # load_scenario stops at the first of them, with the same one-line form
    with pytest.raises(ScenarioError) as info:
        load_scenario(path)
    assert info.value.key in keys


def test_scenario_errors_empty_for_a_good_file(scenario_path: Path):
    data = yaml.safe_load(scenario_path.read_text())
    assert scenario_errors(data, source=str(scenario_path)) == []


def test_scenario_is_frozen():
    scn = make_scenario()
    with pytest.raises(Exception):  # noqa: B017 - pydantic's frozen-instance error
        scn.uavs.count = 3  # type: ignore[misc]
