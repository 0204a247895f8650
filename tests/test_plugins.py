"""Plugins: the registry, the example plugin package, ``fleet scenarios``, and clear errors.

The example package ``examples/plugin_package`` (a ``pipe_rack`` layout and a ``valley`` wind,
declared as entry points) is installed by the README's test install command, which ``.ci/run``
runs: ``pip install -c constraints.txt -e ".[test]" -e examples/plugin_package``. Plugins that
fail are written into a temporary module and named as ``module:function``.
"""

from __future__ import annotations

import json
import sys
import textwrap
import warnings
from pathlib import Path

import numpy as np
import pytest
import yaml
from conftest import ROOT, make_scenario
from pettingzoo.test import parallel_api_test

from fleet.cli import main
from fleet.envs import InspectionEnv, layout
from fleet.envs.plugins import (
    BUILTIN_LAYOUTS,
    BUILTIN_WIND,
    LayoutResult,
    PluginError,
    registry,
    resolve_layout,
)
from fleet.envs.scenario import ScenarioError, load_scenario

PLUGIN_DIR = ROOT / "examples" / "plugin_package"
PLUGIN_SCENARIO = PLUGIN_DIR / "scenario.yaml"
MODULE = "fleet_test_plugins_mod"

PLUGIN_SOURCE = """
import numpy as np
from fleet.envs import geometry as geo
from fleet.envs.plugins import LayoutResult

CANDIDATES = np.array([[30.2, 30.7, 6.1], [30.2, 10.7, 12.9], [20.0, 35.0, 4.0]])

def two_towers(scenario, rng, *, height=8.0):
    x = float(rng.uniform(15, 25))
    return LayoutResult([geo.cylinder_from_base((x, 20.0, 0.0), 1.0, height)], CANDIDATES)

def with_map(scenario, rng, *, map_file, tag=""):
    return LayoutResult([])

def boom(scenario, rng):
    raise RuntimeError("kaput")

def flat_targets(scenario, rng):
    return LayoutResult([], np.zeros((4, 2)))

def not_a_result(scenario, rng):
    return []

def bad_obstacle(scenario, rng):
    return LayoutResult([{"shape": "box"}])

class Calm:
    def __init__(self, scenario, *, speed=2.0):
        self.speed = speed
    def reset(self, rng):
        return float(rng.uniform(0.5, 1.0))
    def __call__(self, positions, t, state):
        out = np.zeros_like(positions)
        out[:, 1] = self.speed * state
        return out

class FlatWind(Calm):
    def __call__(self, positions, t, state):
        return np.zeros(len(positions))

class NanWind(Calm):
    def __call__(self, positions, t, state):
        return np.full(positions.shape, np.nan)

class ResetBoom(Calm):
    def reset(self, rng):
        raise ValueError("no state today")

def no_reset(scenario):
    return lambda positions, t, state: positions

class Strict:
    def __init__(self, scenario, *, depth):
        self.depth = depth
"""


@pytest.fixture(scope="module", autouse=True)
def plugin_module(tmp_path_factory):
    """A module of test plugins, importable as ``fleet_test_plugins_mod``."""
    folder = tmp_path_factory.mktemp("plugins")
    (folder / f"{MODULE}.py").write_text(PLUGIN_SOURCE)
    sys.path.insert(0, str(folder))
    yield
    sys.path.remove(str(folder))
    sys.modules.pop(MODULE, None)


@pytest.fixture(scope="module")
def example_package():
    if "pipe_rack" not in registry("layout") or "valley" not in registry("wind"):
        pytest.fail(
            "the example plugin package is not installed: pip install -e "
            "examples/plugin_package (part of the README's test install command)"
        )


def _plugin(name: str) -> str:
    return f"{MODULE}:{name}"


def _one_line(err: BaseException, *words: str) -> None:
    text = str(err)
    assert "\n" not in text, text
    for w in words:
        assert w in text, (w, text)


def _write(tmp_path: Path, data: dict, name: str = "plant.yaml") -> Path:
    path = tmp_path / name
    path.write_text(yaml.safe_dump(data))
    return path


