"""``fleet view``: the replay that fills in battery and inspections, the page's data, the CLI,
and the hooks of ``fleet eval --view`` and ``fleet train``.

The page itself is tested in a real browser in ``test_view_browser.py``.
"""

from __future__ import annotations

import json
import re
from pathlib import Path

import numpy as np
import pytest
from conftest import ROOT, fails_with_one_line
from view_helpers import hover_export, pretrained_export

from fleet.cli import main
from fleet.envs import HOVER
from fleet.evaluate import evaluate
from fleet.pretrained import resolve_run_arg
from fleet.replay import ReplayError, replay
from fleet.runs import load_run
from fleet.view import load_export, view_data, view_html, write_view
from fleet.view.page import asset

DATA = Path(__file__).resolve().parent / "data"


@pytest.fixture(scope="module")
def fleet_export(tmp_path_factory) -> dict:
    """``fleet eval pretrained:fleet_inspection --episodes 3 --export``, read back."""
    return pretrained_export("fleet_inspection", 3, tmp_path_factory.mktemp("export"))[0]


# ---------------------------------------------------------------------- replay and export
def test_export_holds_battery_and_inspections(fleet_export):
    """Every UAV's battery at each position (full at the start, never rising) and, for each
    point, the step and the UAV that inspected it: that UAV was within reach then."""
    for ep in fleet_export["episodes"]:
        radius = ep["scene"]["target_radius"]
        for u in ep["uavs"]:
            battery = np.array(u["battery"])
            assert len(battery) == len(u["positions"]) and battery[0] == 1.0
            assert np.all(np.diff(battery) <= 0) and np.all(battery >= 0)
        done = [x for x in ep["inspected_at"] if x is not None]
        assert len(done) == ep["targets_inspected"] > 0
        for k, at in enumerate(ep["inspected_at"]):
            assert (at is not None) == ep["scene"]["targets"][k]["inspected"]
            if at is None:
                continue
            step, i = at
            pos = np.array(ep["uavs"][i]["positions"][step])
            target = np.array(ep["scene"]["targets"][k]["position"])
            assert np.linalg.norm(pos - target) <= radius + 1e-9
    assert fleet_export["action_offsets"][HOVER] == [0, 0, 0]


def test_replay_refuses_other_actions():
    run = load_run(resolve_run_arg("pretrained:single_uav")[0])
    result = evaluate(run.policy(), run.scenario.final, 1, 0, 1, keep=1)
    ep = result.episodes[0]
    replay(run.scenario.final, ep.seed, ep.actions, ep.paths)  # the recorded flight: fine
    other = [[HOVER] * len(a) for a in ep.actions]
    with pytest.raises(ReplayError, match="uav_0"):
        replay(run.scenario.final, ep.seed, other, ep.paths)


def test_mesh_obstacles_carry_their_triangles():
    export = hover_export("mesh_plant", 3)
    meshes = [o for o in export["episodes"][0]["scene"]["obstacles"] if o["shape"] == "mesh"]
    assert len(meshes) == 4
    for o in meshes:
        verts, faces = np.array(o["vertices"]), np.array(o["faces"])
        assert verts.shape[1] == 3 and faces.shape[1] == 3 and faces.max() < len(verts)
        lo, hi = (
            np.array(o["center"]) - np.array(o["sizes"]) / 2,
            np.array(o["center"]) + np.array(o["sizes"]) / 2,
        )
        np.testing.assert_allclose(verts.min(axis=0), lo, atol=1e-5)
        np.testing.assert_allclose(verts.max(axis=0), hi, atol=1e-5)
    page = view_data(export)
    drawn = [o for o in page["scenes"][0]["obstacles"] if o["shape"] == "mesh"]
    assert [len(o["faces"]) for o in drawn] == [3 * len(o["faces"]) for o in meshes]
    assert all("file" not in o for o in drawn)  # no local paths in the page


# ---------------------------------------------------------------------- the page's data
def test_view_data_is_compact_and_exact_to_a_micro_cell(fleet_export):
    data = view_data(fleet_export)
    assert len(data["episodes"]) == 3
    assert len(view_data(fleet_export, episodes=2)["episodes"]) == 2
    for ep, e in zip(fleet_export["episodes"], data["episodes"], strict=True):
        assert e["steps"] == ep["steps"]
        assert len(data["scenes"][e["scene"]]["obstacles"]) == len(ep["scene"]["obstacles"])
        for u, v in zip(ep["uavs"], e["uavs"], strict=True):
            flat = np.array(v["positions"]).reshape(-1, 3)
            np.testing.assert_allclose(flat, u["positions"], rtol=0, atol=5e-7)
            np.testing.assert_allclose(v["battery"], u["battery"], rtol=0, atol=5e-7)
            assert v["actions"] == u["actions"] and v["assigned"] == u["assigned"]
    page = view_html(data)
    assert page.count("@@") == 0 and "</script>" not in page.split('"application/json">')[1][:10]
    assert not re.search(r"<script[^>]+src=", page)  # everything is inlined


