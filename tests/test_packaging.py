"""The shipped scenarios as package data: found with importlib.resources (so from a wheel too),
looked up by name wherever a scenario is asked for, and a path still wins.

The wheel itself is built, installed outside the source tree and run by ``.ci/run``.
"""

from __future__ import annotations

import shutil
from importlib import resources
from pathlib import Path

import pytest
from conftest import ROOT, SCENARIO_DIR, SCENARIO_IDS, fails_with_one_line

import fleet.envs.scenario as scenario_module
from fleet.cli import main
from fleet.envs.scenario import ScenarioError, load_scenario, scenario_path, shipped_scenarios

PACKAGE_ROOT = Path(str(resources.files("fleet.scenarios")))


# ---------------------------------------------------------------- package data
def test_the_shipped_scenarios_are_the_package_data_of_fleet_scenarios():
    shipped = shipped_scenarios()
    assert list(shipped) == SCENARIO_IDS  # every scenarios/*.yaml, sorted by name
    for name, path in shipped.items():
        assert path.parent == PACKAGE_ROOT and path.name == f"{name}.yaml"
        assert path.read_bytes() == (SCENARIO_DIR / path.name).read_bytes()


def test_package_data_patterns_cover_every_file_of_scenarios():
    """Every data file under scenarios/ is matched by pyproject's package-data, so a wheel has
    it (a file in a new subfolder would otherwise be left out silently)."""
    tomllib = pytest.importorskip("tomllib")  # Python 3.11+
    config = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]
    assert config["package-dir"]["fleet.scenarios"] == "scenarios"
    patterns = config["package-data"]["fleet.scenarios"]
    matched = {p for pattern in patterns for p in SCENARIO_DIR.glob(pattern) if p.is_file()}
    data = {
        p
        for p in SCENARIO_DIR.rglob("*")
        if p.is_file() and p.suffix not in (".py", ".pyc") and "__pycache__" not in p.parts
    }
    assert data and data == matched, sorted(str(p) for p in data ^ matched)


def test_every_file_a_shipped_scenario_names_is_shipped_with_it():
    root = resources.files("fleet.scenarios")
    assert root.joinpath("assets", "plant_field.npz").is_file()
    named = []
    for name in shipped_scenarios():
        scn = load_scenario(name)
        named += [o.file for o in scn.obstacles.fixed if o.shape == "mesh"]
        named += [
            v
            for params in (scn.layout.params, scn.wind.params)
            for k, v in params.items()
            if k == "file" or k.endswith("_file")
        ]
    assert len(named) >= 5  # 4 meshes of mesh_plant, the field of wind_field
    for file in named:
        assert Path(file).is_file() and Path(file).is_relative_to(PACKAGE_ROOT), file


# ---------------------------------------------------------------- lookup
@pytest.mark.parametrize("arg", ["single_uav", "single_uav.yaml"])
def test_a_bare_name_is_a_shipped_scenario(arg, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)  # nothing of that name here
    assert scenario_path(arg) == PACKAGE_ROOT / "single_uav.yaml"
    scn = load_scenario(arg)
    assert scn.name == "single_uav" and scn.source == str(PACKAGE_ROOT / "single_uav.yaml")
    by_path = load_scenario(SCENARIO_DIR / "single_uav.yaml")
    assert scn.model_dump(exclude={"source"}) == by_path.model_dump(exclude={"source"})