def _plant(**over) -> dict:
    """A small scenario dict (as a file would hold) with a test plugin layout."""
    data = {
        "name": "test_plant",
        "world": {"bounds": [40, 40, 16]},
        "layout": {"plugin": _plugin("two_towers")},
        "uavs": {"count": 1, "start": {"low": [2, 2, 2], "high": [8, 38, 8]}},
        "targets": {
            "region": {"low": [1, 1, 1], "high": [39, 39, 15]},
            "clearance": 1.0,
            "min_start_distance": 5.0,
        },
        "wind": {"model": _plugin("Calm"), "gusts": {"sigma_kmh": 0.0}},
        "episode": {"max_steps": 30},
        "training": {
            "n_envs": 2,
            "eval_episodes": 1,
            "threads": 1,
            "dqn": {"hidden": [16], "learning_starts": 32, "batch_size": 16},
        },
    }
    for key, value in over.items():
        data[key] = {**data.get(key, {}), **value} if isinstance(value, dict) else value
    return data


# ---------------------------------------------------------------- the registry
def test_the_layout_result_is_the_layouts_own():
    """The result type lives beside the layout; the registry hands the same class on."""
    drawn = resolve_layout(make_scenario())(np.random.default_rng(0))
    assert LayoutResult is layout.LayoutResult and type(drawn) is layout.LayoutResult


def test_registry_holds_builtins_and_the_example_entry_points(example_package):
    layouts, winds = registry("layout"), registry("wind")
    assert set(BUILTIN_LAYOUTS) <= set(layouts) and set(BUILTIN_WIND) <= set(winds)
    assert layouts["random"].origin == "built-in"
    assert layouts["pipe_rack"].target == "fleet_example_plant:pipe_rack"
    assert winds["valley"].origin.startswith("fleet-example-plant")


def test_cli_list_shows_scenarios_and_plugins(example_package, capsys):
    assert main(["scenarios", "list"]) == 0
    out = capsys.readouterr().out
    for word in (
        "mesh_plant",
        "wind_field",
        "single_uav",
        "random",
        "power_law",
        "field",
        "pipe_rack",
        "valley",
        "fleet-example-plant",
    ):
        assert word in out, word


# ---------------------------------------------------------------- the example package
def test_cli_validate_the_example_plugin_scenario(example_package, capsys):
    assert main(["scenarios", "validate", str(PLUGIN_SCENARIO)]) == 0
    assert "ok" in capsys.readouterr().out


def test_example_plugin_env_contract_and_determinism(example_package):
    env = InspectionEnv(PLUGIN_SCENARIO)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        parallel_api_test(env, num_cycles=60)
    keys = []
    for seed in (3, 3, 4):
        env.reset(seed=seed)
        keys.append((tuple(o.center for o in env.layout.obstacles), env.targets.tobytes()))
    assert keys[0] == keys[1] != keys[2]
    assert any(o.kind == "pipe" for o in env.layout.obstacles)
    wind = env.scene()["wind_kmh"]
    assert abs(wind[1]) > 0 and abs(wind[0]) < 1e-9  # the valley runs along +y (axis 90)


@pytest.mark.slow
def test_train_a_few_hundred_steps_on_the_example_plugins(example_package, tmp_path: Path):
    out = tmp_path / "run"
    assert (
        main(["train", str(PLUGIN_SCENARIO), "--steps", "300", "--out", str(out), "--quiet"]) == 0
    )
    rows = [json.loads(line) for line in (out / "metrics.jsonl").read_text().splitlines()]
    assert rows and sum(r["steps"] for r in rows) <= 300
    config = json.loads((out / "config.json").read_text())
    assert config["scenario"]["layout"]["plugin"] == "pipe_rack"
    assert config["scenario"]["wind"]["model"] == "valley"


