"""The pretrained models shipped as package data: their manifest, the checks before one is
handed out (files, scenario), ``fleet eval pretrained:NAME`` and the README's headline table."""

from __future__ import annotations

import importlib.util
import json
import shutil
from pathlib import Path

import pytest

from fleet.cli import main
from fleet.errors import RunError
from fleet.pretrained import (
    FILES,
    PREFIX,
    manifest,
    names,
    package_root,
    pretrained_run,
    resolve_run_arg,
    scenario_sha256,
    sha256_file,
)
from fleet.runs import load_run

REPO = Path(__file__).resolve().parents[1]
SHIPPED = ("fleet_inspection", "paper_fleet15", "power_station", "single_uav")


def _script(name: str):
    spec = importlib.util.spec_from_file_location(name, REPO / "scripts" / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


@pytest.fixture
def copy(tmp_path: Path) -> Path:
    """The shipped models' folder, copied where a test may change it."""
    root = tmp_path / "pretrained"
    shutil.copytree(package_root(), root, ignore=shutil.ignore_patterns("*.py", "__pycache__"))
    return root


def _one_line(exc: pytest.ExceptionInfo) -> str:
    text = str(exc.value)
    assert "\n" not in text
    return text


def test_the_four_trained_scenarios_are_shipped() -> None:
    assert names() == sorted(SHIPPED)
    assert manifest()["format"] == 1


def test_manifest_lists_exactly_the_folders_present() -> None:
    root = package_root()
    folders = sorted(p.name for p in root.iterdir() if p.is_dir() and p.name != "__pycache__")
    assert folders == names()
    for name in folders:
        assert sorted(p.name for p in (root / name).iterdir()) == sorted(FILES)
        assert set(manifest()["models"][name]["files"]) == set(FILES)


def test_weights_are_at_most_5_mb() -> None:
    total = sum(p.stat().st_size for p in package_root().glob("*/*") if p.is_file())
    assert total <= 5 * 2**20, f"{total / 2**20:.1f} MB of pretrained models"


@pytest.mark.parametrize("name", SHIPPED)
def test_every_model_loads_and_matches_its_manifest(name: str) -> None:
    folder = pretrained_run(name)
    entry = manifest()["models"][name]
    for file, digest in entry["files"].items():
        assert sha256_file(folder / file) == digest
    run = load_run(folder)
    assert run.scenario.name == entry["scenario"]
    assert run.seed == entry["seed"] and run.learner == entry["learner"]
    assert run.dims["n_agents"] == entry["n_agents"]
    config = json.loads((folder / "config.json").read_text())
    assert scenario_sha256(config["scenario"]) == entry["scenario_sha256"]
    assert config["settings"] == entry["settings"]
    rows = entry["evaluation"]["rows"]
    assert rows[0]["policy"] == "plain argmax"
    assert all(0.0 <= v <= 1.0 for row in rows for v in row["rates"].values())


@pytest.mark.slow
@pytest.mark.parametrize(
    ("name", "policy"),
    [("single_uav", "plain argmax"), ("fleet_inspection", "plain argmax")],
)
def test_a_shipped_model_flies_its_manifests_evaluation_again(name, policy, tmp_path) -> None:
    """``fleet eval pretrained:NAME`` on the manifest's 200 plants gives its rates to the last
    digit, on whatever CPU runs the test (the models were evaluated on an AMD EPYC)."""
    entry = manifest()["models"][name]["evaluation"]
    assert entry["episodes"] == 200 and entry["seed"] == 0
    assert main(["eval", f"{PREFIX}{name}", "--no-oracle", "--out", str(tmp_path)]) == 0
    got = json.loads((tmp_path / "metrics.json").read_text())
    assert got["policy"].startswith(policy)
    assert got["episodes"] == 200 and got["eval_seed"] == 0
    row = next(r for r in entry["rows"] if r["policy"] == policy)
    # the manifest keeps fleet eval's metrics (where "ground" counts ground and out of the world)
    assert {k: got["metrics"][k]["value"] for k in row["rates"]} == row["rates"]


def test_resolve_run_arg() -> None:
    assert resolve_run_arg(f"{PREFIX}single_uav") == (pretrained_run("single_uav"), "single_uav")
    assert resolve_run_arg("runs/x") == (Path("runs/x"), None)
    assert resolve_run_arg(Path("runs/pretrained:x")) == (Path("runs/pretrained:x"), None)


def test_an_unknown_name_is_refused_with_the_known_ones() -> None:
    with pytest.raises(RunError) as exc:
        resolve_run_arg(f"{PREFIX}nope")
    text = _one_line(exc)
    assert text.startswith("pretrained:nope: no such pretrained model")
    assert all(name in text for name in SHIPPED)


@pytest.mark.parametrize("file", FILES)
def test_a_changed_file_is_refused(copy: Path, file: str) -> None:
    assert pretrained_run("fleet_inspection", root=copy) == copy / "fleet_inspection"
    with (copy / "fleet_inspection" / file).open("ab") as f:
        f.write(b" ")
    with pytest.raises(RunError) as exc:
        pretrained_run("fleet_inspection", root=copy)
    assert f"{file} does not match the manifest's sha256" in _one_line(exc)


def test_a_missing_file_is_refused(copy: Path) -> None:
    (copy / "single_uav" / "model.pt").unlink()
    with pytest.raises(RunError) as exc:
        pretrained_run("single_uav", root=copy)
    assert "model.pt is missing" in _one_line(exc)


def _retrain_on(root: Path, name: str, change) -> None:
    """Make ``root/name`` a model trained on a scenario that ``change`` edits (in its
    config.json, with the manifest's sha256s to match): the shipped scenario as it loads
    today is then one the model was not trained on."""
    path = root / name / "config.json"
    config = json.loads(path.read_text())
    change(config["scenario"])
    path.write_text(json.dumps(config, indent=2))
    data = json.loads((root / "manifest.json").read_text())
    entry = data["models"][name]
    entry["files"]["config.json"] = sha256_file(path)
    entry["scenario_sha256"] = scenario_sha256(config["scenario"])
    (root / "manifest.json").write_text(json.dumps(data))


def test_a_changed_scenario_is_refused_naming_the_key(copy: Path) -> None:
    def wider(scn: dict) -> None:
        scn["world"]["bounds"][0] += 10

    _retrain_on(copy, "fleet_inspection", wider)
    with pytest.raises(RunError) as exc:
        pretrained_run("fleet_inspection", root=copy)
    text = _one_line(exc)
    assert "the scenario fleet_inspection has changed since this model was trained" in text
    assert "(world.bounds[0])" in text


def test_many_changed_keys_name_the_first_two_in_scenario_order(copy: Path) -> None:
    def calmer(scn: dict) -> None:
        scn["battery"]["capacity"] += 1
        scn["uavs"]["step"] += 1
        scn["rewards"]["reach"] += 1

    _retrain_on(copy, "single_uav", calmer)
    with pytest.raises(RunError) as exc:
        pretrained_run("single_uav", root=copy)
    assert "(uavs.step, battery.capacity and 1 more)" in _one_line(exc)


def test_a_key_added_to_the_schema_since_at_its_default_is_no_change(copy: Path) -> None:
    """A model trained before a scenario key existed (its config.json lacks the key) still
    flies the shipped scenario that leaves the key at its default; a value that differs from
    that default is a change."""

    def older(scn: dict) -> None:
        del scn["sensing"]["ray_range"]  # as if the key had been added to the schema since

    _retrain_on(copy, "single_uav", older)
    assert pretrained_run("single_uav", root=copy) == copy / "single_uav"

    def older_and_other(scn: dict) -> None:
        scn["sensing"]["clearance_range"] += 1

    _retrain_on(copy, "single_uav", older_and_other)
    with pytest.raises(RunError) as exc:
        pretrained_run("single_uav", root=copy)
    assert "(sensing.clearance_range" in _one_line(exc)


def test_training_settings_and_description_are_not_the_plant(copy: Path) -> None:
    def retuned(scn: dict) -> None:
        scn["description"] = "another text"
        scn["training"] = {"steps": 1}

    _retrain_on(copy, "paper_fleet15", retuned)
    assert pretrained_run("paper_fleet15", root=copy) == copy / "paper_fleet15"


def test_make_pretrained_packs_a_run(tmp_path: Path) -> None:
    make = _script("make_pretrained")
    root = tmp_path / "models"
    entry = make.make(pretrained_run("single_uav"), "single_uav", 2, "a" * 40, "here", root)
    shipped = manifest()["models"]["single_uav"]
    assert manifest(root)["models"] == {"single_uav": entry}
    assert entry["files"] == shipped["files"]
    assert entry["scenario_sha256"] == shipped["scenario_sha256"]
    assert entry["trained_commit"] == "a" * 40 and entry["trained_machine"] == "here"
    assert entry["wall_seconds"] == shipped["wall_seconds"]
    assert entry["evaluation"]["episodes"] == 2 and entry["evaluation"]["machine"] == "here"
    ruled = not load_run(pretrained_run("single_uav")).rule.is_plain  # its tie-breaks
    expected = ["plain argmax", *(["argmax + tie-breaks"] if ruled else [])]
    assert [row["policy"] for row in entry["evaluation"]["rows"]] == expected
    assert pretrained_run("single_uav", root=root) == root / "single_uav"


def test_make_pretrained_reevaluates_a_packed_model_and_keeps_the_rest(tmp_path: Path) -> None:
    make = _script("make_pretrained")
    root = tmp_path / "models"
    entry = make.make(pretrained_run("single_uav"), "single_uav", 2, "a" * 40, "here", root)
    data = json.loads((root / "manifest.json").read_text())
    data["models"]["single_uav"]["evaluation"]["rows"][0]["rates"]["reached_rate"] = -1.0
    (root / "manifest.json").write_text(json.dumps(data))
    again = make.reevaluate("single_uav", "there", root)
    assert again["evaluation"]["machine"] == "there" and again["evaluation"]["episodes"] == 2
    assert again["evaluation"]["rows"] == entry["evaluation"]["rows"]  # the damage is gone
    assert {k: v for k, v in again.items() if k != "evaluation"} == {
        k: v for k, v in entry.items() if k != "evaluation"
    }
    assert manifest(root)["models"]["single_uav"] == again


def test_headline_write_and_check(tmp_path: Path) -> None:
    headline = _script("headline")
    readme = tmp_path / "README.md"
    readme.write_text(f"# fleet\n\n{headline.BEGIN}\nold table\n{headline.END}\n\nmore\n")
    assert headline.main(["--check", "--readme", str(readme)]) == 1
    assert headline.main(["--write", "--readme", str(readme)]) == 0
    assert headline.main(["--check", "--readme", str(readme)]) == 0
    text = readme.read_text()
    assert text.startswith("# fleet\n\n") and text.endswith(f"{headline.END}\n\nmore\n")
    table = headline.render(manifest())
    assert headline.block(text) == table
    rows = [line for line in table.splitlines() if line.startswith("| `")]
    assert len(rows) == sum(len(m["evaluation"]["rows"]) for m in manifest()["models"].values())
    assert "| `single_uav` | plain argmax |" in table
    assert "inspected" in next(r for r in rows if "fleet_inspection" in r)


def test_readme_headline_is_the_manifest() -> None:
    headline = _script("headline")
    text = (REPO / "README.md").read_text()
    assert headline.block(text) == headline.render(manifest()), (
        "run python scripts/headline.py --write"
    )


def test_fleet_eval_pretrained(tmp_path: Path, capsys) -> None:
    out = tmp_path / "eval"
    assert main(["eval", f"{PREFIX}fleet_inspection", "--episodes", "2", "--out", str(out)]) == 0
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["episodes"] == 2 and metrics["scenario"] == "fleet_inspection"


def test_fleet_eval_refuses_an_unknown_pretrained_model(capsys) -> None:
    assert main(["eval", f"{PREFIX}nope", "--episodes", "2"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "no such pretrained model" in err
