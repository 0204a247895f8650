"""The trajectory export's format (``fleet.trajectory``): the committed JSON Schema, real exports
that validate, and damaged ones that each get one line naming the key, through every reader."""

from __future__ import annotations

import copy
import json
import subprocess
import sys

import pytest
from conftest import ROOT, fails_with_one_line
from view_helpers import hover_export

from fleet.envs.scenario import load_scenario, scenario_from_dict
from fleet.replay import ReplayError, replay_exported
from fleet.trajectory import (
    SCHEMA_PATH,
    TrajectoryError,
    json_schema,
    read_export,
    schema_text,
    validate_export,
)

HOSTILE = "<img src=x onerror=\"document.title='ran'\">"


@pytest.fixture(scope="module")
def export() -> dict:
    """One episode of fleet_inspection (4 UAVs, 12 points) in which every UAV hovers."""
    return hover_export("fleet_inspection", 6)


def _damaged(export: dict, change) -> dict:
    out = copy.deepcopy(export)
    change(out)
    return out


def _uav(data: dict, i: int = 1) -> dict:
    return data["episodes"][0]["uavs"][i]


def test_the_committed_schema_is_the_models():
    committed = (ROOT / SCHEMA_PATH).read_text()
    assert committed == schema_text(), (
        f"{SCHEMA_PATH} is stale: python -m fleet.trajectory {SCHEMA_PATH}"
    )
    schema = json_schema()
    assert schema["properties"]["version"]["enum"] == [1]
    uav = schema["$defs"]["Uav"]
    assert uav["additionalProperties"] is False and "return" in uav["properties"]
    assert set(uav["properties"]["outcome"]["anyOf"][0]["enum"]) == {
        "reached",
        "crashed",
        "battery",
        "timeout",
        "landed",
    }


def test_the_docs_link_the_schema():
    for page in ("evaluation.md", "viewer.md"):
        assert "(trajectory.schema.json)" in (ROOT / "docs" / "guide" / page).read_text()


def test_what_fleet_writes_validates(export, tmp_path):
    """The writer's export (replayed: battery, inspections, action offsets) and a mesh plant's
    (vertices and faces) both validate, and read back from a file the same."""
    read = validate_export(export, "x")
    assert len(read.episodes[0].uavs) == 4 and read.episodes[0].uavs[0].battery[0] == 1.0
    mesh = validate_export(hover_export("mesh_plant", 3), "mesh")
    assert sum(o.faces is not None for o in mesh.episodes[0].scene.obstacles) == 4
    path = tmp_path / "traj.json"
    path.write_text(json.dumps(export))
    assert read_export(path) == read


def test_an_older_export_still_opens(export, tmp_path, capsys):
    """An export of the first fleet: no replay, no assigned points, no action offsets."""
    old = copy.deepcopy(export)
    old.pop("action_offsets")
    for ep in old["episodes"]:
        ep.pop("inspected_at")
        ep["scene"].pop("assignment")
        for u in ep["uavs"]:
            for key in ("battery", "assigned"):
                u.pop(key)
    path = tmp_path / "old.json"
    path.write_text(json.dumps(old))
    assert read_export(path).episodes[0].uavs[0].battery is None
    from fleet.cli import main

    assert main(["view", str(path), "--quiet"]) == 0