def test_episodes_that_share_a_plant_share_its_scene(fleet_export):
    twice = {**fleet_export, "episodes": [fleet_export["episodes"][0]] * 2}
    data = view_data(twice)
    assert len(data["scenes"]) == 1 and [e["scene"] for e in data["episodes"]] == [0, 0]


def test_an_export_without_replay_still_draws(fleet_export, tmp_path):
    """An export of before battery and inspections (or of other tools) has none: the page
    shows them as unknown instead of failing."""
    old = json.loads(json.dumps(fleet_export))
    for ep in old["episodes"]:
        ep.pop("inspected_at")
        for u in ep["uavs"]:
            u.pop("battery")
    size = write_view(tmp_path / "old.html", old)
    data = view_data(old)
    assert size > 0 and data["episodes"][0]["uavs"][0]["battery"] is None


def test_the_assets_are_package_data():
    """pyproject ships every file the page inlines (a wheel's fleet view and fleet train need
    them), and the page names the three.js it carries."""
    tomllib = pytest.importorskip("tomllib")  # Python 3.11+
    config = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]
    assert "fleet.view" in config["packages"]
    assets = ROOT / "fleet" / "view" / "assets"
    matched = {
        p for pattern in config["package-data"]["fleet.view"] for p in assets.parent.glob(pattern)
    }
    assert {p for p in assets.iterdir() if p.is_file()} == matched
    assert {"page.html", "viewer.js", "three.min.js", "THREE_LICENSE"} <= {p.name for p in matched}
    assert asset("three.min.js").startswith("/* three.js r187 (npm three@0.187.0)")


# ---------------------------------------------------------------------- the CLI
def test_fleet_view_of_an_export(fleet_export, tmp_path, capsys):
    traj = tmp_path / "traj.json"
    traj.write_text(json.dumps(fleet_export))
    assert main(["view", str(traj), "--episodes", "2"]) == 0
    out = capsys.readouterr().out
    page = tmp_path / "traj.html"
    assert page.is_file() and str(page) in out and "2 episodes" in out
    assert load_export(traj).episodes


def test_fleet_view_of_a_run_flies_it(tmp_path, capsys):
    out = tmp_path / "v.html"
    assert main(["view", "pretrained:single_uav", "--episodes", "2", "--out", str(out)]) == 0
    text = out.read_text()
    data = json.loads(re.search(r'"application/json">(.*?)</script>', text, re.S)[1])
    assert len(data["episodes"]) == 2 and data["episodes"][0]["uavs"][0]["battery"]


@pytest.mark.parametrize(
    ("argv", "needles"),
    [
        (["view", "missing.json"], ("missing.json", "no such file")),
        (["view", "no_such_run"], ("no_such_run", "not a run folder")),
        (["view", "pretrained:nope"], ("pretrained:nope", "no such pretrained model")),
        (["view", str(DATA / "train_tiny.yaml")], ("train_tiny.yaml", "not JSON")),
        (["view", "x.json", "--episodes", "0"], ("--episodes", "at least 1")),
    ],
)
def test_bad_input_is_one_line(argv, needles, capsys):
    fails_with_one_line(argv, capsys, *needles)


def test_not_an_export_is_one_line(tmp_path, capsys):
    bad = tmp_path / "metrics.json"
    bad.write_text(json.dumps({"episodes": 3}))
    fails_with_one_line(["view", str(bad)], capsys, str(bad), "not a trajectory export")
    empty = tmp_path / "empty.json"
    empty.write_text(json.dumps({"format": "fleet-trajectories", "version": 1, "episodes": []}))
    fails_with_one_line(["view", str(empty)], capsys, "no episodes")
    fails_with_one_line(["view", str(bad), "--out", str(tmp_path)], capsys, "is a folder")


# ---------------------------------------------------------------------- the hooks
@pytest.mark.slow
def test_fleet_eval_view_writes_view_html(tmp_path):
    out = tmp_path / "eval"
    argv = ["eval", "pretrained:single_uav", "--episodes", "2", "--no-oracle", "--view"]
    assert main([*argv, "--out", str(out), "--quiet"]) == 0
    assert (out / "paths.png").is_file() and (out / "view.html").is_file()
    assert not (tmp_path / "plain").exists()
    assert main([*argv[:-1], "--out", str(tmp_path / "plain"), "--quiet"]) == 0
    assert not (tmp_path / "plain" / "view.html").exists()  # only when asked


@pytest.mark.slow
@pytest.mark.parametrize("scenario", ["train_tiny.yaml", "train_curriculum.yaml"])
def test_fleet_train_writes_view_html(scenario, tmp_path):
    """Beside paths.png, of the final evaluation's kept flights (a curriculum's last stage)."""
    out = tmp_path / "run"
    argv = ["train", str(DATA / scenario), "--steps", "120", "--eval-episodes", "2"]
    assert main([*argv, "--out", str(out), "--quiet"]) == 0
    page = (out / "view.html").read_text()
    data = json.loads(re.search(r'"application/json">(.*?)</script>', page, re.S)[1])
    assert len(data["episodes"]) == 2
    assert all(u["battery"] for e in data["episodes"] for u in e["uavs"])