def test_cli_show_draws_a_plugin_layout(example_package, tmp_path: Path, capsys):
    out = tmp_path / "plant.png"
    assert main(["scenarios", "show", str(PLUGIN_SCENARIO), "--out", str(out), "--seed", "2"]) == 0
    assert out.stat().st_size > 5000
    assert main(["scenarios", "show", str(PLUGIN_SCENARIO), "--stage", "1"]) == 2
    assert "--stage" in capsys.readouterr().err


# ---------------------------------------------------------------- module:function plugins
def test_candidate_targets_come_from_the_layout():
    scn = make_scenario(
        layout={"plugin": _plugin("two_towers"), "params": {"height": 6.0}},
        targets={"points": None, "mode": "shared", "count": 2, "clearance": 1.0},
    )
    env = InspectionEnv(scn)
    cells = np.floor(np.array([[30.2, 30.7, 6.1], [30.2, 10.7, 12.9], [20.0, 35.0, 4.0]])) + 0.5
    for seed in range(4):
        env.reset(seed=seed)
        for t in env.targets:
            assert np.any(np.all(cells == t, axis=1)), t
        tower = env.layout.obstacles[-1]
        assert tower.shape == "cylinder" and tower.sizes[1] == 6.0


def test_plugin_params_and_paths_are_checked_at_load(tmp_path: Path):
    with pytest.raises(PluginError) as info:
        make_scenario(layout={"plugin": _plugin("two_towers"), "params": {"hieght": 3}})
    assert info.value.key == "layout.params"
    _one_line(info.value, "two_towers", "hieght")
    with pytest.raises(PluginError) as info:
        make_scenario(wind={"model": _plugin("Strict")})
    assert info.value.key == "wind.params"
    _one_line(info.value, "Strict", "depth")
    scn = make_scenario(
        layout={"plugin": _plugin("with_map"), "params": {"map_file": "maps/a.csv", "tag": "x"}}
    )
    assert scn.layout.params["map_file"] == str(Path.cwd() / "maps" / "a.csv")
    assert scn.layout.params["tag"] == "x"


@pytest.mark.parametrize(
    ("section", "name", "words"),
    [
        ("layout", "nope", ["unknown layout 'nope'", "random"]),
        ("wind", "nope", ["unknown wind model 'nope'", "power_law", "field"]),
        ("layout", "no_such_module_xyz:make", ["cannot import 'no_such_module_xyz'"]),
        ("layout", f"{MODULE}:missing", ["has no attribute 'missing'"]),
        ("wind", _plugin("no_reset"), ["no_reset", "which has no reset(rng) method"]),
    ],
    ids=["unknown_layout", "unknown_wind", "no_module", "no_attribute", "no_reset"],
)
def test_unresolvable_plugins_fail_at_load(section: str, name: str, words: list[str]):
    over = {"layout": {"plugin": name}} if section == "layout" else {"wind": {"model": name}}
    with pytest.raises(ScenarioError) as info:
        make_scenario(**over)
    assert info.value.key == ("layout.plugin" if section == "layout" else "wind.model")
    _one_line(info.value, *words)