#: (what is damaged, the change, the key the line names, words of the problem)
DAMAGES = [
    ("uavs a string", lambda d: d["episodes"][0].update(uavs="abc"), "episodes[0].uavs", "list"),
    (
        "a position a string",
        lambda d: _uav(d)["positions"][2].__setitem__(1, "a"),
        "episodes[0].uavs[1].positions[2][1]",
        "number",
    ),
    ("no scene", lambda d: d["episodes"][0].pop("scene"), "episodes[0].scene", "missing"),
    (
        "NaN",
        lambda d: _uav(d)["positions"][1].__setitem__(0, float("nan")),
        "uavs[1].positions[1][0]",
        "finite",
    ),
    (
        "inf",
        lambda d: _uav(d)["positions"][1].__setitem__(2, float("inf")),
        "uavs[1].positions[1][2]",
        "finite",
    ),
    (
        "1e308",
        lambda d: _uav(d)["positions"][1].__setitem__(0, 1e308),
        "uavs[1].positions[1][0]",
        "1000000000",
    ),
    (
        "out of the world",
        lambda d: _uav(d)["positions"][1].__setitem__(0, -5000.0),
        "uavs[1].positions[1]",
        "outside the world",
    ),
    (
        "a teapot",
        lambda d: d["episodes"][0]["scene"]["obstacles"][0].update(shape="teapot"),
        "episodes[0].scene.obstacles[0].shape",
        "unknown obstacle shape",
    ),
    ("version 99", lambda d: d.update(version=99), "version", "unknown version"),
    ("no version", lambda d: d.pop("version"), "version", "missing"),
    (
        "an unknown outcome",
        lambda d: _uav(d).update(outcome="won"),
        "uavs[1].outcome",
        "'reached'",
    ),
    (
        "an unknown crash kind",
        lambda d: _uav(d).update(crash="exploded"),
        "uavs[1].crash",
        "unknown crash kind",
    ),
    ("a hostile agent", lambda d: _uav(d).update(agent=HOSTILE), "uavs[1].agent", "pattern"),
    ("a hostile outcome", lambda d: _uav(d).update(outcome=HOSTILE), "uavs[1].outcome", "got"),
    (
        "a key a box lacks",
        lambda d: d["episodes"][0]["scene"]["obstacles"][0].update(file="/etc/passwd"),
        "scene.obstacles[0].file",
        "unknown key",
    ),
    (
        "an action too few",
        lambda d: _uav(d)["actions"].pop(),
        "uavs[1].actions",
        "one fewer",
    ),
    (
        "an action that is none",
        lambda d: _uav(d)["actions"].__setitem__(0, 99),
        "uavs[1].actions[0]",
        "no action 99",
    ),
    (
        "a point that is none",
        lambda d: _uav(d)["assigned"].__setitem__(0, 500),
        "uavs[1].assigned[0]",
        "no point 500",
    ),
    (
        "a battery above full",
        lambda d: _uav(d)["battery"].__setitem__(0, 1.5),
        "uavs[1].battery[0]",
        "less than or equal to 1",
    ),
    (
        "a bool for a number",
        lambda d: _uav(d).update(energy=True),
        "uavs[1].energy",
        "number",
    ),
    (
        "an inspection by no UAV",
        lambda d: d["episodes"][0]["inspected_at"].__setitem__(0, [1, 9]),
        "episodes[0].inspected_at[0]",
        "no UAV 9",
    ),
    ("an unknown key", lambda d: _uav(d).update(colour="red"), "uavs[1].colour", "unknown key"),
]


@pytest.mark.parametrize(
    ("change", "key", "words"), [d[1:] for d in DAMAGES], ids=[d[0] for d in DAMAGES]
)
def test_a_damaged_export_is_one_line_naming_the_key(export, change, key, words, tmp_path, capsys):
    path = tmp_path / "traj.json"
    path.write_text(json.dumps(_damaged(export, change)))
    line = fails_with_one_line(["view", str(path)], capsys, str(path), key, words)
    assert line.startswith("fleet view: error: ")
    assert not path.with_suffix(".html").exists()


def test_failures_script_refuses_a_damaged_export_in_one_line(export, tmp_path):
    path = tmp_path / "traj.json"
    path.write_text(json.dumps(_damaged(export, DAMAGES[3][1])))
    script = ROOT / "scripts" / "failures.py"
    done = subprocess.run(
        [sys.executable, str(script), str(path)], capture_output=True, text=True, timeout=120
    )
    assert done.returncode == 2 and "Traceback" not in done.stderr
    assert done.stderr.splitlines() == [
        f"failures.py: error: {path}: episodes[0].uavs[1].positions[1][0]: "
        "Input should be a finite number (got nan)"
    ]


def test_an_exported_episode_replays_as_exported(export):
    dump = load_scenario("fleet_inspection").model_dump(mode="json", exclude={"source"})
    dump["episode"]["max_steps"] = 6  # as the export was flown
    scenario = scenario_from_dict(dump, source="fleet_inspection").final
    episode = validate_export(export, "x").episodes[0]
    replayed = replay_exported(scenario, episode)
    assert replayed.battery == [u.battery for u in episode.uavs]
    moved = _damaged(export, lambda d: _uav(d, 0)["actions"].__setitem__(0, 0))
    with pytest.raises(ReplayError, match="uav_0"):
        replay_exported(scenario, validate_export(moved, "x").episodes[0])


def test_a_trajectory_error_is_one_line_for_any_value(export):
    """Strings with line breaks and huge values are cut and escaped in the message."""
    bad = _damaged(export, lambda d: _uav(d).update(crash="a\nb" * 10_000))
    with pytest.raises(TrajectoryError) as err:
        validate_export(bad, "x")
    assert "\n" not in str(err.value) and len(str(err.value)) < 400
