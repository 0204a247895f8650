"""Exports for the viewer's tests: flights of the pretrained models, and hovering fleets."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from fleet.cli import main
from fleet.envs import HOVER
from fleet.envs.scenario import load_scenario, scenario_from_dict
from fleet.evaluate import evaluate
from fleet.runs import trajectories


def pretrained_export(name: str, episodes: int, tmp: Path) -> tuple[dict, Path]:
    """``fleet eval pretrained:NAME --episodes N --export tmp/NAME.json``: the export read
    back, and its path."""
    traj = tmp / f"{name}.json"
    argv = ["eval", f"pretrained:{name}", "--episodes", str(episodes), "--no-oracle"]
    assert main([*argv, "--out", str(tmp / f"eval_{name}"), "--export", str(traj), "--quiet"]) == 0
    return json.loads(traj.read_text()), traj


def hover_export(name: str, max_steps: int) -> dict:
    """The export of one episode of the shipped scenario ``name`` in which every UAV hovers
    (cut to ``max_steps`` steps)."""
    dump = load_scenario(name).model_dump(mode="json", exclude={"source"})
    dump["episode"]["max_steps"] = max_steps
    scenario = scenario_from_dict(dump, source=name)
    result = evaluate(lambda obs: np.full(obs.shape[:2], HOVER), scenario, 1, 0, 1, keep=1)
    return trajectories(result, {"scenario": name}, scenario)