def test_relative_files_of_a_shipped_scenario_resolve_from_any_directory(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    mesh = load_scenario("mesh_plant").obstacles.fixed[0]
    assert Path(mesh.file) == PACKAGE_ROOT / "assets" / "cooling_tower.stl"
    assert load_scenario("wind_field").wind.params["file"] == str(
        PACKAGE_ROOT / "assets" / "plant_field.npz"
    )


def test_a_file_that_exists_wins_over_a_shipped_name(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    text = (
        (SCENARIO_DIR / "single_uav.yaml").read_text().replace("name: single_uav", "name: my_copy")
    )
    Path("single_uav.yaml").write_text(text)
    assert scenario_path("single_uav.yaml") == "single_uav.yaml"  # as given
    assert load_scenario("single_uav.yaml").name == "my_copy"
    assert load_scenario("single_uav").name == "single_uav"  # no file called single_uav
    path = SCENARIO_DIR / "substation.yaml"
    assert scenario_path(path) is path


def test_an_unknown_name_is_one_line_listing_the_shipped_ones(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    with pytest.raises(ScenarioError) as err:
        load_scenario("no_such_plant")
    message = str(err.value)
    assert "\n" not in message and message.startswith("no_such_plant: no such file")
    assert f"(shipped: {', '.join(SCENARIO_IDS)})" in message


def test_a_missing_path_is_still_a_file_error(tmp_path):
    for missing in (tmp_path / "single_uav.yaml", Path("nowhere") / "single_uav"):
        assert scenario_path(missing) == missing  # a folder in it: a path, never a name
        with pytest.raises(ScenarioError, match="cannot read file"):
            load_scenario(missing)


def test_lookup_reads_the_package_through_importlib_resources(tmp_path, monkeypatch, capsys):
    """Point the lookup at another package: the names, the list and the files all follow."""
    package = tmp_path / "other_scenarios"
    (package / "assets").mkdir(parents=True)
    (package / "__init__.py").write_text("")
    shutil.copy(SCENARIO_DIR / "assets" / "plant_field.npz", package / "assets")
    text = (SCENARIO_DIR / "wind_field.yaml").read_text().replace("name: wind_field", "name: gusty")
    (package / "gusty.yaml").write_text(text)
    monkeypatch.syspath_prepend(str(tmp_path))
    monkeypatch.setattr(scenario_module, "SCENARIO_PACKAGE", "other_scenarios")
    monkeypatch.chdir(tmp_path)
    assert list(shipped_scenarios()) == ["gusty"]
    assert load_scenario("gusty").wind.params["file"] == str(
        (package / "assets" / "plant_field.npz").resolve()
    )
    with pytest.raises(ScenarioError, match=r"\(shipped: gusty\)"):
        load_scenario("single_uav")
    assert main(["scenarios", "list"]) == 0
    out = capsys.readouterr().out
    assert "gusty.yaml" in out and "single_uav" not in out


# ---------------------------------------------------------------- the command line
def test_cli_list_shows_the_package_data(capsys):
    assert main(["scenarios", "list"]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert str(PACKAGE_ROOT) in lines[0]
    listed = [line.split()[0] for line in lines[1 : 1 + len(SCENARIO_IDS)]]
    assert listed == SCENARIO_IDS


def test_cli_validate_and_show_take_a_name(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    assert main(["scenarios", "validate", "single_uav"]) == 0
    assert capsys.readouterr().out.startswith("single_uav: ok (single_uav: 1 UAV")
    assert main(["scenarios", "show", "paper_fleet15", "--out", "x.png"]) == 0
    assert Path("x.png").read_bytes()[:4] == b"\x89PNG"


def test_cli_train_takes_a_name(tmp_path, monkeypatch):
    seen = {}

    class Trainer:  # stands in for fleet.train.Trainer: records what it was given
        def __init__(self, scenario, settings, out, **kwargs):
            seen.update(scenario=scenario, out=out)

        def run(self) -> dict:
            return {}

    monkeypatch.setattr("fleet.train.Trainer", Trainer)
    monkeypatch.chdir(tmp_path)
    assert main(["train", "single_uav", "--steps", "10", "--out", "run", "--quiet"]) == 0
    assert seen["scenario"].source == str(PACKAGE_ROOT / "single_uav.yaml")


@pytest.mark.parametrize("command", [["train"], ["compare"], ["scenarios", "show"]])
def test_cli_unknown_name_is_one_line_and_exit_2(command, tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    fails_with_one_line(
        [*command, "no_such_plant"],
        capsys,
        "no_such_plant: no such file",
        "shipped: fleet_inspection",
    )


def test_cli_validate_unknown_name_prints_the_error(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    assert main(["scenarios", "validate", "no_such_plant.yaml"]) == 2
    out = capsys.readouterr().out.splitlines()
    assert len(out) == 1 and out[0].startswith("no_such_plant.yaml: no such file")