@pytest.mark.parametrize(
    ("over", "key", "words"),
    [
        (
            {"layout": {"plugin": _plugin("boom")}},
            "layout.plugin",
            ["boom", "raised RuntimeError: kaput"],
        ),
        (
            {"layout": {"plugin": _plugin("flat_targets")}},
            "layout.plugin",
            ["flat_targets", "targets of shape (4, 2)", "(M, 3)"],
        ),
        (
            {"layout": {"plugin": _plugin("not_a_result")}},
            "layout.plugin",
            ["not_a_result", "returned a list", "LayoutResult"],
        ),
        (
            {"layout": {"plugin": _plugin("bad_obstacle")}},
            "layout.plugin",
            ["bad_obstacle", "obstacles[0] of type dict"],
        ),
        (
            {"wind": {"model": _plugin("FlatWind")}},
            "wind.model",
            ["FlatWind", "wind of shape (1,)", "(1, 3)"],
        ),
        ({"wind": {"model": _plugin("NanWind")}}, "wind.model", ["NanWind", "non-finite"]),
        (
            {"wind": {"model": _plugin("ResetBoom")}},
            "wind.model",
            ["ResetBoom", "reset raised ValueError: no state today"],
        ),
    ],
    ids=[
        "raises",
        "bad_target_shape",
        "not_a_result",
        "bad_obstacle",
        "bad_wind_shape",
        "nan_wind",
        "reset_raises",
    ],
)
def test_failing_plugins_are_one_line_errors_everywhere(tmp_path: Path, capsys, over, key, words):
    """The env raises a PluginError naming the plugin; validate and train print it as one line
    and exit with code 2."""
    data = _plant(**over)
    scn = load_scenario(_write(tmp_path, data))  # resolves fine: the failure is in the call
    with pytest.raises(PluginError) as info:
        InspectionEnv(scn).reset(seed=0)
    assert info.value.key == key
    _one_line(info.value, *words)

    path = _write(tmp_path, data)
    assert main(["scenarios", "validate", str(path)]) == 2
    lines = capsys.readouterr().out.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith(f"{path}: {key}: ")
    assert (
        main(["train", str(path), "--steps", "50", "--out", str(tmp_path / "run"), "--quiet"]) == 2
    )
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and words[0] in err[0] and err[0].startswith("fleet train: error:")


def test_validate_prints_every_error_with_its_key(tmp_path: Path, capsys):
    path = tmp_path / "many.yaml"
    path.write_text(
        textwrap.dedent(f"""\
        name: many
        world: {{bounds: [40, 40, 16]}}
        uavs: {{count: 2, positions: [[5, 5, 5]], start: {{low: [1, 1, 1], high: [9, 39, 9]}}}}
        targets: {{region: {{low: [1, 1, 1], high: [80, 39, 15]}}}}
        layout: {{plugin: {MODULE}:two_towers, params: {{height: 4, colour: red}}}}
        wind: {{model: gale}}
        curriculum:
          stages:
            - {{name: a, overrides: {{uavs: {{count: 0}}}}}}
            - {{name: b}}
        """)
    )
    assert main(["scenarios", "validate", str(path)]) == 2
    lines = capsys.readouterr().out.strip().splitlines()
    keys = [line.split(": ")[1] for line in lines]
    assert keys == ["targets.region", "uavs.positions", "layout.params", "wind.model"], lines
    for line in lines:
        assert line.startswith(f"{path}: ")
    # with those fixed, the stage's own error shows, under its key
    path.write_text(
        path.read_text()
        .replace("high: [80", "high: [39")
        .replace("[[5, 5, 5]]", "[[5, 5, 5], [5, 9, 5]]")
        .replace(", colour: red", "")
        .replace("gale", "power_law")
    )
    assert main(["scenarios", "validate", str(path)]) == 2
    lines = capsys.readouterr().out.strip().splitlines()
    assert len(lines) == 1 and "curriculum.stages[0].overrides.uavs.count" in lines[0], lines


def test_validate_reports_unreadable_files_and_schema_errors(tmp_path: Path, capsys):
    assert main(["scenarios", "validate", str(tmp_path / "none.yaml")]) == 2
    assert "cannot read file" in capsys.readouterr().out
    path = _write(tmp_path, {"name": "x", "colour": 1, "uavs": {"count": "many"}})
    assert main(["scenarios", "validate", str(path)]) == 2
    keys = {line.split(": ")[1] for line in capsys.readouterr().out.splitlines()}
    assert {"colour", "uavs.count"} <= keys


def test_validate_every_shipped_scenario(scenario_path: Path, capsys):
    assert main(["scenarios", "validate", str(scenario_path)]) == 0
    assert capsys.readouterr().out.strip().endswith(")")


def test_layout_result_is_the_documented_dataclass():
    scn = make_scenario(layout={"plugin": _plugin("two_towers")})
    out = resolve_layout(scn)(np.random.default_rng(0))
    assert isinstance(out, LayoutResult) and out.targets.shape == (3, 3)
    assert resolve_layout(make_scenario())(np.random.default_rng(0)).targets is None
