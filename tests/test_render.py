"""``fleet render``: an animated GIF of a greedy flight, headless, and bad input."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from conftest import fails_with_one_line
from PIL import Image

from fleet.animate import fly, frame_steps
from fleet.cli import main
from fleet.evaluate import eval_seed
from fleet.runs import load_run

DATA = Path(__file__).resolve().parent / "data"
TINY = DATA / "runs_tiny.yaml"


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("render") / "run"
    assert (
        main(
            [
                "train",
                str(TINY),
                "--steps",
                "300",
                "--out",
                str(out),
                "--quiet",
                "--eval-episodes",
                "0",
            ]
        )
        == 0
    )
    return out


@pytest.mark.slow
def test_render_writes_an_animated_gif(run_dir, tmp_path, capsys):
    out = tmp_path / "flight.gif"
    assert (
        main(["render", str(run_dir), "--out", str(out), "--episode", "1", "--max-frames", "12"])
        == 0
    )
    assert "frames" in capsys.readouterr().out
    with Image.open(out) as im:
        assert im.format == "GIF"
        assert 1 < im.n_frames <= 12
        assert im.size[0] >= 300 and im.size[1] >= 200


def test_rendered_flight_is_the_evaluated_one(run_dir, tmp_path):
    """Episode K of render is episode K of fleet eval (same seed, same positions)."""
    traj = tmp_path / "traj.json"
    assert (
        main(
            [
                "eval",
                str(run_dir),
                "--episodes",
                "2",
                "--export",
                str(traj),
                "--out",
                str(tmp_path / "ev"),
                "--no-oracle",
                "--quiet",
            ]
        )
        == 0
    )
    exported = json.loads(traj.read_text())["episodes"][1]
    run = load_run(run_dir)
    flight = fly(run.policy(), run.scenario.final, eval_seed(run.seed, 1))
    assert flight.seed == exported["seed"]
    assert flight.steps == exported["steps"]
    for i, uav in enumerate(exported["uavs"]):
        end = np.array(uav["positions"][-1])
        np.testing.assert_allclose(flight.positions[-1][i], end)
        assert flight.outcomes[i] == uav["outcome"]
    assert all(0.0 <= b <= 1.0 for step in flight.battery for b in step)


def test_frame_steps_keep_first_and_last():
    assert frame_steps(5, 200).tolist() == [0, 1, 2, 3, 4, 5]
    steps = frame_steps(1000, 200)
    assert len(steps) <= 200 and steps[0] == 0 and steps[-1] == 1000


def test_render_mp4_without_ffmpeg(run_dir, tmp_path, capsys, monkeypatch):
    monkeypatch.setattr("fleet.animate.shutil.which", lambda name: None)
    fails_with_one_line(
        ["render", str(run_dir), "--out", str(tmp_path / "f.mp4")], capsys, "ffmpeg", ".gif"
    )
    assert not (tmp_path / "f.mp4").exists()


def test_render_unknown_format(run_dir, tmp_path, capsys):
    fails_with_one_line(
        ["render", str(run_dir), "--out", str(tmp_path / "f.png")], capsys, ".png", ".gif"
    )


def test_render_not_a_run_folder(tmp_path, capsys):
    fails_with_one_line(["render", str(tmp_path)], capsys, str(tmp_path), "not a run")


def test_render_episode_and_seed_exclude_each_other(run_dir, capsys):
    fails_with_one_line(["render", str(run_dir), "--episode", "1", "--seed", "3"], capsys, "--seed")


def test_a_fleet_caption_counts_its_outcomes():
    from fleet.plots import outcome_caption

    assert outcome_caption(3, ["reached", "crashed"]) == "seed 3: reached, crashed"
    fleet = ["landed"] * 20 + ["reached"] * 3 + ["crashed"]
    assert outcome_caption(7, fleet) == "seed 7: 20 landed, 3 reached, 1 crashed"
